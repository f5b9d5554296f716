//! Latency of the gateway service: a record arrives on the gateway's UDP socket (loopback) →
//! UDP input → pipeline (decode; DSP for sample records) → tracker → on-measurement schedule
//! → codec → output queue → the sink's `send`. Ping-pong, one record in flight at a time, so
//! no queueing is measured: p50 / p99 / max over 10 000 records, for Doppler records and for
//! 3 × 1024-sample I/Q records.
//!
//! "Arrival" is when the sender's `send()` returns: on loopback the kernel has queued the
//! datagram on the gateway's socket by then. The table also gives the time from the `send()`
//! call (which adds the kernel's copy of a 12 KB datagram) and the pipeline alone (decode +
//! DSP in a tight loop, no I/O), so the parts can be told apart.
//!
//! Beside each kind, the machine's floor: the same ping-pong through a bare tokio UDP task that
//! only tells the bench thread (the same runtime, socket, channel and wake-ups, no gateway
//! work). On a VM most of the p99 is the hypervisor waking an idle vCPU, which no code in the
//! gateway can shorten; the "÷ floor" column is the gateway's own share, comparable between
//! machines where the absolute figures are not.
//!
//! `cargo bench --bench service_latency` prints a markdown table; with
//! `TLDV_BENCH_DOCS=docs/performance.md` it also replaces the table between the
//! `<!-- latency:begin -->` / `<!-- latency:end -->` markers of that file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a panic is the failure report

#[path = "common/mod.rs"]
mod common;
use common::{pipeline_alone, records};

use std::net::UdpSocket;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tldv::app::assemble::{build_encoder, build_pipeline};
use tldv::app::config::Config;
use tldv::bus::queue::Output;
use tldv::bus::{BusError, FrameSink, Timestamp};
use tldv::codec::CanFrame;
use tldv::service::input::{self, InputSetup};
use tldv::service::run_with;

/// Tells the bench thread when a frame reaches the bus.
struct Notify(mpsc::Sender<Instant>);

impl FrameSink for Notify {
    fn send(&mut self, _: &CanFrame, _: Timestamp) -> Result<(), BusError> {
        let _ = self.0.send(Instant::now());
        Ok(())
    }
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free UDP port")
}

/// Latencies of one run, each sorted.
struct Latencies {
    /// From the sender's `send()` returning (the record is on the gateway's socket).
    from_arrival: Vec<Duration>,
    /// From the sender's `send()` call.
    from_send_call: Vec<Duration>,
}

/// Start a task on a runtime of one worker (the service's input and loop share one) with the
/// channel it tells the bench thread on and a stop signal (`start` returns the UDP port it
/// listens on and the task), ping-pong `recs` at it, stop it.
fn run_ping_pong<T: Send + 'static>(
    kind: &str,
    recs: &[Vec<u8>],
    n: usize,
    start: impl FnOnce(
        &tokio::runtime::Runtime,
        mpsc::Sender<Instant>,
        tokio::sync::oneshot::Receiver<()>,
    ) -> (u16, tokio::task::JoinHandle<T>),
) -> Latencies {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let (tx, rx) = mpsc::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (port, task) = start(&rt, tx, stop_rx);
    std::thread::sleep(Duration::from_millis(200));
    let lat = ping_pong(kind, port, recs, n, &rx);
    let _ = stop_tx.send(());
    let _ = rt.block_on(task);
    rt.shutdown_timeout(Duration::from_millis(300));
    lat
}

fn measure(kind: &str, recs: &[Vec<u8>], n: usize, input_extra: &str) -> Latencies {
    let port = free_port();
    let text = format!(
        "[input]\nsource = \"udp://127.0.0.1:{port}\"\n{input_extra}[dsp]\ndirection = \"iq\"\n[log]\nsummary_interval_s = 0\n\
         [output.messages.TLDV_Velocity]\nsend = \"on_measurement\"\nmin_interval_ms = 0\n\
         [output.messages.TLDV_Angles]\nenabled = false\n[output.messages.TLDV_Quality]\nenabled = false\n\
         [output.messages.TLDV_Doppler]\nenabled = false\n[output.messages.TLDV_Distance]\nenabled = false\n\
         [output.messages.TLDV_Info]\nenabled = false\n[output.messages.TLDV_Time]\nenabled = false\n\
         [output.messages.TLDV_Path]\nenabled = false\n"
    );
    let config = Config::from_toml(&text, "bench").expect("config");
    run_ping_pong(kind, recs, n, |rt, tx, stop_rx| {
        let service = rt.spawn(async move {
            let (encoder, db) = build_encoder(&config).expect("encoder");
            let pipeline = build_pipeline(&config, 3).expect("pipeline");
            let setup = InputSetup::from_config(&config, db).expect("input setup");
            let src = config.input.source.clone();
            let (inputs, events) = input::start(&src, pipeline, setup).expect("input");
            let output = Output::new(Box::new(Notify(tx)), None, 64, Duration::from_millis(200));
            let summary = run_with(&config, encoder, output, events, async {
                let _ = stop_rx.await;
            })
            .await;
            inputs.shutdown().await;
            summary
        });
        (port, service)
    })
}

