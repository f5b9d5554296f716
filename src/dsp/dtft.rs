//! Fast evaluation of the DTFT of one block at a few arbitrary (non-bin) frequencies.
//!
//! Aboutanios–Mulgrew needs X(k̂ + δ ± ½) and the image/DC fit needs X(k̂ + δ) on every
//! iteration. Evaluating each with its own N-term phasor sum is the slow part of the
//! pipeline, so the block is viewed as a matrix of rows of [`L`] samples, n = L·a + b:
//!
//! ```text
//! X(ν) = Σ_a e^{-j2πνL·a/N} · r_a(ν),   r_a(ν) = Σ_b x[L·a + b] · e^{-j2πνb/N}
//! ```
//!
//! Each row sum r_a is a dot product of a contiguous row with a fixed table of column
//! phasors (vectorises, f32); the rows are then combined in f64. The phasors are two short
//! geometric sequences per frequency (built by recursion in f64, no sin/cos per sample).
//! Blocks are zero-padded to a whole number of rows.
//!
//! The row sums at the centre frequency are kept: the sum of the demodulated samples over
//! any run of whole rows is then a few complex multiply-adds ([`Dtft::segment_sums`]), which
//! is what the line width of [`super::line`] needs, without a pass over the samples of its
//! own.

use num_complex::Complex64;
use std::f64::consts::PI;

use super::simd::{Isa, Kernel};

/// Row length of the matrix view of a block.
pub const L: usize = 32;

/// f32 lanes of one AVX register (two SSE registers): the row kernel works on groups of
/// `V` values; its six accumulators (re, im of three frequencies) and one data register fit
/// the 16 registers of either with the phasors read from memory. It runs through
/// [`Isa::run`] (AVX2 where the CPU has it).
const V: usize = 8;

/// Groups of [`V`] values in one row of interleaved I/Q (the longest row).
const G_MAX: usize = 2 * L / V;

/// Number of frequencies evaluated together.
pub const NF: usize = 3;

/// Groups of [`V`] values in one row of real samples.
const G_REAL: usize = L / V;

/// Column phasor tables of real rows: for each of the 2·NF outputs (re, im per frequency)
/// the factor each value of a row is multiplied by, in groups of [`V`]: re = Σ x·cos-part,
/// im = Σ x·sin-part.
type ColTables = [[[f32; V]; G_REAL]; 2 * NF];

/// Two column tables of interleaved I/Q rows (x_r, x_i, ...), each value of a pair's
/// factor laid out for its lane (see [`row_sums_iq`]).
type IqTables = [[[f32; V]; G_MAX]; 2];

/// The centre frequency's sum of one row (re, im) as [`V`] lane partials (see
/// [`row_sums`]).
type RowSums = [[f32; V]; 2];

/// X(ν − ½) and X(ν + ½) (re, im of each) as [`V`] lane partials: the row sums of those two
/// frequencies times their row phasors, summed over the rows in the kernel.
type Sides = [[f32; V]; 4];

