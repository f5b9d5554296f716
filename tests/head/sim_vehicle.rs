//! The simulator's vehicle side: `[mounting]` (lever arm and rotation of the head), the yaw
//! rate in `[[motion]]`, the vehicle bus (`[vehicle_bus]`, `--vehicle-log`) and the truth
//! CSV's yaw-rate column — and that scenarios without them give exactly the bytes they did.

use crate::common::assert_ok;
use nalgebra::Vector3;
use std::io::{BufReader, Cursor};
use std::process::Command;
use tldv::bus::candump::CandumpReader;
use tldv::physics::geometry::Attitude;
use tldv::physics::solve::Solver;
use tldv::sim::{truth, Scenario, Simulator, Truth, VehicleBusSim};
use tldv::vehicle::{
    build_points, AxisVelocity, Mounting, ReferencePointConfig, SignalReading, SlipGate,
    VehicleStage, YawRateReading, YawRateStatus,
};

const BASE: &str = include_str!("../common/scenarios/iq_doppler_header.toml");

const MOTION: &str = r#"
[[motion]]
t_s = 0.0
vx_mps = 20.0
vy_mps = -0.1
yaw_rate_dps = 12.0
"#;

const MOUNTING: &str = r#"
[mounting]
position_m = [1.6, -0.5, 0.4]
yaw_deg = 1.3
pitch_deg = 0.8
roll_deg = 0.4
"#;

fn scenario(text: &str) -> Scenario {
    Scenario::from_toml_str(text, "inline").unwrap()
}

fn run(s: &Scenario) -> (Vec<Vec<u8>>, Vec<Truth>) {
    let mut sim = Simulator::new(s).unwrap();
    let (mut recs, mut truths, mut buf) = (Vec::new(), Vec::new(), Vec::new());
    while let Some(t) = sim.next_record(&mut buf).unwrap() {
        recs.push(buf.clone());
        truths.push(t);
    }
    (recs, truths)
}

