//! [`BeamEstimator`]: one beam's block of samples → one [`Estimate`].
//!
//! All buffers and the FFT plan are created in [`BeamEstimator::new`]; the `estimate_*`
//! methods only read the input and write into those buffers (no allocation per block).

use nalgebra::{Matrix3, Vector3};
use num_complex::{Complex, Complex64};
use rustfft::{Fft, FftPlanner};
use std::f64::consts::PI;
use std::fmt;
use std::sync::Arc;

use super::config::{EstimatorConfig, EstimatorKind, Window};
use super::dtft::{dirichlet, padded_len, Dtft, L as DTFT_ROW};
use super::fft::RealFft;
use super::interp::{crlb_var_hz2, jacobsen, three_bin_offset};
use super::line::{self, KAPPA};
use super::simd::{Isa, Kernel, LANES};
use super::DspError;
use crate::head::sampling::SamplingMode;

/// A line at least this wide (FWHM, bins, smoothed over the last blocks) is treated as a
/// broadened line: gated on its integrated power and estimated at its power centroid.
pub const WIDE_LINE_BINS: f64 = 1.0;

/// Smoothed line width (bins) from which the frequency of a block may come from the phase
/// steps between its segments weighted for the walk ([`line::gls_offset`]).
pub const GLS_MIN_BINS: f64 = 0.05;

/// The walk-weighted offset replaces the interpolated or centroid frequency only within
/// this many of the latter's σ of it (at least 1 bin): farther, one of them has failed (a
/// phase step wrapped, or a wrong line).
pub const GLS_GUARD_SIGMAS: f64 = 4.0;

/// Smoothing of the line width across blocks: exponential, weight 1/`WIDTH_BLOCKS` per
/// block (the surface and the optics change slowly; one block's width is noisy).
const WIDTH_BLOCKS: f64 = 16.0;

/// Why a block gave no frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Invalid {
    /// Detection SNR (dB, N·K·SNR) below the configured minimum.
    LowSnr {
        /// Estimated detection SNR in dB.
        block_snr_db: f64,
        /// Configured minimum in dB.
        min_db: f64,
    },
    /// The interpolated peak lies outside the search band.
    OutsideBand {
        /// Interpolated peak frequency in Hz of the sampled signal.
        peak_hz: f64,
    },
    /// The strongest bin is the first or last bin of the search band: the true peak may lie
    /// outside it.
    AtBandEdge {
        /// Frequency of that bin in Hz of the sampled signal.
        bin_hz: f64,
    },
    /// Too many samples at or beyond the clip level.
    Clipped {
        /// Number of clipped samples in the block.
        count: usize,
    },
    /// One segment of a block lost its signal (energy far below the block's mean), or the
    /// block is all constant.
    Dropout {
        /// Lowest segment energy over mean segment energy.
        ratio: f64,
    },
    /// A NaN or infinite input sample, or a non-finite intermediate result.
    NotANumber,
    /// The input slice does not hold K·N samples (2·K·N values for interleaved I/Q).
    WrongLength {
        /// Values received.
        got: usize,
        /// Values expected.
        expected: usize,
    },
}

impl Invalid {
    /// Short machine-readable name (`low-snr`, `outside-band`, ...).
    pub fn code(&self) -> &'static str {
        match self {
            Invalid::LowSnr { .. } => "low-snr",
            Invalid::OutsideBand { .. } => "outside-band",
            Invalid::AtBandEdge { .. } => "at-band-edge",
            Invalid::Clipped { .. } => "clipped",
            Invalid::Dropout { .. } => "dropout",
            Invalid::NotANumber => "not-a-number",
            Invalid::WrongLength { .. } => "wrong-length",
        }
    }
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Invalid::LowSnr {
                block_snr_db,
                min_db,
            } => write!(f, "low SNR: {block_snr_db:.1} dB < {min_db:.1} dB"),
            Invalid::OutsideBand { peak_hz } => {
                write!(f, "peak at {peak_hz:.1} Hz is outside the search band")
            }
            Invalid::AtBandEdge { bin_hz } => {
                write!(
                    f,
                    "peak at the band edge ({bin_hz:.1} Hz): true peak may be outside"
                )
            }
            Invalid::Clipped { count } => write!(f, "clipped: {count} samples at full scale"),
            Invalid::Dropout { ratio } => {
                write!(
                    f,
                    "signal dropout: a segment holds {ratio:.3} of the mean energy"
                )
            }
            Invalid::NotANumber => write!(f, "NaN or infinite sample or result"),
            Invalid::WrongLength { got, expected } => {
                write!(f, "wrong block length: {got} values, expected {expected}")
            }
        }
    }
}

/// Result of one block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Signed Doppler frequency in Hz, or why there is none.
    pub result: Result<f64, Invalid>,
    /// Estimated per-sample SNR in dB, as in the CRLB formulas: ρ = A²/σ² for I/Q,
    /// η = A²/(2σ²) for real samples. `None` when the block was rejected before the FFT.
    pub snr_db: Option<f64>,
    /// Detection SNR in dB: 10·log10(K·N·ρ) for I/Q, 10·log10(K·N·η/2) for real (the
    /// peak-to-noise power ratio of the averaged spectrum), compared with `min_block_snr_db`.
    pub block_snr_db: Option<f64>,
    /// Interpolated peak frequency in Hz of the sampled signal (before shift / sign).
    pub peak_hz: Option<f64>,
    /// True when the sign of `result` is assumed (`SamplingMode::RealUnsigned`).
    pub sign_assumed: bool,
    /// Standard deviation of the frequency in Hz: the CRLB at the estimated SNR (the
    /// interpolators reach it within ~1–15 %, see docs/performance.md) plus the scatter a
    /// broadened line adds, `KAPPA · Γ` bins² for a line width Γ (bins) smoothed over the
    /// last blocks when it is significant ([`BeamEstimator::line_width_hz`]); for σ
    /// propagation.
    pub sigma_hz: Option<f64>,
    /// This block's line width (Lorentzian FWHM, Hz) from the phase walk of the samples,
    /// never negative: noise scatters the raw estimate about the true width, below 0 for a
    /// pure tone, and a negative width is that noise, not a measurement, so it is reported
    /// as 0. The width smoothed over blocks ([`BeamEstimator::line_width_hz`], the one σ
    /// uses) is fed the unclamped values, so that its average stays unbiased.
    pub line_width_hz: Option<f64>,
    /// Detection SNR in dB of the line's power integrated over its width (same convention
    /// as `block_snr_db`, which is the power at the fitted tone only). The validity gate uses
    /// this one for lines wider than `WIDE_LINE_BINS`.
    pub line_snr_db: Option<f64>,
}

impl Estimate {
    fn rejected(why: Invalid, sign_assumed: bool) -> Self {
        Estimate {
            result: Err(why),
            snr_db: None,
            block_snr_db: None,
            peak_hz: None,
            sign_assumed,
            sigma_hz: None,
            line_width_hz: None,
            line_snr_db: None,
        }
    }
}

/// An input sample type (i16 ADC counts or f32).
pub trait Sample: Copy {
    /// The sample as f32.
    fn to_f32(self) -> f32;
}
impl Sample for i16 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
}
impl Sample for f32 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
}
/// A little-endian i16 as it lies in a record's bytes (`bytes.as_chunks::<2>()`), so a
/// record's samples load with no decode pass of their own.
impl Sample for [u8; 2] {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        f32::from(i16::from_le_bytes(self))
    }
}
/// A little-endian f32 as it lies in a record's bytes (`bytes.as_chunks::<4>()`).
impl Sample for [u8; 4] {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        f32::from_le_bytes(self)
    }
}

enum Plan {
    Real(Arc<RealFft>),
    Complex(Arc<dyn Fft<f32>>),
}

