//! Estimator configuration: what the head delivers (rate, block length, direction mode) and
//! how to estimate (window, interpolator, band, averaging, validity thresholds).

use serde::{Deserialize, Serialize};
use std::fmt;

use super::DspError;
use crate::head::sampling::SamplingMode;
use crate::head::sampling::Sign;

/// Window applied before the FFT used for the coarse peak search (and by the three-bin
/// interpolators that read FFT bins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Window {
    /// No window. Required by Aboutanios–Mulgrew, Quinn-2, Macleod and Jacobsen, whose
    /// formulas are derived for the rectangular (Dirichlet) kernel.
    #[default]
    Rectangular,
    /// Hann window (−31 dB side lobes). Only with [`EstimatorKind::Parabolic`].
    Hann,
    /// 4-term Blackman–Harris (−92 dB side lobes). Only with [`EstimatorKind::Parabolic`].
    BlackmanHarris,
}

impl Window {
    /// Window coefficient `n` of `len` (periodic form, as used for spectral analysis).
    pub fn coefficient(self, n: usize, len: usize) -> f64 {
        let x = 2.0 * std::f64::consts::PI * n as f64 / len as f64;
        match self {
            Window::Rectangular => 1.0,
            Window::Hann => 0.5 - 0.5 * x.cos(),
            Window::BlackmanHarris => {
                0.35875 - 0.48829 * x.cos() + 0.14128 * (2.0 * x).cos() - 0.01168 * (3.0 * x).cos()
            }
        }
    }
}

/// For people, as in the TOML: `rectangular`, `hann`, `blackman-harris`.
impl fmt::Display for Window {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Window::Rectangular => "rectangular",
            Window::Hann => "hann",
            Window::BlackmanHarris => "blackman-harris",
        })
    }
}

/// Sub-bin interpolator refining the coarse FFT peak.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum EstimatorKind {
    /// Aboutanios–Mulgrew iterative interpolation on the DTFT at ±½ bin (default), seeded
    /// with Jacobsen's estimate from the FFT bins, with a fit of the negative-frequency
    /// image and DC for real input.
    AboutaniosMulgrew {
        /// AM steps after the seed (1 reaches the bound from the Jacobsen seed, see
        /// docs/performance.md; 1..=8 accepted).
        iterations: u8,
    },
    /// Quinn's second estimator on three FFT bins.
    Quinn2,
    /// Macleod's three-bin estimator.
    Macleod,
    /// Jacobsen's three-bin estimator with Candan's bias correction.
    Jacobsen,
    /// Parabola through the log-magnitudes of three bins (any window).
    Parabolic,
}

impl Default for EstimatorKind {
    fn default() -> Self {
        EstimatorKind::AboutaniosMulgrew { iterations: 1 }
    }
}

impl EstimatorKind {
    /// Every estimator, in the order the benchmark tables list them.
    pub const ALL: [EstimatorKind; 6] = [
        EstimatorKind::AboutaniosMulgrew { iterations: 1 },
        EstimatorKind::AboutaniosMulgrew { iterations: 2 },
        EstimatorKind::Quinn2,
        EstimatorKind::Macleod,
        EstimatorKind::Jacobsen,
        EstimatorKind::Parabolic,
    ];

    /// Short kebab-case name, as accepted by the CLI.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::AboutaniosMulgrew { .. } => "aboutanios-mulgrew",
            EstimatorKind::Quinn2 => "quinn2",
            EstimatorKind::Macleod => "macleod",
            EstimatorKind::Jacobsen => "jacobsen",
            EstimatorKind::Parabolic => "parabolic",
        }
    }

    /// Parse a CLI name (`aboutanios-mulgrew`/`am`, `quinn2`, `macleod`, `jacobsen`,
    /// `parabolic`).
    pub fn from_name(s: &str) -> Result<Self, DspError> {
        Ok(match s {
            "aboutanios-mulgrew" | "am" => EstimatorKind::default(),
            "quinn2" => EstimatorKind::Quinn2,
            "macleod" => EstimatorKind::Macleod,
            "jacobsen" => EstimatorKind::Jacobsen,
            "parabolic" => EstimatorKind::Parabolic,
            other => {
                return Err(DspError::Config {
                    field: "estimator",
                    message: format!(
                        "unknown estimator {other:?}; expected aboutanios-mulgrew, quinn2, \
                         macleod, jacobsen or parabolic"
                    ),
                })
            }
        })
    }
}

/// For people: the kebab-case name, with the iterations of Aboutanios–Mulgrew
/// (`aboutanios-mulgrew (1 iteration)`).
impl fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())?;
        match *self {
            EstimatorKind::AboutaniosMulgrew { iterations: 1 } => f.write_str(" (1 iteration)"),
            EstimatorKind::AboutaniosMulgrew { iterations } => {
                write!(f, " ({iterations} iterations)")
            }
            _ => Ok(()),
        }
    }
}

