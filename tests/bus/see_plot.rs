//! `tldv plot` draws what it says: the figure of the built-in drive has its panels (titles in
//! the SVG), each panel has ink and its first line colour in its own band of the PNG, the PNG
//! has the size the layout gives; bad windows and unknown signals are clear errors; a
//! recording is plotted through the offline pipeline.

use crate::common::assert_ok;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tldv::codec::Database;
use tldv::signals::DEFAULT_DBC;
use tldv::tools::decoded_log::DecodedLog;
use tldv::tools::drive_plot::{
    build_figure, figure_size, render_rgb, render_svg, PlotOptions, PALETTE,
};

const TLDV: &str = env!("CARGO_BIN_EXE_tldv");

fn tldv(args: &[&str]) -> Output {
    Command::new(TLDV).args(args).output().expect("spawn tldv")
}

/// `tldv plot INPUT --out OUT`, which must succeed.
fn plot(input: &Path, out: &Path) {
    let out = tldv(&[
        "plot",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_ok(&out, "tldv plot");
}

fn drive_log(dir: &Path) -> PathBuf {
    let out = tldv(&["run", "--pace", "fast", "--log-level", "warn"]);
    assert_ok(&out, "tldv run --pace fast");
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
    // The built-in DBC carries per-beam line width (TLDV_Quality page 4) but the built-in
    // drive has no reference points: that panel is absent.
    assert_eq!(
        titles,
        [
            "Speed and velocity",
            "Slip angle",
            "Pitch (bump) angle",
            "SNR per beam",
            "Line width per beam",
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
    assert_eq!(
        (w, h),
        (1400, 60 + 230 * 6),
        "six panels of 230 px under a 60 px title"
    );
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
    plot(&log_path, &png);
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
    assert_ok(&out, "tldv plot --signals");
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
    assert_ok(&o, "tldv simulate --out");
    let png = dir.path().join("rec.png");
    plot(&rec, &png);
    let (w, h) = png_size(&png);
    assert_eq!(w, 1400);
    assert!(
        h >= 60 + 230 * 4,
        "at least speed, slip, pitch, SNR/distance: {h} px"
    );
}

/// The built-in DBC plus a multiplexed variant of the reference points, `TLDV_RefPointMux`
/// (paged by `RefPointIndex`,
/// `RefSlipAngle` on every page, `RefValid`; the page signals `RefAge0/1` tell the decoder
/// which pages exist) and a per-beam line width on a new message.
fn extended_dbc() -> String {
    let extra = "BO_ 790 TLDV_RefPointMux: 8 TLDV
 SG_ RefPointIndex M : 0|4@1+ (1,0) [0|15] \"\" VEHICLE
 SG_ RefValid : 4|1@1+ (1,0) [0|1] \"\" VEHICLE
 SG_ RefSlipAngle : 16|16@1- (0.01,0) [-180|180] \"deg\" VEHICLE
 SG_ RefAge0 m0 : 32|8@1+ (1,0) [0|255] \"ms\" VEHICLE
 SG_ RefAge1 m1 : 32|8@1+ (1,0) [0|255] \"ms\" VEHICLE

BO_ 791 TLDV_LineWidth: 8 TLDV
 SG_ Beam1LineWidth : 0|16@1+ (10,0) [0|655350] \"Hz\" VEHICLE
 SG_ Beam2LineWidth : 16|16@1+ (10,0) [0|655350] \"Hz\" VEHICLE

";
    let at = DEFAULT_DBC.find("CM_ ").unwrap();
    format!("{}{extra}{}", &DEFAULT_DBC[..at], &DEFAULT_DBC[at..])
}

#[test]
fn reference_points_and_line_width_get_their_panels() {
    use tldv::bus::candump::{IfaceName, LogRecord};
    use tldv::bus::Timestamp;
    let db = Database::from_dbc_str(&extended_dbc()).unwrap();
    let rp = db.message_by_name("TLDV_RefPointMux").unwrap();
    let lw = db.message_by_name("TLDV_LineWidth").unwrap();
    let set = |m: &tldv::codec::MessagePlan, data: &mut [u8], name: &str, v: f64| {
        m.signals[m.signal_index(name).unwrap()]
            .encode(data, v)
            .unwrap();
    };
    let mut recs = Vec::new();
    for k in 0..40u32 {
        let t = Timestamp {
            secs: 100,
            micros: k * 10_000,
        };
        let iface = IfaceName::new("vcan0").unwrap();
        for idx in 0..2u32 {
            let mut f = rp.new_frame();
            let d = f.data_mut();
            set(rp, d, "RefPointIndex", f64::from(idx));
            // Point 1 invalid for the second half: a violet stretch, a gap in its line.
            set(
                rp,
                d,
                "RefValid",
                if idx == 1 && k >= 20 { 0.0 } else { 1.0 },
            );
            set(rp, d, "RefSlipAngle", f64::from(idx) + 0.01 * f64::from(k));
            recs.push(LogRecord { t, iface, frame: f });
        }
        let mut f = lw.new_frame();
        set(lw, f.data_mut(), "Beam1LineWidth", 18_000.0);
        set(lw, f.data_mut(), "Beam2LineWidth", 19_000.0);
        recs.push(LogRecord { t, iface, frame: f });
    }
    let log = DecodedLog::from_records(&recs, db).unwrap();
    let fig = build_figure(&log, &PlotOptions::default()).unwrap();
    let titles: Vec<&str> = fig.panels.iter().map(|p| p.title.as_str()).collect();
    assert_eq!(titles, ["Slip angle", "Line width per beam"]);
    let slip = &fig.panels[0];
    let labels: Vec<&str> = slip.series.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(labels, ["RefSlipAngle [0]", "RefSlipAngle [1]"]);
    // Point 1's samples from k = 20 on are invalid: not drawn, and shaded from 0.20 s to the
    // end (0.39 s), exactly (times are multiples of 10 ms).
    let bad = slip.series[1]
        .points
        .iter()
        .filter(|p| p.1.is_none())
        .count();
    assert_eq!(bad, 20);
    assert_eq!(slip.invalid, vec![(0.2, 0.39)]);
    assert_eq!(fig.panels[1].unit, "Hz");
    assert_eq!(fig.panels[1].series.len(), 2);
    let svg = render_svg(&fig).unwrap();
    assert!(svg.contains("RefSlipAngle [1]") && svg.contains("Line width per beam (Hz)"));
}