impl Plan {
    /// Whether both are the same plan object (shared through one [`FftPlans`]).
    #[cfg(test)]
    fn same(&self, other: &Plan) -> bool {
        match (self, other) {
            (Plan::Real(a), Plan::Real(b)) => Arc::ptr_eq(a, b),
            (Plan::Complex(a), Plan::Complex(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

/// FFT planners shared by the estimators of several beams: each size is planned once and
/// every estimator of that size uses the same plan.
pub struct FftPlans {
    complex: FftPlanner<f32>,
    /// Real FFTs planned so far, by size.
    real: Vec<(usize, Arc<RealFft>)>,
}

impl Default for FftPlans {
    fn default() -> Self {
        FftPlans {
            complex: FftPlanner::new(),
            real: Vec::new(),
        }
    }
}

impl FftPlans {
    /// The real FFT of `n` samples, planned on first use.
    fn real(&mut self, n: usize) -> Arc<RealFft> {
        if let Some((_, p)) = self.real.iter().find(|(m, _)| *m == n) {
            return Arc::clone(p);
        }
        let p = Arc::new(RealFft::new(n, &mut self.complex));
        self.real.push((n, Arc::clone(&p)));
        p
    }
}

impl fmt::Debug for FftPlans {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("FftPlans")
    }
}

/// Time-domain statistics of one sub-block gathered while loading it.
#[derive(Debug, Clone, Copy, Default)]
struct BlockStats {
    energy: f64,
    sum: f64,
}

/// Σ|x|², Σx (real input only, else 0) and the count of clipped values of one dropout
/// segment, from [`load_stats`].
#[derive(Debug, Clone, Copy, Default)]
struct SegStats {
    energy: f64,
    sum: f64,
    clipped: usize,
}

/// Fine estimate of one sub-block.
#[derive(Debug, Clone, Copy)]
struct Fine {
    /// Frequency in bins (signed for I/Q).
    nu: f64,
    /// |a|²: squared complex amplitude of the e^{jωn} component.
    amp2: f64,
    /// Noise variance per sample (total complex variance for I/Q).
    noise: f64,
    /// Where the DTFT was last evaluated (bins): the demodulation frequency of its row sums.
    nu_dtft: f64,
}

/// Estimator for one beam: FFT planned once, all scratch owned and reused.
pub struct BeamEstimator {
    cfg: EstimatorConfig,
    plan: Plan,
    /// Window coefficients (length N).
    window: Vec<f32>,
    /// K sub-blocks of time samples as f32, each `S·padded_len(N)` values with a zero tail:
    /// real samples (S = 1) or interleaved I, Q (S = 2), as the DTFT kernel reads them.
    time: Vec<f32>,
    /// Values per sample: 1 (real) or 2 (I/Q).
    s: usize,
    /// FFT input of a windowed block (the samples times the window, as the FFT's complex
    /// values: pairs of real samples, or I/Q); empty for the rectangular window, whose FFT
    /// reads the samples in `time` where they lie.
    fft_in: Vec<Complex<f32>>,
    /// K spectra, `spec_len` bins each.
    spectra: Vec<Complex<f32>>,
    fft_scratch: Vec<Complex<f32>>,
    /// Averaged power over the band bins `band_bins.0 ..= band_bins.1`.
    power: Vec<f32>,
    stats: Vec<BlockStats>,
    /// Per sub-block and dropout segment (`dropout_segments` of each), its Σ|x|², Σx and
    /// clipped values, gathered by the pass that loads the samples ([`Load`]).
    segs: Vec<SegStats>,
    /// Scratch of the iterator inputs: their values are collected here, then loaded as a
    /// slice is.
    iter_buf: Vec<f32>,
    dtft: Dtft,
    /// Search band in signed bins (inclusive).
    band_bins: (i64, i64),
    /// Search band in Hz.
    band_hz: (f64, f64),
    /// The band is the whole circle of an I/Q spectrum (−fs/2 .. fs/2, no `band_hz` set): it
    /// has no edges, a line near ±fs/2 is measured across the wrap, and the frequency is
    /// reported wrapped into [−fs/2, fs/2) — beyond that, `crate::ambiguity` tracks it.
    circular: bool,
    spec_len: usize,
    pad: usize,
    /// Smoothed line width (bins) and its noise variance (bins²), over recent blocks.
    width: WidthTrack,
    /// e^{jπ/(2N)}: half a bin's phase step over the Dirichlet kernel's N (see
    /// [`RealKernels`]).
    half_bin_n: Complex64,
    isa: Isa,
}

/// Smoothed line width and the variance of that smoothed value: a running mean over the
/// first `WIDTH_BLOCKS` blocks, exponential after.
#[derive(Debug, Clone, Copy, Default)]
struct WidthTrack {
    mean: f64,
    /// Smoothed per-block noise variance of the width estimate (bins²).
    block_var: f64,
    /// Blocks seen (saturating).
    count: u32,
}

impl WidthTrack {
    /// Add one block's width `g` (bins) with noise variance `var`; returns the width to
    /// credit in σ (see [`WidthTrack::credited`]).
    fn push(&mut self, g: f64, var: f64) -> f64 {
        if !g.is_finite() || !var.is_finite() {
            return self.credited();
        }
        // One block's width is heavy-tailed (a noise burst can wrap a segment's phase):
        // clip it to 4σ about the mean, σ from its noise and from a line's own scatter
        // (≈ 0.45 Γ per block, measured for 0.1–2 bins).
        let g = if self.count > 0 {
            let sd = (self.block_var + (0.45 * self.mean.max(0.0)).powi(2)).sqrt();
            g.clamp(self.mean - 4.0 * sd, self.mean + 4.0 * sd)
        } else {
            g
        };
        self.count = self.count.saturating_add(1);
        let a = (1.0 / f64::from(self.count)).max(1.0 / WIDTH_BLOCKS);
        self.mean += a * (g - self.mean);
        self.block_var += a * (var - self.block_var);
        self.credited()
    }

    /// The smoothed width less 4σ of its noise, at least 0.
    fn credited(&self) -> f64 {
        // Variance of the mean: 1/count of the per-block one while it is a running mean,
        // a/(2−a) once it is exponential with weight a.
        let a = 1.0 / WIDTH_BLOCKS;
        let c = f64::from(self.count);
        let factor = if c < WIDTH_BLOCKS {
            1.0 / c
        } else {
            a / (2.0 - a)
        };
        // Soft threshold at 4σ of the mean's noise: a pure tone's noise is never credited,
        // a real line loses only 4σ (≈ 0.02 bin at per-sample SNR 0 dB, N = 1024).
        if self.count > 0 {
            (self.mean - 4.0 * (self.block_var * factor).sqrt()).max(0.0)
        } else {
            0.0
        }
    }
}

impl fmt::Debug for BeamEstimator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BeamEstimator")
            .field("cfg", &self.cfg)
            .field("band_bins", &self.band_bins)
            .finish_non_exhaustive()
    }
}

impl BeamEstimator {
    /// Validate `cfg`, plan the FFT and allocate every buffer the estimator will use.
    pub fn new(cfg: &EstimatorConfig) -> Result<Self, DspError> {
        Self::with_plans(cfg, &mut FftPlans::default())
    }

    /// [`BeamEstimator::new`] with the FFT plan taken from (and cached in) `plans`: the
    /// estimators of all beams share one plan and its twiddle tables.
    pub(crate) fn with_plans(
        cfg: &EstimatorConfig,
        plans: &mut FftPlans,
    ) -> Result<Self, DspError> {
        cfg.validate()?;
        let n = cfg.n;
        let k = cfg.averaging_blocks;
        let iq = !cfg.direction.is_real();
        let (plan, spec_len, scratch_len) = if iq {
            let p = plans.complex.plan_fft_forward(n);
            let s = p.get_immutable_scratch_len();
            (Plan::Complex(p), n, s)
        } else {
            let p = plans.real(n);
            let s = p.scratch_len();
            (Plan::Real(p), n / 2 + 1, s)
        };
        let bin = cfg.bin_hz();
        let circular = iq && cfg.band_hz.is_none();
        let (band_hz, band_bins) = if circular {
            let half = n as i64 / 2;
            ((-cfg.fs_hz / 2.0, cfg.fs_hz / 2.0), (-half, half - 1))
        } else {
            let b = cfg.effective_band_hz();
            (b, ((b.0 / bin).ceil() as i64, (b.1 / bin).floor() as i64))
        };
        if band_bins.1 - band_bins.0 < 2 {
            return Err(DspError::Config {
                field: "band_hz",
                message: format!("[{}, {}] Hz holds fewer than 3 bins", band_hz.0, band_hz.1),
            });
        }
        let pad = padded_len(n);
        let window = (0..n)
            .map(|i| cfg.window.coefficient(i, n) as f32)
            .collect();
        Ok(BeamEstimator {
            cfg: cfg.clone(),
            plan,
            window,
            time: vec![0.0; k * pad * if iq { 2 } else { 1 }],
            s: if iq { 2 } else { 1 },
            fft_in: if cfg.window == Window::Rectangular {
                Vec::new()
            } else {
                vec![Complex::new(0.0, 0.0); if iq { n } else { n / 2 }]
            },
            spectra: vec![Complex::new(0.0, 0.0); k * spec_len],
            fft_scratch: vec![Complex::new(0.0, 0.0); scratch_len],
            power: vec![0.0; (band_bins.1 - band_bins.0 + 1) as usize],
            stats: vec![BlockStats::default(); k],
            segs: vec![SegStats::default(); k * cfg.dropout_segments],
            iter_buf: Vec::new(),
            dtft: Dtft::new(n),
            band_bins,
            band_hz,
            circular,
            spec_len,
            pad,
            width: WidthTrack::default(),
            half_bin_n: Complex64::from_polar(1.0, std::f64::consts::PI / (2.0 * n as f64)),
            isa: Isa::default(),
        })
    }

    /// Whether `other` uses the very same FFT plan (both made through one [`FftPlans`]).
    #[cfg(test)]
    pub(crate) fn shares_plan_with(&self, other: &BeamEstimator) -> bool {
        self.plan.same(&other.plan)
    }

    /// The line width (FWHM, Hz) smoothed over the last ~16 blocks, as credited in
    /// `sigma_hz`: 0 while it is not significantly above its own noise (a pure tone).
    pub fn line_width_hz(&self) -> f64 {
        self.width.credited() * self.cfg.bin_hz()
    }

    /// The configuration this estimator was built with.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Values one call expects: K·N for real input, 2·K·N for interleaved I/Q.
    pub fn block_values(&self) -> usize {
        let v = self.cfg.n * self.cfg.averaging_blocks;
        if self.cfg.direction.is_real() {
            v
        } else {
            2 * v
        }
    }

    /// Estimate from K·N real i16 samples (ADC counts).
    pub fn estimate_real_i16(&mut self, x: &[i16]) -> Estimate {
        self.estimate_real(x)
    }

    /// Estimate from K·N real f32 samples.
    pub fn estimate_real_f32(&mut self, x: &[f32]) -> Estimate {
        self.estimate_real(x)
    }

    /// Estimate from K·N complex samples, interleaved I, Q as i16.
    pub fn estimate_iq_i16(&mut self, x: &[i16]) -> Estimate {
        self.estimate_iq(x)
    }

    /// Estimate from K·N complex samples, interleaved I, Q as f32.
    pub fn estimate_iq_f32(&mut self, x: &[f32]) -> Estimate {
        self.estimate_iq(x)
    }

    /// Estimate from K·N complex samples, e.g. decoded straight from a record's bytes:
    /// the samples are written once, into the estimator's own buffer (no caller scratch).
    pub fn estimate_iq_iter(&mut self, x: impl IntoIterator<Item = Complex<f32>>) -> Estimate {
        if self.cfg.direction.is_real() {
            let got = 2 * x.into_iter().count();
            return self.wrong_mode(got);
        }
        self.estimate_collected(x.into_iter().flat_map(|c| [c.re, c.im]))
    }

    /// Estimate from K·N real samples given as an iterator (see
    /// [`BeamEstimator::estimate_iq_iter`]).
    pub fn estimate_real_iter(&mut self, x: impl IntoIterator<Item = f32>) -> Estimate {
        if !self.cfg.direction.is_real() {
            let got = x.into_iter().count();
            return self.wrong_mode(got);
        }
        self.estimate_collected(x.into_iter())
    }

    /// The iterator inputs: at most one block's values collected into `iter_buf`, then
    /// loaded as a slice is; a longer input is only counted, so it is reported with its
    /// true length without being held in memory.
    fn estimate_collected(&mut self, mut x: impl Iterator<Item = f32>) -> Estimate {
        let expected = self.block_values();
        let mut v = std::mem::take(&mut self.iter_buf);
        v.clear();
        v.extend(x.by_ref().take(expected));
        let extra = x.count();
        let e = if extra == 0 {
            self.estimate_slice(&v)
        } else {
            self.check_and_finish(v.len() + extra)
        };
        self.iter_buf = v;
        e
    }

    fn sign_assumed(&self) -> bool {
        matches!(self.cfg.direction, SamplingMode::RealUnsigned)
    }

    /// The input's kind (real / I/Q) does not match the configured direction.
    fn wrong_mode(&self, got: usize) -> Estimate {
        Estimate::rejected(
            Invalid::WrongLength {
                got,
                expected: self.block_values(),
            },
            self.sign_assumed(),
        )
    }

    /// Estimate from K·N real samples of any [`Sample`] type (the typed methods above are
    /// this with `T` fixed).
    pub(crate) fn estimate_real<T: Sample>(&mut self, x: &[T]) -> Estimate {
        if !self.cfg.direction.is_real() {
            return self.wrong_mode(x.len());
        }
        self.estimate_slice(x)
    }

    /// Estimate from K·N complex samples, interleaved I, Q, of any [`Sample`] type.
    pub(crate) fn estimate_iq<T: Sample>(&mut self, x: &[T]) -> Estimate {
        if self.cfg.direction.is_real() {
            return self.wrong_mode(x.len());
        }
        self.estimate_slice(x)
    }

    fn estimate_slice<T: Sample>(&mut self, x: &[T]) -> Estimate {
        let expected = self.block_values();
        if x.len() != expected {
            return self.check_and_finish(x.len());
        }
        let row = self.cfg.n * self.s;
        let stride = self.pad * self.s;
        self.isa.run(Load {
            time: &mut self.time,
            segs: &mut self.segs,
            x,
            row,
            stride,
            seg: row / self.cfg.dropout_segments,
            clip: self.cfg.clip_level as f32,
            real: self.s == 1,
        });
        self.check_and_finish(expected)
    }

    /// Validate the loaded block (`got` values were given) and estimate; the loops over the
    /// samples and the spectrum run with the best instruction set ([`Isa::run`]).
    fn check_and_finish(&mut self, got: usize) -> Estimate {
        let isa = self.isa;
        isa.run(CheckAndFinish { est: self, got })
    }

    /// Check length, NaN, clipping and dropout of the block loaded into `time` from the
    /// segment statistics its load gathered, and record each sub-block's energy and sum.
    #[inline(always)]
    fn check(&mut self, got: usize) -> Result<(), Invalid> {
        let expected = self.block_values();
        if got != expected {
            return Err(Invalid::WrongLength { got, expected });
        }
        let n = self.cfg.n;
        let s = self.s;
        let nseg = self.cfg.dropout_segments;
        let seg_len = n / nseg;
        let mut clipped = 0usize;
        let mut worst_ratio = f64::INFINITY;
        for (kb, seg) in self.segs.chunks_exact(nseg).enumerate() {
            // Per segment: Σ|x|², Σx. For I/Q the values are interleaved, so Σ|x|² = Σ(I² +
            // Q²) and clipped I and Q values count separately. NaN or ±inf anywhere in a
            // segment makes its energy non-finite.
            if seg.iter().any(|g| !g.energy.is_finite()) {
                return Err(Invalid::NotANumber);
            }
            clipped += seg.iter().map(|g| g.clipped).sum::<usize>();
            let energy: f64 = seg.iter().map(|g| g.energy).sum();
            let sum: f64 = seg.iter().map(|g| g.sum).sum();
            // Real input: AC energy of each segment about the *block* mean (a DC offset is no
            // signal, and real tones near DC are outside any valid band). I/Q: raw energy, as
            // a tone near 0 Hz (standstill) is mostly "DC" over a block.
            let mr = if s == 1 { sum / n as f64 } else { 0.0 };
            let l = seg_len as f64;
            let ac = |g: &SegStats| g.energy - 2.0 * mr * g.sum + l * mr * mr;
            let seg_min = seg.iter().map(ac).fold(f64::INFINITY, f64::min);
            let mean_seg = seg.iter().map(ac).sum::<f64>() / nseg as f64;
            let ratio = if mean_seg > 0.0 {
                seg_min.max(0.0) / mean_seg
            } else {
                0.0
            };
            worst_ratio = worst_ratio.min(ratio);
            // `sum` is only used by the real-input image/DC fit (not computed for I/Q).
            self.stats[kb] = BlockStats { energy, sum };
        }
        let max_clipped = (self.cfg.max_clipped_fraction * expected as f64).floor() as usize;
        if clipped > max_clipped {
            return Err(Invalid::Clipped { count: clipped });
        }
        if worst_ratio < self.cfg.dropout_ratio || worst_ratio == 0.0 {
            return Err(Invalid::Dropout { ratio: worst_ratio });
        }
        Ok(())
    }

    /// FFT every sub-block, average the band power, find the peak, interpolate, validate.
    #[inline(always)]
    fn finish(&mut self) -> Estimate {
        let sign_assumed = self.sign_assumed();
        self.fft_all();
        let (lo, hi) = self.band_bins;
        let peak = argmax(&self.power);
        let k = lo + peak as i64;
        let n = self.cfg.n;
        let kb = self.cfg.averaging_blocks;
        let real = self.cfg.direction.is_real();
        let (mut wsum, mut nu_acc, mut amp_acc, mut noise_acc, mut crlb_info) =
            (0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut g_acc, mut g_var) = (0.0, 0.0);
        // One block (K = 1): its segment sums and their demodulation frequency, for the
        // offset of a broadened line by the walk's own weights ([`line::gls_offset`]).
        let mut walk = None;
        // Noise power per bin of the K-summed spectrum, outside ±32 bins of the peak (wider
        // than any line the width estimate measures), and per sample: K·N·σ² per bin.
        let noise_bin = line::noise_floor(&self.power, peak, 32, self.circular);
        let noise_sample = noise_bin / (kb * n) as f64;
        for b in 0..kb {
            let fine = self.fine(b, k);
            let rho = fine.amp2 / fine.noise;
            // Inverse-variance weights: var(ν) ∝ 1/ρ.
            let w = if rho.is_finite() { rho } else { 0.0 };
            wsum += w;
            nu_acc += w * fine.nu;
            amp_acc += fine.amp2;
            noise_acc += fine.noise;
            crlb_info += 1.0 / self.crlb_var_bins2(self.per_sample_snr(fine.amp2, fine.noise));
            // The segment sums of the width: from the row sums of the DTFT just evaluated
            // (at the ν of the last interpolation step; the width removes the mean phase
            // step, so a residual frequency does not matter), else from the samples.
            let (segs, l) = line::segments(n);
            let mut sums = [Complex64::new(0.0, 0.0); line::SEGMENTS];
            let sums = &mut sums[..segs];
            let mut nu_d = fine.nu_dtft;
            // Rows per segment, when the sums come from the DTFT's rows.
            let mut rows = Some(l / DTFT_ROW);
            if l % DTFT_ROW != 0 || !self.dtft.segment_sums(l / DTFT_ROW, sums) {
                let stride = self.pad * self.s;
                let x = &self.time[b * stride..(b + 1) * stride];
                line::segment_sums(x, n, real, fine.nu, sums);
                nu_d = fine.nu;
                rows = None;
            }
            let (g, v) = line::width_from_sums(sums, n, noise_sample);
            if kb == 1 {
                let mut c = [Complex64::new(0.0, 0.0); line::GLS_SEGMENTS];
                c[..segs].copy_from_slice(sums);
                walk = Some((c, segs, nu_d, rows));
            }
            g_acc += g;
            g_var += v;
        }
        // This block's width (mean over the K sub-blocks) and the width credited in σ.
        let gamma = g_acc / kb as f64;
        let gamma_var = g_var / (kb * kb) as f64;
        let credited = self.width.push(gamma, gamma_var);
        let snr = self.per_sample_snr(amp_acc, noise_acc);
        let bin = self.cfg.bin_hz();
        let eff = if real { snr / 2.0 } else { snr };
        let block_snr_db = 10.0 * (eff * (n * kb) as f64).log10();
        let snr_db = 10.0 * snr.log10();
        // The line integrated over its width: ±(3Γ + 3) bins, at least ±4 (a pure tone's
        // Dirichlet side lobes beyond ±4 bins hold ≈ 5 % of its power).
        // Wide or not, and the window, follow the smoothed width: one block's width is too
        // noisy to switch a pure tone at low SNR away from the interpolator.
        let half = (3.0 * credited + 3.0).ceil().clamp(4.0, 32.0) as usize;
        let lp = line::line_power(&self.power, peak, half, noise_bin, self.circular);
        let line_snr = kb as f64 * lp.line / lp.noise;
        let line_snr_db = 10.0 * line_snr.log10();
        let wide = credited >= WIDE_LINE_BINS;
        let (nu, gate_db) = if wide {
            (lo as f64 + lp.centroid, line_snr_db)
        } else {
            (
                if wsum > 0.0 { nu_acc / wsum } else { k as f64 },
                block_snr_db,
            )
        };
        // σ²: the CRLB at the line's SNR (the tone-fit SNR for a narrow line) plus the
        // scatter of a broadened line, KAPPA·Γ bins² per block, over K blocks.
        let crlb_var = if wide {
            let per_sample = if real { 2.0 } else { 1.0 } * line_snr / (kb * n) as f64;
            self.crlb_var_bins2(per_sample) / kb as f64
        } else {
            1.0 / crlb_info
        };
        let mut var = crlb_var + KAPPA * credited / kb as f64;
        let mut nu = nu;
        // A broadened line: the walk's own weights where they promise less (and, for real
        // samples, where the image is far enough from the line to leave the segment sums
        // alone: 32 bins from DC and from fs/2).
        // Distance of a real line from DC and fs/2 (bins): its image lies twice as far.
        let edge = |nu_d: f64| {
            if real {
                nu_d.min(n as f64 / 2.0 - nu_d)
            } else {
                f64::INFINITY
            }
        };
        let walk = walk.filter(|w| credited > GLS_MIN_BINS && edge(w.2) >= 32.0);
        if let Some((mut c, mut segs, nu_d, rows)) = walk {
            // A wide line: segments of half the length, from the same rows. Real samples
            // only with the image ≥ 256 bins away: a 32-sample segment sees 32 bins wide,
            // and on `rough` (tones ≈ 63 bins from DC and fs/2, 2.7-bin line, −4 dB) the
            // image's leakage cost more than the shorter walk gained (slip 1.18× the bound
            // with 64-sample segments, 1.26× with 32).
            let fine_ok = credited > line::GLS_FINE_BINS && edge(nu_d) >= 128.0;
            if let Some(r) = rows.filter(|r| fine_ok && r % 2 == 0) {
                let mut fine = [Complex64::new(0.0, 0.0); line::GLS_SEGMENTS];
                let twice = 2 * segs;
                if twice <= line::GLS_SEGMENTS && self.dtft.segment_sums(r / 2, &mut fine[..twice])
                {
                    (c, segs) = (fine, twice);
                }
            }
            if let Some((off, v)) = line::gls_offset(&c[..segs], n, noise_sample, credited) {
                // The two may differ by the other's own scatter (KAPPA·Γ): a bin-wide
                // guard threw away 2.4 % of the walk's estimates at Γ = 1 bin, where the
                // periodogram's split peak was the one off by 1.3 bins RMS.
                let guard = (GLS_GUARD_SIGMAS * var.sqrt()).max(1.0);
                if v < var && (nu_d + off - nu).abs() < guard {
                    nu = nu_d + off;
                    var = v;
                }
            }
        }
        let sigma_hz = bin * var.sqrt();
        let nu = if self.circular {
            // Into [−N/2, N/2): a line at the wrap is one line, on either side of it.
            let n = n as f64;
            (nu + n / 2.0).rem_euclid(n) - n / 2.0
        } else {
            nu
        };
        let peak_hz = nu * bin;
        let finite = [snr_db, block_snr_db, peak_hz, sigma_hz]
            .iter()
            .all(|v| v.is_finite());
        let result = if !finite {
            Err(Invalid::NotANumber)
        } else if gate_db.is_nan() || gate_db < self.cfg.min_block_snr_db {
            Err(Invalid::LowSnr {
                block_snr_db: gate_db,
                min_db: self.cfg.min_block_snr_db,
            })
        } else if peak_hz < self.band_hz.0 || peak_hz > self.band_hz.1 {
            Err(Invalid::OutsideBand { peak_hz })
        } else if !self.circular && (k == lo || k == hi) {
            Err(Invalid::AtBandEdge {
                bin_hz: k as f64 * bin,
            })
        } else {
            Ok(match self.cfg.direction {
                SamplingMode::Iq => peak_hz,
                SamplingMode::RealShift { shift_hz } => peak_hz - shift_hz,
                SamplingMode::RealUnsigned => self.cfg.assumed_sign.factor() * peak_hz,
            })
        };
        let opt = |v: f64| v.is_finite().then_some(v);
        Estimate {
            result,
            snr_db: opt(snr_db),
            block_snr_db: opt(block_snr_db),
            peak_hz: opt(peak_hz),
            sign_assumed,
            sigma_hz: opt(sigma_hz),
            line_width_hz: opt(gamma * bin).map(|w| if w > 0.0 { w } else { 0.0 }),
            line_snr_db: opt(line_snr_db),
        }
    }

    /// Per-sample SNR in the CRLB convention from |a|² and the noise variance.
    fn per_sample_snr(&self, amp2: f64, noise: f64) -> f64 {
        if self.cfg.direction.is_real() {
            2.0 * amp2 / noise // η = A²/(2σ²), A = 2|a|
        } else {
            amp2 / noise // ρ = A²/σ², A = |a|
        }
    }

    /// CRLB variance in bins² at per-sample SNR `snr`.
    fn crlb_var_bins2(&self, snr: f64) -> f64 {
        let n = self.cfg.n;
        // fs = N gives the variance in bins².
        crlb_var_hz2(n as f64, n, snr, self.cfg.direction.is_real())
    }

    #[inline(always)]
    fn fft_all(&mut self) {
        let n = self.cfg.n;
        let (lo, _) = self.band_bins;
        let stride = self.pad * self.s;
        let rect = self.cfg.window == Window::Rectangular;
        for b in 0..self.cfg.averaging_blocks {
            let x = &self.time[b * stride..b * stride + n * self.s];
            let spec = &mut self.spectra[b * self.spec_len..(b + 1) * self.spec_len];
            // The FFT's complex input: real samples as pairs, or I/Q, read in place.
            let input: &[Complex<f32>] = if rect {
                bytemuck::cast_slice(x)
            } else {
                let d = bytemuck::cast_slice_mut::<_, f32>(&mut self.fft_in);
                if self.s == 1 {
                    for ((d, v), w) in d.iter_mut().zip(x).zip(&self.window) {
                        *d = v * w;
                    }
                } else {
                    let (d, x) = (d.as_chunks_mut::<2>().0, x.as_chunks::<2>().0);
                    for ((d, v), w) in d.iter_mut().zip(x).zip(&self.window) {
                        *d = [v[0] * w, v[1] * w];
                    }
                }
                &self.fft_in
            };
            match &self.plan {
                Plan::Real(p) => p.process(input, spec, &mut self.fft_scratch),
                Plan::Complex(p) => {
                    p.process_immutable_with_scratch(input, spec, &mut self.fft_scratch)
                }
            }
            // Band bins are contiguous in the spectrum, except that an I/Q band crossing 0 Hz
            // starts in the negative half (indices N+lo..N) and continues at 0.
            let start = lo.rem_euclid(self.spec_len as i64) as usize;
            let first = (self.spec_len - start).min(self.power.len());
            let (p1, p2) = self.power.split_at_mut(first);
            // The first sub-block writes the power, the others add to it (no zeroing pass).
            let add = b > 0;
            add_power(p1, &spec[start..], add);
            add_power(p2, spec, add);
        }
    }

    /// Bin `k` (signed) of sub-block `b`'s spectrum, as f64.
    fn bin(&self, b: usize, k: i64) -> Complex64 {
        let n = self.cfg.n as i64;
        let idx = if self.cfg.direction.is_real() {
            // Real spectrum holds bins 0..=N/2; the band keeps k±1 inside it.
            k.clamp(0, n / 2) as usize
        } else {
            k.rem_euclid(n) as usize
        };
        let c = self.spectra[b * self.spec_len + idx];
        Complex64::new(c.re as f64, c.im as f64)
    }

    /// X(ν−½), X(ν), X(ν+½) of sub-block `b`'s (unwindowed) samples.
    fn dtft3(&mut self, b: usize, nu: f64) -> [Complex64; 3] {
        let stride = self.pad * self.s;
        let x = &self.time[b * stride..(b + 1) * stride];
        if self.cfg.direction.is_real() {
            self.dtft.eval_real(x, nu)
        } else {
            self.dtft.eval_complex(x, nu)
        }
    }

    /// Fine estimate of sub-block `b` around coarse bin `k`.
    fn fine(&mut self, b: usize, k: i64) -> Fine {
        let real = self.cfg.direction.is_real();
        let n = self.cfg.n;
        let mut nu = k as f64;
        // X(ν_x0) and ν_x0: the tone amplitude/SNR fit must use the ν where X was evaluated.
        let (mut x0, mut nu_x0);
        let mut fit_x0 = None;
        match self.cfg.estimator {
            EstimatorKind::AboutaniosMulgrew { iterations } => {
                // Seed from the FFT bins (Jacobsen, nearly free), then AM steps on the
                // DTFT at ±½ bin, each with the image/DC leakage removed for real input.
                let bins = [self.bin(b, k - 1), self.bin(b, k), self.bin(b, k + 1)];
                let seed = jacobsen(bins, n);
                if seed.is_finite() {
                    nu += seed.clamp(-0.5, 0.5);
                }
                let mut x = self.dtft3(b, nu);
                nu_x0 = nu;
                for it in 0..iterations {
                    let (mut xm, mut xp) = (x[0], x[2]);
                    if real {
                        // The six Dirichlet kernels of the fit and its leakage at ν ± ½
                        // from two sincos (one per kernel was 18 libm calls per block).
                        let d = RealKernels::new(nu, n, self.half_bin_n);
                        let fit =
                            RealFit::with_kernels(x[1], self.stats[b].sum, d.tone, d.image, n);
                        xm -= fit.a.conj() * d.image_m + fit.c * d.dc_m;
                        xp -= fit.a.conj() * d.image_p + fit.c * d.dc_p;
                        fit_x0 = Some(fit);
                    }
                    let step = 0.5 * ((xp + xm) / (xp - xm)).re;
                    if !step.is_finite() {
                        break;
                    }
                    nu += step.clamp(-1.0, 1.0);
                    if it + 1 < iterations {
                        x = self.dtft3(b, nu);
                        nu_x0 = nu;
                        fit_x0 = None;
                    }
                }
                // X at the last-but-one ν: within ~0.01 bin of the final one, so |X| is
                // low by (π·0.01)²/6 ≈ 2e-4 relative at worst — negligible for the SNR.
                x0 = x[1];
            }
            kind => {
                let mut bins = [self.bin(b, k - 1), self.bin(b, k), self.bin(b, k + 1)];
                nu = k as f64 + three_bin_offset(kind, bins, n);
                x0 = self.dtft3(b, nu)[1];
                nu_x0 = nu;
                if real && self.cfg.window == Window::Rectangular && nu.is_finite() {
                    // Remove the negative-frequency image's leakage from the bins, redo.
                    let fit = RealFit::solve(x0, self.stats[b].sum, nu, n);
                    for (m, c) in bins.iter_mut().enumerate() {
                        *c -= fit.leak((k - 1 + m as i64) as f64, nu, n);
                    }
                    nu = k as f64 + three_bin_offset(kind, bins, n);
                    x0 = self.dtft3(b, nu)[1];
                    nu_x0 = nu;
                }
            }
        }
        let st = self.stats[b];
        let nf = n as f64;
        if real {
            let fit = fit_x0.unwrap_or_else(|| RealFit::solve(x0, st.sum, nu_x0, n));
            // Energy of the least-squares projection: θ̂ᵀ Hᵀ y.
            let proj = 2.0 * (fit.a.conj() * x0).re + fit.c * st.sum;
            Fine {
                nu,
                nu_dtft: nu_x0,
                amp2: fit.a.norm_sqr(),
                noise: ((st.energy - proj) / (nf - 3.0)).max(noise_floor(st.energy, nf)),
            }
        } else {
            let energy = st.energy;
            Fine {
                nu,
                nu_dtft: nu_x0,
                amp2: x0.norm_sqr() / (nf * nf),
                noise: ((energy - x0.norm_sqr() / nf) / (nf - 1.0)).max(noise_floor(energy, nf)),
            }
        }
    }
}

/// The checks and the estimate of a loaded block, as one [`Kernel`].
struct CheckAndFinish<'a> {
    est: &'a mut BeamEstimator,
    got: usize,
}

impl Kernel for CheckAndFinish<'_> {
    type Output = Estimate;
    #[inline(always)]
    fn run(self) -> Estimate {
        match self.est.check(self.got) {
            Ok(()) => self.est.finish(),
            Err(why) => Estimate::rejected(why, self.est.sign_assumed()),
        }
    }
}