/// The floor of [`measure`] on this machine: the same ping-pong through a tokio task that
/// receives each datagram and at once tells the bench thread, with no gateway behind it.
/// `hold_us`: the wake-up latency held meanwhile, as the gateway's `cpu_latency_us`.
fn measure_floor(recs: &[Vec<u8>], n: usize, hold_us: Option<u32>) -> Latencies {
    let _held = hold_us.and_then(tldv::service::cpu_latency::hold_logged);
    run_ping_pong("floor", recs, n, |rt, tx, stop_rx| {
        let sock = rt
            .block_on(tokio::net::UdpSocket::bind("127.0.0.1:0"))
            .expect("floor socket");
        let port = sock.local_addr().expect("floor address").port();
        let echo = rt.spawn(async move {
            let mut buf = vec![0u8; 65_536];
            let run = async {
                while sock.recv_from(&mut buf).await.is_ok() {
                    let _ = tx.send(Instant::now());
                }
            };
            tokio::select! {
                _ = run => {}
                _ = stop_rx => {}
            }
        });
        (port, echo)
    })
}

/// Send `n` (+ [`WARMUP`]) records to `port` one at a time, each after the frame of the one
/// before reached `rx`; the latencies, sorted.
fn ping_pong(
    kind: &str,
    port: u16,
    recs: &[Vec<u8>],
    n: usize,
    rx: &mpsc::Receiver<Instant>,
) -> Latencies {
    let sock = UdpSocket::bind("127.0.0.1:0").expect("sender");
    sock.connect(("127.0.0.1", port)).expect("connect");
    let mut from_arrival = Vec::with_capacity(n);
    let mut from_send_call = Vec::with_capacity(n);
    for i in 0..n + WARMUP {
        let rec = &recs[i % recs.len()];
        // Only this record's frame may be timed: anything queued before it (a cyclic
        // message the config left on) would read as a 0 µs latency.
        while rx.try_recv().is_ok() {}
        let t0 = Instant::now();
        sock.send(rec).expect("send");
        let t_sent = Instant::now();
        let t1 = rx
            .recv_timeout(Duration::from_secs(2))
            .unwrap_or_else(|_| panic!("{kind}: no frame for record {i}"));
        if i >= WARMUP {
            from_arrival.push(t1.saturating_duration_since(t_sent));
            from_send_call.push(t1 - t0);
        }
    }
    from_arrival.sort();
    from_send_call.sort();
    Latencies {
        from_arrival,
        from_send_call,
    }
}

/// Records sent before the measured ones.
const WARMUP: usize = 200;

fn pct(v: &[Duration], p: f64) -> f64 {
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i].as_secs_f64() * 1e6
}

/// One table row: `label`, the pipeline alone, the latencies of one run and the floor
/// measured beside it.
fn row(label: &str, alone: &[Duration], lat: &Latencies, floor: &Latencies) -> String {
    let a = &lat.from_arrival;
    let f = &floor.from_arrival;
    format!(
        "| {label} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} · {:.1} | {:.2} |",
        a.len(),
        pct(alone, 0.5),
        pct(a, 0.5),
        pct(a, 0.99),
        pct(a, 1.0),
        pct(a, 0.99) / 200.0,
        pct(&lat.from_send_call, 0.99),
        pct(f, 0.5),
        pct(f, 0.99),
        pct(a, 0.99) / pct(f, 0.99),
    )
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing special: keep
    // that run short so it only proves the bench works.
    let quick = !std::env::args().any(|a| a == "--bench");
    let n = if quick { 200 } else { 10_000 };
    let mut rows = Vec::new();
    for (kind, label) in [
        ("doppler", "Doppler record (3 beams)"),
        ("samples", "3 × 1024 I/Q ci16 samples"),
    ] {
        // One record per send, never replayed: a record repeated makes the head clock jump
        // back, which the service treats as a clock fault (issue 25) and sends nothing for.
        let recs = records(kind, n + WARMUP);
        let alone = pipeline_alone(&recs, n);
        // The kernel's default, then with the CPU wake-up latency held at 0 µs (needs
        // root: without it the service logs a warning and the row equals the first).
        // Each beside its floor, measured just before it under the same request.
        for (extra, hold, how) in [
            ("", None, ""),
            ("cpu_latency_us = 0\n", Some(0), ", `cpu_latency_us = 0`"),
        ] {
            let floor = measure_floor(&recs, n, hold);
            let lat = measure(kind, &recs, n, extra);
            rows.push(row(&format!("{label}{how}"), &alone, &lat, &floor));
        }
    }
    let table = format!(
        "| record | n | pipeline alone p50 (µs) | arrival → sink p50 (µs) | p99 (µs) | max (µs) | \
         p99 / 200 µs target | from send() call p99 (µs) | floor p50 · p99 (µs) | p99 ÷ floor p99 |\n\
         |---|---|---|---|---|---|---|---|---|---|\n{}\n",
        rows.join("\n")
    );
    println!("{table}");
    common::update_docs(
        quick,
        "latency",
        "Service latency",
        "UDP loopback → sink, on-measurement mode, one record in flight, release build (`TLDV_BENCH_DOCS=docs/performance.md cargo bench --bench service_latency`):",
        &table,
    );
}
