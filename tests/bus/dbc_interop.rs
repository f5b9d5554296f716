//! Any-DBC interop with Python cantools, both directions, on the fixtures under
//! `tests/golden/dbc/` (one per construct and encoding: IEEE float/double, nested and
//! extended multiplexing, a CANdb++-style Windows-1252/CRLF export, J1939 and CAN FD in UTF-8
//! with a BOM):
//!
//! - cantools encodes random frames (every multiplexer branch reachable), `tldv dump --json
//!   --choice-names` must decode each to the same signal set, the same choice names and
//!   numbers within half a scale step;
//! - tldv encodes random frames (library [`MessagePlan::encode_named`] on a decode database),
//!   cantools must decode them to what was encoded, within half a scale step, choices by name.
//!
//! Needs the venv made by `tools/ensure-venv`; if it cannot be made the test FAILS.

use crate::common::{assert_ok, files_in, json_lines, venv_script};
use rand::{Rng, SeedableRng};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use tldv::bus::candump::CandumpSink;
use tldv::bus::{FrameSink, Timestamp};
use tldv::codec::{Database, DbcKind, MessagePlan, SignalPlan, ValueKind};

fn fixtures() -> Vec<PathBuf> {
    let v = files_in("tests/golden/dbc", "dbc");
    assert!(v.len() >= 4, "fixtures missing: {v:?}");
    v
}

fn run_py(args: &[&str]) -> Vec<Value> {
    json_lines(&venv_script("dbc_interop.py", args))
}

fn tldv_dump(dbc: &Path, log: &Path) -> Vec<Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_tldv"))
        .args(["dump", "--json", "--choice-names", "--dbc"])
        .arg(dbc)
        .arg("--log")
        .arg(log)
        .output()
        .unwrap();
    assert_ok(&out, &format!("tldv dump on {}", dbc.display()));
    json_lines(&out)
}

/// Tolerance between a value and its decode: half a scale step (the criterion; two
/// correct decoders of the same raw value differ only by float rounding, far below it). IEEE
/// floats have no step: an encode rounds the raw value to the float's precision, one ulp
/// relative (2^-23 for single, 2^-52 for double, doubled for the scale/offset arithmetic).
fn tolerance(s: &SignalPlan, v: f64) -> f64 {
    let mag = v.abs() + s.offset.abs();
    match s.value_kind {
        ValueKind::Integer => s.factor.abs() * 0.5 + v.abs() * 1e-15,
        ValueKind::Float32 => mag * 2.0 * f64::from(f32::EPSILON),
        ValueKind::Float64 => mag * 2.0 * f64::EPSILON,
    }
}

fn signal<'a>(m: &'a MessagePlan, name: &str) -> &'a SignalPlan {
    m.signals
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("{}: no signal {name}", m.name))
}

/// Same signal set, same choice names, numbers within [`tolerance`].
fn assert_same(m: &MessagePlan, ours: &Value, theirs: &Value, what: &str) -> usize {
    let (o, t) = (ours.as_object().unwrap(), theirs.as_object().unwrap());
    let mut on: Vec<&String> = o.keys().collect();
    let mut tn: Vec<&String> = t.keys().collect();
    on.sort();
    tn.sort();
    assert_eq!(on, tn, "{what} {}: signal sets differ", m.name);
    for (k, tv) in t {
        let ov = &o[k];
        match (ov, tv) {
            (Value::String(a), Value::String(b)) => {
                assert_eq!(a, b, "{what} {}.{k}: choice", m.name)
            }
            (Value::Number(_), Value::Number(_)) => {
                let (a, b) = (ov.as_f64().unwrap(), tv.as_f64().unwrap());
                // Integers of up to 64 bits compare exactly.
                if let (Some(x), Some(y)) = (ov.as_i64(), tv.as_i64()) {
                    assert_eq!(x, y, "{what} {}.{k}", m.name);
                } else if let (Some(x), Some(y)) = (ov.as_u64(), tv.as_u64()) {
                    assert_eq!(x, y, "{what} {}.{k}", m.name);
                } else {
                    let tol = tolerance(signal(m, k), b);
                    assert!(
                        (a - b).abs() <= tol,
                        "{what} {}.{k}: tldv {a} cantools {b} (tolerance {tol})",
                        m.name
                    );
                }
            }
            _ => panic!("{what} {}.{k}: tldv {ov} cantools {tv}", m.name),
        }
    }
    t.len()
}

#[test]
fn cantools_loads_every_fixture_strictly() {
    for f in fixtures() {
        let r = run_py(&["load", f.to_str().unwrap()]);
        assert!(r[0]["messages"].as_u64().unwrap() > 0, "{}", f.display());
    }
}

#[test]
fn cantools_encode_then_tldv_dump() {
    let dir = tempfile::tempdir().unwrap();
    let mut frames = 0;
    for (k, f) in fixtures().iter().enumerate() {
        let db = Database::load_file(f, DbcKind::Decode).unwrap();
        let log = dir.path().join(format!("theirs{k}.log"));
        let rows = run_py(&[
            "encode",
            f.to_str().unwrap(),
            "50",
            &(100 + k).to_string(),
            log.to_str().unwrap(),
        ]);
        let ours = tldv_dump(f, &log);
        assert_eq!(ours.len(), rows.len(), "{}", f.display());
        for (o, t) in ours.iter().zip(&rows) {
            assert_eq!(o["id"], t["id"]);
            assert!(o["error"].is_null(), "{}: {o}", f.display());
            let m = db
                .messages()
                .iter()
                .find(|m| Some(m.name.as_str()) == o["name"].as_str())
                .unwrap_or_else(|| panic!("tldv did not know {o}"));
            assert_same(m, &o["signals"], &t["signals"], "cantools→tldv");
            frames += 1;
        }
    }
    assert!(frames >= 4 * 50 * 4, "only {frames} frames compared");
}