/// Samples → the sub-block buffers as f32 (`row` values of `x` into each `stride` of
/// `time`), with each `seg` values' statistics into `segs`, in one pass, as a [`Kernel`].
struct Load<'a, T> {
    time: &'a mut [f32],
    segs: &'a mut [SegStats],
    x: &'a [T],
    row: usize,
    stride: usize,
    /// Values per dropout segment.
    seg: usize,
    clip: f32,
    /// Real input: Σx is gathered too.
    real: bool,
}

impl<T: Sample> Kernel for Load<'_, T> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let rows = self.x.chunks_exact(self.row);
        let segs_per_row = self.row / self.seg;
        let blocks = self.time.chunks_exact_mut(self.stride).zip(rows);
        for ((dst, src), out) in blocks.zip(self.segs.chunks_exact_mut(segs_per_row)) {
            let parts = dst[..self.row].chunks_exact_mut(self.seg);
            for ((d, s), o) in parts.zip(src.chunks_exact(self.seg)).zip(out) {
                *o = if self.real {
                    load_stats::<T, true>(s, d, self.clip)
                } else {
                    load_stats::<T, false>(s, d, self.clip)
                };
            }
        }
    }
}

/// Values of one [`load_stats`] step: four registers of [`LANES`].
const QUAD: usize = 4 * LANES;