fn shipped(name: &str) -> Scenario {
    Scenario::load(std::path::Path::new(&format!(
        "{}/config/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    )))
    .unwrap()
}

#[test]
fn neutral_mounting_and_a_vehicle_bus_leave_the_head_bytes_unchanged() {
    // The straight scenario (samples, speckle, dropouts), 0.1 s: a mounting at the origin
    // with zero angles takes the mounting code path and must give the same bytes; so must a
    // noisy vehicle bus (its own RNG stream).
    let mut plain = shipped("straight");
    plain.duration_s = 0.1;
    let mut mounted = plain.clone();
    mounted.mounting = Some(tldv::vehicle::MountingConfig::default());
    mounted.vehicle_bus = Some(tldv::sim::VehicleBus {
        rate_hz: 200.0,
        yaw_rate_noise_dps: 1.0,
        speed_noise_kph: 2.0,
    });
    let (a, ta) = run(&plain);
    let (b, tb) = run(&mounted);
    assert_eq!(a.len(), 100);
    assert!(a == b, "records differ");
    assert_eq!(ta, tb);
}

#[test]
fn mounted_head_sees_the_rotated_lever_arm_velocity() {
    let s = scenario(&format!("{BASE}{MOUNTING}{MOTION}"));
    let (_, truths) = run(&s);
    let geometry = s.build_geometry().unwrap();
    let m = Mounting::new(
        Vector3::new(1.6, -0.5, 0.4),
        1.3f64.to_radians(),
        0.8f64.to_radians(),
        0.4f64.to_radians(),
    );
    let t = &truths[10];
    // Truth keeps the ORIGIN's velocity and adds the yaw rate.
    assert_eq!(t.v_mps, [20.0, -0.1, 0.0]);
    assert_eq!(t.yaw_rate_dps, 12.0);
    // The head's point: v + ω × r = (20 + 0.5 ω, −0.1 + 1.6 ω, 0), seen through Rᵀ.
    let w = 12f64.to_radians();
    let v_head_point = Vector3::new(20.0 + 0.5 * w, -0.1 + 1.6 * w, 0.0);
    let expect = geometry.forward(&m.to_head(&v_head_point), &Attitude::LEVEL);
    for (f, e) in t.doppler().iter().zip(&expect) {
        // Same formula evaluated in a different order: 1e-6 Hz of ~1e7 Hz.
        assert!((f - e).abs() < 1e-6, "{f} vs {e}");
    }
    // Solving the true Doppler and running the vehicle stage gives the origin back
    // (a point at the origin): 1e-9 m/s, rounding of the inversion.
    let sol = Solver::new(&geometry).unwrap().solve(t.doppler()).unwrap();
    let pts = build_points(&[ReferencePointConfig {
        name: "origin".into(),
        position_m: [0.0; 3],
    }])
    .unwrap();
    let mut stage = VehicleStage::new(
        m,
        pts,
        SlipGate {
            on_mps: 1.0,
            off_mps: 0.5,
        },
    );
    let out = stage.process(
        &AxisVelocity {
            v: [0, 1, 2].map(|i| Some(sol.velocity[i])),
            vz_assumed: false,
        },
        YawRateStatus::Valid(w),
    );
    let p = out.points()[0];
    assert!((p.vx.unwrap() - 20.0).abs() < 1e-9, "{p:?}");
    assert!((p.vy.unwrap() + 0.1).abs() < 1e-9, "{p:?}");
}

#[test]
fn band_check_uses_the_head_velocity() {
    // 36 m/s at the origin fits the ±20 MHz band (beams at ≈ ±18.9 MHz); with the head
    // 3 m ahead at 60°/s it moves at 36 + … and its beams leave the band.
    let fast = BASE;
    let motion = "[[motion]]\nt_s = 0.0\nvx_mps = 36.0\nvy_mps = 0.0\n";
    scenario(&format!("{fast}{motion}"));
    let yawing =
        format!("{fast}[mounting]\nposition_m = [3.0, 0.0, 0.0]\n{motion}yaw_rate_dps = 60.0\n");
    let e = Scenario::from_toml_str(&yawing, "inline")
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside the measurable band"), "{e}");
}

#[test]
fn bad_vehicle_keys_are_errors_naming_the_key() {
    for (extra, key) in [
        ("[mounting]\npitch_deg = 95.0\n", "mounting.pitch_deg"),
        ("[vehicle_bus]\nrate_hz = 0.0\n", "vehicle_bus.rate_hz"),
        (
            "[vehicle_bus]\nyaw_rate_noise_dps = -1.0\n",
            "vehicle_bus.yaw_rate_noise_dps",
        ),
    ] {
        let e = tldv::report::chain(
            &Scenario::from_toml_str(&format!("{BASE}{extra}{MOTION}"), "s.toml").unwrap_err(),
        );
        assert!(e.contains(key) && e.contains("s.toml"), "{e}");
    }
    let e = Scenario::from_toml_str(
        &format!("{BASE}{}", MOTION.replace("12.0", "1e4")),
        "s.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("motion[0]") && e.contains("yaw_rate_dps"), "{e}");
    let e = Scenario::from_toml_str(
        &format!("{BASE}[vehicle_bus]\nrate = 1\n{MOTION}"),
        "s.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("rate"), "{e}");
}

#[test]
fn vehicle_bus_samples_the_yaw_rate_with_the_configured_noise() {
    let s = scenario(&format!(
        "{}[vehicle_bus]\nrate_hz = 100.0\nyaw_rate_noise_dps = 0.2\nspeed_noise_kph = 0.5\n{MOTION}",
        BASE.replace("duration_s = 0.05", "duration_s = 20.0")
    ));
    let mut bus = VehicleBusSim::new(&s).unwrap();
    let mut n = 0;
    let (mut sum, mut sum2) = (0.0, 0.0);
    let (mut ssum, mut ssum2) = (0.0, 0.0);
    // The speed is the origin's |v| = |(20, −0.1, 0)| m/s, in km/h.
    let true_kph = 20f64.hypot(0.1) * 3.6;
    while let Some(x) = bus.next_sample() {
        assert!(
            (x.t_s - n as f64 / 100.0).abs() < 1e-12,
            "on the 100 Hz grid"
        );
        let frame = bus.frame(&x).unwrap();
        let YawRateReading::Value(v) = bus.codec().decode(&frame).unwrap().unwrap() else {
            panic!("NA frame");
        };
        // DBC resolution 0.01 deg/s: within half a step (+ rounding).
        assert!((v - x.yaw_rate_dps).abs() <= 0.005 + 1e-9);
        let SignalReading::Value(kph) = bus.speed_codec().decode(&frame).unwrap().unwrap() else {
            panic!("NA speed");
        };
        // The same frame carries the speed, 0.01 km/h resolution: half a step (+ rounding).
        assert!((kph - x.speed_kph).abs() <= 0.005 + 1e-9);
        let es = x.speed_kph - true_kph;
        ssum += es;
        ssum2 += es * es;
        let e = x.yaw_rate_dps - 12.0;
        sum += e;
        sum2 += e * e;
        n += 1;
    }
    assert_eq!(n, 2000, "20 s at 100 Hz");
    let mean = sum / n as f64;
    let sd = (sum2 / n as f64 - mean * mean).sqrt();
    // 2000 draws: the sample σ is within ±5 % (≈ 3.2 standard errors of 1.6 %) and the
    // mean within 4 σ/√n = 0.018.
    assert!((sd / 0.2 - 1.0).abs() < 0.05, "σ {sd}");
    assert!(mean.abs() < 0.018, "mean {mean}");
    // The speed noise, same bounds: σ within ±5 % of 0.5 km/h, mean within 4·0.5/√2000.
    let smean = ssum / n as f64;
    let ssd = (ssum2 / n as f64 - smean * smean).sqrt();
    assert!((ssd / 0.5 - 1.0).abs() < 0.05, "speed σ {ssd}");
    assert!(smean.abs() < 0.045, "speed mean {smean}");
}

#[test]
fn truth_csv_carries_the_yaw_rate_and_reads_old_files() {
    let s = scenario(&format!("{BASE}{MOTION}"));
    let (_, truths) = run(&s);
    let mut csv = Vec::new();
    truth::write_header(&mut csv, 3).unwrap();
    for t in &truths {
        truth::write_row(&mut csv, t).unwrap();
    }
    let text = String::from_utf8(csv.clone()).unwrap();
    assert!(text
        .lines()
        .next()
        .unwrap()
        .ends_with(",signal3,yaw_rate_dps"));
    let back = truth::read_all(Cursor::new(&csv)).unwrap();
    assert_eq!(back.len(), truths.len());
    assert_eq!(back[3].yaw_rate_dps, 12.0);
    // An old file (no yaw_rate_dps column) still reads, with a yaw rate of 0.
    let old: String = text
        .lines()
        .map(|l| format!("{}\n", &l[..l.rfind(',').unwrap()]))
        .collect();
    let back = truth::read_all(Cursor::new(old)).unwrap();
    assert_eq!(back[3].yaw_rate_dps, 0.0);
    assert_eq!(back[3].v_mps, truths[3].v_mps);
    // A header that is neither form is an error naming line 1.
    let bad = text.replacen("yaw_rate_dps", "yaw", 1);
    let e = truth::read_all(Cursor::new(bad)).unwrap_err().to_string();
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn simulate_writes_the_vehicle_log_on_the_head_clock() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("v.log");
    let out = Command::new(crate::common::TLDV)
        .args(["simulate", "--scenario"])
        .arg(format!(
            "{}/config/scenarios/slalom.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .args(["--count", "500", "--vehicle-log"])
        .arg(&log)
        .output()
        .unwrap();
    assert_ok(&out, "tldv simulate --vehicle-log");
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.starts_with("(0000000000.000000) can1 130#"),
        "{}",
        &text[..40]
    );
    let recs: Vec<_> = CandumpReader::new(BufReader::new(Cursor::new(text)))
        .collect::<Result<_, _>>()
        .unwrap();
    // 500 blocks at 1 kHz = 0.5 s of head time at 100 Hz: 50 frames, 10 ms apart.
    assert_eq!(recs.len(), 50);
    assert_eq!(recs[7].t.micros, 70_000);
}
