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
    // The last frames of a stream are the filter's prediction past its last measurement,
    // valid for `stale_ms` (50 ms: at most 5 frames at 10 ms). A thinned live stream ends in
    // a burst, and those frames extrapolate by the filter's acceleration: measured up to 2
    // steps off (vy 0.52 at index 102 of 103). They are held to 0.05 m/s (a 50 ms
    // prediction); every other frame to TOL_MPS.
    let tail = valid.len().saturating_sub(5);
    let off: Vec<(usize, f64, f64)> = valid
        .iter()
        .enumerate()
        .filter(|&(i, (vx, vy))| {
            let tol = if i >= tail { 0.05 } else { TOL_MPS };
            (vx - VX).abs() > tol || (vy - VY).abs() > tol
        })
        .map(|(i, &(vx, vy))| (i, vx, vy))
        .collect();
    assert!(
        off.is_empty(),
        "{what}: {} of {} valid frames beyond ±{TOL_MPS} (last 5: ±0.05) of {VX} {VY} \
         (index, vx, vy): {:?}",
        off.len(),
        valid.len(),
        &off[..off.len().min(20)]
    );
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

/// `[input]` of raw interleaved i16, 3 beams at 10 MS/s in blocks of 1024 from `source`,
/// frames to the candump log `log`.
fn raw_i16_config(source: &str, log: &Path) -> String {
    format!(
        "[input]\nsource = \"{source}\"\nformat = \"raw\"\n\
         [input.raw]\nfs_hz = 10e6\nblock = 1024\nsample = \"i16\"\nbeams = 3\n\
         layout = \"interleaved\"\n[output]\ntarget = \"log:{}\"\n",
        log.display()
    )
}

/// Wait for the raw stream's end summary in `dir/err.txt` (logged once the DSP has worked
/// through its queue), then [`stop`] the gateway: its stderr.
fn stop_after_stream_end(dir: &Path, gw: Child) -> String {
    wait_for_log(dir, "stream ended");
    // The last measurements are on their way to the service loop (two channel hops).
    std::thread::sleep(Duration::from_millis(300));
    stop(dir, gw)
}

/// Wait (at most 30 s) until the gateway's stderr, `dir/err.txt`, holds `text`.
fn wait_for_log(dir: &Path, text: &str) {
    let t0 = Instant::now();
    while !std::fs::read_to_string(dir.join("err.txt"))
        .unwrap()
        .contains(text)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no {text:?} in the log"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The line of `text` holding `marker`.
fn line_with<'a>(text: &'a str, marker: &str) -> &'a str {
    text.lines()
        .find(|l| l.contains(marker))
        .unwrap_or_else(|| panic!("no {marker:?} in {text}"))
}

/// Records in the recording at `path`.
fn records_in(path: &Path) -> u64 {
    let f = std::fs::File::open(path).unwrap();
    let mut r =
        tldv::head::protocol::recording::RecordingReader::new(std::io::BufReader::new(f)).unwrap();
    let mut n = 0;
    while r.next_raw().unwrap().is_some() {
        n += 1;
    }
    n
}

