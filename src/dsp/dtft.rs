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

/// f32 lanes of one SSE register: the accumulation kernel works on groups of `V` values
/// and the row phasors are stored pre-broadcast to `V` lanes, so the inner loop is pure
/// vertical multiply-adds with memory operands (six accumulators + one data register fit
/// the 16 SSE registers of the baseline x86-64 target without spilling).
const V: usize = 4;

/// Number of frequencies evaluated together.
pub const NF: usize = 3;

/// Per row a: Re, Im of e^{-j2πν_f L a/N} for the NF frequencies, each broadcast to V lanes.
type RowPhasors = [[f32; V]; 2 * NF];

/// Σ_{n=0}^{N−1} e^{j2πμn/N}: the (unnormalised) Dirichlet kernel at μ bins.
pub(crate) fn dirichlet(mu: f64, n: usize) -> Complex64 {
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

/// Evaluator of X(ν − ½), X(ν), X(ν + ½) for blocks of `n` samples; owns its phasor
/// tables (built once in [`Dtft::new`]) and scratch.
#[derive(Debug, Clone)]
pub struct Dtft {
    n: usize,
    /// e^{-jπ L a / N}: the half-bin shift of the row phasors.
    half_row: Vec<Complex64>,
    /// e^{-jπ b / N}: the half-bin shift of the column phasors.
    half_col: [Complex64; L],
    /// Per row: the phasors of the NF frequencies (see [`RowPhasors`]).
    row_phasors: Vec<RowPhasors>,
    /// Scratch: e^{-j2πνLa/N} for the centre frequency.
    row0: Vec<Complex64>,
}

/// w^0..w^(len−1) into `out`, w = e^{-j2π·step}: eight interleaved recursions (so the
/// multiplies pipeline instead of forming one long dependency chain), each seeded exactly.
fn phasor_sequence(step: f64, out: &mut [Complex64]) {
    let w = Complex64::from_polar(1.0, -2.0 * PI * step);
    let mut seed = Complex64::new(1.0, 0.0);
    let head = out.len().min(8);
    for o in out.iter_mut().take(head) {
        *o = seed;
        seed *= w;
    }
    // seed = w⁸ now (or w^len for short sequences, unused then).
    for i in 8..out.len() {
        out[i] = out[i - 8] * seed;
    }
}

/// acc[k][g][i] = Σ_a rows[a][g][i] · ph[a][k][i]: for every value of a row (G groups of V)
/// and each of the 2·NF phasor components, the sum down the rows. One group at a time so
/// its 2·NF accumulators stay in registers while streaming down the rows.
fn accumulate<const G: usize>(
    rows: &[[[f32; V]; G]],
    ph: &[RowPhasors],
) -> [[[f32; V]; G]; 2 * NF] {
    let mut acc = [[[0.0f32; V]; G]; 2 * NF];
    // Two groups per pass down the rows: 12 accumulators + 2 data registers, and half the
    // loop overhead per multiply-add.
    for g in (0..G).step_by(2) {
        let mut a = [[[0.0f32; V]; 2]; 2 * NF];
        for (row, p) in rows.iter().zip(ph) {
            let (x0, x1) = (&row[g], &row[g + 1]);
            for (ak, pk) in a.iter_mut().zip(p) {
                for i in 0..V {
                    ak[0][i] += x0[i] * pk[i];
                    ak[1][i] += x1[i] * pk[i];
                }
            }
        }
        for (acck, ak) in acc.iter_mut().zip(&a) {
            acck[g] = ak[0];
            acck[g + 1] = ak[1];
        }
    }
    acc
}

/// The block (`len` values, whole rows of `R = G·V` values) as rows of G groups of V.
fn as_rows<const G: usize>(x: &[f32]) -> &[[[f32; V]; G]] {
    x.as_chunks::<V>().0.as_chunks::<G>().0
}

impl Dtft {
    /// Evaluator for blocks of `n` samples (the caller pads blocks to [`padded_len`]).
    pub fn new(n: usize) -> Self {
        let rows = padded_len(n) / L;
        let nf = n as f64;
        let mut half_row = vec![Complex64::new(0.0, 0.0); rows];
        for (a, h) in half_row.iter_mut().enumerate() {
            *h = Complex64::from_polar(1.0, -PI * (L * a) as f64 / nf);
        }
        let mut half_col = [Complex64::new(0.0, 0.0); L];
        for (b, h) in half_col.iter_mut().enumerate() {
            *h = Complex64::from_polar(1.0, -PI * b as f64 / nf);
        }
        Dtft {
            n,
            half_row,
            half_col,
            row_phasors: vec![[[0.0; V]; 2 * NF]; rows],
            row0: vec![Complex64::new(0.0, 0.0); rows],
        }
    }

    /// Fill the row phasors for ν − ½, ν, ν + ½ and return the column phasors.
    fn prepare(&mut self, nu: f64) -> [[Complex64; L]; NF] {
        let nf = self.n as f64;
        phasor_sequence(nu * L as f64 / nf, &mut self.row0);
        for ((r, p), h) in self
            .row_phasors
            .iter_mut()
            .zip(&self.row0)
            .zip(&self.half_row)
        {
            let (m, c, q) = (p * h.conj(), *p, p * h);
            *r = [m.re, m.im, c.re, c.im, q.re, q.im].map(|v| [v as f32; V]);
        }
        let mut c0 = [Complex64::new(0.0, 0.0); L];
        phasor_sequence(nu / nf, &mut c0);
        let mut col = [[Complex64::new(0.0, 0.0); L]; NF];
        for b in 0..L {
            col[0][b] = c0[b] * self.half_col[b].conj();
            col[1][b] = c0[b];
            col[2][b] = c0[b] * self.half_col[b];
        }
        col
    }

    /// X(ν−½), X(ν), X(ν+½), X(ν) = Σ x[n] e^{-j2πνn/N}, of a real block
    /// (`x.len() == padded_len(n)`, zero tail), ν in bins.
    pub fn eval_real(&mut self, x: &[f32], nu: f64) -> [Complex64; NF] {
        let col = self.prepare(nu);
        let acc = accumulate::<{ L / V }>(as_rows(x), &self.row_phasors);
        // Column b = g·V + i: Σ_a x·(cr + j ci) = acc[2f] + j acc[2f+1].
        combine(&col, |f, b| {
            let (g, i) = (b / V, b % V);
            (acc[2 * f][g][i], acc[2 * f + 1][g][i])
        })
    }

    /// As [`Dtft::eval_real`] for a complex block given interleaved (re, im, re, im, ...),
    /// `x.len() == 2·padded_len(n)`, zero tail.
    pub(crate) fn eval_complex(&mut self, x: &[f32], nu: f64) -> [Complex64; NF] {
        let col = self.prepare(nu);
        let acc = accumulate::<{ 2 * L / V }>(as_rows(x), &self.row_phasors);
        // Column b holds values 2b (re) and 2b+1 (im); with S_c = Σ_a v·cr, S_s = Σ_a v·ci:
        // Σ_a (xr + j xi)(cr + j ci) = (S_c[2b] − S_s[2b+1]) + j (S_s[2b] + S_c[2b+1]).
        combine(&col, |f, b| {
            let at = |k: usize, j: usize| acc[k][j / V][j % V];
            let (c, s) = (2 * f, 2 * f + 1);
            (
                at(c, 2 * b) - at(s, 2 * b + 1),
                at(s, 2 * b) + at(c, 2 * b + 1),
            )
        })
    }
}

/// Σ_b col[f][b] · row_sum(f, b) for each frequency f, in f64, where `row_sum(f, b)` gives
/// (Re, Im) of Σ_a x[L·a + b] · e^{-j2πν_f L a/N}.
fn combine(
    col: &[[Complex64; L]; NF],
    row_sum: impl Fn(usize, usize) -> (f32, f32),
) -> [Complex64; NF] {
    let mut out = [Complex64::new(0.0, 0.0); NF];
    for (f, o) in out.iter_mut().enumerate() {
        for (b, c) in col[f].iter().enumerate() {
            let (re, im) = row_sum(f, b);
            *o += Complex64::new(re as f64, im as f64) * c;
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
            let mut iq = vec![0.0f32; 2 * padded_len(n)];
            for (i, v) in x.iter().enumerate() {
                re[i] = v.re as f32;
                iq[2 * i] = v.re as f32;
                iq[2 * i + 1] = v.im as f32;
            }
            let mut d = Dtft::new(n);
            for nu in [3.3, 17.5, -20.2, n as f64 * 0.5 - 0.25] {
                let nus = [nu - 0.5, nu, nu + 0.5];
                let got_c = d.eval_complex(&iq, nu);
                let xr: Vec<Complex64> = x.iter().map(|v| Complex64::new(v.re, 0.0)).collect();
                let got_r = d.eval_real(&re, nu);
                for f in 0..NF {
                    // f32 data and accumulators: error ~1e-6 relative to Σ|x| (≤ 2N here).
                    let tol = 2e-6 * 2.0 * n as f64;
                    assert!(
                        (got_c[f] - naive(&x, nus[f])).norm() < tol,
                        "complex n={n} f={f}"
                    );
                    assert!(
                        (got_r[f] - naive(&xr, nus[f])).norm() < tol,
                        "real n={n} f={f}"
                    );
                }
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