/// `src` as f32 into `dst` (the same length), and its [`SegStats`] (Σx only when `SUM`), in
/// one pass. Σx² and Σx in four chains of [`LANES`] f32 lanes each (segments are short: f32
/// partials keep ~1e-7 relative accuracy; four chains, as one was latency-bound), totals in
/// f64. The order of the additions is fixed, so the result does not depend on the
/// instruction set. The pass keeps only the largest |x| of the segment (a compare-and-select
/// per value, where counting took three operations); the exact clip count is a second
/// pass over `dst`, run only when that largest value reaches `clip`.
#[inline(always)]
fn load_stats<T: Sample, const SUM: bool>(src: &[T], dst: &mut [f32], clip: f32) -> SegStats {
    let (sq, s_rest) = src.as_chunks::<QUAD>();
    let (dq, d_rest) = dst[..src.len()].as_chunks_mut::<QUAD>();
    let [mut e0, mut e1, mut e2, mut e3] = [[0.0f32; LANES]; 4];
    let [mut s0, mut s1, mut s2, mut s3] = [[0.0f32; LANES]; 4];
    let mut m = [0.0f32; LANES];
    // Largest |v| so far, per lane, as `maxps` takes it (a NaN is skipped: the energy is NaN
    // then, and the block is rejected for it before its clip count matters).
    let big = |m: f32, v: f32| {
        let a = v.abs();
        if a > m {
            a
        } else {
            m
        }
    };
    for (s, d) in sq.iter().zip(dq.iter_mut()) {
        let mut v = [0.0f32; QUAD];
        for (v, s) in v.iter_mut().zip(s) {
            *v = s.to_f32();
        }
        *d = v;
        for i in 0..LANES {
            let (v0, v1, v2, v3) = (v[i], v[LANES + i], v[2 * LANES + i], v[3 * LANES + i]);
            e0[i] = v0.mul_add(v0, e0[i]);
            e1[i] = v1.mul_add(v1, e1[i]);
            e2[i] = v2.mul_add(v2, e2[i]);
            e3[i] = v3.mul_add(v3, e3[i]);
            if SUM {
                s0[i] += v0;
                s1[i] += v1;
                s2[i] += v2;
                s3[i] += v3;
            }
            m[i] = big(big(m[i], v0), v1);
            m[i] = big(big(m[i], v2), v3);
        }
    }
    // Whole registers after the last step of four join the first chain.
    let (sc, tail) = s_rest.as_chunks::<LANES>();
    let (dc, d_tail) = d_rest.as_chunks_mut::<LANES>();
    for (s, d) in sc.iter().zip(dc.iter_mut()) {
        for i in 0..LANES {
            let v = s[i].to_f32();
            d[i] = v;
            e0[i] = v.mul_add(v, e0[i]);
            if SUM {
                s0[i] += v;
            }
            m[i] = big(m[i], v);
        }
    }
    let (mut energy, mut sum) = (0.0, 0.0);
    for i in 0..LANES {
        energy += f64::from((e0[i] + e1[i]) + (e2[i] + e3[i]));
        if SUM {
            sum += f64::from((s0[i] + s1[i]) + (s2[i] + s3[i]));
        }
    }
    let mut largest = m.iter().fold(0.0f32, |a, &v| a.max(v));
    for (s, d) in tail.iter().zip(d_tail.iter_mut()) {
        let v = s.to_f32();
        *d = v;
        energy += f64::from(v) * f64::from(v);
        if SUM {
            sum += f64::from(v);
        }
        largest = big(largest, v);
    }
    let clipped = if largest >= clip {
        dst[..src.len()].iter().filter(|v| v.abs() >= clip).count()
    } else {
        0
    };
    SegStats {
        energy,
        sum,
        clipped,
    }
}

