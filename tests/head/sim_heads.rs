//! Several heads on one body (`[[heads]]`): each head's scenario is the single-head scenario
//! written by hand, cuts silence a head, the clock offset moves its timestamps only, the truth
//! carries each head's point velocity `v + ω × r`, the body truth round-trips, and every bad
//! `[[heads]]` value is an error naming the head and the key.

use crate::common::scenario_path;
use std::io::Cursor;
use tldv::head::protocol::decode;
use tldv::sim::{truth, Scenario, Simulator};

/// The body both test scenarios share: 40 ms of I/Q at 1 kHz with a yaw rate and a lateral
/// velocity, speckle and dropouts on (so the seed and the overrides matter).
const BODY: &str = r#"
duration_s = 0.04
block_rate_hz = 1000.0
fs_hz = 10.0e6
n = 64
mode = "iq"
snr_db = [10.0, 10.0, 10.0]
seed = 5
[speckle]
line_broadening = 0.007
amplitude_fading = 0.3
[dropouts]
rate_hz = 20.0
mean_duration_s = 0.003
[[motion]]
t_s = 0.0
vx_mps = 2.0
[[motion]]
t_s = 0.04
vx_mps = 3.0
vy_mps = -0.2
yaw_rate_dps = 20.0
"#;

/// Two heads: `front` with the defaults, `rear` with its own seed and overrides.
const HEADS: &str = r#"
[[heads]]
name = "front"
mounting = { position_m = [1.4, 0.0, 0.45], yaw_deg = 0.5, pitch_deg = 0.3 }

[[heads]]
name = "rear"
mounting = { position_m = [-1.4, 0.2, 0.45], yaw_deg = -0.8, pitch_deg = 0.5, roll_deg = 0.2 }
seed = 77
snr_db = [8.0, 9.0, 10.0]
speckle = { line_broadening = 0.009 }
dropouts = { rate_hz = 5.0 }
"#;

fn two_heads(extra_rear: &str) -> Scenario {
    Scenario::from_toml_str(&format!("{BODY}{HEADS}{extra_rear}"), "two.toml")
        .unwrap_or_else(|e| panic!("{}", tldv::report::chain(&e)))
}

/// Every record (bytes) and truth a scenario's simulator produces.
fn run(s: &Scenario) -> Vec<(Vec<u8>, truth::Truth)> {
    let mut sim = Simulator::new(s).unwrap_or_else(|e| panic!("{}", tldv::report::chain(&e)));
    let mut out = Vec::new();
    let mut buf = Vec::new();
    while let Some(t) = sim.next_record(&mut buf).unwrap() {
        out.push((buf.clone(), t));
    }
    out
}

/// The error of a scenario text, with its causes, as the CLI prints it.
fn err(text: &str) -> String {
    tldv::report::chain(&Scenario::from_toml_str(text, "two.toml").unwrap_err())
}

#[test]
fn for_head_is_the_hand_written_single_head_scenario_byte_for_byte() {
    let s = two_heads("");
    assert_eq!(s.head_names(), ["front", "rear"]);
    // What each head's scenario is, written out by hand: its mounting, its seed (front:
    // 5 + 1000 · 1, rear: its own), and rear's overrides (a table override replaces the
    // whole table, so rear's speckle has the default amplitude_fading = 0).
    let front = BODY.replace("seed = 5", "seed = 1005")
        + "[mounting]\nposition_m = [1.4, 0.0, 0.45]\nyaw_deg = 0.5\npitch_deg = 0.3\n";
    let rear = BODY
        .replace("seed = 5", "seed = 77")
        .replace("snr_db = [10.0, 10.0, 10.0]", "snr_db = [8.0, 9.0, 10.0]")
        .replace(
            "line_broadening = 0.007\namplitude_fading = 0.3",
            "line_broadening = 0.009",
        )
        .replace("rate_hz = 20.0\nmean_duration_s = 0.003", "rate_hz = 5.0")
        + "[mounting]\nposition_m = [-1.4, 0.2, 0.45]\nyaw_deg = -0.8\npitch_deg = 0.5\n\
           roll_deg = 0.2\n";
    let mut runs = Vec::new();
    for (name, text) in [("front", front), ("rear", rear)] {
        let hand = Scenario::from_toml_str(&text, "hand.toml").unwrap();
        let got = run(&s.for_head(name).unwrap());
        let want = run(&hand);
        assert_eq!(got.len(), 40, "{name}");
        assert!(
            got.iter().map(|r| &r.0).eq(want.iter().map(|r| &r.0)),
            "{name}: for_head's records differ from the hand-written scenario's"
        );
        // The truth too, but for the point velocity only a head of [[heads]] carries.
        for ((_, g), (_, w)) in got.iter().zip(&want) {
            assert!(g.point_v_mps.is_some() && w.point_v_mps.is_none());
            let g = truth::Truth {
                point_v_mps: None,
                ..*g
            };
            assert_eq!(&g, w, "{name}");
        }
        runs.push(got);
    }
    // The two heads are not the same head twice (seeds and mountings differ).
    assert!(runs[0].iter().zip(&runs[1]).all(|(a, b)| a.0 != b.0));
}

