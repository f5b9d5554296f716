//! The heads that exist (issue 22): files and streams written by the other side's own tools
//! (`tests/heads_gen.py` in the project's venv: numpy, Python's `wave`, the `sigmf` package)
//! with tones for a known velocity, read by `tldv run` and checked on the bus.
//!
//! The body velocity of every input is vx = 3.00 m/s, vy = 0.50 m/s on the default Janus head
//! (f = −1.308, +1.832, +1.308 MHz at 10 MS/s), tones at 10 dB SNR per sample.
//!
//! Tolerance, `TOL_MPS` = 0.02 m/s on every valid `TLDV_Velocity` frame: issue 10's accuracy
//! is the cycle filter's 11.5 mm/s RMS on the `straight` scenario (docs/performance.md), which
//! is speckle; these tones have none and N·SNR = 40 dB, so the tone's CRLB (< 0.1 mm/s) is
//! nothing and what is left is the bus step of Vx and Vy (0.01 m/s, rounding ±0.005 m/s) and
//! the filter settling. Two steps admit the rounding but not an error as large as issue 10
//! allows for a speckled line.

use crate::common::{
    assert_ok, read_frames, repo_path, signal_value, sigterm, simulate_to, tldv, tldv_ok,
    venv_python, wait_for_output, TLDV,
};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tldv::codec::Database;
use tldv::signals::DEFAULT_DBC;

/// See the module doc.
const TOL_MPS: f64 = 0.02;
const VX: f64 = 3.0;
const VY: f64 = 0.5;

