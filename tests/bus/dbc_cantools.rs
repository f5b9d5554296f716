//! Interop with Python cantools (an independent DBC implementation), both directions:
//! our encoder → cantools decode, and cantools encode → our decoder, for every message of
//! `dbc/tldv.dbc` and of `tests/golden/features.dbc` (extended ID, Motorola, CAN FD 64 bytes,
//! odd widths, 64-bit fields), with seeded random values. The E2E Profile 11 CRC and counter
//! of our frames are also checked by `autosar-e2e` (a third, C implementation).
//!
//! Needs the venv made by `tools/ensure-venv`; if it cannot be made the test FAILS.

use crate::common::{assert_ok, json_lines, repo_path, venv_python, venv_script};
use embedded_can::Frame;
use rand::{Rng, SeedableRng};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use tldv::bus::candump::{CandumpReader, CandumpSink};
use tldv::bus::{FrameSink, Timestamp};
use tldv::codec::{make_id, CanFrame, Database, MessagePlan, SignalPlan};
use tldv::signals::*;

fn run_py(args: &[&str]) -> Vec<Value> {
    json_lines(&venv_script("dbc_cantools.py", args))
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Our decode of every signal present in the frame: name → (plan, physical of raw).
fn our_decode<'a>(m: &'a MessagePlan, data: &[u8]) -> Vec<(&'a SignalPlan, f64)> {
    let mux = m
        .check_payload(data)
        .expect("our decoder rejected a frame cantools made");
    m.active_signals(mux)
        .map(|s| (s, s.phys_from_raw(s.decode_raw(data))))
        .collect()
}

/// Fails unless our decode `ours` of `m`'s signal `plan` and cantools' `theirs` agree
/// ([`same_decode`]).
fn assert_same_decode(m: &MessagePlan, plan: &SignalPlan, ours: f64, theirs: f64) {
    assert!(
        same_decode(ours, theirs, plan),
        "{}.{}: ours {ours}, cantools {theirs}",
        m.name,
        plan.name
    );
}

/// Two decoders of the same raw value differ only by float rounding: allow 1e-6 of a step
/// (and 1e-12 relative, for 64-bit integers beyond f64's 53-bit mantissa).
fn same_decode(a: f64, b: f64, s: &SignalPlan) -> bool {
    (a - b).abs() <= s.factor.abs() * 1e-6 + a.abs().max(b.abs()) * 1e-12
}