/// Configuration of one beam's estimator. TOML/JSON via serde; unknown keys are rejected.
///
/// ```toml
/// fs_hz = 10e6
/// n = 1024
/// window = "rectangular"
/// estimator = { aboutanios-mulgrew = { iterations = 1 } }
/// direction = { real-shift = { shift_hz = 2.5e6 } }
/// band_hz = [0.3e6, 4.7e6]
/// averaging_blocks = 1
/// min_block_snr_db = 18.0
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Sample rate in Hz (> 0).
    pub fs_hz: f64,
    /// Block length N in samples (complex pairs for I/Q), even, 16..=65536.
    pub n: usize,
    /// FFT window for the coarse search.
    pub window: Window,
    /// Sub-bin interpolator.
    pub estimator: EstimatorKind,
    /// Search band of the *spectral peak* in Hz, as seen in the sampled signal: signed within
    /// (−fs/2, fs/2) for I/Q, within (0, fs/2) for real input (the shift is subtracted after
    /// the search). `None`: for I/Q the whole circle −fs/2 .. fs/2 without edges (a line at
    /// ±fs/2 is measured across the wrap and reported in [−fs/2, fs/2)); for real input the
    /// band less 2 bins at DC and at Nyquist. ([`Self::effective_band_hz`] keeps the 2-bin
    /// guard for I/Q too: it is the range `tldv design` calls unambiguous.)
    pub band_hz: Option<(f64, f64)>,
    /// How the head samples (the TOML key is `direction`, as it has always been).
    pub direction: SamplingMode,
    /// Real unsigned only: the sign given to the estimate (the service sets it per beam from
    /// `input.sign_pattern`; not read from TOML).
    #[serde(skip)]
    pub assumed_sign: Sign,
    /// K: blocks of N whose power spectra are averaged for one estimate (1..=64). One call
    /// of an `estimate_*` method takes K·N samples.
    pub averaging_blocks: usize,
    /// Minimum detection SNR in dB, N·K·SNR (the peak-to-noise ratio of the averaged
    /// spectrum, with SNR as in the CRLB formulas). Below it the peak search is unreliable
    /// (outliers set in near 16–18 dB), so the block is `LowSnr`.
    pub min_block_snr_db: f64,
    /// Magnitude (in input units, i16 counts or f32 value) at or above which a sample counts
    /// as clipped. 32767 flags i16 full scale.
    pub clip_level: f64,
    /// Largest fraction of clipped samples tolerated in a block (0 ≤ x < 1).
    pub max_clipped_fraction: f64,
    /// Each block of N is cut into this many segments (2..=64, dividing N); if the energy of
    /// one segment falls below `dropout_ratio` × the mean segment energy, the block is a
    /// dropout (signal lost, beam blocked or stuck ADC). A loss is caught for sure when it
    /// covers a whole segment, i.e. lasts ≥ 2·N/segments samples wherever it falls.
    pub dropout_segments: usize,
    /// See `dropout_segments` (0 ≤ x < 1; 0 disables the check).
    pub dropout_ratio: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            fs_hz: 10e6,
            n: 1024,
            window: Window::default(),
            estimator: EstimatorKind::default(),
            band_hz: None,
            direction: SamplingMode::default(),
            assumed_sign: Sign::Positive,
            averaging_blocks: 1,
            min_block_snr_db: 18.0,
            clip_level: 32767.0,
            max_clipped_fraction: 0.001,
            dropout_segments: 8,
            dropout_ratio: 0.1,
        }
    }
}

fn bad(field: &'static str, message: impl fmt::Display) -> DspError {
    DspError::Config {
        field,
        message: message.to_string(),
    }
}

impl EstimatorConfig {
    /// Bin spacing fs/N in Hz.
    pub fn bin_hz(&self) -> f64 {
        self.fs_hz / self.n as f64
    }

    /// The search band actually used (explicit or default), in Hz of the sampled signal.
    pub fn effective_band_hz(&self) -> (f64, f64) {
        if let Some(b) = self.band_hz {
            return b;
        }
        let guard = 2.0 * self.bin_hz();
        let half = self.fs_hz / 2.0;
        if self.direction.is_real() {
            (guard, half - guard)
        } else {
            (-half + guard, half - guard)
        }
    }

