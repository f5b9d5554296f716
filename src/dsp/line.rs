//! Broadened spectral lines (speckle): the line's width from the lag correlation of the
//! samples, and its integrated power and centroid over the averaged spectrum.
//!
//! A speckle signal is a tone whose phase walks (Wiener phase noise): its line is a
//! Lorentzian of FWHM Γ, and the walk's variance grows as 2πΓ per unit time, which the
//! phase steps between segments of the block show (see [`width_from_sums`]). A line wider than a bin spreads its power over several bins: the peak bin's SNR
//! understates it, so the validity gate of a wide line uses the power integrated over the
//! line, and its frequency is the power centroid of the line rather than the peak of one
//! realisation's periodogram.
//!
//! Everything here works on buffers the estimator owns; nothing allocates.

use num_complex::Complex64;

use super::simd::{lane_sum, LANES};

/// Most segments a block is cut into for the width: the phase of each segment's demodulated
/// sum follows the line's phase walk; 16 segments of 64 samples at N = 1024.
pub const SEGMENTS: usize = 16;

/// Most segments [`gls_offset`] takes: a line wider than [`GLS_FINE_BINS`] is cut into
/// 32 segments of 32 samples at N = 1024 (the DTFT's rows), so that the walk within one
/// segment stays well below a radian.
pub const GLS_SEGMENTS: usize = 32;

/// Smoothed line width (bins) above which the walk-weighted offset uses segments of half
/// the width's length: at 64 samples and Γ = 4 bins a step between segments walks by
/// 1.0 rad RMS and wraps often enough to cost 7 % (at 6 bins, 25 %) over the walk's bound.
pub const GLS_FINE_BINS: f64 = 1.5;

/// The frequency error variance of one block of a Lorentzian line of FWHM Γ bins, in bins²,
/// is `KAPPA · Γ` (for Γ·T small this is the least-squares slope of a Wiener phase,
/// 3/(5π) ≈ 0.19; the value used is the one measured with the estimator in
/// `cargo bench --bench filter_eval`, see docs/performance.md).
pub const KAPPA: f64 = 0.19;

/// Segments a block of `n` samples is cut into for the width, and their length.
pub fn segments(n: usize) -> (usize, usize) {
    let segs = SEGMENTS.min(n / 8).max(3);
    (segs, n / segs)
}

/// The demodulated segment sums [`width_bins`] needs, computed directly from the samples
/// (f64): `c[s] = Σ x[n] e^{-j2πνn/N}` over segment s. The estimator takes them from the
/// DTFT's row sums instead ([`super::Dtft::segment_sums`]) when segments are whole rows.
/// `c` holds the first `c.len()` segments (at most [`segments`]`(n).0`).
pub fn segment_sums(x: &[f32], n: usize, real: bool, nu: f64, c: &mut [Complex64]) {
    let (segs, l) = segments(n);
    let omega = 2.0 * std::f64::consts::PI * nu / n as f64;
    let step = Complex64::from_polar(1.0, -omega);
    for (s, cs) in c.iter_mut().enumerate().take(segs) {
        let mut w = Complex64::from_polar(1.0, -omega * (s * l) as f64);
        let mut acc = Complex64::new(0.0, 0.0);
        if real {
            for &v in &x[s * l..(s + 1) * l] {
                acc += w * f64::from(v);
                w *= step;
            }
        } else {
            for v in x[2 * s * l..2 * (s + 1) * l].as_chunks::<2>().0 {
                acc += w * Complex64::new(f64::from(v[0]), f64::from(v[1]));
                w *= step;
            }
        }
        *cs = acc;
    }
}

/// Line width estimate (FWHM, bins of N) of one block of `n` samples held in `x` (real, or
/// interleaved I/Q), whose line lies at `nu` bins, with per-sample noise variance `noise`
/// (total complex variance for I/Q, the real variance for real input): [`segment_sums`]
/// then [`width_from_sums`] (the reference the estimator's path is tested against).
#[cfg(test)]
pub fn width_bins(x: &[f32], n: usize, real: bool, nu: f64, noise: f64) -> (f64, f64) {
    let mut c = [Complex64::new(0.0, 0.0); SEGMENTS];
    let c = &mut c[..segments(n).0];
    segment_sums(x, n, real, nu, c);
    width_from_sums(c, n, noise)
}

