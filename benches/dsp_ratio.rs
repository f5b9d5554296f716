//! The DSP cost as a ratio that survives a noisy machine (issue 23 item 1): the default
//! 3-beam pipeline (real and I/Q, the blocks of `dsp_throughput`) over one real FFT
//! (realfft, f32, N = 1024), timed in interleaved rounds. Each round times `REPS` FFTs, then
//! `REPS` real 3-beam blocks, then `REPS` I/Q ones, so that a slow spell of the host (another
//! guest on the same core) slows the numerator and the denominator of a round together; the
//! ratio reported is the median over rounds of each round's ratio, beside min ÷ min.
//!
//! Criterion (`dsp_throughput`) runs each bench for seconds on its own. On the shared 2-vCPU
//! Zen 1 VM here (2026-12-24), separate criterion runs of one build gave the FFT 2.3–3.8 µs
//! and the I/Q ratio 6.2–9.4×; nine runs of this bench on that build gave 8.79–8.89× while
//! the host was steady, and two more 7.97× and 8.59× when it was not.
//!
//! `cargo bench --bench dsp_ratio` prints a markdown table (`-- --json`: one JSON object;
//! `-- --rounds R`, default 400). `cargo test --benches` runs a few rounds only, to prove it
//! works.

#![allow(clippy::unwrap_used, clippy::expect_used)] // bench code: a panic is the failure report

#[path = "common/dsp_blocks.rs"]
mod dsp_blocks;
use dsp_blocks::{blocks, estimate, estimators, N};

use realfft::RealFftPlanner;
use std::hint::black_box;
use std::time::Instant;

/// Calls per timed stretch: long enough to dwarf `Instant::now()`, short enough that a round
/// (≈ 4 ms) rarely straddles a change of the host's load.
const REPS: usize = 100;

/// Sorted copy's median.
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Seconds per call of `f`, over `REPS` calls.
fn per_call(mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    for _ in 0..REPS {
        f();
    }
    t.elapsed().as_secs_f64() / REPS as f64
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = !args.iter().any(|a| a == "--bench");
    let json = args.iter().any(|a| a == "--json");
    let rounds = match args.iter().position(|a| a == "--rounds") {
        Some(i) => args
            .get(i + 1)
            .and_then(|v| v.parse().ok())
            .filter(|&r: &usize| r > 0)
            .expect("--rounds takes a positive count"),
        None if quick => 5,
        None => 400,
    };
    let fft = RealFftPlanner::<f32>::new().plan_fft_forward(N);
    let mut input = vec![0.5f32; N];
    let mut out = fft.make_output_vec();
    let mut scratch = fft.make_scratch_vec();
    let kinds = [("real", true), ("iq", false)];
    let mut setups: Vec<_> = kinds
        .iter()
        .map(|&(_, real)| {
            let data = blocks(real);
            (estimators(real, &data), data, real)
        })
        .collect();
    let mut t_fft = Vec::with_capacity(rounds);
    let mut t_kind = vec![Vec::with_capacity(rounds); kinds.len()];
    for _ in 0..rounds {
        // As in `dsp_throughput`: realfft uses its input as scratch, so each call transforms
        // what the one before left there.
        t_fft.push(per_call(|| {
            let _ = fft.process_with_scratch(black_box(&mut input), &mut out, &mut scratch);
        }));
        for ((beams, data, real), t) in setups.iter_mut().zip(&mut t_kind) {
            t.push(per_call(|| {
                for (e, d) in beams.iter_mut().zip(data.iter()) {
                    black_box(estimate(e, *real, black_box(d)));
                }
            }));
        }
    }
    let block_us = N as f64 / 10e6 * 1e6;
    let fft_us = (min(&t_fft) * 1e6, median(&t_fft) * 1e6);
    let rows: Vec<_> = kinds
        .iter()
        .zip(&t_kind)
        .map(|(&(name, _), t)| {
            let paired: Vec<f64> = t.iter().zip(&t_fft).map(|(a, b)| a / b).collect();
            let (lo, med) = (min(t) * 1e6, median(t) * 1e6);
            (
                name,
                lo,
                med,
                lo / fft_us.0,
                median(&paired),
                block_us / med,
            )
        })
        .collect();
    if json {
        let kinds: Vec<String> = rows
            .iter()
            .map(|(name, lo, med, mm, paired, rtf)| {
                format!(
                    "\"{name}\": {{\"min_us\": {lo:.4}, \"median_us\": {med:.4}, \"min_over_min\": {mm:.4}, \
                     \"paired_median\": {paired:.4}, \"rtf\": {rtf:.3}}}"
                )
            })
            .collect();
        println!(
            "{{\"rounds\": {rounds}, \"reps\": {REPS}, \"fft_min_us\": {:.4}, \"fft_median_us\": {:.4}, {}}}",
            fft_us.0,
            fft_us.1,
            kinds.join(", ")
        );
        return;
    }
    println!(
        "{rounds} interleaved rounds of {REPS} calls each (`cargo bench --bench dsp_ratio`):\n"
    );
    println!("| what | min µs | median µs | min ÷ FFT min | per-round ratio, median (target ≤ 8) | real-time factor (median) |");
    println!("|---|---:|---:|---:|---:|---:|");
    for (name, lo, med, mm, paired, rtf) in &rows {
        println!("| 3 beams, {name} i16, default pipeline | {lo:.2} | {med:.2} | {mm:.2} | {paired:.2} | {rtf:.1} |");
    }
    println!(
        "| 1 real FFT (realfft, f32) | {:.2} | {:.2} | 1 | 1 | – |",
        fft_us.0, fft_us.1
    );
}
