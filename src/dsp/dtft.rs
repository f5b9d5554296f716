//! Fast evaluation of the DTFT of one block at a few arbitrary (non-bin) frequencies.
//!
//! Aboutanios–Mulgrew needs X(k̂ + δ ± ½) and the image/DC fit needs X(k̂ + δ) on every
//! iteration. Evaluating each with its own N-term phasor sum is the slow part of the
//! pipeline, so the block is viewed as a matrix of rows of [`L`] samples, n = L·a + b:
//!
//! ```text
//! X(ν) = Σ_b e^{-j2πνb/N} · Σ_a x[L·a + b] · e^{-j2πνL·a/N}
//! ```
//!
//! The inner sum is an axpy over a contiguous row for each `a` (vectorises), the phasors
//! are two short geometric sequences per frequency (built by recursion in f64, no sin/cos
//! per sample). Blocks are zero-padded to a whole number of rows.

use num_complex::Complex64;
use std::f64::consts::PI;

/// Row length of the matrix view of a block.
pub const L: usize = 32;

/// Number of frequencies evaluated together.
pub const NF: usize = 3;

/// Σ_{n=0}^{N−1} e^{j2πμn/N}: the (unnormalised) Dirichlet kernel at μ bins.
pub fn dirichlet(mu: f64, n: usize) -> Complex64 {
    let nf = n as f64;
    let den = (PI * mu / nf).sin();
    if den.abs() < 1e-12 {
        // μ is a multiple of N: every term is 1.
        return Complex64::new(nf, 0.0);
    }
    Complex64::from_polar((PI * mu).sin() / den, PI * mu * (nf - 1.0) / nf)
}

/// Padded length (whole rows of [`L`]) for blocks of `n` samples.
pub fn padded_len(n: usize) -> usize {
    n.div_ceil(L) * L
}

/// Evaluator of X(ν) for blocks of `n` samples; owns its phasor scratch (sized once).
#[derive(Debug, Clone)]
pub struct Dtft {
    n: usize,
    rows: usize,
    /// Per row a: Re, Im of e^{-j2πν_f L a/N} for the NF frequencies.
    row_phasors: Vec<[f32; 2 * NF]>,
}

/// Geometric sequence w^0..w^(len−1) of w = e^{-j2π·step}, by recursion in f64 with a
/// renormalisation every 64 steps (accumulated phase error stays ~1e-14).
fn phasor_sequence(step: f64, len: usize, mut put: impl FnMut(usize, Complex64)) {
    let w = Complex64::from_polar(1.0, -2.0 * PI * step);
    let mut p = Complex64::new(1.0, 0.0);
    for i in 0..len {
        put(i, p);
        p *= w;
        if i % 64 == 63 {
            p = Complex64::from_polar(1.0, -2.0 * PI * step * (i + 1) as f64);
        }
    }
}

impl Dtft {
    /// Evaluator for blocks of `n` samples (the caller pads blocks to [`padded_len`]).
    pub fn new(n: usize) -> Self {
        let rows = padded_len(n) / L;
        Dtft {
            n,
            rows,
            row_phasors: vec![[0.0; 2 * NF]; rows],
        }
    }

    fn prepare(&mut self, nus: &[f64; NF]) -> [[Complex64; L]; NF] {
        let nf = self.n as f64;
        let mut col = [[Complex64::new(0.0, 0.0); L]; NF];
        for (f, &nu) in nus.iter().enumerate() {
            let rows = &mut self.row_phasors;
            phasor_sequence(nu * L as f64 / nf, self.rows, |a, p| {
                rows[a][2 * f] = p.re as f32;
                rows[a][2 * f + 1] = p.im as f32;
            });
            phasor_sequence(nu / nf, L, |b, p| col[f][b] = p);
        }
        col
    }

    /// X(ν) = Σ x[n] e^{-j2πνn/N} of a real block (`x.len() == padded_len(n)`, zero tail)
    /// at the NF frequencies `nus` (in bins).
    pub fn eval_real(&mut self, x: &[f32], nus: &[f64; NF]) -> [Complex64; NF] {
        let col = self.prepare(nus);
        let mut acc = [[0.0f32; L]; 2 * NF];
        let (rows, _) = x.as_chunks::<L>();
        for (row, ph) in rows.iter().zip(&self.row_phasors) {
            for (k, a) in acc.iter_mut().enumerate() {
                let c = ph[k];
                for (s, v) in a.iter_mut().zip(row) {
                    *s += v * c;
                }
            }
        }
        combine(&acc, &col)
    }