/// `--record`: the run recorded every measurement it processed — the gateway's own count
/// (`done: N measurements`), the recorder's (`recorder: N records`) and the records in
/// `dir/replay/s.tldvrec` agree with `want` — and `tldv-replay offline` of the recording with
/// the run's config `cfg` gives the live run's velocities on the bus (`live`).
///
/// Tolerance: every valid velocity frame of both runs within [`TOL_MPS`] of the truth, and
/// the two runs' mean vx and vy within 0.005 m/s (half a bus step) of each other. The replay
/// processes the same records with the same DSP and solver, so the measurements are
/// identical; only which of them the cycle filter has taken in at each send instant differs
/// (the live loop's wall clock against the recorded receive times), and on these constant
/// tones that moves the filter output by far less than the bus's 0.01 m/s step.
fn recorded_and_replays_the_same(dir: &Path, err: &str, want: u64, cfg: &str, live: &Path) {
    let done = line_with(err, "done: ");
    assert_eq!(number_before(done, "measurements"), want, "{done}");
    let rec_line = line_with(err, " vehicle frames in ");
    assert_eq!(number_before(rec_line, "records"), want, "{rec_line}");
    assert!(
        rec_line.contains("0 dropped (disk too slow), 0 lost"),
        "{rec_line}"
    );
    let replay = dir.join("replay");
    assert_eq!(records_in(&replay.join("s.tldvrec")), want);
    crate::common::replay_offline(&replay, cfg);
    let replayed = replay.join("out.log");
    let min = (want as usize / 40).max(5);
    assert_velocity(live, min, "live");
    assert_velocity(&replayed, min, "tldv-replay offline of the recording");
    let mean = |log: &Path| {
        let (v, _) = velocities(log);
        let n = v.len() as f64;
        (
            v.iter().map(|x| x.0).sum::<f64>() / n,
            v.iter().map(|x| x.1).sum::<f64>() / n,
        )
    };
    let (a, b) = (mean(live), mean(&replayed));
    assert!(
        (a.0 - b.0).abs() <= 0.005 && (a.1 - b.1).abs() <= 0.005,
        "live mean vx, vy {a:?}, replayed {b:?}"
    );
    eprintln!("live mean {a:?}, replayed {b:?}, {want} records");
}

/// `[record]` into `dir/replay/s.tldvrec` (the file name `replay_offline` reads).
fn record_section(dir: &Path) -> String {
    let replay = dir.join("replay");
    std::fs::create_dir_all(&replay).unwrap();
    format!(
        "[record]\npath = \"{}\"\n",
        replay.join("s.tldvrec").display()
    )
}

#[test]
fn record_on_a_raw_tcp_stream_keeps_every_processed_block_and_replays_to_the_same_velocities() {
    let d = tempfile::tempdir().unwrap();
    let port = free_port();
    let log = d.path().join("out.log");
    let cfg = raw_i16_config(&format!("tcp://127.0.0.1:{port}"), &log);
    let gw = spawn(d.path(), &format!("{cfg}{}", record_section(d.path())));
    // 1 s at the digitizer's own rate (60 MB/s): the DSP takes an evenly spaced subset.
    let sent = gen(&[
        "raw-tcp",
        &format!("127.0.0.1:{port}"),
        "--seconds",
        "1",
        "--realtime",
    ]);
    assert!(sent.contains("sent 60000000 bytes"), "{sent}");
    let err = stop_after_stream_end(d.path(), gw);
    let end = line_with(&err, "stream ended");
    let processed = number_before(end, "processed");
    assert!(processed >= 100, "{end}");
    recorded_and_replays_the_same(d.path(), &err, processed, &cfg, &log);
}

