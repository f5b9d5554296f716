//! The 3-beam blocks and estimators the DSP throughput benches time (`dsp_throughput`,
//! `dsp_ratio`), so that both measure the same work: three beams of N = 1024 i16 samples,
//! tones at 11, 23 and 37 % of the sample rate, N·SNR as in the bench since issue 3.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tldv::dsp::{BeamEstimator, EstimatorConfig};
use tldv::head::sampling::SamplingMode;
use tldv::testkit::tones::{complex_tone, real_tone, sigma_for_snr};

/// Samples per beam and block.
pub const N: usize = 1024;

/// One block per beam: N real i16 samples each (`real`), else N interleaved I/Q pairs.
pub fn blocks(real: bool) -> Vec<Vec<i16>> {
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

/// The default estimator of one beam at 10 MS/s (real unsigned or I/Q sampling).
pub fn config(real: bool) -> EstimatorConfig {
    EstimatorConfig {
        fs_hz: 10e6,
        n: N,
        direction: if real {
            SamplingMode::RealUnsigned
        } else {
            SamplingMode::Iq
        },
        ..Default::default()
    }
}

/// Three default estimators, each checked to give a valid estimate of its beam's block (a
/// bench of rejected blocks would time the wrong path).
pub fn estimators(real: bool, data: &[Vec<i16>]) -> Vec<BeamEstimator> {
    let cfg = config(real);
    let mut beams: Vec<BeamEstimator> = (0..3)
        .map(|_| BeamEstimator::new(&cfg).unwrap_or_else(|e| panic!("default config: {e}")))
        .collect();
    for (e, d) in beams.iter_mut().zip(data) {
        let r = estimate(e, real, d);
        assert!(r.result.is_ok(), "bench block invalid: {:?}", r.result);
    }
    beams
}

/// One beam's estimate of `d`.
#[inline]
pub fn estimate(e: &mut BeamEstimator, real: bool, d: &[i16]) -> tldv::dsp::Estimate {
    if real {
        e.estimate_real_i16(d)
    } else {
        e.estimate_iq_i16(d)
    }
}
