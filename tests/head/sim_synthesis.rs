//! Synthesis: records decode, truth follows the forward model, tones sit at the right DFT bin,
//! SNR and i16 scaling follow their definitions, phase is continuous, speckle has the
//! configured line width, and everything is deterministic in the seed.

use nalgebra::Vector3;
use num_complex::Complex;
use std::f64::consts::TAU;
use std::io::Cursor;
use tldv::head::protocol::recording::{FileInfo, RecordingReader, RecordingWriter};
use tldv::head::protocol::{decode, RecordKind, SampleFormat};
use tldv::physics::geometry::{Attitude, GeometryConfig};
use tldv::sim::{truth, Scenario, Simulator, Truth, I16_RMS_COUNTS};

/// A scenario with no speckle, fading or dropouts unless `extra` adds them.
fn scenario(head: &str, motion: &str, extra: &str) -> Scenario {
    let text = format!(
        "duration_s = 0.05\nblock_rate_hz = 1000.0\nn = 256\nseed = 11\n{head}\n{extra}\n{motion}"
    );
    Scenario::from_toml_str(&text, "test").unwrap()
}

/// A nearly noiseless (SNR 120 dB) I/Q head of f32 samples at 10 MHz.
const IQ_F32_NOISELESS: &str =
    "fs_hz = 10e6\nmode = \"iq\"\nsample_type = \"f32\"\nsnr_db = [120.0, 120.0, 120.0]";
const STEADY: &str = "[[motion]]\nt_s = 0.0\nvx_mps = 3.0\nvy_mps = 0.4\nvz_mps = 0.1\n";

fn run(s: &Scenario, blocks: usize) -> Vec<(Vec<u8>, Truth)> {
    let mut sim = Simulator::new(s).unwrap();
    let mut out = Vec::new();
    let mut buf = Vec::new();
    while let Some(t) = sim.next_record(&mut buf).unwrap() {
        out.push((buf.clone(), t));
        if out.len() == blocks {
            break;
        }
    }
    out
}

/// Plain DFT magnitude² at bin k (the test's own reference, independent of src/dsp).
fn dft_power(x: &[Complex<f64>], k: usize) -> f64 {
    let n = x.len() as f64;
    x.iter()
        .enumerate()
        .map(|(i, v)| v * Complex::from_polar(1.0, -TAU * k as f64 * i as f64 / n))
        .sum::<Complex<f64>>()
        .norm_sqr()
}

fn peak_bin(x: &[Complex<f64>], bins: std::ops::Range<usize>) -> usize {
    bins.max_by(|&a, &b| dft_power(x, a).total_cmp(&dft_power(x, b)))
        .unwrap()
}

fn beam_samples(bytes: &[u8], beam: usize) -> Vec<Complex<f64>> {
    let v = decode(bytes).unwrap();
    let s = v.samples(beam).unwrap();
    match s.complex() {
        Some(it) => it
            .map(|c| Complex::new(f64::from(c.re), f64::from(c.im)))
            .collect(),
        None => s
            .real()
            .unwrap()
            .map(|r| Complex::new(f64::from(r), 0.0))
            .collect(),
    }
}

#[test]
fn truth_follows_the_forward_model() {
    let s = scenario(
        "fs_hz = 40e6\nmode = \"iq\"\nsnr_db = [0.0, 0.0, 0.0]",
        "[[motion]]\nt_s = 0.0\nvx_mps = 10.0\n[[motion]]\nt_s = 0.04\nvx_mps = 14.0\nvy_mps = 0.8\nvz_mps = -0.2\npitch_deg = 4.0\nroll_deg = -2.0\n",
        "",
    );
    let g = GeometryConfig::default().build().unwrap();
    for (bytes, t) in run(&s, 50) {
        let v = decode(&bytes).unwrap();
        assert_eq!(v.header.sequence, t.sequence);
        assert_eq!(v.header.timestamp_ns, t.sequence * 1_000_000);
        // Hand-interpolated keyframes (linear over 0..0.04 s, then held).
        let w = (t.t_s / 0.04).min(1.0);
        let vel = Vector3::new(10.0 + 4.0 * w, 0.8 * w, -0.2 * w);
        let att = Attitude::from_degrees(4.0 * w, -2.0 * w);
        let f = g.forward(&vel, &att);
        for (a, b) in t.doppler().iter().zip(&f) {
            // 1e-6 Hz on ~6 MHz: interpolation and round-off only.
            assert!((a - b).abs() < 1e-6, "t = {}: {a} vs {b}", t.t_s);
        }
        assert!((t.v_mps[0] - vel.x).abs() < 1e-12);
        assert!((t.pitch_deg - 4.0 * w).abs() < 1e-12);
    }
}