#[test]
fn record_on_a_serial_port_keeps_every_line_and_replays_to_the_same_velocities() {
    let d = tempfile::tempdir().unwrap();
    let tty = d.path().join("ttyLDV");
    let log = d.path().join("out.log");
    let cfg = serial_config(&tty, &log);
    let gw = spawn(d.path(), &format!("{cfg}{}", record_section(d.path())));
    // 1 s of lines at 200 Hz, plugged in once.
    gen(&[
        "serial-pty",
        tty.to_str().unwrap(),
        "--seconds",
        "1",
        "--phases",
        "1",
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let err = stop(d.path(), gw);
    recorded_and_replays_the_same(d.path(), &err, 200, &cfg, &log);
    // The lines carry no SNR: the bus says "not available" (the NA raw value), not 0 dB.
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let frames = read_frames(&log);
    let page0 = frames
        .iter()
        .filter(|(_, f)| signal_value(&db, f, "InputAge").is_some())
        .count();
    assert!(page0 > 10, "{page0} quality page-0 frames");
    for s in ["Beam1Snr", "Beam2Snr", "Beam3Snr"] {
        assert!(
            frames
                .iter()
                .all(|(_, f)| signal_value(&db, f, s).is_none()),
            "{s} is sent as a value"
        );
    }
}

#[test]
fn raw_udp_counts_datagrams_kernel_drops_and_misaligned_ones_in_its_end_summary() {
    let d = tempfile::tempdir().unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .unwrap()
        .port();
    let log = d.path().join("out.log");
    let gw = spawn(
        d.path(),
        &raw_i16_config(&format!("udp://127.0.0.1:{port}"), &log),
    );
    // 0.5 s of samples sent as fast as Python can in datagrams of 6000 bytes (1000 sample
    // frames; faster than the gateway reads, on this machine the kernel drops some), then
    // 7 bytes.
    let sent = gen(&[
        "raw-udp",
        &format!("127.0.0.1:{port}"),
        "--seconds",
        "0.5",
        "--datagram",
        "6000",
    ]);
    assert!(
        sent.contains("sent 30000007 bytes in 5001 datagrams"),
        "{sent}"
    );
    std::thread::sleep(Duration::from_millis(500));
    let err = stop(d.path(), gw);
    let misaligned = line_with(&err, "not a whole number of 6-byte sample frames: a lost");
    assert!(misaligned.contains("a datagram of 7 bytes"), "{misaligned}");
    // The summary, when the stop ends the stream.
    let end = line_with(&err, "stream ended after");
    let got = number_before(end, "datagrams");
    let kernel = number_before(end, "dropped by the kernel");
    // Loopback loses a datagram only where the kernel counts it (the socket's buffer full):
    // every datagram sent is received or counted.
    assert_eq!(got + kernel, 5001, "{end}");
    assert_eq!(number_before(end, "not a whole number"), 1, "{end}");
    let bytes: u64 = end
        .split(" datagrams (")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no byte count in {end}"));
    let blocks = bytes / 6144;
    assert!(
        end.contains(&format!(
            "stream ended after {blocks} blocks ({} bytes",
            bytes - blocks * 6144
        )),
        "{end}"
    );
    assert_eq!(
        number_before(end, "processed") + number_before(end, "skipped"),
        blocks,
        "{end}"
    );
    assert!(
        end.contains("cannot be seen (no sequence numbers)"),
        "{end}"
    );
    eprintln!("{end}");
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
    let cfg = raw_i16_config(&format!("tcp://127.0.0.1:{port}"), &log);
    let gw = spawn(d.path(), &cfg);
    // 300 MB: 5 s of three beams at 10 MS/s, as fast as loopback takes it.
    let sent = gen(&["raw-tcp", &format!("127.0.0.1:{port}"), "--seconds", "5"]);
    assert!(sent.contains("sent 300000000 bytes"), "{sent}");
    let err = stop_after_stream_end(d.path(), gw);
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
    let cfg = serial_config(&tty, &log);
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

/// A child process killed (if still running) and waited for when dropped.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `tldv monitor ARGS` without a terminal (the view as text: once at the end of a finite
/// source, every second for a live one) while `feed` runs: its stdout once that shows every
/// one of `want` (the test fails after 20 s). `ends`: the source is finite, and the monitor
/// must exit 0 by itself (within 10 s); otherwise it is killed.
fn monitor_while(args: &[&str], feed: impl FnOnce(), want: &[&str], ends: bool) -> String {
    use std::io::Read;
    use std::sync::{Arc, Mutex};
    // Killed and waited for on every way out (a panic in `feed` too).
    let mut child = Reaped(
        Command::new(TLDV)
            .arg("monitor")
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let text = Arc::new(Mutex::new(String::new()));
    let mut out = child.0.stdout.take().unwrap();
    let t = Arc::clone(&text);
    let reader = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = out.read(&mut buf) {
            if n == 0 {
                break;
            }
            t.lock()
                .unwrap()
                .push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    });
    feed();
    let t0 = Instant::now();
    let shows = || {
        let s = text.lock().unwrap();
        want.iter().all(|w| s.contains(w))
    };
    let mut exited = None;
    while !shows() && exited.is_none() && t0.elapsed() < Duration::from_secs(20) {
        exited = child.0.try_wait().ok().flatten();
        std::thread::sleep(Duration::from_millis(50));
    }
    if ends {
        let t1 = Instant::now();
        while exited.is_none() && t1.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(20));
            exited = child.0.try_wait().ok().flatten();
        }
    }
    // A live source (or a monitor that did not end): stop the one this test started.
    drop(child);
    reader.join().unwrap();
    let s = text.lock().unwrap().clone();
    assert!(shows(), "monitor {args:?} did not show {want:?}:\n{s}");
    if ends {
        assert!(
            exited.is_some_and(|e| e.success()),
            "monitor {args:?} did not end with its source ({exited:?}):\n{s}"
        );
    }
    s
}

#[test]
fn monitor_shows_serial_lines_live_without_a_fake_snr() {
    let d = tempfile::tempdir().unwrap();
    let tty = d.path().join("ttyLDV");
    let head = format!("serial:{}?baud=115200", tty.display());
    let s = monitor_while(
        &["--head", &head],
        || {
            gen(&[
                "serial-pty",
                tty.to_str().unwrap(),
                "--seconds",
                "1",
                "--phases",
                "1",
            ]);
        },
        // The lines' Doppler of beam 2 (+1.832 MHz, printed to the 10 kHz digit: the tone is
        // exact on the line, so "1.83" is the tolerance of the display's rounding), no SNR (a
        // dash, not 0 dB); the garbage lines (2 in every 50: 8 beside the 200 rows) counted
        // as bad.
        &[
            "Beam 2 · peak 1.83",
            "SNR —",
            "Doppler record: no spectrum",
            "208 records (8 bad)",
        ],
        false,
    );
    assert!(!s.contains("SNR 0.0 dB"), "{s}");
}

#[test]
fn monitor_shows_a_raw_tcp_stream_and_ends_with_it() {
    let d = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = d.path().join("raw.toml");
    std::fs::write(
        &cfg,
        raw_i16_config("tcp://127.0.0.1:1", &d.path().join("unused.log")),
    )
    .unwrap();
    let head = format!("tcp://127.0.0.1:{port}");
    monitor_while(
        &["--head", &head, "--config", cfg.to_str().unwrap()],
        || {
            // 0.05 s flat out: 3 MB, 488 whole blocks of 3 × 1024 i16 (and 1728 bytes over).
            // Beam 2's peak "1.83…" accepts 1.8300–1.8399 MHz: the tone is at 1.8317 MHz and
            // a bin is 9.8 kHz, so a peak a bin off passes and any other line does not.
            gen(&["raw-tcp", &format!("127.0.0.1:{port}"), "--seconds", "0.05"]);
        },
        &["Beam 2 · peak 1.83", "488 records (0 bad)", "end of input"],
        true,
    );
}

#[test]
fn check_on_a_serial_port_says_the_line_format_and_speed_in_words() {
    let out = tldv_ok(&["check", "--input", "serial:/dev/ttyLDV0?baud=230400"]);
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("input    serial:/dev/ttyLDV0?baud=230400 (pace realtime)")
            && s.contains("Doppler lines t_s,f1_hz…f3_hz at 230400 baud, 8N1 (no SNR on the line)"),
        "{s}"
    );
    // Words, not Rust's Debug forms of the config.
    for debug in ["Serial {", "path:", "baud:", "Some(", "PathBuf"] {
        assert!(!s.contains(debug), "{debug:?} in:\n{s}");
    }
}