/// p = |c|² (or p += |c|² when `add`) over the common length of `p` and `c`; re² + im² with
/// one fused multiply-add (see `super::simd` on `mul_add`).
#[inline(always)]
fn add_power(p: &mut [f32], c: &[Complex<f32>], add: bool) {
    if add {
        for (p, c) in p.iter_mut().zip(c) {
            *p += c.re.mul_add(c.re, c.im * c.im);
        }
    } else {
        for (p, c) in p.iter_mut().zip(c) {
            *p = c.re.mul_add(c.re, c.im * c.im);
        }
    }
}

/// Lanes of [`argmax`]: four registers of [`LANES`], so that four independent compare-and-
/// select chains run at once (one chain was latency-bound).
const ARG_LANES: usize = 4 * LANES;

/// One chunk of [`argmax`] into one register's lanes: per lane, the largest value so far
/// (`m`) and the chunk it was first seen in (`at`).
#[inline(always)]
fn argmax_step(m: &mut [f32; LANES], at: &mut [u32; LANES], ch: &[f32; LANES], j: u32) {
    for i in 0..LANES {
        let gt = ch[i] > m[i];
        m[i] = if gt { ch[i] } else { m[i] };
        at[i] = if gt { j } else { at[i] };
    }
}

/// Index of the first largest value of `p` (0 for an empty slice or when no value
/// exceeds −∞, e.g. all NaN), as a sequential scan with `>` would give, in one pass: per
/// lane of [`ARG_LANES`] the first maximum and the chunk it lies in (vectorises), then the
/// lanes holding the largest, the one at the smallest index, then the tail. The four
/// registers' lanes are named arrays (as one array of 32, LLVM kept the maxima in memory
/// and updated them with masked stores).
#[inline(always)]
fn argmax(p: &[f32]) -> usize {
    let (chunks, rest) = p.as_chunks::<ARG_LANES>();
    let [mut m0, mut m1, mut m2, mut m3] = [[f32::NEG_INFINITY; LANES]; 4];
    let [mut at0, mut at1, mut at2, mut at3] = [[0u32; LANES]; 4];
    for (j, ch) in chunks.iter().enumerate() {
        let j = j as u32;
        let c = ch.as_chunks::<LANES>().0;
        argmax_step(&mut m0, &mut at0, &c[0], j);
        argmax_step(&mut m1, &mut at1, &c[1], j);
        argmax_step(&mut m2, &mut at2, &c[2], j);
        argmax_step(&mut m3, &mut at3, &c[3], j);
    }
    let (mut best, mut best_at) = (f32::NEG_INFINITY, 0usize);
    for (q, (m, at)) in [(m0, at0), (m1, at1), (m2, at2), (m3, at3)]
        .iter()
        .enumerate()
    {
        for i in 0..LANES {
            let idx = at[i] as usize * ARG_LANES + q * LANES + i;
            if m[i] > best || (m[i] == best && m[i] > f32::NEG_INFINITY && idx < best_at) {
                (best, best_at) = (m[i], idx);
            }
        }
    }
    // The tail lies after every chunk: it wins only when strictly larger.
    for (t, &v) in rest.iter().enumerate() {
        if v > best {
            (best, best_at) = (v, chunks.len() * ARG_LANES + t);
        }
    }
    best_at
}

