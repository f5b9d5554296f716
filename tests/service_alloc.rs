//! The hot path of the service — record bytes → pipeline (decode, DSP) → tracker → schedule →
//! codec → output queue → sink — allocates nothing per record once warmed up. Counted by an
//! instrumented global allocator; this binary holds a single test so no other thread
//! allocates meanwhile.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a panic is the failure report

use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;
use std::time::{Duration, Instant, SystemTime};
use tldv::app::assemble::{build_core, build_encoder, build_pipeline};
use tldv::app::config::Config;
use tldv::bus::queue::Output;
use tldv::bus::{BusError, FrameSink, Timestamp};
use tldv::codec::CanFrame;
use tldv::sim::{Scenario, Simulator};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Counts frames, stores nothing.
struct Null(u64);

impl FrameSink for Null {
    fn send(&mut self, _: &CanFrame, _: Timestamp) -> Result<(), BusError> {
        self.0 += 1;
        Ok(())
    }
}

#[test]
fn steady_state_processing_allocates_nothing() {
    let text = include_str!("../config/scenarios/straight.toml");
    let scenario = Scenario::from_toml_str(text, "straight").expect("scenario");
    let mut sim = Simulator::new(&scenario).expect("sim");
    let records: Vec<Vec<u8>> = (0..300)
        .map(|_| {
            let mut b = Vec::new();
            sim.next_record(&mut b).expect("synth").expect("record");
            b
        })
        .collect();
    let config = Config::from_toml(
        "[input]\nsource = \"stdin\"\n[dsp]\ndirection = \"iq\"\n[log]\nsummary_interval_s = 0\n",
        "t",
    )
    .expect("config");
    let (encoder, _) = build_encoder(&config).expect("encoder");
    let mut pipeline = build_pipeline(&config, 3).expect("pipeline");
    let output = Output::new(Box::new(Null(0)), None, 256, Duration::from_millis(200));
    let t0 = Instant::now();
    let mut core = build_core(&config, encoder, output, t0, SystemTime::now()).expect("core");
    let mut step = |k: usize, r: &[u8]| {
        let now = t0 + Duration::from_millis(k as u64);
        let m = pipeline.process(r).expect("record");
        core.on_measurement(&m, now);
        core.tick(now).expect("tick");
    };
    // Warm-up: plans the FFTs and sizes every buffer.
    for (k, r) in records.iter().enumerate().take(100) {
        step(k, r);
    }
    let region = Region::new(GLOBAL);
    for (k, r) in records.iter().enumerate().skip(100) {
        step(k, r);
    }
    let stats = region.change();
    assert_eq!(
        (stats.allocations, stats.reallocations),
        (0, 0),
        "200 records of 3 × 1024 I/Q samples through the whole pipeline: {stats:?}"
    );
    // 300 ms of schedule: Velocity, Angles and Time 30 each, the 100 ms messages 3 × (7
    // Quality pages + 3 Doppler beams + 1 Distance + 1 Path) frames, Info 2: 128 frames
    // (TLDV_VelocityRaw is off by default), so frames really flowed through the measured
    // region.
    assert_eq!(core.summary().frames_sent, 128, "{:?}", core.summary());
}
