//! `tldv estimate` end to end: a synthetic tone of known frequency and SNR on stdin, JSON
//! lines out; a partial trailing block is an error, not a number.

use crate::common::tldv_with_stdin;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tldv::dsp::crlb_var_complex_hz2;
use tldv::testkit::tones::{complex_tone, sigma_for_snr};

const N: usize = 1024;
const FS: f64 = 10e6;

fn run(args: &[&str], input: &[u8]) -> (bool, String, String) {
    let out = tldv_with_stdin(&[&["estimate"], args].concat(), input);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn synthetic_tone_meets_the_accuracy_target_through_the_cli() {
    let blocks = 200;
    let f_hz = 1_234_567.8;
    let nsnr_db = 30.0;
    let snr_db = nsnr_db - 10.0 * (N as f64).log10();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut bytes = Vec::new();
    let mut b = vec![0f32; 2 * N];
    for i in 0..blocks {
        let phase = i as f64 * 0.77;
        complex_tone(
            &mut b,
            f_hz * N as f64 / FS,
            1.0,
            phase,
            sigma_for_snr(1.0, snr_db, false),
            &mut rng,
        );
        for v in &b {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let (ok, out, err) = run(
        &[
            "--fs-hz", "10e6", "--n", "1024", "--format", "cf32", "--json",
        ],
        &bytes,
    );
    assert!(ok, "tldv estimate failed: {err}");
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad JSON {l:?}: {e}")))
        .collect();
    assert_eq!(lines.len(), blocks);
    let mut se = 0.0;
    for l in &lines {
        assert_eq!(l["valid"], true, "{l}");
        let f = l["frequency_hz"].as_f64().unwrap_or(f64::NAN);
        se += (f - f_hz).powi(2);
        let snr = l["snr_db"].as_f64().unwrap_or(f64::NAN);
        // Per-block SNR estimate from 1024 samples: ~0.15 dB std; 1 dB is > 6σ.
        assert!((snr - snr_db).abs() < 1.0, "snr {snr} vs {snr_db}");
    }
    let crlb = crlb_var_complex_hz2(FS, N, 10f64.powf(snr_db / 10.0));
    let ratio = (se / blocks as f64 / crlb).sqrt();
    // 200 trials: RMSE relative std ≈ 1/√400 = 5 %; the target is ≤ 1.10, measured ≈ 1.0,
    // so 1.15 allows 3σ of Monte Carlo noise while still failing a Quinn-class (1.15+) or
    // biased estimator.
    assert!(ratio < 1.15, "RMSE/√CRLB {ratio}");
}

#[test]
fn partial_trailing_block_is_an_error_and_invalid_blocks_say_why() {
    // Two full real i16 blocks of zeros (dropout) plus 10 stray bytes.
    let mut bytes = vec![0u8; 2 * N * 2];
    bytes.extend_from_slice(&[1u8; 10]);
    let (ok, out, err) = run(
        &[
            "--fs-hz", "10e6", "--n", "1024", "--format", "i16", "--json",
        ],
        &bytes,
    );
    assert!(!ok, "a partial block must fail");
    assert!(err.contains("input ended inside block 2"), "stderr: {err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 2, "the two full blocks are still reported");
    for l in lines {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(v["valid"], false);
        assert_eq!(v["reason"], "dropout");
        assert!(v["frequency_hz"].is_null());
    }
    // Bad flags are rejected with the field named.
    let (ok, _, err) = run(
        &[
            "--fs-hz", "10e6", "--n", "1000", "--format", "i16", "--window", "hann",
        ],
        &[],
    );
    assert!(!ok);
    assert!(err.contains("window"), "stderr: {err}");
}
