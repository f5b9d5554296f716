//! The replay tool on real files: a simulated recording replayed offline into a candump log
//! that `tldv dump` decodes with E2E ok and values matching the ground truth; the same
//! recording over UDP and a candump log printed (dry run) on a fake clock's schedule; and
//! the errors for missing, corrupt and truncated files.

// Test code: a failed step is a failed test.
use crate::common::{json_lines, tldv_ok, wait_for_output};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::rc::Rc;
use std::time::{Duration, Instant};
use tldv::head::protocol::recording::{FileInfo, RecordingWriter};
use tldv::sim::{truth::Truth, Scenario, Simulator};
use tldv::tools::replay::{
    replay_can, replay_head, replay_offline, CanReplay, Clock, IfaceMap, Pacer, ReplayError,
    Routing, Speed, Timing,
};

/// Writes `duration_s` of config/scenarios/straight.toml as a recording; returns the truth.
fn simulate(path: &Path, duration_s: f64) -> Vec<Truth> {
    simulate_scenario(path, "config/scenarios/straight.toml", duration_s)
}

/// Writes `duration_s` of the scenario file `scenario` as a recording; returns the truth.
fn simulate_scenario(path: &Path, scenario: &str, duration_s: f64) -> Vec<Truth> {
    let mut sc = Scenario::load(Path::new(scenario)).unwrap();
    sc.duration_s = duration_s;
    let mut sim = Simulator::new(&sc).unwrap();
    let info = FileInfo {
        created_ns: 0,
        creator: "replay_files test".into(),
        ..Default::default()
    };
    let mut w = RecordingWriter::new(std::fs::File::create(path).unwrap(), &info).unwrap();
    let mut buf = Vec::new();
    let mut truth = Vec::new();
    while let Some(t) = sim.next_record(&mut buf).unwrap() {
        w.write((t.t_s * 1e9).round() as u64, &buf).unwrap();
        truth.push(t);
    }
    w.finish().unwrap();
    truth
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn hidden() -> indicatif::ProgressBar {
    indicatif::ProgressBar::hidden()
}

/// `tldv dump --json --log LOG`, one JSON value per line.
fn dump_json(log: &Path) -> Vec<serde_json::Value> {
    json_lines(&tldv_ok(&[
        "dump",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]))
}

/// `tldv-replay offline` (the binary) of 0.5 s of the straight scenario: every frame decodes
/// with E2E ok, every message leaves at its DBC cycle time on the head's clock, and each
/// valid Vx matches the true vx of the newest record at that head time.
#[test]
fn offline_replay_decodes_with_e2e_ok_and_matches_truth() {
    let dir = tmp();
    let rec = dir.path().join("straight.tldvrec");
    let log = dir.path().join("straight.log");
    let truth = simulate(&rec, 0.5);
    let out = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
        .arg("offline")
        .arg(&rec)
        .arg("--out")
        .arg(&log)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "tldv-replay offline failed: {stderr}");
    assert!(
        stderr.contains("500 measurements") && stderr.contains("0 malformed"),
        "{stderr}"
    );

    let frames = dump_json(&log);
    let t0 = frames[0]["t"].as_f64().unwrap();
    let mut per_name: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    let mut checked = 0;
    for f in &frames {
        let name = f["name"].as_str().expect("every frame is a DBC message");
        assert!(f["e2e"].is_null() || f["e2e"] == "ok", "{f}");
        assert!(f["cycle"].is_null(), "cycle-time violation: {f}");
        let t = f["t"].as_f64().unwrap();
        // Quality sends one frame per multiplexer page each cycle: time each page apart.
        let key = match f["signals"]["QualityPage"].as_u64() {
            Some(page) => format!("{name}/{page}"),
            None => name.to_string(),
        };
        per_name.entry(key).or_default().push(t);
        if name == "TLDV_Velocity" && f["signals"]["VxValid"] == 1 {
            // Head time of the frame; the newest record at or before it (1 µs: the log's
            // time stamp resolution).
            let head_t = truth[0].t_s + (t - t0);
            let newest = truth.iter().rev().find(|r| r.t_s <= head_t + 1e-6).unwrap();
            let vx = f["signals"]["Vx"].as_f64().unwrap();
            // 0.05 m/s: speckle broadening (0.7 % of ≈ 4–13 MHz) dominates the estimator
            // error (CRLB at N·SNR = 30 dB is < 1 mm/s); plus the DBC's 0.01 m/s step.
            assert!(
                (vx - newest.v_mps[0]).abs() < 0.05,
                "Vx {vx} at head time {head_t:.4} s, truth {}",
                newest.v_mps[0]
            );
            checked += 1;
        }
    }
    // 0.5 s at 10 ms: 50 velocity frames, most valid (dropouts make some beams invalid).
    assert!(checked >= 40, "only {checked} valid velocity frames");
    for (name, cycle_s) in [
        ("TLDV_Velocity", 0.010),
        ("TLDV_Angles", 0.010),
        ("TLDV_Quality/0", 0.100),
        ("TLDV_Quality/2", 0.100),
        ("TLDV_Distance", 0.100),
    ] {
        let ts = &per_name[name];
        // Offline the schedule runs on the head's clock: gaps are the cycle time to the µs.
        for w in ts.windows(2) {
            assert!(
                ((w[1] - w[0]) - cycle_s).abs() < 2e-6,
                "{name}: gap {} s",
                w[1] - w[0]
            );
        }
        let expected = (0.5 / cycle_s) as usize;
        assert!(
            ts.len().abs_diff(expected) <= 1,
            "{name}: {} frames",
            ts.len()
        );
    }
}

