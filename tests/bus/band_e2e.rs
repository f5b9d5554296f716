//! Issue 15 end to end: never a valid wrong speed, even beyond the sampled band.
//!
//! Each drive is a scenario written here (not a shipped one) with `allow_out_of_band`, so the
//! simulated tones alias as a real head's would. `tldv simulate` gives the truth CSV, `tldv
//! run --input sim:S --pace fast` the frames (the same records: same seed), decoded with our
//! codec and compared with the truth at each frame's head time:
//!
//! - I/Q at 40 MS/s (band edge 38.2 m/s straight ahead) crossing the edge up at 8 m/s² and
//!   down at 5 m/s²; the same with beam dropouts of 5–20 ms all along, at the edge too;
//! - a start above the band with no coarse speed: no valid frame, and why on the bus;
//! - real unsigned at 10 MS/s folding at fs/2 (9.55 m/s) and back;
//! - real with a 2.5 MHz shift at 10 MS/s, whose beams fold at 0 and at fs/2 (≈ 4.8 m/s);
//! - a Doppler recording with an implausible jump: refused, counted on `TLDV_Quality`.
//!
//! The bounds are the issue's: no valid `TLDV_Velocity` more than 0.3 m/s from the truth,
//! ≥ 95 % of the frames valid through a crossing, and the accuracy of the cycle filter (vx RMS;
//! measured on the host 15–20 mm/s for these drives, bound 40 mm/s: twice that, as the seeds
//! differ and speckle makes the error heavy-tailed).

use crate::common::{doppler_record, repo_path, signal_value, tldv_ok};
use embedded_can::Frame;
use std::path::Path;
use tldv::app::config::Config;
use tldv::bus::candump::CandumpReader;
use tldv::codec::Database;
use tldv::head::protocol::recording::{FileInfo, RecordingWriter};
use tldv::sim::truth;

/// I/Q sampling at 40 MS/s (with [`HEAD`]).
const IQ: &str = r#"
fs_hz = 40.0e6
mode = "iq"
"#;

/// What every drive here shares: N = 1024 ci16 samples at 1 kHz, N·SNR ≈ 30 dB, tones
/// allowed to alias, 0.7 % line broadening with amplitude fading.
const HEAD: &str = r#"
n = 1024
output = "samples"
sample_type = "i16"
snr_db = [0.0, 0.0, 0.0]
allow_out_of_band = true
block_rate_hz = 1000.0
[speckle]
line_broadening = 0.007
amplitude_fading = 0.3
fading_time_s = 0.01
"#;

/// An I/Q drive (`IQ` sampling) with beam dropouts `(rate_hz, mean_duration_s)` (none when
/// `None`) through the vx keyframes `(t_s, vx_mps)`; it lasts until the last keyframe.
fn iq_drive(seed: u64, dropouts: Option<(f64, f64)>, motion: &[(f64, f64)]) -> String {
    let duration = motion.last().map_or(0.0, |m| m.0);
    let mut s = format!("duration_s = {duration}\nseed = {seed}\n{IQ}{HEAD}");
    if let Some((rate, mean)) = dropouts {
        s += &format!("[dropouts]\nrate_hz = {rate}\nmean_duration_s = {mean}\n");
    }
    for (t, vx) in motion {
        s += &format!("[[motion]]\nt_s = {t}\nvx_mps = {vx}\n");
    }
    s
}

/// What one drive gave on the bus.
struct Drive {
    /// `TLDV_Velocity`: (head time s, Vx if valid).
    velocity: Vec<(f64, Option<f64>)>,
    /// `TLDV_Quality` page 5: (head time s, AmbiguityState, LockBasis, LastRefusal,
    /// ImplausibleCount).
    ambiguity: Vec<(f64, u8, u8, u8, f64)>,
    truth: Vec<truth::Truth>,
}

impl Drive {
    /// Simulate `scenario` (for the truth) and run the gateway on it.
    fn run(dir: &Path, scenario: &str) -> Drive {
        let sc = dir.join("scenario.toml");
        std::fs::write(&sc, scenario).unwrap();
        let rec = dir.join("s.tldvrec");
        let sc = sc.to_str().unwrap();
        tldv_ok(&["simulate", "--scenario", sc, "--out", rec.to_str().unwrap()]);
        let truth = truth::read_all(std::io::BufReader::new(
            std::fs::File::open(dir.join("s.tldvrec.truth.csv")).unwrap(),
        ))
        .unwrap();
        let mut d = Drive::decode(dir, &format!("sim:{sc}"));
        d.truth = truth;
        d
    }

