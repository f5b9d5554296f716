//! Scenario files: the examples load, bad ones are errors naming file and key, and the motion
//! profile interpolates as documented.

use crate::common::scenario_path;
use std::path::Path;
use tldv::sim::{Keyframe, MotionProfile, Scenario, SimError};

const EXAMPLES: [&str; 6] = [
    "straight",
    "cornering",
    "bumpy",
    "standstill",
    "edge_crossing",
    "fold_real",
];

fn example(name: &str) -> Scenario {
    let p = scenario_path(name);
    Scenario::load(&p).unwrap_or_else(|e| panic!("{name}: {e}"))
}

const BASE: &str = include_str!("../common/scenarios/iq_1mps.toml");

/// The error with its causes, as the CLI prints it.
fn err(text: &str) -> String {
    tldv::report::chain(&Scenario::from_toml_str(text, "test.toml").unwrap_err())
}

/// The two out-of-band examples really leave the band (and come back): the I/Q one crosses
/// the ±fs/2 edge upward and back down, the real unsigned one folds at fs/2; the others
/// stay inside, so they load without allow_out_of_band.
#[test]
fn out_of_band_examples_cross_the_edge_and_come_back() {
    let g = tldv::physics::geometry::GeometryConfig::default()
        .build()
        .unwrap();
    for (name, out_of_band) in [
        ("edge_crossing", true),
        ("fold_real", true),
        ("straight", false),
        ("cornering", false),
        ("bumpy", false),
        ("standstill", false),
    ] {
        let s = example(name);
        assert_eq!(s.allow_out_of_band, out_of_band, "{name}");
        let p = s.profile().unwrap();
        let band = s.band_hz();
        let inside = |t: f64| {
            let m = p.at(t);
            let f = g.forward(&m.v, &m.attitude());
            f.iter().all(|&fi| {
                let tone = s.tone_hz(fi);
                tone > band.0 && tone < band.1
            })
        };
        let steps = (s.duration_s * 100.0) as usize;
        let states: Vec<bool> = (0..=steps).map(|i| inside(i as f64 * 0.01)).collect();
        let crossings = states.windows(2).filter(|w| w[0] != w[1]).count();
        if out_of_band {
            assert!(
                states[0] && states[steps],
                "{name}: starts and ends in band"
            );
            assert_eq!(crossings, 2, "{name}: out once and back once");
        } else {
            assert_eq!(crossings, 0, "{name}");
        }
    }
}

#[test]
fn examples_load_and_cover_the_required_motions() {
    let s = example("straight");
    let p = s.profile().unwrap();
    assert!(p.at(4.0).v.x > p.at(0.0).v.x + 10.0, "accelerates");
    let c = example("cornering");
    let p = c.profile().unwrap();
    assert!(p.at(1.5).v.y > 1.0, "slip: vy ≠ 0 in the corner");
    let b = example("bumpy");
    let p = b.profile().unwrap();
    let (lo, hi) = (0..200)
        .map(|i| p.at(i as f64 * 0.01))
        .fold((f64::MAX, f64::MIN), |(lo, hi), m| {
            (lo.min(m.pitch_deg), hi.max(m.pitch_deg))
        });
    assert!(lo < -1.0 && hi > 1.0, "pitch varies: {lo}..{hi}");
    assert!(
        (0..200).any(|i| p.at(i as f64 * 0.01).v.z.abs() > 0.2),
        "heave"
    );
    let st = example("standstill");
    let p = st.profile().unwrap();
    assert_eq!(p.at(0.5).v.norm(), 0.0);
    for name in EXAMPLES {
        let s = example(name);
        assert!(s.block_count() > 0, "{name}");
        tldv::sim::Simulator::new(&s).unwrap();
    }
}

#[test]
fn unknown_key_names_file_and_key() {
    let e = err(&format!("{BASE}\nsnr_dbb = 3\n"));
    assert!(e.contains("test.toml") && e.contains("snr_dbb"), "{e}");
    let e = err(&BASE.replace("vx_mps = 1.0", "vx_mps = 1.0\nvw_mps = 2.0"));
    assert!(e.contains("vw_mps"), "{e}");
    let e = err(&format!("{BASE}\n[speckle]\nline_broadning = 0.1\n"));
    assert!(e.contains("line_broadning"), "{e}");
    let e = err(&BASE.replace("mode = \"iq\"", "mode = \"complex\""));
    assert!(e.contains("complex") && e.contains("iq"), "{e}");
}