#[test]
fn a_cut_silences_the_head_and_its_sequence_jumps() {
    let uncut = run(&two_heads("").for_head("rear").unwrap());
    let cut = run(&two_heads("cuts = [{ from_s = 0.010, to_s = 0.020 }]\n")
        .for_head("rear")
        .unwrap());
    // Blocks at t = k ms: k = 10..=19 lie in [0.010, 0.020).
    assert_eq!(cut.len(), 30);
    assert!(cut.iter().all(|(_, t)| !(0.010..0.020).contains(&t.t_s)));
    let seqs: Vec<u64> = cut
        .iter()
        .map(|(b, _)| decode(b).unwrap().header.sequence)
        .collect();
    let want: Vec<u64> = (0..10).chain(20..40).collect();
    assert_eq!(seqs, want, "the sequence runs on across the cut");
    // The head kept measuring through the cut: what follows is the uncut run's, byte for byte.
    let kept: Vec<_> = uncut
        .into_iter()
        .filter(|(_, t)| !(0.010..0.020).contains(&t.t_s))
        .collect();
    assert!(cut == kept);
}

#[test]
fn the_clock_offset_moves_the_timestamps_not_the_truth() {
    let plain = run(&two_heads("").for_head("rear").unwrap());
    let shifted = run(&two_heads("clock_offset_s = 2.5\n")
        .for_head("rear")
        .unwrap());
    assert_eq!(plain.len(), shifted.len());
    for (k, ((pb, pt), (sb, st))) in plain.iter().zip(&shifted).enumerate() {
        assert_eq!(pt, st, "truth unchanged (body time)");
        assert_eq!(st.t_s, k as f64 / 1000.0);
        let (p, s) = (decode(pb).unwrap(), decode(sb).unwrap());
        assert_eq!(
            s.header.timestamp_ns,
            p.header.timestamp_ns + 2_500_000_000,
            "record {k}"
        );
        assert_eq!(s.header.sequence, p.header.sequence);
    }
}

#[test]
fn each_heads_truth_carries_its_point_velocity() {
    let s = two_heads("");
    let front = run(&s.for_head("front").unwrap());
    let rear = run(&s.for_head("rear").unwrap());
    let mut checked = 0;
    let (rx, ry) = ((1.4, 0.0), (-1.4, 0.2)); // the heads' (x, y) positions
    for ((_, f), (_, r)) in front.iter().zip(&rear) {
        assert_eq!(f.t_s, r.t_s);
        // ω × r with ω = (0, 0, ω_z): (−ω_z r_y, ω_z r_x, 0). Same formula the simulator
        // evaluates, written out independently; the tolerance is round-off of m/s values.
        let w = f.yaw_rate_dps.to_radians();
        for (t, (x, y)) in [(f, rx), (r, ry)] {
            let p = t
                .point_v_mps
                .expect("a head with a mounting has a point velocity");
            let want = [t.v_mps[0] - w * y, t.v_mps[1] + w * x, t.v_mps[2]];
            for i in 0..3 {
                assert!((p[i] - want[i]).abs() < 1e-12, "{p:?} vs {want:?}");
            }
        }
        // Two points 2.8 m apart along X give the yaw rate back (the rear's y offset does not
        // enter vy).
        let fp = f.point_v_mps.unwrap();
        let rp = r.point_v_mps.unwrap();
        assert!(((fp[1] - rp[1]) / 2.8 - w).abs() < 1e-12);
        if w != 0.0 {
            checked += 1;
        }
    }
    assert!(checked > 30, "the yaw rate is on in most blocks: {checked}");

    // The CSV carries them (9 decimals: round-trip within 5e-10) and reads back; a file
    // without the columns reads with None.
    let mut csv = Vec::new();
    truth::write_header_with(&mut csv, 3, true).unwrap();
    for (_, t) in &rear {
        truth::write_row(&mut csv, t).unwrap();
    }
    let text = String::from_utf8(csv.clone()).unwrap();
    assert!(text
        .lines()
        .next()
        .unwrap()
        .ends_with(",yaw_rate_dps,vx_point_mps,vy_point_mps,vz_point_mps"));
    let back = truth::read_all(Cursor::new(&csv)).unwrap();
    assert_eq!(back.len(), rear.len());
    for (b, (_, t)) in back.iter().zip(&rear) {
        let (bp, tp) = (b.point_v_mps.unwrap(), t.point_v_mps.unwrap());
        for i in 0..3 {
            assert!((bp[i] - tp[i]).abs() < 5e-10);
        }
        assert!((b.yaw_rate_dps - t.yaw_rate_dps).abs() < 5e-10);
    }
    // Without a mounting: no columns, None (the file of earlier versions).
    let single = Scenario::from_toml_str(BODY, "one.toml").unwrap();
    let one = run(&single);
    assert!(one.iter().all(|(_, t)| t.point_v_mps.is_none()));
    let mut csv = Vec::new();
    truth::write_header_with(&mut csv, 3, false).unwrap();
    truth::write_row(&mut csv, &one[0].1).unwrap();
    assert!(!String::from_utf8_lossy(&csv).contains("point"));
    assert_eq!(
        truth::read_all(Cursor::new(&csv)).unwrap()[0].point_v_mps,
        None
    );
}

