//! Helpers shared by the bench binaries (each includes this file with
//! `#[path = "common/mod.rs"] mod common;`).

use std::hint::black_box;
use std::time::{Duration, Instant};
use tldv::app::assemble::build_pipeline;
use tldv::app::config::Config;
use tldv::sim::{Scenario, Simulator};

/// `count` records of the built-in `straight` scenario, as `output` ("samples": 3 × 1024
/// ci16 I/Q; "doppler": Doppler records).
pub fn records(output: &str, count: usize) -> Vec<Vec<u8>> {
    let mut text = include_str!("../../config/scenarios/straight.toml")
        .replace("output = \"samples\"", &format!("output = \"{output}\""));
    // The scenario runs 5 s at 1000 records/s: longer when more records are asked for.
    if count > 4_900 {
        let s = format!("duration_s = {:.1} ", count as f64 / 1000.0 + 1.0);
        text = text.replace("duration_s = 5.0 ", &s);
    }
    let scenario = Scenario::from_toml_str(&text, "straight").expect("scenario");
    let mut sim = Simulator::new(&scenario).expect("sim");
    (0..count)
        .map(|_| {
            let mut b = Vec::new();
            sim.next_record(&mut b).expect("synth").expect("record");
            b
        })
        .collect()
}

/// With `TLDV_BENCH_DOCS=FILE` (and not `quick`), put `intro` and `table` between the
/// `<!-- {marker}:begin -->` / `<!-- {marker}:end -->` lines of FILE, or append them under
/// `section` when the markers are missing.
pub fn update_docs(quick: bool, marker: &str, section: &str, intro: &str, table: &str) {
    let (false, Ok(path)) = (quick, std::env::var("TLDV_BENCH_DOCS")) else {
        return;
    };
    let doc = std::fs::read_to_string(&path).unwrap_or_default();
    let (b, e) = (
        format!("<!-- {marker}:begin -->"),
        format!("<!-- {marker}:end -->"),
    );
    let body = format!("{b}\n{intro}\n\n{table}{e}");
    let new = match (doc.find(&b), doc.find(&e)) {
        (Some(i), Some(j)) if j > i => format!("{}{}{}", &doc[..i], body, &doc[j + e.len()..]),
        _ => format!("{doc}\n## {section}\n\n{body}\n"),
    };
    std::fs::write(&path, new).expect("write docs");
    eprintln!("updated {path}");
}

/// The time the record pipeline alone (I/Q DSP and solve, no service) takes for each of `n`
/// records taken in turn from `recs`, sorted.
pub fn pipeline_alone(recs: &[Vec<u8>], n: usize) -> Vec<Duration> {
    let cfg = Config::from_toml("[dsp]\ndirection = \"iq\"\n", "bench").expect("config");
    let mut p = build_pipeline(&cfg, 3).expect("pipeline");
    let mut v: Vec<Duration> = (0..n)
        .map(|i| {
            let t = Instant::now();
            black_box(p.process(black_box(&recs[i % recs.len()])).expect("record"));
            t.elapsed()
        })
        .collect();
    v.sort();
    v
}
