//! Issue 21, a test day in a real car, as processes: a simulated head over UDP in real time
//! into `tldv run` with two outputs and the recorder; the recording re-processed with
//! `tldv-replay offline`; `TLDV_Time` against the system clock; a recorder writing to
//! `/dev/full`; bad `--output` / `--record` values.

use crate::common::{assert_ok, repo_path, sigterm, tldv as run, wait_for_output, TLDV};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;
use tldv::bus::candump::CandumpReader;
use tldv::codec::Database;
use tldv::signals::DEFAULT_DBC;

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("port")
        .port()
}

/// `tldv run` on `udp://127.0.0.1:PORT` with `extra` flags, started once its first output
/// file `first_log` has frames (the input is bound before the loop writes).
fn spawn(port: u16, extra: &[&str], first_log: &Path) -> Child {
    let child = Command::new(TLDV)
        .args(["run", "--input", &format!("udp://127.0.0.1:{port}")])
        .args(extra)
        .args(["--log-level", "info"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn gateway");
    wait_for_output(first_log, Duration::from_secs(20));
    child
}

/// [`spawn`] with its first output the candump log `log`, then `extra`.
fn spawn_logging(port: u16, log: &Path, extra: &[&str]) -> Child {
    let out = format!("log:{}", log.display());
    spawn(
        port,
        &[&["--output", out.as_str()][..], extra].concat(),
        log,
    )
}

/// SIGTERM, then the output (exit 0 required).
fn stop(child: Child) -> Output {
    sigterm(&child);
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The slalom scenario (yaw, lateral velocity changing all the time) made lighter for a
/// shared 2-core machine (200 blocks/s of 256 samples: N·SNR 24 dB, far above the peak-search
/// threshold), over UDP for `s` seconds, in real time.
fn drive(port: u16, s: &str) {
    let text = std::fs::read_to_string(repo_path("config/scenarios/slalom.toml")).unwrap();
    let light = text
        .replace("block_rate_hz = 1000.0", "block_rate_hz = 200.0")
        .replace("\nn = 1024", "\nn = 256");
    assert_ne!(light, text);
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("slalom-light.toml");
    std::fs::write(&sc, light).unwrap();
    simulate_udp(&sc, port, s);
}

/// The full slalom (1000 blocks/s of 1024 samples), as the test car's head sends it: the
/// live-vs-offline comparison needs the filter fed as densely as in a car.
fn drive_full(port: u16, s: &str) {
    simulate_udp(&repo_path("config/scenarios/slalom.toml"), port, s);
}

/// `tldv simulate` of `scenario` over UDP to `127.0.0.1:PORT` for `s` seconds, in real time.
fn simulate_udp(scenario: &Path, port: u16, s: &str) {
    let out = Command::new(TLDV)
        .args(["simulate", "--scenario"])
        .arg(scenario)
        .args(["--udp", &format!("127.0.0.1:{port}"), "--duration", s])
        .output()
        .expect("simulate");
    assert_ok(&out, "simulate");
}

/// Per cycle of a log: (candump time s, TimeUtc ms, Vx, Vy) of each `TLDV_Velocity` with
/// valid vx/vy followed by its `TLDV_Time` with a valid time.
fn timed_velocities(log: &Path) -> Vec<(f64, f64, f64, f64)> {
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let r = CandumpReader::new(std::io::BufReader::new(std::fs::File::open(log).unwrap()));
    let get = |f: &tldv::codec::CanFrame, s: &str| crate::common::signal_value(&db, f, s);
    let mut out = Vec::new();
    let mut vel = None;
    for rec in r {
        let rec = rec.unwrap();
        let f = rec.frame;
        match db
            .message(embedded_can::Frame::id(&f))
            .map(|m| m.name.as_str())
        {
            Some("TLDV_Velocity") => {
                vel = (get(&f, "VxValid") == Some(1.0) && get(&f, "VyValid") == Some(1.0))
                    .then(|| (get(&f, "Vx").unwrap(), get(&f, "Vy").unwrap()));
            }
            Some("TLDV_Time") => {
                if let (Some((vx, vy)), Some(1.0)) = (vel.take(), get(&f, "TimeValid")) {
                    out.push((rec.t.as_secs_f64(), get(&f, "TimeUtc").unwrap(), vx, vy));
                }
            }
            _ => {}
        }
    }
    out
}

/// Done-when of issue 21, part one: two log outputs carry the same frames; the recording
/// replays offline to the live velocities; `TLDV_Time` is the system clock's time.
#[test]
fn two_outputs_agree_and_the_recording_replays_to_the_live_velocities() {
    let d = tempfile::tempdir().unwrap();
    let [a, b, rec] = ["a.log", "b.log", "r.rec"].map(|f| d.path().join(f));
    let port = free_port();
    let child = spawn_logging(
        port,
        &a,
        &[
            "--output",
            &format!("log:{}", b.display()),
            "--record",
            &rec.display().to_string(),
        ],
    );
    drive_full(port, "3");
    let out = stop(child);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("0 dropped (disk too slow), 0 lost"), "{err}");
    // The same frames, byte for byte, in both outputs.
    let (ta, tb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(!ta.is_empty());
    assert!(ta == tb, "the two log outputs differ");

    let live = timed_velocities(&a);
    // 3 s at 100 Hz; a loaded machine may lose a few cycles at start and end.
    assert!(live.len() > 200, "{} timed velocity frames", live.len());
    // TLDV_Time is the system clock's time of the measurement sent: within 50 ms of the
    // frame's own (system-clock) candump stamp.
    let worst = live
        .iter()
        .map(|(t, utc, ..)| (t * 1e3 - utc).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 50.0, "TLDV_Time {worst} ms from the system clock");

    let re = d.path().join("re.log");
    let o = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
        .args(["-q", "offline"])
        .arg(&rec)
        .arg("--vehicle-log")
        .arg(d.path().join("r.rec.vehicle.log"))
        .arg("--sends")
        .arg(d.path().join("r.rec.sends"))
        .arg("--out")
        .arg(&re)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let offline = timed_velocities(&re);
    // Matched by time: on the live run's send instants (`--sends`) the offline frames fall
    // at the live ticks, so a live frame's TimeUtc is also an offline frame's.
    let by_time: std::collections::HashMap<i64, (f64, f64)> = offline
        .iter()
        .map(|&(_, utc, vx, vy)| (utc as i64, (vx, vy)))
        .collect();
    let diffs: Vec<(f64, f64)> = live
        .iter()
        .filter_map(|&(_, utc, vx, vy)| by_time.get(&(utc as i64)).map(|(x, y)| (vx - x, vy - y)))
        .collect();
    assert!(
        diffs.len() * 100 >= live.len() * 99,
        "{} of {} live frames have an offline frame at their time",
        diffs.len(),
        live.len()
    );
    let rms = |k: fn(&(f64, f64)) -> f64| {
        (diffs.iter().map(|d| k(d).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt()
    };
    let (rx, ry) = (rms(|d| d.0), rms(|d| d.1));
    let differ = diffs.iter().filter(|d| d.0 != 0.0 || d.1 != 0.0).count();
    eprintln!(
        "live vs offline: RMS vx {:.2} mm/s, vy {:.2} mm/s over {} frames ({differ} differ)",
        rx * 1e3,
        ry * 1e3,
        diffs.len()
    );
    // The bound, 2 mm/s RMS. Replayed on the live timeline (each record taken in
    // when live took it in, each tick at its live instant, in the live order) the head-clock
    // fit, the filter and the schedule see what they saw live, so the frames are the same bit
    // for bit: measured 0 of 301 differ. Anything else is a replay that diverged.
    assert!(rx <= 0.002 && ry <= 0.002, "RMS vx {rx} vy {ry} m/s");
}

/// A recorder that can write nothing (`/dev/full`) is counted and logged once; the CAN path
/// (here a log output) loses no frame.
#[test]
fn recording_to_dev_full_loses_no_frame() {
    let d = tempfile::tempdir().unwrap();
    let a = d.path().join("a.log");
    let port = free_port();
    let child = spawn_logging(port, &a, &["--record", "/dev/full"]);
    drive(port, "2");
    let out = stop(child);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.matches("the recording stops here").count(),
        1,
        "the write error is logged once: {err}"
    );
    let done = err
        .lines()
        .find(|l| l.contains("done: "))
        .unwrap_or_default();
    assert!(done.contains(" 0 dropped"), "{done}");
    // 2 s of 10 ms velocity cycles were all sent.
    let n = timed_velocities(&a).len();
    assert!(n > 150, "{n} velocity frames");
}

/// Bad values are errors naming the flag or key.
#[test]
fn bad_outputs_and_recordings_are_clear_errors() {
    for (args, needle) in [
        (
            vec!["--output", "vcan0", "--output", "vcan0"],
            "given twice",
        ),
        (vec!["--record", "/tmp/x-%q.rec"], "%q"),
        (
            vec!["--record", "/nonexistent-dir/x.rec"],
            "cannot create recording /nonexistent-dir/x.rec",
        ),
    ] {
        let mut a = vec!["run", "--input", "sim:straight"];
        a.extend(args);
        let o = run(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{a:?}: {err}");
    }
    // A sends file that is not one names its file and line; a missing one its file.
    let d = tempfile::tempdir().unwrap();
    let (rec, sends) = (d.path().join("r.rec"), d.path().join("r.rec.sends"));
    let o = run(&[
        "simulate",
        "--scenario",
        &repo_path("config/scenarios/straight.toml")
            .display()
            .to_string(),
        "--duration",
        "0.05",
        "--out",
        &rec.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::write(&sends, "start 10\n12 x 3\n").unwrap();
    for (file, needle) in [
        (
            sends.clone(),
            format!("{}:2: sequence `x` is not a whole number", sends.display()),
        ),
        (
            d.path().join("none.sends"),
            format!("cannot read {}", d.path().join("none.sends").display()),
        ),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_tldv-replay"))
            .args(["-q", "offline"])
            .arg(&rec)
            .arg("--sends")
            .arg(&file)
            .args(["--out", "-"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(&needle), "{err}");
    }
}

/// The slalom scenario with a mounting the gateway's config does not know (yaw 2.3°, pitch
/// −0.8°, another seed): "a drive you have not seen".
fn unseen_scenario() -> String {
    let text = std::fs::read_to_string(repo_path("config/scenarios/slalom.toml")).unwrap();
    let t = text
        .replace("yaw_deg = 1.0", "yaw_deg = 2.3")
        .replace("pitch_deg = 0.6", "pitch_deg = -0.8")
        .replace("seed = 11", "seed = 4711");
    assert_ne!(t, text);
    t
}

/// Done-when of issue 21, part two: `tldv calibrate` on a live UDP head with the vehicle
/// bus reads yaw within 0.05° and pitch within 0.1°; `--write-config` writes them into
/// `[mounting]`, keeping the comments, and the file passes `tldv check`.
#[test]
fn live_calibration_over_udp_finds_an_unseen_mounting_and_writes_the_config() {
    let d = tempfile::tempdir().unwrap();
    let sc = d.path().join("unseen.toml");
    std::fs::write(&sc, unseen_scenario()).unwrap();
    let port = free_port();
    let vlog = d.path().join("v.log");
    // The vehicle bus first (on the head clock, as the recorder writes it), then the head
    // live over UDP.
    let o = Command::new(TLDV)
        .args(["simulate", "--scenario"])
        .arg(&sc)
        .arg("--vehicle-log")
        .arg(&vlog)
        .arg("--out")
        .arg(d.path().join("unused.tldvrec"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = d.path().join("car.toml");
    std::fs::write(
        &cfg,
        format!(
            "# the test car\n[input]\nsource = \"udp://127.0.0.1:{port}\"\n\n[mounting]\n\
             # measured with a tape\nposition_m = [1.5, -0.4, 0.45]\nyaw_deg = 0.0   # unknown\n\
             pitch_deg = 0.0\nroll_deg = 0.3   # inclinometer\n\n[vehicle]\nsource = \"log:{}\"\n\
             yaw_rate = {{ message = \"VEH_Dynamics\", signal = \"YawRate\", unit = \"deg/s\" }}\n\
             timeout_ms = 100\n",
            vlog.display()
        ),
    )
    .unwrap();
    let cal = Command::new(TLDV)
        .args(["calibrate", "--config"])
        .arg(&cfg)
        .args([
            "--json",
            "--sigma-deg",
            "0.005",
            "--max-s",
            "60",
            "--write-config",
        ])
        .arg(&cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // The calibration ends once both σ reach the target (the head then sends into a
    // closed port: its exit status is not looked at), else SIGINT (Ctrl-C) after the
    // drive ends it with what it has.
    let _ = Command::new(TLDV)
        .args(["simulate", "--scenario"])
        .arg(&sc)
        .args(["--udp", &format!("127.0.0.1:{port}"), "--duration", "12"])
        .output()
        .expect("simulate");
    let _ = Command::new("kill")
        .args(["-INT", &cal.id().to_string()])
        .status();
    let out = cal.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("straight"), "progress lines: {err}");
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (yaw, pitch) = (
        j["yaw_deg"].as_f64().unwrap(),
        j["pitch_deg"].as_f64().unwrap(),
    );
    eprintln!("live calibration: yaw {yaw:.4}° (true 2.3), pitch {pitch:.4}° (true −0.8)");
    assert!((yaw - 2.3).abs() <= 0.05, "yaw {yaw}");
    assert!((pitch + 0.8).abs() <= 0.1, "pitch {pitch}");
    let written = std::fs::read_to_string(&cfg).unwrap();
    for kept in ["# the test car", "# measured with a tape", "# inclinometer"] {
        assert!(written.contains(kept), "{kept:?} lost:\n{written}");
    }
    let c = tldv::app::config::Config::load(&cfg).unwrap();
    let m = c.mounting.unwrap();
    assert!((m.yaw_deg - yaw).abs() < 1e-3 && (m.pitch_deg - pitch).abs() < 1e-3);
    let check = run(&["check", "--config", &cfg.display().to_string()]);
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
}

fn ctl(sock: &Path, args: &[&str]) -> (bool, serde_json::Value) {
    let mut a = vec!["ctl", "--socket"];
    let s = sock.display().to_string();
    a.push(&s);
    a.extend(args);
    let o = run(&a);
    let v = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.success(), v)
}

/// `tldv ctl`: reset-distance brings `Distance` on the bus below 0.5 m within 200 ms and is
/// acknowledged; calibrate start/stop/cancel answer done/busy/refused; status is JSON; the
/// socket is mode 0660; the trip distance survives a restart through the state file.
#[test]
fn ctl_resets_the_distance_and_answers_calibration_commands() {
    use std::os::unix::fs::PermissionsExt;
    let d = tempfile::tempdir().unwrap();
    let [a, sock, state] = ["a.log", "ctl", "state.json"].map(|f| d.path().join(f));
    let port = free_port();
    let cfg = d.path().join("gw.toml");
    std::fs::write(
        &cfg,
        format!(
            "[control]\nstate_file = \"{}\"\n[output]\ntarget = \"log:{}\"\n",
            state.display(),
            a.display()
        ),
    )
    .unwrap();
    let start = |a: &Path| {
        spawn(
            port,
            &[
                "--config",
                &cfg.display().to_string(),
                "--control",
                &sock.display().to_string(),
            ],
            a,
        )
    };
    let child = start(&a);
    let mode = std::fs::metadata(&sock).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o660);
    let sim = std::thread::spawn(move || drive(port, "3"));
    std::thread::sleep(Duration::from_millis(1500));
    let (ok, st) = ctl(&sock, &["status"]);
    assert!(ok && st["distance_m"].as_f64().unwrap() > 5.0, "{st}");
    // The whole status: a running sensor's counters, its mounting, no calibration yet.
    // 1.5 s of the drive's 200 records/s is 300 measurements; over 100 leaves a loaded
    // machine its start-up.
    assert!(st["measurements"].as_u64().unwrap() > 100, "{st}");
    assert!(st["frames_sent"].as_u64().unwrap() > 100, "{st}");
    for k in ["frames_dropped", "malformed", "sequence_gaps"] {
        assert!(st[k].as_u64().is_some(), "{k}: {st}");
    }
    assert!(st["mounting"]["yaw_deg"].as_f64().is_some(), "{st}");
    assert_eq!(st["calibration"]["state"], "idle", "{st}");
    let t_reset = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    let (ok, r) = ctl(&sock, &["reset-distance"]);
    assert!(ok && r["result"] == "done", "{r}");
    let (ok, r) = ctl(&sock, &["calibrate", "start"]);
    assert!(ok, "{r}");
    let (ok, st) = ctl(&sock, &["status"]);
    assert!(ok && st["calibration"]["state"] == "running", "{st}");
    assert!(
        st["calibration"]["progress"]["straight_s"]
            .as_f64()
            .is_some(),
        "{st}"
    );
    let (ok, r) = ctl(&sock, &["calibrate", "start"]);
    assert!(!ok && r["result"] == "busy", "{r}");
    let (ok, r) = ctl(&sock, &["calibrate", "cancel"]);
    assert!(ok, "{r}");
    let (ok, r) = ctl(&sock, &["calibrate", "stop"]);
    assert!(!ok && r["result"] == "refused", "nothing to stop: {r}");
    sim.join().unwrap();
    let out = stop(child);
    assert!(String::from_utf8_lossy(&out.stderr).contains("distance reset to 0"));
    // On the bus: the first TLDV_Distance after the reset reads < 0.5 m within 200 ms, and
    // an ack with AckCommand 1, AckResult 0 is there.
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let r = CandumpReader::new(std::io::BufReader::new(std::fs::File::open(&a).unwrap()));
    let mut first_after = None;
    let mut acks = Vec::new();
    for rec in r {
        let rec = rec.unwrap();
        let t = rec.t.as_secs_f64();
        let name = db
            .message(embedded_can::Frame::id(&rec.frame))
            .map(|m| m.name.clone());
        let get = |s: &str| crate::common::signal_value(&db, &rec.frame, s).unwrap();
        match name.as_deref() {
            Some("TLDV_Distance") if t >= t_reset && first_after.is_none() => {
                first_after = Some((t - t_reset, get("Distance")))
            }
            Some("TLDV_CommandAck") => acks.push((get("AckCommand"), get("AckResult"))),
            _ => {}
        }
    }
    let (dt, dist) = first_after.expect("a Distance frame after the reset");
    // The reset is sent at once with its ack: well inside 200 ms (the ctl process's start
    // is inside this margin too).
    assert!(dt <= 0.2 && dist.abs() < 0.5, "{dist} m after {dt} s");
    assert_eq!(
        acks,
        vec![(1.0, 0.0), (2.0, 0.0), (2.0, 3.0), (4.0, 0.0), (3.0, 1.0)],
        "acks (command, result)"
    );
    // The state file holds the trip distance; a restart goes on from it.
    let kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    let kept_m = kept["distance_m"].as_f64().unwrap();
    assert!(kept_m > 1.0, "{kept}");
    let a2 = d.path().join("a2.log");
    std::fs::write(
        &cfg,
        std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("a.log", "a2.log"),
    )
    .unwrap();
    let child = start(&a2);
    let (ok, st) = ctl(&sock, &["status"]);
    assert!(
        ok && (st["distance_m"].as_f64().unwrap() - kept_m).abs() < 1e-6,
        "{st} vs {kept}"
    );
    stop(child);
    // A bad command line is refused with a message.
    let o = run(&["ctl", "--socket", "/nonexistent/ctl", "status"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("cannot reach"));
}
