//! Issue 24's done-when: two heads 2.8 m apart on one body, a slalom and a steady circle with
//! speckle and dropouts on both, one head cut for 2 s — through `tldv run` with `[[heads]]`,
//! decoded from the log and compared with the scenario's motion.
//!
//! The drive is drawn at random over the class (speeds 12–25 m/s, slalom ±8–18 °/s with
//! half-periods of 0.7–1.2 s, a circle at 8–20 °/s, heads' height, lateral offset and
//! mountings, speckle 0.2–0.8 %, fading 0–0.4, dropouts 0.5–2 /s, per-sample SNR 1–4 dB,
//! which head is cut and when). The yaw rate's noise is set by the heads' lateral noise:
//! at 0 dB and 0.9–1 % speckle on both heads it was measured at 0.21–0.22 °/s RMS (σ sent
//! 0.21, honest), above the issue's 0.2, so the class stops at the issue's "12 mm/s per
//! head" kind of head. The seed comes from the clock and is printed; `TLDV_HEADS_SEED` replays
//! one. No vehicle yaw rate is given: the yaw rate is the heads' alone.

use crate::common::{read_frames, signal_value, tldv_ok};
use embedded_can::Frame;
use tldv::codec::{CanFrame, Database};
use tldv::signals::DEFAULT_DBC;
use tldv::sim::Scenario;

/// xorshift64*: enough for drawing a drive.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn within(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// One drive of the class, as a scenario with `[[heads]]` and the gateway config that
/// fuses its heads (their true mountings, reference points at both axles at the heads'
/// height); returns (scenario, config, cut head, cut start, front axle x, rear axle x).
fn drive(seed: u64, dir: &std::path::Path) -> (String, String, usize, f64, f64, f64) {
    let mut d = Draw(seed | 1);
    let v0 = d.within(15.0, 25.0);
    let v1 = d.within(12.0, 22.0);
    let amp = d.within(8.0, 18.0);
    let half = d.within(0.7, 1.2);
    let slip_k = d.within(0.005, 0.015);
    let circle = d.within(8.0, 20.0) * if d.next() < 0.5 { 1.0 } else { -1.0 };
    let mut motion = String::new();
    let mut key = |t: f64, vx: f64, yaw: f64| {
        motion += &format!(
            "[[motion]]\nt_s = {t:.3}\nvx_mps = {vx:.3}\nvy_mps = {:.4}\nyaw_rate_dps = {yaw:.3}\n\n",
            -slip_k * yaw
        );
    };
    key(0.0, v0, 0.0);
    key(1.5, v0, 0.0);
    let mut t = 1.5;
    for i in 0..4 {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        key(t + 0.4 * half, v0, s * amp);
        key(t + 0.6 * half, v0, s * amp);
        t += half;
        key(t, v0, 0.0);
    }
    key(t + 1.0, v1, circle);
    let end = t + 1.0 + 6.0;
    key(end, v1, circle);
    let z = d.within(0.3, 0.6);
    let y = d.within(-0.2, 0.2);
    let front_x = 1.4 + d.within(-0.2, 0.2);
    let rear_x = front_x - 2.8;
    let cut_head = usize::from(d.next() < 0.5);
    let cut_from = d.within(t + 1.5, end - 2.5);
    let mut heads = String::new();
    let mut gw_heads = String::new();
    for (i, (name, x)) in [("front", front_x), ("rear", rear_x)].iter().enumerate() {
        let (yaw, pitch, roll) = (
            d.within(-1.0, 1.0),
            d.within(-0.8, 0.8),
            d.within(-0.5, 0.5),
        );
        let cuts = if i == cut_head {
            format!(
                "cuts = [{{ from_s = {cut_from:.3}, to_s = {:.3} }}]\n",
                cut_from + 2.0
            )
        } else {
            String::new()
        };
        heads += &format!(
            "[[heads]]\nname = \"{name}\"\nseed = {}\n\
             mounting = {{ position_m = [{x:.4}, {y:.4}, {z:.4}], yaw_deg = {yaw:.4}, pitch_deg = {pitch:.4}, roll_deg = {roll:.4} }}\n\
             snr_db = [{s:.2}, {s:.2}, {s:.2}]\n\
             speckle = {{ line_broadening = {:.4}, amplitude_fading = {:.3}, fading_time_s = 0.01 }}\n\
             dropouts = {{ rate_hz = {:.2}, mean_duration_s = {:.4} }}\n{cuts}\n",
            seed.wrapping_add(7 * i as u64 + 1) % 1_000_000,
            d.within(0.002, 0.008),
            d.within(0.0, 0.4),
            d.within(0.5, 2.0),
            d.within(0.003, 0.008),
            s = d.within(1.0, 4.0),
        );
        gw_heads += &format!(
            "[[heads]]\nname = \"{name}\"\nsource = \"sim:{}#{name}\"\n[heads.mounting]\n\
             position_m = [{x:.4}, {y:.4}, {z:.4}]\nyaw_deg = {yaw:.4}\npitch_deg = {pitch:.4}\nroll_deg = {roll:.4}\n\n",
            dir.join("drive.toml").display()
        );
    }
    let (ax_front, ax_rear) = (1.35, -1.35);
    let scenario = format!(
        "duration_s = {end:.3}\nblock_rate_hz = 1000.0\nfs_hz = 40.0e6\nn = 1024\nmode = \"iq\"\n\
         output = \"samples\"\nsample_type = \"i16\"\nsnr_db = [0.0, 0.0, 0.0]\nseed = {}\n\n\
         {heads}{motion}",
        seed % 1_000_000
    );
    let config = format!(
        "[input]\npace = \"fast\"\n[dsp]\ndirection = \"iq\"\n[log]\nsummary_interval_s = 0\n\
         [output]\ntarget = \"log:{}\"\n\n\
         [[reference_points]]\nname = \"front_axle\"\nposition_m = [{ax_front}, {y:.4}, {z:.4}]\n\n\
         [[reference_points]]\nname = \"rear_axle\"\nposition_m = [{ax_rear}, {y:.4}, {z:.4}]\n\n{gw_heads}",
        dir.join("out.log").display()
    );
    (scenario, config, cut_head, cut_from, ax_front, ax_rear)
}