    /// Run the gateway on `input` (at `--pace fast`) and decode what it sent.
    fn decode(dir: &Path, input: &str) -> Drive {
        let log = dir.join("out.log");
        let target = format!("log:{}", log.display());
        tldv_ok(&[
            "run", "--input", input, "--pace", "fast", "--output", &target,
        ]);
        let db = Database::from_file(&repo_path("dbc/tldv.dbc")).unwrap();
        let file = std::io::BufReader::new(std::fs::File::open(&log).unwrap());
        let (mut velocity, mut ambiguity) = (Vec::new(), Vec::new());
        let mut t0 = None;
        for rec in CandumpReader::new(file) {
            let rec = rec.unwrap();
            let ts = rec.t.as_secs_f64();
            // Offline the log's clock is the head's, shifted to start at the first record.
            let t = ts - *t0.get_or_insert(ts);
            let val = |s: &str| signal_value(&db, &rec.frame, s);
            match db.message(rec.frame.id()).map(|m| m.name.as_str()) {
                Some("TLDV_Velocity") => {
                    velocity.push((t, val("Vx").filter(|_| val("VxValid") == Some(1.0))));
                }
                Some("TLDV_Quality") if val("QualityPage") == Some(5.0) => {
                    let code = |s: &str| val(s).unwrap() as u8;
                    ambiguity.push((
                        t,
                        code("AmbiguityState"),
                        code("LockBasis"),
                        code("LastRefusal"),
                        val("ImplausibleCount").unwrap(),
                    ));
                }
                _ => {}
            }
        }
        Drive {
            velocity,
            ambiguity,
            truth: Vec::new(),
        }
    }

    /// The true vx at head time `t`, interpolated between records.
    fn truth_vx(&self, t: f64) -> f64 {
        let k = self
            .truth
            .partition_point(|r| r.t_s <= t)
            .clamp(1, self.truth.len() - 1);
        let (a, b) = (&self.truth[k - 1], &self.truth[k]);
        let w = ((t - a.t_s) / (b.t_s - a.t_s)).clamp(0.0, 1.0);
        a.v_mps[0] + w * (b.v_mps[0] - a.v_mps[0])
    }

    /// The issue's bounds: every valid Vx within 0.3 m/s, at least `min_valid` of the frames
    /// valid, vx RMS below 40 mm/s. Returns (valid fraction, RMS, worst) for the report.
    fn check(&self, what: &str, min_valid: f64) -> (f64, f64, f64) {
        let (mut n, mut sq, mut worst) = (0usize, 0.0, 0.0f64);
        for &(t, vx) in &self.velocity {
            let Some(vx) = vx else { continue };
            let e = vx - self.truth_vx(t);
            assert!(
                e.abs() <= 0.3,
                "{what}: Vx {vx} at {t:.3} s, truth {:.3}",
                self.truth_vx(t)
            );
            n += 1;
            sq += e * e;
            worst = worst.max(e.abs());
        }
        // Valid share from the first valid frame on: a real-sampled drive locks only once
        // near standstill (or with a coarse speed), so the frames before count elsewhere.
        let first = self
            .velocity
            .iter()
            .position(|v| v.1.is_some())
            .unwrap_or(0);
        let frac = n as f64 / (self.velocity.len() - first).max(1) as f64;
        let rms = (sq / n.max(1) as f64).sqrt();
        eprintln!(
            "{what}: {n} of {} frames valid, vx RMS {:.1} mm/s, worst {worst:.3} m/s",
            self.velocity.len(),
            rms * 1e3
        );
        assert!(
            frac >= min_valid,
            "{what}: only {:.1} % valid",
            frac * 100.0
        );
        assert!(rms < 0.04, "{what}: vx RMS {rms}");
        (frac, rms, worst)
    }