/// Σ of the lane partials of one row sum: a tree of f32 additions (three deep, so a row's
/// sum is no less accurate than a 32-term sequential f32 sum), as f64.
#[inline(always)]
fn lanes(v: &[f32; V]) -> f64 {
    let h = [v[0] + v[4], v[1] + v[5], v[2] + v[6], v[3] + v[7]];
    f64::from((h[0] + h[2]) + (h[1] + h[3]))
}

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
    /// e^{-jπ L a / N}: the half-bin shift of the row phasors (re, im planar).
    half_row: [Vec<f64>; 2],
    /// e^{-jπ b / N}: the half-bin shift of the column phasors (re, im planar).
    half_col: [[f64; L]; 2],
    /// Scratch: e^{-j2πνLa/N} for the centre frequency of the last evaluation (re, im
    /// planar, so that the loops over the rows vectorise).
    row0: [Vec<f64>; 2],
    /// Scratch: the row phasors of ν − ½ and ν + ½ (re, im of each) as f32, for the kernel.
    row_sides: Vec<[f32; 4]>,
    /// Scratch: per row, the centre frequency's row sum (re, im) of the last evaluation,
    /// still as [`V`] lane partial sums.
    rows: Vec<RowSums>,
    /// Scratch: per row, its term of X(ν) in the last evaluation (the row's samples
    /// demodulated by ν and summed), for [`Dtft::segment_sums`].
    centre: Vec<Complex64>,
    /// Scratch: the column phasor tables of the last evaluation of a real block.
    col: ColTables,
    /// Scratch: the centre column phasors p of the last evaluation of an I/Q block, as
    /// [`row_sums_iq`] takes them: (p_r, p_r) and (−p_i, p_i) per sample.
    col_iq: IqTables,
    /// The half-bin shift of the column phasors for I/Q rows: (h_r, h_r) and (h_i, h_i) per
    /// sample, h = e^{-jπb/N}.
    half_iq: IqTables,
    isa: Isa,
}

/// w^0..w^(len−1) into (`re`, `im`), w = e^{-j2π·step}: eight interleaved recursions (so the
/// multiplies pipeline instead of forming one long dependency chain, and each group of
/// eight is one vector step from the one before), each seeded exactly. The products are
/// num_complex's (same bits).
#[inline(always)]
fn phasor_sequence(step: f64, re: &mut [f64], im: &mut [f64]) {
    let w = Complex64::from_polar(1.0, -2.0 * PI * step);
    let mut seed = Complex64::new(1.0, 0.0);
    let len = re.len().min(im.len());
    for i in 0..len.min(8) {
        (re[i], im[i]) = (seed.re, seed.im);
        seed *= w;
    }
    // seed = w⁸ now (or w^len for short sequences, unused then).
    let (rc, r_tail) = re[..len].as_chunks_mut::<8>();
    let (ic, i_tail) = im[..len].as_chunks_mut::<8>();
    for j in 1..rc.len() {
        let (pr, pi) = (rc[j - 1], ic[j - 1]);
        for i in 0..8 {
            rc[j][i] = pr[i] * seed.re - pi[i] * seed.im;
            ic[j][i] = pr[i] * seed.im + pi[i] * seed.re;
        }
    }
    if let (Some(pr), Some(pi)) = (rc.last(), ic.last()) {
        for ((r, i), (&a, &b)) in r_tail.iter_mut().zip(i_tail).zip(pr.iter().zip(pi)) {
            *r = a * seed.re - b * seed.im;
            *i = a * seed.im + b * seed.re;
        }
    }
}

/// [`Dtft::prepare`] as a [`Kernel`] (its loops are planar f64, which AVX2 takes four at
/// a time). The row kernel runs as a kernel of its own ([`RowSumsKernel`]): inlined together with
/// the tables' loops, LLVM compiled it into half again as many instructions.
struct Prepare<'a> {
    dtft: &'a mut Dtft,
    nu: f64,
    complex: bool,
}

impl Kernel for Prepare<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        self.dtft.prepare(self.nu, self.complex);
    }
}

/// [`Dtft::combine`] as a [`Kernel`] of its own (inlined into the row kernel, it made that
/// one slower).
struct Combine<'a> {
    dtft: &'a mut Dtft,
    sides: Sides,
    /// The rows and sides are those of an I/Q block ([`row_sums_iq`]'s layout).
    complex: bool,
}

impl Kernel for Combine<'_> {
    type Output = [Complex64; NF];
    #[inline(always)]
    fn run(self) -> [Complex64; NF] {
        self.dtft.combine(&self.sides, self.complex)
    }
}

/// [`row_sums`] as a [`Kernel`].
struct RowSumsKernel<'a> {
    dtft: &'a mut Dtft,
    x: &'a [f32],
}

