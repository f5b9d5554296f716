//! Synthetic test tones in white Gaussian noise, shared by the tests, the accuracy bench and
//! anything else that needs a signal of known frequency and SNR.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

/// Fill `out` (length N) with `amp·cos(2π·f_bins·n/N + phase)` plus real Gaussian noise of
/// standard deviation `sigma`. Per-sample SNR η = amp²/(2σ²).
pub fn real_tone(
    out: &mut [f32],
    f_bins: f64,
    amp: f64,
    phase: f64,
    sigma: f64,
    rng: &mut impl Rng,
) {
    let n = out.len() as f64;
    for (i, o) in out.iter_mut().enumerate() {
        let w: f64 = StandardNormal.sample(rng);
        *o = (amp * (2.0 * PI * f_bins * i as f64 / n + phase).cos() + sigma * w) as f32;
    }
}

/// Fill `out` (length 2N, interleaved I, Q) with `amp·e^{j(2π·f_bins·n/N + phase)}` plus
/// circular complex Gaussian noise of total variance `sigma²` (σ²/2 per component).
/// Per-sample SNR ρ = amp²/σ².
pub fn complex_tone(
    out: &mut [f32],
    f_bins: f64,
    amp: f64,
    phase: f64,
    sigma: f64,
    rng: &mut impl Rng,
) {
    let n = (out.len() / 2) as f64;
    let s = sigma / 2f64.sqrt();
    for (i, o) in out.chunks_exact_mut(2).enumerate() {
        let ph = 2.0 * PI * f_bins * i as f64 / n + phase;
        let wi: f64 = StandardNormal.sample(rng);
        let wq: f64 = StandardNormal.sample(rng);
        o[0] = (amp * ph.cos() + s * wi) as f32;
        o[1] = (amp * ph.sin() + s * wq) as f32;
    }
}

/// Noise σ giving per-sample SNR `snr_db` for amplitude `amp` (real: η = A²/(2σ²);
/// complex: ρ = A²/σ²).
pub fn sigma_for_snr(amp: f64, snr_db: f64, real: bool) -> f64 {
    let snr = 10f64.powf(snr_db / 10.0);
    if real {
        amp / (2.0 * snr).sqrt()
    } else {
        amp / snr.sqrt()
    }
}