/// Smallest noise variance credited: f32 rounding of the samples (~1e-7 relative amplitude)
/// makes anything below ~−140 dB of the block power meaningless, so the SNR saturates there.
fn noise_floor(energy: f64, n: f64) -> f64 {
    (1e-14 * energy / n).max(f64::MIN_POSITIVE)
}

/// Least-squares fit of a real tone plus DC, x[n] ≈ a e^{jωn} + a* e^{−jωn} + c, at a given
/// frequency ν (bins), from X(ν) and Σx. Used to subtract the image's and DC's leakage.
#[derive(Debug, Clone, Copy)]
struct RealFit {
    a: Complex64,
    c: f64,
}

/// The Dirichlet kernels ([`dirichlet`]) the real fit at ν and its leakage into X(ν ± ½)
/// need, D(ν), D(2ν) and D(−(ν ∓ ½)), D(−(2ν ∓ ½)), from e^{j2πν} and e^{jπν/N} alone:
/// D(μ) = (e^{j2πμ} − 1) / (2j·sin(πμ/N)) · e^{−jπμ/N}, and every μ here is ±ν or ±2ν
/// shifted by 0 or ½ bin, whose factors are products of those two and of
/// `half_bin_n` = e^{jπ/(2N)}.
#[derive(Debug, Clone, Copy)]
struct RealKernels {
    /// D(ν): the tone's own column (Σ e^{jωn}).
    tone: Complex64,
    /// D(2ν): the image's.
    image: Complex64,
    /// D(−(2ν − ½)), D(−(2ν + ½)): the image's leakage into X(ν − ½), X(ν + ½).
    image_m: Complex64,
    image_p: Complex64,
    /// D(−(ν − ½)), D(−(ν + ½)): DC's leakage into X(ν − ½), X(ν + ½).
    dc_m: Complex64,
    dc_p: Complex64,
}

