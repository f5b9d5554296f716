//! The gateway service in-process: an in-memory bus, events fed by the test, tokio time
//! paused so cycle times are exact. Covers cycle times, staleness and recovery, per-beam
//! degradation, the drop counter, on-measurement mode and shutdown.

use crate::common::signal_value as value;
use embedded_can::Frame;
use nalgebra::Vector3;
use std::time::Duration;
use tldv::app::assemble::build_encoder;
use tldv::app::config::Config;
use tldv::bus::memory::MemorySink;
use tldv::bus::queue::Output;
use tldv::bus::Timestamp;
use tldv::codec::{CanFrame, Database};
use tldv::gateway::core::RunSummary;
use tldv::gateway::pipeline::PipelineError;
use tldv::gateway::tracker::Measurement;
use tldv::physics::geometry::{Attitude, Geometry};
use tldv::service::input::InputEvent;
use tldv::service::run_with;
use tldv::signals::DEFAULT_DBC;
use tokio::sync::mpsc;

fn db() -> Database {
    Database::from_dbc_str(DEFAULT_DBC).expect("embedded DBC")
}

fn frames_named<'a>(
    db: &Database,
    frames: &'a [(Timestamp, CanFrame)],
    name: &str,
) -> Vec<&'a (Timestamp, CanFrame)> {
    let id = db.message_by_name(name).expect("message").id;
    frames.iter().filter(|(_, f)| f.id() == id).collect()
}

fn config(extra: &str) -> Config {
    let text = format!("[input]\nsource = \"stdin\"\n[log]\nsummary_interval_s = 0\n{extra}");
    Config::from_toml(&text, "test.toml").expect("config")
}

fn measurement(g: &Geometry, v: Vector3<f64>, t_ns: u64, seq: u64) -> Measurement {
    let mut m = Measurement::empty(3, t_ns, seq);
    let f = g.forward(&v, &Attitude::LEVEL);
    for (b, &fb) in f.iter().enumerate() {
        m.doppler_hz[b] = fb;
        m.valid[b] = true;
        m.snr_db[b] = Some(25.0);
        m.sigma_hz[b] = Some(500.0);
    }
    m
}

struct Harness {
    sink: MemorySink,
    tx: mpsc::Sender<InputEvent>,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<RunSummary, tldv::service::ServiceError>>,
    geometry: Geometry,
}

fn start(cfg: Config, sink: MemorySink, queue: usize) -> Harness {
    let (encoder, _) = build_encoder(&cfg).expect("encoder");
    let output = Output::new(
        Box::new(sink.clone()),
        None,
        queue,
        Duration::from_millis(200),
    );
    let (tx, rx) = mpsc::channel(64);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let geometry = cfg.geometry.build().expect("geometry");
    let task = tokio::spawn(async move {
        run_with(&cfg, encoder, output, rx, async {
            let _ = stopped.await;
        })
        .await
    });
    Harness {
        sink,
        tx,
        stop,
        task,
        geometry,
    }
}

impl Harness {
    async fn feed(&self, v: Vector3<f64>, t_ms: u64, seq: u64) {
        let m = measurement(&self.geometry, v, t_ms * 1_000_000, seq);
        self.tx
            .send(InputEvent::Measurement(m))
            .await
            .expect("service alive");
    }

