//! Estimator tests: against a naive-DFT reference, on known tones, every invalid reason,
//! direction modes, averaging, and a small Monte Carlo check of the CRLB claim.

use num_complex::Complex64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use tldv::dsp::{
    crlb_var_complex_hz2, crlb_var_hz2, three_bin_offset, BeamEstimator, EstimatorConfig,
    EstimatorKind, Invalid, Sign, Window,
};
use tldv::head::sampling::SamplingMode;
use tldv::testkit::tones::{complex_tone, real_tone, sigma_for_snr};

const N: usize = 1024;
const ALL: [EstimatorKind; 6] = EstimatorKind::ALL;

fn iq() -> SamplingMode {
    SamplingMode::Iq
}
fn unsigned() -> SamplingMode {
    SamplingMode::RealUnsigned
}

/// Config in "bin units" (fs = N, so Hz = bins) with the low-SNR gate off unless asked.
fn cfg(direction: SamplingMode, estimator: EstimatorKind) -> EstimatorConfig {
    EstimatorConfig {
        fs_hz: N as f64,
        n: N,
        direction,
        estimator,
        min_block_snr_db: -1000.0,
        ..Default::default()
    }
}

/// [`cfg`] with the default estimator and the default 18 dB low-SNR gate on.
fn gated(direction: SamplingMode) -> EstimatorConfig {
    EstimatorConfig {
        min_block_snr_db: 18.0,
        ..cfg(direction, EstimatorKind::default())
    }
}

fn est(c: &EstimatorConfig) -> BeamEstimator {
    match BeamEstimator::new(c) {
        Ok(e) => e,
        Err(e) => panic!("config rejected: {e}"),
    }
}

fn naive_dtft(x: &[Complex64], nu: f64) -> Complex64 {
    let n = x.len() as f64;
    x.iter()
        .enumerate()
        .map(|(i, v)| v * Complex64::from_polar(1.0, -2.0 * PI * nu * i as f64 / n))
        .sum()
}

/// Reference estimator written from the textbook formulas with a naive DFT: argmax of |X|²
/// over the band, then the three-bin formula, or Aboutanios–Mulgrew with naive DTFT sums.
/// (Complex input, so no image fit is involved.)
fn reference(x: &[Complex64], kind: EstimatorKind, band: (i64, i64)) -> f64 {
    let mut best = (band.0, f64::MIN);
    for k in band.0..=band.1 {
        let p = naive_dtft(x, k as f64).norm_sqr();
        if p > best.1 {
            best = (k, p);
        }
    }
    let k = best.0 as f64;
    let bins = [
        naive_dtft(x, k - 1.0),
        naive_dtft(x, k),
        naive_dtft(x, k + 1.0),
    ];
    match kind {
        EstimatorKind::AboutaniosMulgrew { iterations } => {
            // Seeded with Jacobsen's estimate, as DESIGN §2 allows.
            let mut nu = k + three_bin_offset(EstimatorKind::Jacobsen, bins, x.len());
            for _ in 0..iterations {
                let (xp, xm) = (naive_dtft(x, nu + 0.5), naive_dtft(x, nu - 0.5));
                nu += 0.5 * ((xp + xm) / (xp - xm)).re;
            }
            nu
        }
        kind => k + three_bin_offset(kind, bins, x.len()),
    }
}

#[test]
fn each_estimator_matches_naive_dft_reference_on_noisy_complex_tones() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut buf = vec![0f32; 2 * N];
    for kind in ALL {
        let c = cfg(iq(), kind);
        let mut e = est(&c);
        for _ in 0..8 {
            let f = rng.random_range(-400.0..400.0);
            complex_tone(
                &mut buf,
                f,
                1.0,
                0.7,
                sigma_for_snr(1.0, -5.0, false),
                &mut rng,
            );
            let x: Vec<Complex64> = buf
                .chunks_exact(2)
                .map(|p| Complex64::new(p[0] as f64, p[1] as f64))
                .collect();
            let want = reference(&x, kind, (-510, 510));
            let got = e.estimate_iq_f32(&buf).peak_hz.unwrap_or(f64::NAN);
            // f32 FFT/accumulation vs f64 naive sums: agreement to ~1e-5 bin; 1e-3 allows
            // for the conditioning of the ratio formulas at N·SNR = 25 dB.
            assert!(
                (got - want).abs() < 1e-3,
                "{kind:?} f={f}: got {got}, ref {want}"
            );
        }
    }
}

