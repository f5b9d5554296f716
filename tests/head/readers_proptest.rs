//! Every reader of untrusted files, in process, on random bytes and on random edits of
//! valid files (beside the fuzz targets, whose entry points it reuses): recordings, candump
//! logs, DBCs, configurations, scenarios. No input may panic a reader or the gateway code
//! behind it, and each must finish in bounded time (a worker thread with a deadline, so a
//! hang fails the test instead of hanging it).
//!
//! Stable Rust, 128 cases per reader (about a second in all in a debug build): the fuzz
//! targets go deep, this goes wide on every `cargo test`. A failing case is saved by
//! proptest under `tests/proptest-regressions/` and replayed first from then on.

use proptest::prelude::*;
use std::time::Duration;

/// Far more than any one input costs (well under a second in a debug build), so only a
/// hang or a runaway loop trips it on a loaded machine.
const DEADLINE: Duration = Duration::from_secs(30);

/// Runs `f` on a worker thread: a panic in it is returned as an error, a run past
/// [`DEADLINE`] too (the worker is left behind; the test fails).
fn bounded(what: &str, f: impl FnOnce() + Send + 'static) -> Result<(), TestCaseError> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
        let _ = tx.send(r.is_ok());
    });
    match rx.recv_timeout(DEADLINE) {
        Ok(true) => Ok(()),
        Ok(false) => Err(TestCaseError::fail(format!("{what}: panicked"))),
        Err(_) => Err(TestCaseError::fail(format!(
            "{what}: not done within {DEADLINE:?}"
        ))),
    }
}

/// One edit of a file: (kind, position, length, byte).
type Edit = (u8, usize, usize, u8);

/// Applies `edits` to `bytes`: flip a byte, insert a run of one byte, delete, duplicate a
/// range, truncate, or put a long number where a digit was (the edits a fuzzer finds most
/// productive on text formats: lengths, counts and ranges).
fn edited(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for &(kind, pos, len, byte) in edits {
        let n = bytes.len();
        let at = if n == 0 { 0 } else { pos % n };
        let end = (at + len).min(n);
        match kind % 6 {
            0 if n > 0 => bytes[at] ^= byte | 1,
            1 => bytes
                .splice(at..at, std::iter::repeat_n(byte, len))
                .for_each(drop),
            2 => bytes.drain(at..end).for_each(drop),
            3 => {
                let dup: Vec<u8> = bytes[at..end].to_vec();
                bytes.splice(at..at, dup).for_each(drop);
            }
            4 => bytes.truncate(at),
            _ => {
                if let Some(i) = bytes[at..].iter().position(u8::is_ascii_digit) {
                    let big = [
                        "99999999999999999999",
                        "-1",
                        "1e308",
                        "0",
                        "4294967296",
                        "nan",
                    ][usize::from(byte) % 6];
                    bytes.splice(at + i..=at + i, big.bytes()).for_each(drop);
                }
            }
        }
    }
    bytes
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    proptest::collection::vec((any::<u8>(), any::<usize>(), 0usize..64, any::<u8>()), 1..8)
}

fn repo(rel: &str) -> Vec<u8> {
    std::fs::read(crate::common::repo_path(rel)).unwrap()
}

/// A small valid recording: 40 Doppler records of the straight scenario, as a file image.
fn recording_seed() -> Vec<u8> {
    use tldv::head::protocol::recording::{FileInfo, RecordingWriter};
    let text = String::from_utf8(repo("config/scenarios/straight.toml")).unwrap();
    let text = text.replace("output = \"samples\"", "output = \"doppler\"");
    let mut sc = tldv::sim::Scenario::from_toml_str(&text, "seed").unwrap();
    sc.duration_s = 0.04;
    let mut sim = tldv::sim::Simulator::new(&sc).unwrap();
    let mut w = RecordingWriter::new(Vec::new(), &FileInfo::default()).unwrap();
    let mut buf = Vec::new();
    while let Some(t) = sim.next_record(&mut buf).unwrap() {
        w.write((t.t_s * 1e9) as u64, &buf).unwrap();
    }
    w.finish().unwrap()
}