#[test]
fn a_second_raw_tcp_connection_while_one_streams_is_refused_and_counted() {
    use std::io::Read;
    let d = tempfile::tempdir().unwrap();
    let port = free_port();
    let log = d.path().join("out.log");
    let gw = spawn(
        d.path(),
        &raw_i16_config(&format!("tcp://127.0.0.1:{port}"), &log),
    );
    let addr = format!("127.0.0.1:{port}");
    let first = {
        let addr = addr.clone();
        std::thread::spawn(move || gen(&["raw-tcp", &addr, "--seconds", "1", "--realtime"]))
    };
    wait_for_log(d.path(), ": connected");
    // A second sender while the first streams: closed by the gateway at once (not left
    // waiting in the backlog for the first to end, 1 s from now).
    let mut second = std::net::TcpStream::connect(&addr).unwrap();
    second
        .set_read_timeout(Some(Duration::from_millis(700)))
        .unwrap();
    let t1 = Instant::now();
    let got = second.read(&mut [0u8; 16]);
    assert!(
        matches!(got, Ok(0))
            || got
                .as_ref()
                .is_err_and(|e| e.kind() == std::io::ErrorKind::ConnectionReset),
        "the second connection was not closed: {got:?} after {:?}",
        t1.elapsed()
    );
    let me = second.local_addr().unwrap();
    let sent = first.join().unwrap();
    assert!(sent.contains("sent 60000000 bytes"), "{sent}");
    let err = stop_after_stream_end(d.path(), gw);
    let refused = line_with(&err, "rejected input (1 so far");
    assert!(
        refused.contains(&format!("connection from {me}: 127.0.0.1:"))
            && refused.contains("is the head"),
        "{refused}"
    );
    // The first stream went on to its end: 1 s at 10 MS/s is 9765 whole blocks.
    let end = line_with(&err, "stream ended");
    assert!(end.contains("stream ended after 9765 blocks"), "{end}");
    assert_eq!(last_counter(&log, "RejectedSenders"), Some(1.0));
}

