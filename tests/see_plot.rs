//! `tldv plot` draws what it says: the figure of the built-in drive has its panels (titles in
//! the SVG), each panel has ink and its first line colour in its own band of the PNG, the PNG
//! has the size the layout gives; bad windows and unknown signals are clear errors; a
//! recording is plotted through the offline pipeline.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tldv::codec::Database;
use tldv::decoded_log::DecodedLog;
use tldv::drive_plot::{build_figure, figure_size, render_rgb, render_svg, PlotOptions, PALETTE};
use tldv::signals::DEFAULT_DBC;

const TLDV: &str = env!("CARGO_BIN_EXE_tldv");

fn tldv(args: &[&str]) -> Output {
    Command::new(TLDV).args(args).output().expect("spawn tldv")
}

fn drive_log(dir: &Path) -> PathBuf {
    let out = tldv(&["run", "--pace", "fast", "--log-level", "warn"]);
    assert!(out.status.success());
    let p = dir.join("drive.log");
    std::fs::write(&p, &out.stdout).unwrap();
    p
}

fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(&b[1..4], b"PNG");
    let be = |at: usize| u32::from_be_bytes(b[at..at + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn every_panel_of_the_drive_is_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let log_path = drive_log(dir.path());
    let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let log = DecodedLog::read(
        std::io::BufReader::new(std::fs::File::open(&log_path).unwrap()),
        db,
    )
    .unwrap();
    let fig = build_figure(&log, &PlotOptions::default()).unwrap();
    let titles: Vec<&str> = fig.panels.iter().map(|p| p.title.as_str()).collect();
    // The built-in DBC has no line-width or reference-point signal: those panels are absent.
    assert_eq!(
        titles,
        [
            "Speed and velocity",
            "Slip angle",
            "Pitch (bump) angle",
            "SNR per beam",
            "Distance"
        ]
    );
    assert_eq!(fig.panels[3].series.len(), 3, "one SNR line per beam");
    let svg = render_svg(&fig).unwrap();
    for t in &titles {
        assert!(svg.contains(t), "panel title {t} not in the SVG");
    }
    for unit in ["(m/s)", "(deg)", "(dB)", "(m)"] {
        assert!(svg.contains(unit), "unit {unit} not in the SVG");
    }
    let (w, h) = figure_size(&fig);
    assert_eq!((w, h), (1400, 60 + 230 * 5));
    let rgb = render_rgb(&fig).unwrap();
    for (i, p) in fig.panels.iter().enumerate() {
        let (y0, y1) = (60 + 230 * i as u32, 60 + 230 * (i as u32 + 1));
        let mut ink = 0usize;
        let mut line = 0usize;
        let c = PALETTE[0];
        for y in y0..y1 {
            for x in 0..w {
                let k = 3 * (y * w + x) as usize;
                let px = (rgb[k], rgb[k + 1], rgb[k + 2]);
                ink += usize::from(px != (255, 255, 255));
                line += usize::from(px == (c.0, c.1, c.2));
            }
        }
        let area = (w * 230) as usize;
        // Not blank (axes, labels, lines: well over 1 % of the band) and the panel's first
        // series drawn in its colour (a 2-px line over the width: ≥ 1000 pixels).
        assert!(ink * 100 > area, "{}: only {ink} non-white pixels", p.title);
        assert!(
            line >= 1000,
            "{}: {line} pixels of its first line colour",
            p.title
        );
    }
    // The CLI writes a PNG of that size.
    let png = dir.path().join("drive.png");
    let out = tldv(&[
        "plot",
        log_path.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(png_size(&png), (w, h));
}

#[test]
fn signals_window_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let log = drive_log(dir.path());
    let log = log.to_str().unwrap();
    let svg = dir.path().join("two.svg");
    let out = tldv(&[
        "plot",
        log,
        "--signals",
        "Vx,InputAge",
        "--from",
        "1",
        "--to",
        "2",
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("Vx (m/s)") && text.contains("InputAge (ms)"));
    assert!(!text.contains("Distance"));
    let err = |args: &[&str]| {
        let o = tldv(args);
        assert!(!o.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let out = dir.path().join("x.png");
    let out = out.to_str().unwrap();
    assert!(err(&["plot", log, "--signals", "Vx,NoSuch", "--out", out]).contains("\"NoSuch\""));
    assert!(err(&["plot", log, "--from", "3", "--to", "1", "--out", out]).contains("not before"));
    assert!(err(&["plot", log, "--from", "99", "--out", out]).contains("after the end"));
    assert!(err(&["plot", log, "--out", "x.jpg"]).contains(".png or .svg"));
}

#[test]
fn a_recording_is_plotted_through_the_offline_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("short.tldvrec");
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/scenarios/straight.toml"
    );
    let o = tldv(&[
        "simulate",
        "--scenario",
        scenario,
        "--out",
        rec.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = dir.path().join("rec.png");
    let o = tldv(&[
        "plot",
        rec.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (w, h) = png_size(&png);
    assert_eq!(w, 1400);
    assert!(
        h >= 60 + 230 * 4,
        "at least speed, slip, pitch, SNR/distance: {h} px"
    );
}