impl RealKernels {
    fn new(nu: f64, n: usize, half_bin_n: Complex64) -> Self {
        let nf = n as f64;
        let e1 = Complex64::from_polar(1.0, 2.0 * PI * nu);
        let w1 = Complex64::from_polar(1.0, PI * nu / nf);
        let (e2, w2) = (e1 * e1, w1 * w1);
        // e^{j2πμ} at μ = −(ν ∓ ½) is −e^{−j2πν} (likewise for 2ν).
        let (f1, f2) = (-e1.conj(), -e2.conj());
        let h = half_bin_n;
        let d = |e: Complex64, u: Complex64| -> Complex64 {
            if u.im.abs() < 1e-12 {
                // μ is a multiple of N: every term is 1.
                return Complex64::new(nf, 0.0);
            }
            // (e − 1) / (2j·s) = (Im e − j(Re e − 1)) / (2s).
            let s2 = 2.0 * u.im;
            Complex64::new(e.im / s2, -(e.re - 1.0) / s2) * u.conj()
        };
        RealKernels {
            tone: d(e1, w1),
            image: d(e2, w2),
            image_m: d(f2, w2.conj() * h),
            image_p: d(f2, w2.conj() * h.conj()),
            dc_m: d(f1, w1.conj() * h),
            dc_p: d(f1, w1.conj() * h.conj()),
        }
    }
}

impl RealFit {
    fn solve(x0: Complex64, sum: f64, nu: f64, n: usize) -> Self {
        Self::with_kernels(x0, sum, dirichlet(nu, n), dirichlet(2.0 * nu, n), n)
    }