#[test]
fn known_tones_noise_free_complex_and_real() {
    for dir in [iq(), unsigned()] {
        for kind in ALL {
            let window = if kind == EstimatorKind::Parabolic {
                Window::BlackmanHarris
            } else {
                Window::Rectangular
            };
            let c = EstimatorConfig {
                window,
                ..cfg(dir, kind)
            };
            let mut e = est(&c);
            // Real: 5–95 % of the band (bins 25.6..486.4); complex: both signs.
            let tones: &[f64] = if dir.is_real() {
                &[26.0, 30.25, 100.5, 256.1, 400.37, 486.0]
            } else {
                &[-480.3, -3.5, 3.3, 100.5, 256.1, 480.7]
            };
            for &f in tones {
                let mut rng = ChaCha8Rng::seed_from_u64(0);
                let got = if dir.is_real() {
                    let mut b = vec![0f32; N];
                    real_tone(&mut b, f, 1000.0, 0.3, 0.0, &mut rng);
                    e.estimate_real_f32(&b)
                } else {
                    let mut b = vec![0f32; 2 * N];
                    complex_tone(&mut b, f, 1000.0, 0.3, 0.0, &mut rng);
                    e.estimate_iq_f32(&b)
                };
                let r = got.result.unwrap_or_else(|w| panic!("{kind:?} f={f}: {w}"));
                // Noise-free: AM/Quinn/Macleod/Jacobsen are exact up to O(1/N²) model terms
                // and f32 rounding (≤ 2e-4 bin measured worst near the band ends);
                // log-parabolic on Blackman–Harris has a known bias of up to ~0.02 bin.
                let tol = if kind == EstimatorKind::Parabolic {
                    0.03
                } else {
                    2e-4
                };
                assert!((r - f).abs() < tol, "{dir:?} {kind:?} f={f}: got {r}");
                // Noise-free: the SNR is limited by the interpolation error only (the
                // parabolic's 0.02-bin bias leaves a residual ~45 dB down).
                let min_snr = if kind == EstimatorKind::Parabolic {
                    30.0
                } else {
                    60.0
                };
                assert!(
                    got.snr_db.is_some_and(|s| s > min_snr),
                    "{kind:?} f={f} SNR {:?}",
                    got.snr_db
                );
            }
        }
    }
}

#[test]
fn direction_modes_give_the_sign() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut b = vec![0f32; N];
    // Real with a known shift at bin 256: a tone at 200 is Doppler −56, at 300 is +44.
    let mut e = est(&cfg(
        SamplingMode::RealShift { shift_hz: 256.0 },
        EstimatorKind::default(),
    ));
    for (tone, doppler) in [(200.25, -55.75), (300.5, 44.5)] {
        real_tone(&mut b, tone, 100.0, 0.0, 0.0, &mut rng);
        let r = e.estimate_real_f32(&b);
        // Noise-free, mid band: exact to 1e-4 bin (see known_tones).
        assert!(
            (r.result.unwrap_or(f64::NAN) - doppler).abs() < 1e-4,
            "{r:?}"
        );
        assert!(!r.sign_assumed);
    }
    // Real unsigned with an assumed negative sign.
    let mut e = est(&EstimatorConfig {
        assumed_sign: Sign::Negative,
        ..cfg(SamplingMode::RealUnsigned, EstimatorKind::default())
    });
    real_tone(&mut b, 123.4, 100.0, 0.0, 0.0, &mut rng);
    let r = e.estimate_real_f32(&b);
    assert!((r.result.unwrap_or(f64::NAN) + 123.4).abs() < 1e-4, "{r:?}");
    assert!(r.sign_assumed);
    // I/Q: negative frequencies come out negative.
    let mut e = est(&cfg(iq(), EstimatorKind::default()));
    let mut c = vec![0f32; 2 * N];
    complex_tone(&mut c, -77.7, 100.0, 0.0, 0.0, &mut rng);
    assert!((e.estimate_iq_f32(&c).result.unwrap_or(f64::NAN) + 77.7).abs() < 1e-4);
}