impl Kernel for RowSumsKernel<'_> {
    type Output = Sides;
    #[inline(always)]
    fn run(self) -> Sides {
        let d = self.dtft;
        row_sums(self.x, &d.col, &d.row_sides, &mut d.rows)
    }
}

/// [`row_sums_iq`] as a [`Kernel`].
struct RowSumsIqKernel<'a> {
    dtft: &'a mut Dtft,
    x: &'a [f32],
}

impl Kernel for RowSumsIqKernel<'_> {
    type Output = Sides;
    #[inline(always)]
    fn run(self) -> Sides {
        let d = self.dtft;
        row_sums_iq(self.x, &d.col_iq, &d.half_iq, &d.row_sides, &mut d.rows)
    }
}

/// The 2·NF sums Σ_j row[j] · col[k][j] over the [`G_REAL`] groups of each real row, per lane (f32: a
/// lane sums 4 or 8 values, ~1e-7 relative error), in registers. The centre frequency's
/// two go to `out` (its row terms are kept, for [`Dtft::segment_sums`]); those of ν ± ½
/// are multiplied by their row phasors (`sides`, f32) and summed over the rows here, per
/// lane, and returned. The lanes are added later, in f64: adding them here turned the
/// whole kernel into scalar code, and adding 6 per row outside it cost as much as the
/// kernel.
#[inline(always)]
fn row_sums(x: &[f32], col: &ColTables, sides: &[[f32; 4]], out: &mut [RowSums]) -> Sides {
    let rows = x.as_chunks::<V>().0.as_chunks::<G_REAL>().0;
    let [mut t0, mut t1, mut t2, mut t3] = [[0.0f32; V]; 4];
    // Six named accumulators, not an array of six looped over: with the array, LLVM made
    // the loop over the six the innermost one (scalar code, accumulators on the stack).
    for ((row, o), p) in rows.iter().zip(out.iter_mut()).zip(sides) {
        let [mut a0, mut a1, mut a2, mut a3, mut a4, mut a5] = [[0.0f32; V]; 2 * NF];
        for (g, xv) in row.iter().enumerate() {
            let (c0, c1, c2) = (&col[0][g], &col[1][g], &col[2][g]);
            let (c3, c4, c5) = (&col[3][g], &col[4][g], &col[5][g]);
            // Fused multiply-adds (one rounding each, on every path: see the module doc of
            // `super::simd`).
            for i in 0..V {
                a0[i] = xv[i].mul_add(c0[i], a0[i]);
                a1[i] = xv[i].mul_add(c1[i], a1[i]);
                a2[i] = xv[i].mul_add(c2[i], a2[i]);
                a3[i] = xv[i].mul_add(c3[i], a3[i]);
                a4[i] = xv[i].mul_add(c4[i], a4[i]);
                a5[i] = xv[i].mul_add(c5[i], a5[i]);
            }
        }
        // (t0 + j t1) += P₋ · (a0 + j a1), (t2 + j t3) += P₊ · (a4 + j a5), in fused steps.
        let [pmr, pmi, ppr, ppi] = *p;
        for i in 0..V {
            t0[i] = (-pmi).mul_add(a1[i], pmr.mul_add(a0[i], t0[i]));
            t1[i] = pmi.mul_add(a0[i], pmr.mul_add(a1[i], t1[i]));
            t2[i] = (-ppi).mul_add(a5[i], ppr.mul_add(a4[i], t2[i]));
            t3[i] = ppi.mul_add(a4[i], ppr.mul_add(a5[i], t3[i]));
        }
        *o = [a2, a3];
    }
    [t0, t1, t2, t3]
}

