//! `tldv export` checked by the tools people open its files with: asammdf reads the MDF4 with
//! the values `tldv dump --json` shows for every signal, asammdf's `extract_bus_logging` with
//! our DBC gets the same from the bus-logging MDF4, and the CSV loads with the csv module and
//! pandas (tests/see_export.py does the comparing). The log is the built-in drive
//! (`tldv run --pace fast`).
//!
//! Needs the venv made by `tools/ensure-venv`; if it cannot be made the test FAILS.

/// Signals of `TLDV_Quality` page 7 (head states, `[[heads]]` only) in dbc/tldv.dbc.
const QUALITY_PAGE7_SIGNALS: usize = 9;

use crate::common::{assert_ok, venv_script};
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const TLDV: &str = env!("CARGO_BIN_EXE_tldv");

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tldv(args: &[&str]) -> Output {
    Command::new(TLDV).args(args).output().expect("spawn tldv")
}

fn ok(args: &[&str]) -> Output {
    let out = tldv(args);
    assert_ok(&out, &format!("tldv {args:?}"));
    out
}

/// The built-in drive as a candump log, and `tldv dump --json` of it.
fn drive(dir: &Path) -> (PathBuf, PathBuf) {
    let log = dir.join("drive.log");
    let out = ok(&["run", "--pace", "fast", "--log-level", "warn"]);
    std::fs::write(&log, &out.stdout).unwrap();
    let dump = dir.join("dump.jsonl");
    let out = ok(&["dump", "--log", log.to_str().unwrap(), "--json"]);
    std::fs::write(&dump, &out.stdout).unwrap();
    (log, dump)
}

/// Distinct (message, signal) pairs and non-null values in the dump.
fn dump_counts(dump: &Path) -> (usize, usize) {
    let mut names = BTreeSet::new();
    let mut values = 0;
    for line in std::fs::read_to_string(dump).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        if let Some(sigs) = v["signals"].as_object() {
            for (k, x) in sigs {
                names.insert((v["name"].as_str().unwrap().to_string(), k.clone()));
                values += usize::from(!x.is_null());
            }
        }
    }
    (names.len(), values)
}

/// `tldv export LOG [--dbc DBC]` to each format (MDF4, MDF4 of the bus, CSV) in `dir`, each
/// file checked against the dump by see_export.py (with that DBC, default `dbc/tldv.dbc`):
/// the format, the checker's mode and its report.
fn export_each(
    dir: &Path,
    log: &str,
    dbc: Option<&Path>,
    dump: &Path,
) -> Vec<(&'static str, &'static str, Value)> {
    let default_dbc = root().join("dbc/tldv.dbc");
    let dbc_args = match dbc {
        Some(p) => vec!["--dbc", p.to_str().unwrap()],
        None => vec![],
    };
    [
        ("mf4", "mf4", "drive.mf4"),
        ("mf4-bus", "bus", "bus.mf4"),
        ("csv", "csv", "drive.csv"),
    ]
    .into_iter()
    .map(|(format, mode, name)| {
        let file = dir.join(name);
        let out = file.to_str().unwrap();
        ok(&[
            &["export", log],
            &dbc_args[..],
            &["--format", format, "--out", out],
        ]
        .concat());
        let report = check_with(mode, &file, dump, dbc.unwrap_or(&default_dbc));
        (format, mode, report)
    })
    .collect()
}

fn check_with(mode: &str, file: &Path, dump: &Path, dbc: &Path) -> Value {
    let path = |p: &Path| p.to_str().expect("a UTF-8 path").to_string();
    let args = [mode.to_string(), path(file), path(dump), path(dbc)];
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    // Its exit status tells whether it found mismatches.
    let out = venv_script("see_export.py", &args);
    serde_json::from_slice(&out.stdout).expect("bad JSON from see_export.py")
}