#[test]
fn i16_input_matches_f32_input() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut b = vec![0f32; N];
    real_tone(&mut b, 210.3, 8000.0, 1.0, 300.0, &mut rng);
    let q: Vec<i16> = b.iter().map(|v| v.round() as i16).collect();
    let qf: Vec<f32> = q.iter().map(|&v| v as f32).collect();
    let mut e = est(&cfg(unsigned(), EstimatorKind::default()));
    let a = e.estimate_real_i16(&q);
    let f = e.estimate_real_f32(&qf);
    // Same numbers in, same arithmetic: identical results.
    assert_eq!(a, f);
}

#[test]
fn iterator_input_matches_slice_input() {
    // N = 1000 is not a multiple of the DTFT row length (zero-padded rows) and K = 2
    // exercises the sub-block layout; the same values in give bit-identical results.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 1000;
    for real in [true, false] {
        let c = EstimatorConfig {
            n,
            fs_hz: n as f64,
            averaging_blocks: 2,
            ..cfg(
                if real { unsigned() } else { iq() },
                EstimatorKind::default(),
            )
        };
        let mut e = est(&c);
        let mut x = vec![0f32; 2 * n * if real { 1 } else { 2 }];
        let half = x.len() / 2;
        for blk in x.chunks_exact_mut(half) {
            if real {
                real_tone(blk, 210.3, 1000.0, 0.4, 30.0, &mut rng);
            } else {
                complex_tone(blk, -310.7, 1000.0, 0.4, 30.0, &mut rng);
            }
        }
        let (a, b) = if real {
            (
                e.estimate_real_f32(&x),
                e.estimate_real_iter(x.iter().copied()),
            )
        } else {
            let it = x
                .chunks_exact(2)
                .map(|v| num_complex::Complex::new(v[0], v[1]));
            (e.estimate_iq_f32(&x), e.estimate_iq_iter(it))
        };
        assert!(a.result.is_ok(), "{:?}", a.result);
        assert_eq!(a, b, "real = {real}");
        // Too short, too long (reported with the true length) and the wrong kind.
        let short = if real {
            e.estimate_real_iter(x[1..].iter().copied())
        } else {
            e.estimate_iq_iter(
                x[2..]
                    .chunks_exact(2)
                    .map(|v| num_complex::Complex::new(v[0], v[1])),
            )
        };
        expect_invalid(short.result, "wrong-length");
        let long = if real {
            e.estimate_real_iter(x.iter().copied().chain([0.0; 3]))
        } else {
            e.estimate_iq_iter(
                x.chunks_exact(2)
                    .map(|v| num_complex::Complex::new(v[0], v[1]))
                    .chain([num_complex::Complex::new(0.0, 0.0)]),
            )
        };
        let want = x.len() + if real { 3 } else { 2 };
        assert_eq!(
            long.result,
            Err(Invalid::WrongLength {
                got: want,
                expected: x.len()
            })
        );
        let other = if real {
            e.estimate_iq_iter([num_complex::Complex::new(1.0, 0.0)])
        } else {
            e.estimate_real_iter([1.0])
        };
        expect_invalid(other.result, "wrong-length");
    }
}

fn expect_invalid(r: Result<f64, Invalid>, code: &str) {
    match r {
        Err(w) => assert_eq!(w.code(), code, "got {w}"),
        Ok(f) => panic!("expected {code}, got {f} Hz"),
    }
}

