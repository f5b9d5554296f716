//! Core physics end to end: property tests of forward ∘ inverse, the paper's invariances,
//! and the `design` / `solve` / `error-model` subcommands as a user runs them.

use crate::common::{assert_ok, tldv, PAPER_ERROR_MODEL};
use nalgebra::Vector3;
use proptest::prelude::*;
use tldv::physics::geometry::{Attitude, BeamConfig, Geometry, GeometryConfig};
use tldv::physics::solve::{
    relative_error_eq19, simulated_relative_error, ComponentStatus, Solver,
};

fn paper() -> Geometry {
    GeometryConfig::default().build().expect("paper geometry")
}

/// Random geometries: Janus with α, θ in sane ranges, or 3–6 random downward beams.
fn geometry_strategy() -> impl Strategy<Value = Geometry> {
    let janus = (10.0f64..80.0, 10.0f64..80.0, 400.0f64..2000.0).prop_map(|(a, t, l)| {
        GeometryConfig {
            wavelength_nm: l,
            alpha_deg: a,
            theta_deg: t,
            beams: None,
        }
        .build()
    });
    let free = proptest::collection::vec((15.0f64..80.0, -180.0f64..180.0), 3..=6).prop_map(|b| {
        GeometryConfig {
            beams: Some(
                b.into_iter()
                    .map(|(a, t)| BeamConfig {
                        alpha_deg: Some(a),
                        theta_deg: Some(t),
                        unit: None,
                    })
                    .collect(),
            ),
            ..GeometryConfig::default()
        }
        .build()
    });
    prop_oneof![janus, free].prop_filter_map("ill-conditioned", |g| {
        g.ok().filter(|g| g.condition_number() < 100.0)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// forward ∘ inverse is the identity for any geometry, velocity and attitude: solving the
    /// Doppler shifts of the tilted head with the tilted beams gives back v.
    #[test]
    fn forward_then_inverse_is_identity(
        g in geometry_strategy(),
        vx in -70.0f64..70.0, vy in -20.0f64..20.0, vz in -3.0f64..3.0,
        pitch in -20.0f64..20.0, roll in -20.0f64..20.0,
    ) {
        let v = Vector3::new(vx, vy, vz);
        let att = Attitude::from_degrees(pitch, roll);
        let f = g.forward(&v, &att);
        // Rotate the beams into the tilted frame and solve with those.
        let r = att.rotation();
        let units: Vec<[f64; 3]> = g.beams().iter().map(|a| { let b = r * a; [b.x, b.y, b.z] }).collect();
        let tilted = Geometry::from_unit_vectors(g.wavelength_m(), &units).expect("rotated beams");
        let sol = Solver::new(&tilted).expect("solver").solve(&f).expect("solve");
        // κ < 100: round-off ≲ κ·ε·|v| ≈ 2e-14·|v|; 1e-11·|v| is generous (100 000 cases
        // passed at 1e-12). With nalgebra's SVD pseudo-inverse the error reached 6e-9·|v|
        // (the solver now inverts full-rank subsets by QR).
        let tol = 1e-11 * v.norm().max(1.0);
        prop_assert!((sol.velocity - v).norm() < tol, "{:?} vs {:?}", sol.velocity, v);
        prop_assert_eq!(sol.status, [ComponentStatus::Exact; 3]);
    }

    /// eq. 19 (and the full simulation) does not depend on roll φ nor on vy.
    #[test]
    fn error_is_independent_of_roll_and_vy(
        vx in 1.0f64..60.0, vz in -1.0f64..1.0, beta in -15.0f64..15.0,
        roll in -20.0f64..20.0, vy in -10.0f64..10.0,
    ) {
        let g = paper();
        let base = simulated_relative_error(&g, Vector3::new(vx, 0.0, vz), &Attitude::from_degrees(beta, 0.0)).expect("janus");
        let other = simulated_relative_error(&g, Vector3::new(vx, vy, vz), &Attitude::from_degrees(beta, roll)).expect("janus");
        let eq19 = relative_error_eq19(vx, vz, beta.to_radians());
        // Both are exact for the Janus pair; 1e-10 absolute covers round-off at vx ≥ 1 m/s.
        prop_assert!((base - other).abs() < 1e-10);
        prop_assert!((base - eq19).abs() < 1e-10);
    }
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = tldv(args);
    assert_ok(&out, &format!("tldv {args:?}"));
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("key {key} missing in {v}"))
}

#[test]
fn design_json_has_the_paper_numbers() {
    let v = json(&["design", "--json"]);
    // Tolerances: the paper's printed rounding (see src/app/design.rs tests).
    assert!((num(&v, "gamma_x_deg") - 66.07).abs() < 0.005);
    assert!((num(&v, "gamma_y_deg") - 66.07).abs() < 0.005);
    assert!((num(&v, "gamma_max_deg") - 67.76).abs() < 0.005);
    assert!((num(&v, "alpha_max_deg") - 57.645).abs() < 0.001);
    assert_eq!(num(&v, "frequency_resolution_hz"), 9765.625);
    assert!((num(&v, "sensitivity_hz_per_mps") - 1.046_658e6).abs() < 1.0);
    // 5 MHz / ((2/λ) cos α cos θ) = 9.554 m/s (±0.001 print rounding).
    assert!((num(&v, "max_speed_mps") - 9.554).abs() < 0.001);
}

/// Issue 15: the band of I/Q at 40 MS/s (38.2 m/s) and the range with tracking: λ·fs/4 =
/// 15.5 m/s along a beam between accepted blocks, 1.03 s of gap at 15 m/s², so 20 ms
/// dropouts are bridged and the range is the top speed; a 2 s dropout is not.
#[test]
fn design_json_has_the_unambiguous_and_the_tracking_range() {
    let base = [
        "design",
        "--json",
        "--sampling-kind",
        "iq",
        "--fs-hz",
        "40e6",
        "--velocity-resolution-mps",
        "0.05",
        "--max-speed-mps",
        "70",
    ];
    let v = json(&base);
    // 20 MHz / ((2/λ) cos α cos θ) = 38.217 m/s (±0.001 print rounding).
    assert!((num(&v, "max_speed_mps") - 38.217).abs() < 0.001);
    let t = &v["tracking"];
    // λ fs / 4 = 15.5 m/s exactly up to round-off; / 15 m/s² = 1033.33 ms.
    assert!((num(t, "max_step_along_beam_mps") - 15.5).abs() < 1e-9);
    assert!((num(t, "max_gap_ms") - 1033.333).abs() < 0.001);
    assert_eq!(t["dropout_bridged"], serde_json::Value::Bool(true));
    assert_eq!(num(t, "tracked_speed_mps"), 70.0);
    let mut long = base.to_vec();
    long.extend(["--max-dropout-ms", "2000"]);
    let v = json(&long);
    assert_eq!(
        v["tracking"]["dropout_bridged"],
        serde_json::Value::Bool(false)
    );
    assert!((num(&v["tracking"], "tracked_speed_mps") - 38.217).abs() < 0.001);
}

#[test]
fn solve_json_inverts_the_forward_model() {
    let g = paper();
    let v = Vector3::new(15.0, 1.0, -0.1);
    let f = g.forward(&v, &Attitude::LEVEL);
    let arg = format!("{},{},{}", f[0], f[1], f[2]);
    let out = json(&["solve", "--doppler-hz", &arg, "--json"]);
    // Decimal printing of the shifts keeps 17 significant digits: 1e-9 m/s.
    assert!((num(&out, "vx_mps") - 15.0).abs() < 1e-9);
    assert!((num(&out, "vy_mps") - 1.0).abs() < 1e-9);
    assert!((num(&out, "vz_mps") + 0.1).abs() < 1e-9);
    assert!((num(&out, "speed_mps") - 15.0f64.hypot(1.0)).abs() < 1e-9);
    assert!((num(&out, "slip_angle_deg") - 1.0f64.atan2(15.0).to_degrees()).abs() < 1e-8);
    assert!((num(&out, "pitch_angle_deg") - (-0.1f64 / 15.0).atan().to_degrees()).abs() < 1e-8);
}

#[test]
fn error_model_json_matches_the_paper() {
    let out = json(&[&PAPER_ERROR_MODEL[..], &["--roll-deg", "7", "--json"]].concat());
    // Paper: 0.2351 % (4 significant digits → ±5e-8 as a fraction).
    assert!((num(&out, "relative_error") - 0.002351).abs() < 5e-8);
    assert!((num(&out, "simulated_relative_error") - num(&out, "relative_error")).abs() < 1e-12);
}

#[test]
fn bad_input_gives_clear_errors() {
    for (args, needle) in [
        (
            vec!["solve", "--doppler-hz", "1,2"],
            "expected 3 Doppler shifts",
        ),
        (
            vec!["solve", "--doppler-hz", "1,nan,3"],
            "beam 2 is not a finite number",
        ),
        (vec!["design", "--alpha-deg", "95"], "between 0 and 90"),
        (
            vec!["design", "--velocity-resolution-mps", "1e-7"],
            "increase N",
        ),
        (
            vec![
                "error-model",
                "--vx-mps",
                "0",
                "--vz-mps",
                "0.2",
                "--bump-deg",
                "10",
            ],
            "non-zero",
        ),
    ] {
        let out = tldv(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn design_reads_geometry_from_a_config_file_and_rejects_typos() {
    let dir = tempfile::tempdir().expect("tempdir");
    let good = dir.path().join("good.toml");
    std::fs::write(
        &good,
        "[geometry]\nwavelength_nm = 1550\nalpha_deg = 50\ntheta_deg = 45\n",
    )
    .expect("write");
    let v = json(&["design", "--config", good.to_str().expect("utf8"), "--json"]);
    let want = (50f64.to_radians().cos() * 45f64.to_radians().cos())
        .acos()
        .to_degrees();
    assert!((num(&v, "gamma_x_deg") - want).abs() < 1e-9);
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[geometry]\nalpah_deg = 50\n").expect("write");
    let out = tldv(&["design", "--config", bad.to_str().expect("utf8")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("alpah_deg") && err.contains("bad.toml"),
        "{err}"
    );
}