fn random_signals(rng: &mut impl Rng) -> GatewaySignals {
    let opt = |rng: &mut dyn rand::RngCore, lo: f64, hi: f64| -> Option<f64> {
        if rng.random_bool(0.2) {
            None
        } else {
            Some(rng.random_range(lo..hi))
        }
    };
    let mut s = GatewaySignals::default();
    s.velocity = VelocitySignals {
        vx: opt(rng, -100.0, 100.0),
        vy: opt(rng, -50.0, 50.0),
        vz: opt(rng, -10.0, 10.0),
        vz_assumed: rng.random(),
    };
    s.angles = AngleSignals {
        slip_deg: opt(rng, -180.0, 180.0),
        pitch_deg: opt(rng, -45.0, 45.0),
        speed_mps: opt(rng, 0.0, 100.0),
    };
    let q = &mut s.quality;
    for b in 0..3 {
        q.beam_snr_db[b] = opt(rng, -10.0, 53.0);
        q.beam_valid[b] = rng.random();
        s.doppler[b] = DopplerSignal {
            hz: opt(rng, -5e7, 5e7),
            snr_db: opt(rng, -10.0, 53.0),
        };
    }
    q.sigma_vx = opt(rng, 0.0, 4.0);
    q.sigma_vy = opt(rng, 0.0, 4.0);
    q.sigma_vz = opt(rng, 0.0, 4.0);
    q.state = [
        SensorState::Init,
        SensorState::Ok,
        SensorState::Degraded,
        SensorState::NoSignal,
        SensorState::Fault,
    ][rng.random_range(0..5)];
    q.input_age_ms = rng.random_range(0.0..6000.0);
    q.frames_dropped = rng.random_range(0..1_000_000);
    q.sequence_gaps = rng.random_range(0..1_000_000);
    q.malformed_inputs = rng.random_range(0..1_000_000);
    q.rejected_senders = rng.random_range(0..1_000_000);
    q.sign_assumed = rng.random();
    for w in &mut q.beam_line_width_hz {
        *w = opt(rng, 0.0, 800e3);
    }
    q.ambiguity = AmbiguitySignals {
        state: rng.random_range(0..=2),
        basis: rng.random_range(0..=3),
        last_refusal: rng.random_range(0..=5),
        implausible: rng.random_range(0..100_000),
        ambiguous: rng.random_range(0..1_000),
        locks_lost: rng.random_range(0..1_000),
    };
    q.head_clock = tldv::signals::HeadClockSignals {
        jumps_ahead: rng.random_range(0..2_000),
        jumps_back: rng.random_range(0..2_000),
        reboots: rng.random_range(0..2_000),
        stalls: rng.random_range(0..2_000),
    };
    s.velocity_raw = VelocitySignals {
        vx: opt(rng, -100.0, 100.0),
        vy: opt(rng, -50.0, 50.0),
        vz: opt(rng, -10.0, 10.0),
        vz_assumed: rng.random(),
    };
    s.distance_m = rng.random_range(-1e7..1e9);
    s.info = InfoSignals {
        sw_version: (rng.random(), rng.random(), rng.random()),
        config_hash: rng.random(),
        alpha_deg: rng.random_range(0.0..90.0),
        theta_deg: rng.random_range(0.0..180.0),
        wavelength_nm: rng.random_range(200.0..2000.0),
    };
    s.ref_points.count = rng.random_range(0..=8);
    for p in &mut s.ref_points.points {
        p.vx = rng
            .random_bool(0.8)
            .then(|| rng.random_range(-100.0..100.0));
        p.vy = rng.random_bool(0.8).then(|| rng.random_range(-50.0..50.0));
        p.slip_deg = rng
            .random_bool(0.8)
            .then(|| rng.random_range(-180.0..180.0));
    }
    s.yaw_rate.dps = rng
        .random_bool(0.8)
        .then(|| rng.random_range(-300.0..300.0));
    s.yaw_rate.state = rng.random_range(0..=5);
    s.yaw_rate.age_ms = rng.random_bool(0.8).then(|| rng.random_range(0.0..6000.0));
    s.time.utc_ms = rng
        .random_bool(0.8)
        .then(|| rng.random_range(1.7e12..4.0e12_f64).round());
    s.time.age_ms = rng.random_bool(0.8).then(|| rng.random_range(0.0..62.0));
    s.time.standstill = rng.random();
    s.time.direction = rng.random_range(0..=2);
    s.path_length_m = rng.random_range(0.0..1e9);
    s.distance_resets = rng.random_range(0..=255);
    s.ack.command = rng.random_range(0..=255);
    s.ack.counter = rng.random_range(0..=15);
    s.ack.result = rng.random_range(0..=3);
    s.ack.calibration = rng.random_range(0..=2);
    s
}

