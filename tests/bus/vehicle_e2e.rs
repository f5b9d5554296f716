//! Vehicle-level output end to end on scenarios written here (not shipped ones): straight,
//! a steady turn, straight again. First drive: a right turn at 12 deg/s, the head 1.7 m ahead
//! of the origin and 0.45 m right of the centre line, turned 1.3° in yaw and 0.8° in pitch
//! (0.2° roll, "measured"); second: its mirror at 25 m/s with another mounting. I/Q, speckle
//! and dropouts on; yaw rate on the vehicle bus at 100 Hz with 0.05 deg/s noise.
//!
//! `tldv simulate --vehicle-log` → `tldv calibrate` → `tldv-replay offline` with the
//! calibration and `[vehicle] source = "log:…"` → frames decoded by our codec and compared
//! with the truth CSV (origin velocity and yaw rate moved to each point by `v + ω × r`).

use crate::common::{replay_offline, repo_path, simulate_with_vehicle_log, tldv_ok};
use embedded_can::Frame;
use std::path::Path;
use tldv::codec::Database;
use tldv::sim::truth;

/// One drive of the class the issue describes: straight 4 s, a 0.6 s transition into a
/// steady turn, the turn until 7.4 s, out of it by 8 s, straight to 12 s.
struct Drive {
    /// The head's true position in the vehicle frame (m).
    head: [f64; 3],
    /// The head's true yaw, pitch, roll on the vehicle (deg); roll is "measured" (given).
    yaw_deg: f64,
    pitch_deg: f64,
    roll_deg: f64,
    /// Speed (m/s), the turn's yaw rate (deg/s) and the origin's lateral velocity in it.
    vx_mps: f64,
    yaw_rate_dps: f64,
    vy_turn_mps: f64,
    seed: u64,
}

impl Drive {
    fn scenario(&self) -> String {
        let Drive {
            head: [hx, hy, hz],
            yaw_deg,
            pitch_deg,
            roll_deg,
            vx_mps: vx,
            yaw_rate_dps: w,
            vy_turn_mps: vy,
            seed,
        } = self;
        let mut text = include_str!("../common/scenarios/vehicle_turn.toml").to_string();
        for (key, value) in [
            ("seed", seed.to_string()),
            ("hx", hx.to_string()),
            ("hy", hy.to_string()),
            ("hz", hz.to_string()),
            ("yaw_deg", yaw_deg.to_string()),
            ("pitch_deg", pitch_deg.to_string()),
            ("roll_deg", roll_deg.to_string()),
            ("vx", vx.to_string()),
            ("vy", vy.to_string()),
            ("w", w.to_string()),
        ] {
            text = text.replace(&format!("{{{key}}}"), &value);
        }
        assert!(!text.contains('{'), "a placeholder left: {text}");
        text
    }

    /// Reference points: rear axle (the origin), front axle, the road below the head.
    fn points(&self) -> [[f64; 3]; 3] {
        [
            [0.0, 0.0, 0.0],
            [2.9, 0.0, 0.0],
            [self.head[0], self.head[1], 0.0],
        ]
    }

    /// The gateway's config: the head's position and roll as measured, yaw and pitch as
    /// given (from the calibration, or 0 before it).
    fn config(&self, dir: &Path, yaw: f64, pitch: f64, source: &str) -> String {
        let [[ax, ay, az], [bx, by, bz], [cx, cy, cz]] = self.points();
        let [hx, hy, hz] = self.head;
        format!(
            r#"[input]
source = "file:{rec}"
pace = "fast"
[dsp]
direction = "iq"
[output]
target = "log:-"
[mounting]
position_m = [{hx}, {hy}, {hz}]
yaw_deg = {yaw}
pitch_deg = {pitch}
roll_deg = {roll}
[[reference_points]]
name = "rear_axle"
position_m = [{ax}, {ay}, {az}]
[[reference_points]]
name = "front_axle"
position_m = [{bx}, {by}, {bz}]
[[reference_points]]
name = "below_head"
position_m = [{cx}, {cy}, {cz}]
[vehicle]
source = "{source}"
"#,
            roll = self.roll_deg,
            rec = dir.join("s.tldvrec").display()
        )
    }
}