#[test]
fn every_invalid_reason() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let gate = gated(unsigned());
    let mut e = est(&gate);
    let mut b = vec![0f32; N];

    // LowSnr: noise only.
    real_tone(&mut b, 100.0, 0.0, 0.0, 1.0, &mut rng);
    let r = e.estimate_real_f32(&b);
    expect_invalid(r.result, "low-snr");
    assert!(r.snr_db.is_some(), "low-SNR blocks still report their SNR");

    // Band [100, 300] bins: a tone 0.6 bin below it → OutsideBand; at the edge bin,
    // inside the band by 0.2 bin → AtBandEdge; well inside → valid.
    let banded = EstimatorConfig {
        band_hz: Some((100.0, 300.0)),
        ..gate.clone()
    };
    let mut eb = est(&banded);
    real_tone(&mut b, 99.4, 100.0, 0.0, 0.01, &mut rng);
    expect_invalid(eb.estimate_real_f32(&b).result, "outside-band");
    real_tone(&mut b, 100.2, 100.0, 0.0, 0.01, &mut rng);
    expect_invalid(eb.estimate_real_f32(&b).result, "at-band-edge");
    real_tone(&mut b, 150.2, 100.0, 0.0, 0.01, &mut rng);
    assert!(eb.estimate_real_f32(&b).result.is_ok());

    // Clipped: an i16 sine driven past full scale.
    let q: Vec<i16> = (0..N)
        .map(|i| {
            (40000.0 * (2.0 * PI * 50.3 * i as f64 / N as f64).sin()).clamp(-32768.0, 32767.0)
                as i16
        })
        .collect();
    let r = e.estimate_real_i16(&q);
    expect_invalid(r.result, "clipped");

    // Dropout: 300 samples lost (zeros; covers at least one whole segment of N/8 whatever
    // the alignment), and an all-zero block.
    real_tone(&mut b, 150.2, 100.0, 0.0, 0.5, &mut rng);
    b[300..600].iter_mut().for_each(|v| *v = 0.0);
    expect_invalid(e.estimate_real_f32(&b).result, "dropout");
    expect_invalid(e.estimate_real_f32(&vec![0.0; N]).result, "dropout");

    // NotANumber.
    real_tone(&mut b, 150.2, 100.0, 0.0, 0.5, &mut rng);
    b[17] = f32::NAN;
    expect_invalid(e.estimate_real_f32(&b).result, "not-a-number");

    // WrongLength: short block, and I/Q data given to a real estimator.
    expect_invalid(e.estimate_real_f32(&b[..N - 1]).result, "wrong-length");
    expect_invalid(e.estimate_iq_f32(&vec![0.0; 2 * N]).result, "wrong-length");
}

#[test]
fn no_false_dropout_or_clip_on_clean_tones_across_the_band() {
    let mut e = est(&gated(unsigned()));
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut b = vec![0f32; N];
    for f in [2.5, 5.0, 26.0, 255.5, 500.0, 509.5] {
        real_tone(&mut b, f, 20000.0, 0.4, 100.0, &mut rng);
        let r = e.estimate_real_f32(&b);
        assert!(r.result.is_ok(), "f={f}: {:?}", r.result);
    }
}

/// RMSE/√CRLB and mean error (bins) of the default estimator over `trials` blocks.
fn monte_carlo(
    dir: SamplingMode,
    nsnr_db: f64,
    trials: usize,
    mut f: impl FnMut(&mut ChaCha8Rng) -> f64,
) -> (f64, f64) {
    let real = dir.is_real();
    let mut e = est(&cfg(dir, EstimatorKind::default()));
    let mut rng = ChaCha8Rng::seed_from_u64(1234);
    let snr_db = nsnr_db - 10.0 * (N as f64).log10();
    let sigma = sigma_for_snr(1.0, snr_db, real);
    let snr = 10f64.powf(snr_db / 10.0);
    let crlb = crlb_var_hz2(N as f64, N, snr, real);
    let mut b = vec![0f32; if real { N } else { 2 * N }];
    let (mut se, mut s) = (0.0, 0.0);
    for _ in 0..trials {
        let ft = f(&mut rng);
        let ph = rng.random_range(0.0..2.0 * PI);
        let r = if real {
            real_tone(&mut b, ft, 1.0, ph, sigma, &mut rng);
            e.estimate_real_f32(&b)
        } else {
            complex_tone(&mut b, ft, 1.0, ph, sigma, &mut rng);
            e.estimate_iq_f32(&b)
        };
        let err = r.peak_hz.unwrap_or(f64::INFINITY) - ft;
        se += err * err;
        s += err;
    }
    ((se / trials as f64 / crlb).sqrt(), s / trials as f64)
}