#[test]
fn tones_sit_at_the_right_dft_bin_in_every_mode() {
    let heads = [
        "fs_hz = 20e6\nmode = \"iq\"\nsnr_db = [0.0, 0.0, 0.0]",
        "fs_hz = 20e6\nmode = \"iq\"\nsample_type = \"f32\"\nsnr_db = [0.0, 0.0, 0.0]",
        "fs_hz = 20e6\nmode = \"real\"\nshift_hz = 5e6\nsnr_db = [0.0, 0.0, 0.0]",
        "fs_hz = 10e6\nmode = \"real_unsigned\"\nsample_type = \"f32\"\nsnr_db = [0.0, 0.0, 0.0]",
    ];
    for head in heads {
        let s = scenario(head, STEADY, "");
        let n = s.n as usize;
        for (bytes, t) in run(&s, 2) {
            for beam in 0..3 {
                let x = beam_samples(&bytes, beam);
                let tone = s.tone_hz(t.doppler()[beam]);
                let bin = tone / s.fs_hz * n as f64;
                let expect = bin.round().rem_euclid(n as f64) as usize;
                let found = if s.is_complex() {
                    peak_bin(&x, 0..n)
                } else {
                    peak_bin(&x, 1..n / 2)
                };
                // Per-sample SNR 0 dB, N = 256: the peak stands ~24 dB above the noise, so the
                // nearest bin (or its neighbour when the tone is near a half bin) wins.
                let d = (found as i64 - expect as i64).rem_euclid(n as i64);
                assert!(
                    d == 0
                        || (d == 1 || d == n as i64 - 1) && (bin.fract().abs() - 0.5).abs() < 0.2,
                    "{head}: beam {beam} tone {tone} Hz = bin {bin:.2}, DFT peak at {found}"
                );
            }
        }
    }
}

/// Out of band (allow_out_of_band = true) the head aliases for real: the sampled tone's DFT
/// peak sits at the wrapped (I/Q) or folded (real) frequency, and a Doppler record reports
/// that aliased value, while the truth keeps the true shift beyond the band.
#[test]
fn out_of_band_tones_and_doppler_records_alias_like_a_real_head() {
    use tldv::dsp::Sign;
    // 45 m/s: beams at ±23.5 MHz, beyond 20 MHz (I/Q at 40 MS/s); 12 m/s: ±6.3 MHz, beyond
    // 5 MHz (real at 10 MS/s; with the 2.5 MHz shift the tone is at 8.8 / −3.8 MHz).
    let heads = [
        ("fs_hz = 40e6\nmode = \"iq\"", 45.0),
        ("fs_hz = 10e6\nmode = \"real\"\nshift_hz = 2.5e6", 12.0),
        ("fs_hz = 10e6\nmode = \"real_unsigned\"", 12.0),
    ];
    for (head, vx) in heads {
        let motion = format!("[[motion]]\nt_s = 0.0\nvx_mps = {vx}\n");
        let extra = "snr_db = [0.0, 0.0, 0.0]\nallow_out_of_band = true";
        let s = scenario(head, &motion, extra);
        let n = s.n as usize;
        for (bytes, t) in run(&s, 2) {
            for beam in 0..3 {
                let f = t.doppler()[beam];
                assert!(
                    f.abs() > s.fs_hz / 2.0 - s.sampling.shift_hz(),
                    "{head}: truth is out of band"
                );
                let x = beam_samples(&bytes, beam);
                let tone = s.tone_hz(f);
                let seen = if s.is_complex() {
                    tldv::ambiguity::wrap(tone, s.fs_hz)
                } else {
                    tldv::ambiguity::fold(tone, s.fs_hz)
                };
                let bin = (seen / s.fs_hz * n as f64).round().rem_euclid(n as f64) as i64;
                let found = if s.is_complex() {
                    peak_bin(&x, 0..n)
                } else {
                    peak_bin(&x, 1..n / 2)
                } as i64;
                // 0 dB per sample, N = 256: the peak is ~24 dB up; ±1 bin for a half-bin tone.
                let d = (found - bin).rem_euclid(n as i64);
                assert!(
                    d <= 1 || d == n as i64 - 1,
                    "{head}: beam {beam} aliased tone at bin {bin}, DFT peak at {found}"
                );
            }
        }
        let s = scenario(
            &format!("{head}\noutput = \"doppler\""),
            &motion,
            "snr_db = [10.0, 10.0, 10.0]\nallow_out_of_band = true",
        );
        for (bytes, t) in run(&s, 5) {
            let v = decode(&bytes).unwrap();
            for (i, d) in v.doppler_beams().enumerate() {
                let sign = if i == 0 {
                    Sign::Negative
                } else {
                    Sign::Positive
                };
                let want = s.sampling.observe(t.doppler()[i], s.fs_hz, sign);
                // 10 dB per sample, N = 256: the simulated CRLB error is ≈ 1 kHz; 20 kHz is
                // > 15σ, while a value that had not aliased is MHz away.
                assert!(
                    (d.frequency_hz - want).abs() < 20e3,
                    "{head}: beam {i} reports {} Hz, aliased truth {want} Hz",
                    d.frequency_hz
                );
            }
        }
    }
}