/// Line width (FWHM, bins of N) from the demodulated sums `c` of consecutive segments of
/// L = n / c.len() samples of one block of `n` (see [`segments`]).
///
/// The phase differences Δ of consecutive segment sums scatter, about their mean (the
/// residual frequency: the demodulation need not be at the line's exact frequency), with
/// variance (2/3)·D·L + (the two segments' phase noise), where D = 2πΓ/N is the phase-walk
/// variance per sample of a line of FWHM Γ bins. The noise term of segment s is L·σ²/(2·P_s)
/// with P_s its signal power, so Γ = (var Δ − noise)·3/(2L)·N/(2π).
///
/// Returns the width and its noise variance (bins²; the variance of a sample variance of
/// S−1 values, 2/(S−2) of its square, without the width's own share). Unclamped: noise
/// makes it scatter about the true width (and below zero for a pure tone), so averages
/// over blocks stay unbiased; clamp before display.
#[inline(always)]
pub fn width_from_sums(c: &[Complex64], n: usize, noise: f64) -> (f64, f64) {
    let segs = c.len();
    if segs < 3 {
        return (f64::NAN, f64::NAN);
    }
    let l = n / segs;
    // Mean phase step (the residual frequency), then the scatter about it.
    let mean: Complex64 = c.windows(2).map(|p| p[1] * p[0].conj()).sum();
    if mean.norm().is_nan() || mean.norm() <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let rot = (mean / mean.norm()).conj();
    let lf = l as f64;
    let floor = lf * noise;
    let (mut var, mut nv) = (0.0, 0.0);
    let seg_noise = |p: &Complex64| {
        // Phase variance of a segment sum: (L σ²/2) / signal power; a segment with less
        // signal than noise has no usable phase (uniform phase: π²/3).
        let sig = p.norm_sqr() - floor;
        if sig > floor {
            floor / (2.0 * sig)
        } else {
            std::f64::consts::PI.powi(2) / 3.0
        }
    };
    // The steps' phases, all at once: the atan2 below is branch-free, so the loop over
    // them vectorises (one at a time, its dependent polynomial was most of the width).
    // (More segments than that, which the estimator never uses: one at a time.)
    if segs <= SEGMENTS {
        let (mut zy, mut zx) = ([0.0f64; SEGMENTS], [0.0f64; SEGMENTS]);
        for ((y, x), p) in zy.iter_mut().zip(zx.iter_mut()).zip(c.windows(2)) {
            let z = p[1] * p[0].conj() * rot;
            (*y, *x) = (z.im, z.re);
        }
        let mut d = [0.0f64; SEGMENTS];
        for ((d, &y), &x) in d.iter_mut().zip(&zy).zip(&zx) {
            *d = atan2(y, x);
        }
        for d in &d[..segs - 1] {
            var += d * d;
        }
    } else {
        for p in c.windows(2) {
            let z = p[1] * p[0].conj() * rot;
            let d = atan2(z.im, z.re);
            var += d * d;
        }
    }
    // Each step takes the phase noise of both its segments: the inner ones count twice.
    for (s, p) in c.iter().enumerate() {
        let weight = if s == 0 || s + 1 == segs { 1.0 } else { 2.0 };
        nv += weight * seg_noise(p);
    }
    let k = (segs - 1) as f64;
    // One degree of freedom goes to the mean.
    let v = var / (k - 1.0);
    let noise_part = nv / k;
    // Phase noise above 0.5 rad² per step (segment SNR below ≈ 0 dB): not measurable.
    if noise_part.is_nan() || noise_part >= 0.5 {
        return (f64::NAN, f64::NAN);
    }
    let scale = 3.0 / (2.0 * lf) * n as f64 / (2.0 * std::f64::consts::PI);
    let g = (v - noise_part) * scale;
    (g, 2.0 / (k - 1.0) * (noise_part * scale).powi(2))
}

