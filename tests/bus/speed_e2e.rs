//! Issue 15 item 3 end to end: a start ABOVE the band resolved by a coarse speed from the
//! vehicle bus (`[vehicle] speed`), on a scenario written here (from the shipped edge
//! crossing's head): complex I/Q at 40 MS/s (band ≈ 38.2 m/s straight ahead), 45 m/s
//! constant for 2 s, speckle and dropouts on, the vehicle bus
//! (`VEH_Dynamics`: yaw rate and `VehicleSpeed`, 100 Hz, 0.5 km/h speed noise) logged by
//! `tldv simulate --vehicle-log` and replayed offline by `tldv-replay offline` with
//! `[vehicle] source = "log:…"`.
//!
//! - without `speed`: no `TLDV_Velocity` frame is valid, `AmbiguityState` stays 0 (unlocked);
//! - with it: frames turn valid once the speed is known, none is more than 0.3 m/s from the
//!   truth, ≥ 90 % of the frames after the first valid one are valid, `LockBasis` = 2
//!   (coarse_speed);
//! - with a vehicle log that stops at 0.8 s (the speed goes stale): the lock keeps tracking.

use crate::common::{
    read_frames, replay_offline, repo_path, signal_value, simulate_with_vehicle_log, tldv_ok,
};
use embedded_can::Frame;
use std::path::Path;
use tldv::codec::Database;

/// The scenario: the shipped `edge_crossing.toml` (I/Q at 40 MS/s, the issue-15 geometry,
/// speckle and dropouts) with its own seed, 2 s at a constant 45 m/s, and a vehicle bus.
fn scenario() -> String {
    let shipped =
        std::fs::read_to_string(repo_path("config/scenarios/edge_crossing.toml")).unwrap();
    let head = &shipped[..shipped.find("[[motion]]").unwrap()];
    assert!(head.contains("allow_out_of_band = true") && head.contains("mode = \"iq\""));
    let head = head
        .replace("duration_s = 6.0", "duration_s = 2.0")
        .replace("seed = 15", "seed = 41");
    assert!(head.contains("duration_s = 2.0") && head.contains("seed = 41"));
    format!(
        "{head}[vehicle_bus]\nrate_hz = 100.0\nspeed_noise_kph = 0.5\n\
         [[motion]]\nt_s = 0.0\nvx_mps = 45.0\n[[motion]]\nt_s = 2.0\nvx_mps = 45.0\n"
    )
}

/// What the replay put on the bus.
#[derive(Debug, Default)]
struct Seen {
    /// `TLDV_Velocity` frames: (time s, valid, Vx).
    velocity: Vec<(f64, bool, Option<f64>)>,
    /// `TLDV_Quality` page 5: (AmbiguityState, LockBasis).
    page5: Vec<(f64, f64)>,
}

fn gateway_config(dir: &Path, vlog: &Path, speed: bool) -> String {
    let speed = if speed {
        "speed = { message = \"VEH_Dynamics\", signal = \"VehicleSpeed\", unit = \"km/h\" }\n"
    } else {
        ""
    };
    format!(
        "[input]\nsource = \"file:{rec}\"\npace = \"fast\"\n[dsp]\ndirection = \"iq\"\n\
         [output]\ntarget = \"log:-\"\n[vehicle]\nsource = \"log:{vlog}\"\n{speed}",
        rec = dir.join("s.tldvrec").display(),
        vlog = vlog.display(),
    )
}

fn replay(dir: &Path, cfg: &str) -> Seen {
    decode(replay_offline(dir, cfg))
}

/// The velocity validity and page 5 of `frames` (time s, frame).
fn decode(frames: Vec<(f64, tldv::codec::CanFrame)>) -> Seen {
    let db = Database::from_file(&repo_path("dbc/tldv.dbc")).unwrap();
    let mut seen = Seen::default();
    for (t, frame) in frames {
        let val = |s: &str| signal_value(&db, &frame, s);
        match db.message(frame.id()).map(|m| m.name.as_str()) {
            Some("TLDV_Velocity") => {
                seen.velocity
                    .push((t, val("VxValid") == Some(1.0), val("Vx")))
            }
            Some("TLDV_Quality") if val("QualityPage") == Some(5.0) => seen
                .page5
                .push((val("AmbiguityState").unwrap(), val("LockBasis").unwrap())),
            _ => {}
        }
    }
    assert!(seen.velocity.len() > 150, "{} frames", seen.velocity.len());
    assert!(!seen.page5.is_empty());
    seen
}