#[test]
fn snr_follows_the_documented_definitions() {
    // f32 output keeps σ = 1, so mean power per sample is A² + 1 (complex, ρ = A²) and
    // A²/2 + 1 (real, η = A²/2): both equal SNR + 1 = 11 at 10 dB.
    for mode in ["mode = \"iq\"", "mode = \"real\"\nshift_hz = 2.5e6"] {
        let head =
            format!("fs_hz = 10e6\n{mode}\nsample_type = \"f32\"\nsnr_db = [10.0, 10.0, 10.0]");
        let s = scenario(&head, STEADY, "");
        let mut sum = 0.0;
        let mut count = 0.0;
        for (bytes, _) in run(&s, 20) {
            for beam in 0..3 {
                for x in beam_samples(&bytes, beam) {
                    sum += x.norm_sqr();
                    count += 1.0;
                }
            }
        }
        let p = sum / count;
        // 15 360 samples: the mean's relative standard error is ≈ 0.4 %; 2 % is 5 σ.
        assert!((p / 11.0 - 1.0).abs() < 0.02, "{mode}: mean power {p}");
    }
}

#[test]
fn i16_output_has_the_documented_rms() {
    let s = scenario(
        "fs_hz = 10e6\nmode = \"iq\"\nsnr_db = [6.0, 0.0, -6.0]",
        STEADY,
        "",
    );
    for beam in 0..3 {
        let mut acc = 0.0;
        let mut k = 0.0;
        for (bytes, _) in run(&s, 10) {
            for x in beam_samples(&bytes, beam) {
                acc += x.re * x.re + x.im * x.im;
                k += 2.0;
            }
        }
        let rms = (acc / k).sqrt();
        // 5 120 components: relative error of an RMS estimate ≈ 1 %; 4 % is 4 σ.
        assert!(
            (rms / I16_RMS_COUNTS - 1.0).abs() < 0.04,
            "beam {beam}: rms {rms}"
        );
    }
}

#[test]
fn phase_is_continuous_across_blocks() {
    // Nearly noiseless (SNR 120 dB) complex tone; blocks every 1 ms of which 25.6 µs are taken.
    let s = scenario(IQ_F32_NOISELESS, STEADY, "");
    let recs = run(&s, 4);
    let period_samples = s.fs_hz / s.block_rate_hz;
    for beam in 0..3 {
        for w in recs.windows(2) {
            let a = beam_samples(&w[0].0, beam);
            let b = beam_samples(&w[1].0, beam);
            let omega = TAU * w[0].1.doppler()[beam] / s.fs_hz;
            let predicted = a[0].arg() + omega * period_samples;
            let diff = (b[0].arg() - predicted).rem_euclid(TAU);
            let err = diff.min(TAU - diff);
            // Noise at 120 dB moves the phase by ~1e-6 rad; f64 phase accumulation over 1e4
            // samples adds ~1e-9 rad per step. 1e-4 rad leaves room for f32 storage.
            assert!(err < 1e-4, "beam {beam}: phase jump {err} rad");
        }
    }
}

#[test]
fn speckle_phase_walk_gives_the_configured_line_width() {
    let lb = 0.01;
    let s = scenario(
        IQ_F32_NOISELESS,
        STEADY,
        &format!("[speckle]\nline_broadening = {lb}\n"),
    );
    let recs = run(&s, 20);
    for beam in 0..3 {
        let f = recs[0].1.doppler()[beam];
        let omega = TAU * f / s.fs_hz;
        let mut incs = Vec::new();
        for (bytes, _) in &recs {
            let x = beam_samples(bytes, beam);
            for w in x.windows(2) {
                let d = (w[1] * w[0].conj()).arg() - omega;
                incs.push((d + std::f64::consts::PI).rem_euclid(TAU) - std::f64::consts::PI);
            }
        }
        let var = incs.iter().map(|d| d * d).sum::<f64>() / incs.len() as f64;
        // Wiener phase with increment variance 2π Δf / fs has a Lorentzian line of FWHM Δf.
        let expect = TAU * lb * f.abs() / s.fs_hz;
        // 5 100 increments: variance estimate has relative standard error √(2/5100) ≈ 2 %;
        // 10 % is 5 σ.
        assert!(
            (var / expect - 1.0).abs() < 0.10,
            "beam {beam}: {var} vs {expect}"
        );
    }
}