/// [`row_sums`] for rows of interleaved I/Q values, with half the multiplies: the row's
/// samples demodulated by the centre frequency, z = x·p (per pair: x·(p_r, p_r) +
/// swap(x)·(−p_i, p_i)), give the centre's sum A = Σ z and, with the half-bin shift h of
/// each column, C = Σ z·h_r and S = Σ z·h_i, from which the row sums of ν ∓ ½ are
/// Σ z·h* = C − jS and Σ z·h = C + jS. Each is then multiplied by its row phasor P∓ and
/// summed over the rows: P₋(C − jS) = P₋·C + (−jP₋)·S, P₊(C + jS) = P₊·C + (jP₊)·S.
/// Four multiplies per group of [`V`] values where [`row_sums`] takes six, and four
/// table reads where it takes six.
///
/// Every value stays interleaved (even lanes re, odd lanes im): `out` gets A in its first
/// array, the returned sides are the lane partials of X(ν − ½) and X(ν + ½) in the first
/// two ([`lanes_re`], [`lanes_im`] add them up).
#[inline(always)]
fn row_sums_iq(
    x: &[f32],
    col: &IqTables,
    half: &IqTables,
    sides: &[[f32; 4]],
    out: &mut [RowSums],
) -> Sides {
    let rows = x.as_chunks::<V>().0.as_chunks::<G_MAX>().0;
    let mut t = [[0.0f32; V]; 2];
    // Two rows at a time, so that each table value read serves both (one row at a time, the
    // loop waited on its five reads per group more than on its four multiplies).
    let (pairs, odd) = rows.as_chunks::<2>();
    let (out_pairs, out_odd) = out.as_chunks_mut::<2>();
    let (side_pairs, side_odd) = sides.as_chunks::<2>();
    for ((r, o), p) in pairs.iter().zip(out_pairs).zip(side_pairs) {
        let [mut a0, mut c0, mut s0] = [[0.0f32; V]; 3];
        let [mut a1, mut c1, mut s1] = [[0.0f32; V]; 3];
        for g in 0..G_MAX {
            let tables = (&col[0][g], &col[1][g], &half[0][g], &half[1][g]);
            demod_step(&r[0][g], tables, &mut a0, &mut c0, &mut s0);
            demod_step(&r[1][g], tables, &mut a1, &mut c1, &mut s1);
        }
        add_sides(&mut t, &c0, &s0, &p[0]);
        add_sides(&mut t, &c1, &s1, &p[1]);
        (o[0][0], o[1][0]) = (a0, a1);
    }
    for ((row, o), p) in odd.iter().zip(out_odd).zip(side_odd) {
        let [mut a, mut c, mut s] = [[0.0f32; V]; 3];
        for (g, xv) in row.iter().enumerate() {
            let tables = (&col[0][g], &col[1][g], &half[0][g], &half[1][g]);
            demod_step(xv, tables, &mut a, &mut c, &mut s);
        }
        add_sides(&mut t, &c, &s, p);
        o[0] = a;
    }
    [t[0], t[1], [0.0; V], [0.0; V]]
}

/// One group of an I/Q row in [`row_sums_iq`]: z = x·p from the tables (p_r, p_r), (−p_i,
/// p_i), then A += z, C += z·h_r, S += z·h_i.
#[inline(always)]
fn demod_step(
    xv: &[f32; V],
    (pd, ps, hr, hi): (&[f32; V], &[f32; V], &[f32; V], &[f32; V]),
    a: &mut [f32; V],
    c: &mut [f32; V],
    s: &mut [f32; V],
) {
    let mut z = [0.0f32; V];
    for i in 0..V {
        z[i] = xv[i ^ 1].mul_add(ps[i], xv[i] * pd[i]);
    }
    for i in 0..V {
        a[i] += z[i];
        c[i] = z[i].mul_add(hr[i], c[i]);
        s[i] = z[i].mul_add(hi[i], s[i]);
    }
}

