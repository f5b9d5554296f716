//! `tldv monitor`: the screen (ratatui TestBackend text) shows per message the decoded values
//! with units, invalid ones marked, E2E and cycle counts; the head view shows each beam's peak
//! at the simulated Doppler; without a terminal `tldv monitor - < log` and
//! `tldv monitor --head file:REC` print the view once and exit 0.

use crate::common::{assert_ok, tldv_ok, tldv_with_stdin};
use ratatui::backend::TestBackend;
use ratatui::Terminal;
use tldv::bus::candump::parse_line;
use tldv::codec::Database;
use tldv::signals::DEFAULT_DBC;
use tldv::tools::monitor::head::{HeadAnalyser, HeadView};
use tldv::tools::monitor::{view, MonitorState};

const LOG: &str = "(1700000000.000000) vcan0 300#8510D20400000000
(1700000000.010000) vcan0 300#8510D20400000000
(1700000000.050000) vcan0 300#8510D20500000000
(1700000000.060000) vcan0 123#DEADBEEF
";

fn screen(state: &MonitorState, w: u16, h: u16) -> String {
    let mut term = Terminal::new(TestBackend::new(w, h)).unwrap();
    term.draw(|f| view::render(f, f.area(), state, state.newest, "stdin"))
        .unwrap();
    view::buffer_text(term.backend().buffer()).join("\n")
}

#[test]
fn the_screen_shows_values_units_invalid_marks_and_counters() {
    let mut m = MonitorState::new(Database::from_dbc_str(DEFAULT_DBC).unwrap());
    for (k, l) in LOG.lines().enumerate() {
        m.process(&parse_line(l, k + 1).unwrap());
    }
    let s = screen(&m, 160, 12);
    for want in [
        "Message",
        "Rate/s",
        "Age s",
        "E2E",
        "Cycle",
        "TLDV_Velocity",
        "0x300",
        // The CRC-error frame is the latest: Vx raw 0x05D2 = 14.90 m/s; VyValid = 0 marks Vy.
        "Vx=14.90 m/s",
        "Vy=0.00 m/s!",
        "crc_error crc1 cnt1",
        "<unknown>",
        "data DEADBEEF",
        "4 frames · 2 messages",
    ] {
        assert!(s.contains(want), "{want:?} not on the screen:\n{s}");
    }
    // Rate: three frames within the last second; age of TLDV_Velocity 0.010 s at the newest.
    let row = s.lines().find(|l| l.starts_with("TLDV_Velocity")).unwrap();
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(&cols[1..5], ["0x300", "3", "0.010", "crc_error"], "{row}");
    // A narrow screen wraps the signals onto more lines instead of cutting them.
    let narrow = screen(&m, 100, 20);
    assert!(narrow.contains("Vz=0.000 m/s"), "{narrow}");
}

#[test]
fn head_view_peaks_at_the_simulated_doppler() {
    let scenario = tldv::sim::Scenario::load(
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/scenarios/straight.toml"
        )
        .as_ref(),
    )
    .unwrap();
    let mut sim = tldv::sim::Simulator::new(&scenario).unwrap();
    let mut buf = Vec::new();
    let truth = sim.next_record(&mut buf).unwrap().unwrap();
    let mut a = HeadAnalyser::new();
    let mut v = HeadView::default();
    a.update(&mut v, &buf);
    assert_eq!((v.records, v.bad, v.beams.len()), (1, 0, 3));
    let bin = v.fs_hz / f64::from(v.n);
    for (b, f) in v.beams.iter().zip(truth.doppler()) {
        // N·SNR = 30 dB and a 0.7 % speckle line (≈ 18 kHz at 2.6 MHz, half a bin of 39 kHz):
        // the strongest bin is the tone's, refined to within 2 bins.
        assert!(
            (b.peak_hz.unwrap() - f).abs() < 2.0 * bin,
            "{:?} vs {f}",
            b.peak_hz
        );
        assert!(b.snr_db.unwrap() > 10.0 && b.line_width_hz.unwrap() >= bin);
    }
    let mut term = Terminal::new(TestBackend::new(120, 31)).unwrap();
    term.draw(|f| tldv::tools::monitor::head::render(f, f.area(), &v, "sim:straight"))
        .unwrap();
    let s = view::buffer_text(term.backend().buffer()).join("\n");
    for want in [
        "Beam 1 · peak -2.6",
        "Beam 2 · peak 2.6",
        "Beam 3",
        "SNR",
        "line width",
        "fs 40.0000 MHz",
    ] {
        assert!(s.contains(want), "{want:?} not on the screen:\n{s}");
    }
}

#[test]
fn without_a_terminal_monitor_prints_once_and_exits_0_at_eof() {
    let out = tldv_with_stdin(&["monitor", "-"], format!("{LOG}garbage line\n").as_bytes());
    assert_ok(&out, "tldv monitor -");
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("Vx=14.90 m/s") && s.contains("end of input"),
        "{s}"
    );
    assert!(s.contains("4 frames · 2 messages · 1 bad lines"), "{s}");

    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("r.tldvrec");
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/scenarios/straight.toml"
    );
    tldv_ok(&[
        "simulate",
        "--scenario",
        scenario,
        "--duration",
        "0.05",
        "--out",
        rec.to_str().unwrap(),
    ]);
    let o = tldv_ok(&["monitor", "--head", &format!("file:{}", rec.display())]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        s.contains("Beam 3 · peak") && s.contains("50 records (0 bad)"),
        "{s}"
    );

    // Every 5th record with one payload byte flipped (its CRC no longer matches): all 10
    // count as bad (reported "50 records (0 bad)" before: only the newest was checked).
    let bad = dir.path().join("bad.tldvrec");
    {
        use tldv::head::protocol::recording::{RecordingReader, RecordingWriter};
        let mut r = RecordingReader::new(std::fs::File::open(&rec).unwrap()).unwrap();
        let info = r.info().clone();
        let mut w = RecordingWriter::new(std::fs::File::create(&bad).unwrap(), &info).unwrap();
        let mut k = 0;
        while let Some((t, bytes)) = r.next_raw().unwrap() {
            let mut b = bytes.to_vec();
            if k % 5 == 0 {
                let mid = b.len() / 2;
                b[mid] ^= 0x55;
            }
            w.write(t, &b).unwrap();
            k += 1;
        }
        w.finish().unwrap();
    }
    let o = tldv_ok(&["monitor", "--head", &format!("file:{}", bad.display())]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("50 records (10 bad)"), "{s}");
}

/// `tldv monitor -` reads on past a line that is not UTF-8 (it stopped there, "end of
/// input" after the frames before it) and counts it as a bad line.
#[test]
fn monitor_reads_past_a_non_utf8_line() {
    let mut input = Vec::new();
    let mut lines = LOG.lines();
    input.extend_from_slice(format!("{}\n", lines.next().unwrap()).as_bytes());
    input.extend_from_slice(b"\xff\xfe\x80 not text\n");
    for l in lines {
        input.extend_from_slice(format!("{l}\n").as_bytes());
    }
    let out = tldv_with_stdin(&["monitor", "-"], &input);
    assert_ok(&out, "tldv monitor - (a non-UTF-8 line)");
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("4 frames · 2 messages · 1 bad lines"), "{s}");
}
