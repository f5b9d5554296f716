//! `tldv run` and `tldv check` as a user runs them: every byte input (recording file, stdin,
//! UDP, TCP, Unix socket) into a candump log, malformed records counted, SIGTERM, and
//! `tldv check` explaining broken configurations.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A short scenario: 0.3 s of Doppler records at 200 Hz (fast to synthesise in debug builds).
const SCENARIO: &str = include_str!("../common/scenarios/iq_doppler_12mps.toml");

struct Dir {
    tmp: tempfile::TempDir,
}

impl Dir {
    fn new() -> Self {
        let tmp = tempfile::tempdir().expect("tempdir");
        std::fs::write(tmp.path().join("scenario.toml"), SCENARIO).expect("scenario");
        Dir { tmp }
    }
    fn path(&self, name: &str) -> PathBuf {
        self.tmp.path().join(name)
    }
    fn s(&self, name: &str) -> String {
        self.path(name).display().to_string()
    }
    /// `tldv run` of the recording `rec` at the fast pace into the candump log `log`.
    fn run_fast(&self, rec: &str, log: &str) {
        ok(&[
            "run",
            "--input",
            &format!("file:{}", self.s(rec)),
            "--pace",
            "fast",
            "--output",
            &format!("log:{}", self.s(log)),
        ]);
    }
    /// `tldv simulate` of `scenario.toml` into the recording `name`.
    fn simulate(&self, name: &str) {
        ok(&[
            "simulate",
            "--scenario",
            &self.s("scenario.toml"),
            "--out",
            &self.s(name),
        ]);
    }
}

use crate::common::{assert_ok, sigterm, tldv as run, tldv_ok as ok, wait_for_output, TLDV};

/// Decoded Velocity frames of a candump log: (vx, vx_valid) via `tldv dump --json`.
fn velocities(log: &Path) -> Vec<(f64, bool)> {
    let o = ok(&["dump", "--json", "--log", &log.display().to_string()]);
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["name"] == "TLDV_Velocity")
        .map(|v| {
            assert_eq!(v["e2e"], "ok", "{v}");
            (
                v["signals"]["Vx"].as_f64().unwrap_or(f64::NAN),
                v["signals"]["VxValid"].as_f64() == Some(1.0),
            )
        })
        .collect()
}

fn assert_tracks_12_mps(log: &Path) {
    let v = velocities(log);
    let valid: Vec<f64> = v.iter().filter(|x| x.1).map(|x| x.0).collect();
    assert!(
        valid.len() >= 5,
        "only {} valid Velocity frames of {}",
        valid.len(),
        v.len()
    );
    for x in valid {
        // Doppler-mode records carry the CRLB-sized error of N·SNR = 30 dB (σ ≈ 0.7 mm/s):
        // 0.02 m/s is > 25σ plus the 0.005 m/s quantisation.
        assert!((x - 12.0).abs() < 0.02, "vx {x}");
    }
}

/// The scenario's records, length-prefixed, as `tldv simulate --framed -` writes them.
fn framed_records(d: &Dir) -> Vec<u8> {
    ok(&[
        "simulate",
        "--scenario",
        &d.s("scenario.toml"),
        "--framed",
        "-",
    ])
    .stdout
}

fn wait_with_timeout(mut child: Child, limit: Duration) -> Output {
    let t = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            panic!("process did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("port")
        .port()
}

/// Start `tldv run` and wait until it is up: the input is bound before the service loop
/// starts, and the loop writes its first cyclic frames at once, so a non-empty log means the
/// gateway is listening.
fn spawn_gateway(input: &str, log: &str) -> Child {
    spawn_gateway_with_stdin(input, log, Stdio::null())
}

/// [`spawn_gateway`] with the gateway's stdin given.
fn spawn_gateway_with_stdin(input: &str, log: &str, stdin: Stdio) -> Child {
    let child = Command::new(TLDV)
        .args([
            "run",
            "--input",
            input,
            "--output",
            &format!("log:{log}"),
            "--log-level",
            "info",
        ])
        .stdin(stdin)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn gateway");
    wait_for_output(Path::new(log), Duration::from_secs(20));
    child
}

fn terminate(child: Child) -> Output {
    sigterm(&child);
    let t = Instant::now();
    let out = wait_with_timeout(child, Duration::from_secs(3));
    // Issue 5: SIGTERM → drain and exit 0 within 1 s.
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "took {:?}",
        t.elapsed()
    );
    assert_ok(&out, "tldv run (SIGTERM)");
    out
}

