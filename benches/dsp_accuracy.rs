//! Monte Carlo accuracy of the Doppler estimators (issue 3 item 5): RMSE / √CRLB versus
//! N·SNR per estimator, complex and real input, tone frequency uniform over the band (so the
//! offset within a bin is uniform), plus bias, outlier rate and the low-SNR flag rate.
//! Prints markdown tables. `cargo bench --bench dsp_accuracy -- [--trials T] [--seed S]`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tldv::dsp::{crlb_var_hz2, BeamEstimator, EstimatorConfig, EstimatorKind};
use tldv::head::sampling::SamplingMode;
use tldv::testkit::tones::{complex_tone, real_tone, sigma_for_snr};

const N: usize = 1024;
const SNRS: [f64; 10] = [10.0, 14.0, 16.0, 18.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0];
const KINDS: [EstimatorKind; 6] = EstimatorKind::ALL;

#[derive(Default, Clone, Copy)]
struct Cell {
    ratio: f64,
    bias: f64,
    outliers: f64,
    flagged: f64,
}

struct Bench {
    rng: ChaCha8Rng,
    buf: Vec<f32>,
}

impl Bench {
    /// Run `trials` blocks at N·SNR `nsnr_db` with tone frequency drawn by `draw` (bins).
    fn cell(
        &mut self,
        kind: EstimatorKind,
        real: bool,
        nsnr_db: f64,
        trials: usize,
        mut draw: impl FnMut(&mut ChaCha8Rng) -> f64,
    ) -> Cell {
        let direction = if real {
            SamplingMode::RealUnsigned
        } else {
            SamplingMode::Iq
        };
        let cfg = EstimatorConfig {
            n: N,
            fs_hz: N as f64, // frequencies in bins
            estimator: kind,
            direction,
            min_block_snr_db: -1000.0, // measure the raw estimator; flags counted below
            ..Default::default()
        };
        let Ok(mut est) = BeamEstimator::new(&cfg) else {
            return Cell::default();
        };
        let snr_db = nsnr_db - 10.0 * (N as f64).log10();
        let sigma = sigma_for_snr(1.0, snr_db, real);
        let snr = 10f64.powf(snr_db / 10.0);
        let crlb = crlb_var_hz2(N as f64, N, snr, real);
        let (mut se, mut sum, mut out, mut flag) = (0.0, 0.0, 0usize, 0usize);
        let default_min = EstimatorConfig::default().min_block_snr_db;
        self.buf.resize(if real { N } else { 2 * N }, 0.0);
        for _ in 0..trials {
            let f = draw(&mut self.rng);
            let phase = self.rng.random_range(0.0..std::f64::consts::TAU);
            let e = if real {
                real_tone(&mut self.buf, f, 1.0, phase, sigma, &mut self.rng);
                est.estimate_real_f32(&self.buf)
            } else {
                complex_tone(&mut self.buf, f, 1.0, phase, sigma, &mut self.rng);
                est.estimate_iq_f32(&self.buf)
            };
            let err = match e.peak_hz {
                Some(p) => p - f,
                None => f64::from(N as u32) / 2.0,
            };
            se += err * err;
            sum += err;
            out += usize::from(err.abs() > 1.0);
            flag += usize::from(e.block_snr_db.is_none_or(|b| b < default_min));
        }
        let t = trials as f64;
        Cell {
            ratio: (se / t / crlb).sqrt(),
            bias: sum / t,
            outliers: 100.0 * out as f64 / t,
            flagged: 100.0 * flag as f64 / t,
        }
    }
}

fn label(k: EstimatorKind) -> String {
    match k {
        EstimatorKind::AboutaniosMulgrew { iterations } => {
            format!("aboutanios-mulgrew ×{iterations}")
        }
        k => k.name().to_string(),
    }
}

fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let trials = arg("--trials", 2000) as usize;
    let seed = arg("--seed", 1);
    let mut b = Bench {
        rng: ChaCha8Rng::seed_from_u64(seed),
        buf: Vec::new(),
    };
    let nf = N as f64;
    let complex_band = move |r: &mut ChaCha8Rng| r.random_range(-0.49 * nf..0.49 * nf);
    let real_band = move |r: &mut ChaCha8Rng| r.random_range(0.05 * nf / 2.0..0.95 * nf / 2.0);

    println!("N = {N}, {trials} trials per cell, seed {seed}. Complex: tone uniform over ±0.49 fs; real: uniform over 5–95 % of 0..fs/2. SNR per sample as in the CRLB (complex ρ = A²/σ², real η = A²/(2σ²)).\n");
    println!("#### RMSE / √CRLB versus N·SNR\n");
    print!("| input | estimator |");
    for s in SNRS {
        print!(" {s:.0} dB |");
    }
    println!();
    print!("|---|---|");
    for _ in SNRS {
        print!("---:|");
    }
    println!();
    let mut default_rows = Vec::new();
    for real in [false, true] {
        for kind in KINDS {
            print!(
                "| {} | {} |",
                if real { "real" } else { "complex" },
                label(kind)
            );
            for s in SNRS {
                let c = if real {
                    b.cell(kind, real, s, trials, real_band)
                } else {
                    b.cell(kind, real, s, trials, complex_band)
                };
                print!(" {:.3} |", c.ratio);
                if kind == EstimatorKind::default() {
                    default_rows.push((real, s, c));
                }
            }
            println!();
        }
    }

    println!("\n#### Default estimator (aboutanios-mulgrew, 1 step after the Jacobsen seed): bias, outliers (|error| > 1 bin), blocks flagged low-SNR at the default 18 dB threshold\n");
    println!("| input | N·SNR | RMSE/√CRLB | mean error (bin) | outliers % | flagged % |");
    println!("|---|---:|---:|---:|---:|---:|");
    for (real, s, c) in &default_rows {
        println!(
            "| {} | {s:.0} dB | {:.3} | {:+.5} | {:.2} | {:.2} |",
            if *real { "real" } else { "complex" },
            c.ratio,
            c.bias,
            c.outliers,
            c.flagged
        );
    }

    println!("\n#### Bias: largest |mean error| (bins) over offsets within a bin, N·SNR = 40 dB\n");
    println!("Offsets −0.5…0.5 bin in steps of 0.1 around bin 200 (complex) and around 5 %, 50 %, 95 % of the real band; {} trials per point.\n", trials / 4);
    println!("| estimator | complex | real 5 % | real 50 % | real 95 % |");
    println!("|---|---:|---:|---:|---:|");
    for kind in KINDS {
        print!("| {} |", label(kind));
        for (real, centre) in [
            (false, 200.0),
            (true, 0.05 * nf / 2.0),
            (true, 0.5 * nf / 2.0),
            (true, 0.95 * nf / 2.0),
        ] {
            let c0 = f64::round(centre);
            let worst = (0..=10)
                .map(|i| {
                    let f = c0 - 0.5 + 0.1 * i as f64;
                    b.cell(kind, real, 40.0, trials / 4, move |_| f).bias.abs()
                })
                .fold(0.0, f64::max);
            print!(" {worst:.5} |");
        }
        println!();
    }

    println!("\n#### Real input, default estimator: RMSE / √CRLB by position in the band\n");
    let pos = [0.02, 0.05, 0.1, 0.5, 0.9, 0.95, 0.98];
    print!("| N·SNR |");
    for p in pos {
        print!(" {:.0} % |", p * 100.0);
    }
    println!();
    print!("|---:|");
    for _ in pos {
        print!("---:|");
    }
    println!();
    for s in [20.0, 30.0, 60.0] {
        print!("| {s:.0} dB |");
        for p in pos {
            let c0 = p * nf / 2.0;
            let c = b.cell(EstimatorKind::default(), true, s, trials, move |r| {
                c0 + r.random_range(-0.5..0.5)
            });
            print!(" {:.3} |", c.ratio);
        }
        println!();
    }
}
