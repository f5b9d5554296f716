//! CAN error frames on the output interface reach `TLDV_Quality.State`: a sink that
//! delivers constructed SocketCAN error frames (vcan cannot produce them) behind the
//! gateway core, with a healthy three-beam measurement every 10 ms. Bus-off must read
//! `fault`, error passive `degraded`, and after the restart the state returns to `ok` once
//! the recovery hold has passed.

use embedded_can::Frame;
use nalgebra::Vector3;
use socketcan::{CanAnyFrame, CanErrorFrame};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
use tldv::app::assemble::{build_core, build_encoder};
use tldv::app::config::Config;
use tldv::bus::health::{BusHealth, RECOVERY_HOLD};
use tldv::bus::memory::MemorySink;
use tldv::bus::queue::Output;
use tldv::bus::socketcan::feed_error_frame;
use tldv::bus::{BusError, FrameSink, Timestamp};
use tldv::codec::{CanFrame, Database};
use tldv::gateway::core::Core;
use tldv::gateway::tracker::Measurement;
use tldv::physics::geometry::Attitude;
use tldv::signals::DEFAULT_DBC;

/// A memory sink whose `poll_health` delivers the error frames queued in `pending`.
struct FaultySink {
    frames: MemorySink,
    pending: Arc<Mutex<Vec<CanAnyFrame>>>,
}

impl FrameSink for FaultySink {
    fn send(&mut self, frame: &CanFrame, at: Timestamp) -> Result<(), BusError> {
        self.frames.send(frame, at)
    }

    fn poll_health(&mut self, health: &mut BusHealth, now: Instant) {
        for f in self.pending.lock().unwrap().drain(..) {
            feed_error_frame("can0", &f, health, now);
        }
    }
}

fn error_frame(class: u32, data: &[u8]) -> CanAnyFrame {
    CanAnyFrame::Error(CanErrorFrame::new_error(class, data).unwrap())
}

#[test]
fn bus_off_and_error_passive_show_in_the_quality_state() {
    let cfg = Config::from_toml(
        "[input]\nsource = \"stdin\"\n[log]\nsummary_interval_s = 0\n",
        "test.toml",
    )
    .unwrap();
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let quality = db.message_by_name("TLDV_Quality").unwrap().clone();
    let state_sig = quality.signals[quality.signal_index("State").unwrap()].clone();
    let geometry = cfg.geometry.build().unwrap();
    let (encoder, _) = build_encoder(&cfg).unwrap();
    let frames = MemorySink::new();
    let pending = Arc::new(Mutex::new(Vec::new()));
    let sink = FaultySink {
        frames: frames.clone(),
        pending: pending.clone(),
    };
    let output = Output::new(Box::new(sink), None, 256, Duration::from_millis(200));
    let t0 = Instant::now();
    let mut core = build_core(&cfg, encoder, output, t0, SystemTime::now()).unwrap();

    // Run 0..until_ms, a measurement every 10 ms; return the State values sent.
    let mut seq = 0;
    let mut run = |core: &mut Core, from_ms: u64, to_ms: u64| -> Vec<f64> {
        frames.take();
        for ms in (from_ms..to_ms).step_by(10) {
            let now = t0 + Duration::from_millis(ms);
            seq += 1;
            let f = geometry.forward(&Vector3::new(10.0, 0.0, 0.0), &Attitude::LEVEL);
            let mut m = Measurement::empty(3, ms * 1_000_000, seq);
            for (b, &fb) in f.iter().enumerate() {
                m.doppler_hz[b] = fb;
                m.valid[b] = true;
                m.snr_db[b] = Some(25.0);
                m.sigma_hz[b] = Some(500.0);
            }
            core.on_measurement(&m, now);
            while let Some(d) = core.next_deadline().filter(|d| *d <= now) {
                core.tick(d).unwrap();
            }
        }
        frames
            .take()
            .iter()
            .filter(|(_, f)| f.id() == quality.id)
            .filter_map(|(_, f)| state_sig.decode(f.data()))
            .collect()
    };
    let (ok, degraded, fault) = (1.0, 2.0, 4.0);

    let healthy = run(&mut core, 0, 500);
    assert!(!healthy.is_empty());
    assert!(healthy[5..].iter().all(|s| *s == ok), "{healthy:?}");

    let inject = |class, data: &[u8]| pending.lock().unwrap().push(error_frame(class, data));
    // Some States were sent, and all of them were `want`.
    let all = |states: &[f64], want: f64| !states.is_empty() && states.iter().all(|s| *s == want);

    // TX error passive (CAN_ERR_CRTL with data[1] = TX_PASSIVE, counters 130/0).
    inject(
        libc::CAN_ERR_CRTL | libc::CAN_ERR_CNT,
        &[0, libc::CAN_ERR_CRTL_TX_PASSIVE as u8, 0, 0, 0, 0, 130, 0],
    );
    let passive = run(&mut core, 500, 1000);
    assert!(all(&passive, degraded), "{passive:?}");

    // Bus-off: every State sent while it lasts is fault.
    inject(libc::CAN_ERR_BUSOFF, &[]);
    let off = run(&mut core, 1000, 1500);
    assert!(all(&off, fault), "{off:?}");

    // Restarted: degraded during the recovery hold, then ok again.
    inject(libc::CAN_ERR_RESTARTED, &[]);
    let hold_ms = RECOVERY_HOLD.as_millis() as u64;
    let recovering = run(&mut core, 1500, 1500 + hold_ms - 20);
    assert!(all(&recovering, degraded), "{recovering:?}");
    let back = run(&mut core, 1500 + hold_ms + 20, 1500 + hold_ms + 500);
    assert!(all(&back, ok), "{back:?}");
}