/// One row's terms of X(ν ∓ ½) into `t` (interleaved lanes): t₋ += P₋·C + (−jP₋)·S and
/// t₊ += P₊·C + (jP₊)·S, the row phasors P∓ = `p` (re, im of each).
#[inline(always)]
fn add_sides(t: &mut [[f32; V]; 2], c: &[f32; V], s: &[f32; V], p: &[f32; 4]) {
    // The sign of the term of a product with a swapped pair: −1 in re lanes.
    let sign = |i: usize| if i.is_multiple_of(2) { -1.0f32 } else { 1.0 };
    let [pmr, pmi, ppr, ppi] = *p;
    let [tm, tp] = t;
    for i in 0..V {
        let (cs, ss, g) = (c[i ^ 1], s[i ^ 1], sign(i));
        tm[i] = c[i].mul_add(pmr, tm[i]);
        tm[i] = cs.mul_add(g * pmi, tm[i]);
        tm[i] = s[i].mul_add(pmi, tm[i]);
        tm[i] = ss.mul_add(-g * pmr, tm[i]);
        tp[i] = c[i].mul_add(ppr, tp[i]);
        tp[i] = cs.mul_add(g * ppi, tp[i]);
        tp[i] = s[i].mul_add(-ppi, tp[i]);
        tp[i] = ss.mul_add(g * ppr, tp[i]);
    }
}

/// Σ of the re lanes (even) of interleaved lane partials, as f64 (a tree, as [`lanes`]).
#[inline(always)]
fn lanes_re(v: &[f32; V]) -> f64 {
    f64::from((v[0] + v[4]) + (v[2] + v[6]))
}

/// Σ of the im lanes (odd) of interleaved lane partials, as f64.
#[inline(always)]
fn lanes_im(v: &[f32; V]) -> f64 {
    f64::from((v[1] + v[5]) + (v[3] + v[7]))
}

impl Dtft {
    /// Evaluator for blocks of `n` samples (the caller pads blocks to [`padded_len`]).
    pub fn new(n: usize) -> Self {
        let rows = padded_len(n) / L;
        let nf = n as f64;
        let (hr_re, hr_im) = (0..rows)
            .map(|a| {
                let h = Complex64::from_polar(1.0, -PI * (L * a) as f64 / nf);
                (h.re, h.im)
            })
            .unzip();
        let mut half_col = [[0.0; L]; 2];
        let [hc_re, hc_im] = &mut half_col;
        for (b, (re, im)) in hc_re.iter_mut().zip(hc_im.iter_mut()).enumerate() {
            let h = Complex64::from_polar(1.0, -PI * b as f64 / nf);
            (*re, *im) = (h.re, h.im);
        }
        let mut half_iq = [[[0.0f32; V]; G_MAX]; 2];
        for b in 0..L {
            let (g, i) = (2 * b / V, 2 * b % V);
            for (t, h) in half_iq.iter_mut().zip(&half_col) {
                t[g][i] = h[b] as f32;
                t[g][i + 1] = h[b] as f32;
            }
        }
        Dtft {
            n,
            half_row: [hr_re, hr_im],
            half_col,
            half_iq,
            col_iq: [[[0.0; V]; G_MAX]; 2],
            row0: [vec![0.0; rows], vec![0.0; rows]],
            row_sides: vec![[0.0; 4]; rows],
            rows: vec![[[0.0; V]; 2]; rows],
            centre: vec![Complex64::new(0.0, 0.0); rows],
            col: [[[0.0; V]; G_REAL]; 2 * NF],
            isa: Isa::default(),
        }
    }

