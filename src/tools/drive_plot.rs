//! `tldv plot`: a quick-look figure of a drive from a decoded candump log, one panel per
//! quantity on a shared time axis (s since the first frame), drawn with plotters as PNG or
//! SVG.
//!
//! Default panels, each drawn only when the log carries one of its signals (found by name in
//! the DBC, so messages added later join without code):
//!
//! | panel            | signals                                                           |
//! |------------------|-------------------------------------------------------------------|
//! | Speed, vx, vy    | `Speed`, `Vx`, `Vy`                                               |
//! | Slip angle       | `SlipAngle`, `RefSlipAngle` (one line per reference point)        |
//! | Pitch angle      | `PitchAngle`                                                      |
//! | SNR per beam     | `Beam<N>Snr` (else any `…Snr…` signal in dB)                      |
//! | Line width       | any signal whose name contains `LineWidth` / `Line_Width`         |
//! | Distance         | `Distance`                                                        |
//!
//! `--signals A,B` draws one panel per named signal instead. A signal of a multiplexed
//! message that is on every page (`RefSlipAngle` of `TLDV_RefPoint`, paged by its reference
//! point) gets one line per multiplexer value, labelled `RefSlipAngle [1]`.
//!
//! Shading, on every panel: the sensor state (`State` of the log, by its `VAL_` names:
//! degraded yellow, no_signal orange, fault red, init grey; ok unshaded) and, in violet,
//! stretches where a panel's signal is invalid (its validity flag is 0, see
//! [`crate::tools::decoded_log::validity_flag`], or it holds the NA raw value). Invalid samples are
//! not drawn: lines break there.

use crate::codec::MuxRole;
use crate::signals::names;
use crate::tools::decoded_log::DecodedLog;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Errors of `tldv plot`.
#[derive(Debug, Error)]
pub enum DrivePlotError {
    /// `--signals` names a signal no frame of the log carries.
    #[error("no frame of the log carries signal {0:?} (names are case-sensitive, as in the DBC)")]
    NoSuchSignal(String),
    /// None of the default panels' signals are in the log.
    #[error("nothing to plot: the log has none of Speed, Vx, Vy, SlipAngle, PitchAngle, Beam<N>Snr, Distance (use --signals)")]
    NothingToPlot,
    /// A bad `--from`/`--to`.
    #[error("bad time window: {0}")]
    Window(String),
    /// The output name ends neither in .png nor in .svg.
    #[error("{0}: the output must end in .png or .svg")]
    Extension(PathBuf),
    /// plotters failed to draw or write the file.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
}

/// What to plot.
#[derive(Debug, Clone, Default)]
pub struct PlotOptions {
    /// One panel per signal named here instead of the default panels.
    pub signals: Option<Vec<String>>,
    /// Start of the window, s since the first frame.
    pub from: Option<f64>,
    /// End of the window, s since the first frame.
    pub to: Option<f64>,
    /// Figure title (e.g. the log's file name).
    pub title: String,
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// `(t, value)`; `None` where the sample is invalid (the line breaks).
    pub points: Vec<(f64, Option<f64>)>,
}

/// One panel.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Panel title.
    pub title: String,
    /// Y-axis unit (from the DBC).
    pub unit: String,
    /// Lines.
    pub series: Vec<Series>,
    /// Time stretches `[from, to)` where a signal of the panel is invalid.
    pub invalid: Vec<(f64, f64)>,
}

/// Sensor states for shading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateShade {
    /// Starting up.
    Init,
    /// Degraded.
    Degraded,
    /// No signal.
    NoSignal,
    /// Fault.
    Fault,
    /// A state value the shading does not know.
    Other,
}

impl StateShade {
    fn color(self) -> RGBAColor {
        match self {
            Self::Init => RGBColor(150, 150, 150).mix(0.25),
            Self::Degraded => RGBColor(255, 210, 0).mix(0.25),
            Self::NoSignal => RGBColor(255, 140, 0).mix(0.3),
            Self::Fault => RGBColor(230, 0, 0).mix(0.25),
            Self::Other => RGBColor(120, 120, 200).mix(0.2),
        }
    }
}

const INVALID: RGBColor = RGBColor(140, 60, 200);

/// A whole figure, ready to draw.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Title line.
    pub title: String,
    /// Panels, top to bottom.
    pub panels: Vec<Panel>,
    /// Time window drawn.
    pub window: (f64, f64),
    /// Sensor-state stretches `[from, to)` other than ok.
    pub states: Vec<(f64, f64, StateShade)>,
}

