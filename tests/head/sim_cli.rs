//! `tldv simulate` end to end: recording + truth, Doppler CSV, UDP, and bad scenarios.

use crate::common::{self, tldv};
use std::fs::File;
use std::io::BufReader;
use tldv::head::protocol::csv::{CsvReader, CsvRow};
use tldv::head::protocol::recording::RecordingReader;
use tldv::head::protocol::{decode, RecordKind};
use tldv::sim::truth;

fn scenario_path(name: &str) -> String {
    common::scenario_path(name).display().to_string()
}

fn simulate(args: &[&str]) -> std::process::Output {
    tldv(&[&["simulate"], args].concat())
}

/// `tldv simulate --scenario config/scenarios/<name>.toml ARGS`, which must succeed.
fn simulate_ok(name: &str, args: &[&str]) -> std::process::Output {
    let scenario = scenario_path(name);
    common::tldv_ok(&[&["simulate", "--scenario", &scenario], args].concat())
}

#[test]
fn writes_a_recording_with_truth() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.tldvrec");
    simulate_ok(
        "cornering",
        &["--out", rec.to_str().unwrap(), "--count", "25"],
    );
    let truths = truth::read_all(BufReader::new(
        File::open(dir.path().join("s.tldvrec.truth.csv")).unwrap(),
    ))
    .unwrap();
    assert_eq!(truths.len(), 25);
    let mut r = RecordingReader::new(BufReader::new(File::open(&rec).unwrap())).unwrap();
    assert!(r.info().creator.contains("cornering.toml"));
    let mut k = 0;
    while let Some((recv, v)) = r.next_record().unwrap() {
        assert_eq!(v.header.kind, RecordKind::RealSamples);
        assert_eq!(v.header.sequence, truths[k].sequence);
        assert!(
            recv > v.header.timestamp_ns,
            "received after the block was taken"
        );
        k += 1;
    }
    assert_eq!(k, 25);
}

#[test]
fn csv_output_follows_truth() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("d.csv");
    let tr = dir.path().join("t.csv");
    simulate_ok(
        "straight",
        &[
            "--csv",
            csv.to_str().unwrap(),
            "--truth",
            tr.to_str().unwrap(),
            "--duration",
            "0.2",
        ],
    );
    let truths = truth::read_all(BufReader::new(File::open(&tr).unwrap())).unwrap();
    assert_eq!(truths.len(), 200);
    let mut r = CsvReader::new(BufReader::new(File::open(&csv).unwrap())).unwrap();
    let mut row = CsvRow {
        t_s: 0.0,
        freqs_hz: Vec::new(),
    };
    let mut k = 0;
    while r.read_row(&mut row).unwrap() {
        let t = &truths[k];
        assert!((row.t_s - t.t_s).abs() < 1e-9);
        for (f, (ft, on)) in row.freqs_hz.iter().zip(t.doppler().iter().zip(t.signal())) {
            match f {
                // Simulated error is at the CRLB: σ ≈ 0.48 kHz at the nominal 0 dB (N = 1024,
                // fs = 40 MHz), up to ≈ 2.4 kHz in a fade at the N·SNR = 16 dB validity floor;
                // 15 kHz is 6 σ of the worst case. A one-block misalignment would also be
                // caught where the speed changes by 2.6 kHz per block only at ~1σ, so the
                // time column is checked separately above.
                Some(f) => assert!((f - ft).abs() < 15e3, "{f} vs {ft}"),
                None => assert!(!on, "empty cell only in a dropout"),
            }
        }
        k += 1;
    }
    assert_eq!(k, 200);
}

#[test]
fn streams_over_udp() {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let addr = sock.local_addr().unwrap().to_string();
    let child =
        std::thread::spawn(move || simulate_ok("standstill", &["--udp", &addr, "--count", "5"]));
    let mut buf = vec![0u8; 70_000];
    for k in 0..5 {
        let n = sock.recv(&mut buf).unwrap();
        let v = decode(&buf[..n]).unwrap();
        assert_eq!(v.header.sequence, k);
        assert_eq!(v.header.kind, RecordKind::RealSamples);
    }
    child.join().expect("tldv simulate --udp succeeds");
}

#[test]
fn bad_scenario_names_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(scenario_path("standstill")).unwrap();
    std::fs::write(
        &p,
        text.replace("fs_hz = 10.0e6", "fs_hz = 10.0e6\nfs_hzz = 1"),
    )
    .unwrap();
    let out = simulate(&["--scenario", p.to_str().unwrap(), "--out", "/dev/null"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("fs_hzz"), "{err}");

    let out = simulate(&["--scenario", &scenario_path("standstill")]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to do"));

    // An override that pushes the scenario out of range is reported with the file.
    let out = simulate(&[
        "--scenario",
        &scenario_path("standstill"),
        "--duration=-1",
        "--out",
        "/dev/null",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("duration_s"), "{err}");
}

#[test]
fn framed_output_is_the_stream_form() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("s.framed");
    simulate_ok("bumpy", &["--framed", f.to_str().unwrap(), "--count", "4"]);
    let mut r = BufReader::new(File::open(&f).unwrap());
    let mut buf = Vec::new();
    let mut k = 0;
    while tldv::head::protocol::stream::read_framed(&mut r, &mut buf).unwrap() {
        let v = decode(&buf).unwrap();
        assert_eq!(v.header.sequence, k);
        assert_eq!(v.header.n, 1024);
        k += 1;
    }
    assert_eq!(k, 4);
}