/// The frequency offset of a broadened line from the demodulation frequency of its segment
/// sums `c` (segments of equal length over a block of `n` samples), by generalised least
/// squares over the phase steps between segments: bins, and its variance (bins²).
///
/// A Lorentzian line of FWHM Γ bins is a tone whose phase walks (Wiener): the steps
/// between segment phases are the offset plus the walk (q = 2π·Γ·L/N rad² per segment of L
/// samples; averaged over a segment, so a step has 2q/3 of variance and neighbours share
/// q/6) plus each segment's phase noise (`r_s`, from its power over `noise`, the noise
/// power per sample, as [`width_from_sums`]). The weights of the steps follow from that
/// covariance (a tridiagonal system): for a walk they tend to equal weights (the endpoint
/// difference, the least variance the walk allows, Γ/(2π) bins² per block), for noise to
/// those of a least-squares phase slope. `None` when a segment has no usable phase, the
/// covariance is not positive definite, or there are fewer than 3 or more than
/// [`GLS_SEGMENTS`] segments.
pub fn gls_offset(c: &[Complex64], n: usize, noise: f64, gamma_bins: f64) -> Option<(f64, f64)> {
    let segs = c.len();
    if !(3..=GLS_SEGMENTS).contains(&segs) || !gamma_bins.is_finite() || gamma_bins < 0.0 {
        return None;
    }
    let l = n / segs;
    let floor = l as f64 * noise;
    let mean: Complex64 = c.windows(2).map(|p| p[1] * p[0].conj()).sum();
    if mean.norm().is_nan() || mean.norm() <= 0.0 {
        return None;
    }
    let rot = (mean / mean.norm()).conj();
    let base = atan2(mean.im, mean.re);
    let mut r = [0.0f64; GLS_SEGMENTS];
    for (rs, p) in r.iter_mut().zip(c) {
        let sig = p.norm_sqr() - floor;
        if sig.is_nan() || sig <= floor {
            return None;
        }
        *rs = floor / (2.0 * sig);
    }
    let q = 2.0 * std::f64::consts::PI * gamma_bins * l as f64 / n as f64;
    let k = segs - 1;
    let mut d = [0.0f64; GLS_SEGMENTS];
    for (ds, p) in d.iter_mut().zip(c.windows(2)) {
        let z = p[1] * p[0].conj() * rot;
        *ds = base + atan2(z.im, z.re);
    }
    // C y = 1 by the Thomas algorithm: diag 2q/3 + r_s + r_{s+1}, off q/6 − r_{s+1}.
    let diag = |s: usize| 2.0 * q / 3.0 + r[s] + r[s + 1];
    let off = |s: usize| q / 6.0 - r[s + 1];
    let (mut cp, mut dp) = ([0.0f64; GLS_SEGMENTS], [0.0f64; GLS_SEGMENTS]);
    let mut piv = diag(0);
    if piv.is_nan() || piv <= 0.0 {
        return None;
    }
    cp[0] = off(0) / piv;
    dp[0] = 1.0 / piv;
    for s in 1..k {
        piv = diag(s) - off(s - 1) * cp[s - 1];
        if piv.is_nan() || piv <= 0.0 {
            return None;
        }
        cp[s] = if s + 1 < k { off(s) / piv } else { 0.0 };
        dp[s] = (1.0 - off(s - 1) * dp[s - 1]) / piv;
    }
    let mut y = [0.0f64; GLS_SEGMENTS];
    y[k - 1] = dp[k - 1];
    for s in (0..k - 1).rev() {
        y[s] = dp[s] - cp[s] * y[s + 1];
    }
    let w: f64 = y[..k].iter().sum();
    if w.is_nan() || w <= 0.0 {
        return None;
    }
    let est = y[..k].iter().zip(&d[..k]).map(|(a, b)| a * b).sum::<f64>() / w;
    let scale = n as f64 / (2.0 * std::f64::consts::PI * l as f64);
    Some((est * scale, scale * scale / w))
}

