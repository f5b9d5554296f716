//! `tldv monitor --head SRC`: what an installer watches while aligning the laser head — per
//! beam the spectrum of the latest block, its peak frequency, SNR and line width.
//!
//! The figures shown are the display's own, from the power spectrum of the block (Hann
//! window, so a weak line is not buried under the sidelobes of the DC region): peak = the
//! strongest bin outside the two bins at DC (real: and Nyquist), refined by a parabola on the
//! log power; SNR = peak power over the median power of the spectrum (dB); line width = the
//! full width at half power of the peak, interpolated between bins (at least one bin). They
//! are for aligning, not the DSP's estimates on the bus. Doppler records (no samples) show
//! the head's frequency and SNR without a spectrum.
//!
//! Sources ([`HeadSource`]): `sim:NAME` (the built-in simulated head, real time), `file:REC`
//! (a recording, paced by its receive times), `udp://HOST:PORT` (records as datagrams), and
//! the heads of other makers: `wav:PATH`, `sigmf:PATH` (at their own rate), `serial:DEVICE`
//! (Doppler lines) and, with a `--config` of `input.format = "raw"`, a raw `tcp://` stream
//! or `file:`.

use crate::head::protocol::record::RecordKind;
use crate::head::protocol::{self, RecordView};
use num_complex::Complex;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::widgets::{Block, Borders, Paragraph, Sparkline};
use ratatui::Frame;
use rustfft::FftPlanner;
use thiserror::Error;

/// Errors of the head view.
#[derive(Debug, Error)]
pub enum HeadError {
    /// `--head` names no source this view reads.
    #[error(
        "head source {0:?}: expected sim:NAME, file:REC, udp://HOST:PORT, wav:PATH, sigmf:PATH, \
         serial:DEVICE?baud=N, or with a raw --config tcp://HOST:PORT"
    )]
    Source(String),
    /// The record does not decode.
    #[error("bad head record")]
    Record(#[source] protocol::ProtocolError),
}

/// Where head records come from.
#[derive(Debug, Clone, PartialEq)]
pub enum HeadSource {
    /// The simulated head running a scenario (name or TOML path).
    Sim(String),
    /// A recording file.
    File(String),
    /// Datagrams on a UDP address (`udp://:5555` binds 127.0.0.1).
    Udp(String),
    /// Any other input of the gateway: `wav:`, `sigmf:`, `serial:`, and with a raw
    /// `--config` `tcp://` and `file:` (see [`crate::app::config::InputSource::parse`]).
    Input(crate::app::config::InputSource),
}

impl HeadSource {
    /// Parse `sim:NAME`, `file:REC` or `udp://HOST:PORT`.
    pub fn parse(s: &str) -> Result<Self, HeadError> {
        if let Some(n) = s.strip_prefix("sim:").filter(|n| !n.is_empty()) {
            Ok(Self::Sim(n.into()))
        } else if let Some(p) = s.strip_prefix("file:").filter(|p| !p.is_empty()) {
            Ok(Self::File(p.into()))
        } else if let Some(a) = s.strip_prefix("udp://").filter(|a| !a.is_empty()) {
            let a = if a.starts_with(':') {
                format!("127.0.0.1{a}")
            } else {
                a.to_string()
            };
            Ok(Self::Udp(a))
        } else {
            crate::app::config::InputSource::parse(s)
                .map(Self::Input)
                .map_err(|_| HeadError::Source(s.into()))
        }
    }
}

/// One beam as shown.
#[derive(Debug, Clone, PartialEq)]
pub struct BeamView {
    /// Power spectrum in dB, low to high frequency (empty for Doppler records).
    pub spectrum_db: Vec<f64>,
    /// Frequency of the first and last spectrum bin, Hz.
    pub span_hz: (f64, f64),
    /// Peak frequency, Hz (of the sampled signal; for Doppler records the head's value).
    pub peak_hz: Option<f64>,
    /// SNR, dB.
    pub snr_db: Option<f64>,
    /// Full width at half power of the peak, Hz.
    pub line_width_hz: Option<f64>,
}

