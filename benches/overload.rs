//! Overload (issue 14 item 4): the head sends 3 × 1024-sample I/Q records over UDP faster
//! than the gateway processes them. The sustainable rate is measured first: the records per
//! second the whole service gets through when offered the DSP's own throughput (one core's
//! decode + DSP per record, no I/O) — on a 2-core machine the sender, the kernel's loopback
//! and the service share the cores, so that is well below the DSP's figure. Then 1×, 2× and
//! 4× that rate for 2 s each, through the whole service with the default cyclic schedule:
//!
//! - drops: records the input queue dropped (the oldest, `InputEvent::Overrun`) and what is
//!   left unaccounted (the kernel's socket buffer full), as a share of those sent;
//! - latency: from a record's `send()` to its measurement leaving the input (queue wait +
//!   DSP), p50 / p99 / max over the processed records;
//! - the schedule: `TLDV_Velocity` frames per second at the sink (100 expected) and the
//!   longest gap between two;
//! - memory: the queue holds at most `input.queue_records` buffers (by construction).
//!
//! `cargo bench --bench overload` prints a markdown table; with
//! `TLDV_BENCH_DOCS=docs/performance.md` it also replaces the table between the
//! `<!-- overload:begin -->` / `<!-- overload:end -->` markers of that file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a panic is the failure report

#[path = "common/mod.rs"]
mod common;
use common::{pipeline_alone, records};

use std::net::UdpSocket;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tldv::app::assemble::{build_encoder, build_pipeline};
use tldv::app::config::Config;
use tldv::bus::queue::Output;
use tldv::bus::{BusError, FrameSink, Timestamp};
use tldv::codec::CanFrame;
use tldv::service::input::{self, InputEvent, InputSetup};
use tldv::service::run_with;

/// `TLDV_Velocity`'s CAN ID (dbc/tldv.dbc).
const VELOCITY_ID: u32 = 0x300;

/// Records when each `TLDV_Velocity` frame reaches the bus.
struct Frames(Arc<Mutex<Vec<Instant>>>);

impl FrameSink for Frames {
    fn send(&mut self, f: &CanFrame, _: Timestamp) -> Result<(), BusError> {
        use embedded_can::{Frame, Id};
        if matches!(f.id(), Id::Standard(id) if u32::from(id.as_raw()) == VELOCITY_ID) {
            self.0.lock().unwrap().push(Instant::now());
        }
        Ok(())
    }
}

/// The pipeline's median time per record (decode + DSP, no I/O).
fn per_record(recs: &[Vec<u8>]) -> Duration {
    let v = pipeline_alone(recs, 1000);
    v[v.len() / 2]
}

/// Sequence numbers come from the records; rewrite them so each send has its own.
fn with_sequence(rec: &[u8], seq: u64, out: &mut Vec<u8>) {
    let mut view = tldv::head::protocol::record::decode(rec).expect("record");
    view.header.sequence = seq;
    view.header.timestamp_ns = seq * 1_000_000;
    out.clear();
    view.encode_into(out);
}

struct Row {
    rate: f64,
    sent: u64,
    processed: u64,
    overruns: u64,
    latency: Vec<Duration>,
    velocity_per_s: f64,
    max_gap: Duration,
}