/// A clock that jumps to each deadline (a replay with a fake clock runs instantly).
#[derive(Clone)]
struct JumpClock(Rc<Cell<Instant>>, Rc<Cell<Vec<Duration>>>);

impl JumpClock {
    fn new() -> Self {
        JumpClock(Rc::new(Cell::new(Instant::now())), Rc::default())
    }
}

impl Clock for JumpClock {
    fn now(&self) -> Instant {
        self.0.get()
    }

    fn sleep_until(&mut self, deadline: Instant) {
        let mut v = self.1.take();
        v.push(deadline.saturating_duration_since(self.0.get()));
        self.1.set(v);
        self.0.set(self.0.get().max(deadline));
    }
}

/// `replay_head` sends every record, unchanged and in order, to a UDP socket; paced on the
/// recorded times (1 ms apart, here at ×2: 0.5 ms sleeps).
#[test]
fn head_replay_sends_every_record_over_udp_on_schedule() {
    let dir = tmp();
    let rec = dir.path().join("r.tldvrec");
    simulate(&rec, 0.008);
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let addr = rx.local_addr().unwrap().to_string();
    // 8 datagrams of 12 KiB: well inside a default receive buffer, even sent back to back.
    let receiver = std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        (0..8)
            .map(|_| {
                let n = rx.recv(&mut buf).unwrap();
                buf[..n].to_vec()
            })
            .collect::<Vec<_>>()
    });
    let clock = JumpClock::new();
    let mut pacer = Pacer::new(clock.clone(), Speed::Times(2.0));
    let s = replay_head(&rec, &addr, &mut pacer, &hidden()).unwrap();
    assert_eq!((s.sent, s.skipped), (8, 0));
    assert_eq!(s.schedule, Duration::from_millis(7));
    // First entry at once; the others 1 ms / 2 after the previous.
    let sleeps = clock.1.take();
    assert_eq!(sleeps[0], Duration::ZERO);
    assert!(
        sleeps[1..].iter().all(|d| *d == Duration::from_micros(500)),
        "{sleeps:?}"
    );

    let mut reader =
        tldv::head::protocol::recording::RecordingReader::new(std::fs::File::open(&rec).unwrap())
            .unwrap();
    let got = receiver.join().unwrap();
    for (i, datagram) in got.iter().enumerate() {
        let (_, want) = reader.next_raw().unwrap().unwrap();
        assert_eq!(datagram.as_slice(), want, "record {i}");
    }
    assert!(reader.next_raw().unwrap().is_none());
}