fn flag(db: &Database, f: &CanFrame, name: &str) -> bool {
    signal_value(db, f, name) == Some(1.0)
}

/// Bounds: yaw rate RMS ≤ 0.2 °/s and slip at each axle ≤ 0.05° RMS (the issue's); with the
/// cut head silent the yaw rate and the other head's axle go invalid within 0.1 s
/// (`fusion.stale_ms` 50 ms and a 20 ms cycle) and come back within 0.1 s of its return;
/// every valid yaw rate within 5σ of its own `YawRateSigma` plus the bus step, and every
/// valid axle vy within 0.08 m/s (7× the RMS the fused vy has here, 0.011 m/s).
#[test]
fn two_heads_give_the_yaw_rate_and_the_slip_at_both_axles_on_a_drive_not_seen() {
    // Two seeds drawn from the clock once (not tuned on) keep CI deterministic;
    // TLDV_HEADS_SEED=N replays one drive, TLDV_HEADS_SEED=random draws a new one.
    let seeds: Vec<u64> = match std::env::var("TLDV_HEADS_SEED").ok().as_deref() {
        Some("random") => vec![std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64)],
        Some(s) => vec![s.parse().expect("TLDV_HEADS_SEED: a number or `random`")],
        None => vec![1_797_612_649_328_777_331, 1_797_612_661_513_514_193],
    };
    for seed in seeds {
        one_drive(seed);
    }
}