    /// Feeds `v` as records `seqs` (sequence k at head time 10·k ms), one every 10 ms.
    async fn feed_every_10ms(&self, v: Vector3<f64>, seqs: std::ops::Range<u64>) {
        for k in seqs {
            self.feed(v, k * 10, k).await;
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    async fn finish(self) -> (RunSummary, Vec<(Timestamp, CanFrame)>) {
        let _ = self.stop.send(());
        let summary = self.task.await.expect("join").expect("service result");
        (summary, self.sink.frames())
    }
}

#[tokio::test(start_paused = true)]
async fn cycle_times_follow_the_dbc() {
    let h = start(config(""), MemorySink::new(), 256);
    let v = Vector3::new(20.0, 0.5, 0.0);
    h.feed_every_10ms(v, 0..100).await;
    let (_, frames) = h.finish().await;
    let db = db();
    // One second of paused time: 10 ms messages 100 (+1 for the send at t = 0 and at the end
    // there may be one more), 100 ms messages 10 (×7 pages for Quality, ×3 for Doppler),
    // 1000 ms Info 1 (×2 pages), each ±1 cycle for the boundaries.
    let count = |name| frames_named(&db, &frames, name).len();
    assert!(
        (100..=102).contains(&count("TLDV_Velocity")),
        "{}",
        count("TLDV_Velocity")
    );
    assert!((100..=102).contains(&count("TLDV_Angles")));
    assert!(
        (70..=77).contains(&count("TLDV_Quality")),
        "{}",
        count("TLDV_Quality")
    );
    assert!((10..=12).contains(&count("TLDV_Distance")));
    assert!((2..=4).contains(&count("TLDV_Info")));
    // Spacing of Velocity frames is exactly 10 ms (paused clock, µs timestamps).
    let vel = frames_named(&db, &frames, "TLDV_Velocity");
    for w in vel.windows(2).skip(1) {
        let dt = w[1].0.as_secs_f64() - w[0].0.as_secs_f64();
        assert!((dt - 0.010).abs() < 2e-6, "Velocity spacing {dt}");
    }
    // Values: vx 20 m/s within half a DBC step (0.005 m/s).
    let last = vel.last().expect("frames");
    assert!((value(&db, &last.1, "Vx").expect("vx") - 20.0).abs() <= 0.005);
    assert_eq!(value(&db, &last.1, "VxValid"), Some(1.0));
}

/// Live, one record whose head clock is 60 s ahead: every `TLDV_Velocity` after it was
/// invalid for the rest of the run, with nothing logged. Now the frames stay valid (the
/// record is taken at the time its sequence number gives), with vx right, and
/// `ClockJumpsAhead` is 1; then a head reboot (clock and sequence from 0) is followed too.
#[tokio::test(start_paused = true)]
async fn a_head_clock_jump_or_reboot_live_keeps_the_velocity_valid() {
    let h = start(config(""), MemorySink::new(), 256);
    let v = Vector3::new(15.0, 0.0, 0.0);
    for k in 0..100u64 {
        let t_ms = match k {
            30 => k * 10 + 60_000,
            // The head reboots at 600 ms: its clock and sequence restart at 0.
            60.. => (k - 60) * 10,
            _ => k * 10,
        };
        let seq = if k >= 60 { k - 60 } else { k };
        h.feed(v, t_ms, seq).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let (_, frames) = h.finish().await;
    let db = db();
    let vel = frames_named(&db, &frames, "TLDV_Velocity");
    let t0 = vel[0].0.as_secs_f64();
    let late: Vec<_> = vel
        .iter()
        .filter(|f| f.0.as_secs_f64() - t0 > 0.05)
        .collect();
    let valid = late
        .iter()
        .filter(|f| value(&db, &f.1, "VxValid") == Some(1.0))
        .count();
    // 50 ms in, the filter is running; from then on the 60 s glitch at 300 ms and the
    // reboot at 600 ms cost at most the two records held back after the reboot (20 ms,
    // inside the 50 ms input timeout): every frame valid.
    assert_eq!(valid, late.len(), "{valid} of {} valid", late.len());
    for f in &late {
        // Constant 15 m/s: within half a DBC step (0.005 m/s).
        assert!((value(&db, &f.1, "Vx").expect("vx") - 15.0).abs() <= 0.005);
    }
    let q = frames_named(&db, &frames, "TLDV_Quality");
    let last = |name| {
        q.iter()
            .filter_map(|f| value(&db, &f.1, name))
            .next_back()
            .expect("page 6 sent")
    };
    assert_eq!(
        (
            last("ClockJumpsAhead"),
            last("HeadReboots"),
            last("ClockJumpsBack")
        ),
        (1.0, 1.0, 0.0)
    );
}

#[tokio::test(start_paused = true)]
async fn stale_input_goes_no_signal_within_two_cycles_and_recovers() {
    let h = start(config(""), MemorySink::new(), 256);
    let v = Vector3::new(15.0, 0.0, 0.0);
    h.feed_every_10ms(v, 0..20).await;
    // Silence from 200 ms to 500 ms, then data again.
    tokio::time::sleep(Duration::from_millis(300)).await;
    h.feed_every_10ms(v, 50..70).await;
    let (summary, frames) = h.finish().await;
    let db = db();
    let vel = frames_named(&db, &frames, "TLDV_Velocity");
    let t0 = vel[0].0.as_secs_f64();
    let at = |f: &&(Timestamp, CanFrame)| f.0.as_secs_f64() - t0;
    // Last record at 190 ms; timeout 50 ms → invalid from 240 ms, and certainly by
    // 240 + 2 × 10 ms (two cycles).
    for f in vel.iter().filter(|f| (0.260..0.490).contains(&at(f))) {
        assert_eq!(value(&db, &f.1, "VxValid"), Some(0.0), "at {:.3}", at(f));
    }
    let invalid_from = vel
        .iter()
        .find(|f| value(&db, &f.1, "VxValid") == Some(0.0))
        .map(at)
        .expect("went invalid");
    assert!(invalid_from <= 0.260, "invalid only at {invalid_from}");
    // Recovered once data returns at 500 ms.
    let late: Vec<_> = vel.iter().filter(|f| at(f) > 0.52).collect();
    assert!(
        !late.is_empty()
            && late
                .iter()
                .all(|f| value(&db, &f.1, "VxValid") == Some(1.0))
    );
    let q = frames_named(&db, &frames, "TLDV_Quality");
    let states: Vec<f64> = q.iter().filter_map(|f| value(&db, &f.1, "State")).collect();
    assert!(states.contains(&3.0), "no_signal seen: {states:?}");
    assert_eq!(states.last(), Some(&1.0), "back to ok");
    // Sequence jumped from 19 to 50: 30 missing.
    assert_eq!(summary.sequence_gaps, 30);
}

#[tokio::test(start_paused = true)]
async fn one_beam_invalid_degrades_and_keeps_what_two_beams_give() {
    let h = start(config(""), MemorySink::new(), 256);
    let mut m = measurement(&h.geometry, Vector3::new(12.0, 0.3, 0.1), 0, 1);
    m.valid[2] = false;
    for k in 0..10u64 {
        m.sequence = k;
        m.head_time_ns = k * 10_000_000;
        h.tx.send(InputEvent::Measurement(m)).await.expect("alive");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let (_, frames) = h.finish().await;
    let db = db();
    let vel = frames_named(&db, &frames, "TLDV_Velocity");
    let last = &vel.last().expect("frames").1;
    // Beams 1 & 2 are the fore/aft pair: vx exact (within half a DBC step, 0.005 m/s).
    assert!((value(&db, last, "Vx").expect("vx") - 12.0).abs() <= 0.005);
    assert_eq!(value(&db, last, "VxValid"), Some(1.0));
    assert_eq!(value(&db, last, "VzValid"), Some(0.0));
    assert_eq!(value(&db, last, "VyValid"), Some(1.0));
    assert_eq!(value(&db, last, "VzAssumed"), Some(1.0));
    let q = frames_named(&db, &frames, "TLDV_Quality");
    let last_q = q
        .iter()
        .rev()
        .find(|f| value(&db, &f.1, "Beam3Valid").is_some())
        .expect("quality");
    assert_eq!(value(&db, &last_q.1, "State"), Some(2.0), "degraded");
    assert_eq!(value(&db, &last_q.1, "Beam3Valid"), Some(0.0));
}

#[tokio::test(start_paused = true)]
async fn a_full_bus_drops_oldest_never_stalls_and_reports_drops_on_the_bus() {
    // The sink holds 40 frames until the test drains it: a TX queue that stops draining
    // for 300 ms, then drains again.
    let sink = MemorySink::bounded(40);
    // 12 queued: one 100 ms cycle makes 13 frames (7 Quality pages, 3 Doppler beams,
    // Velocity, Angles, Distance), so a queue of 8 dropped every Quality page 2 even after
    // the bus drained, and the drop count never reached it.
    let h = start(config("[output]\nqueue_len = 12\n"), sink.clone(), 12);
    let mut seen = Vec::new();
    for k in 0..60u64 {
        h.feed(Vector3::new(10.0, 0.0, 0.0), k * 10, k).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
        if k >= 30 {
            seen.extend(sink.take());
        }
    }
    let (summary, rest) = h.finish().await;
    seen.extend(rest);
    let db = db();
    // In the blocked 300 ms about 80 frames are made (Velocity and Angles 30 each, the
    // 100 ms messages 3 times); 40 fill the sink, 12 wait, the rest are dropped.
    assert!(summary.frames_dropped >= 25, "{summary:?}");
    // The pipeline never stalled: every measurement was taken.
    assert_eq!(summary.measurements, 60);
    // Once the bus drains, fresh frames flow again and carry the drop count.
    let vel_after: Vec<_> = frames_named(&db, &seen, "TLDV_Velocity");
    assert!(
        vel_after.len() >= 25,
        "{} Velocity frames after the bus drained",
        vel_after.len()
    );
    let dropped_on_bus: Vec<f64> = frames_named(&db, &seen, "TLDV_Quality")
        .iter()
        .filter_map(|f| value(&db, &f.1, "FramesDropped"))
        .collect();
    let last = dropped_on_bus
        .last()
        .copied()
        .expect("Quality page 2 frames");
    assert!(
        last > 0.0 && last <= summary.frames_dropped as f64,
        "{dropped_on_bus:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn on_measurement_mode_sends_each_measurement_rate_limited() {
    let cfg =
        config("[output.messages.TLDV_Velocity]\nsend = \"on_measurement\"\nmin_interval_ms = 5\n");
    let h = start(cfg, MemorySink::new(), 256);
    // 20 measurements 2 ms apart: with a 5 ms limit about one in three leaves (≤ 40 ms / 5 ms + 1).
    for k in 0..20u64 {
        h.feed(Vector3::new(10.0, 0.0, 0.0), k * 2, k).await;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let (_, frames) = h.finish().await;
    let db = db();
    let vel = frames_named(&db, &frames, "TLDV_Velocity");
    assert!(
        (7..=9).contains(&vel.len()),
        "{} Velocity frames",
        vel.len()
    );
    for w in vel.windows(2) {
        let dt = w[1].0.as_secs_f64() - w[0].0.as_secs_f64();
        assert!(dt >= 0.005 - 2e-6, "rate limit broken: {dt}");
    }
}

#[tokio::test(start_paused = true)]
async fn malformed_input_is_counted_not_fatal_and_shutdown_is_prompt() {
    let h = start(config(""), MemorySink::new(), 256);
    for _ in 0..100 {
        let bad_crc = tldv::head::protocol::decode(&[0u8; 3]).expect_err("not a record");
        h.tx.send(InputEvent::Malformed(PipelineError::from(bad_crc).into()))
            .await
            .expect("alive");
    }
    h.feed(Vector3::new(5.0, 0.0, 0.0), 0, 1).await;
    // Past one 100 ms Quality cycle, so page 3 has gone out after the rejects.
    tokio::time::sleep(Duration::from_millis(120)).await;
    let t = tokio::time::Instant::now();
    let (summary, frames) = h.finish().await;
    assert!(
        t.elapsed() < Duration::from_millis(1),
        "shutdown took {:?}",
        t.elapsed()
    );
    assert_eq!(summary.malformed, 100);
    assert_eq!(summary.measurements, 1);
    // The ECU sees the count too: TLDV_Quality page 3, MalformedInputs (exact integer).
    let db = db();
    let on_bus: Vec<f64> = frames_named(&db, &frames, "TLDV_Quality")
        .iter()
        .filter_map(|f| value(&db, &f.1, "MalformedInputs"))
        .collect();
    assert_eq!(on_bus.last().copied(), Some(100.0), "{on_bus:?}");
}

#[test]
fn config_naming_an_unknown_message_is_refused() {
    let cfg = config("[output.messages.TLDV_Velocty]\ncycle_ms = 20\n");
    let (enc, _) = build_encoder(&cfg).expect("encoder");
    let e = tldv::app::assemble::send_plan(&cfg, &enc)
        .expect_err("typo")
        .to_string();
    assert!(
        e.contains("TLDV_Velocty") && e.contains("TLDV_Velocity"),
        "{e}"
    );
}

#[test]
fn a_dbc_without_a_needed_signal_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tmp");
    let p = dir.path().join("broken.dbc");
    std::fs::write(&p, DEFAULT_DBC.replace(" SG_ Vy ", " SG_ Vyy ")).expect("write");
    let cfg = config(&format!("[output]\ndbc = {:?}\n", p.display().to_string()));
    let e = tldv::report::chain(&build_encoder(&cfg).expect_err("must refuse"));
    assert!(e.contains("TLDV_Velocity") && e.contains("Vy"), "{e}");
}
