//! Three-bin sub-bin interpolators and the Cramér–Rao bounds they are measured against.
//!
//! Each interpolator takes the FFT bins X[k−1], X[k], X[k+1] around the coarse peak k (DFT
//! sign convention e^{−j2πkn/N}) and returns the offset δ ∈ (−½, ½) of the tone from bin k.

use num_complex::Complex64;
use std::f64::consts::PI;

use super::config::EstimatorKind;

/// Offset δ in bins from three bins `[X[k−1], X[k], X[k+1]]`, for the three-bin kinds.
/// Aboutanios–Mulgrew is not a three-bin estimator; given it, this falls back to Jacobsen
/// (used as its seed only in tests). The result may be non-finite on degenerate input
/// (all-zero bins); callers check.
pub fn three_bin_offset(kind: EstimatorKind, x: [Complex64; 3], n: usize) -> f64 {
    match kind {
        EstimatorKind::Quinn2 => quinn2(x),
        EstimatorKind::Macleod => macleod(x),
        EstimatorKind::Parabolic => parabolic_log(x),
        EstimatorKind::Jacobsen | EstimatorKind::AboutaniosMulgrew { .. } => jacobsen(x, n),
    }
}

/// Quinn's second estimator (Quinn 1997).
pub fn quinn2(x: [Complex64; 3]) -> f64 {
    fn tau(x: f64) -> f64 {
        let r = (2.0f64 / 3.0).sqrt();
        0.25 * (3.0 * x * x + 6.0 * x + 1.0).ln()
            - 6.0f64.sqrt() / 24.0 * ((x + 1.0 - r) / (x + 1.0 + r)).ln()
    }
    let ap = (x[2] / x[1]).re;
    let am = (x[0] / x[1]).re;
    let dp = -ap / (1.0 - ap);
    let dm = am / (1.0 - am);
    (dp + dm) / 2.0 + tau(dp * dp) - tau(dm * dm)
}

/// Macleod's three-point estimator (Macleod 1998).
pub fn macleod(x: [Complex64; 3]) -> f64 {
    let r = |c: Complex64| (c * x[1].conj()).re;
    let (rm, r0, rp) = (r(x[0]), r(x[1]), r(x[2]));
    let d = (rm - rp) / (2.0 * r0 + rm + rp);
    if d.abs() < 1e-12 {
        return d; // limit of the formula as d → 0
    }
    ((1.0 + 8.0 * d * d).sqrt() - 1.0) / (4.0 * d)
}

/// Jacobsen's estimator with Candan's (2011) bias correction tan(π/N)/(π/N).
pub fn jacobsen(x: [Complex64; 3], n: usize) -> f64 {
    let d = -((x[2] - x[0]) / (2.0 * x[1] - x[0] - x[2])).re;
    let c = PI / n as f64;
    d * c.tan() / c
}

/// Parabola through the log-magnitudes of the three bins (works with any window; biased
/// on an unwindowed spectrum).
pub(crate) fn parabolic_log(x: [Complex64; 3]) -> f64 {
    let tiny = 1e-300;
    let (a, b, c) = (
        x[0].norm().max(tiny).ln(),
        x[1].norm().max(tiny).ln(),
        x[2].norm().max(tiny).ln(),
    );
    0.5 * (a - c) / (a - 2.0 * b + c)
}

/// CRLB on the variance of a complex tone's frequency, in Hz², for per-sample SNR
/// ρ = A²/σ² (linear): 6 fs² / ((2π)² ρ N (N²−1)).
pub fn crlb_var_complex_hz2(fs_hz: f64, n: usize, rho: f64) -> f64 {
    let nf = n as f64;
    6.0 * fs_hz * fs_hz / ((2.0 * PI).powi(2) * rho * nf * (nf * nf - 1.0))
}

/// CRLB on the variance of a real tone's frequency, in Hz², for per-sample SNR
/// η = A²/(2σ²) (linear): 12 fs² / ((2π)² η N (N²−1)).
pub fn crlb_var_real_hz2(fs_hz: f64, n: usize, eta: f64) -> f64 {
    2.0 * crlb_var_complex_hz2(fs_hz, n, eta)
}

/// [`crlb_var_real_hz2`] for real input, [`crlb_var_complex_hz2`] otherwise.
pub fn crlb_var_hz2(fs_hz: f64, n: usize, snr: f64, real: bool) -> f64 {
    if real {
        crlb_var_real_hz2(fs_hz, n, snr)
    } else {
        crlb_var_complex_hz2(fs_hz, n, snr)
    }
}