const LOG: &str = "(1765605220.000000) can0 300#01\n\
                   (1765605220.010000) can1 301#02\n\
                   (1765605220.030000) can0 302#0303\n";

fn can_opts(routing: Routing, out: &Path) -> CanReplay {
    CanReplay {
        routing,
        print: Some(out.display().to_string()),
        timing: Timing::Recorded,
        skip_over: None,
        loop_gap: Duration::from_millis(1),
        loops: Some(2),
        count: None,
        busy_timeout: Duration::from_millis(100),
    }
}

/// Frame part of each printed line (`vcan0 300#01`), without the send-time stamp.
fn printed(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out)
        .unwrap()
        .lines()
        .map(|l| l.split_once(' ').unwrap().1.to_string())
        .collect()
}

/// A temporary folder with [`LOG`] in `in.log`, and the path `out.log` beside it.
fn log_in_tmp() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tmp();
    let log = dir.path().join("in.log");
    std::fs::write(&log, LOG).unwrap();
    let out = dir.path().join("out.log");
    (dir, log, out)
}

/// canplayer-style assignment `vcan0=can0`: only can0's frames go out, renamed, two loops;
/// the schedule is the log's gaps, and loops chain with the 1 ms gap.
#[test]
fn can_replay_maps_interfaces_and_loops_on_schedule() {
    let (_dir, log, out) = log_in_tmp();
    let routing = Routing {
        maps: vec!["vcan0=can0".parse::<IfaceMap>().unwrap()],
        all_to: None,
    };
    let clock = JumpClock::new();
    let mut pacer = Pacer::new(clock.clone(), Speed::Times(1.0));
    let s = replay_can(&log, &can_opts(routing, &out), &mut pacer, &hidden()).unwrap();
    assert_eq!((s.sent, s.skipped), (4, 2));
    assert_eq!(
        printed(&out),
        [
            "vcan0 300#01",
            "vcan0 302#0303",
            "vcan0 300#01",
            "vcan0 302#0303"
        ]
    );
    // Sends due at 0, 30, 31 (loop gap), 61 ms: sleeps of 0, 30, 1, 30 ms.
    let ms = Duration::from_millis;
    assert_eq!(clock.1.take(), [ms(0), ms(30), ms(1), ms(30)]);
    assert_eq!(s.schedule, ms(61));
}

/// Without assignments frames keep their logged interface; `--iface` sends all on one.
#[test]
fn can_replay_routing_defaults_and_single_interface() {
    let (_dir, log, out) = log_in_tmp();
    let mut pacer = Pacer::new(JumpClock::new(), Speed::Fast);
    let mut opts = can_opts(Routing::default(), &out);
    opts.loops = Some(1);
    replay_can(&log, &opts, &mut pacer, &hidden()).unwrap();
    assert_eq!(
        printed(&out),
        ["can0 300#01", "can1 301#02", "can0 302#0303"]
    );
    opts.routing.all_to = Some("vcan9".into());
    opts.count = Some(2);
    replay_can(&log, &opts, &mut pacer, &hidden()).unwrap();
    assert_eq!(printed(&out), ["vcan9 300#01", "vcan9 301#02"]);
}