    /// Fill the row phasors of the centre frequency ν and the column tables for ν − ½,
    /// ν, ν + ½ (`complex`: the interleaved I/Q layout, else real). Planar f64 (re, im
    /// apart), so that the loops vectorise; the products are those num_complex forms.
    #[inline(always)]
    fn prepare(&mut self, nu: f64, complex: bool) {
        let nf = self.n as f64;
        let [r0_re, r0_im] = &mut self.row0;
        phasor_sequence(nu * L as f64 / nf, r0_re, r0_im);
        let [h_re, h_im] = &self.half_row;
        // The row phasors of ν ∓ ½: p·h*, p·h.
        for ((s, (&pr, &pi)), (&hr, &hi)) in self
            .row_sides
            .iter_mut()
            .zip(r0_re.iter().zip(r0_im.iter()))
            .zip(h_re.iter().zip(h_im))
        {
            *s = [
                (pr * hr + pi * hi) as f32,
                (pi * hr - pr * hi) as f32,
                (pr * hr - pi * hi) as f32,
                (pr * hi + pi * hr) as f32,
            ];
        }
        let (mut p_re, mut p_im) = ([0.0f64; L], [0.0f64; L]);
        phasor_sequence(nu / nf, &mut p_re, &mut p_im);
        if complex {
            // Only the centre's phasors: the kernel shifts them by ±½ bin itself.
            let [pd, ps] = &mut self.col_iq;
            let (pd, ps) = (pd.as_flattened_mut(), ps.as_flattened_mut());
            let (pd, ps) = (pd.as_chunks_mut::<2>().0, ps.as_chunks_mut::<2>().0);
            for (((d, s), &pr), &pi) in pd.iter_mut().zip(ps).zip(&p_re).zip(&p_im) {
                let (pr, pi) = (pr as f32, pi as f32);
                *d = [pr, pr];
                *s = [-pi, pi];
            }
            return;
        }
        // The three frequencies' column phasors p·h*, p, p·h, planar (re, im per frequency).
        let (mut re, mut im) = ([[0.0f32; L]; NF], [[0.0f32; L]; NF]);
        let [h_re, h_im] = &self.half_col;
        for b in 0..L {
            let (pr, pi, hr, hi) = (p_re[b], p_im[b], h_re[b], h_im[b]);
            re[0][b] = (pr * hr + pi * hi) as f32;
            im[0][b] = (pi * hr - pr * hi) as f32;
            re[1][b] = pr as f32;
            im[1][b] = pi as f32;
            re[2][b] = (pr * hr - pi * hi) as f32;
            im[2][b] = (pr * hi + pi * hr) as f32;
        }
        for f in 0..NF {
            let (tr, ti) = self.col.split_at_mut(2 * f + 1);
            let (tr, ti) = (tr[2 * f].as_flattened_mut(), ti[0].as_flattened_mut());
            tr.copy_from_slice(&re[f]);
            ti.copy_from_slice(&im[f]);
        }
    }