/// A random physical value for a signal: a whole number of steps inside its encodable range
/// (so cantools' strict range check passes), or a finite float.
fn random_phys(rng: &mut impl Rng, s: &SignalPlan) -> f64 {
    let finite = |x: f64, d: f64| if x.is_finite() { x } else { d };
    let (lo, hi) = (finite(s.phys_lo, -1e6), finite(s.phys_hi, 1e6));
    match s.value_kind {
        ValueKind::Float32 => {
            let raw = ((rng.random_range(lo..=hi) - s.offset) / s.factor) as f32;
            (f64::from(raw) * s.factor + s.offset).clamp(lo, hi)
        }
        ValueKind::Float64 => rng.random_range(lo..=hi),
        ValueKind::Integer => {
            let lo = ((s.phys_lo - s.offset) / s.factor).min((s.phys_hi - s.offset) / s.factor);
            let hi = ((s.phys_lo - s.offset) / s.factor).max((s.phys_hi - s.offset) / s.factor);
            // Stay inside f64's exact integers: the 64-bit fields are tested by cantools' side.
            let (lo, hi) = (lo.ceil().max(-9e15), hi.floor().min(9e15));
            let raw = if lo < hi {
                rng.random_range(lo..=hi)
            } else {
                lo
            }
            .round();
            raw * s.factor + s.offset
        }
    }
}

/// Values for one random frame of `m`: walking the multiplexer tree from the top, each
/// present switch takes a random page it has, then every present signal a random value.
fn random_frame(rng: &mut impl Rng, m: &MessagePlan) -> Vec<(String, f64)> {
    let n = m.signals.len();
    let mut key: Vec<Option<u64>> = vec![None; n];
    let mut present = vec![false; n];
    for _ in 0..=n {
        for (i, s) in m.signals.iter().enumerate() {
            if present[i] {
                continue;
            }
            let ok = match &s.selector {
                None => true,
                Some(sel) => {
                    present[sel.switch] && key[sel.switch].is_some_and(|k| sel.contains(k))
                }
            };
            if ok {
                present[i] = true;
                if !s.pages.is_empty() {
                    let (lo, hi) = s.pages[rng.random_range(0..s.pages.len())];
                    key[i] = Some(rng.random_range(lo..=hi.min(lo + 1000)));
                }
            }
        }
    }
    m.signals
        .iter()
        .enumerate()
        .filter(|(i, _)| present[*i])
        .map(|(i, s)| {
            let v = match key[i] {
                Some(k) => k as f64 * s.factor + s.offset,
                None => random_phys(rng, s),
            };
            (s.name.clone(), v)
        })
        .collect()
}

use embedded_can::Frame;

#[test]
fn tldv_encode_then_cantools_decode() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let mut compared = 0;
    for (k, f) in fixtures().iter().enumerate() {
        let db = Database::load_file(f, DbcKind::Decode).unwrap();
        let log = dir.path().join(format!("ours{k}.log"));
        let mut sink = CandumpSink::new(std::fs::File::create(&log).unwrap(), "vcan0", "ours");
        let mut sent = Vec::new();
        for (i, m) in db
            .messages()
            .iter()
            .cycle()
            .take(40 * db.messages().len())
            .enumerate()
        {
            let vals = random_frame(&mut rng, m);
            let named: Vec<(&str, f64)> = vals.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            let frame = m.encode_named(&named).unwrap();
            let t = Timestamp {
                secs: 1_700_000_000,
                micros: i as u32,
            };
            sink.send(&frame, t).unwrap();
            sent.push((m, frame, vals));
        }
        sink.flush().unwrap();
        drop(sink);
        let theirs = run_py(&["decode", f.to_str().unwrap(), log.to_str().unwrap()]);
        assert_eq!(theirs.len(), sent.len());
        for ((m, frame, vals), t) in sent.iter().zip(&theirs) {
            assert!(t["error"].is_null(), "{}: cantools: {t}", m.name);
            let sig = t["signals"]
                .as_object()
                .unwrap_or_else(|| panic!("cantools did not know {}: {t}", m.name));
            let present = m.present_signals(frame.data()).unwrap();
            // Our decoder finds exactly the branch the encoder walked, and so does cantools.
            assert_eq!(present.len(), vals.len(), "{}", m.name);
            assert_eq!(present.len(), sig.len(), "{}: {t}", m.name);
            for s in present {
                let want = vals.iter().find(|(n, _)| *n == s.name).unwrap().1;
                let raw = s.decode_raw(frame.data());
                match (&sig[&s.name], s.choice(raw)) {
                    (Value::String(c), Some(ours)) => assert_eq!(c, ours, "{}.{}", m.name, s.name),
                    (Value::Number(n), None) => {
                        let c = n.as_f64().unwrap();
                        let tol = tolerance(s, want);
                        assert!(
                            (c - want).abs() <= tol,
                            "{}.{}: encoded {want}, cantools {c} (tolerance {tol})",
                            m.name,
                            s.name
                        );
                    }
                    (c, ours) => {
                        panic!("{}.{}: cantools {c}, tldv choice {ours:?}", m.name, s.name)
                    }
                }
                compared += 1;
            }
        }
    }
    assert!(compared > 1000, "only {compared} values compared");
}