    /// Page-5 states seen while the truth is more than 0.5 m/s above / below `edge_mps`.
    fn states_where(&self, above: bool, edge_mps: f64) -> Vec<u8> {
        self.ambiguity
            .iter()
            .filter(|a| {
                let d = self.truth_vx(a.0) - edge_mps;
                d.abs() > 0.5 && (d > 0.0) == above
            })
            .map(|a| a.1)
            .collect()
    }
}

/// The I/Q band edge straight ahead for the scenarios' geometry (λ 1550 nm, α 55°, θ 45°) at
/// 40 MS/s, as `tldv design` prints it.
const IQ_EDGE_MPS: f64 = 38.2;

#[test]
fn iq_crossing_the_band_edge_up_and_down_stays_valid_and_right() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = iq_drive(
        151,
        Some((0.5, 0.005)),
        &[(0.0, 34.0), (1.0, 42.0), (1.2, 42.0), (2.8, 34.0)],
    );
    let d = Drive::run(dir.path(), &scenario);
    d.check("I/Q up at 8 m/s², down at 5 m/s²", 0.95);
    // The bus says where the speed is: beyond the band (2) while above it, in band (1)
    // below it, the lock acquired in band at start-up (1), never lost.
    let above = d.states_where(true, IQ_EDGE_MPS);
    let below = d.states_where(false, IQ_EDGE_MPS);
    assert!(
        !above.is_empty() && above.iter().all(|&s| s == 2),
        "{above:?}"
    );
    assert!(
        !below.is_empty() && below.iter().all(|&s| s == 1),
        "{below:?}"
    );
    assert!(d.ambiguity.iter().all(|a| a.2 == 1), "lock basis");
}

#[test]
fn iq_dropouts_of_5_to_20_ms_at_the_band_edge_do_not_lose_the_track() {
    let dir = tempfile::tempdir().unwrap();
    // Dropouts 8 per second per beam, 12 ms mean (exponential: most 5–20 ms), while the
    // speed crosses the edge at 5 m/s²: some fall right at it.
    let scenario = iq_drive(152, Some((8.0, 0.012)), &[(0.0, 34.5), (1.6, 42.5)]);
    let d = Drive::run(dir.path(), &scenario);
    d.check("I/Q with dropouts at the edge", 0.95);
}

#[test]
fn a_start_above_the_band_without_a_coarse_speed_is_never_valid_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    // 47 m/s from the first block: as sampled −25 m/s, with every beam consistent with the
    // others — the fold is invisible in one measurement.
    let scenario = iq_drive(153, None, &[(0.0, 47.0), (0.6, 47.0)]);
    let d = Drive::run(dir.path(), &scenario);
    assert!(d.velocity.len() >= 50, "{} frames", d.velocity.len());
    let valid = d.velocity.iter().filter(|v| v.1.is_some()).count();
    assert_eq!(valid, 0, "a valid speed before the speed is known");
    // Unlocked, no basis, and the newest measurement refused (out of envelope or not locked).
    assert!(!d.ambiguity.is_empty());
    for &(t, state, basis, refusal, _) in &d.ambiguity {
        assert_eq!((state, basis), (0, 0), "at {t}");
        assert!(refusal == 4 || refusal == 5, "at {t}: refusal {refusal}");
    }
}

#[test]
fn real_unsigned_folding_at_half_fs_and_back_is_followed() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(repo_path("config/scenarios/fold_real.toml")).unwrap();
    // The shipped fold (8 → 12 m/s, a lateral excursion, back) with another seed.
    assert!(shipped.contains("seed = 16"), "fold_real.toml changed");
    let d = Drive::run(dir.path(), &shipped.replacen("seed = 16", "seed = 154", 1));
    d.check("real unsigned at the fs/2 fold", 0.95);
    let above = d.states_where(true, 9.55);
    assert!(
        !above.is_empty() && above.iter().all(|&s| s == 2),
        "{above:?}"
    );
}

