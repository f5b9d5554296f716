//! Throughput of the full default estimation pipeline (issue 3 item 5): one 3-beam block of
//! N = 1024 i16 samples per beam (load + checks + window + FFT + peak search +
//! Aboutanios–Mulgrew + image/DC fit + SNR + validity), real and I/Q input, and the bare
//! real FFT for scale. Real-time factor = (N / 10 MS/s) / time per 3-beam block; tools/bench-dsp
//! computes it from criterion's estimates.

// criterion_group! generates an undocumented `pub fn`.
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use realfft::RealFftPlanner;
use std::hint::black_box;
use tldv::dsp::{BeamEstimator, EstimatorConfig};
use tldv::head::sampling::SamplingMode;
use tldv::testkit::tones::{complex_tone, real_tone, sigma_for_snr};

const N: usize = 1024;

fn blocks(real: bool) -> Vec<Vec<i16>> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let tones = [0.11, 0.23, 0.37];
    tones
        .iter()
        .map(|t| {
            let mut b = vec![0f32; if real { N } else { 2 * N }];
            let f = t * N as f64;
            let s = sigma_for_snr(8000.0, 0.0, real);
            if real {
                real_tone(&mut b, f, 8000.0, 0.2, s, &mut rng);
            } else {
                complex_tone(&mut b, f, 8000.0, 0.2, s, &mut rng);
            }
            b.iter().map(|v| v.round() as i16).collect()
        })
        .collect()
}

fn pipeline(c: &mut Criterion) {
    for (name, real) in [("real", true), ("iq", false)] {
        let cfg = EstimatorConfig {
            fs_hz: 10e6,
            n: N,
            // Real samples without a frequency shift (the default mode is I/Q since the
            // one `SamplingMode`, so "the default's" would be I/Q here).
            direction: if real {
                SamplingMode::RealUnsigned
            } else {
                SamplingMode::Iq
            },
            ..Default::default()
        };
        let Ok(proto) = BeamEstimator::new(&cfg) else {
            panic!("default config must be valid");
        };
        drop(proto);
        let mut beams: Vec<BeamEstimator> = (0..3)
            .filter_map(|_| BeamEstimator::new(&cfg).ok())
            .collect();
        let data = blocks(real);
        // Sanity: every beam yields a valid estimate, else the timing means nothing.
        for (e, d) in beams.iter_mut().zip(&data) {
            let r = if real {
                e.estimate_real_i16(d)
            } else {
                e.estimate_iq_i16(d)
            };
            assert!(r.result.is_ok(), "bench block invalid: {:?}", r.result);
        }
        c.bench_function(&format!("dsp_3beam_{name}_i16_n1024"), |b| {
            b.iter(|| {
                for (e, d) in beams.iter_mut().zip(&data) {
                    let r = if real {
                        e.estimate_real_i16(black_box(d))
                    } else {
                        e.estimate_iq_i16(black_box(d))
                    };
                    black_box(r);
                }
            })
        });
    }
    let fft = RealFftPlanner::<f32>::new().plan_fft_forward(N);
    let mut input = vec![0.5f32; N];
    let mut out = fft.make_output_vec();
    let mut scratch = fft.make_scratch_vec();
    c.bench_function("dsp_fft_real_f32_n1024", |b| {
        b.iter(|| {
            let _ = fft.process_with_scratch(black_box(&mut input), &mut out, &mut scratch);
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(40).measurement_time(std::time::Duration::from_secs(3));
    targets = pipeline
}
criterion_main!(benches);