    /// As [`Dtft::eval_real`] for a complex block given as separate real and imaginary parts.
    pub fn eval_complex(&mut self, re: &[f32], im: &[f32], nus: &[f64; NF]) -> [Complex64; NF] {
        let col = self.prepare(nus);
        // acc[2f] / acc[2f+1]: real / imaginary part of Σ_a (re + j im)·(cr + j ci).
        let mut acc = [[0.0f32; L]; 2 * NF];
        let (rows_re, _) = re.as_chunks::<L>();
        let (rows_im, _) = im.as_chunks::<L>();
        for ((rr, ri), ph) in rows_re.iter().zip(rows_im).zip(&self.row_phasors) {
            for f in 0..NF {
                let (cr, ci) = (ph[2 * f], ph[2 * f + 1]);
                let (ar, ai) = acc.split_at_mut(2 * f + 1);
                let (ar, ai) = (&mut ar[2 * f], &mut ai[0]);
                for b in 0..L {
                    ar[b] += rr[b] * cr - ri[b] * ci;
                    ai[b] += rr[b] * ci + ri[b] * cr;
                }
            }
        }
        combine(&acc, &col)
    }
}

/// Σ_b col[f][b] · (acc[2f][b] + j·acc[2f+1][b]) for each frequency f.
fn combine(acc: &[[f32; L]; 2 * NF], col: &[[Complex64; L]; NF]) -> [Complex64; NF] {
    let mut out = [Complex64::new(0.0, 0.0); NF];
    for (f, o) in out.iter_mut().enumerate() {
        for (b, c) in col[f].iter().enumerate() {
            *o += Complex64::new(acc[2 * f][b] as f64, acc[2 * f + 1][b] as f64) * c;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[Complex64], nu: f64) -> Complex64 {
        let n = x.len() as f64;
        x.iter()
            .enumerate()
            .map(|(i, v)| v * Complex64::from_polar(1.0, -2.0 * PI * nu * i as f64 / n))
            .sum()
    }

    #[test]
    fn matches_naive_dtft_real_and_complex() {
        // N = 100 is not a multiple of L, so the zero padding is exercised too.
        for &n in &[64usize, 100, 1024] {
            let x: Vec<Complex64> = (0..n)
                .map(|i| Complex64::new((i as f64 * 0.37).sin() + 0.1, (i as f64 * 0.11).cos()))
                .collect();
            let mut re = vec![0.0f32; padded_len(n)];
            let mut im = vec![0.0f32; padded_len(n)];
            for (i, v) in x.iter().enumerate() {
                re[i] = v.re as f32;
                im[i] = v.im as f32;
            }
            let nus = [3.3, 17.5, n as f64 * 0.5 - 0.25];
            let mut d = Dtft::new(n);
            let got_c = d.eval_complex(&re, &im, &nus);
            let xr: Vec<Complex64> = x.iter().map(|v| Complex64::new(v.re, 0.0)).collect();
            let got_r = d.eval_real(&re, &nus);
            for f in 0..NF {
                // f32 data and accumulators: error ~1e-6 relative to Σ|x| (≤ 2N here).
                let tol = 2e-6 * 2.0 * n as f64;
                assert!((got_c[f] - naive(&x, nus[f])).norm() < tol, "complex n={n} f={f}");
                assert!((got_r[f] - naive(&xr, nus[f])).norm() < tol, "real n={n} f={f}");
            }
        }
    }

    #[test]
    fn dirichlet_matches_sum() {
        for &mu in &[0.0, 0.5, 3.25, -7.75, 1024.0, 2047.5] {
            let n = 1024;
            let s: Complex64 = (0..n)
                .map(|i| Complex64::from_polar(1.0, 2.0 * PI * mu * i as f64 / n as f64))
                .sum();
            // Closed form vs f64 sum of 1024 unit terms: ~1e-10 agreement.
            assert!((dirichlet(mu, n) - s).norm() < 1e-8, "mu={mu}");
        }
    }
}