#[test]
fn dropouts_leave_noise_only_and_are_in_the_truth() {
    let s = scenario(
        "fs_hz = 10e6\nmode = \"iq\"\nsample_type = \"f32\"\nsnr_db = [20.0, 20.0, 20.0]",
        STEADY,
        "[dropouts]\nrate_hz = 100.0\nmean_duration_s = 0.003\n",
    );
    let mut seen_drop = false;
    let mut seen_on = false;
    for (bytes, t) in run(&s, 50) {
        for beam in 0..3 {
            let p = beam_samples(&bytes, beam)
                .iter()
                .map(|x| x.norm_sqr())
                .sum::<f64>()
                / s.n as f64;
            // Signal: power 101; dropout: noise only, power 1 (256 samples: ±20 % is > 3 σ).
            if t.signal()[beam] {
                seen_on = true;
                assert!(p > 50.0, "beam {beam} on but power {p}");
            } else {
                seen_drop = true;
                assert!(
                    (p - 1.0).abs() < 0.3,
                    "beam {beam} in dropout but power {p}"
                );
            }
        }
    }
    assert!(seen_drop && seen_on, "the seed gives both states");
}

#[test]
fn doppler_output_is_near_truth_and_flags_assumed_sign() {
    let s = scenario(
        "fs_hz = 10e6\nmode = \"real_unsigned\"\noutput = \"doppler\"\nsnr_db = [0.0, 0.0, 0.0]",
        STEADY,
        "[dropouts]\nrate_hz = 50.0\n",
    );
    let n = f64::from(s.n);
    // Real CRLB at η = 1: σ_f = fs √(12 / ((2π)² N (N² − 1))).
    let sigma = s.fs_hz * (12.0 / (TAU * TAU * n * (n * n - 1.0))).sqrt();
    let mut invalid = 0;
    for (bytes, t) in run(&s, 50) {
        let v = decode(&bytes).unwrap();
        assert_eq!(v.header.kind, RecordKind::Doppler);
        assert_eq!(v.header.format, SampleFormat::None);
        for (i, d) in v.doppler_beams().enumerate() {
            assert!(d.sign_assumed);
            assert_eq!(d.valid, t.signal()[i]);
            if d.valid {
                // 6 σ of the simulated CRLB error.
                assert!((d.frequency_hz - t.doppler()[i]).abs() < 6.0 * sigma);
                assert!((d.snr_db - 0.0).abs() < 1e-6);
            } else {
                invalid += 1;
            }
        }
    }
    assert!(invalid > 0, "dropouts appear as invalid beams");
}

#[test]
fn amplitude_fading_preserves_mean_power() {
    let text = "duration_s = 20.0\nblock_rate_hz = 1000.0\nn = 256\nseed = 5\nfs_hz = 10e6\n\
                mode = \"iq\"\noutput = \"doppler\"\nsnr_db = [10.0, 10.0, 10.0]\n\
                [speckle]\namplitude_fading = 1.0\nfading_time_s = 0.001\n[[motion]]\nt_s = 0\nvx_mps = 3\n";
    let s = Scenario::from_toml_str(text, "t").unwrap();
    let mut sum = 0.0;
    let mut count = 0.0;
    let mut min = f64::MAX;
    for (bytes, _) in run(&s, 20_000) {
        for d in decode(&bytes).unwrap().doppler_beams() {
            let lin = 10f64.powf(f64::from(d.snr_db) / 10.0);
            sum += lin;
            count += 1.0;
            min = min.min(lin);
        }
    }
    let mean = sum / count;
    // Full Rayleigh fading: exponential power, mean 10; 60 000 draws with correlation time of
    // one block give a relative standard error ≈ 0.6 %; 5 % is ~8 σ.
    assert!((mean / 10.0 - 1.0).abs() < 0.05, "mean SNR {mean}");
    assert!(min < 1.0, "deep fades occur: min {min}");
}