struct Errors {
    slip: Vec<Vec<f64>>,
    vx_rel: Vec<Vec<f64>>,
    invalid: Vec<usize>,
    frames: Vec<usize>,
    head_slip: Vec<f64>,
    /// The decoded `TLDV_Angles.SlipAngle` values themselves.
    head_raw: Vec<f64>,
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Replay with `cfg`, decode, compare with the truth at each point.
fn replay(drive: &Drive, dir: &Path, cfg: &str, truth: &[truth::Truth]) -> Errors {
    let db = Database::from_file(&repo_path("dbc/tldv.dbc")).unwrap();
    let mut e = Errors {
        slip: vec![Vec::new(); 3],
        vx_rel: vec![Vec::new(); 3],
        invalid: vec![0; 3],
        frames: vec![0; 3],
        head_slip: Vec::new(),
        head_raw: Vec::new(),
    };
    for (t, frame) in replay_offline(dir, cfg) {
        let k = truth.partition_point(|r| r.t_s <= t + 1e-9).max(1) - 1;
        let r = &truth[k];
        let w = r.yaw_rate_dps.to_radians();
        let at = |p: [f64; 3]| (r.v_mps[0] - w * p[1], r.v_mps[1] + w * p[0]);
        let val = |s: &str| crate::common::signal_value(&db, &frame, s);
        let name = db.message(frame.id()).map(|m| m.name.as_str());
        match name {
            Some("TLDV_RefPoint") => {
                let i = val("RefPointIndex").unwrap() as usize;
                e.frames[i] += 1;
                if val("RefValid") != Some(1.0) {
                    e.invalid[i] += 1;
                    continue;
                }
                let (tx, ty) = at(drive.points()[i]);
                if let Some(s) = val("RefSlipAngle") {
                    e.slip[i].push(s - ty.atan2(tx).to_degrees());
                }
                e.vx_rel[i].push((val("RefVx").unwrap() - tx) / tx);
            }
            Some("TLDV_Angles") if val("SlipValid") == Some(1.0) => {
                let (tx, ty) = at(drive.head);
                e.head_slip
                    .push(val("SlipAngle").unwrap() - ty.atan2(tx).to_degrees());
            }
            _ => {}
        }
    }
    e
}

/// The drive of the module doc: a right turn, the head ahead and right of the centre line.
#[test]
fn calibration_and_reference_points_on_an_unseen_cornering_drive() {
    check(&Drive {
        head: [1.7, 0.45, 0.5],
        yaw_deg: 1.3,
        pitch_deg: 0.8,
        roll_deg: 0.2,
        vx_mps: 18.0,
        yaw_rate_dps: 12.0,
        vy_turn_mps: -0.12,
        seed: 29,
    });
}

/// The mirror of it and more: a left turn at 25 m/s, the head left of the centre line and
/// closer to the origin, turned the other way in yaw and roll.
#[test]
fn calibration_and_reference_points_on_a_left_turn_with_the_head_turned_left() {
    check(&Drive {
        head: [1.1, -0.6, 0.45],
        yaw_deg: -1.1,
        pitch_deg: 0.6,
        roll_deg: -0.3,
        vx_mps: 25.0,
        yaw_rate_dps: -10.0,
        vy_turn_mps: 0.1,
        seed: 7,
    });
}

/// Simulate `drive`, calibrate, replay with and without the yaw rate, check the issue's
/// acceptance bounds.
fn check(drive: &Drive) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (vlog, truth) = simulate_with_vehicle_log(d, &drive.scenario());
    let source = format!("log:{}", vlog.display());

    // Calibration, starting from a config that knows nothing of the angles.
    std::fs::write(d.join("cal.toml"), drive.config(d, 0.0, 0.0, &source)).unwrap();
    let out = tldv_ok(&[
        "calibrate",
        "--config",
        d.join("cal.toml").to_str().unwrap(),
        "--json",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (yaw, pitch) = (
        j["yaw_deg"].as_f64().unwrap(),
        j["pitch_deg"].as_f64().unwrap(),
    );
    eprintln!("calibration: {j}");
    // The issue's acceptance bounds: yaw within 0.05°, pitch within 0.1°. (Measured here:
    // ≈ 0.003° and 0.001° off, σ ≈ 0.0015° / 0.0007°.)
    assert!((yaw - drive.yaw_deg).abs() < 0.05, "yaw {yaw}");
    assert!((pitch - drive.pitch_deg).abs() < 0.1, "pitch {pitch}");
    assert!(j["straight_s"].as_f64().unwrap() >= 6.0, "{j}");
    assert!(j["sigma_yaw_deg"].as_f64().unwrap() > 0.0);

    // With the calibration and the logged yaw rate.
    let e = replay(drive, d, &drive.config(d, yaw, pitch, &source), &truth);
    for i in 0..3 {
        let (s, v) = (rms(&e.slip[i]), rms(&e.vx_rel[i]) * 100.0);
        let bias = e.slip[i].iter().sum::<f64>() / e.slip[i].len() as f64;
        eprintln!(
            "point {i}: {} frames, {} invalid, RefSlipAngle error rms {s:.4}° mean {bias:.4}°, \
             RefVx error rms {v:.4} %",
            e.frames[i], e.invalid[i]
        );
        // 12 s at 50 Hz = 600 frames. Invalid: the cycle filter bridges the beam dropouts
        // (0.5 /s per beam, ≈ 4 ms), so 0 are measured; allow 5 % (a dropout longer than
        // the filter's staleness).
        assert!(
            e.frames[i] >= 590 && e.invalid[i] <= 30,
            "point {i}: {} invalid",
            e.invalid[i]
        );
        // The geometry is right: no bias beyond 0.02° (the per-cycle noise averages out;
        // measured ≈ 0.001°).
        assert!(bias.abs() < 0.02, "point {i} slip bias {bias}");
        // The issue's acceptance bounds. Measured with the cycle filter: ≈ 0.036° and
        // 0.063 % on the right turn (without it, one block's speckle noise per frame gave
        // 0.13° and 0.22 %).
        assert!(s < 0.1, "point {i} slip rms {s}");
        assert!(v < 0.15, "point {i} vx rms {v} %");
    }
    let hs = rms(&e.head_slip);
    eprintln!("TLDV_Angles.SlipAngle vs truth at the head: rms {hs:.4}°");
    // The issue: within 0.1° of the truth at the head (measured ≈ 0.036° RMS).
    assert!(hs < 0.1, "head slip rms {hs}");

    // Without a yaw rate: every point with a lever arm invalid, the one below the head not,
    // and the head-level angles the same as with it.
    let n = replay(drive, d, &drive.config(d, yaw, pitch, "none"), &truth);
    assert_eq!(n.invalid[0], n.frames[0]);
    assert_eq!(n.invalid[1], n.frames[1]);
    assert_eq!(
        n.invalid[2], e.invalid[2],
        "only the dropouts, as with the yaw rate"
    );
    assert!(
        n.head_raw == e.head_raw,
        "head-level messages affected by the yaw rate"
    );
}
