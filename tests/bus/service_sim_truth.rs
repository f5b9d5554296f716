//! End to end in-process: the simulated head's raw I/Q samples → DSP → solve → DBC frames,
//! decoded again and compared with the scenario's ground truth, with tolerances derived from
//! the simulated SNR through the Cramér–Rao bound and the geometry.

use crate::common::signal_value as value;
use embedded_can::Frame;
use std::time::Duration;
use tldv::assemble::run_offline;
use tldv::bus::memory::MemorySink;
use tldv::bus::queue::Output;
use tldv::codec::Database;
use tldv::config::Config;
use tldv::signals::DEFAULT_DBC;
use tldv::sim::{Scenario, Simulator};

const SCENARIO: &str = r#"
duration_s = 1.0
block_rate_hz = 200.0
fs_hz = 40.0e6
n = 1024
mode = "iq"
output = "samples"
sample_type = "f32"
snr_db = [0.0, 0.0, 0.0]     # complex ρ = 1 per sample: N·ρ = 30 dB
seed = 7
[speckle]
line_broadening = 0.0        # a pure tone, so the CRLB is the right yardstick
amplitude_fading = 0.0
fading_time_s = 0.01
[dropouts]
rate_hz = 0.0
mean_duration_s = 0.001
[[motion]]
t_s = 0.0
vx_mps = 15.0
vy_mps = 1.2
"#;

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
    let config = Config::from_toml(
        "[input]\nsource = \"stdin\"\n[dsp]\ndirection = \"iq\"\n[log]\nsummary_interval_s = 0\n",
        "test.toml",
    )
    .expect("config");
    let sink = MemorySink::new();
    let output = Output::new(
        Box::new(sink.clone()),
        None,
        4096,
        Duration::from_millis(200),
    );
    let summary =
        run_offline(&config, records.iter().map(|r| Ok(r.as_slice())), output).expect("run");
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
    let frames = sink.frames();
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