#[test]
fn asammdf_and_pandas_read_what_tldv_dump_shows() {
    let dir = tempfile::tempdir().unwrap();
    let (log, dump) = drive(dir.path());
    let (signals, values) = dump_counts(&dump);
    assert!(
        signals >= 50 && values > 5000,
        "a real drive: {signals} signals, {values} values"
    );
    let log = log.to_str().unwrap();
    for (format, mode, r) in export_each(dir.path(), log, None, &dump) {
        // The checker compares every value it finds and fails on any sample missing on
        // either side; here: it found every signal and at least every non-null value.
        assert!(
            r["values"].as_u64().unwrap() as usize >= values,
            "{format}: {r} checked, the dump has {values} values"
        );
        if mode != "csv" {
            // The decoded MDF4 has a channel for every DBC signal of each message seen: the
            // dump's, and those of pages this drive never sends (TLDV_Quality page 7 is
            // `[[heads]]` only), whose samples are all invalid. The bus form decodes frames.
            let unsent = if mode == "mf4" {
                QUALITY_PAGE7_SIGNALS
            } else {
                0
            };
            assert_eq!(
                r["signals"].as_u64().unwrap() as usize,
                signals + unsent,
                "{format}: {r}"
            );
        }
    }
}

#[test]
fn bad_format_and_foreign_log_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("foreign.log");
    std::fs::write(&log, "(1700000000.000000) vcan0 123#DEADBEEF\n").unwrap();
    let out_file = dir.path().join("x.mf4");
    let args = |f: &'static str| {
        vec![
            "export".to_string(),
            log.to_str().unwrap().to_string(),
            "--format".into(),
            f.into(),
            "--out".into(),
            out_file.to_str().unwrap().to_string(),
        ]
    };
    let run = |a: Vec<String>| Command::new(TLDV).args(a).output().unwrap();
    let o = run(args("mdf"));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected mf4, csv, mf4-bus or sigmf"));
    let o = run(args("mf4"));
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no frame of any message in the DBC"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out_file.exists(), "no file written on error");
    // Raw bus logging needs no DBC: the unknown frame is logged.
    assert!(run(args("mf4-bus")).status.success());
    assert!(std::fs::metadata(&out_file).unwrap().len() > 200);
    let bad = dir.path().join("bad.log");
    std::fs::write(&bad, "not a candump line\n").unwrap();
    let o = tldv(&[
        "export",
        bad.to_str().unwrap(),
        "--format",
        "csv",
        "--out",
        "-",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.log"));
}

/// A log over `tests/golden/features.dbc` (extended IDs, Motorola, CAN FD 64 bytes, odd
/// widths, 64-bit fields): every message, every multiplexer page, 20 frames each, values
/// spread over each signal's range by a fixed pattern.
fn features_log(db: &tldv::codec::Database) -> String {
    let mut text = String::new();
    let mut t = tldv::bus::Timestamp {
        secs: 1_700_000_000,
        micros: 0,
    };
    for k in 0..20u32 {
        for m in db.messages() {
            let pages: Vec<Option<u64>> = if m.mux_values.is_empty() {
                vec![None]
            } else {
                m.mux_values.iter().map(|&v| Some(v)).collect()
            };
            for page in pages {
                let mut f = m.new_frame();
                let data = f.data_mut();
                if let (Some(p), Some(i)) = (page, m.multiplexor) {
                    m.signals[i].encode(data, p as f64).unwrap();
                }
                for (j, s) in m.active_signals(page).enumerate() {
                    if s.mux == tldv::codec::MuxRole::Multiplexor {
                        continue;
                    }
                    let frac = f64::from((k * 7 + j as u32 * 3) % 11) / 10.0;
                    s.encode(data, s.phys_lo + frac * (s.phys_hi - s.phys_lo))
                        .unwrap();
                }
                t.micros += 1000;
                text.push_str(&tldv::bus::candump::format_line(t, "vcan0", &f));
                text.push('\n');
            }
        }
    }
    text
}

#[test]
fn extended_ids_motorola_and_can_fd_survive_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = root().join("tests/golden/features.dbc");
    let db = tldv::codec::Database::from_file(&dbc).unwrap();
    let log = dir.path().join("features.log");
    std::fs::write(&log, features_log(&db)).unwrap();
    let (log, dbc_s) = (log.to_str().unwrap(), dbc.to_str().unwrap());
    let out = ok(&["dump", "--log", log, "--dbc", dbc_s, "--json"]);
    let dump = dir.path().join("features.jsonl");
    std::fs::write(&dump, &out.stdout).unwrap();
    let (signals, values) = dump_counts(&dump);
    assert!(
        signals >= 8 && values >= 100,
        "{signals} signals, {values} values"
    );
    for (format, _, r) in export_each(dir.path(), log, Some(&dbc), &dump) {
        assert!(
            r["values"].as_u64().unwrap() as usize >= values,
            "{format}: {r}"
        );
    }
}
