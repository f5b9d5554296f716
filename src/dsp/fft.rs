//! The real-input FFT of the estimator: rustfft's complex FFT of N/2 points on the samples
//! taken as pairs (x[2m], x[2m+1]), then the split of that spectrum Z into the N/2 + 1 bins
//! of the real one, X[k] = ½(Z[k] + Z*[M−k]) − ½j·e^{−j2πk/N}(Z[k] − Z*[M−k]), M = N/2.
//!
//! It is what `realfft`'s `RealToComplexEven` computes, the same operations in the same
//! order (so the same bits, tested), with two differences that matter for speed: the split
//! runs over [`LANES`] bins at a time on planar lanes, so that it vectorises (`realfft`'s
//! loop is scalar and took as long as the complex FFT before it), and the complex FFT reads
//! the samples where they lie (immutable input), so there is no copy into an input buffer.

use num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use std::f64::consts::PI;
use std::sync::Arc;

/// Bins of one group of the split (one AVX register of f32, two SSE registers).
const LANES: usize = 8;

/// A forward FFT of `n` real samples (n even), planned once.
pub(crate) struct RealFft {
    /// The complex FFT of n/2 points.
    inner: Arc<dyn Fft<f32>>,
    /// ½·e^{−j2πk/n} for k = 1 .. (the pairs of the split), re and im planar, rounded to
    /// f32 as `realfft` rounds its twiddles.
    tw_re: Vec<f32>,
    tw_im: Vec<f32>,
}

impl RealFft {
    /// Plan the FFT of `n` real samples (`n` even, at least 4) with `planner`.
    pub(crate) fn new(n: usize, planner: &mut FftPlanner<f32>) -> Self {
        let m = n / 2;
        let pairs = m.saturating_sub(1) / 2;
        let (tw_re, tw_im) = (1..=pairs)
            .map(|k| {
                let angle = -2.0 * PI / n as f64 * k as f64;
                (angle.cos() as f32 * 0.5, angle.sin() as f32 * 0.5)
            })
            .unzip();
        RealFft {
            inner: planner.plan_fft_forward(m),
            tw_re,
            tw_im,
        }
    }

    /// Scratch values [`RealFft::process`] needs.
    pub(crate) fn scratch_len(&self) -> usize {
        self.inner.get_immutable_scratch_len()
    }

    /// The n/2 + 1 bins X[0 ..= n/2] of the real samples given as pairs (`input`: n/2
    /// values x[2m] + j·x[2m+1]) into `out` (n/2 + 1 values). The split is
    /// `#[inline(always)]`: run inside a [`super::simd::Kernel`], it is compiled for the
    /// best instruction set.
    #[inline(always)]
    pub(crate) fn process(
        &self,
        input: &[Complex<f32>],
        out: &mut [Complex<f32>],
        scratch: &mut [Complex<f32>],
    ) {
        let m = input.len();
        self.inner
            .process_immutable_with_scratch(input, &mut out[..m], scratch);
        split(out, &self.tw_re, &self.tw_im);
    }
}

/// The split of one pair of bins k, M − k from Z[k] (`l`) and Z[M−k] (`r`) with the twiddle
/// ½·e^{−j2πk/N} = (`twr`, `twi`): X[k] and X[M−k], as `realfft` forms them.
#[inline(always)]
fn pair(l: (f32, f32), r: (f32, f32), twr: f32, twi: f32) -> [(f32, f32); 2] {
    let (sr, si) = (l.0 + r.0, l.1 + r.1);
    let (dr, di) = (l.0 - r.0, l.1 - r.1);
    let out_re = si * twr + dr * twi;
    let out_im = si * twi - dr * twr;
    let (hs, hd) = (0.5 * sr, 0.5 * di);
    [(hs + out_re, hd + out_im), (hs - out_re, out_im - hd)]
}

