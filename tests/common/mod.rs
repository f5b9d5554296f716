//! Helpers shared by the integration-test binaries (`tests/head/`, `tests/bus/`): where the
//! repository and the built binaries are, running `tldv` to completion, replaying a
//! recording offline (`tldv-replay offline`) into its frames, and decoding one signal of a
//! gateway frame with our own codec.
//!
//! Each binary includes this file with `#[path = "../common/mod.rs"] mod common;`; a binary
//! need not use every helper. Scenario fixtures the tests share or edit (beside the shipped
//! ones in `config/scenarios/`) are in `tests/common/scenarios/`, included with
//! `include_str!`.

#![allow(dead_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use embedded_can::Frame;
use tldv::codec::{CanFrame, Database};

/// The `tldv` binary cargo built for these tests.
pub const TLDV: &str = env!("CARGO_BIN_EXE_tldv");

/// `rel` inside the repository (e.g. `config/scenarios/straight.toml`).
pub fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The files `*.<ext>` in the folder `rel` of the repository, sorted.
pub fn files_in(rel: &str, ext: &str) -> Vec<PathBuf> {
    let dir = repo_path(rel);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|e| {
            e.unwrap_or_else(|e| panic!("listing {}: {e}", dir.display()))
                .path()
        })
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    v.sort();
    v
}

/// A shipped scenario, `config/scenarios/<name>.toml`.
pub fn scenario_path(name: &str) -> PathBuf {
    repo_path(&format!("config/scenarios/{name}.toml"))
}

/// `tldv error-model` at the paper's Fig. 4 point (vx = 15 m/s, heave 0.2 m/s upward, bump
/// 10°): a relative vx error of 0.2351 %.
pub const PAPER_ERROR_MODEL: [&str; 7] = [
    "error-model",
    "--vx-mps",
    "15",
    "--vz-mps",
    "-0.2",
    "--bump-deg",
    "10",
];

/// Runs `tldv ARGS` to completion (stdin empty).
pub fn tldv(args: &[&str]) -> Output {
    Command::new(TLDV)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("cannot run tldv {args:?}: {e}"))
}

/// Runs `tldv ARGS` and fails the test, showing its stderr, unless it exits 0.
pub fn tldv_ok(args: &[&str]) -> Output {
    succeeded(&format!("tldv {args:?}"), tldv(args))
}

/// `out` of the command `what`, failing the test (showing its stderr) unless it exited 0.
pub fn succeeded(what: &str, out: Output) -> Output {
    assert_ok(&out, what);
    out
}

