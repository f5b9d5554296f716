//! `tldv simulate` end to end: recording + truth, Doppler CSV, UDP, and bad scenarios.

use crate::common::{self, tldv};
use std::fs::File;
use std::io::BufReader;
use tldv::head::protocol::csv::{CsvReader, CsvRow};
use tldv::head::protocol::recording::RecordingReader;
use tldv::head::protocol::{decode, RecordKind};
use tldv::sim::truth;

fn scenario_path(name: &str) -> String {
    common::scenario_path(name).display().to_string()
}

fn simulate(args: &[&str]) -> std::process::Output {
    tldv(&[&["simulate"], args].concat())
}

/// `tldv simulate --scenario config/scenarios/<name>.toml ARGS`, which must succeed.
fn simulate_ok(name: &str, args: &[&str]) -> std::process::Output {
    let scenario = scenario_path(name);
    common::tldv_ok(&[&["simulate", "--scenario", &scenario], args].concat())
}

#[test]
fn writes_a_recording_with_truth() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.tldvrec");
    simulate_ok(
        "cornering",
        &["--out", rec.to_str().unwrap(), "--count", "25"],
    );
    let truths = truth::read_all(BufReader::new(
        File::open(dir.path().join("s.tldvrec.truth.csv")).unwrap(),
    ))
    .unwrap();
    assert_eq!(truths.len(), 25);
    let mut r = RecordingReader::new(BufReader::new(File::open(&rec).unwrap())).unwrap();
    assert!(r.info().creator.contains("cornering.toml"));
    let mut k = 0;
    while let Some((recv, v)) = r.next_record().unwrap() {
        assert_eq!(v.header.kind, RecordKind::RealSamples);
        assert_eq!(v.header.sequence, truths[k].sequence);
        assert!(
            recv > v.header.timestamp_ns,
            "received after the block was taken"
        );
        k += 1;
    }
    assert_eq!(k, 25);
}

#[test]
fn csv_output_follows_truth() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("d.csv");
    let tr = dir.path().join("t.csv");
    simulate_ok(
        "straight",
        &[
            "--csv",
            csv.to_str().unwrap(),
            "--truth",
            tr.to_str().unwrap(),
            "--duration",
            "0.2",
        ],
    );
    let truths = truth::read_all(BufReader::new(File::open(&tr).unwrap())).unwrap();
    assert_eq!(truths.len(), 200);
    let mut r = CsvReader::new(BufReader::new(File::open(&csv).unwrap())).unwrap();
    let mut row = CsvRow {
        t_s: 0.0,
        freqs_hz: Vec::new(),
    };
    let mut k = 0;
    while r.read_row(&mut row).unwrap() {
        let t = &truths[k];
        assert!((row.t_s - t.t_s).abs() < 1e-9);
        for (f, (ft, on)) in row.freqs_hz.iter().zip(t.doppler().iter().zip(t.signal())) {
            match f {
                // Simulated error is at the CRLB: σ ≈ 0.48 kHz at the nominal 0 dB (N = 1024,
                // fs = 40 MHz), up to ≈ 2.4 kHz in a fade at the N·SNR = 16 dB validity floor;
                // 15 kHz is 6 σ of the worst case. A one-block misalignment would also be
                // caught where the speed changes by 2.6 kHz per block only at ~1σ, so the
                // time column is checked separately above.
                Some(f) => assert!((f - ft).abs() < 15e3, "{f} vs {ft}"),
                None => assert!(!on, "empty cell only in a dropout"),
            }
        }
        k += 1;
    }
    assert_eq!(k, 200);
}

#[test]
fn streams_over_udp() {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let addr = sock.local_addr().unwrap().to_string();
    let child =
        std::thread::spawn(move || simulate_ok("standstill", &["--udp", &addr, "--count", "5"]));
    let mut buf = vec![0u8; 70_000];
    for k in 0..5 {
        let n = sock.recv(&mut buf).unwrap();
        let v = decode(&buf[..n]).unwrap();
        assert_eq!(v.header.sequence, k);
        assert_eq!(v.header.kind, RecordKind::RealSamples);
    }
    child.join().expect("tldv simulate --udp succeeds");
}