#[test]
fn invalid_values_name_the_key() {
    let cases: [(&str, &str, &str); 8] = [
        (
            "snr_db = [0.0, 0.0, 0.0]",
            "snr_db = [0.0, 0.0]",
            "`snr_db` has 2 entries",
        ),
        ("fs_hz = 10.0e6", "fs_hz = -1.0", "`fs_hz`"),
        ("n = 1024", "n = 0", "`n`"),
        (
            "block_rate_hz = 1000.0",
            "block_rate_hz = 20000.0",
            "`block_rate_hz`",
        ),
        (
            "mode = \"iq\"",
            "mode = \"iq\"\nshift_hz = 1e6",
            "`shift_hz` applies only",
        ),
        (
            "vx_mps = 1.0",
            "vx_mps = 30.0",
            "outside the measurable band",
        ),
        ("duration_s = 1.0", "duration_s = 0.0001", "`duration_s`"),
        (
            "t_s = 0.0\nvx_mps = 1.0",
            "t_s = 0.5\nvx_mps = 1.0\n[[motion]]\nt_s = 0.5\nvx_mps = 2.0",
            "`motion[1]` t_s = 0.5 must be later",
        ),
    ];
    for (from, to, want) in cases {
        let text = BASE.replace(from, to);
        assert_ne!(text, BASE, "replacement {from:?} applies");
        let e = err(&text);
        assert!(
            e.contains(want) && e.starts_with("scenario test.toml"),
            "{to:?}: {e}"
        );
    }
    // Geometry errors come through with the section named.
    let e = err(&format!("{BASE}\n[geometry]\nalpha_deg = 95.0\n"));
    assert!(e.contains("[geometry]") && e.contains("alpha"), "{e}");
    // Real unsigned cannot measure standstill (the tone would sit at DC).
    let e = err(&BASE
        .replace("mode = \"iq\"", "mode = \"real_unsigned\"")
        .replace("vx_mps = 1.0", "vx_mps = 0.0"));
    assert!(e.contains("measurable band"), "{e}");
    // ... unless explicitly allowed.
    let text = BASE
        .replace(
            "mode = \"iq\"",
            "mode = \"real_unsigned\"\nallow_out_of_band = true",
        )
        .replace("vx_mps = 1.0", "vx_mps = 0.0");
    Scenario::from_toml_str(&text, "t").unwrap();
}

#[test]
fn missing_file_is_a_read_error() {
    let e = Scenario::load(Path::new("/nonexistent/s.toml")).unwrap_err();
    assert!(matches!(e, SimError::Read { .. }));
    assert!(e.to_string().contains("/nonexistent/s.toml"));
}

fn key(t_s: f64, vx: f64, pitch: f64) -> Keyframe {
    Keyframe {
        t_s,
        vx_mps: vx,
        vy_mps: -vx,
        vz_mps: 0.5 * vx,
        pitch_deg: pitch,
        roll_deg: -pitch,
        yaw_rate_dps: 2.0 * pitch,
    }
}

#[test]
fn motion_is_piecewise_linear_and_held_at_the_ends() {
    let p = MotionProfile::new(vec![
        key(1.0, 10.0, 0.0),
        key(2.0, 20.0, 4.0),
        key(4.0, 0.0, 0.0),
    ])
    .unwrap();
    // 1e-12: interpolation is a couple of flops on values of order 10.
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    let m = p.at(1.25);
    assert!(close(m.v.x, 12.5) && close(m.v.y, -12.5) && close(m.v.z, 6.25));
    assert!(close(m.pitch_deg, 1.0) && close(m.roll_deg, -1.0));
    assert!(close(m.yaw_rate_dps, 2.0));
    let m = p.at(3.0);
    assert!(close(m.v.x, 10.0) && close(m.pitch_deg, 2.0));
    assert!(close(p.at(2.0).v.x, 20.0), "exact at a keyframe");
    assert!(close(p.at(0.0).v.x, 10.0), "held before the first");
    assert!(close(p.at(9.0).v.x, 0.0), "held after the last");
    let a = p.at(0.5).attitude();
    assert_eq!(a.pitch_rad, 0.0);

    assert!(MotionProfile::new(vec![]).is_err());
    let (i, why) = MotionProfile::new(vec![key(1.0, 1.0, 0.0), key(0.5, 1.0, 0.0)]).unwrap_err();
    assert_eq!(i, 1);
    assert!(why.contains("later"), "{why}");
    let (i, _) = MotionProfile::new(vec![key(0.0, f64::NAN, 0.0)]).unwrap_err();
    assert_eq!(i, 0);
    assert!(MotionProfile::new(vec![key(0.0, 1.0, 95.0)]).is_err());
}

/// A scenario file past the size limit (1 MiB) is an error naming the file and the limit,
/// not a read of everything (`/dev/zero` never ends).
#[test]
fn an_endless_scenario_file_is_an_error_naming_it() {
    let e = Scenario::load(Path::new("/dev/zero"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/dev/zero") && e.contains("limit"), "{e}");
}