    /// X(ν): Σ_a (row phasor at row a) · r_a(ν) in f64, keeping each row's term in
    /// `centre`; X(ν ± ½) from the kernel's lane sums `sides` (`complex`: both in the
    /// interleaved layout of [`row_sums_iq`], else that of [`row_sums`]).
    #[inline(always)]
    fn combine(&mut self, sides: &Sides, complex: bool) -> [Complex64; NF] {
        let [p_re, p_im] = &self.row0;
        for ((r, (&pr, &pi)), c) in self
            .rows
            .iter()
            .zip(p_re.iter().zip(p_im))
            .zip(self.centre.iter_mut())
        {
            let (rr, ri) = if complex {
                (lanes_re(&r[0]), lanes_im(&r[0]))
            } else {
                (lanes(&r[0]), lanes(&r[1]))
            };
            *c = Complex64::new(pr * rr - pi * ri, pr * ri + pi * rr);
        }
        // Σ of the row terms in four chains (one chain of f64 additions was latency-bound).
        let (quads, rest) = self.centre.as_chunks::<4>();
        let mut acc = [Complex64::new(0.0, 0.0); 4];
        for q in quads {
            for (a, c) in acc.iter_mut().zip(q) {
                *a += c;
            }
        }
        let x = (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest.iter().sum::<Complex64>();
        if complex {
            let side = |v: &[f32; V]| Complex64::new(lanes_re(v), lanes_im(v));
            [side(&sides[0]), x, side(&sides[1])]
        } else {
            [
                Complex64::new(lanes(&sides[0]), lanes(&sides[1])),
                x,
                Complex64::new(lanes(&sides[2]), lanes(&sides[3])),
            ]
        }
    }

    /// X(ν−½), X(ν), X(ν+½), X(ν) = Σ x[n] e^{-j2πνn/N}, of a real block
    /// (`x.len() == padded_len(n)`, zero tail), ν in bins.
    pub fn eval_real(&mut self, x: &[f32], nu: f64) -> [Complex64; NF] {
        self.eval(x, nu, false)
    }

    /// Prepare the tables for ν, then the rows of `G` groups of `x`.
    fn eval(&mut self, x: &[f32], nu: f64, complex: bool) -> [Complex64; NF] {
        let isa = self.isa;
        isa.run(Prepare {
            dtft: self,
            nu,
            complex,
        });
        let sides = if complex {
            isa.run(RowSumsIqKernel { dtft: self, x })
        } else {
            isa.run(RowSumsKernel { dtft: self, x })
        };
        isa.run(Combine {
            dtft: self,
            sides,
            complex,
        })
    }

    /// As [`Dtft::eval_real`] for a complex block given interleaved (re, im, re, im, ...),
    /// `x.len() == 2·padded_len(n)`, zero tail.
    pub(crate) fn eval_complex(&mut self, x: &[f32], nu: f64) -> [Complex64; NF] {
        self.eval(x, nu, true)
    }

    /// After an evaluation at ν: into `out[s]`, the sum of the block's samples demodulated
    /// by ν over rows `s·per .. (s+1)·per` (Σ x[n] e^{-j2πνn/N} over those n), for as many
    /// segments as `out` holds. `false` (and `out` untouched) when they do not fit in the
    /// block's rows.
    pub(crate) fn segment_sums(&self, per: usize, out: &mut [Complex64]) -> bool {
        if per == 0 || out.len() * per > self.rows.len() {
            return false;
        }
        for (o, c) in out.iter_mut().zip(self.centre.chunks_exact(per)) {
            *o = c.iter().sum();
        }
        true
    }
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
        for &n in &[64usize, 96, 100, 1024] {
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
    fn segment_sums_are_the_demodulated_sums_over_whole_rows() {
        let n = 1024;
        let x: Vec<Complex64> = (0..n)
            .map(|i| Complex64::new((i as f64 * 0.29).sin() - 0.3, (i as f64 * 0.07).cos()))
            .collect();
        let re: Vec<f32> = x.iter().map(|v| v.re as f32).collect();
        let iq: Vec<f32> = x.iter().flat_map(|v| [v.re as f32, v.im as f32]).collect();
        let mut d = Dtft::new(n);
        let nu = 123.37;
        let mut seg = [Complex64::new(0.0, 0.0); 16];
        for complex in [false, true] {
            if complex {
                d.eval_complex(&iq, nu);
            } else {
                d.eval_real(&re, nu);
            }
            assert!(d.segment_sums(2, &mut seg));
            for (s, got) in seg.iter().enumerate() {
                let want: Complex64 = (64 * s..64 * (s + 1))
                    .map(|i| {
                        let v = if complex {
                            x[i]
                        } else {
                            Complex64::new(x[i].re, 0.0)
                        };
                        v * Complex64::from_polar(1.0, -2.0 * PI * nu * i as f64 / n as f64)
                    })
                    .sum();
                // f32 data and row sums of 32 values: ~1e-6 relative to Σ|x| (≤ 2·64).
                assert!(
                    (got - want).norm() < 2e-6 * 128.0,
                    "complex {complex}, seg {s}"
                );
            }
        }
        // 17 segments of 2 rows do not fit in the 32 rows of N = 1024.
        assert!(!d.segment_sums(2, &mut [Complex64::new(0.0, 0.0); 17]));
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