/// Merge sorted time points flagged bad into stretches: a bad sample spans to the next
/// sample of the same series.
fn stretches(samples: &[(f64, bool)], end: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (k, &(t, bad)) in samples.iter().enumerate() {
        if !bad {
            continue;
        }
        let next = samples.get(k + 1).map_or(end, |s| s.0);
        match out.last_mut() {
            Some(last) if last.1 >= t => last.1 = last.1.max(next),
            _ => out.push((t, next)),
        }
    }
    out
}

fn merge(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if last.1 >= a => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// Lines of one signal, its unit and its invalid stretches.
type SignalLines = (Vec<Series>, String, Vec<(f64, f64)>);

/// Series (one per multiplexer value where the signal is on every page) of signal `name`,
/// with its unit and invalid stretches; `None` when no frame carries it.
fn signal_series(log: &DecodedLog, name: &str, window: (f64, f64)) -> Option<SignalLines> {
    let (ti, si) = log.find_signal(name)?;
    let t = &log.tables[ti];
    let plan = &t.plan.signals[si];
    let paged = plan.mux == MuxRole::Plain && t.plan.multiplexor.is_some();
    let mut keys: Vec<Option<u64>> = Vec::new();
    for row in 0..t.len() {
        let key = if paged { t.mux[row] } else { None };
        if t.raw[si][row].is_some() && !keys.contains(&key) {
            keys.push(key);
        }
    }
    keys.sort();
    let split = keys.len() > 1;
    let mut series = Vec::new();
    let mut invalid = Vec::new();
    for key in keys {
        let mut points = Vec::new();
        let mut flags = Vec::new();
        for row in 0..t.len() {
            let k = if paged { t.mux[row] } else { None };
            if k != key || t.raw[si][row].is_none() {
                continue;
            }
            let time = t.t[row];
            let v = t
                .value(si, row)
                .filter(|_| t.flagged_valid(si, row) != Some(false));
            flags.push((time, v.is_none()));
            if time >= window.0 && time <= window.1 {
                points.push((time, v));
            }
        }
        invalid.extend(stretches(&flags, log.duration()));
        let label = match (split, key) {
            (true, Some(k)) => format!("{name} [{k}]"),
            _ => name.to_string(),
        };
        series.push(Series { label, points });
    }
    Some((series, plan.unit.clone(), invalid))
}

fn panel(log: &DecodedLog, title: &str, names: &[String], window: (f64, f64)) -> Option<Panel> {
    let mut p = Panel {
        title: title.to_string(),
        unit: String::new(),
        series: Vec::new(),
        invalid: Vec::new(),
    };
    for n in names {
        if let Some((s, unit, inv)) = signal_series(log, n, window) {
            if p.unit.is_empty() {
                p.unit = unit;
            }
            p.series.extend(s);
            p.invalid.extend(inv);
        }
    }
    p.invalid = merge(p.invalid);
    (!p.series.is_empty()).then_some(p)
}

/// Signal names of the log's tables matching `pred`, in DBC order, without repeats.
fn names_where(log: &DecodedLog, pred: impl Fn(&crate::codec::SignalPlan) -> bool) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for t in &log.tables {
        for s in &t.plan.signals {
            if pred(s) && !v.contains(&s.name) {
                v.push(s.name.clone());
            }
        }
    }
    v
}

fn is_beam_snr(name: &str) -> bool {
    name.strip_prefix("Beam")
        .and_then(|r| r.strip_suffix("Snr"))
        .is_some_and(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()))
}

fn state_stretches(log: &DecodedLog, end: f64) -> Vec<(f64, f64, StateShade)> {
    let Some((ti, si)) = log.find_signal(names::STATE) else {
        return Vec::new();
    };
    let t = &log.tables[ti];
    let plan = &t.plan.signals[si];
    let mut out: Vec<(f64, f64, StateShade)> = Vec::new();
    let rows: Vec<usize> = (0..t.len()).filter(|&r| t.raw[si][r].is_some()).collect();
    for (k, &r) in rows.iter().enumerate() {
        let Some(raw) = t.raw[si][r] else { continue };
        let shade = match plan.choice(raw) {
            Some("ok") => continue,
            Some("init") => StateShade::Init,
            Some("degraded") => StateShade::Degraded,
            Some("no_signal") => StateShade::NoSignal,
            Some("fault") => StateShade::Fault,
            _ => StateShade::Other,
        };
        let from = t.t[r];
        let to = rows.get(k + 1).map_or(end, |&n| t.t[n]);
        match out.last_mut() {
            Some(last) if last.2 == shade && last.1 >= from => last.1 = to,
            _ => out.push((from, to, shade)),
        }
    }
    out
}

