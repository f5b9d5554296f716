//! Runtime instruction-set dispatch for the DSP's hot loops, without `unsafe` in this crate.
//!
//! The loops are plain Rust over fixed-size lane arrays (`[f32; 8]`), which the compiler
//! vectorises. Built for the x86-64 baseline they can only use SSE2; [`Isa::run`] runs a
//! [`Kernel`] through `pulp::Arch::dispatch`, which calls it inside a function compiled for
//! the best instruction set the CPU has (AVX2 on x86-64-v3), so the same source becomes
//! 256-bit code where the CPU allows and stays SSE2 (or scalar elsewhere) where not.
//!
//! Results should not depend on the path taken: the kernels fix their own lane count and
//! order of additions, and Rust never contracts `a * b + c` into a fused multiply-add, so
//! AVX2 and SSE2 do the same operations in the same order. Where a kernel wants fused
//! multiply-adds (the DTFT's row kernel) it asks for them with `mul_add`, which is fused on
//! every path: one instruction on x86-64-v3 (AVX2 + FMA, what pulp's dispatch takes) and on
//! aarch64, a correctly rounded libm call on a CPU without FMA (slow, same bits).
//!
//! For the dispatch to reach the loop, everything between [`Kernel::run`] and the loop must
//! be inlined into it: `run` and the helpers it calls are `#[inline(always)]`.

/// A loop to run with the best instruction set (see the module doc).
pub(crate) trait Kernel {
    /// What the loop returns.
    type Output;
    /// The loop itself; implementations must be `#[inline(always)]`.
    fn run(self) -> Self::Output;
}

/// The instruction set detected once (cheap to copy; dispatching is a match on it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Isa(pulp::Arch);

impl Default for Isa {
    fn default() -> Self {
        Isa(pulp::Arch::new())
    }
}

/// Adapter from a [`Kernel`] to pulp's entry point.
struct Run<K>(K);

impl<K: Kernel> pulp::WithSimd for Run<K> {
    type Output = K::Output;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> K::Output {
        self.0.run()
    }
}

impl Isa {
    /// Run `k` compiled for the detected instruction set.
    #[inline]
    pub(crate) fn run<K: Kernel>(self, k: K) -> K::Output {
        self.0.dispatch(Run(k))
    }
}

/// f32 lanes of the vectorised helpers (two SSE registers / one AVX register).
pub(crate) const LANES: usize = 8;

/// Σ over `chunks` by `f(partial, v)` (the partial sum with v's term added: `a + v`, or
/// `v.mul_add(v, a)` for Σv²), accumulated in four sets of [`LANES`] f32 lanes (four independent
/// chains of additions: one was latency-bound), total in f64. One quantity per loop: the
/// SLP vectoriser turns the lanes into whole registers only when a loop accumulates a
/// single quantity (fusing Σv² and Σv in one loop came out as scalar code).
#[inline(always)]
pub(crate) fn lane_sum(chunks: &[[f32; LANES]], f: impl Fn(f32, f32) -> f32) -> f64 {
    let (quads, rest) = chunks.as_chunks::<4>();
    let [mut a0, mut a1, mut a2, mut a3] = [[0.0f32; LANES]; 4];
    for q in quads {
        for i in 0..LANES {
            a0[i] = f(a0[i], q[0][i]);
            a1[i] = f(a1[i], q[1][i]);
            a2[i] = f(a2[i], q[2][i]);
            a3[i] = f(a3[i], q[3][i]);
        }
    }
    for ch in rest {
        for i in 0..LANES {
            a0[i] = f(a0[i], ch[i]);
        }
    }
    let mut total = 0.0;
    for i in 0..LANES {
        total += f64::from((a0[i] + a1[i]) + (a2[i] + a3[i]));
    }
    total
}