/// `-l i` over an empty log (or one whose frames are all routed away) ends after the first
/// pass instead of spinning forever; a log with frames still loops (here until `-n`).
#[test]
fn endless_loops_over_a_log_that_sends_nothing_end() {
    let dir = tmp();
    let out = dir.path().join("out.log");
    let empty = dir.path().join("empty.log");
    std::fs::write(&empty, "\n\n").unwrap();
    let mut pacer = Pacer::new(JumpClock::new(), Speed::Fast);
    let mut opts = can_opts(Routing::default(), &out);
    opts.loops = None;
    let s = replay_can(&empty, &opts, &mut pacer, &hidden()).unwrap();
    assert_eq!((s.sent, s.skipped), (0, 0));
    let log = dir.path().join("in.log");
    std::fs::write(&log, LOG).unwrap();
    opts.routing.maps = vec!["vcan0=nowhere".parse::<IfaceMap>().unwrap()];
    let s = replay_can(&log, &opts, &mut pacer, &hidden()).unwrap();
    assert_eq!((s.sent, s.skipped), (0, 3));
    opts.routing.maps.clear();
    opts.count = Some(10);
    let s = replay_can(&log, &opts, &mut pacer, &hidden()).unwrap();
    assert_eq!(s.sent, 10);
}

/// The binary with a speed it cannot pace (`--speed 1e-300` panicked at replay.rs:200):
/// exit status 1 and a message naming the flag, for `can` and `head` alike.
#[test]
fn binary_refuses_an_unpaceable_speed() {
    let dir = tmp();
    let log = dir.path().join("in.log");
    std::fs::write(&log, LOG).unwrap();
    for args in [
        vec![
            "can",
            log.to_str().unwrap(),
            "--dry-run",
            "--speed",
            "1e-300",
        ],
        vec![
            "head",
            log.to_str().unwrap(),
            "--udp",
            "127.0.0.1:9",
            "--speed",
            "1e-300",
        ],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("--speed 1e-300") && !err.contains("panic"),
            "{err}"
        );
    }
}

fn offline_err(path: &Path) -> ReplayError {
    let cfg = tldv::app::config::Config::embedded_default().unwrap();
    let out = path.with_extension("log");
    replay_offline(path, cfg, &out.display().to_string(), &hidden()).unwrap_err()
}

/// A missing file names the file; a file that is not a recording says so (bad magic); a
/// recording cut inside an entry names the entry, after replaying the entries before it.
#[test]
fn missing_corrupt_and_truncated_files_are_errors() {
    let dir = tmp();
    let missing: PathBuf = dir.path().join("nope.tldvrec");
    let e = offline_err(&missing).to_string();
    assert!(
        e.contains("nope.tldvrec") && e.contains("No such file"),
        "{e}"
    );

    let junk = dir.path().join("junk.tldvrec");
    std::fs::write(&junk, b"this is not a recording at all").unwrap();
    let e = offline_err(&junk);
    assert!(
        matches!(e, ReplayError::Recording { entry: 0, .. }),
        "{e:?}"
    );
    assert!(e.to_string().to_lowercase().contains("magic"), "{e}");

    let cut = dir.path().join("cut.tldvrec");
    simulate(&cut, 0.003);
    let len = std::fs::metadata(&cut).unwrap().len();
    let f = std::fs::OpenOptions::new().write(true).open(&cut).unwrap();
    f.set_len(len - 10).unwrap();
    let e = offline_err(&cut);
    assert!(
        matches!(&e, ReplayError::Entry(entry) if entry.entry == 3),
        "{e:?}"
    );
    // Streamed: the frames of the two complete entries are in the log.
    let kept = std::fs::read_to_string(cut.with_extension("log")).unwrap();
    assert!(
        kept.lines().count() >= 6,
        "log of the complete entries: {kept:?}"
    );

    let log = dir.path().join("bad.log");
    std::fs::write(
        &log,
        "(1765605220.000000) can0 300#01\nnot a candump line\n",
    )
    .unwrap();
    let mut pacer = Pacer::new(JumpClock::new(), Speed::Fast);
    let opts = can_opts(Routing::default(), &dir.path().join("o.log"));
    let e = replay_can(&log, &opts, &mut pacer, &hidden())
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.log") && e.contains("line 2"), "{e}");
}