#[test]
fn a_stop_in_the_middle_of_a_raw_stream_still_records_every_block_the_dsp_processed() {
    let d = tempfile::tempdir().unwrap();
    let port = free_port();
    let log = d.path().join("out.log");
    let cfg = raw_i16_config(&format!("tcp://127.0.0.1:{port}"), &log);
    let gw = spawn(d.path(), &format!("{cfg}{}", record_section(d.path())));
    // 3 s at its own rate; the gateway is stopped about 1 s into it (the sender then fails
    // on the closed connection, and is reaped).
    let sender = Reaped(
        Command::new(venv_python())
            .arg(repo_path("tests/heads_gen.py"))
            .args([
                "raw-tcp",
                &format!("127.0.0.1:{port}"),
                "--seconds",
                "3",
                "--realtime",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for_log(d.path(), ": connected");
    std::thread::sleep(Duration::from_secs(1));
    let err = stop(d.path(), gw);
    drop(sender);
    // The summary comes after the stop has joined the DSP thread: "processed" is final, and
    // each of those blocks is in the recording (the recorder closed after the thread ended).
    let end = line_with(&err, "stream ended");
    let processed = number_before(end, "processed");
    assert!(processed >= 50, "{end}");
    let rec_line = line_with(&err, " vehicle frames in ");
    assert_eq!(number_before(rec_line, "records"), processed, "{rec_line}");
    assert_eq!(
        records_in(&d.path().join("replay/s.tldvrec")),
        processed,
        "{end}"
    );
    // The service loop stopped first: measurements still on their way to it are recorded but
    // not counted there, never the other way round.
    let done = line_with(&err, "done: ");
    assert!(number_before(done, "measurements") <= processed, "{done}");
    eprintln!("{end}\n{done}");
}

/// A gateway config reading serial lines from `tty` into the log `log`.
fn serial_config(tty: &Path, log: &Path) -> String {
    format!(
        "[input]\nsource = \"serial:{}?baud=115200\"\n[output]\ntarget = \"log:{}\"\n",
        tty.display(),
        log.display()
    )
}