/// Waits until the gateway's output file `log` has bytes (it writes cyclic frames from the
/// start: a non-empty file means it is up); fails the test after `limit`.
pub fn wait_for_output(log: &std::path::Path, limit: std::time::Duration) {
    let t0 = std::time::Instant::now();
    while std::fs::metadata(log).map_or(0, |m| m.len()) == 0 {
        assert!(t0.elapsed() < limit, "gateway did not start");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Sends SIGTERM to `child` (`kill -TERM`), which must succeed.
pub fn sigterm(child: &std::process::Child) {
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
}

/// Fails the test, showing `what` (the command) and its exit status and stderr, unless `out`
/// exited 0.
pub fn assert_ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `tldv ARGS` with `input` on its stdin, to completion.
pub fn tldv_with_stdin(args: &[&str], input: &[u8]) -> Output {
    let mut child = Command::new(TLDV)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot spawn tldv {args:?}: {e}"));
    if let Some(mut stdin) = child.stdin.take() {
        stdin
            .write_all(input)
            .unwrap_or_else(|e| panic!("write stdin of tldv {args:?}: {e}"));
    }
    child
        .wait_with_output()
        .unwrap_or_else(|e| panic!("wait for tldv {args:?}: {e}"))
}

/// The python of the project's `.venv` (created by `tools/ensure-venv`, which must succeed:
/// the cantools interop tests never skip).
pub fn venv_python() -> PathBuf {
    let out = Command::new(repo_path("tools/ensure-venv"))
        .output()
        .expect("cannot run tools/ensure-venv");
    assert_ok(
        &out,
        "tools/ensure-venv (the cantools interop tests need it)",
    );
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

/// Runs the project's Python script `tests/<script>` with `args` in the venv (see
/// [`venv_python`]); fails the test, showing its stderr, unless it exits 0.
pub fn venv_script(script: &str, args: &[&str]) -> Output {
    let out = Command::new(venv_python())
        .arg(repo_path("tests").join(script))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the venv python: {e}"));
    assert_ok(&out, &format!("{script} {args:?}"));
    out
}

/// The stdout of `out`, one JSON value a line.
pub fn json_lines(out: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad JSON line {l:?}: {e}")))
        .collect()
}

/// Physical value of `signal` in `frame` decoded by our codec (None when the message is
/// unknown, the signal is not on this multiplexer page, or it carries the NA pattern).
pub fn signal_value(db: &Database, frame: &CanFrame, signal: &str) -> Option<f64> {
    let plan = db.message(frame.id())?;
    let s = &plan.signals[plan.signal_index(signal)?];
    s.active(plan.mux_value(frame.data()))
        .then(|| s.decode(frame.data()))
        .flatten()
}

/// Run `tldv-replay offline` on `dir/s.tldvrec` with the gateway config `cfg` (written to
/// `dir/gw.toml`) and return its frames, each with its time in s since the first (offline the
/// log's clock is the head's, shifted to start at the first record).
pub fn replay_offline(dir: &std::path::Path, cfg: &str) -> Vec<(f64, CanFrame)> {
    let cfg_path = dir.join("gw.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let log = dir.join("out.log");
    let out = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
        .args(["offline", "-q", "--config"])
        .arg(&cfg_path)
        .arg("--out")
        .arg(&log)
        .arg(dir.join("s.tldvrec"))
        .output()
        .unwrap();
    succeeded("tldv-replay offline", out);
    read_frames(&log)
}

/// The frames of a candump log, each with its time in s since the first.
pub fn read_frames(log: &std::path::Path) -> Vec<(f64, CanFrame)> {
    let file = std::io::BufReader::new(std::fs::File::open(log).unwrap());
    let mut t0 = None;
    tldv::bus::candump::CandumpReader::new(file)
        .map(|rec| {
            let rec = rec.unwrap();
            let ts = rec.t.as_secs_f64();
            (ts - *t0.get_or_insert(ts), rec.frame)
        })
        .collect()
}

/// `tldv simulate --scenario SCENARIO --out OUT` and `extra`; fails the test unless it
/// succeeds.
pub fn simulate_to(scenario: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Output {
    let head = [
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    tldv_ok(&[&head[..], extra].concat())
}

/// `tldv simulate` of the scenario text `scenario` into `dir/s.tldvrec`, with the vehicle bus
/// in `dir/s.log` (`--vehicle-log`); returns that log's path and the truth CSV's rows.
pub fn simulate_with_vehicle_log(
    dir: &std::path::Path,
    scenario: &str,
) -> (PathBuf, Vec<tldv::sim::truth::Truth>) {
    let sc = dir.join("scenario.toml");
    std::fs::write(&sc, scenario).unwrap();
    let rec = dir.join("s.tldvrec");
    let vlog = dir.join("s.log");
    simulate_to(&sc, &rec, &["--vehicle-log", vlog.to_str().unwrap()]);
    let truth = tldv::sim::truth::read_all(std::io::BufReader::new(
        std::fs::File::open(dir.join("s.tldvrec.truth.csv")).unwrap(),
    ))
    .unwrap();
    (vlog, truth)
}

/// The Doppler beams `g` sees at `vx` straight ahead (level, no vy/vz): valid, 25 dB, signs
/// measured — what a head's Doppler record carries for that speed.
pub fn doppler_beams(
    g: &tldv::physics::geometry::Geometry,
    vx: f64,
) -> Vec<tldv::head::protocol::record::DopplerBeam> {
    g.forward(
        &nalgebra::Vector3::new(vx, 0.0, 0.0),
        &tldv::physics::geometry::Attitude::LEVEL,
    )
    .iter()
    .map(|&hz| tldv::head::protocol::record::DopplerBeam {
        frequency_hz: hz,
        snr_db: 25.0,
        valid: true,
        sign_assumed: false,
    })
    .collect()
}

/// A Doppler record of `vx` straight ahead (see [`doppler_beams`]), sequence `seq`, stamped
/// `seq × period_ns` on the head clock.
pub fn doppler_record(
    g: &tldv::physics::geometry::Geometry,
    vx: f64,
    seq: u64,
    period_ns: u64,
) -> Vec<u8> {
    let meta = tldv::head::protocol::record::Meta {
        sequence: seq,
        timestamp_ns: seq * period_ns,
        sample_rate_hz: 10e6,
        n: 1024,
    };
    let mut out = Vec::new();
    tldv::head::protocol::record::encode_doppler(&meta, &doppler_beams(g, vx), &mut out)
        .expect("a Doppler record of finite values encodes");
    out
}