#[test]
fn default_estimator_near_crlb_small_monte_carlo() {
    // 400 trials: the RMSE of 400 Gaussian errors has relative std ≈ 1/√800 = 3.5 %, so the
    // window [0.85, 1.15] around the ~1.0 measured in the bench is > 4σ wide, while the
    // Jacobsen (≈1.5) or any image-biased variant would fail it. Bias: std of the mean is
    // √CRLB/20 ≈ 0.0006 bin at 30 dB, against a 0.01-bin target.
    let cases: [(SamplingMode, f64, (f64, f64)); 4] = [
        (iq(), 30.0, (-500.0, 500.0)),
        (unsigned(), 30.0, (25.6, 486.4)),
        (unsigned(), 25.0, (25.6, 26.6)),   // 5 % of the band
        (unsigned(), 25.0, (485.4, 486.4)), // 95 %
    ];
    for (dir, nsnr, (lo, hi)) in cases {
        let (ratio, bias) = monte_carlo(dir, nsnr, 400, |r| r.random_range(lo..hi));
        assert!(
            (0.85..1.15).contains(&ratio),
            "{dir:?} {nsnr} dB [{lo},{hi}]: RMSE/√CRLB {ratio}"
        );
        assert!(
            bias.abs() < 0.01,
            "{dir:?} {nsnr} dB [{lo},{hi}]: bias {bias} bin"
        );
    }
}

#[test]
fn snr_estimate_and_sigma_track_the_truth() {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut e = est(&cfg(iq(), EstimatorKind::default()));
    let mut b = vec![0f32; 2 * N];
    let true_db = 0.0;
    let (mut s_db, mut s_sigma) = (0.0, 0.0);
    for _ in 0..50 {
        complex_tone(
            &mut b,
            123.4,
            1.0,
            0.0,
            sigma_for_snr(1.0, true_db, false),
            &mut rng,
        );
        let r = e.estimate_iq_f32(&b);
        s_db += r.snr_db.unwrap_or(f64::NAN);
        s_sigma += r.sigma_hz.unwrap_or(f64::NAN);
    }
    let crlb = crlb_var_complex_hz2(N as f64, N, 1.0).sqrt();
    // Noise variance from N = 1024 samples: ~3 % std per block, mean of 50 → 0.02 dB; 0.3 dB
    // leaves room for the small +1/(N·ρ) amplitude bias.
    assert!((s_db / 50.0 - true_db).abs() < 0.3, "snr {}", s_db / 50.0);
    assert!(
        (s_sigma / 50.0 / crlb - 1.0).abs() < 0.05,
        "sigma {} vs {crlb}",
        s_sigma / 50.0
    );
}

#[test]
fn averaging_k_blocks_shrinks_sigma() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let one = cfg(unsigned(), EstimatorKind::default());
    let four = EstimatorConfig {
        averaging_blocks: 4,
        ..one.clone()
    };
    let (mut e1, mut e4) = (est(&one), est(&four));
    let mut b = vec![0f32; 4 * N];
    real_tone(
        &mut b,
        4.0 * 180.3,
        1.0,
        0.0,
        sigma_for_snr(1.0, -5.0, true),
        &mut rng,
    );
    // The tone spans 4N samples at 4·180.3 cycles per 4N → 180.3 bins per block.
    let r1 = e1.estimate_real_f32(&b[..N]);
    let r4 = e4.estimate_real_f32(&b);
    assert!(
        e4.estimate_real_f32(&b[..N]).result.is_err(),
        "K·N samples required"
    );
    let (s1, s4) = (r1.sigma_hz.unwrap_or(0.0), r4.sigma_hz.unwrap_or(0.0));
    // σ ∝ 1/√K; SNR estimates of the blocks differ by a few %, hence 10 %.
    assert!((s1 / s4 - 2.0).abs() < 0.2, "σ1 {s1} σ4 {s4}");
    // 5 σ of the averaged estimate.
    assert!(
        (r4.result.unwrap_or(f64::NAN) - 180.3).abs() < 5.0 * s4,
        "{r4:?}"
    );
}

