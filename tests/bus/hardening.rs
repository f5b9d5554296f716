//! Issue 14 in process: a second sender cannot change what the ECU sees, and systemd is told
//! READY / WATCHDOG / STOPPING through a fake `NOTIFY_SOCKET`.
//!
//! The gateway runs with a UDP input and a candump log output. The head (127.0.0.1) sends
//! Doppler records of vx = 10 m/s every 2 ms; once it is the head, an intruder on 127.0.0.2
//! sends −3 m/s records with its own sequence numbers, interleaved. Every valid `TLDV_Velocity`
//! must carry 10 m/s and `TLDV_Quality.RejectedSenders` must count every intruder datagram.

use crate::common::{doppler_record, signal_value};
use embedded_can::Frame;
use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tldv::app::config::Config;
use tldv::bus::candump::CandumpReader;
use tldv::codec::Database;
use tldv::service::sdnotify::Notifier;
use tldv::service::{run_notified, Notify};
use tldv::signals::DEFAULT_DBC;

fn record(cfg: &Config, vx: f64, seq: u64) -> Vec<u8> {
    doppler_record(&cfg.geometry.build().unwrap(), vx, seq, 2_000_000)
}

/// Datagrams received on the fake notify socket until `until` holds or 10 s pass.
fn wait_for(sock: &UnixDatagram, seen: &mut Vec<String>, until: impl Fn(&[String]) -> bool) {
    let t0 = Instant::now();
    let mut buf = [0u8; 256];
    while !until(seen) && t0.elapsed() < Duration::from_secs(10) {
        if let Ok(n) = sock.recv(&mut buf) {
            seen.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    }
}

#[test]
fn a_second_sender_is_rejected_and_counted_while_the_head_keeps_flowing_and_systemd_is_told() {
    let dir = tempfile::tempdir().unwrap();
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let log = dir.path().join("out.log");
    let text = format!(
        // I/Q: the head's 10 m/s at fs = 10 MHz lies above a real band (9.55 m/s), where a
        // start-up reading is ambiguous and refused (issue 19); this test is about senders.
        "[input]\nsource = \"udp://127.0.0.1:{port}\"\n[output]\ntarget = \"log:{}\"\n\
         [log]\nsummary_interval_s = 0\n[dsp]\ndirection = \"iq\"\n",
        log.display()
    );
    let cfg = Config::from_toml(&text, "test.toml").unwrap();
    let notify_path = dir.path().join("notify.sock");
    let notify_sock = UnixDatagram::bind(&notify_path).unwrap();
    notify_sock
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let notify = Notify {
        notifier: Arc::new(Notifier::new(notify_path.as_os_str()).unwrap()),
        watchdog: Some(Duration::from_millis(200)),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let service = rt.spawn(run_notified(
        cfg.clone(),
        async {
            let _ = stopped.await;
        },
        Some(notify),
    ));
    let mut seen = Vec::new();
    wait_for(&notify_sock, &mut seen, |s| {
        s.iter().any(|m| m == "READY=1")
    });
    assert_eq!(
        seen.first().map(String::as_str),
        Some("READY=1"),
        "{seen:?}"
    );

    let gw = format!("127.0.0.1:{port}");
    let head = UdpSocket::bind("127.0.0.1:0").unwrap();
    let intruder = UdpSocket::bind("127.0.0.2:0").unwrap();
    head.send_to(&record(&cfg, 10.0, 1), &gw).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let mut intruded = 0u64;
    for k in 0..150u64 {
        head.send_to(&record(&cfg, 10.0, 2 + k), &gw).unwrap();
        intruder
            .send_to(&record(&cfg, -3.0, 1000 + k), &gw)
            .unwrap();
        intruded += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    // Let the last records through and one more page-3 cycle (4 pages × 100 ms) pass.
    std::thread::sleep(Duration::from_millis(600));
    wait_for(&notify_sock, &mut seen, |s| {
        s.iter().filter(|m| *m == "WATCHDOG=1").count() >= 2
    });
    stop.send(()).unwrap();
    let summary = rt.block_on(service).unwrap().unwrap();
    wait_for(&notify_sock, &mut seen, |s| {
        s.iter().any(|m| m == "STOPPING=1")
    });
    assert!(
        seen.iter().filter(|m| *m == "WATCHDOG=1").count() >= 2,
        "watchdog notifications while running: {seen:?}"
    );
    assert_eq!(
        seen.last().map(String::as_str),
        Some("STOPPING=1"),
        "{seen:?}"
    );

    assert_eq!(summary.rejected, intruded, "{summary:?}");
    // Loopback does not lose datagrams at this rate; allow a couple on a loaded host.
    assert!(summary.measurements >= 148, "{summary:?}");

    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let vel = db.message_by_name("TLDV_Velocity").unwrap().id;
    let quality = db.message_by_name("TLDV_Quality").unwrap().id;
    let text = std::fs::read_to_string(&log).unwrap();
    let mut valid = 0;
    let mut rejected_on_bus = None;
    for r in CandumpReader::new(text.as_bytes()) {
        let f = r.unwrap().frame;
        if f.id() == vel && signal_value(&db, &f, "VxValid") == Some(1.0) {
            valid += 1;
            let vx = signal_value(&db, &f, "Vx").unwrap();
            // The head's 10 m/s, to the signal's 0.01 m/s resolution (exact Doppler input).
            assert!(
                (vx - 10.0).abs() <= 0.011,
                "a TLDV_Velocity carried {vx} m/s"
            );
        }
        if f.id() == quality {
            if let Some(n) = signal_value(&db, &f, "RejectedSenders") {
                rejected_on_bus = Some(n);
            }
        }
    }
    assert!(valid >= 20, "{valid} valid TLDV_Velocity frames");
    assert_eq!(
        rejected_on_bus,
        Some(intruded as f64),
        "RejectedSenders on the bus"
    );
}