#[test]
fn real_with_shift_folding_at_zero_and_half_fs_is_followed() {
    let dir = tempfile::tempdir().unwrap();
    // Shift 2.5 MHz at 10 MS/s: the tone 2.5 MHz + f must stay in (0, 5) MHz, so above
    // ≈ 4.8 m/s beams 2/3 fold at fs/2 and beam 1 at 0 (its sign flips): from near standstill
    // (where the lock is acquired) to 3.5 → 6.5 → 3.5 m/s.
    let scenario = format!(
        "duration_s = 2.5\nseed = 155\nfs_hz = 10.0e6\nmode = \"real\"\nshift_hz = 2.5e6\n{HEAD}
[dropouts]
rate_hz = 0.5
mean_duration_s = 0.005
[[motion]]
t_s = 0.0
vx_mps = 0.2
[[motion]]
t_s = 0.5
vx_mps = 3.5
[[motion]]
t_s = 1.5
vx_mps = 6.5
[[motion]]
t_s = 2.5
vx_mps = 3.5
"
    );
    let d = Drive::run(dir.path(), &scenario);
    d.check("real with shift", 0.95);
}

/// Issue 19: in a real mode every in-band reading has an alias just above the band, so a
/// start above it (here 1.15–1.23× the edge, within `start_above_band_factor` = 1.25, no
/// coarse speed) must give no valid frame at all.
#[test]
fn a_start_above_a_real_band_without_a_coarse_speed_is_never_valid() {
    let dir = tempfile::tempdir().unwrap();
    for (what, sampling, v0) in [
        (
            "real unsigned",
            "fs_hz = 10.0e6\nmode = \"real_unsigned\"\n",
            11.0,
        ),
        (
            "real unsigned",
            "fs_hz = 10.0e6\nmode = \"real_unsigned\"\n",
            11.7,
        ),
        (
            "real with shift",
            "fs_hz = 10.0e6\nmode = \"real\"\nshift_hz = 2.5e6\n",
            5.6,
        ),
    ] {
        let scenario = format!(
            "duration_s = 0.8\nseed = 157\n{sampling}{HEAD}[[motion]]\nt_s = 0.0\nvx_mps = {v0}\n\
             [[motion]]\nt_s = 0.8\nvx_mps = {}\n",
            v0 - 0.3
        );
        let d = Drive::run(dir.path(), &scenario);
        assert!(
            d.velocity.len() >= 60,
            "{what}: {} frames",
            d.velocity.len()
        );
        let valid = d.velocity.iter().filter(|v| v.1.is_some()).count();
        eprintln!(
            "{what} starting at {v0} m/s: {valid} of {} valid",
            d.velocity.len()
        );
        assert_eq!(
            valid, 0,
            "{what} at {v0} m/s: valid before the speed is known"
        );
        // Unlocked all along, and why: not locked (ambiguous at start-up).
        for &(t, state, basis, refusal, _) in &d.ambiguity {
            assert_eq!((state, basis), (0, 0), "{what} at {t}");
            assert!(
                refusal == 4 || refusal == 5,
                "{what} at {t}: refusal {refusal}"
            );
        }
    }
}

/// Doppler records of vx at 1 kHz with a 5 m/s jump for 3 records in the middle.
fn jump_recording(path: &Path) {
    let cfg = Config::default();
    let g = cfg.geometry.build().unwrap();
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let info = FileInfo {
        created_ns: 1_700_000_000_000_000_000,
        creator: "band_e2e".into(),
        ..Default::default()
    };
    let mut w = RecordingWriter::new(file, &info).unwrap();
    for k in 0..1000u64 {
        let vx = if (500..503).contains(&k) { 15.0 } else { 10.0 };
        w.write(k * 1_000_000, &doppler_record(&g, vx, k, 1_000_000))
            .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn an_implausible_jump_is_refused_and_counted_on_the_bus() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("jump.tldvrec");
    jump_recording(&rec);
    let d = Drive::decode(dir.path(), &format!("file:{}", rec.display()));
    // 5 m/s in 1 ms is 5000 m/s²: no valid frame may carry it (all 10 m/s: exact to the
    // 0.01 m/s step, as the records are noise-free).
    let valid: Vec<f64> = d.velocity.iter().filter_map(|v| v.1).collect();
    assert!(valid.len() >= 95, "{} valid", valid.len());
    assert!(valid.iter().all(|v| (v - 10.0).abs() <= 0.011), "{valid:?}");
    // The three records are counted as implausible, the lock kept.
    let last = d.ambiguity.last().unwrap();
    assert_eq!(last.4, 3.0, "ImplausibleCount");
    assert!(d.ambiguity.iter().all(|a| a.1 == 1), "lock kept in band");
}