/// `tests/heads_gen.py ARGS` in the venv; its stdout.
fn gen(args: &[&str]) -> String {
    let out = Command::new(venv_python())
        .arg(repo_path("tests/heads_gen.py"))
        .args(args)
        .output()
        .expect("run heads_gen.py");
    assert_ok(&out, &format!("heads_gen.py {args:?}"));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// (valid Vx, Vy) of every `TLDV_Velocity` frame of the log, and the number of frames.
fn velocities(log: &Path) -> (Vec<(f64, f64)>, usize) {
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let mut all = 0;
    let mut valid = Vec::new();
    for (_, f) in read_frames(log) {
        let Some(vx) = signal_value(&db, &f, "Vx") else {
            continue;
        };
        all += 1;
        let ok = signal_value(&db, &f, "VxValid") == Some(1.0)
            && signal_value(&db, &f, "VyValid") == Some(1.0);
        if ok {
            valid.push((vx, signal_value(&db, &f, "Vy").unwrap()));
        }
    }
    (valid, all)
}

/// The newest value of a `TLDV_Quality` counter in the log.
fn last_counter(log: &Path, signal: &str) -> Option<f64> {
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    read_frames(log)
        .iter()
        .filter_map(|(_, f)| signal_value(&db, f, signal))
        .next_back()
}

/// Every valid frame within [`TOL_MPS`] of the truth, and at least `min_valid` of them.
fn assert_velocity(log: &Path, min_valid: usize, what: &str) {
    let (valid, all) = velocities(log);
    assert!(
        valid.len() >= min_valid,
        "{what}: {} valid of {all} velocity frames, want ≥ {min_valid}",
        valid.len()
    );
    for (vx, vy) in &valid {
        assert!(
            (vx - VX).abs() <= TOL_MPS && (vy - VY).abs() <= TOL_MPS,
            "{what}: vx {vx} vy {vy}, truth {VX} {VY} ± {TOL_MPS}"
        );
    }
}

/// `tldv run --input SRC --pace fast` into `dir/out.log`; the log's path and stderr.
fn run_fast(dir: &Path, src: &str) -> (PathBuf, String) {
    let log = dir.join("out.log");
    let out = tldv_ok(&[
        "run",
        "--input",
        src,
        "--pace",
        "fast",
        "--output",
        &format!("log:{}", log.display()),
    ]);
    (log, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// `gen KIND DIR/FILE`: the generated file's path and its input (`SCHEME:path`).
fn generated(dir: &Path, kind: &str, file: &str, scheme: &str) -> (PathBuf, String) {
    let path = dir.join(file);
    gen(&[kind, path.to_str().unwrap()]);
    let src = format!("{scheme}:{}", path.display());
    (path, src)
}

/// `tldv check --input SRC` prints each of `says`.
fn check_says(src: &str, says: &[&str]) {
    let check = String::from_utf8_lossy(&tldv_ok(&["check", "--input", src]).stdout).into_owned();
    assert!(says.iter().all(|s| check.contains(s)), "{check}");
}

/// `gen KIND FILE` in a fresh directory as input `SCHEME:path`: `tldv check` of it prints each
/// of `says`, and `tldv run` of it at the fast pace gives the velocity (`what` names it in
/// messages). The directory, the input and the run's stderr.
fn generated_gives_the_velocity(
    (kind, file, scheme): (&str, &str, &str),
    says: &[&str],
    what: &str,
) -> (tempfile::TempDir, String, String) {
    let d = tempfile::tempdir().unwrap();
    let (_, src) = generated(d.path(), kind, file, scheme);
    check_says(&src, says);
    let (log, err) = run_fast(d.path(), &src);
    // 0.2 s of head time at 10 ms per velocity frame: about 20 frames.
    assert_velocity(&log, 15, what);
    (d, src, err)
}

#[test]
fn a_three_channel_real_wav_from_pythons_wave_module_gives_the_velocity() {
    // tldv check shows what the header says and the sampling it implies.
    let (_d, _, err) = generated_gives_the_velocity(
        ("wav-real", "real.wav", "wav"),
        &[
            "3 channels of 16-bit PCM at 10000000 Hz → 3 real beams",
            "real-unsigned, signs − + + (the recording's sampling)",
        ],
        "3-channel real WAV",
    );
    // 0.2 s of 10 MS/s is 1953 whole blocks of 1024 and a partial one, which is reported
    // (file and position), not processed.
    assert!(err.contains("1953 measurements"), "{err}");
    assert!(
        err.contains("real.wav ends inside block 1953 at sample frame 1999872"),
        "{err}"
    );
}

#[test]
fn a_six_channel_iq_float_wav_gives_the_velocity() {
    generated_gives_the_velocity(
        ("wav-iq", "iq.wav", "wav"),
        &["6 channels of 32-bit float at 10000000 Hz → 3 I/Q beams"],
        "6-channel I/Q WAV",
    );
}

#[test]
fn a_sigmf_ci16_recording_from_the_sigmf_package_gives_the_velocity() {
    let (_d, src, _) = generated_gives_the_velocity(
        ("sigmf", "rec", "sigmf"),
        &[
            "ci16_le, 3 channel(s) at 10000000 Hz → 3 I/Q beams",
            "from 2026-12-18T10:00:00.000000Z",
        ],
        "SigMF ci16",
    );
    // Either file of the pair names the recording too.
    let meta = format!("{src}.sigmf-meta");
    tldv_ok(&["check", "--input", &meta]);
}

#[test]
fn a_raw_planar_big_endian_ci16_file_replays_fast_and_monitor_shows_a_wav() {
    let d = tempfile::tempdir().unwrap();
    let bin = d.path().join("capture.bin");
    gen(&["raw-file", bin.to_str().unwrap()]);
    let log = d.path().join("out.log");
    let cfg = d.path().join("raw.toml");
    std::fs::write(
        &cfg,
        format!(
            "[input]\nsource = \"file:{}\"\nformat = \"raw\"\npace = \"fast\"\n\
             [input.raw]\nfs_hz = 10e6\nblock = 1024\nsample = \"ci16_be\"\nbeams = 3\n\
             layout = \"planar\"\n[output]\ntarget = \"log:{}\"\n",
            bin.display(),
            log.display()
        ),
    )
    .unwrap();
    let check = tldv_ok(&["check", "--config", cfg.to_str().unwrap()]);
    let check = String::from_utf8_lossy(&check.stdout).into_owned();
    assert!(
        check.contains("ci16_be, 3 beam(s) planar, fs 10000000 Hz, block 1024"),
        "{check}"
    );
    let out = tldv_ok(&["run", "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    // 0.2 s: 1953 whole blocks (the file holds whole blocks only), none malformed.
    assert!(
        err.contains("1953 measurements") && err.contains("0 malformed"),
        "{err}"
    );
    assert_velocity(&log, 15, "raw planar ci16_be file");

    // tldv monitor --head on a WAV: the spectra of the last block, the partial block named.
    let wav = d.path().join("real.wav");
    gen(&["wav-real", wav.to_str().unwrap()]);
    let o = Command::new(TLDV)
        .args(["monitor", "--head", &format!("wav:{}", wav.display())])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("Beam 2 · peak 1.83"), "{s}");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("ends inside block 1953"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn bad_wav_and_sigmf_inputs_are_errors_naming_the_file_and_the_key() {
    let d = tempfile::tempdir().unwrap();
    let wav = d.path().join("junk.wav");
    std::fs::write(&wav, b"RIFF\x10\0\0\0WAVEjunk").unwrap();
    let out = tldv(&["check", "--input", &format!("wav:{}", wav.display())]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("junk.wav"), "{err}");
    // A recording with 2 channels for a 3-beam head.
    let base = d.path().join("two");
    std::fs::write(d.path().join("two.sigmf-data"), [0u8; 64]).unwrap();
    std::fs::write(
        d.path().join("two.sigmf-meta"),
        r#"{"global":{"core:datatype":"ci16_le","core:sample_rate":1e6,"core:num_channels":2,"core:version":"1.0.0"},"captures":[],"annotations":[]}"#,
    )
    .unwrap();
    let out = tldv(&["check", "--input", &format!("sigmf:{}", base.display())]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("two.sigmf-meta")
            && err.contains("global.core:num_channels")
            && err.contains("3 beams"),
        "{err}"
    );
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .unwrap()
        .port()
}

/// `tldv run --config CFG` with stderr to `dir/err.txt`, up once its log is not empty.
fn spawn(dir: &Path, cfg: &str) -> Child {
    let cfg_path = dir.join("gw.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let err = std::fs::File::create(dir.join("err.txt")).unwrap();
    let child = Command::new(TLDV)
        .args(["run", "--config"])
        .arg(&cfg_path)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err)
        .spawn()
        .unwrap();
    let log = dir.join("out.log");
    wait_for_output(&log, Duration::from_secs(20));
    child
}

/// SIGTERM, and the gateway's stderr once it has exited 0.
fn stop(dir: &Path, mut child: Child) -> String {
    sigterm(&child);
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let err = std::fs::read_to_string(dir.join("err.txt")).unwrap();
    assert!(status.success(), "exit {status:?}: {err}");
    err
}

/// The number before `word` in `text` (`"353 processed"` → 353).
fn number_before(text: &str, word: &str) -> u64 {
    let i = text
        .find(word)
        .unwrap_or_else(|| panic!("no {word:?} in {text}"));
    text[..i]
        .split_whitespace()
        .next_back()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number before {word:?} in {text}"))
}

#[test]
fn a_raw_i16_tcp_stream_of_5_s_at_10_msps_sent_flat_out_is_thinned_and_says_so_on_the_bus() {
    let d = tempfile::tempdir().unwrap();
    let port = free_port();
    let log = d.path().join("out.log");
    let cfg = format!(
        "[input]\nsource = \"tcp://127.0.0.1:{port}\"\nformat = \"raw\"\n\
         [input.raw]\nfs_hz = 10e6\nblock = 1024\nsample = \"i16\"\nbeams = 3\n\
         layout = \"interleaved\"\n[output]\ntarget = \"log:{}\"\n",
        log.display()
    );
    let gw = spawn(d.path(), &cfg);
    // 300 MB: 5 s of three beams at 10 MS/s, as fast as loopback takes it.
    let sent = gen(&["raw-tcp", &format!("127.0.0.1:{port}"), "--seconds", "5"]);
    assert!(sent.contains("sent 300000000 bytes"), "{sent}");
    // The summary line comes when the stream ends; give the DSP thread time to finish.
    let t0 = Instant::now();
    while !std::fs::read_to_string(d.path().join("err.txt"))
        .unwrap()
        .contains("stream ended")
    {
        assert!(t0.elapsed() < Duration::from_secs(30), "no end of stream");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let err = stop(d.path(), gw);
    let end = err.lines().find(|l| l.contains("stream ended")).unwrap();
    // Every block accounted for: 5 s × 10 MS/s / 1024 = 48828 whole blocks (768 bytes of a
    // 49th left over), each processed or skipped.
    assert!(
        end.contains("stream ended after 48828 blocks (768 bytes"),
        "{end}"
    );
    let processed = number_before(end, "processed");
    let skipped = number_before(end, "skipped");
    assert_eq!(processed + skipped, 48828, "{end}");
    assert!(processed >= 20, "{end}");
    // On the bus: the skipped blocks between the first and the last processed one are
    // TLDV_Quality.SequenceGaps (the blocks keep their numbers), so the bus says at least
    // that share, and never more than was skipped.
    let gaps = last_counter(&log, "SequenceGaps").unwrap() as u64;
    assert!(
        gaps <= skipped && gaps + 2 * 4096 >= skipped,
        "gaps {gaps}, {end}"
    );
    assert_velocity(&log, 1, "raw TCP stream");
    eprintln!("{end}");
}

#[test]
fn serial_lines_on_a_pty_give_the_velocity_count_garbage_and_resume_after_a_replug() {
    let d = tempfile::tempdir().unwrap();
    let tty = d.path().join("ttyLDV");
    let log = d.path().join("out.log");
    let cfg = format!(
        "[input]\nsource = \"serial:{}?baud=115200\"\n[output]\ntarget = \"log:{}\"\n",
        tty.display(),
        log.display()
    );
    let gw = spawn(d.path(), &cfg);
    // 1.5 s of lines at 200 Hz, the cable pulled for 1 s, 1.5 s more.
    let said = gen(&["serial-pty", tty.to_str().unwrap(), "--seconds", "1.5"]);
    std::thread::sleep(Duration::from_millis(300));
    let err = stop(d.path(), gw);
    let garbage: u64 = said
        .trim()
        .strip_prefix("garbage ")
        .unwrap()
        .parse()
        .unwrap();
    // Both phases' lines became measurements: the replug resumed.
    assert!(err.contains("600 measurements"), "{err}");
    assert!(
        err.contains("reopening") && err.contains("reading resumes"),
        "{err}"
    );
    assert_eq!(last_counter(&log, "MalformedInputs"), Some(garbage as f64));
    assert_velocity(&log, 100, "serial lines");
}

#[test]
fn an_exported_sigmf_recording_validates_and_reads_back_sample_exact_in_the_sigmf_package() {
    let d = tempfile::tempdir().unwrap();
    let rec = d.path().join("s.tldvrec");
    let sc = repo_path("config/scenarios/straight.toml");
    simulate_to(&sc, &rec, &["--count", "50"]);
    let base = d.path().join("exp");
    tldv_ok(&[
        "export",
        rec.to_str().unwrap(),
        "--format",
        "sigmf",
        "--out",
        base.to_str().unwrap(),
    ]);
    let back = d.path().join("back.raw");
    let said = gen(&[
        "check-sigmf",
        base.to_str().unwrap(),
        back.to_str().unwrap(),
    ]);
    assert!(said.starts_with("valid ci16_le 3 50 "), "{said}");
    // What the sigmf package read, interleaved per channel, is each record's samples.
    let mut want = Vec::new();
    let f = std::fs::File::open(&rec).unwrap();
    let mut r =
        tldv::head::protocol::recording::RecordingReader::new(std::io::BufReader::new(f)).unwrap();
    while let Some((_, v)) = r.next_record().unwrap() {
        let n = v.header.n as usize;
        let p = v.payload();
        for k in 0..n {
            for b in 0..v.beam_count() {
                want.extend_from_slice(&p[(b * n + k) * 4..(b * n + k + 1) * 4]);
            }
        }
    }
    assert_eq!(want.len(), 50 * 1024 * 3 * 4);
    assert!(std::fs::read(&back).unwrap() == want, "samples differ");
    // Each block's annotation carries the DSP's Doppler: the straight scenario's beam 2.
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("exp.sigmf-meta")).unwrap())
            .unwrap();
    let notes = meta["annotations"].as_array().unwrap();
    assert_eq!(notes.len(), 50);
    assert_eq!(notes[3]["core:sample_start"], 3 * 1024);
    assert!(notes[3]["tldv:doppler_hz"][1].as_f64().unwrap() > 1e6);
}