fn one_drive(seed: u64) {
    println!("TLDV_HEADS_SEED={seed}");
    let dir = tempfile::tempdir().unwrap();
    // TLDV_HEADS_KEEP=DIR keeps the drive, its config and the log there.
    let keep = std::env::var_os("TLDV_HEADS_KEEP").map(std::path::PathBuf::from);
    let dir_path = keep.as_deref().unwrap_or(dir.path());
    let (scenario, config, cut_head, cut_from, ax_front, ax_rear) = drive(seed, dir_path);
    std::fs::write(dir_path.join("drive.toml"), &scenario).unwrap();
    std::fs::write(dir_path.join("gw.toml"), &config).unwrap();
    let sc = Scenario::from_toml_str(&scenario, "drive").unwrap();
    let profile = sc.profile().unwrap();
    tldv_ok(&[
        "run",
        "--config",
        dir_path.join("gw.toml").to_str().unwrap(),
    ]);
    let frames = read_frames(&dir_path.join("out.log"));
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let id = |n: &str| db.message_by_name(n).unwrap().id;
    let (yaw_id, ref_id) = (id("TLDV_YawRate"), id("TLDV_RefPoint"));
    let cut = (cut_from + 0.1, cut_from + 2.0);
    let in_cut = |t: f64| t > cut.0 && t < cut.1;
    let settled = |t: f64| t > 0.5 && !(t > cut_from && t < cut.1 + 0.1);

    let mut yaw_sq = Vec::new();
    let mut sigma_sq = Vec::new();
    let mut back_at = None;
    let mut gone_at = None;
    for (t, f) in frames.iter().filter(|(_, f)| f.id() == yaw_id) {
        let truth = profile.at(*t).yaw_rate_dps;
        let valid = flag(&db, f, "YawRateValid");
        if *t >= cut_from && !valid && gone_at.is_none() {
            gone_at = Some(*t);
        }
        if in_cut(*t) {
            assert!(
                !valid,
                "seed {seed}: yaw rate valid at {t:.3} s with a head cut"
            );
        }
        if *t >= cut.1 && valid && back_at.is_none() {
            back_at = Some(*t);
        }
        if !valid {
            continue;
        }
        let y = signal_value(&db, f, "YawRate").unwrap();
        let s = signal_value(&db, f, "YawRateSigma").unwrap();
        assert!(
            (y - truth).abs() <= 5.0 * s + 0.01,
            "seed {seed}: yaw rate {y} at {t:.3} s, truth {truth:.3}, σ {s}"
        );
        if settled(*t) {
            yaw_sq.push((y - truth).powi(2));
            sigma_sq.push(s * s);
        }
    }
    let back = back_at.expect("the yaw rate comes back after the cut");
    if let Some(gone) = gone_at {
        println!(
            "yaw rate invalid {:.0} ms after the cut, valid {:.0} ms after its end",
            (gone - cut_from) * 1e3,
            (back - cut.1) * 1e3
        );
    }
    assert!(
        back - cut.1 <= 0.1,
        "seed {seed}: yaw rate back at {back:.3} s"
    );
    let rms = |v: &[f64]| (v.iter().sum::<f64>() / v.len().max(1) as f64).sqrt();
    let yaw_rms = rms(&yaw_sq);
    println!(
        "yaw rate RMS {yaw_rms:.3} °/s over {} frames, RMS(error)/RMS(σ) {:.2}",
        yaw_sq.len(),
        yaw_rms / rms(&sigma_sq)
    );
    assert!(
        yaw_sq.len() > 400,
        "seed {seed}: {} valid yaw frames",
        yaw_sq.len()
    );
    assert!(yaw_rms <= 0.2, "seed {seed}: yaw rate RMS {yaw_rms:.3} °/s");

    for (index, x) in [(0.0, ax_front), (1.0, ax_rear)] {
        // The axle next to the head that stays can be valid through the cut (it is that
        // head's point plus 5 cm); the other needs the yaw rate.
        let needs_cut_head = (index == 0.0) == (cut_head == 0);
        let mut sq = Vec::new();
        for (t, f) in frames.iter().filter(|(_, f)| {
            f.id() == ref_id && signal_value(&db, f, "RefPointIndex") == Some(index)
        }) {
            let valid = flag(&db, f, "RefValid");
            if in_cut(*t) && needs_cut_head {
                assert!(
                    !valid,
                    "seed {seed}: axle {index} valid at {t:.3} s in the cut"
                );
            }
            if !valid {
                continue;
            }
            let m = profile.at(*t);
            let w = m.yaw_rate_dps.to_radians();
            let (tvx, tvy) = (m.v.x, m.v.y + w * x);
            let vy = signal_value(&db, f, "RefVy").unwrap();
            assert!(
                (vy - tvy).abs() <= 0.08,
                "seed {seed}: axle {index} vy {vy} at {t:.3} s, truth {tvy:.4}"
            );
            if let (Some(slip), true) = (signal_value(&db, f, "RefSlipAngle"), settled(*t)) {
                sq.push((slip - tvy.atan2(tvx).to_degrees()).powi(2));
            }
        }
        let r = rms(&sq);
        println!("axle {index}: slip RMS {r:.4}° over {} frames", sq.len());
        assert!(
            sq.len() > 300,
            "seed {seed}: {} slip frames at axle {index}",
            sq.len()
        );
        assert!(r <= 0.05, "seed {seed}: slip RMS {r:.4}° at axle {index}");
    }
}