/// atan2(y, x) in (−π, π], within 1e-10 rad of `f64::atan2` (tested), without a libm call:
/// the width takes 15 per block, and libm's correctly rounded one cost as much as the rest
/// of the width. Octant reduction to |u| ≤ tan(π/8), then the odd Taylor series of atan to
/// u²³ (remainder < tan(π/8)²⁵/25 ≈ 1e-11). Without branches (every value is computed and
/// the results selected), so that a loop of them vectorises. Signed zeros as `f64::atan2`;
/// NaN in, NaN out, except atan2(NaN, ±0) = ±0 (callers check their sums for NaN first).
#[inline(always)]
fn atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let steep = ay > ax;
    let mn = if steep { ax } else { ay };
    let mx = if steep { ay } else { ax };
    let zero = mx == 0.0;
    let q = mn / mx;
    let t = if zero { 0.0 } else { q };
    let big = t > 0.414_213_562_373_095_1;
    let v = (t - 1.0) / (t + 1.0);
    let u = if big { v } else { t };
    let base = if big { FRAC_PI_4 } else { 0.0 };
    let u2 = u * u;
    let mut p = 0.0;
    for k in (0..12).rev() {
        let c = if k % 2 == 0 { 1.0 } else { -1.0 } / f64::from(2 * k + 1);
        p = p * u2 + c;
    }
    let r = base + u * p;
    let r = if steep { FRAC_PI_2 - r } else { r };
    // atan2(±0, x): 0 or π by the sign of x, −0 included.
    let neg = if zero { x.is_sign_negative() } else { x < 0.0 };
    let r = if neg { PI - r } else { r };
    r.copysign(y)
}

/// The line in the averaged band power `p` (one value per band bin) around index `peak`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinePower {
    /// Noise power per bin (mean of the band outside the line window).
    pub noise: f64,
    /// Power of the line above the noise, summed over the window.
    pub line: f64,
    /// Power-weighted centroid of the line, as a fractional index into `p`.
    pub centroid: f64,
}

/// Integrated line power and centroid over `peak ± half` bins of `p`.
/// `noise` is the noise power per bin ([`noise_floor`]). With `circular` (an I/Q band that is
/// the whole circle, −fs/2 .. fs/2), the window wraps around the ends of `p` and the centroid
/// may lie below 0 or at/above `p.len()` (the caller wraps it); otherwise the window is cut
/// at the ends.
#[inline(always)]
pub fn line_power(p: &[f32], peak: usize, half: usize, noise: f64, circular: bool) -> LinePower {
    let (mut w, mut wk) = (0.0, 0.0);
    for (k, v) in window(p, peak, half, circular) {
        let e = f64::from(v) - noise;
        w += e;
        wk += e * k as f64;
    }
    LinePower {
        noise,
        line: w,
        centroid: if w > 0.0 { wk / w } else { peak as f64 },
    }
}

/// Noise power per bin: the mean of `p` outside `peak ± half` (0 if nothing is outside);
/// `circular` as in [`line_power`]. The bins outside are one or two runs of `p`, summed in
/// f32 lanes (vectorises).
#[inline(always)]
pub fn noise_floor(p: &[f32], peak: usize, half: usize, circular: bool) -> f64 {
    let len = p.len() as i64;
    let (lo, hi) = bounds(p.len(), peak, half, circular);
    let (a, b) = if lo < 0 {
        (&p[(hi + 1) as usize..(lo + len) as usize], &p[..0])
    } else if hi >= len {
        (&p[(hi - len + 1) as usize..lo as usize], &p[..0])
    } else {
        (&p[..lo as usize], &p[(hi + 1) as usize..])
    };
    let outside = a.len() + b.len();
    if outside == 0 {
        return 0.0;
    }
    ((sum(a) + sum(b)) / outside as f64).max(0.0)
}

/// First and last (unwrapped) index of `peak ± half` over `len` bins, as [`window`] walks
/// them: lo > −len and hi < 2·len when `circular`, else 0 ≤ lo ≤ hi < len.
fn bounds(len: usize, peak: usize, half: usize, circular: bool) -> (i64, i64) {
    let len = len as i64;
    let (peak, half) = (peak as i64, half as i64);
    if circular {
        // At most len bins, centred on the peak.
        let half = half.min((len - 1) / 2);
        (peak - half, peak + half)
    } else {
        ((peak - half).max(0), (peak + half).min(len - 1))
    }
}

/// The bins of `peak ± half` as (unwrapped index, power): each bin at most once; wrapped
/// around the ends of `p` when `circular`, else cut at them.
fn window(
    p: &[f32],
    peak: usize,
    half: usize,
    circular: bool,
) -> impl Iterator<Item = (i64, f32)> + '_ {
    let len = p.len() as i64;
    let (lo, hi) = bounds(p.len(), peak, half, circular);
    // lo > −len and hi < 2·len: one conditional step wraps an index (`rem_euclid` here
    // was an integer division per bin, ~10 % of the pipeline's time at ±32 bins).
    (lo..=hi).map(move |k| {
        let i = if k < 0 {
            k + len
        } else if k >= len {
            k - len
        } else {
            k
        };
        (k, p[i as usize])
    })
}