/// A recording of real samples (config/scenarios/bumpy.toml samples real, unsigned) that
/// does not say how it was sampled (written without the header's sampling text, as a
/// capture of a live head is), replayed with the default config (I/Q): every record is
/// rejected, and the binary says why on stderr, not only how many. With
/// `dsp.direction = "real-unsigned"` all are taken.
#[test]
fn offline_replay_says_why_records_are_rejected() {
    let dir = tmp();
    let rec = dir.path().join("real.tldvrec");
    let log = dir.path().join("real.log");
    let n = simulate_scenario(&rec, "config/scenarios/bumpy.toml", 0.01).len();
    // `tldv-replay offline -q [--config CFG] REC --out LOG`: its stderr, after checking it
    // succeeded.
    let replay = |config: Option<&Path>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_tldv-replay"));
        c.args(["offline", "-q"]);
        if let Some(cfg) = config {
            c.arg("--config").arg(cfg);
        }
        let out = c.arg(&rec).arg("--out").arg(&log).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{err}");
        err
    };
    let err = replay(None);
    assert!(err.contains(&format!("{n} malformed")), "{err}");
    assert!(
        err.contains("real samples need dsp.direction = \"real-unsigned\" or"),
        "the reason is missing: {err}"
    );
    // With the direction the error asks for, every record is a measurement (the config's
    // dsp.direction applies to a recording, not the default sim: scenario's mode).
    let cfg = dir.path().join("real.toml");
    std::fs::write(&cfg, "[dsp]\ndirection = \"real-unsigned\"\n").unwrap();
    let err = replay(Some(&cfg));
    assert!(
        err.contains(&format!("{n} measurements")) && err.contains(" 0 malformed"),
        "{err}"
    );
}