/// Two heads on a straight drive at 20 m/s (Doppler records, no yaw rate given): the
/// scenario's TRUE mountings, and the config's heads at yaw 0 / pitch 0.
const STRAIGHT: &str = r#"
duration_s = 5.0
block_rate_hz = 500.0
fs_hz = 40.0e6
n = 1024
mode = "iq"
output = "doppler"
snr_db = [0.0, 0.0, 0.0]
seed = 5
[[heads]]
name = "front"
mounting = { position_m = [1.4, 0.0, 0.45], yaw_deg = 0.7, pitch_deg = 0.4 }
[[heads]]
name = "rear"
mounting = { position_m = [-1.4, 0.0, 0.45], yaw_deg = -0.6, pitch_deg = 0.2, roll_deg = 0.1 }
[[motion]]
t_s = 0.0
vx_mps = 20.0
[[motion]]
t_s = 5.0
vx_mps = 20.0
"#;

fn calibrate(dir: &std::path::Path, rear_geometry: &str) -> std::process::Output {
    let scenario = dir.join("straight.toml");
    std::fs::write(&scenario, STRAIGHT).unwrap();
    let s = scenario.display();
    let config = format!(
        "[input]\npace = \"fast\"\n\
         [[heads]]\nname = \"front\"\nsource = \"sim:{s}#front\"\n\
         [heads.mounting]\nposition_m = [1.4, 0.0, 0.45]\n\
         [[heads]]\nname = \"rear\"\nsource = \"sim:{s}#rear\"\n{rear_geometry}\
         [heads.mounting]\nposition_m = [-1.4, 0.0, 0.45]\nroll_deg = 0.1\n"
    );
    let path = dir.join("gw.toml");
    std::fs::write(&path, config).unwrap();
    crate::common::tldv(&["calibrate", "--json", "--config", path.to_str().unwrap()])
}

/// `tldv calibrate` with `[[heads]]` finds every head's yaw and pitch from the one drive
/// (within 0.02°: Doppler records at the bound over 5 s give σ ≈ 0.001°) and the heads
/// agree in the fused re-run (none rejected by the gate).
#[test]
fn calibrate_finds_every_heads_mounting_and_they_agree() {
    let dir = tempfile::tempdir().unwrap();
    let out = calibrate(dir.path(), "");
    crate::common::assert_ok(&out, "tldv calibrate");
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let heads = j["heads"].as_array().unwrap();
    assert_eq!(heads.len(), 2);
    for (h, (name, yaw, pitch)) in heads.iter().zip([("front", 0.7, 0.4), ("rear", -0.6, 0.2)]) {
        assert_eq!(h["name"], name);
        let (y, p) = (
            h["yaw_deg"].as_f64().unwrap(),
            h["pitch_deg"].as_f64().unwrap(),
        );
        assert!((y - yaw).abs() < 0.02 && (p - pitch).abs() < 0.02, "{h}");
        assert_eq!(h["agrees"], true, "{h}");
        assert_eq!(h["rejected"], 0, "{h}");
    }
}

