//! End to end in-process: the simulated head's raw I/Q samples → DSP → solve → DBC frames,
//! decoded again and compared with the scenario's ground truth, with tolerances derived from
//! the simulated SNR through the Cramér–Rao bound and the geometry.

use crate::common::signal_value as value;
use embedded_can::Frame;
use tldv::app::config::Config;
use tldv::codec::Database;
use tldv::signals::DEFAULT_DBC;
use tldv::sim::{Scenario, Simulator};
use tldv::testkit::offline::run_to_memory;

const SCENARIO: &str = include_str!("../common/scenarios/iq_samples_pure_tone.toml");

/// The gateway's config for I/Q records on stdin, no summaries, with `extra` (TOML) appended.
fn config(extra: &str) -> Config {
    Config::from_toml(
        &format!(
            "[input]\nsource = \"stdin\"\n[dsp]\ndirection = \"iq\"\n[log]\nsummary_interval_s = 0\n{extra}"
        ),
        "test.toml",
    )
    .expect("config")
}

#[test]
fn decoded_velocity_and_slip_match_ground_truth_within_crlb_tolerances() {
    let scenario = Scenario::from_toml_str(SCENARIO, "test scenario").expect("scenario");
    let mut sim = Simulator::new(&scenario).expect("simulator");
    let mut records = Vec::new();
    let mut truth = Vec::new();
    loop {
        let mut buf = Vec::new();
        match sim.next_record(&mut buf).expect("synthesis") {
            Some(t) => {
                truth.push(t);
                records.push(buf);
            }
            None => break,
        }
    }
    assert_eq!(records.len(), 200);
    let (summary, frames) = run_to_memory(&config(""), &records, 4096).expect("run");
    assert_eq!(summary.measurements, 200);
    assert_eq!(summary.malformed, 0);

    // Tolerance from the SNR: complex CRLB σ_f = (fs/2π)·√(6/(ρ N (N²−1))) per beam, then
    // through eqs. 7–8: σ_vx = λ√2 σ_f / (4 cos α cos θ), the same for vy at θ = 45°.
    let (fs, n, rho) = (40.0e6f64, 1024.0f64, 1.0f64);
    let sigma_f = fs / (2.0 * std::f64::consts::PI) * (6.0 / (rho * n * (n * n - 1.0))).sqrt();
    let (a, t) = (55f64.to_radians(), 45f64.to_radians());
    let sigma_v = 1550e-9 * 2f64.sqrt() * sigma_f / (4.0 * a.cos() * t.cos());
    // Each value: 5σ (a 1-in-1.7-million excursion) plus half the DBC step (0.01 m/s), and
    // 10 % for the estimator being slightly above the bound (≤ 1.10 √CRLB, issue 3).
    let tol_v = 5.0 * 1.1 * sigma_v + 0.005;
    let vx = truth[0].v_mps[0];
    let vy = truth[0].v_mps[1];
    let slip_true = vy.atan2(vx).to_degrees();
    // σ_slip ≈ √(σ_vy² + (vy/vx)² σ_vx²) / speed, in degrees; plus half the 0.01° step.
    let sigma_slip = (sigma_v * (1.0 + (vy / vx).powi(2)).sqrt() / vx.hypot(vy)).to_degrees();
    let tol_slip = 5.0 * 1.1 * sigma_slip + 0.005;

    let db = Database::from_dbc_str(DEFAULT_DBC).expect("dbc");
    let vel_id = db.message_by_name("TLDV_Velocity").expect("msg").id;
    let ang_id = db.message_by_name("TLDV_Angles").expect("msg").id;
    let mut n_vel = 0;
    let mut sq = 0.0;
    for (_, f) in frames.iter().filter(|(_, f)| f.id() == vel_id).skip(1) {
        let got_vx = value(&db, f, "Vx").expect("vx valid");
        let got_vy = value(&db, f, "Vy").expect("vy valid");
        assert!(
            (got_vx - vx).abs() <= tol_v,
            "vx {got_vx} vs {vx} (tol {tol_v})"
        );
        assert!(
            (got_vy - vy).abs() <= tol_v,
            "vy {got_vy} vs {vy} (tol {tol_v})"
        );
        sq += (got_vx - vx).powi(2);
        n_vel += 1;
    }
    // One second of head time at a 10 ms cycle: ≈ 100 frames (±2 for the ends).
    assert!((97..=101).contains(&n_vel), "{n_vel} Velocity frames");
    // RMS over all frames must be near σ, not just inside the 5σ band: ≤ 2σ + quantisation.
    let rms = (sq / n_vel as f64).sqrt();
    assert!(rms <= 2.0 * sigma_v + 0.0029, "vx RMS {rms} vs σ {sigma_v}");
    for (_, f) in frames.iter().filter(|(_, f)| f.id() == ang_id).skip(1) {
        let slip = value(&db, f, "SlipAngle").expect("slip valid above 1 m/s");
        assert!(
            (slip - slip_true).abs() <= tol_slip,
            "slip {slip} vs {slip_true} (tol {tol_slip})"
        );
    }
    // Distance integrates vx over head time: a Distance frame sent Δt after the first
    // measurement holds the integral up to the newest measurement, which is at most one
    // block period (5 ms) older. So vx·(Δt − 5 ms) − ε ≤ d ≤ vx·Δt + ε, with ε = 1 mm (the
    // DBC step) + 5σ_v·Δt for the noise of the integrated vx.
    let dist_id = db.message_by_name("TLDV_Distance").expect("msg").id;
    let t0 = frames[0].0.as_secs_f64();
    let mut checked = 0;
    for (ts, f) in frames.iter().filter(|(_, f)| f.id() == dist_id) {
        let d = value(&db, f, "Distance").expect("distance");
        let dt = ts.as_secs_f64() - t0;
        let eps = 0.001 + 5.0 * sigma_v * dt;
        assert!(
            d >= vx * (dt - 0.005) - eps && d <= vx * dt + eps,
            "distance {d} m at Δt {dt} s"
        );
        checked += 1;
    }
    assert!(checked >= 9, "{checked} Distance frames");
}