#[test]
fn the_body_truth_is_the_origin_per_block() {
    let s = two_heads("");
    let mut csv = Vec::new();
    truth::write_body(&mut csv, &s, s.block_count()).unwrap();
    let rows = truth::read_body(Cursor::new(&csv)).unwrap();
    assert_eq!(rows.len(), 40);
    let p = s.profile().unwrap();
    for (k, r) in rows.iter().enumerate() {
        let t = k as f64 / 1000.0;
        let m = p.at(t);
        // Printed with 9 decimals: within 5e-10.
        assert!((r.t_s - t).abs() < 5e-10);
        assert!((r.v_mps[0] - m.v.x).abs() < 5e-10);
        assert!((r.v_mps[1] - m.v.y).abs() < 5e-10);
        assert!((r.v_mps[2] - m.v.z).abs() < 5e-10);
        assert!((r.yaw_rate_dps - m.yaw_rate_dps).abs() < 5e-10);
    }
    assert!(
        rows[39].yaw_rate_dps > 19.0,
        "the yaw rate ramps to 20 deg/s"
    );
    let e = truth::read_body(Cursor::new("t_s,vx\n1,2\n")).unwrap_err();
    assert!(e.to_string().contains("header"), "{e}");
}

#[test]
fn a_multi_head_scenario_runs_only_head_by_head() {
    let s = two_heads("");
    let e = tldv::report::chain(&Simulator::new(&s).unwrap_err());
    assert!(
        e.contains("heads") && e.contains("front, rear") && e.contains("for_head"),
        "{e}"
    );
    let e = tldv::report::chain(&s.for_head("middle").unwrap_err());
    assert!(e.contains("\"middle\"") && e.contains("front, rear"), "{e}");
    let one = Scenario::from_toml_str(BODY, "one.toml").unwrap();
    assert!(one.head_names().is_empty());
    let e = tldv::report::chain(&one.for_head("front").unwrap_err());
    assert!(e.contains("no [[heads]]"), "{e}");
}