#[test]
fn recording_file_through_the_gateway_to_a_candump_log() {
    let d = Dir::new();
    d.simulate("run.rec");
    d.run_fast("run.rec", "out.log");
    assert_tracks_12_mps(&d.path("out.log"));
}

#[test]
fn framed_records_on_stdin() {
    let d = Dir::new();
    let sim = framed_records(&d);
    let mut child = Command::new(TLDV)
        .args([
            "run",
            "--input",
            "stdin",
            "--output",
            &format!("log:{}", d.s("out.log")),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    // Real time for the gateway's cycles: feed over 0.3 s rather than all at once.
    for chunk in sim.chunks(sim.len() / 10 + 1) {
        stdin.write_all(chunk).expect("write");
        std::thread::sleep(Duration::from_millis(30));
    }
    drop(stdin);
    let out = wait_with_timeout(child, Duration::from_secs(10));
    assert_ok(&out, "tldv run --input stdin");
    assert_tracks_12_mps(&d.path("out.log"));
}

/// `tldv simulate --framed - | tldv run --input stdin --pace fast` runs on the head's clock:
/// the same frames as the recording of the same scenario through `--input file:R --pace
/// fast` (stdin had no way to: a 5 s drive became 1.08 s of frames). Compared exactly, ID
/// and data of every frame but `TLDV_Info` (timestamps differ: they start at the wall clock).
#[test]
fn framed_stdin_at_the_fast_pace_runs_on_the_head_clock() {
    let d = Dir::new();
    let sim = framed_records(&d);
    d.simulate("r.rec");
    let mut child = Command::new(TLDV)
        .args(["run", "--input", "stdin", "--pace", "fast", "--output"])
        .arg(format!("log:{}", d.s("stdin.log")))
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(&sim)
        .expect("write");
    let out = wait_with_timeout(child, Duration::from_secs(20));
    assert_ok(&out, "tldv run --input stdin --pace fast");
    d.run_fast("r.rec", "file.log");
    let frames = |name: &str| -> Vec<String> {
        std::fs::read_to_string(d.path(name))
            .expect("log")
            .lines()
            .map(|l| l.split_whitespace().nth(2).unwrap_or_default().to_string())
            // TLDV_Info carries the configuration's hash, and the input source is part of it;
            // TLDV_Time the system-clock time of the run (like the candump stamps).
            .filter(|f| !f.starts_with("305#") && !f.starts_with("30A#"))
            .collect()
    };
    let (a, b) = (frames("stdin.log"), frames("file.log"));
    // 0.3 s of head time: 30 TLDV_Velocity frames at 100 Hz (± the cycle at either end).
    let velocity = a.iter().filter(|f| f.starts_with("300#")).count();
    assert!((29..=31).contains(&velocity), "{velocity} velocity frames");
    assert_eq!(a, b);
}

#[test]
fn udp_input_streams_live_and_counts_malformed_datagrams() {
    let d = Dir::new();
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let child = spawn_gateway(&format!("udp://{addr}"), &d.s("out.log"));
    let junk = std::net::UdpSocket::bind("127.0.0.1:0").expect("sock");
    for _ in 0..7 {
        junk.send_to(b"not a TLDV record", &addr).expect("send");
    }
    ok(&[
        "simulate",
        "--scenario",
        &d.s("scenario.toml"),
        "--udp",
        &addr,
    ]);
    let out = terminate(child);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("7 malformed"),
        "the summary counts the 7 junk datagrams: {err}"
    );
    // 60 records of 0.3 s at 200 Hz, each either measured or (lost datagram on a loaded
    // machine) counted as a sequence gap.
    let done = err
        .lines()
        .find_map(|l| l.split("done: ").nth(1))
        .unwrap_or_default();
    let n = |w: &str| -> u64 {
        done.split(", ")
            .find_map(|p| p.split_once(' ').filter(|(_, r)| r.starts_with(w)))
            .and_then(|(v, _)| v.parse().ok())
            .unwrap_or_else(|| panic!("no `{w}` in `{done}`"))
    };
    // (A datagram lost at the very start or end leaves no gap to count: allow 2 there.)
    assert!(
        (58..=60).contains(&(n("measurements") + n("sequence gaps"))),
        "{done}"
    );
    assert!(n("measurements") >= 54, "{done}");
    assert_tracks_12_mps(&d.path("out.log"));
}

#[test]
fn tcp_and_unix_stream_inputs() {
    let d = Dir::new();
    let sim = framed_records(&d);
    let port = free_port();
    let sock = d.s("head.sock");
    for (input, log) in [
        (format!("tcp://127.0.0.1:{port}"), "tcp.log"),
        (format!("unix:{sock}"), "unix.log"),
    ] {
        let child = spawn_gateway(&input, &d.s(log));
        let mut conn: Box<dyn Write> = if input.starts_with("tcp") {
            Box::new(std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect tcp"))
        } else {
            Box::new(std::os::unix::net::UnixStream::connect(&sock).expect("connect unix"))
        };
        for chunk in sim.chunks(sim.len() / 10 + 1) {
            conn.write_all(chunk).expect("write");
            std::thread::sleep(Duration::from_millis(30));
        }
        drop(conn);
        std::thread::sleep(Duration::from_millis(100));
        terminate(child);
        assert_tracks_12_mps(&d.path(log));
    }
}

/// Inputs are tokio tasks stopped by one signal: SIGTERM ends the gateway within 1 s (checked
/// by `terminate`) even while stdin is open with half a record read, or a TCP head is
/// connected and silent in the middle of a record.
#[test]
fn sigterm_is_prompt_while_an_input_waits_inside_a_record() {
    let d = Dir::new();
    let rec = framed_records(&d);
    let mut child = spawn_gateway_with_stdin("stdin", &d.s("stdin.log"), Stdio::piped());
    let mut stdin = child.stdin.take().expect("stdin");
    stdin.write_all(&rec[..rec.len() / 2]).expect("write");
    std::thread::sleep(Duration::from_millis(100));
    terminate(child);
    drop(stdin);

    let port = free_port();
    let child = spawn_gateway(&format!("tcp://127.0.0.1:{port}"), &d.s("tcp.log"));
    let mut conn = std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect tcp");
    conn.write_all(&rec[..rec.len() / 2]).expect("write");
    std::thread::sleep(Duration::from_millis(100));
    terminate(child);
}

/// A closed stdout is a clean end for the commands that print a report (they panicked with
/// "failed printing to stdout: Broken pipe", exit 101): the read end of the pipe is closed
/// before the command starts, so every write fails with EPIPE.
#[test]
fn reports_into_a_closed_pipe_end_cleanly() {
    for args in [
        &["check"][..],
        &["design"],
        &["solve", "--doppler-hz", "1e6,-1e6,2e5"],
        &crate::common::PAPER_ERROR_MODEL,
    ] {
        let (reader, writer) = std::io::pipe().expect("pipe");
        drop(reader);
        let o = Command::new(env!("CARGO_BIN_EXE_tldv"))
            .args(args)
            .stdout(writer)
            .stderr(Stdio::piped())
            .output()
            .expect("run tldv");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// Files with no end (`/dev/zero`) as a config, DBC, scenario or candump log: an error
/// naming the file and the limit, after reading at most the limit (it grew ~1 GB/s).
#[test]
fn endless_input_files_are_errors_naming_the_limit() {
    let d = Dir::new();
    std::fs::write(d.path("zero-dbc.toml"), "[output]\ndbc = \"/dev/zero\"\n").expect("write");
    for args in [
        vec!["check".to_string(), "--config".into(), "/dev/zero".into()],
        vec!["check".into(), "--config".into(), d.s("zero-dbc.toml")],
        vec!["dump".into(), "--log".into(), "/dev/zero".into()],
        vec![
            "plot".into(),
            "/dev/zero".into(),
            "--out".into(),
            d.s("x.png"),
        ],
        vec![
            "simulate".into(),
            "--scenario".into(),
            "/dev/zero".into(),
            "--out".into(),
            d.s("x.rec"),
        ],
        vec![
            "dump".into(),
            "--log".into(),
            d.s("x.log"),
            "--dbc".into(),
            "/dev/zero".into(),
        ],
    ] {
        std::fs::write(d.path("x.log"), "(1.000000) vcan0 123#00\n").expect("write");
        let t0 = Instant::now();
        let o = Command::new(env!("CARGO_BIN_EXE_tldv"))
            .args(&args)
            .stdin(Stdio::null())
            .output()
            .expect("run tldv");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("/dev/zero") && err.contains("limit"),
            "{args:?}: {err}"
        );
        // Generous for a debug build on a loaded machine; unbounded, it never ended.
        assert!(t0.elapsed() < Duration::from_secs(20), "{args:?}");
    }
}

/// Errors that said nothing of what was wrong now say it (each case was a bare or Debug-
/// formatted message before: "tldv-replay: output", "reading candump log line 1", `Pest(..)`,
/// "--from 0 s is after the end of the log (-28.920 s)", invalid UTF-8, `ImageError(..)`,
/// "100 skipped").
#[test]
fn errors_say_what_is_wrong() {
    let d = Dir::new();
    d.simulate("r.rec");
    let replay = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
            .args(args)
            .output()
            .expect("run tldv-replay")
    };
    std::fs::write(d.path("garbage.log"), "garbage\n").expect("write");
    std::fs::write(
        d.path("back.log"),
        "(100.000000) vcan0 300#8510D20400000000\n(50.000000) vcan0 300#8510D20400000000\n",
    )
    .expect("write");
    std::fs::write(
        d.path("fwd.log"),
        "(50.000000) vcan0 300#8510D20400000000\n(50.010000) vcan0 300#8510D20400000000\n",
    )
    .expect("write");
    std::fs::write(d.path("bad.dbc"), "VERSION \"\"\nBO_ nonsense\n").expect("write");
    std::fs::write(d.path("random.bin"), [0xffu8, 0xfe, 0x00, 0x9a, 0x10, 0x80]).expect("write");
    let cases: Vec<(Output, Vec<&str>)> = vec![
        (
            replay(&["offline", &d.s("r.rec"), "--out", "/dev/full"]),
            vec!["/dev/full", "No space left on device"],
        ),
        (
            replay(&["can", &d.s("garbage.log"), "--dry-run"]),
            vec!["garbage.log", "line 1", "missing interface name"],
        ),
        (
            run(&["dump", "--log", &d.s("back.log"), "--dbc", &d.s("bad.dbc")]),
            vec!["bad.dbc", "2:5", "expected message_id"],
        ),
        (
            run(&["plot", &d.s("back.log"), "--out", &d.s("x.png")]),
            vec!["time stamps go backwards"],
        ),
        (
            run(&["plot", &d.s("random.bin"), "--out", &d.s("x.png")]),
            vec!["random.bin", "not a recording", "not UTF-8"],
        ),
        (
            run(&["plot", &d.s("fwd.log"), "--out", "/nonexistent/x.png"]),
            vec!["/nonexistent/x.png", "No such file or directory"],
        ),
    ];
    for (o, needles) in cases {
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        for n in needles {
            assert!(err.contains(n), "`{n}` missing in: {err}");
        }
        for junk in ["Pest(", "ImageError", "--from", "panicked"] {
            assert!(!err.contains(junk), "`{junk}` in: {err}");
        }
    }
    // Nothing listens on the port: the datagrams refused are counted and the reason said.
    let port = free_port();
    let o = replay(&[
        "head",
        &d.s("r.rec"),
        "--udp",
        &format!("127.0.0.1:{port}"),
        "--fast",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("nothing listens on 127.0.0.1"), "{err}");
}

/// A config whose output is ~4000 frames/s (four messages at 1 ms), so that a pipe and the
/// writer's buffer fill in well under a second.
const BUSY_OUTPUT: &str = "[input]\nsource = \"sim:straight\"\nsim_duration_s = 60.0\n\
    [output.messages.TLDV_Velocity]\ncycle_ms = 1\n[output.messages.TLDV_Angles]\ncycle_ms = 1\n\
    [output.messages.TLDV_Quality]\ncycle_ms = 1\n[output.messages.TLDV_Doppler]\ncycle_ms = 1\n";

fn spawn_busy(d: &Dir, output: &str, stdout: Stdio) -> Child {
    std::fs::write(d.path("busy.toml"), BUSY_OUTPUT).expect("write");
    Command::new(TLDV)
        .args(["run", "--config", &d.s("busy.toml"), "--output", output])
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn")
}

fn mkfifo(d: &Dir, name: &str) -> String {
    let p = d.s(name);
    assert!(Command::new("mkfifo")
        .arg(&p)
        .status()
        .expect("mkfifo")
        .success());
    p
}

fn dropped(err: &str) -> u64 {
    err.lines()
        .find_map(|l| l.split("done: ").nth(1))
        .and_then(|d| d.split(", ").find_map(|p| p.strip_suffix(" dropped")))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no dropped count in: {err}"))
}

/// Outputs whose reader does not read (`log:FIFO` opened and never read, `log:FIFO` never
/// opened at all, `log:-` into a pipe nobody drains): `run` blocked in the write, ignored
/// SIGTERM and logged nothing. Now the frames past the buffer are dropped and counted, the
/// stall is logged, and SIGTERM stops it within 1 s with exit 0 (`terminate` asserts both).
#[test]
fn a_stalled_output_drops_frames_and_sigterm_still_stops_it() {
    use std::os::unix::fs::OpenOptionsExt;
    let d = Dir::new();
    let fifo = mkfifo(&d, "read-never.fifo");
    // The reader: open (non-blocking, so this test does not wait for the writer), never read.
    let _reader = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(&fifo)
        .expect("open the FIFO for reading");
    let child = spawn_busy(&d, &format!("log:{fifo}"), Stdio::null());
    std::thread::sleep(Duration::from_secs(2));
    let out = terminate(child);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not being read"), "{err}");
    // 2 s at ~4000 frames/s against < 200 kB of pipe and buffer: most are dropped.
    assert!(dropped(&err) > 1000, "{err}");

    let unopened = mkfifo(&d, "open-never.fifo");
    let child = spawn_busy(&d, &format!("log:{unopened}"), Stdio::null());
    std::thread::sleep(Duration::from_secs(1));
    let out = terminate(child);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(dropped(&err) > 1000, "{err}");

    // log:- into a pipe that is never read (`terminate` reads it only after the exit).
    let child = spawn_busy(&d, "log:-", Stdio::piped());
    std::thread::sleep(Duration::from_secs(2));
    let out = terminate(child);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("stdout is not being read"), "{err}");
    assert!(dropped(&err) > 1000, "{err}");
}

/// The reader of `log:-` goes away: `run` exited 0 in 0.14 s with no message (so systemd's
/// `Restart=on-failure` would not restart it). Now exit status 1 and a message saying so.
#[test]
fn a_closed_output_ends_the_run_with_an_error() {
    use std::io::Read;
    let d = Dir::new();
    let mut child = spawn_busy(&d, "log:-", Stdio::piped());
    let mut first = [0u8; 100];
    child
        .stdout
        .take()
        .expect("stdout")
        .read_exact(&mut first)
        .expect("the first frames");
    // (The read end is dropped here.)
    let out = wait_with_timeout(child, Duration::from_secs(5));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("stdout closed: its reader went away"), "{err}");
}

/// `tldv ARGS`' stderr.
fn stderr_of(args: &[&str]) -> String {
    String::from_utf8_lossy(&run(args).stderr).into_owned()
}

/// `tldv check` refuses a broken config, naming the key (and the file, and the right
/// spelling where it can).
#[test]
fn check_explains_broken_configs() {
    let d = Dir::new();
    let cases: [(&str, &[&str]); 10] = [
        ("[input]\nsorce = \"stdin\"\n", &["sorce", "source", "bad.toml"]),
        ("[output]\ntarget = \"log:\"\n", &["output.target", "bad.toml"]),
        ("[input]\nsource = \"http://x\"\n", &["input.source", "udp://"]),
        (
            "[output.messages.TLDV_Velocty]\ncycle_ms = 5\n",
            &["TLDV_Velocty", "TLDV_Velocity"],
        ),
        ("[output]\ndbc = \"/nonexistent.dbc\"\n", &["/nonexistent.dbc"]),
        (
            "[vehicle]\nspeed = { message = \"M\", signal = \"S\", unit = \"knots\" }\n",
            &["vehicle.speed.unit", "knots", "bad.toml"],
        ),
        (
            "[vehicle]\nspeed = { message = \"M\", signal = \"S\", unit = \"m/s\", factor = 0 }\n",
            &["vehicle.speed.factor", "bad.toml"],
        ),
        // The vehicle stage is built by `check` too: a signal its DBC lacks is refused
        // before the unit starts, not at the first frame.
        (
            "[vehicle]\nsource = \"can:vcan1\"\nspeed = { message = \"VEH_Dynamics\", signal = \"WheelSpd\", unit = \"km/h\" }\n",
            &["WheelSpd", "VEH_Dynamics"],
        ),
        // Passed `check` before; `run` then aborted allocating 112 GB.
        (
            "[output]\nqueue_len = 1000000000\n",
            &["output.queue_len", "1..=65536", "bad.toml"],
        ),
        // Passed before; `tldv dump` then rejected every line the gateway wrote.
        ("[log]\nlog_interface = \"a b)c\"\n", &["log.log_interface", "bad.toml"]),
    ];
    for (text, needles) in cases {
        std::fs::write(d.path("bad.toml"), text).expect("write");
        let o = run(&["check", "--config", &d.s("bad.toml")]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{text} accepted");
        for n in needles {
            assert!(err.contains(n), "{text}: `{n}` missing in: {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// Each cause printed once (the error's own message, then its source).
#[test]
fn errors_print_each_cause_once() {
    let d = Dir::new();
    let err = stderr_of(&["run", "--config", "/nonexistent"]);
    assert!(
        err.contains(
            "tldv: error: cannot read config /nonexistent: No such file or directory (os error 2)"
        ) && err.matches("No such file").count() == 1,
        "{err}"
    );
    // Typed errors: the CLI prints each cause once, after the message that names the key.
    std::fs::write(
        d.path("gating.toml"),
        "[gating]\nslip_on_speed_mps = 1.0\nslip_off_speed_mps = 2.0\n",
    )
    .expect("write");
    let err = stderr_of(&["check", "--config", &d.s("gating.toml")]);
    assert!(
        err.contains("gating.toml: `gating`: gating.slip_off_speed_mps (2) must not exceed")
            && err.matches("slip_off_speed_mps").count() == 1,
        "{err}"
    );
    let err = stderr_of(&[
        "run",
        "--input",
        "file:/nonexistent.tldvrec",
        "--pace",
        "fast",
    ]);
    assert!(
        err.contains(
            "tldv: error: input: cannot open recording /nonexistent.tldvrec: No such file"
        ) && err.matches("No such file").count() == 1,
        "{err}"
    );
    // A DBC that cannot be read, a bad `[ambiguity]` key, a vehicle log that cannot be
    // opened: each cause once.
    let cases: [(&str, &[&str], &str, &str); 3] = [
        (
            "[output]\ndbc = \"/nonexistent.dbc\"\n",
            &["run"],
            "cannot read DBC /nonexistent.dbc: No such file",
            "No such file",
        ),
        (
            "[ambiguity]\nmax_lateral_accel_mps2 = -1\n",
            &["check"],
            "ambiguity.max_lateral_accel_mps2",
            "max_lateral_accel_mps2",
        ),
        (
            "[vehicle]\nsource = \"log:/nonexistent.log\"\n",
            &["run", "--input", "sim:straight", "--pace", "fast"],
            "[vehicle] source = \"log:/nonexistent.log\": No such file",
            "No such file",
        ),
    ];
    for (text, args, needle, once) in cases {
        std::fs::write(d.path("once.toml"), text).expect("write");
        let path = d.s("once.toml");
        let mut argv = args.to_vec();
        argv.extend(["--config", &path]);
        let o = run(&argv);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle) && err.matches(once).count() == 1,
            "{text}: {err}"
        );
    }
}

/// `tldv ARGS`' stdout, failing the test unless it exits 0.
fn stdout_of(args: &[&str]) -> String {
    String::from_utf8_lossy(&ok(args).stdout).into_owned()
}

/// Typed values print in their config-file form, not as Rust Debug text; the sampling mode,
/// the band and the ranges are the ones records will be processed with.
#[test]
fn check_prints_the_config_as_written() {
    let text = stdout_of(&["check", "--input", "sim:straight"]);
    assert!(
        text.contains("input    sim:straight (pace realtime)") && text.contains("output   log:-,"),
        "{text}"
    );
    let text = stdout_of(&[
        "check",
        "--config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/config/vehicle.toml"),
    ]);
    assert!(
        text.contains("0x300")
            && text.contains("TLDV_Velocity")
            && text.contains("cyclic every 10 ms"),
        "{text}"
    );
    // The sampling mode records will be processed with: the config's for a real head, the
    // scenario's for sim: (bumpy samples real, unsigned; straight I/Q).
    assert!(text.contains("dsp      iq, estimator"), "{text}");
    for (input, want) in [
        ("sim:bumpy", "dsp      real-unsigned, signs − + +"),
        ("sim:straight", "dsp      iq (the sim: scenario's sampling)"),
        // Issue 15: the band and the range with tracking of the scenario's sampling.
        (
            "sim:straight",
            "range    unambiguous 38.217 m/s straight ahead",
        ),
        (
            "sim:edge_crossing",
            "speed range with tracking     100.000 m/s (top speed)",
        ),
        ("sim:fold_real", "range    unambiguous 9.554 m/s"),
        // Issue 19: what a start above a real band does, with the figures.
        (
            "sim:fold_real",
            "start above the band          up to 11.943 m/s (1.25× the edge) folds",
        ),
        ("sim:fold_real", "locks only below 7.166 m/s"),
        (
            "sim:straight",
            "no coarse speed ([vehicle] speed): a start above the band stays invalid",
        ),
    ] {
        let text = stdout_of(&["check", "--input", input]);
        assert!(text.contains(want), "{input}: {text}");
    }
    // Issue 15 item 3: a configured coarse speed is named.
    let d = Dir::new();
    std::fs::write(
        d.path("speed.toml"),
        "[vehicle]\nsource = \"sim\"\n\
         speed = { message = \"VEH_Dynamics\", signal = \"VehicleSpeed\", unit = \"km/h\" }\n",
    )
    .expect("config");
    let text = stdout_of(&[
        "check",
        "--config",
        &d.s("speed.toml"),
        "--input",
        "sim:straight",
    ]);
    assert!(
        text.contains("coarse speed VEH_Dynamics.VehicleSpeed (km/h) from sim"),
        "{text}"
    );
}

#[test]
fn missing_recording_is_a_clear_error() {
    let o = run(&[
        "run",
        "--input",
        "file:/nonexistent/x.rec",
        "--output",
        "log:-",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/nonexistent/x.rec"), "{err}");
}

/// A `--log-level` typo is a usage error naming it (exit status 2), not a silent fallback to
/// `info`; plain text on a non-terminal stderr (no colour escapes in journald).
#[test]
fn bad_log_level_is_a_usage_error_and_logs_are_plain_text() {
    let o = run(&["--log-level", "tldv=loud", "check"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--log-level 'tldv=loud'"), "{err}");
    let o = run(&[
        "--log-level",
        "debug",
        "run",
        "--input",
        "file:/nonexistent/x.rec",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !err.contains('\u{1b}'),
        "colour escapes in piped logs: {err:?}"
    );
}

/// `input.sim_duration_s` longer than the scenario's `duration_s` (5 s for `straight`) runs
/// the longer time: a soak is one config line, it does not stop at the scenario's end.
#[test]
fn sim_duration_longer_than_the_scenario_runs_longer() {
    let d = Dir::new();
    let log = d.path("soak.log");
    std::fs::write(
        d.path("soak.toml"),
        format!(
            "[input]\nsource = \"sim:straight\"\npace = \"fast\"\nsim_duration_s = 6.0\n\
             [output]\ntarget = \"log:{}\"\n",
            log.display()
        ),
    )
    .expect("config");
    ok(&["run", "--config", &d.s("soak.toml")]);
    let text = std::fs::read_to_string(&log).expect("log");
    let velocity = text.lines().filter(|l| l.contains(" 300#")).count();
    // TLDV_Velocity every 10 ms over 6 s of head time: 600 frames, ±1 for where the first
    // and last deadline fall relative to the first and last record (5 s would give 500).
    assert!(
        (599..=601).contains(&velocity),
        "{velocity} Velocity frames"
    );
}

/// Issue 20: `tldv check` speaks to people. For every shipped scenario (and with the vehicle
/// config, which adds the vehicle lines) its text holds no Rust Debug form: no struct brace
/// and no variant name of the enums it reports (sampling mode, sign, estimator, window,
/// acquisition, send mode).
#[test]
fn check_prints_no_debug_text_for_any_shipped_scenario() {
    const VARIANTS: [&str; 19] = [
        "Iq",
        "RealShift",
        "RealUnsigned",
        "Real",
        "Positive",
        "Negative",
        "AboutaniosMulgrew",
        "Quinn2",
        "Macleod",
        "Jacobsen",
        "Parabolic",
        "Rectangular",
        "Hann",
        "BlackmanHarris",
        "InBand",
        "CoarseSpeed",
        "Cyclic",
        "OnMeasurement",
        "Some",
    ];
    let files = crate::common::files_in("config/scenarios", "toml");
    assert!(files.len() >= 10, "{files:?}");
    let vehicle = crate::common::repo_path("config/vehicle.toml");
    for file in &files {
        let name = file.display();
        let input = format!("sim:{name}");
        for extra in [&[][..], &["--config", vehicle.to_str().unwrap()][..]] {
            let mut args = vec!["check", "--input", &input];
            args.extend_from_slice(extra);
            let text = String::from_utf8_lossy(&ok(&args).stdout).into_owned();
            assert!(!text.contains("{ "), "{name}: a struct brace in\n{text}");
            let word = text
                .split(|c: char| !c.is_alphanumeric())
                .find(|w| VARIANTS.contains(w));
            assert!(word.is_none(), "{name}: {word:?} in\n{text}");
        }
    }
}
