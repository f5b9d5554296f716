//! End to end in simulation: velocity RMSE from raw samples (simulator → record → DSP →
//! solve) against the Cramér–Rao bound propagated through the geometry,
//! `Cov(v) = (λ/2)² W Σ Wᵀ` with `Σ = diag(CRLB_f)` per beam (issue 3 item 5, last bullet).
//!
//! `cargo bench --bench e2e_velocity` prints a markdown table; with
//! `TLDV_BENCH_DOCS=docs/performance.md` it replaces the part between
//! `<!-- e2e:begin -->` and `<!-- e2e:end -->` of that file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test/bench code: a panic is the failure report

use tldv::app::assemble::build_pipeline;
use tldv::app::config::Config;
use tldv::dsp::crlb_var_hz2;
use tldv::physics::solve::Solver;
use tldv::sim::{Scenario, Simulator};

fn scenario(snr_db: f64, broadening: f64, blocks: usize, mode: &str) -> String {
    let (fs, extra) = match mode {
        "iq" => (40.0e6, String::new()),
        _ => (50.0e6, "shift_hz = 12.5e6\n".to_string()),
    };
    format!(
        "duration_s = {}\nblock_rate_hz = 1000.0\nfs_hz = {fs}\nn = 1024\nmode = \"{mode}\"\n{extra}\
         output = \"samples\"\nsample_type = \"f32\"\nsnr_db = [{snr_db}, {snr_db}, {snr_db}]\nseed = 11\n\
         [speckle]\nline_broadening = {broadening}\namplitude_fading = 0.0\nfading_time_s = 0.01\n\
         [dropouts]\nrate_hz = 0.0\nmean_duration_s = 0.001\n\
         [[motion]]\nt_s = 0.0\nvx_mps = 15.0\nvy_mps = 1.0\nvz_mps = 0.1\n",
        blocks as f64 / 1000.0
    )
}

struct Row {
    label: String,
    ratio: [f64; 3],
    rmse: [f64; 3],
    bound: [f64; 3],
    invalid: usize,
}

fn run(mode: &str, snr_db: f64, broadening: f64, blocks: usize) -> Row {
    let text = scenario(snr_db, broadening, blocks, mode);
    let sc = Scenario::from_toml_str(&text, "bench").expect("scenario");
    let mut sim = Simulator::new(&sc).expect("sim");
    let dir = if mode == "iq" {
        "\"iq\""
    } else {
        "{ real-shift = { shift_hz = 12.5e6 } }"
    };
    let cfg = Config::from_toml(
        &format!(
            "[input]\nsource = \"stdin\"\n[dsp]\nfs_hz = {}\ndirection = {dir}\n",
            sc.fs_hz
        ),
        "bench",
    )
    .expect("config");
    let mut pipeline = build_pipeline(&cfg, 3).expect("pipeline");
    let geometry = cfg.geometry.build().expect("geometry");
    let solver = Solver::new(&geometry).expect("solver");
    // CRLB per beam (complex ρ = A²/σ², real η = A²/(2σ²); see tldv::dsp::crlb_var_hz2).
    let snr = 10f64.powf(snr_db / 10.0);
    let crlb_f = crlb_var_hz2(sc.fs_hz, 1024, snr, mode != "iq").sqrt();
    let bound_sol = solver
        .solve_masked(&[0.0; 3], &[true; 3], Some(&[crlb_f; 3]))
        .expect("bound");
    let bound = [0, 1, 2].map(|j| bound_sol.sigma(j).expect("sigma"));
    let mut sq = [0.0f64; 3];
    let mut count = 0usize;
    let mut invalid = 0usize;
    let mut buf = Vec::new();
    while let Some(truth) = sim.next_record(&mut buf).expect("synth") {
        let m = pipeline.process(&buf).expect("record");
        if !m.valid[..3].iter().all(|v| *v) {
            invalid += 1;
            continue;
        }
        let s = solver.solve(&m.doppler_hz[..3]).expect("solve");
        for (j, acc) in sq.iter_mut().enumerate() {
            *acc += (s.velocity[j] - truth.v_mps[j]).powi(2);
        }
        count += 1;
    }
    let rmse = sq.map(|s| (s / count.max(1) as f64).sqrt());
    Row {
        label: format!(
            "{mode}, N·SNR {:.0} dB, line width {:.1} %",
            snr_db + 30.1,
            broadening * 100.0
        ),
        ratio: [0, 1, 2].map(|j| rmse[j] / bound[j]),
        rmse,
        bound,
        invalid,
    }
}

fn main() {
    let quick = !std::env::args().any(|a| a == "--bench");
    let blocks = if quick { 100 } else { 2000 };
    let mut rows = Vec::new();
    for (mode, snr, b) in [
        ("iq", -10.0, 0.0),
        ("iq", 0.0, 0.0),
        ("iq", 10.0, 0.0),
        ("real", 0.0, 0.0),
        ("real", 10.0, 0.0),
        ("iq", 10.0, 0.007),
    ] {
        rows.push(run(mode, snr, b, blocks));
    }
    let mut table = String::from(
        "| case | RMSE vx / vy / vz (mm/s) | CRLB σ vx / vy / vz (mm/s) | RMSE / CRLB vx / vy / vz | invalid blocks |\n|---|---|---|---|---|\n",
    );
    for r in &rows {
        table.push_str(&format!(
            "| {} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} / {:.3} | {:.2} / {:.2} / {:.2} | {} of {blocks} |\n",
            r.label,
            r.rmse[0] * 1e3,
            r.rmse[1] * 1e3,
            r.rmse[2] * 1e3,
            r.bound[0] * 1e3,
            r.bound[1] * 1e3,
            r.bound[2] * 1e3,
            r.ratio[0],
            r.ratio[1],
            r.ratio[2],
            r.invalid
        ));
    }
    println!("{table}");
    if let (false, Ok(path)) = (quick, std::env::var("TLDV_BENCH_DOCS")) {
        let doc = std::fs::read_to_string(&path).unwrap_or_default();
        let (b, e) = ("<!-- e2e:begin -->", "<!-- e2e:end -->");
        let body = format!(
            "{b}\nSimulator (vx 15, vy 1, vz 0.1 m/s, paper geometry, N = 1024, {blocks} blocks per row) → record → DSP → \
             solve, against the per-beam CRLB propagated through the geometry. With speckle line broadening \
             the tone is no longer a pure tone and the CRLB of a tone no longer bounds the error \
             (`TLDV_BENCH_DOCS=docs/performance.md cargo bench --bench e2e_velocity`):\n\n{table}{e}"
        );
        let new = match (doc.find(b), doc.find(e)) {
            (Some(i), Some(j)) if j > i => format!("{}{}{}", &doc[..i], body, &doc[j + e.len()..]),
            _ => format!(
                "{doc}\n## End to end in simulation: velocity vs the propagated CRLB\n\n{body}\n"
            ),
        };
        std::fs::write(&path, new).expect("write docs");
        eprintln!("updated {path}");
    }
}