/// In place: `z[..M]` (the complex FFT of the pairs) → X[0 ..= M] in `z` (M + 1 values).
#[inline(always)]
fn split(z: &mut [Complex<f32>], tw_re: &[f32], tw_im: &[f32]) {
    let m = z.len() - 1;
    if m == 0 {
        return;
    }
    let z0 = z[0];
    z[0] = Complex::new(z0.re + z0.im, 0.0);
    z[m] = Complex::new(z0.re - z0.im, 0.0);
    let pairs = (m - 1) / 2;
    if m.is_multiple_of(2) {
        // The middle bin pairs with itself: X[M/2] = Z*[M/2].
        z[m / 2].im = -z[m / 2].im;
    }
    let (left, rest) = z[1..].split_at_mut(pairs);
    let end = rest.len() - 1;
    let right = &mut rest[end - pairs..end];
    let (tw_re, tw_im) = (&tw_re[..pairs], &tw_im[..pairs]);
    // Groups of LANES: left[8j + i] pairs with right[pairs − 1 − 8j − i], the i-th value
    // from the end of the j-th group from the end of `right`.
    let (lc, l_tail) = left.as_chunks_mut::<LANES>();
    let (r_head, rc) = right.as_rchunks_mut::<LANES>();
    let (twr_c, twr_tail) = tw_re.as_chunks::<LANES>();
    let (twi_c, twi_tail) = tw_im.as_chunks::<LANES>();
    for (((l, r), twr), twi) in lc.iter_mut().zip(rc.iter_mut().rev()).zip(twr_c).zip(twi_c) {
        let (mut lr, mut li, mut rr, mut ri) =
            ([0.0f32; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
        for i in 0..LANES {
            (lr[i], li[i]) = (l[i].re, l[i].im);
            (rr[i], ri[i]) = (r[LANES - 1 - i].re, r[LANES - 1 - i].im);
        }
        for i in 0..LANES {
            let [a, b] = pair((lr[i], li[i]), (rr[i], ri[i]), twr[i], twi[i]);
            (lr[i], li[i], rr[i], ri[i]) = (a.0, a.1, b.0, b.1);
        }
        for i in 0..LANES {
            l[i] = Complex::new(lr[i], li[i]);
            r[LANES - 1 - i] = Complex::new(rr[i], ri[i]);
        }
    }
    for (((l, r), &twr), &twi) in l_tail
        .iter_mut()
        .zip(r_head.iter_mut().rev())
        .zip(twr_tail)
        .zip(twi_tail)
    {
        let [a, b] = pair((l.re, l.im), (r.re, r.im), twr, twi);
        *l = Complex::new(a.0, a.1);
        *r = Complex::new(b.0, b.1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use realfft::RealFftPlanner;

    #[test]
    fn matches_realfft_to_the_bit() {
        // Sizes with M = N/2 even and odd, groups of 8 with and without a tail.
        for n in [4usize, 6, 16, 18, 34, 100, 1000, 1024, 2048] {
            let x: Vec<f32> = (0..n)
                .map(|i| ((i as f32) * 0.713).sin() * 1e3 + ((i * i) % 17) as f32)
                .collect();
            let mut planner = FftPlanner::new();
            let fft = RealFft::new(n, &mut planner);
            let pairs: Vec<Complex<f32>> = x
                .as_chunks::<2>()
                .0
                .iter()
                .map(|p| Complex::new(p[0], p[1]))
                .collect();
            let mut got = vec![Complex::new(0.0f32, 0.0); n / 2 + 1];
            let mut scratch = vec![Complex::new(0.0f32, 0.0); fft.scratch_len()];
            fft.process(&pairs, &mut got, &mut scratch);
            let r = RealFftPlanner::<f32>::new().plan_fft_forward(n);
            let (mut input, mut want) = (x.clone(), r.make_output_vec());
            let Ok(()) = r.process(&mut input, &mut want) else {
                panic!("realfft n {n}");
            };
            assert_eq!(got, want, "n {n}");
        }
    }
}