#[test]
fn bad_heads_are_errors_naming_the_head_and_the_key() {
    let with = |rear_extra: &str| err(&format!("{BODY}{HEADS}{rear_extra}"));
    let cases: Vec<(String, &[&str])> = vec![
        (
            format!("{BODY}{HEADS}[[heads]]\nname = \"rear\"\nmounting = {{}}\n"),
            &["heads[2].name", "already the name of heads[1]"],
        ),
        (
            format!("{BODY}[[heads]]\nname = \"front left\"\nmounting = {{}}\n"),
            &["heads[0].name", "\"front left\"", "A-Z"],
        ),
        (
            format!("{BODY}[[heads]]\nname = \"\"\nmounting = {{}}\n"),
            &["heads[0].name"],
        ),
        (
            format!("{BODY}[[heads]]\nname = \"a\"\n"),
            &["missing field `mounting`", "[[heads]]"],
        ),
        (
            format!("{BODY}[mounting]\nposition_m = [1.0, 0.0, 0.0]\n{HEADS}"),
            &["`mounting`", "cannot be given with [[heads]]"],
        ),
        (
            with("cuts = [{ from_s = 0.02, to_s = 0.03 }, { from_s = 0.01, to_s = 0.015 }]\n"),
            &["[[heads]] rear", "cuts[1].from_s", "time order"],
        ),
        (
            with("cuts = [{ from_s = 0.02, to_s = 0.02 }]\n"),
            &["[[heads]] rear", "cuts[0].to_s", "later than from_s"],
        ),
        (
            with("cuts = [{ from_s = 0.02, to_s = 0.5 }]\n"),
            &["[[heads]] rear", "cuts[0].to_s", "beyond duration_s = 0.04"],
        ),
        (
            with("cuts = [{ from_s = -0.01, to_s = 0.01 }]\n"),
            &["[[heads]] rear", "cuts[0].from_s", "≥ 0"],
        ),
        (
            with("clock_offset_s = nan\n"),
            &["[[heads]] rear", "clock_offset_s", "finite"],
        ),
        (
            with("clock_offset_s = -1.0\n"),
            &["[[heads]] rear", "clock_offset_s", "[0,"],
        ),
        (
            with("clock_offset_s = 1e9\n"),
            &["[[heads]] rear", "clock_offset_s"],
        ),
        (
            BODY.to_string()
                + "[[heads]]\nname = \"a\"\nmounting = {}\nsnr_db = [1.0, 2.0]\n",
            &["[[heads]] a", "snr_db", "2 entries"],
        ),
        (
            BODY.to_string()
                + "[[heads]]\nname = \"a\"\nmounting = {}\nspeckle = { line_broadening = 0.9 }\n",
            &["[[heads]] a", "speckle.line_broadening"],
        ),
        (
            BODY.to_string()
                + "[[heads]]\nname = \"a\"\nmounting = { position_m = [1.0, 0.0, 0.0], pitch_deg = 95.0 }\n",
            &["[[heads]] a", "mounting.pitch_deg"],
        ),
        (
            BODY.to_string() + "[[heads]]\nname = \"a\"\nmounting = {}\ncolour = 1\n",
            &["colour"],
        ),
        // 100 m × 20 deg/s = 35 m/s sideways: beyond the ±5 MHz band of this head at
        // fs = 10 MHz; the band is checked at each head's point.
        (
            BODY.to_string()
                + "[[heads]]\nname = \"far\"\nmounting = { position_m = [100.0, 0.0, 0.0] }\n",
            &["[[heads]] far", "outside the measurable band"],
        ),
    ];
    for (text, want) in &cases {
        let e = err(text);
        for w in *want {
            assert!(e.contains(w), "{w:?} missing from: {e}");
        }
    }
    // More heads than MAX_HEADS.
    let many: String = (0..=tldv::sim::MAX_HEADS)
        .map(|i| format!("[[heads]]\nname = \"h{i}\"\nmounting = {{}}\n"))
        .collect();
    let e = err(&format!("{BODY}{many}"));
    assert!(e.contains("`heads`") && e.contains("at most"), "{e}");
}

#[test]
fn the_two_heads_example_is_what_it_says() {
    let s = Scenario::load(&scenario_path("two_heads")).unwrap();
    assert_eq!(s.head_names(), ["front", "rear"]);
    assert_eq!((s.fs_hz, s.n, s.block_rate_hz), (40e6, 1024, 1000.0));
    assert!(s.is_complex());
    assert!((14.0..=16.0).contains(&s.duration_s));
    let front = s.for_head("front").unwrap();
    let rear = s.for_head("rear").unwrap();
    let (fm, rm) = (front.mounting.unwrap(), rear.mounting.unwrap());
    assert_eq!(
        (fm.position_m[0], rm.position_m[0]),
        (1.4, -1.4),
        "2.8 m apart"
    );
    assert!(fm.yaw_deg != rm.yaw_deg && fm.pitch_deg != rm.pitch_deg);
    for h in [&front, &rear] {
        assert!((0.005..=0.01).contains(&h.speckle.line_broadening));
        assert!(h.speckle.amplitude_fading > 0.0 && h.dropouts.rate_hz > 0.0);
    }
    assert_ne!(front.seed, rear.seed);
    // One head is cut for 2 s.
    let cut: f64 = [&front, &rear]
        .iter()
        .flat_map(|h| h.link.cuts.iter())
        .map(|c| c.to_s - c.from_s)
        .sum();
    assert!((cut - 2.0).abs() < 1e-9, "{cut}");
    // A slalom (the yaw rate changes sign), then a steady circle of 10–20 deg/s with vy ≠ 0
    // over its last 5 s.
    let p = s.profile().unwrap();
    let yaw: Vec<f64> = (0..=100)
        .map(|i| p.at(8.0 * i as f64 / 100.0).yaw_rate_dps)
        .collect();
    assert!(yaw.iter().any(|&w| w > 10.0) && yaw.iter().any(|&w| w < -10.0));
    for i in 0..=50 {
        let m = p.at(s.duration_s - 5.0 + 0.1 * i as f64);
        assert!((10.0..=20.0).contains(&m.yaw_rate_dps) && m.v.y != 0.0);
    }
    // The rear point's lateral velocity in the circle differs from the front's by ω · 2.8 m.
    let m = p.at(s.duration_s - 1.0);
    let w = m.yaw_rate_dps.to_radians();
    let (vf, vr) = (m.v.y + w * 1.4, m.v.y - w * 1.4);
    assert!((vf - vr - 2.8 * w).abs() < 1e-12 && vr.abs() > 0.5);
}