/// The frames with a coarse speed: valid from soon after the start, and accurate.
fn check_resolved(seen: &Seen, truth_vx: f64) {
    let first = seen
        .velocity
        .iter()
        .position(|v| v.1)
        .expect("no valid TLDV_Velocity frame with a coarse speed");
    let t_first = seen.velocity[first].0;
    // The speed is known from the first vehicle frame (t = 0); the lock needs one accepted
    // measurement and the cycle filter a few: 0.2 s leaves room for both.
    assert!(t_first < 0.2, "first valid frame at {t_first} s");
    let after = &seen.velocity[first..];
    let valid: Vec<_> = after.iter().filter(|v| v.1).collect();
    let worst = valid
        .iter()
        .map(|v| (v.2.unwrap() - truth_vx).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "first valid at {t_first:.3} s; {} of {} frames valid after it; worst |Vx − truth| {worst:.3} m/s",
        valid.len(),
        after.len()
    );
    // The bound: no valid frame more than 0.3 m/s from the truth (an alias would be
    // off by ≈ 75 m/s, the speckle noise per frame is ≈ 0.05 m/s).
    assert!(worst <= 0.3, "valid frame {worst} m/s off");
    // The brief's bound: ≥ 90 % valid once resolved (speckle fades can refuse single
    // blocks; the cycle filter bridges most of them).
    assert!(
        valid.len() * 10 >= after.len() * 9,
        "{} of {} valid",
        valid.len(),
        after.len()
    );
}

#[test]
fn a_start_above_the_band_is_resolved_only_with_a_coarse_speed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (vlog, truth) = simulate_with_vehicle_log(d, &scenario());
    // Constant speed: every truth row is 45 m/s straight ahead (exact, from the scenario).
    assert!(truth.iter().all(|r| r.v_mps == [45.0, 0.0, 0.0]));

    // Without a coarse speed: never a valid (aliased) velocity, and unlocked throughout.
    let none = replay(d, &gateway_config(d, &vlog, false));
    let valid = none.velocity.iter().filter(|v| v.1).count();
    assert_eq!(valid, 0, "valid frames without a coarse speed");
    assert!(
        none.page5.iter().all(|p| p.0 == 0.0),
        "AmbiguityState without a coarse speed: {:?}",
        none.page5
    );

    // With the logged `VehicleSpeed`.
    let with = replay(d, &gateway_config(d, &vlog, true));
    check_resolved(&with, 45.0);
    let last = with.page5.last().unwrap();
    assert_eq!(
        last.1, 2.0,
        "LockBasis (2 = coarse_speed): {:?}",
        with.page5
    );
    assert_eq!(last.0, 2.0, "AmbiguityState (2 = beyond_band)");

    // The same through `tldv run --input file:` (the config's input, frames to a log).
    let run_log = d.join("run.log");
    let cfg = gateway_config(d, &vlog, true).replace(
        "target = \"log:-\"",
        &format!("target = \"log:{}\"", run_log.display()),
    );
    std::fs::write(d.join("run.toml"), cfg).unwrap();
    tldv_ok(&["run", "--config", d.join("run.toml").to_str().unwrap()]);
    let run = decode(read_frames(&run_log));
    check_resolved(&run, 45.0);
    assert_eq!(run.page5.last().unwrap().1, 2.0, "tldv run: LockBasis");

    // The vehicle log stops at 0.8 s: the speed goes stale 100 ms later, the lock acquired
    // from it keeps tracking to the end (same bounds on the whole run).
    let text = std::fs::read_to_string(&vlog).unwrap();
    let cut: String = text
        .lines()
        .filter(|l| {
            let t: f64 = l[1..l.find(')').unwrap()].parse().unwrap();
            t < 0.8
        })
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(cut.lines().count() == 80, "{} lines", cut.lines().count());
    let short = d.join("short.log");
    std::fs::write(&short, cut).unwrap();
    let stale = replay(d, &gateway_config(d, &short, true));
    check_resolved(&stale, 45.0);
    let late = stale
        .velocity
        .iter()
        .filter(|v| v.0 > 1.5)
        .collect::<Vec<_>>();
    assert!(
        !late.is_empty() && late.iter().all(|v| v.1),
        "invalid after the speed went stale"
    );
    assert_eq!(
        stale.page5.last().unwrap().0,
        2.0,
        "still locked beyond the band"
    );
}