/// [`expected`] of a `TLDV_Quality` frame of multiplexer page `mux`, appended to `e`.
fn expected_quality(q: &QualitySignals, mux: Option<u64>, e: &mut Vec<(&'static str, f64)>) {
    let b = |x: bool| f64::from(u8::from(x));
    e.push(("State", q.state as u8 as f64));
    e.push(("SignAssumed", b(q.sign_assumed)));
    for (k, n) in ["Beam1Valid", "Beam2Valid", "Beam3Valid"]
        .into_iter()
        .enumerate()
    {
        e.push((n, b(q.beam_valid[k])));
    }
    match mux {
        Some(0) => {
            for (k, n) in ["Beam1Snr", "Beam2Snr", "Beam3Snr"].into_iter().enumerate() {
                e.push((n, q.beam_snr_db[k].unwrap_or(f64::NAN)));
            }
            e.push(("InputAge", q.input_age_ms));
        }
        Some(1) => {
            e.push(("SigmaVx", q.sigma_vx.unwrap_or(f64::NAN)));
            e.push(("SigmaVy", q.sigma_vy.unwrap_or(f64::NAN)));
            e.push(("SigmaVz", q.sigma_vz.unwrap_or(f64::NAN)));
        }
        Some(2) => {
            e.push(("FramesDropped", f64::from(q.frames_dropped)));
            e.push(("SequenceGaps", f64::from(q.sequence_gaps)));
        }
        Some(3) => {
            e.push(("MalformedInputs", f64::from(q.malformed_inputs)));
            e.push(("RejectedSenders", f64::from(q.rejected_senders)));
        }
        Some(5) => {
            let a = &q.ambiguity;
            e.push(("AmbiguityState", f64::from(a.state)));
            e.push(("LockBasis", f64::from(a.basis)));
            e.push(("LastRefusal", f64::from(a.last_refusal)));
            // Counters saturate at their field's maximum.
            e.push(("ImplausibleCount", f64::from(a.implausible.min(65_535))));
            e.push(("AmbiguousCount", f64::from(a.ambiguous.min(255))));
            e.push(("LockLosses", f64::from(a.locks_lost.min(255))));
        }
        Some(6) => {
            let c = &q.head_clock;
            // 10-bit counters, saturating at 1023.
            e.push(("ClockJumpsAhead", f64::from(c.jumps_ahead.min(1023))));
            e.push(("ClockJumpsBack", f64::from(c.jumps_back.min(1023))));
            e.push(("HeadReboots", f64::from(c.reboots.min(1023))));
            e.push(("ClockStalls", f64::from(c.stalls.min(1023))));
        }
        _ => {
            for (k, n) in ["Beam1LineWidth", "Beam2LineWidth", "Beam3LineWidth"]
                .into_iter()
                .enumerate()
            {
                e.push((n, q.beam_line_width_hz[k].unwrap_or(f64::NAN)));
            }
        }
    }
}

/// What each signal of a frame should hold, from the inputs: `Some(x)` a value, `None` the
/// NA raw (or 0 with its validity bit cleared, given separately).
fn expected(s: &GatewaySignals, m: &MessagePlan, data: &[u8]) -> Vec<(&'static str, f64)> {
    let b = |x: bool| f64::from(u8::from(x));
    let v = &s.velocity;
    let pair = |name: &'static str, valid: &'static str, x: Option<f64>| {
        [(name, x.unwrap_or(0.0)), (valid, b(x.is_some()))]
    };
    let mux = m.mux_value(data);
    let q = &s.quality;
    let mut e: Vec<(&'static str, f64)> = Vec::new();
    match m.name.as_str() {
        "TLDV_Velocity" => {
            e.extend(pair("Vx", "VxValid", v.vx));
            e.extend(pair("Vy", "VyValid", v.vy));
            e.extend(pair("Vz", "VzValid", v.vz));
            e.push(("VzAssumed", b(v.vz_assumed)));
        }
        "TLDV_Angles" => {
            e.extend(pair("SlipAngle", "SlipValid", s.angles.slip_deg));
            e.extend(pair("PitchAngle", "PitchValid", s.angles.pitch_deg));
            e.extend(pair("Speed", "SpeedValid", s.angles.speed_mps));
        }
        "TLDV_Quality" => expected_quality(q, mux, &mut e),
        "TLDV_VelocityRaw" => {
            let r = &s.velocity_raw;
            e.extend(pair("RawVx", "RawVxValid", r.vx));
            e.extend(pair("RawVy", "RawVyValid", r.vy));
            e.extend(pair("RawVz", "RawVzValid", r.vz));
            e.push(("RawVzAssumed", b(r.vz_assumed)));
        }
        "TLDV_Doppler" => {
            let k = mux.unwrap_or(0) as usize;
            let names = [
                ("Doppler1_Freq", "Doppler1_Valid", "Doppler1_Snr"),
                ("Doppler2_Freq", "Doppler2_Valid", "Doppler2_Snr"),
                ("Doppler3_Freq", "Doppler3_Valid", "Doppler3_Snr"),
            ][k];
            e.extend(pair(names.0, names.1, s.doppler[k].hz));
            e.push((names.2, s.doppler[k].snr_db.unwrap_or(f64::NAN)));
        }
        "TLDV_Distance" => e.push(("Distance", s.distance_m)),
        "TLDV_Info" => {
            let i = &s.info;
            if mux == Some(0) {
                e.push(("SwMajor", f64::from(i.sw_version.0)));
                e.push(("SwMinor", f64::from(i.sw_version.1)));
                e.push(("SwPatch", f64::from(i.sw_version.2)));
                e.push(("ConfigHash", f64::from(i.config_hash)));
            } else {
                e.push(("Alpha", i.alpha_deg));
                e.push(("Theta", i.theta_deg));
                e.push(("Wavelength", i.wavelength_nm));
            }
        }
        "TLDV_RefPoint" => {
            let idx = m.signals[m.signal_index("RefPointIndex").unwrap()].decode_raw(data);
            let p = &s.ref_points.points[idx as usize];
            let valid = p.valid();
            e.push(("RefPointIndex", idx as f64));
            e.push(("RefValid", b(valid)));
            e.push(("RefVx", if valid { p.vx.unwrap() } else { 0.0 }));
            e.push(("RefVy", if valid { p.vy.unwrap() } else { 0.0 }));
            e.push(("RefSlipAngle", p.slip_deg.unwrap_or(f64::NAN)));
        }
        "TLDV_YawRate" => {
            let y = &s.yaw_rate;
            e.extend(pair("YawRate", "YawRateValid", y.dps));
            e.push(("YawRateState", f64::from(y.state)));
            e.push(("YawRateAge", y.age_ms.unwrap_or(f64::NAN)));
        }
        "TLDV_Time" => {
            let t = &s.time;
            e.extend(pair("TimeUtc", "TimeValid", t.utc_ms));
            e.push(("TimeAge", t.age_ms.unwrap_or(f64::NAN)));
            e.push(("Standstill", b(t.standstill)));
            e.push(("Direction", f64::from(t.direction)));
        }
        "TLDV_Path" => {
            e.push(("PathLength", s.path_length_m));
            e.push(("DistanceResets", f64::from(s.distance_resets)));
        }
        "TLDV_CommandAck" => {
            let a = &s.ack;
            e.push(("AckCommand", f64::from(a.command)));
            e.push(("AckCounter", f64::from(a.counter)));
            e.push(("AckResult", f64::from(a.result)));
            e.push(("CalibrationState", f64::from(a.calibration)));
        }
        other => panic!("unexpected message {other}"),
    }
    e
}

#[test]
fn our_encoder_then_cantools_decode() {
    let mut enc = GatewayEncoder::from_default_dbc().unwrap();
    let db = enc.database().clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("ours.log");
    let mut sink = CandumpSink::new(std::fs::File::create(&log).unwrap(), "vcan0", "ours.log");
    let mut sent: Vec<(GatewaySignals, CanFrame)> = Vec::new();
    let mut buf = FrameBuf::new();
    for round in 0..60u64 {
        let s = random_signals(&mut rng);
        for kind in MessageKind::ALL {
            enc.encode(kind, &s, &mut buf).unwrap();
            for f in buf.frames() {
                sink.send(
                    f,
                    Timestamp {
                        secs: 1_700_000_000 + round,
                        micros: 0,
                    },
                )
                .unwrap();
                sent.push((s, *f));
            }
        }
    }
    sink.flush().unwrap();
    drop(sink);
    let log_s = log.to_str().unwrap();
    let dbc_s = repo_path("dbc/tldv.dbc");
    let theirs = run_py(&["decode", dbc_s.to_str().unwrap(), log_s]);
    assert_eq!(theirs.len(), sent.len());
    let mut checked = 0;
    let mut e2e_checked = 0;
    for ((s, f), t) in sent.iter().zip(&theirs) {
        let m = db.message(f.id()).unwrap();
        let sig = &t["signals"];
        assert!(sig.is_object(), "cantools did not know {}: {t}", m.name);
        // E2E: the reference implementation (autosar-e2e) accepts our CRC and counter.
        if m.e2e.is_some() {
            assert_eq!(
                t["e2e_ref"], true,
                "autosar-e2e rejects our {}: {t}",
                m.name
            );
            e2e_checked += 1;
        } else {
            assert!(t["e2e_ref"].is_null(), "{}: {t}", m.name);
        }
        for (plan, ours) in our_decode(m, f.data()) {
            assert!(
                !sig[&plan.name].is_null(),
                "cantools has no {}.{} in {t}",
                m.name,
                plan.name
            );
            assert_same_decode(m, plan, ours, num(&sig[&plan.name]));
        }
        for (name, want) in expected(s, m, f.data()) {
            let plan = &m.signals[m.signal_index(name).unwrap()];
            let c = num(&sig[name]);
            if want.is_nan() {
                // Not available: the NA raw value.
                let na = plan.na_raw.map(|r| plan.phys_from_raw(r)).unwrap();
                assert!(
                    same_decode(c, na, plan),
                    "{}.{name}: NA expected, cantools {c}",
                    m.name
                );
            } else {
                // Inputs are inside the DBC range, so the only error is rounding to the step:
                // at most half a step (plus float slack of 1e-9 of a step).
                let want = want.clamp(plan.phys_lo, plan.phys_hi);
                assert!(
                    (c - want).abs() <= plan.factor.abs() * (0.5 + 1e-9),
                    "{}.{name}: input {want}, cantools decoded {c} (step {})",
                    m.name,
                    plan.factor
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 1000, "only {checked} values compared");
    assert!(e2e_checked > 100, "only {e2e_checked} E2E frames checked");
}

fn cantools_encode_then_ours(dbc: &Path, n: usize, seed: u64) {
    let db = Database::from_file(dbc).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("theirs.log");
    let rows = run_py(&[
        "encode",
        dbc.to_str().unwrap(),
        &n.to_string(),
        &seed.to_string(),
        log.to_str().unwrap(),
    ]);
    let recs: Vec<_> =
        CandumpReader::new(std::io::BufReader::new(std::fs::File::open(&log).unwrap()))
            .collect::<Result<_, _>>()
            .unwrap();
    assert_eq!(recs.len(), rows.len());
    assert_eq!(rows.len(), n * db.messages().len());
    for (rec, row) in recs.iter().zip(&rows) {
        let id = make_id(
            row["id"].as_u64().unwrap() as u32,
            row["extended"].as_bool().unwrap(),
        )
        .unwrap();
        assert_eq!(rec.frame.id(), id);
        let m = db.message(id).unwrap();
        assert_eq!(rec.frame.is_fd(), m.fd, "{}", m.name);
        if m.e2e.is_some() {
            assert_eq!(
                m.crc_ok(rec.frame.data()),
                Some(true),
                "{}: Python-computed P11 CRC disagrees",
                m.name
            );
        }
        let ours = our_decode(m, rec.frame.data());
        let theirs = row["signals"].as_object().unwrap();
        assert_eq!(ours.len(), theirs.len(), "{}: signal sets differ", m.name);
        for (plan, v) in ours {
            assert_same_decode(m, plan, v, num(&theirs[&plan.name]));
            // cantools' input was a whole number of steps: exact up to half a step.
            let input = num(&row["inputs"][&plan.name]);
            assert!(
                (v - input).abs() <= plan.factor.abs() * 0.5 + input.abs() * 1e-12,
                "{}.{}: input {input}, ours {v}",
                m.name,
                plan.name
            );
        }
    }
}

#[test]
fn cantools_encode_then_our_decoder_tldv_dbc() {
    cantools_encode_then_ours(&repo_path("dbc/tldv.dbc"), 40, 7);
}

#[test]
fn cantools_encode_then_our_decoder_feature_dbc() {
    cantools_encode_then_ours(&repo_path("tests/golden/features.dbc"), 60, 8);
}

#[test]
fn cantools_strict_load_of_the_dbc() {
    let out = Command::new(venv_python())
        .args(["-m", "cantools", "dump"])
        .arg(repo_path("dbc/tldv.dbc"))
        .output()
        .unwrap();
    assert_ok(&out, "cantools dump");
    let text = String::from_utf8_lossy(&out.stdout);
    for name in MessageKind::ALL
        .map(MessageKind::message_name)
        .iter()
        .chain([&HEAD_DOPPLER])
    {
        assert!(text.contains(name), "{name} missing from cantools dump");
    }
}
