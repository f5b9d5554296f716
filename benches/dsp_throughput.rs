//! Throughput of the full default estimation pipeline (issue 3 item 5): one 3-beam block of
//! N = 1024 i16 samples per beam (load + checks + window + FFT + peak search +
//! Aboutanios–Mulgrew + image/DC fit + SNR + validity), real and I/Q input, and the bare
//! real FFT for scale. Real-time factor = (N / 10 MS/s) / time per 3-beam block; tools/bench-dsp
//! computes it from criterion's estimates.

// criterion_group! generates an undocumented `pub fn`.
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use realfft::RealFftPlanner;
use std::hint::black_box;

#[path = "common/dsp_blocks.rs"]
mod dsp_blocks;
use dsp_blocks::{blocks, estimate, estimators, N};

fn pipeline(c: &mut Criterion) {
    for (name, real) in [("real", true), ("iq", false)] {
        let data = blocks(real);
        let mut beams = estimators(real, &data);
        c.bench_function(&format!("dsp_3beam_{name}_i16_n1024"), |b| {
            b.iter(|| {
                for (e, d) in beams.iter_mut().zip(&data) {
                    black_box(estimate(e, real, black_box(d)));
                }
            })
        });
    }
    let fft = RealFftPlanner::<f32>::new().plan_fft_forward(N);
    let mut input = vec![0.5f32; N];
    let mut out = fft.make_output_vec();
    let mut scratch = fft.make_scratch_vec();
    c.bench_function("dsp_fft_real_f32_n1024", |b| {
        b.iter(|| {
            let _ = fft.process_with_scratch(black_box(&mut input), &mut out, &mut scratch);
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(40).measurement_time(std::time::Duration::from_secs(3));
    targets = pipeline
}
criterion_main!(benches);