/// The latest block.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeadView {
    /// Per beam.
    pub beams: Vec<BeamView>,
    /// Records seen.
    pub records: u64,
    /// Records that did not decode.
    pub bad: u64,
    /// Sample rate of the latest block, Hz.
    pub fs_hz: f64,
    /// Samples per beam of the latest block.
    pub n: u32,
    /// The input ended.
    pub eof: bool,
}

/// Turns records into [`BeamView`]s; FFT plans are cached.
pub struct HeadAnalyser {
    planner: FftPlanner<f64>,
    buf: Vec<Complex<f64>>,
}

impl std::fmt::Debug for HeadAnalyser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HeadAnalyser").finish_non_exhaustive()
    }
}

impl Default for HeadAnalyser {
    fn default() -> Self {
        Self::new()
    }
}

fn hann(k: usize, n: usize) -> f64 {
    0.5 - 0.5 * (2.0 * std::f64::consts::PI * k as f64 / n as f64).cos()
}

/// Spectrum analysis of one block of `n` samples at `fs_hz` (complex or real).
fn analyse(power: &[f64], bin_hz: f64, first_hz: f64, guard: (usize, usize)) -> BeamView {
    let db: Vec<f64> = power.iter().map(|p| 10.0 * p.max(1e-30).log10()).collect();
    let (lo, hi) = (guard.0, power.len().saturating_sub(guard.1));
    let peak = (lo..hi).max_by(|&a, &b| power[a].total_cmp(&power[b]));
    let mut sorted = power.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    let span_hz = (
        first_hz,
        first_hz + bin_hz * (power.len().max(1) - 1) as f64,
    );
    let Some(k) = peak.filter(|&k| power[k] > 0.0 && median > 0.0) else {
        return BeamView {
            spectrum_db: db,
            span_hz,
            peak_hz: None,
            snr_db: None,
            line_width_hz: None,
        };
    };
    // Parabola through the log power of the peak and its neighbours.
    let delta = if k > 0 && k + 1 < power.len() {
        let (a, b, c) = (db[k - 1], db[k], db[k + 1]);
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    // Half-power crossings, linear interpolation between bins.
    let half = power[k] / 2.0;
    let cross = |step: isize| -> f64 {
        let mut j = k as isize;
        loop {
            let next = j + step;
            if next < 0 || next as usize >= power.len() {
                return (j - k as isize).unsigned_abs() as f64;
            }
            let (pj, pn) = (power[j as usize], power[next as usize]);
            if pn <= half {
                let frac = if pj > pn {
                    (pj - half) / (pj - pn)
                } else {
                    0.0
                };
                return (j - k as isize).unsigned_abs() as f64 + frac;
            }
            j = next;
        }
    };
    let width_bins = (cross(-1) + cross(1)).max(1.0);
    BeamView {
        spectrum_db: db,
        span_hz,
        peak_hz: Some(first_hz + (k as f64 + delta) * bin_hz),
        snr_db: Some(10.0 * (power[k] / median).log10()),
        line_width_hz: Some(width_bins * bin_hz),
    }
}

impl HeadAnalyser {
    /// A new analyser.
    pub fn new() -> Self {
        Self {
            planner: FftPlanner::new(),
            buf: Vec::new(),
        }
    }

    fn spectrum(&mut self, fs_hz: f64, complex: bool) -> BeamView {
        let n = self.buf.len();
        if n < 8 {
            return analyse(&[], 1.0, 0.0, (0, 0));
        }
        for (k, x) in self.buf.iter_mut().enumerate() {
            *x *= hann(k, n);
        }
        let fft = self.planner.plan_fft_forward(n);
        fft.process(&mut self.buf);
        let bin = fs_hz / n as f64;
        let p = |x: &Complex<f64>| x.norm_sqr();
        if complex {
            // −fs/2 … fs/2: the upper half first.
            let power: Vec<f64> = self.buf[n / 2..]
                .iter()
                .chain(&self.buf[..n / 2])
                .map(p)
                .collect();
            // Guard the two bins either side of DC (in the middle after the shift).
            let mut v = analyse(&power, bin, -fs_hz / 2.0, (0, 0));
            let dc = n / 2;
            if v.peak_hz.is_some_and(|f| (f / bin).abs() < 2.5) {
                let mut masked = power.clone();
                for m in masked.iter_mut().skip(dc - 2).take(5) {
                    *m = 0.0;
                }
                let again = analyse(&masked, bin, -fs_hz / 2.0, (0, 0));
                v.peak_hz = again.peak_hz;
                v.snr_db = again.snr_db;
                v.line_width_hz = again.line_width_hz;
            }
            v
        } else {
            let power: Vec<f64> = self.buf[..=n / 2].iter().map(p).collect();
            analyse(&power, bin, 0.0, (2, 2))
        }
    }

    /// The view of one record.
    pub fn record(&mut self, bytes: &[u8]) -> Result<(Vec<BeamView>, f64, u32), HeadError> {
        let r: RecordView<'_> = protocol::decode(bytes).map_err(HeadError::Record)?;
        let h = r.header;
        let mut out = Vec::new();
        if h.kind == RecordKind::Doppler {
            for b in r.doppler_beams() {
                out.push(BeamView {
                    spectrum_db: Vec::new(),
                    span_hz: (0.0, 0.0),
                    peak_hz: b.valid.then_some(b.frequency_hz),
                    // NaN: the source gives none (serial lines).
                    snr_db: b.snr_db.is_finite().then_some(f64::from(b.snr_db)),
                    line_width_hz: None,
                });
            }
            return Ok((out, h.sample_rate_hz, h.n));
        }
        for beam in 0..r.beam_count() {
            let Some(s) = r.samples(beam) else { continue };
            self.buf.clear();
            let complex = h.format.is_complex();
            if let Some(it) = s.complex() {
                self.buf
                    .extend(it.map(|c| Complex::new(f64::from(c.re), f64::from(c.im))));
            } else if let Some(it) = s.real() {
                self.buf.extend(it.map(|x| Complex::new(f64::from(x), 0.0)));
            }
            out.push(self.spectrum(h.sample_rate_hz, complex));
        }
        Ok((out, h.sample_rate_hz, h.n))
    }

    /// Update `view` with one record (a bad record is counted).
    pub fn update(&mut self, view: &mut HeadView, bytes: &[u8]) {
        view.records += 1;
        match self.record(bytes) {
            Ok((beams, fs, n)) => {
                view.beams = beams;
                view.fs_hz = fs;
                view.n = n;
            }
            Err(_) => view.bad += 1,
        }
    }
}

/// Max-pool `db` into `width` bars, as heights above the lowest bar (0.1 dB units).
pub fn bars(db: &[f64], width: usize) -> Vec<u64> {
    if db.is_empty() || width == 0 {
        return Vec::new();
    }
    let w = width.min(db.len());
    let pooled: Vec<f64> = (0..w)
        .map(|i| {
            let a = i * db.len() / w;
            let b = ((i + 1) * db.len() / w).max(a + 1);
            db[a..b].iter().copied().fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let floor = pooled.iter().copied().fold(f64::INFINITY, f64::min);
    pooled
        .iter()
        .map(|v| ((v - floor) * 10.0).round().max(0.0) as u64)
        .collect()
}

fn fmt_hz(f: Option<f64>) -> String {
    match f {
        None => "—".into(),
        Some(f) if f.abs() >= 1e6 => format!("{:.4} MHz", f / 1e6),
        Some(f) => format!("{:.2} kHz", f / 1e3),
    }
}

/// Draw the head view into `area`.
pub fn render(frame: &mut Frame<'_>, area: Rect, view: &HeadView, source: &str) {
    let n = view.beams.len().max(1);
    let mut cons = vec![Constraint::Ratio(1, n as u32); n];
    cons.push(Constraint::Length(1));
    let areas = Layout::vertical(cons).split(area);
    for (i, b) in view.beams.iter().enumerate() {
        let title = format!(
            " Beam {} · peak {} · SNR {} · line width {} ",
            i + 1,
            fmt_hz(b.peak_hz),
            b.snr_db.map_or("—".into(), |s| format!("{s:.1} dB")),
            fmt_hz(b.line_width_hz),
        );
        let block = Block::default().borders(Borders::ALL).title(title);
        let inner = block.inner(areas[i]);
        frame.render_widget(block, areas[i]);
        if b.spectrum_db.is_empty() {
            frame.render_widget(Paragraph::new("Doppler record: no spectrum"), inner);
            continue;
        }
        let [plot, axis] =
            Layout::vertical([Constraint::Min(1), Constraint::Length(1)]).areas(inner);
        let data = bars(&b.spectrum_db, usize::from(plot.width));
        frame.render_widget(
            Sparkline::default()
                .data(&data)
                .style(Style::default().fg(Color::Green)),
            plot,
        );
        let left = fmt_hz(Some(b.span_hz.0));
        let right = fmt_hz(Some(b.span_hz.1));
        let pad = usize::from(axis.width).saturating_sub(left.len() + right.len());
        frame.render_widget(
            Paragraph::new(format!("{left}{}{right}", " ".repeat(pad))),
            axis,
        );
    }
    let status = format!(
        "{source} · {} records ({} bad) · fs {} · N {}{} · q / Ctrl-C quits",
        view.records,
        view.bad,
        fmt_hz(Some(view.fs_hz)),
        view.n,
        if view.eof { " · end of input" } else { "" }
    );
    frame.render_widget(
        Paragraph::new(status).style(Style::default().fg(Color::Cyan)),
        areas[n],
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_complex_tone_peaks_at_its_frequency() {
        let (fs, n, f) = (10e6, 1024usize, 1.234e6);
        let mut a = HeadAnalyser::new();
        a.buf = (0..n)
            .map(|k| {
                let ph = 2.0 * std::f64::consts::PI * f * k as f64 / fs;
                Complex::new(ph.cos(), ph.sin())
            })
            .collect();
        let v = a.spectrum(fs, true);
        // Parabolic refinement on a Hann-windowed noiseless tone: within 0.1 bin (977 Hz).
        let bin = fs / n as f64;
        assert!(
            (v.peak_hz.unwrap() - f).abs() < 0.1 * bin,
            "{:?}",
            v.peak_hz
        );
        // Hann main lobe: half-power full width 1.44 bins; allow 1.0..2.0 bins.
        let w = v.line_width_hz.unwrap() / bin;
        assert!((1.0..2.0).contains(&w), "{w} bins");
        assert!(v.snr_db.unwrap() > 40.0);
        assert_eq!(v.spectrum_db.len(), n);
    }

    #[test]
    fn sources_parse() {
        assert_eq!(
            HeadSource::parse("sim:straight").unwrap(),
            HeadSource::Sim("straight".into())
        );
        assert_eq!(
            HeadSource::parse("udp://:5555").unwrap(),
            HeadSource::Udp("127.0.0.1:5555".into())
        );
        assert!(HeadSource::parse("http://x").is_err() && HeadSource::parse("sim:").is_err());
        assert!(matches!(
            HeadSource::parse("wav:x.wav").unwrap(),
            HeadSource::Input(crate::app::config::InputSource::Wav(_))
        ));
    }

    #[test]
    fn bars_pool_to_width() {
        let b = bars(&[0.0, 10.0, 0.0, 0.0, 3.0, 0.0], 3);
        assert_eq!(b, vec![100, 0, 30]);
    }
}