/// Build the figure of `log`.
pub fn build_figure(log: &DecodedLog, opts: &PlotOptions) -> Result<Figure, DrivePlotError> {
    let end = log.duration();
    if end < 0.0 {
        // Not a window problem: said as what it is (it read "--from 0 s is after the end of
        // the log (-28.920 s)" with no --from given).
        return Err(DrivePlotError::Window(format!(
            "the log's time stamps go backwards (its last frame is {:.3} s before its \
             first): plot needs a log in time order",
            -end
        )));
    }
    let from = opts.from.unwrap_or(0.0);
    let to = opts.to.unwrap_or(end);
    if !from.is_finite() || !to.is_finite() || from < 0.0 {
        return Err(DrivePlotError::Window(format!(
            "--from {from} --to {to}: times are finite seconds ≥ 0 since the first frame"
        )));
    }
    if from > end {
        return Err(DrivePlotError::Window(format!(
            "--from {from} s is after the end of the log ({end:.3} s)"
        )));
    }
    if to <= from {
        return Err(DrivePlotError::Window(format!(
            "--from {from} s is not before --to {to} s (the log spans 0 … {end:.3} s)"
        )));
    }
    let window = (from, to);
    let panels = match &opts.signals {
        Some(list) => list
            .iter()
            .map(|n| {
                let units = log
                    .find_signal(n)
                    .map(|(ti, si)| log.tables[ti].plan.signals[si].unit.clone());
                panel(log, n, std::slice::from_ref(n), window)
                    .ok_or_else(|| DrivePlotError::NoSuchSignal(n.clone()))
                    .map(|mut p| {
                        p.unit = units.unwrap_or_default();
                        p
                    })
            })
            .collect::<Result<Vec<_>, _>>()?,
        None => {
            let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
            let mut snr = names_where(log, |p| is_beam_snr(&p.name));
            if snr.is_empty() {
                snr = names_where(log, |p| p.unit == "dB" && p.name.contains("Snr"));
            }
            let width = names_where(log, |p| {
                let n = p.name.to_ascii_lowercase();
                n.contains("linewidth") || n.contains("line_width")
            });
            let specs: Vec<(&str, Vec<String>)> = vec![
                (
                    "Speed and velocity",
                    s(&[names::SPEED, names::VX, names::VY]),
                ),
                ("Slip angle", s(&[names::SLIP_ANGLE, names::REF_SLIP_ANGLE])),
                ("Pitch (bump) angle", s(&[names::PITCH_ANGLE])),
                ("SNR per beam", snr),
                ("Line width per beam", width),
                ("Distance", s(&[names::DISTANCE])),
            ];
            let v: Vec<Panel> = specs
                .iter()
                .filter_map(|(title, names)| panel(log, title, names, window))
                .collect();
            if v.is_empty() {
                return Err(DrivePlotError::NothingToPlot);
            }
            v
        }
    };
    Ok(Figure {
        title: opts.title.clone(),
        panels,
        window,
        states: state_stretches(log, end),
    })
}

/// Pixel size of a figure: 1400 wide, 60 for the title, 230 per panel.
pub fn figure_size(f: &Figure) -> (u32, u32) {
    (1400, 60 + 230 * f.panels.len() as u32)
}

fn y_range(p: &Panel, window: (f64, f64)) -> (f64, f64) {
    let vals = p
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(t, _)| *t >= window.0 && *t <= window.1)
        .filter_map(|(_, v)| *v);
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = (hi - lo).max(1e-3 * hi.abs().max(1.0));
    (lo - 0.08 * span, hi + 0.08 * span)
}