fn run(recs: &[Vec<u8>], rate: f64, secs: f64, queue: usize) -> Row {
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .unwrap();
    let text = format!(
        "[input]\nsource = \"udp://127.0.0.1:{port}\"\nqueue_records = {queue}\n\
         [dsp]\ndirection = \"iq\"\n[log]\nsummary_interval_s = 0\n"
    );
    let config = Config::from_toml(&text, "bench").expect("config");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let frames = Arc::new(Mutex::new(Vec::new()));
    let seen: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::default();
    let overruns = Arc::new(Mutex::new(0u64));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (cfg, fr, sn, ov) = (
        config.clone(),
        frames.clone(),
        seen.clone(),
        overruns.clone(),
    );
    let service = rt.spawn(async move {
        let (encoder, db) = build_encoder(&cfg).unwrap();
        let pipeline = build_pipeline(&cfg, 3).unwrap();
        let setup = InputSetup::from_config(&cfg, db).unwrap();
        let src = cfg.input.source.clone();
        let (inputs, mut events) = input::start(&src, pipeline, setup).unwrap();
        // Note each event, then hand it on to the service loop.
        let (tx, rx) = tokio::sync::mpsc::channel(1024);
        let tap = tokio::spawn(async move {
            while let Some(ev) = events.recv().await {
                match &ev {
                    InputEvent::Measurement(m) => {
                        sn.lock().unwrap().push((m.sequence, Instant::now()))
                    }
                    InputEvent::Overrun(n) => *ov.lock().unwrap() += n,
                    _ => {}
                }
                if tx.send(ev).await.is_err() {
                    break;
                }
            }
        });
        let output = Output::new(Box::new(Frames(fr)), None, 256, Duration::from_millis(200));
        let summary = run_with(&cfg, encoder, output, rx, async {
            let _ = stop_rx.await;
        })
        .await;
        inputs.shutdown().await;
        tap.abort();
        summary
    });
    std::thread::sleep(Duration::from_millis(200));
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    let n = (rate * secs) as u64;
    let period = Duration::from_secs_f64(1.0 / rate);
    let mut sent_at = Vec::with_capacity(n as usize);
    let mut buf = Vec::new();
    let t0 = Instant::now();
    for k in 0..n {
        with_sequence(&recs[k as usize % recs.len()], k, &mut buf);
        let due = t0 + period.mul_f64(k as f64);
        if let Some(w) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(w);
        }
        sock.send(&buf).unwrap();
        sent_at.push(Instant::now());
    }
    let end = Instant::now();
    std::thread::sleep(Duration::from_millis(300));
    let _ = stop_tx.send(());
    let _ = rt.block_on(service);
    rt.shutdown_timeout(Duration::from_millis(300));
    let seen = seen.lock().unwrap();
    let mut latency: Vec<Duration> = seen
        .iter()
        .filter_map(|(seq, t)| {
            sent_at
                .get(*seq as usize)
                .map(|s| t.saturating_duration_since(*s))
        })
        .collect();
    latency.sort();
    let frames = frames.lock().unwrap();
    let during: Vec<Instant> = frames
        .iter()
        .copied()
        .filter(|t| *t >= t0 && *t <= end)
        .collect();
    let max_gap = during
        .windows(2)
        .map(|w| w[1] - w[0])
        .max()
        .unwrap_or_default();
    let overruns = *overruns.lock().unwrap();
    Row {
        rate,
        sent: n,
        processed: seen.len() as u64,
        overruns,
        latency,
        velocity_per_s: during.len() as f64 / (end - t0).as_secs_f64(),
        max_gap,
    }
}

fn ms(v: &[Duration], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() as f64 - 1.0) * p).round() as usize].as_secs_f64() * 1e3
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` does not: keep that run short.
    let quick = !std::env::args().any(|a| a == "--bench");
    let secs = if quick { 0.3 } else { 2.0 };
    let queue = 16;
    let recs = records("samples", 64);
    let t = per_record(&recs);
    let dsp_rate = 1.0 / t.as_secs_f64();
    let probe = run(&recs, dsp_rate, secs, queue);
    let sustainable = probe.processed as f64 / secs;
    let mut rows = Vec::new();
    for factor in [1.0, 2.0, 4.0] {
        let r = run(&recs, factor * sustainable, secs, queue);
        let kernel = r.sent - r.processed - r.overruns.min(r.sent - r.processed);
        rows.push(format!(
            "| {factor}× ({:.0}/s) | {} | {} ({:.1} %) | {} ({:.1} %) | {} ({:.1} %) | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} |",
            r.rate,
            r.sent,
            r.processed,
            100.0 * r.processed as f64 / r.sent as f64,
            r.overruns,
            100.0 * r.overruns as f64 / r.sent as f64,
            kernel,
            100.0 * kernel as f64 / r.sent as f64,
            ms(&r.latency, 0.5),
            ms(&r.latency, 0.99),
            ms(&r.latency, 1.0),
            r.velocity_per_s,
            r.max_gap.as_secs_f64() * 1e3,
        ));
    }
    let table = format!(
        "DSP alone: {:.0} µs per 3 × 1024 I/Q record (median, one core) = {dsp_rate:.0} records/s; offered that, the \
         service processed {sustainable:.0} records/s: the sustainable rate (1×). `input.queue_records` = {queue}; {secs} s per row.\n\n\
         | offered | sent | processed | dropped by the queue (oldest) | lost in the kernel | latency p50 (ms) | p99 (ms) | max (ms) | TLDV_Velocity frames/s | longest gap (ms) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n{}\n",
        t.as_secs_f64() * 1e6,
        rows.join("\n")
    );
    println!("{table}");
    common::update_docs(
        quick,
        "overload",
        "Overload: input faster than processing (issue 14)",
        "UDP loopback, the whole service, release build (`TLDV_BENCH_DOCS=docs/performance.md cargo bench --bench overload`):",
        &table,
    );
}