#[test]
fn deterministic_in_the_seed() {
    let head = "fs_hz = 10e6\nmode = \"iq\"\nsnr_db = [0.0, 0.0, 0.0]";
    let extra =
        "[speckle]\nline_broadening = 0.007\namplitude_fading = 0.5\n[dropouts]\nrate_hz = 30.0\n";
    let a = run(&scenario(head, STEADY, extra), 10);
    let b = run(&scenario(head, STEADY, extra), 10);
    assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0));
    let mut s = scenario(head, STEADY, extra);
    s.seed = 99;
    let c = run(&s, 10);
    assert!(a.iter().zip(&c).any(|(x, y)| x.0 != y.0));
}

#[test]
fn recording_with_truth_decodes_back() {
    let s = scenario(
        "fs_hz = 40e6\nmode = \"iq\"\nsnr_db = [0.0, 0.0, 0.0]",
        STEADY,
        "[dropouts]\nrate_hz = 40.0\n",
    );
    let info = FileInfo {
        created_ns: 1,
        creator: "test".into(),
        ..Default::default()
    };
    let mut rec = RecordingWriter::new(Vec::new(), &info).unwrap();
    let mut tcsv = Vec::new();
    truth::write_header(&mut tcsv, 3).unwrap();
    let recs = run(&s, 1000);
    assert_eq!(recs.len(), 50, "0.05 s at 1 kHz");
    for (bytes, t) in &recs {
        rec.write(t.sequence * 1_000_000 + 6_400, bytes).unwrap();
        truth::write_row(&mut tcsv, t).unwrap();
    }
    let file = rec.finish().unwrap();
    let truths = truth::read_all(Cursor::new(tcsv)).unwrap();
    assert_eq!(truths.len(), 50);
    let mut r = RecordingReader::new(Cursor::new(file)).unwrap();
    let mut k = 0;
    while let Some((recv, v)) = r.next_record().unwrap() {
        let t = &truths[k];
        assert_eq!(v.header.sequence, t.sequence);
        assert_eq!(recv, t.sequence * 1_000_000 + 6_400);
        assert_eq!(v.header.kind, RecordKind::IqSamples);
        assert_eq!(v.header.format, SampleFormat::Ci16);
        assert_eq!(v.beam_count(), 3);
        // The CSV keeps millihertz: 1e-3 Hz.
        for (a, b) in t.doppler().iter().zip(recs[k].1.doppler()) {
            assert!((a - b).abs() <= 1e-3);
        }
        assert_eq!(t.signal(), recs[k].1.signal());
        k += 1;
    }
    assert_eq!(k, 50);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 200, ..Default::default() })]

    /// Arbitrary scenario values never panic: either a named error or records that decode.
    #[test]
    fn arbitrary_scenarios_error_or_decode(
        mode in 0usize..3, out in 0usize..2, ty in 0usize..2,
        fs in -1e3f64..1e8, n in 0u32..40, rate in -10f64..1e5, dur in -0.001f64..0.01,
        vx in -60f64..60.0, vz in -2f64..2.0, pitch in -100f64..100.0,
        snr in -40f64..60.0, lb in -0.1f64..0.6, fade in -0.1f64..1.2,
        drop in 0f64..1e4, oob in proptest::bool::ANY, shift in 0f64..5e7,
    ) {
        let modes = ["\"iq\"", "\"real\"", "\"real_unsigned\""];
        let shift = if mode == 1 { shift } else { 0.0 };
        let text = format!(
            "duration_s = {dur:e}\nblock_rate_hz = {rate:e}\nfs_hz = {fs:e}\nn = {n}\n\
             mode = {}\nshift_hz = {shift:e}\noutput = \"{}\"\nsample_type = \"{}\"\n\
             snr_db = [{snr:e}, {snr:e}, {snr:e}]\nallow_out_of_band = {oob}\n\
             [speckle]\nline_broadening = {lb:e}\namplitude_fading = {fade:e}\n\
             [dropouts]\nrate_hz = {drop:e}\n\
             [[motion]]\nt_s = 0\nvx_mps = {vx:e}\nvz_mps = {vz:e}\npitch_deg = {pitch:e}\n",
            modes[mode], ["samples", "doppler"][out], ["i16", "f32"][ty],
        );
        if let Ok(s) = Scenario::from_toml_str(&text, "prop") {
            for (bytes, t) in run(&s, 3) {
                let v = decode(&bytes).unwrap();
                proptest::prop_assert_eq!(v.beam_count(), 3);
                proptest::prop_assert_eq!(v.header.sequence, t.sequence);
            }
        }
    }
}