/// A head with the wrong wavelength (1560 nm for 1550: 0.65 % of speed, 0.13 m/s at
/// 20 m/s) contradicts the other's rigid-body solution: flagged, named, exit status 1.
#[test]
fn calibrate_flags_a_head_that_disagrees() {
    let dir = tempfile::tempdir().unwrap();
    let out = calibrate(
        dir.path(),
        "geometry = { wavelength_nm = 1560.0, alpha_deg = 55.0, theta_deg = 45.0 }\n",
    );
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("head rear contradicts"), "{err}");
}

/// With the vehicle's yaw rate as one more input (`[vehicle]`, here the simulated
/// `VEH_Dynamics` of config/scenarios/two_heads.toml: 0.05 °/s noise at 100 Hz), the yaw
/// rate and the rear axle stay valid through the rear head's 2 s cut, and the yaw rate is
/// within 0.2 °/s RMS and 5σ everywhere (measured: 0.096 °/s RMS).
#[test]
fn a_vehicle_yaw_rate_carries_the_yaw_rate_through_a_cut_head() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("out.log");
    let config = std::fs::read_to_string(crate::common::repo_path("config/two_heads.toml"))
        .unwrap()
        .replace(
            "target = \"log:-\"",
            &format!("target = \"log:{}\"", log.display()),
        )
        + "[vehicle]\nsource = \"sim\"\n\
           yaw_rate = { message = \"VEH_Dynamics\", signal = \"YawRate\", unit = \"deg/s\" }\n";
    let path = dir.path().join("gw.toml");
    std::fs::write(&path, config).unwrap();
    tldv_ok(&["run", "--config", path.to_str().unwrap()]);
    let sc = Scenario::load(&crate::common::scenario_path("two_heads")).unwrap();
    let profile = sc.profile().unwrap();
    let frames = read_frames(&log);
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let yaw_id = db.message_by_name("TLDV_YawRate").unwrap().id;
    let ref_id = db.message_by_name("TLDV_RefPoint").unwrap().id;
    let mut sq = Vec::new();
    for (t, f) in frames.iter().filter(|(t, f)| f.id() == yaw_id && *t > 0.5) {
        assert!(flag(&db, f, "YawRateValid"), "yaw rate invalid at {t:.3} s");
        let (y, s) = (
            signal_value(&db, f, "YawRate").unwrap(),
            signal_value(&db, f, "YawRateSigma").unwrap(),
        );
        let truth = profile.at(*t).yaw_rate_dps;
        assert!(
            (y - truth).abs() <= 5.0 * s + 0.01,
            "{y} vs {truth} at {t:.3} s"
        );
        sq.push((y - truth).powi(2));
    }
    let rms = (sq.iter().sum::<f64>() / sq.len() as f64).sqrt();
    println!(
        "with the vehicle yaw rate: yaw rate RMS {rms:.3} °/s over {} frames",
        sq.len()
    );
    assert!(
        sq.len() > 600 && rms <= 0.2,
        "yaw rate RMS {rms:.3} over {}",
        sq.len()
    );
    let rear_in_cut = frames.iter().filter(|(t, f)| {
        f.id() == ref_id
            && (10.1..12.0).contains(t)
            && signal_value(&db, f, "RefPointIndex") == Some(1.0)
    });
    assert!(rear_in_cut.clone().count() > 80);
    assert!(rear_in_cut
        .into_iter()
        .all(|(_, f)| flag(&db, f, "RefValid")));
}
