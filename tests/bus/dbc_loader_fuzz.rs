//! No DBC text makes the loader panic: arbitrary bytes, and the fixtures under
//! `tests/golden/dbc/` and `dbc/tldv.dbc` with random edits (bytes replaced, deleted,
//! duplicated lines, numbers swapped for extreme ones), through both kinds of database and
//! then through a decode of random payloads of every message.

use proptest::prelude::*;
use tldv::codec::{decode_text, Database, DbcKind};

fn corpus() -> Vec<Vec<u8>> {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut v = vec![std::fs::read(root.join("dbc/tldv.dbc")).unwrap()];
    for e in std::fs::read_dir(root.join("tests/golden/dbc")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "dbc") {
            v.push(std::fs::read(p).unwrap());
        }
    }
    v
}

/// Load both kinds and decode every message of what loads; must never panic.
fn exercise(bytes: &[u8], payload: &[u8]) {
    let text = decode_text(bytes);
    for kind in [DbcKind::Send, DbcKind::Decode] {
        if let Ok(db) = Database::from_dbc_str_kind(&text, kind) {
            for m in db.messages() {
                if let Ok(present) = m.present_signals(payload) {
                    for s in present {
                        let raw = s.decode_raw(payload);
                        let _ = s.phys_from_raw(raw);
                        let _ = s.choice(raw);
                        let _ = s.raw_from_phys(1e300);
                    }
                }
                let mut f = m.new_frame();
                for s in &m.signals {
                    let _ = s.encode(f.data_mut(), -1e300);
                }
            }
        }
    }
}

#[derive(Debug, Clone)]
enum Edit {
    Byte(usize, u8),
    Delete(usize, usize),
    DupLine(usize),
    Number(usize, &'static str),
}

fn edit_strategy() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Byte(i, b)),
        (any::<usize>(), 1usize..40).prop_map(|(i, n)| Edit::Delete(i, n)),
        any::<usize>().prop_map(Edit::DupLine),
        (
            any::<usize>(),
            prop::sample::select(vec![
                "0",
                "-1",
                "65",
                "64",
                "4294967295",
                "18446744073709551616",
                "1e308",
                "-1e-320",
                "nan",
                "2147483648",
                "99999999999999999999",
                "1.",
                ".5",
            ])
        )
            .prop_map(|(i, s)| Edit::Number(i, s)),
    ]
}

fn apply(mut text: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        if text.is_empty() {
            break;
        }
        let n = text.len();
        match *e {
            Edit::Byte(i, b) => text[i % n] = b,
            Edit::Delete(i, k) => {
                let a = i % n;
                text.drain(a..(a + k).min(n));
            }
            Edit::DupLine(i) => {
                let a = i % n;
                let start = text[..a]
                    .iter()
                    .rposition(|&c| c == b'\n')
                    .map_or(0, |p| p + 1);
                let end = text[a..]
                    .iter()
                    .position(|&c| c == b'\n')
                    .map_or(n, |p| a + p + 1);
                let line = text[start..end].to_vec();
                text.splice(end..end, line);
            }
            Edit::Number(i, s) => {
                // Replace the digit run at or after position i.
                let a = i % n;
                if let Some(p) = text[a..].iter().position(u8::is_ascii_digit) {
                    let p = a + p;
                    let q = text[p..]
                        .iter()
                        .position(|c| !c.is_ascii_digit())
                        .map_or(n, |x| p + x);
                    text.splice(p..q, s.bytes());
                }
            }
        }
    }
    text
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400),
                                   payload in proptest::collection::vec(any::<u8>(), 0..64)) {
        exercise(&bytes, &payload);
    }

    #[test]
    fn edited_real_dbcs_never_panic(which in any::<usize>(),
                                    edits in proptest::collection::vec(edit_strategy(), 1..6),
                                    payload in proptest::collection::vec(any::<u8>(), 0..=64)) {
        let c = corpus();
        let text = apply(c[which % c.len()].clone(), &edits);
        exercise(&text, &payload);
    }
}

/// The unedited fixtures load as decode databases (the edits above start from valid files).
#[test]
fn fixtures_load() {
    for bytes in corpus() {
        Database::from_dbc_str_kind(&decode_text(&bytes), DbcKind::Decode).unwrap();
    }
}