    /// Check every field; the error names the field and says what is accepted.
    pub fn validate(&self) -> Result<(), DspError> {
        if !(self.fs_hz.is_finite() && self.fs_hz > 0.0) {
            return Err(bad("fs_hz", format!("must be > 0 Hz, got {}", self.fs_hz)));
        }
        if !(16..=65536).contains(&self.n) || !self.n.is_multiple_of(2) {
            return Err(bad(
                "n",
                format!("must be even and within 16..=65536, got {}", self.n),
            ));
        }
        if !(1..=64).contains(&self.averaging_blocks) {
            return Err(bad(
                "averaging_blocks",
                format!("must be within 1..=64, got {}", self.averaging_blocks),
            ));
        }
        match self.estimator {
            EstimatorKind::AboutaniosMulgrew { iterations } if !(1..=8).contains(&iterations) => {
                return Err(bad(
                    "estimator",
                    format!("aboutanios-mulgrew iterations must be 1..=8, got {iterations}"),
                ))
            }
            EstimatorKind::Parabolic => {}
            k if self.window != Window::Rectangular => {
                return Err(bad(
                    "window",
                    format!(
                        "{:?} window is only supported with the parabolic estimator; {} assumes \
                         a rectangular window",
                        self.window,
                        k.name()
                    ),
                ))
            }
            _ => {}
        }
        let half = self.fs_hz / 2.0;
        if let SamplingMode::RealShift { shift_hz } = self.direction {
            if !(shift_hz.is_finite() && shift_hz > 0.0 && shift_hz < half) {
                return Err(bad(
                    "direction.shift_hz",
                    format!("must be within (0, fs/2 = {half} Hz), got {shift_hz}"),
                ));
            }
        }
        let (lo, hi) = self.effective_band_hz();
        let (min_ok, what) = if self.direction.is_real() {
            (0.0, "(0, fs/2)")
        } else {
            (-half, "(-fs/2, fs/2)")
        };
        if !(lo.is_finite() && hi.is_finite() && lo > min_ok && hi < half) {
            return Err(bad(
                "band_hz",
                format!("[{lo}, {hi}] Hz must lie within {what} = ({min_ok}, {half}) Hz"),
            ));
        }
        if hi - lo < 4.0 * self.bin_hz() {
            return Err(bad(
                "band_hz",
                format!(
                    "[{lo}, {hi}] Hz is narrower than 4 bins ({} Hz each)",
                    self.bin_hz()
                ),
            ));
        }
        if !self.min_block_snr_db.is_finite() {
            return Err(bad("min_block_snr_db", "must be a finite number of dB"));
        }
        if !(self.clip_level.is_finite() && self.clip_level > 0.0) {
            return Err(bad(
                "clip_level",
                format!("must be > 0, got {}", self.clip_level),
            ));
        }
        if !(0.0..1.0).contains(&self.max_clipped_fraction) {
            return Err(bad(
                "max_clipped_fraction",
                format!("must be within [0, 1), got {}", self.max_clipped_fraction),
            ));
        }
        if !(2..=64).contains(&self.dropout_segments)
            || !self.n.is_multiple_of(self.dropout_segments)
        {
            return Err(bad(
                "dropout_segments",
                format!(
                    "must be within 2..=64 and divide n = {}, got {}",
                    self.n, self.dropout_segments
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.dropout_ratio) {
            return Err(bad(
                "dropout_ratio",
                format!("must be within [0, 1), got {}", self.dropout_ratio),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, Deserialize)]
    struct W {
        direction: SamplingMode,
    }

    fn parse(v: &str) -> Result<SamplingMode, String> {
        toml::from_str::<W>(&format!("direction = {v}"))
            .map(|w| w.direction)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn direction_accepts_strings_and_tables_and_names_mistakes() {
        assert_eq!(parse("\"iq\""), Ok(SamplingMode::Iq));
        assert_eq!(parse("\"real-unsigned\""), Ok(SamplingMode::RealUnsigned));
        assert_eq!(
            parse("{ real-unsigned = { assumed_sign = \"negative\" } }"),
            Ok(SamplingMode::RealUnsigned)
        );
        assert_eq!(
            parse("{ real-shift = { shift_hz = 2.5e6 } }"),
            Ok(SamplingMode::RealShift { shift_hz: 2.5e6 })
        );
        let e = parse("\"real-shift\"").unwrap_err();
        assert!(e.contains("shift_hz"), "{e}");
        let e = parse("\"IQ\"").unwrap_err();
        assert!(e.contains("IQ") && e.contains("real-unsigned"), "{e}");
        let e = parse("{ real-shift = { shift_khz = 2500 } }").unwrap_err();
        assert!(e.contains("shift_khz"), "{e}");
        let e = parse("{ real-unsigned = { assumed_sign = \"up\" } }").unwrap_err();
        assert!(e.contains("up"), "{e}");
        // What serde writes back reads the same.
        for d in [
            SamplingMode::Iq,
            SamplingMode::RealUnsigned,
            SamplingMode::RealShift { shift_hz: 2.5e6 },
        ] {
            let text = toml::to_string(&W { direction: d }).unwrap();
            let back: W = toml::from_str(&text).unwrap();
            assert_eq!(back.direction, d, "{text}");
        }
    }
}