/// A speckled run (0.7 % Lorentzian line, fading, dropouts) under acceleration and slip.
const SPECKLED: &str = include_str!("../common/scenarios/iq_samples_speckled.toml");

/// Records and truth of a scenario.
fn simulate(text: &str) -> (Scenario, Vec<Vec<u8>>) {
    let scenario = Scenario::from_toml_str(text, "test scenario").expect("scenario");
    let mut sim = Simulator::new(&scenario).expect("simulator");
    let mut records = Vec::new();
    loop {
        let mut buf = Vec::new();
        match sim.next_record(&mut buf).expect("synthesis") {
            Some(_) => records.push(buf),
            None => return (scenario, records),
        }
    }
}

/// Frames of an offline run of `records` with config `extra` (TOML appended).
fn frames_of(
    records: &[Vec<u8>],
    extra: &str,
) -> Vec<(tldv::bus::Timestamp, tldv::codec::CanFrame)> {
    run_to_memory(&config(extra), records, 1 << 16)
        .expect("run")
        .1
}

#[test]
fn sigma_on_the_bus_matches_the_error_of_the_frames_under_speckle() {
    // 2 s at 1 kHz → 200 TLDV_Velocity frames (and 20 σ pages), each compared with the truth
    // at its own time. The frames' errors are correlated over the filter's ~20 ms memory,
    // so the 200 frames are ≈ 100 independent trials: RMS(err)/RMS(σ) then scatters by
    // ≈ ±7 % (1/√(2·100)); issue 10 asks for [0.6, 1.6] (the figures give 0.85–0.95).
    let (scenario, records) = simulate(SPECKLED);
    let profile = scenario.profile().expect("profile");
    let frames = frames_of(&records, "");
    let db = Database::from_dbc_str(DEFAULT_DBC).expect("dbc");
    let id = |n: &str| db.message_by_name(n).expect("message").id;
    let (vel, qual) = (id("TLDV_Velocity"), id("TLDV_Quality"));
    assert!(
        frames.iter().all(|(_, f)| f.id() != id("TLDV_VelocityRaw")),
        "TLDV_VelocityRaw is disabled by default"
    );
    let t0 = frames[0].0.as_secs_f64();
    let mut sigma = None;
    let (mut n, mut invalid, mut e2, mut s2) = (0usize, 0usize, [0.0; 2], [0.0; 2]);
    let mut speed = 0.0;
    for (ts, f) in &frames {
        if f.id() == qual {
            if let (Some(x), Some(y)) = (value(&db, f, "SigmaVx"), value(&db, f, "SigmaVy")) {
                sigma = Some([x, y]);
            }
        } else if f.id() == vel {
            n += 1;
            let truth = profile.at(ts.as_secs_f64() - t0).v;
            speed += truth.x;
            if value(&db, f, "VxValid") != Some(1.0) || value(&db, f, "VyValid") != Some(1.0) {
                invalid += 1;
                continue;
            }
            let Some(sig) = sigma else { continue };
            for (j, name) in ["Vx", "Vy"].into_iter().enumerate() {
                let e = value(&db, f, name).expect("value") - truth[j];
                e2[j] += e * e;
                s2[j] += sig[j] * sig[j];
            }
        }
    }
    assert!((199..=201).contains(&n), "{n} Velocity frames");
    // ≤ 2 % invalid (issue 10): at most 4 of 200.
    assert!(invalid <= 4, "{invalid} of {n} frames invalid");
    let valid = (n - invalid) as f64;
    let rms_vx = (e2[0] / valid).sqrt();
    // vx RMS ≤ 0.12 % of the mean speed (15 m/s here: 18 mm/s).
    assert!(rms_vx <= 0.0012 * speed / n as f64, "vx RMS {rms_vx} m/s");
    for j in 0..2 {
        let ratio = (e2[j] / s2[j]).sqrt();
        assert!(
            (0.6..=1.6).contains(&ratio),
            "axis {j}: RMS(err)/RMS(σ) = {ratio}"
        );
    }
}