#[inline(always)]
fn sum(p: &[f32]) -> f64 {
    let (chunks, rest) = p.as_chunks::<LANES>();
    lane_sum(chunks, |a, v| a + v) + rest.iter().map(|&v| f64::from(v)).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    /// A Wiener-phase tone of FWHM `gamma` bins at `nu` bins plus noise of variance `s2`.
    fn speckle(
        n: usize,
        nu: f64,
        gamma: f64,
        s2: f64,
        real: bool,
        rng: &mut ChaCha8Rng,
    ) -> Vec<f32> {
        // Phase increment variance 2π·Γ/N per sample gives FWHM Γ bins.
        let step = (2.0 * PI * gamma / n as f64).sqrt();
        let mut ph: f64 = rng.random_range(0.0..2.0 * PI);
        let mut out = Vec::new();
        for i in 0..n {
            let w: f64 = rng.sample(rand_distr::StandardNormal);
            let (a, b): (f64, f64) = (
                rng.sample(rand_distr::StandardNormal),
                rng.sample(rand_distr::StandardNormal),
            );
            let th = 2.0 * PI * nu * i as f64 / n as f64 + ph;
            if real {
                out.push((th.cos() * 2f64.sqrt() + a * s2.sqrt()) as f32);
            } else {
                out.push((th.cos() + a * (s2 / 2.0).sqrt()) as f32);
                out.push((th.sin() + b * (s2 / 2.0).sqrt()) as f32);
            }
            ph += step * w;
        }
        out
    }

    #[test]
    fn width_follows_the_phase_walk() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 1024;
        for real in [false, true] {
            for gamma in [0.0, 0.5, 2.0] {
                let trials = 200;
                let mut acc = 0.0;
                for _ in 0..trials {
                    let x = speckle(n, 200.3, gamma, 0.5, real, &mut rng);
                    acc += width_bins(&x, n, real, 200.3, 0.5).0;
                }
                let got = acc / trials as f64;
                // Mean of 200 blocks at per-sample SNR 3 dB: per-block scatter ≈ 0.1 bin,
                // so ±0.05 bin plus 10 % of Γ for the finite-block bias of the lag ratio.
                assert!(
                    (got - gamma).abs() < 0.05 + 0.1 * gamma,
                    "real {real}, Γ {gamma}: mean estimate {got}"
                );
            }
        }
    }

    /// The walk-weighted offset: on Wiener lines of 0.5 and 2 bins (complex, 3 dB per
    /// sample), demodulated 0.2 bin off the tone, its mean is that 0.2 bin and its scatter
    /// is the bound Γ/(2π) (plus the noise's share) within 15 %, and it says so: RMSE over
    /// the σ it gives within 0.85–1.15 (1000 blocks: the RMS of 1000 is within ±5 % at 2σ).
    /// A block of noise alone has no usable phase.
    #[test]
    fn the_walk_weighted_offset_reaches_the_walk_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (n, nu) = (1024, 200.3);
        for gamma in [0.5, 2.0] {
            let (mut e2, mut v, mut e1) = (0.0, 0.0, 0.0);
            let trials = 1000;
            for _ in 0..trials {
                let x = speckle(n, nu, gamma, 0.5, false, &mut rng);
                let mut c = [Complex64::new(0.0, 0.0); SEGMENTS];
                segment_sums(&x, n, false, nu - 0.2, &mut c);
                let (off, var) = gls_offset(&c, n, 0.5, gamma).unwrap();
                e1 += off - 0.2;
                e2 += (off - 0.2).powi(2);
                v += var;
            }
            let k = trials as f64;
            let (rmse, sig) = ((e2 / k).sqrt(), (v / k).sqrt());
            let bound = (gamma / (2.0 * PI)).sqrt();
            assert!((e1 / k).abs() < 0.1 * bound, "Γ {gamma}: bias {}", e1 / k);
            assert!(
                rmse < 1.15 * bound.hypot(0.02),
                "Γ {gamma}: RMSE {rmse}, bound {bound}"
            );
            assert!(
                (0.85..1.15).contains(&(rmse / sig)),
                "Γ {gamma}: RMSE {rmse}, σ {sig}"
            );
        }
        let noise: Vec<f32> = (0..2 * n)
            .map(|_| rng.sample::<f64, _>(rand_distr::StandardNormal) as f32)
            .collect();
        let mut c = [Complex64::new(0.0, 0.0); SEGMENTS];
        segment_sums(&noise, n, false, nu, &mut c);
        assert!(gls_offset(&c, n, 1.0, 1.0).is_none());
    }

    #[test]
    fn atan2_matches_std() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut worst: f64 = 0.0;
        for i in 0..200_000 {
            // Every octant, small and large magnitudes, and the axes and diagonals exactly.
            let (y, x) = match i % 4 {
                0 => (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)),
                1 => (rng.random_range(-1e-6..1e-6), rng.random_range(-1e3..1e3)),
                2 => {
                    let a: f64 = rng.random_range(-PI..PI);
                    (a.sin(), a.cos())
                }
                _ => {
                    let k = f64::from(i % 16) * PI / 8.0 - PI;
                    (k.sin(), k.cos())
                }
            };
            let (got, want) = (atan2(y, x), y.atan2(x));
            // The branch cut: ±π are the same angle.
            let e = (got - want).abs().min(2.0 * PI - (got - want).abs());
            worst = worst.max(e);
        }
        // The series remainder is 1e-11; the rest is rounding of a dozen f64 operations.
        assert!(worst < 1e-10, "worst error {worst:e} rad");
        // Signed zeros: the same bits as std (±0, or ±π by the sign of x).
        for (y, x) in [
            (0.0, 0.0),
            (-0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (0.0, -1.0),
        ] {
            assert_eq!(atan2(y, x).to_bits(), y.atan2(x).to_bits(), "({y}, {x})");
        }
        for (y, x) in [(f64::NAN, 1.0), (1.0, f64::NAN), (0.0, f64::NAN)] {
            assert!(atan2(y, x).is_nan(), "({y}, {x})");
        }
        // The one exception, as documented (x = 0 is taken as the zero vector first).
        assert_eq!(atan2(f64::NAN, 0.0).abs(), 0.0);
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, -1.0), PI);
        assert_eq!(atan2(-1.0, 0.0), -PI / 2.0);
        assert!(atan2(f64::NAN, 1.0).is_nan() && atan2(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn line_power_integrates_a_spread_line() {
        // Flat noise 1 per bin over 200 bins, a line of 100 spread over 5 bins at 50..=54.
        let mut p = vec![1.0f32; 200];
        for (j, v) in [10.0f32, 20.0, 40.0, 20.0, 10.0].iter().enumerate() {
            p[50 + j] += v;
        }
        let l = line_power(&p, 52, 4, noise_floor(&p, 52, 4, false), false);
        // Exact arithmetic on small integers in f32/f64: 1e-9 is round-off.
        assert!((l.noise - 1.0).abs() < 1e-9, "{l:?}");
        assert!((l.line - 100.0).abs() < 1e-6, "{l:?}");
        assert!((l.centroid - 52.0).abs() < 1e-9, "{l:?}");
        // A window clipped at the band edge, away from the line, finds none: its bins are
        // at the noise floor (1 + 100/194 counting the line as noise), so ≤ 0.
        let e = line_power(&p, 1, 4, noise_floor(&p, 1, 4, false), false);
        assert!(e.line <= 0.0, "{e:?}");
    }

    #[test]
    fn a_circular_band_measures_a_line_across_its_wrap() {
        // The same line, but split over the ends of the band: 198, 199 | 0, 1, 2.
        let mut p = vec![1.0f32; 200];
        for (j, v) in [10.0f32, 20.0, 40.0, 20.0, 10.0].iter().enumerate() {
            p[(198 + j) % 200] += v;
        }
        let noise = noise_floor(&p, 0, 4, true);
        let l = line_power(&p, 0, 4, noise, true);
        // As above: round-off only. The centroid is index 0 (the window is −4 ..= 4).
        assert!((noise - 1.0).abs() < 1e-9, "{l:?}");
        assert!((l.line - 100.0).abs() < 1e-6, "{l:?}");
        assert!(l.centroid.abs() < 1e-9, "{l:?}");
        // Cut at the ends instead, the line loses two bins and the centroid moves inward.
        let cut = line_power(&p, 0, 4, noise_floor(&p, 0, 4, false), false);
        assert!(cut.line < 80.0 && cut.centroid > 0.5, "{cut:?}");
    }
}