/// A recording: the fuzz target (reader, then the whole gateway on the head clock), with
/// the CRCs fixed (mode 1) so edits reach the checks behind them, and as they are.
fn recording(bytes: Vec<u8>) -> Result<(), TestCaseError> {
    bounded("recording", move || {
        for mode in [0u8, 1] {
            let mut data = vec![mode];
            data.extend_from_slice(&bytes);
            tldv::testkit::fuzzing::recording(&data);
        }
    })
}

/// A candump log: the bounded line reader (every item, with a small line limit too), the
/// decoder behind `plot`/`export` (`DecodedLog`), and the fuzz target (lines through
/// `tldv dump`'s decoder).
fn candump(bytes: Vec<u8>) -> Result<(), TestCaseError> {
    bounded("candump", move || {
        for limit in [64, tldv::limits::MAX_LINE_BYTES] {
            let r = tldv::bus::candump::CandumpReader::with_line_limit(bytes.as_slice(), limit);
            for item in r {
                let _ = item.map_err(|e| tldv::report::chain(&e));
            }
        }
        let db = tldv::codec::Database::from_dbc_str(tldv::signals::DEFAULT_DBC).unwrap();
        let _ = tldv::tools::decoded_log::DecodedLog::read(bytes.as_slice(), db);
        tldv::testkit::fuzzing::candump(&bytes);
    })
}

/// A DBC: the fuzz target (load, compile, encode every signal, E2E, requirements, dump).
fn dbc(bytes: Vec<u8>) -> Result<(), TestCaseError> {
    bounded("dbc", move || tldv::testkit::fuzzing::dbc(&bytes))
}

/// A configuration: the fuzz target (load, validate, round trip), and the file reader.
fn config(bytes: Vec<u8>) -> Result<(), TestCaseError> {
    bounded("config", move || {
        tldv::testkit::fuzzing::config(&bytes);
        if let Ok(text) = std::str::from_utf8(&bytes) {
            if let Ok(c) = tldv::app::config::Config::from_toml(text, "edited.toml") {
                let _ = c.validate();
            }
        }
    })
}

/// A scenario: parse and validate, then the simulator's first records (what `tldv
/// simulate` and a `sim:` input do first).
fn scenario(bytes: Vec<u8>) -> Result<(), TestCaseError> {
    bounded("scenario", move || {
        let text = String::from_utf8_lossy(&bytes);
        let Ok(sc) = tldv::sim::Scenario::from_toml_str(&text, "edited.toml") else {
            return;
        };
        let Ok(mut sim) = tldv::sim::Simulator::new(&sc) else {
            return;
        };
        let mut buf = Vec::new();
        for _ in 0..3 {
            match sim.next_record(&mut buf) {
                Ok(Some(_)) => {}
                _ => break,
            }
        }
    })
}

fn random_bytes() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>(), 0..2048)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn recordings_never_panic_or_hang(e in edits(), junk in random_bytes()) {
        recording(edited(recording_seed(), &e))?;
        recording(junk)?;
    }

    #[test]
    fn candump_logs_never_panic_or_hang(e in edits(), junk in random_bytes()) {
        candump(edited(repo("tests/golden/dump_input.log"), &e))?;
        candump(junk)?;
    }

    #[test]
    fn dbcs_never_panic_or_hang(e in edits(), junk in random_bytes()) {
        dbc(edited(repo("dbc/tldv.dbc"), &e))?;
        dbc(edited(repo("tests/golden/features.dbc"), &e))?;
        dbc(junk)?;
    }

    #[test]
    fn configs_never_panic_or_hang(e in edits(), junk in random_bytes()) {
        config(edited(repo("config/default.toml"), &e))?;
        config(edited(repo("config/vehicle.toml"), &e))?;
        config(junk)?;
    }

    #[test]
    fn scenarios_never_panic_or_hang(e in edits(), junk in random_bytes(), which in 0usize..4) {
        let name = ["straight", "cornering", "bumpy", "fold_real"][which];
        scenario(edited(repo(&format!("config/scenarios/{name}.toml")), &e))?;
        scenario(junk)?;
    }
}