/// Line colours, in series order.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    fig: &Figure,
    p: &Panel,
) -> Result<(), String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let (y0, y1) = y_range(p, fig.window);
    let unit = if p.unit.is_empty() {
        String::new()
    } else {
        format!(" ({})", p.unit)
    };
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{}{unit}", p.title), ("sans-serif", 18))
        .margin_left(12)
        .margin_right(24)
        .margin_top(4)
        .x_label_area_size(32)
        .y_label_area_size(80)
        .build_cartesian_2d(fig.window.0..fig.window.1, y0..y1)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("time since start (s)")
        .y_desc(if p.unit.is_empty() { "-" } else { &p.unit })
        .x_labels(12)
        .y_labels(6)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|x| e(&x))?;
    let clip = |a: f64, b: f64| (a.max(fig.window.0), b.min(fig.window.1));
    for &(a, b, shade) in &fig.states {
        let (a, b) = clip(a, b);
        if a < b {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, y0), (b, y1)],
                    shade.color().filled(),
                )))
                .map_err(|x| e(&x))?;
        }
    }
    for &(a, b) in &p.invalid {
        let (a, b) = clip(a, b);
        if a < b {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, y0), (b, y1)],
                    INVALID.mix(0.18).filled(),
                )))
                .map_err(|x| e(&x))?;
        }
    }
    for (i, s) in p.series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        // With several lines the first is drawn wider, under the others: Speed stays
        // visible around Vx.
        let width = if i == 0 && p.series.len() > 1 { 4 } else { 2 };
        let mut labelled = false;
        // Contiguous valid runs, each its own line.
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut flush = |run: &mut Vec<(f64, f64)>, labelled: &mut bool| -> Result<(), String> {
            if run.is_empty() {
                return Ok(());
            }
            let series = chart
                .draw_series(LineSeries::new(run.drain(..), color.stroke_width(width)))
                .map_err(|x| e(&x))?;
            if !*labelled {
                series.label(s.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width))
                });
                *labelled = true;
            }
            Ok(())
        };
        for &(t, v) in &s.points {
            match v {
                Some(v) => run.push((t, v)),
                None => flush(&mut run, &mut labelled)?,
            }
        }
        flush(&mut run, &mut labelled)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))
}

/// Draw `fig` on `root`.
pub fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> Result<(), String> {
    root.fill(&WHITE).map_err(|x| x.to_string())?;
    let (top, body) = root.split_vertically(60);
    top.draw_text(
        &fig.title,
        &("sans-serif", 22).into_font().color(&BLACK),
        (16, 8),
    )
    .map_err(|x| x.to_string())?;
    let legend = "shading: init grey, degraded yellow, no signal orange, fault red (State); \
                  violet: a signal of the panel is invalid (validity flag 0 or NA)";
    top.draw_text(
        legend,
        &("sans-serif", 15).into_font().color(&RGBColor(80, 80, 80)),
        (16, 36),
    )
    .map_err(|x| x.to_string())?;
    let areas = body.split_evenly((fig.panels.len(), 1));
    for (area, p) in areas.iter().zip(&fig.panels) {
        draw_panel(area, fig, p)?;
    }
    root.present().map_err(|x| x.to_string())
}

/// Render `fig` to `path` (`.png` or `.svg`).
pub fn write_figure(fig: &Figure, path: &Path) -> Result<(), DrivePlotError> {
    let size = figure_size(fig);
    let err = |message: String| DrivePlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    let ext = path.extension().and_then(|e| e.to_str());
    if matches!(ext, Some("png" | "svg")) {
        // Create the file first, so that a directory that cannot be written is said as the
        // OS says it, not as plotters' `ImageError(IoError(Os { .. }))`.
        std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    }
    match ext {
        Some("png") => draw(BitMapBackend::new(path, size).into_drawing_area(), fig).map_err(err),
        Some("svg") => draw(SVGBackend::new(path, size).into_drawing_area(), fig).map_err(err),
        _ => Err(DrivePlotError::Extension(path.to_path_buf())),
    }
}

/// Render `fig` into an RGB buffer (`figure_size` pixels, 3 bytes each), for tests.
pub fn render_rgb(fig: &Figure) -> Result<Vec<u8>, String> {
    let (w, h) = figure_size(fig);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area(),
        fig,
    )?;
    Ok(buf)
}

/// Render `fig` as SVG text, for tests.
pub fn render_svg(fig: &Figure) -> Result<String, String> {
    let mut s = String::new();
    draw(
        SVGBackend::with_string(&mut s, figure_size(fig)).into_drawing_area(),
        fig,
    )?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_samples_become_stretches_to_the_next_sample() {
        let s = [
            (0.0, false),
            (1.0, true),
            (2.0, true),
            (3.0, false),
            (4.0, true),
        ];
        assert_eq!(stretches(&s, 5.0), vec![(1.0, 3.0), (4.0, 5.0)]);
        assert_eq!(
            merge(vec![(3.0, 4.0), (0.0, 1.0), (0.5, 2.0)]),
            vec![(0.0, 2.0), (3.0, 4.0)]
        );
    }

    #[test]
    fn beam_snr_names() {
        assert!(is_beam_snr("Beam1Snr") && is_beam_snr("Beam12Snr"));
        assert!(
            !is_beam_snr("BeamSnr") && !is_beam_snr("Doppler1_Snr") && !is_beam_snr("Beam1Snrx")
        );
    }
}