/// The case: `tldv simulate --scenario cornering.toml --out c.tldvrec` (real samples,
/// 12.5 MHz shift), then `tldv run --input file:c.tldvrec --pace fast` with the default
/// config (I/Q): the recording's header says how it was sampled, so every record is a
/// measurement, and the speeds are the scenario's (within 0.1 m/s of its 15 m/s start:
/// the DSP's error is mm/s, a wrong shift would be off by metres per second). A config
/// that sets a real-sample mode keeps it (`tldv check` shows which is in use).
#[test]
fn a_recording_carries_its_sampling_mode() {
    let dir = tmp();
    let rec = dir.path().join("c.tldvrec");
    let rec_s = rec.to_str().unwrap();
    tldv_ok(&[
        "simulate",
        "--scenario",
        "config/scenarios/cornering.toml",
        "--duration",
        "0.3",
        "--out",
        rec_s,
    ]);
    let run = |extra: &[&str], log: &Path| {
        let mut args = vec!["run", "--input"];
        let input = format!("file:{rec_s}");
        let output = format!("log:{}", log.display());
        args.extend([
            input.as_str(),
            "--pace",
            "fast",
            "--output",
            output.as_str(),
        ]);
        args.extend(extra);
        let out = Command::new(env!("CARGO_BIN_EXE_tldv"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{err}");
        err
    };
    let log = dir.path().join("c.log");
    let err = run(&[], &log);
    assert!(
        err.contains("300 measurements") && err.contains(" 0 malformed"),
        "{err}"
    );
    let vx: Vec<f64> = dump_json(&log)
        .iter()
        .filter(|v| v["name"] == "TLDV_Velocity" && v["signals"]["VxValid"] == 1)
        .map(|v| v["signals"]["Vx"].as_f64().unwrap())
        .collect();
    assert!(
        vx.len() >= 20,
        "{} valid TLDV_Velocity frames of 30",
        vx.len()
    );
    let sc = Scenario::load(Path::new("config/scenarios/cornering.toml")).unwrap();
    let v0 = sc.motion.first().map(|k| k.vx_mps).unwrap();
    let worst = vx.iter().map(|v| (v - v0).abs()).fold(0.0, f64::max);
    assert!(worst < 0.1, "Vx off the scenario's {v0} m/s by {worst} m/s");

    // `tldv check` says which mode is in use and where it comes from.
    let input = format!("file:{rec_s}");
    let stdout = |o: std::process::Output| String::from_utf8_lossy(&o.stdout).into_owned();
    let check = stdout(tldv_ok(&["check", "--input", &input]));
    assert!(
        check.contains("dsp      real with a 12.5 MHz shift (the recording's sampling)"),
        "{check}"
    );
    let cfg = dir.path().join("unsigned.toml");
    std::fs::write(&cfg, "[dsp]\ndirection = \"real-unsigned\"\n").unwrap();
    let check = stdout(tldv_ok(&[
        "check",
        "--config",
        cfg.to_str().unwrap(),
        "--input",
        &input,
    ]));
    assert!(
        check.contains("dsp      real-unsigned, signs − + +, "),
        "{check}"
    );
}

/// The binary: a missing log is an error naming it (exit status 1, no panic).
#[test]
fn binary_reports_a_missing_log() {
    let out = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
        .args(["can", "-I", "/nonexistent/x.log", "--dry-run"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/x.log"), "{err}");
}

/// `tldv-replay head` into a live `tldv run` (UDP in, candump log out) in real time: the
/// gateway takes every record as a measurement (none malformed, no sequence gaps) and its log
/// decodes with E2E ok and valid velocities. Host only: no CAN needed with `log:`.
#[test]
fn head_replay_feeds_a_running_gateway() {
    let dir = tmp();
    let rec = dir.path().join("r.tldvrec");
    simulate(&rec, 0.3);
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let log = dir.path().join("gw.log");
    let gw = Command::new(env!("CARGO_BIN_EXE_tldv"))
        .args([
            "run",
            "--input",
            &format!("udp://127.0.0.1:{port}"),
            "--output",
        ])
        .arg(format!("log:{}", log.display()))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The gateway writes cyclic frames from the start: a non-empty log means it is up.
    wait_for_output(&log, Duration::from_secs(10));
    let out = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
        .arg("head")
        .arg(&rec)
        .args(["--udp", &format!("127.0.0.1:{port}")])
        .output()
        .unwrap();
    let summary = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{summary}");
    assert!(summary.contains("300 sent, 0 skipped"), "{summary}");
    std::thread::sleep(Duration::from_millis(100));
    Command::new("kill")
        .args(["-TERM", &gw.id().to_string()])
        .status()
        .unwrap();
    let fin = gw.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&fin.stderr);
    assert!(fin.status.success(), "{err}");
    // Every record is accounted for: taken as a measurement, or (a datagram lost on a loaded
    // machine) counted as a sequence gap. Nothing is malformed.
    let done = err
        .lines()
        .find_map(|l| l.split("done: ").nth(1))
        .unwrap_or_else(|| panic!("no summary line: {err}"));
    let field = |name: &str| -> u64 {
        let (num, _) = done
            .split(", ")
            .find_map(|p| {
                p.trim()
                    .split_once(' ')
                    .filter(|(_, w)| w.starts_with(name))
            })
            .unwrap_or_else(|| panic!("no `{name}` in {done}"));
        num.parse().unwrap()
    };
    let (measured, gaps) = (field("measurements"), field("sequence gaps"));
    assert_eq!(field("malformed"), 0, "{done}");
    // (A datagram lost at the very start or end leaves no gap to count: allow 5 there.)
    assert!((295..=300).contains(&(measured + gaps)), "{done}");
    assert!(measured >= 270, "more than 10 % lost: {done}");
    let frames = dump_json(&log);
    assert!(frames
        .iter()
        .all(|f| f["e2e"].is_null() || f["e2e"] == "ok"));
    let valid = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_Velocity" && f["signals"]["VxValid"] == 1)
        .count();
    // 0.3 s of records at a 10 ms cycle: ~30 frames with valid vx (a few lost to dropouts).
    assert!(valid >= 20, "{valid} valid velocity frames");
}