#[test]
fn bad_scenario_names_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(scenario_path("standstill")).unwrap();
    std::fs::write(
        &p,
        text.replace("fs_hz = 10.0e6", "fs_hz = 10.0e6\nfs_hzz = 1"),
    )
    .unwrap();
    let out = simulate(&["--scenario", p.to_str().unwrap(), "--out", "/dev/null"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("fs_hzz"), "{err}");

    let out = simulate(&["--scenario", &scenario_path("standstill")]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to do"));

    // An override that pushes the scenario out of range is reported with the file.
    let out = simulate(&[
        "--scenario",
        &scenario_path("standstill"),
        "--duration=-1",
        "--out",
        "/dev/null",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("duration_s"), "{err}");
}

#[test]
fn framed_output_is_the_stream_form() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("s.framed");
    simulate_ok("bumpy", &["--framed", f.to_str().unwrap(), "--count", "4"]);
    let mut r = BufReader::new(File::open(&f).unwrap());
    let mut buf = Vec::new();
    let mut k = 0;
    while tldv::head::protocol::stream::read_framed(&mut r, &mut buf).unwrap() {
        let v = decode(&buf).unwrap();
        assert_eq!(v.header.sequence, k);
        assert_eq!(v.header.n, 1024);
        k += 1;
    }
    assert_eq!(k, 4);
}

/// Two heads on one body for the CLI tests: `a` in front, cut in [5, 10) ms; `b` behind, its
/// clock 100 s ahead of body time (so a record's timestamp tells which head sent it).
const TWO_HEADS: &str = r#"
duration_s = 0.03
block_rate_hz = 1000.0
fs_hz = 10.0e6
n = 64
mode = "iq"
snr_db = [10.0, 10.0, 10.0]
seed = 3
[[motion]]
t_s = 0.0
vx_mps = 2.0
yaw_rate_dps = 10.0
[[heads]]
name = "a"
mounting = { position_m = [1.4, 0.0, 0.45] }
cuts = [{ from_s = 0.005, to_s = 0.010 }]
[[heads]]
name = "b"
mounting = { position_m = [-1.4, 0.0, 0.45] }
clock_offset_s = 100.0
"#;

/// `TWO_HEADS` written to `dir/two.toml`.
fn two_heads_file(dir: &std::path::Path) -> String {
    let p = dir.join("two.toml");
    std::fs::write(&p, TWO_HEADS).unwrap();
    p.display().to_string()
}

/// One datagram from `sock`.
fn recv_one(sock: &std::net::UdpSocket) -> Vec<u8> {
    let mut buf = vec![0u8; 70_000];
    let n = sock.recv(&mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Which head a `TWO_HEADS` record is from (by its clock), and its body time in ms.
fn head_and_ms(record: &[u8]) -> (char, u64) {
    let h = decode(record).unwrap().header;
    if h.timestamp_ns >= 100_000_000_000 {
        ('b', (h.timestamp_ns - 100_000_000_000) / 1_000_000)
    } else {
        ('a', h.timestamp_ns / 1_000_000)
    }
}

/// The records `a` and `b` of `TWO_HEADS` send, in body-time order (head order on a tie).
fn two_heads_order() -> Vec<(char, u64)> {
    (0..30u64)
        .flat_map(|k| {
            let a = (!(5..10).contains(&k)).then_some(('a', k));
            a.into_iter().chain([('b', k)])
        })
        .collect()
}

#[test]
fn two_heads_out_writes_each_head_and_the_body() {
    let dir = tempfile::tempdir().unwrap();
    let sc = two_heads_file(dir.path());
    let out = dir.path().join("run.tldvrec");
    let vlog = dir.path().join("run.vehicle.log");
    common::tldv_ok(&[
        "simulate",
        "--scenario",
        &sc,
        "--out",
        out.to_str().unwrap(),
        "--vehicle-log",
        vlog.to_str().unwrap(),
    ]);
    // The body's vehicle bus, as for one head: 100 frames/s over 30 ms.
    let lines = std::fs::read_to_string(&vlog).unwrap();
    assert_eq!(lines.lines().count(), 3, "{lines}");
    assert!(
        lines.starts_with("(0000000000.000000) can1 130#"),
        "{lines}"
    );
    let mut recv_of = Vec::new();
    for (name, count) in [("a", 25), ("b", 30)] {
        let truths = truth::read_all(BufReader::new(
            File::open(dir.path().join(format!("run.{name}.tldvrec.truth.csv"))).unwrap(),
        ))
        .unwrap();
        assert_eq!(truths.len(), count, "{name}");
        assert!(truths.iter().all(|t| t.point_v_mps.is_some()));
        let f = File::open(dir.path().join(format!("run.{name}.tldvrec"))).unwrap();
        let mut r = RecordingReader::new(BufReader::new(f)).unwrap();
        assert!(r.info().creator.contains(&format!("two.toml head {name}")));
        let mut recv = Vec::new();
        let mut k = 0;
        while let Some((t, v)) = r.next_record().unwrap() {
            assert_eq!(v.header.sequence, truths[k].sequence);
            recv.push((v.header.sequence, t));
            k += 1;
        }
        assert_eq!(k, count);
        recv_of.push(recv);
    }
    // One clock: a block's receive time is the same for both heads (body time + the block's
    // 6.4 µs of samples).
    for (seq, t) in &recv_of[0] {
        let b = recv_of[1].iter().find(|(s, _)| s == seq).unwrap();
        assert_eq!(*t, b.1, "block {seq}");
        assert_eq!(*t, seq * 1_000_000 + 6_400);
    }
    let body = truth::read_body(BufReader::new(
        File::open(dir.path().join("run.body.csv")).unwrap(),
    ))
    .unwrap();
    assert_eq!(body.len(), 30);
    assert!(body
        .iter()
        .all(|r| r.yaw_rate_dps == 10.0 && r.v_mps[0] == 2.0));
}

#[test]
fn two_heads_go_to_their_own_sockets() {
    let bind = || {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(std::time::Duration::from_secs(10)))
            .unwrap();
        s
    };
    let (sa, sb) = (bind(), bind());
    let dir = tempfile::tempdir().unwrap();
    let sc = two_heads_file(dir.path());
    let ua = format!("a={}", sa.local_addr().unwrap());
    let ub = format!("b={}", sb.local_addr().unwrap());
    let child = std::thread::spawn(move || {
        common::tldv_ok(&["simulate", "--scenario", &sc, "--udp", &ub, "--udp", &ua])
    });
    for (sock, name, count) in [(&sa, 'a', 25), (&sb, 'b', 30)] {
        let got: Vec<(char, u64)> = (0..count).map(|_| head_and_ms(&recv_one(sock))).collect();
        let want: Vec<(char, u64)> = two_heads_order()
            .into_iter()
            .filter(|(h, _)| *h == name)
            .collect();
        assert_eq!(got, want);
    }
    child
        .join()
        .expect("tldv simulate --udp a=… --udp b=… succeeds");
}

#[test]
fn two_heads_go_out_in_body_time_order() {
    // Both heads to one socket: it receives them in the order they were sent.
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let addr = sock.local_addr().unwrap().to_string();
    let dir = tempfile::tempdir().unwrap();
    let sc = two_heads_file(dir.path());
    let (ua, ub) = (format!("a={addr}"), format!("b={addr}"));
    let child = std::thread::spawn(move || {
        common::tldv_ok(&["simulate", "--scenario", &sc, "--udp", &ua, "--udp", &ub])
    });
    let got: Vec<(char, u64)> = (0..55).map(|_| head_and_ms(&recv_one(&sock))).collect();
    assert_eq!(got, two_heads_order());
    child.join().expect("tldv simulate succeeds");
}

#[test]
fn two_heads_flags_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let sc = two_heads_file(dir.path());
    for (args, want) in [
        (
            vec!["--udp", "127.0.0.1:9"],
            vec!["[[heads]] (a, b)", "NAME=HOST:PORT"],
        ),
        (vec!["--udp", "a=127.0.0.1:9"], vec!["none for b"]),
        (
            vec!["--udp", "a=127.0.0.1:9", "--udp", "c=127.0.0.1:9"],
            vec!["no head named \"c\"", "a, b"],
        ),
        (
            vec!["--udp", "a=127.0.0.1:9", "--udp", "a=127.0.0.1:8"],
            vec!["twice"],
        ),
        (
            vec!["--csv", "/dev/null"],
            vec!["--csv", "[[heads]] (a, b)"],
        ),
        (vec!["--framed", "-"], vec!["--framed"]),
    ] {
        let out = simulate(&[&["--scenario", sc.as_str()], &args[..]].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        for w in want {
            assert!(err.contains(w), "{args:?}: {w:?} missing from {err}");
        }
    }
    // A single-head scenario takes one plain address.
    let out = simulate(&[
        "--scenario",
        &scenario_path("standstill"),
        "--udp",
        "a=127.0.0.1:9",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("has none"), "{err}");
}

/// A recording at `path` of Doppler records `seqs` received at `recv_ms` (ms).
fn doppler_recording(path: &std::path::Path, entries: &[(u64, u64)]) {
    use tldv::head::protocol::recording::{FileInfo, RecordingWriter};
    let g = tldv::physics::geometry::GeometryConfig::default()
        .build()
        .unwrap();
    let info = FileInfo {
        created_ns: 0,
        creator: "test".into(),
        sampling: String::new(),
    };
    let mut w = RecordingWriter::new(File::create(path).unwrap(), &info).unwrap();
    for &(seq, recv_ms) in entries {
        w.write(
            recv_ms * 1_000_000,
            &common::doppler_record(&g, 5.0, seq, 1_000_000),
        )
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn replay_of_two_recordings_keeps_their_interleaving() {
    let dir = tempfile::tempdir().unwrap();
    let (ra, rb) = (dir.path().join("a.tldvrec"), dir.path().join("b.tldvrec"));
    // Head A (sequences 0…) and head B (100…) received on one clock, irregularly interleaved,
    // with a tie at 20 ms (the recording given first goes first).
    doppler_recording(&ra, &[(0, 10), (1, 13), (2, 14), (3, 20), (4, 40)]);
    doppler_recording(&rb, &[(100, 11), (101, 12), (102, 20), (103, 30)]);
    let want = [0, 100, 101, 1, 2, 3, 102, 103, 4];
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let other = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    other
        .set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let addr = sock.local_addr().unwrap().to_string();
    let run = |args: Vec<String>| {
        std::process::Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
            .args(&args)
            .output()
            .unwrap()
    };
    // Both to one socket: the order of arrival is the order of sending.
    let args = vec![
        "heads".to_string(),
        "--rec".into(),
        format!("{}={addr}", ra.display()),
        "--rec".into(),
        format!("{}={addr}", rb.display()),
    ];
    let out = run(args);
    common::assert_ok(&out, "tldv-replay heads");
    let got: Vec<u64> = want
        .iter()
        .map(|_| decode(&recv_one(&sock)).unwrap().header.sequence)
        .collect();
    assert_eq!(got, want);
    // Paced on the one clock: the schedule runs from the first entry (10 ms) to the last
    // (40 ms).
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("9 sent") && err.contains("schedule 0.030 s"),
        "{err}"
    );
    // Each recording to its own address.
    let args = vec![
        "heads".to_string(),
        "--fast".into(),
        "--rec".into(),
        format!("{}={addr}", ra.display()),
        "--rec".into(),
        format!("{}={}", rb.display(), other.local_addr().unwrap()),
    ];
    common::assert_ok(&run(args), "tldv-replay heads --fast");
    for (s, seqs) in [
        (&sock, vec![0, 1, 2, 3, 4]),
        (&other, vec![100, 101, 102, 103]),
    ] {
        let got: Vec<u64> = seqs
            .iter()
            .map(|_| decode(&recv_one(s)).unwrap().header.sequence)
            .collect();
        assert_eq!(got, seqs);
    }
    let bad = run(vec!["heads".into(), "--rec".into(), "a.tldvrec".into()]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("REC=HOST:PORT"));
}

/// A clock that jumps to each deadline and records it (the replay's schedule, exactly).
#[derive(Clone)]
struct StepClock {
    now: std::rc::Rc<std::cell::Cell<std::time::Instant>>,
    deadlines: std::rc::Rc<std::cell::RefCell<Vec<std::time::Instant>>>,
}

impl tldv::tools::replay::Clock for StepClock {
    fn now(&self) -> std::time::Instant {
        self.now.get()
    }

    fn sleep_until(&mut self, deadline: std::time::Instant) {
        self.deadlines.borrow_mut().push(deadline);
        if deadline > self.now.get() {
            self.now.set(deadline);
        }
    }
}

#[test]
fn replay_of_two_recordings_keeps_their_relative_timing() {
    use std::time::Duration;
    use tldv::tools::replay::{replay_heads, HeadReplay, Pacer, Speed};
    let dir = tempfile::tempdir().unwrap();
    let (ra, rb) = (dir.path().join("a.tldvrec"), dir.path().join("b.tldvrec"));
    // B's first entry comes before A's: time zero is the earliest first entry of all.
    doppler_recording(&ra, &[(0, 105), (1, 113), (2, 140)]);
    doppler_recording(&rb, &[(100, 100), (101, 120), (102, 121)]);
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = sink.local_addr().unwrap().to_string();
    let clock = StepClock {
        now: std::rc::Rc::new(std::cell::Cell::new(std::time::Instant::now())),
        deadlines: std::rc::Rc::default(),
    };
    let start = clock.now.get();
    let mut pacer = Pacer::new(clock.clone(), Speed::Times(2.0));
    let heads = [
        HeadReplay {
            rec: ra,
            addr: addr.clone(),
        },
        HeadReplay { rec: rb, addr },
    ];
    let s = replay_heads(&heads, &mut pacer, &indicatif::ProgressBar::hidden()).unwrap();
    assert_eq!(s.sent, 6);
    assert_eq!(s.schedule, Duration::from_millis(40));
    // Due at (t − 100 ms) / 2 on the one clock, in merged order. Within 1 µs: the pacer
    // divides by the speed factor in f64 seconds (ns round-off); a wrong interleaving or
    // time zero would be off by ≥ 0.5 ms.
    let want = [100u64, 105, 113, 120, 121, 140].map(|t| Duration::from_millis(t - 100) / 2);
    let got: Vec<Duration> = clock
        .deadlines
        .borrow()
        .iter()
        .map(|d| *d - start)
        .collect();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert!(
            g.abs_diff(*w) < Duration::from_micros(1),
            "{got:?} vs {want:?}"
        );
    }
}