#[test]
fn config_errors_name_the_field() {
    let base = EstimatorConfig::default();
    let cases: Vec<(EstimatorConfig, &str)> = vec![
        (
            EstimatorConfig {
                n: 1000 + 1,
                ..base.clone()
            },
            "`n`",
        ),
        (
            EstimatorConfig {
                fs_hz: 0.0,
                ..base.clone()
            },
            "`fs_hz`",
        ),
        (
            EstimatorConfig {
                window: Window::Hann,
                ..base.clone()
            },
            "`window`",
        ),
        (
            EstimatorConfig {
                band_hz: Some((1e6, 6e6)),
                ..base.clone()
            },
            "`band_hz`",
        ),
        (
            EstimatorConfig {
                averaging_blocks: 0,
                ..base.clone()
            },
            "`averaging_blocks`",
        ),
        (
            EstimatorConfig {
                dropout_segments: 7,
                ..base.clone()
            },
            "`dropout_segments`",
        ),
        (
            EstimatorConfig {
                direction: SamplingMode::RealShift { shift_hz: 6e6 },
                ..base.clone()
            },
            "`direction.shift_hz`",
        ),
        (
            EstimatorConfig {
                estimator: EstimatorKind::AboutaniosMulgrew { iterations: 0 },
                ..base.clone()
            },
            "`estimator`",
        ),
    ];
    for (c, field) in cases {
        match BeamEstimator::new(&c) {
            Err(e) => assert!(e.to_string().contains(field), "{e} should name {field}"),
            Ok(_) => panic!("accepted bad config for {field}"),
        }
    }
}

#[test]
fn config_toml_round_trip_and_unknown_keys() {
    let text = r#"
fs_hz = 10e6
n = 1024
window = "rectangular"
estimator = { aboutanios-mulgrew = { iterations = 2 } }
direction = { real-shift = { shift_hz = 2.5e6 } }
band_hz = [0.3e6, 4.7e6]
averaging_blocks = 2
min_block_snr_db = 18.0
"#;
    let c: EstimatorConfig = toml::from_str(text).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.direction, SamplingMode::RealShift { shift_hz: 2.5e6 });
    assert_eq!(c.averaging_blocks, 2);
    assert!(c.validate().is_ok());
    let back: EstimatorConfig =
        toml::from_str(&toml::to_string(&c).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back, c);
    let bad = format!("{text}\nfs = 1.0\n");
    let err = toml::from_str::<EstimatorConfig>(&bad)
        .err()
        .map(|e| e.to_string());
    assert!(
        err.is_some_and(|e| e.contains("fs")),
        "unknown key must be rejected"
    );
}

#[test]
fn speckle_broadened_line_is_estimated_at_its_centre_with_averaging() {
    // A phase random walk of σ = 0.093 rad/sample gives a Lorentzian line of FWHM
    // N·σ²/(2π) ≈ 1.4 bins: the ~0.7 % broadening of a speckle signal at 200 bins.
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let k = 4;
    let c = EstimatorConfig {
        averaging_blocks: k,
        ..gated(unsigned())
    };
    let mut e = est(&c);
    let f0 = 200.3;
    let mut b = vec![0f32; k * N];
    let (mut sum, mut valid) = (0.0, 0usize);
    let trials = 40;
    for _ in 0..trials {
        let mut phase = rng.random_range(0.0..2.0 * PI);
        for (i, v) in b.iter_mut().enumerate() {
            let w: f64 = rng.sample(rand_distr::StandardNormal);
            phase += 0.093 * w;
            let noise: f64 = rng.sample(rand_distr::StandardNormal);
            *v = ((2.0 * PI * f0 * i as f64 / N as f64 + phase).cos() + 0.3 * noise) as f32;
        }
        if let Ok(f) = e.estimate_real_f32(&b).result {
            sum += f;
            valid += 1;
        }
    }
    // A broadened line is still a strong peak: no block may be rejected.
    assert_eq!(valid, trials, "speckle blocks rejected");
    // The line centre, not a side lobe: the mean over 40 estimates must be within 0.15 bin
    // (a tenth of the line width; the per-estimate scatter is ~0.3 bin, /√40 ≈ 0.05).
    let mean = sum / valid as f64;
    assert!((mean - f0).abs() < 0.15, "mean {mean} vs {f0}");
}

