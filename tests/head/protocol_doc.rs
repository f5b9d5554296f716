//! The hex samples in `docs/laser-head-protocol.md` are what the encoder writes.
//!
//! `TLDV_BLESS=1 cargo test --test head protocol_doc` rewrites them from the code.

use num_complex::Complex;
use tldv::head::protocol::{
    decode, encode_doppler, encode_samples, hex_dump, DopplerBeam, Meta, SampleData,
};

const DOC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/laser-head-protocol.md");

/// The record metadata of the document's examples.
fn meta(sequence: u64, timestamp_ns: u64, sample_rate_hz: f64, n: u32) -> Meta {
    Meta {
        sequence,
        timestamp_ns,
        sample_rate_hz,
        n,
    }
}

fn doppler_sample() -> Vec<u8> {
    let meta = meta(42, 100_000_000, 10.0e6, 1024);
    let beam = |f: f64, snr: f32, assumed: bool| DopplerBeam {
        frequency_hz: f,
        snr_db: snr,
        valid: true,
        sign_assumed: assumed,
    };
    let mut out = Vec::new();
    encode_doppler(
        &meta,
        &[
            beam(-5_000_000.25, 17.5, false),
            beam(5_000_000.5, 18.0, false),
            beam(4_999_999.75, 16.25, true),
        ],
        &mut out,
    )
    .unwrap();
    out
}

fn iq_sample() -> Vec<u8> {
    let meta = meta(7, 1_000_000, 40.0e6, 4);
    let c = Complex::new;
    let s = [
        c(1000, 0),
        c(0, 1000),
        c(-1000, 0),
        c(0, -1000),
        c(1, -1),
        c(2, -2),
        c(3, -3),
        c(4, -4),
    ];
    let mut out = Vec::new();
    encode_samples(&meta, 2, SampleData::Ci16(&s), &mut out).unwrap();
    out
}

/// The text inside the ```text fence that follows `<!-- hex:NAME -->`, and its byte range.
fn section(doc: &str, name: &str) -> (usize, usize) {
    let marker = format!("<!-- hex:{name} -->\n```text\n");
    let start = doc.find(&marker).expect("marker in the doc") + marker.len();
    let end = start + doc[start..].find("```").expect("closing fence");
    (start, end)
}

#[test]
fn doc_hex_matches_encoder() {
    let mut doc = std::fs::read_to_string(DOC).unwrap();
    let samples = [("doppler", doppler_sample()), ("iq", iq_sample())];
    let bless = std::env::var_os("TLDV_BLESS").is_some();
    for (name, bytes) in &samples {
        // The samples are valid records in the first place.
        decode(bytes).unwrap();
        let want = hex_dump(bytes);
        let (s, e) = section(&doc, name);
        if bless {
            doc.replace_range(s..e, &want);
        } else {
            assert_eq!(
                &doc[s..e],
                want,
                "hex sample `{name}` in {DOC} is stale; rerun with TLDV_BLESS=1"
            );
        }
    }
    if bless {
        std::fs::write(DOC, doc).unwrap();
    }
}

#[test]
fn sample_sizes_are_as_documented() {
    assert_eq!(doppler_sample().len(), 100);
    assert_eq!(iq_sample().len(), 84);
}

#[test]
fn module_doc_hex_matches_encoder() {
    let src = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/head/protocol/mod.rs"
    ))
    .unwrap();
    for line in hex_dump(&doppler_sample()).lines() {
        assert!(
            src.contains(&format!("//! {line}\n")),
            "src/head/protocol/mod.rs lacks the hex line {line:?}"
        );
    }
}