    /// [`RealFit::solve`] given s1 = D(ν) and s2 = D(2ν).
    fn with_kernels(x0: Complex64, sum: f64, s1: Complex64, s2: Complex64, n: usize) -> Self {
        let nf = n as f64;
        // Columns of H: 2cos(ωn), −2sin(ωn), 1; unknowns Re a, Im a, c.
        let cc = 2.0 * (nf + s2.re); // Σ 4cos²
        let ss = 2.0 * (nf - s2.re); // Σ 4sin²
        let cs = -2.0 * s2.im; // Σ −4 cos sin
        let h = Matrix3::new(
            cc,
            cs,
            2.0 * s1.re,
            cs,
            ss,
            -2.0 * s1.im,
            2.0 * s1.re,
            -2.0 * s1.im,
            nf,
        );
        let rhs = Vector3::new(2.0 * x0.re, 2.0 * x0.im, sum);
        match h.lu().solve(&rhs) {
            Some(t) if t.iter().all(|v| v.is_finite()) => RealFit {
                a: Complex64::new(t[0], t[1]),
                c: t[2],
            },
            _ => RealFit {
                a: x0 / nf,
                c: sum / nf,
            },
        }
    }

    /// Leakage of the image (a* at −ν) and of DC into the DTFT at `at` bins.
    fn leak(&self, at: f64, nu: f64, n: usize) -> Complex64 {
        self.a.conj() * dirichlet(-(at + nu), n) + self.c * dirichlet(-at, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sequential scan `argmax` must agree with.
    fn first_max(p: &[f32]) -> usize {
        let mut best = (0, f32::NEG_INFINITY);
        for (i, &v) in p.iter().enumerate() {
            if v > best.1 {
                best = (i, v);
            }
        }
        best.0
    }

    #[test]
    fn a_clean_tone_never_reports_a_negative_line_width() {
        use crate::testkit::tones::{complex_tone, real_tone, sigma_for_snr};
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        for real in [false, true] {
            let cfg = EstimatorConfig {
                direction: if real {
                    SamplingMode::RealUnsigned
                } else {
                    SamplingMode::Iq
                },
                ..Default::default()
            };
            let Ok(mut est) = BeamEstimator::new(&cfg) else {
                panic!("default config must be valid");
            };
            let mut x = vec![0.0f32; if real { 1024 } else { 2048 }];
            // Noise-free (the `tldv estimate` case of issue 23: −0.205 Hz) and at per-sample
            // SNR 0 and 20 dB, where the raw width of a pure tone scatters about 0.
            let (mut zeros, mut blocks) = (0, 0);
            for snr_db in [f64::INFINITY, 0.0, 20.0] {
                for i in 0..100 {
                    let f = 150.3 + 0.37 * i as f64;
                    let s = if snr_db.is_finite() {
                        sigma_for_snr(1000.0, snr_db, real)
                    } else {
                        0.0
                    };
                    if real {
                        real_tone(&mut x, f, 1000.0, 0.3, s, &mut rng);
                    } else {
                        complex_tone(&mut x, f, 1000.0, 0.3, s, &mut rng);
                    }
                    let e = if real {
                        est.estimate_real_f32(&x)
                    } else {
                        est.estimate_iq_f32(&x)
                    };
                    assert!(e.result.is_ok(), "real {real}, {snr_db} dB: {:?}", e.result);
                    let Some(w) = e.line_width_hz else {
                        panic!("real {real}, {snr_db} dB: no width");
                    };
                    // Never negative, not even −0.0 (JSON would print the sign).
                    assert!(w >= 0.0 && w.is_sign_positive(), "{w}");
                    zeros += usize::from(w == 0.0);
                    blocks += 1;
                }
            }
            // The clamp acts (a pure tone's raw width is negative about half the time) ...
            assert!(
                zeros > blocks / 5,
                "real {real}: {zeros} of {blocks} clamped"
            );
            // ... but not in the smoothed width, which is fed the raw values and so still
            // averages about 0 (its last ~16 blocks at 20 dB scatter by ≪ 0.05 bin; a
            // clamped feed would sit above 0 by about half the per-block scatter). The
            // width credited in σ is 0 for a pure tone.
            assert!(est.width.mean.abs() < 0.05, "real {real}: {:?}", est.width);
            assert_eq!(est.line_width_hz(), 0.0, "real {real}");
        }
    }

    #[test]
    fn real_kernels_match_the_dirichlet_kernel() {
        for n in [64usize, 1000, 1024] {
            let h = Complex64::from_polar(1.0, PI / (2.0 * n as f64));
            for nu in [2.0, 2.37, 17.5, 0.25 * n as f64 + 0.1, 0.5 * n as f64 - 2.2] {
                let d = RealKernels::new(nu, n, h);
                let want = [
                    (d.tone, dirichlet(nu, n)),
                    (d.image, dirichlet(2.0 * nu, n)),
                    (d.image_m, dirichlet(-(2.0 * nu - 0.5), n)),
                    (d.image_p, dirichlet(-(2.0 * nu + 0.5), n)),
                    (d.dc_m, dirichlet(-(nu - 0.5), n)),
                    (d.dc_p, dirichlet(-(nu + 0.5), n)),
                ];
                for (i, (got, want)) in want.iter().enumerate() {
                    // Two f64 routes to |D| ≤ N: agreement to ~1e-12 of N.
                    assert!(
                        (got - want).norm() < 1e-9,
                        "n {n}, ν {nu}, kernel {i}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn argmax_is_the_first_maximum() {
        // Lengths around the lane count (tail only, whole chunks, chunks + tail), ties in
        // different lanes and chunks, and NaNs (never the maximum).
        for len in [0usize, 1, 7, 8, 9, 16, 29, 1021] {
            let mut p: Vec<f32> = (0..len).map(|i| ((i * 37) % 101) as f32).collect();
            assert_eq!(argmax(&p), first_max(&p), "len {len}");
            if len > 3 {
                p[len / 2] = 500.0;
                p[len - 1] = 500.0;
                p[1] = f32::NAN;
                assert_eq!(argmax(&p), first_max(&p), "ties, len {len}");
                assert_eq!(argmax(&p), len / 2);
            }
        }
        assert_eq!(argmax(&[f32::NAN; 12]), 0);
    }

    #[test]
    fn load_stats_copy_the_samples_and_match_f64_sums() {
        let v: Vec<f32> = (0..203).map(|i| ((i as f32) * 0.731).sin() * 3e4).collect();
        let mut d = vec![0.0f32; 203];
        let st = load_stats::<f32, true>(&v, &mut d, 2.9e4);
        assert_eq!(d, v);
        let (e, s, c) = (st.energy, st.sum, st.clipped);
        let no_sum = load_stats::<f32, false>(&v, &mut d, 2.9e4);
        assert_eq!((no_sum.sum, no_sum.energy, no_sum.clipped), (0.0, e, c));
        let e64: f64 = v.iter().map(|&x| (x as f64) * (x as f64)).sum();
        let s64: f64 = v.iter().map(|&x| x as f64).sum();
        let c64 = v.iter().filter(|x| x.abs() >= 2.9e4).count();
        // f32 lane sums of ~26 terms each: relative error ≲ 26 · 6e-8 ≈ 2e-6 of the energy;
        // Σv cancels, so its error is bounded against Σ|v| (≤ 203 · 3e4) instead.
        assert!((e - e64).abs() <= 2e-6 * e64, "{e} vs {e64}");
        assert!((s - s64).abs() <= 2e-6 * 203.0 * 3e4, "{s} vs {s64}");
        assert_eq!(c, c64);
        assert!(c > 0, "the test vector must exercise the clip count");
        // Nothing reaches the clip level: no count pass, 0. One value in the scalar tail
        // (203 = 6·32 + 8 + 3) that does: counted, as are values in the whole registers.
        assert_eq!(load_stats::<f32, false>(&v, &mut d, 3.1e4).clipped, 0);
        let mut w = v.clone();
        w[201] = 3.2e4;
        assert_eq!(load_stats::<f32, false>(&w, &mut d, 3.1e4).clipped, 1);
        w[195] = -3.2e4;
        assert_eq!(load_stats::<f32, false>(&w, &mut d, 3.1e4).clipped, 2);
    }
}