/// A Lorentzian line of FWHM `gamma` bins (Wiener phase walk) at `f0` bins, complex
/// amplitude 1, noise of total variance `s2`.
fn lorentzian_iq(f0: f64, gamma: f64, s2: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let step = (2.0 * PI * gamma / N as f64).sqrt();
    let mut ph = rng.random_range(0.0..2.0 * PI);
    let mut out = Vec::with_capacity(2 * N);
    for i in 0..N {
        let th = 2.0 * PI * f0 * i as f64 / N as f64 + ph;
        let (a, b): (f64, f64) = (
            rng.sample(rand_distr::StandardNormal),
            rng.sample(rand_distr::StandardNormal),
        );
        out.push((th.cos() + a * (s2 / 2.0).sqrt()) as f32);
        out.push((th.sin() + b * (s2 / 2.0).sqrt()) as f32);
        let w: f64 = rng.sample(rand_distr::StandardNormal);
        ph += step * w;
    }
    out
}

#[test]
fn a_broadened_line_is_signal_gated_on_its_integrated_power_with_an_honest_sigma() {
    // A 2.5-bin line at N·ρ = 23 dB: its power is spread, so the fitted tone holds ~5 dB
    // less than the line; the default 18 dB gate must judge the line, not the tone.
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let c = gated(iq());
    let mut e = est(&c);
    let s2 = 10f64.powf(-(23.0 - 10.0 * (N as f64).log10()) / 10.0);
    let trials = 400;
    let (mut valid, mut below_tone_gate, mut e2, mut sig2) = (0usize, 0usize, 0.0, 0.0);
    for _ in 0..trials {
        let f0 = 300.0 + rng.random::<f64>();
        let r = e.estimate_iq_f32(&lorentzian_iq(f0, 2.5, s2, &mut rng));
        if let (Ok(f), Some(s)) = (r.result, r.sigma_hz) {
            valid += 1;
            e2 += (f - f0).powi(2);
            sig2 += s * s;
            below_tone_gate += usize::from(r.block_snr_db.is_some_and(|b| b < 18.0));
        }
    }
    // After the first ~16 blocks (the width is smoothed before a line counts as wide) every
    // block must be valid: allow those 16 plus 1 %.
    assert!(
        valid >= trials - 16 - trials / 100,
        "{valid} of {trials} valid"
    );
    // The fitted tone alone would have failed the gate on many of them (≥ 20 %).
    assert!(
        below_tone_gate >= trials / 5,
        "{below_tone_gate} below the tone gate"
    );
    // σ is the scatter: RMSE / RMS σ within ±25 % (400 blocks: ±7 % statistical, the rest
    // for KAPPA's model of the centroid's scatter, measured 0.97 in filter_eval).
    let ratio = (e2 / sig2).sqrt();
    assert!((ratio - 1.0).abs() < 0.25, "RMSE / RMS σ = {ratio}");
    // The smoothed width reads the line: 2.5 bins within 20 %.
    let w = e.line_width_hz();
    assert!((w - 2.5).abs() < 0.5, "width {w} bins");
}