#[test]
fn velocity_raw_when_enabled_carries_each_measurement_unfiltered() {
    // 100 ms of the speckled run with TLDV_VelocityRaw on: one frame per measurement (1 kHz,
    // min_interval 1 ms) against 10 filtered TLDV_Velocity frames; the raw values scatter
    // by the per-measurement σ (tens of mm/s at 0.7 % speckle), the filtered ones less.
    let (_, records) = simulate(&SPECKLED.replace("duration_s = 2.0", "duration_s = 0.1"));
    let frames = frames_of(
        &records,
        "[output.messages.TLDV_VelocityRaw]\nenabled = true\n",
    );
    let db = Database::from_dbc_str(DEFAULT_DBC).expect("dbc");
    let raw_id = db.message_by_name("TLDV_VelocityRaw").expect("message").id;
    let raw: Vec<f64> = frames
        .iter()
        .filter(|(_, f)| f.id() == raw_id)
        .filter_map(|(_, f)| {
            (value(&db, f, "RawVxValid") == Some(1.0))
                .then(|| value(&db, f, "RawVx"))
                .flatten()
        })
        .collect();
    // 100 records, a few without vx (dropouts): at least 90 raw frames with a value.
    assert!(
        raw.len() >= 90 && raw.len() <= 100,
        "{} raw frames",
        raw.len()
    );
    // Accelerating from 12 m/s at 3 m/s²: within 0.1 s every raw vx is 12..12.3 ± 5σ.
    assert!(raw.iter().all(|v| (11.8..12.5).contains(v)), "{raw:?}");
}