#[test]
fn broadened_lines_are_estimated_at_the_walk_bound() {
    // One block of a Wiener-phase line cannot tell its frequency better than the walk's
    // own mean-frequency scatter, Γ/(2π) bins²; the estimator reaches it from narrow to
    // wide lines. Before: 1.11× at Γ = 1 (the bin-wide guard threw away the walk's
    // estimate on 2.4 % of the blocks, where the periodogram was the one off) and 1.21× at
    // Γ = 6 (phase steps between 64-sample segments wrapped).
    for (gamma, seed) in [(1.0, 41), (6.0, 43)] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut e = est(&cfg(iq(), EstimatorKind::default()));
        let s2 = 1.0; // ρ = 0 dB per sample, N·ρ = 30 dB
        let trials = 2000;
        let (mut n_ok, mut e2) = (0usize, 0.0);
        for _ in 0..trials {
            let f0 = 200.0 + rng.random::<f64>();
            if let Ok(f) = e
                .estimate_iq_f32(&lorentzian_iq(f0, gamma, s2, &mut rng))
                .result
            {
                n_ok += 1;
                e2 += (f - f0).powi(2);
            }
        }
        assert!(n_ok >= trials - 20, "Γ = {gamma}: {n_ok} of {trials} valid");
        let ratio = (e2 / n_ok as f64).sqrt() / (gamma / (2.0 * PI)).sqrt();
        // 2000 blocks: the RMSE itself scatters by 1.6 % (1/√(2·2000)); 1.06 is 3.5 of
        // those above the bound (measured 1.00 and 1.01), below what either fault gave.
        assert!(
            ratio < 1.06,
            "Γ = {gamma} bins: RMSE / walk bound = {ratio:.3}"
        );
    }
}

/// `f − f0` wrapped into [−N/2, N/2): the error of an I/Q frequency, which is known mod fs.
fn wrapped_err(f: f64, f0: f64) -> f64 {
    let n = N as f64;
    (f - f0 + n / 2.0).rem_euclid(n) - n / 2.0
}

#[test]
fn iq_lines_at_the_wrap_of_half_fs_are_measured_across_it() {
    // I/Q without a band_hz: the band is the whole circle, so a line at ±fs/2 (which alias
    // to each other) is one line, measured across the wrap, never "at the band edge".
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let c = gated(iq());
    let half = N as f64 / 2.0;
    // Pure tones within 1 bin of +fs/2 (= −fs/2), N·ρ = 40 dB: within 0.01 bin (the CRLB
    // is ≈ 0.002 bin there, the AM estimator's bias < 0.001), reported in [−fs/2, fs/2).
    let mut e = est(&c);
    let s = sigma_for_snr(1.0, 40.0 - 10.0 * (N as f64).log10(), false);
    let mut b = vec![0f32; 2 * N];
    for f0 in [half - 0.9, half - 0.3, half, half + 0.2, half + 0.7] {
        complex_tone(&mut b, f0, 1.0, 0.3, s, &mut rng);
        let r = e.estimate_iq_f32(&b);
        let f = r
            .result
            .unwrap_or_else(|w| panic!("tone at {f0} bins: {w}"));
        assert!((-half..half).contains(&f), "{f} not wrapped");
        assert!(wrapped_err(f, f0).abs() < 0.01, "tone at {f0}: {f}");
    }
    // Broadened lines (2.5 bins, N·ρ = 23 dB) centred within a bin of the wrap: their
    // power lies on both sides of it. Every block after the width's ~16-block smoothing
    // is valid, and the mean error over 400 is below 0.1 bin (scatter ≈ 0.5 bin / √400 =
    // 0.025; a window cut at the band's ends would pull the centroid inward by bins).
    let mut e = est(&c);
    let s2 = 10f64.powf(-(23.0 - 10.0 * (N as f64).log10()) / 10.0);
    let (trials, mut valid, mut sum) = (400, 0usize, 0.0);
    for _ in 0..trials {
        let f0 = half + rng.random_range(-1.0..1.0);
        if let Ok(f) = e
            .estimate_iq_f32(&lorentzian_iq(f0, 2.5, s2, &mut rng))
            .result
        {
            valid += 1;
            sum += wrapped_err(f, f0);
        }
    }
    assert!(valid >= trials - 16 - trials / 100, "{valid} of {trials}");
    let bias = sum / valid as f64;
    assert!(bias.abs() < 0.1, "mean error {bias} bins");
}
