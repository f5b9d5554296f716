//! [`BeamEstimator`]: one beam's block of samples → one [`Estimate`].
//!
//! All buffers and the FFT plan are created in [`BeamEstimator::new`]; the `estimate_*`
//! methods only read the input and write into those buffers (no allocation per block).

use nalgebra::{Matrix3, Vector3};
use num_complex::{Complex, Complex64};
use realfft::{RealFftPlanner, RealToComplex};
use rustfft::{Fft, FftPlanner};
use std::fmt;
use std::sync::Arc;

use super::config::{Direction, EstimatorConfig, EstimatorKind, Window};
use super::dtft::{dirichlet, padded_len, Dtft};
use super::interp::{crlb_var_complex_hz2, crlb_var_real_hz2, jacobsen, three_bin_offset};
use super::DspError;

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
    /// True when the sign of `result` is assumed (`Direction::RealUnsigned`).
    pub sign_assumed: bool,
    /// Standard deviation of the frequency in Hz from the CRLB at the estimated SNR (the
    /// interpolators reach it within ~1–15 %, see docs/performance.md); for σ propagation.
    pub sigma_hz: Option<f64>,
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
        }
    }
}

/// An input sample type (i16 ADC counts or f32).
pub trait Sample: Copy {
    /// The sample as f32.
    fn to_f32(self) -> f32;
}
impl Sample for i16 {
    fn to_f32(self) -> f32 {
        self as f32
    }
}
impl Sample for f32 {
    fn to_f32(self) -> f32 {
        self
    }
}

enum Plan {
    Real(Arc<dyn RealToComplex<f32>>),
    Complex(Arc<dyn Fft<f32>>),
}

/// Time-domain statistics of one sub-block gathered while loading it.
#[derive(Debug, Clone, Copy, Default)]
struct BlockStats {
    energy: f64,
    sum: f64,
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
}

/// Estimator for one beam: FFT planned once, all scratch owned and reused.
pub struct BeamEstimator {
    cfg: EstimatorConfig,
    plan: Plan,
    /// Window coefficients (length N).
    window: Vec<f32>,
    /// K sub-blocks, each padded to `padded_len(N)`: real part / real samples.
    re: Vec<f32>,
    /// Imaginary parts (I/Q only; empty for real input).
    im: Vec<f32>,
    /// FFT input (real FFT only; realfft uses it as scratch).
    fft_in: Vec<f32>,
    /// K spectra, `spec_len` bins each.
    spectra: Vec<Complex<f32>>,
    fft_scratch: Vec<Complex<f32>>,
    /// Averaged power over the band bins `band_bins.0 ..= band_bins.1`.
    power: Vec<f32>,
    stats: Vec<BlockStats>,
    dtft: Dtft,
    /// Search band in signed bins (inclusive).
    band_bins: (i64, i64),
    /// Search band in Hz.
    band_hz: (f64, f64),
    spec_len: usize,
    pad: usize,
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
        cfg.validate()?;
        let n = cfg.n;
        let k = cfg.averaging_blocks;
        let iq = !cfg.direction.is_real();
        let (plan, spec_len, scratch_len) = if iq {
            let p = FftPlanner::<f32>::new().plan_fft_forward(n);
            let s = p.get_inplace_scratch_len();
            (Plan::Complex(p), n, s)
        } else {
            let p = RealFftPlanner::<f32>::new().plan_fft_forward(n);
            let s = p.get_scratch_len();
            (Plan::Real(p), n / 2 + 1, s)
        };
        let bin = cfg.bin_hz();
        let band_hz = cfg.effective_band_hz();
        let band_bins = (
            (band_hz.0 / bin).ceil() as i64,
            (band_hz.1 / bin).floor() as i64,
        );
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
            re: vec![0.0; k * pad],
            im: if iq { vec![0.0; k * pad] } else { Vec::new() },
            fft_in: if iq { Vec::new() } else { vec![0.0; n] },
            spectra: vec![Complex::new(0.0, 0.0); k * spec_len],
            fft_scratch: vec![Complex::new(0.0, 0.0); scratch_len],
            power: vec![0.0; (band_bins.1 - band_bins.0 + 1) as usize],
            stats: vec![BlockStats::default(); k],
            dtft: Dtft::new(n),
            band_bins,
            band_hz,
            spec_len,
            pad,
        })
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

    fn sign_assumed(&self) -> bool {
        matches!(self.cfg.direction, Direction::RealUnsigned { .. })
    }

    fn estimate_real<T: Sample>(&mut self, x: &[T]) -> Estimate {
        if !self.cfg.direction.is_real() {
            return Estimate::rejected(
                Invalid::WrongLength {
                    got: x.len(),
                    expected: self.block_values(),
                },
                false,
            );
        }
        if let Err(why) = self.load::<T, 1>(x) {
            return Estimate::rejected(why, self.sign_assumed());
        }
        self.finish()
    }

    fn estimate_iq<T: Sample>(&mut self, x: &[T]) -> Estimate {
        if self.cfg.direction.is_real() {
            return Estimate::rejected(
                Invalid::WrongLength {
                    got: x.len(),
                    expected: self.block_values(),
                },
                self.sign_assumed(),
            );
        }
        if let Err(why) = self.load::<T, 2>(x) {
            return Estimate::rejected(why, false);
        }
        self.finish()
    }

    /// Copy the input into the padded f32 sub-block buffers, checking length, NaN,
    /// clipping and dropout on the way. `S` is 1 (real) or 2 (interleaved I/Q).
    fn load<T: Sample, const S: usize>(&mut self, x: &[T]) -> Result<(), Invalid> {
        let expected = self.block_values();
        if x.len() != expected {
            return Err(Invalid::WrongLength {
                got: x.len(),
                expected,
            });
        }
        let n = self.cfg.n;
        let clip = self.cfg.clip_level as f32;
        let nseg = self.cfg.dropout_segments;
        let seg_len = n / nseg;
        let mut clipped = 0usize;
        let mut worst_ratio = f64::INFINITY;
        for (kb, chunk) in x.chunks_exact(n * S).enumerate() {
            // Per segment: Σ|x|², Σre, Σim (at most 64 segments, validated).
            let mut seg = [(0.0f64, 0.0f64, 0.0f64); 64];
            for (s, part) in chunk.chunks_exact(seg_len * S).enumerate() {
                let at = kb * self.pad + s * seg_len;
                let re = &mut self.re[at..at + seg_len];
                if S == 1 {
                    for (d, v) in re.iter_mut().zip(part) {
                        *d = v.to_f32();
                    }
                    let st = lane_stats(re, clip);
                    seg[s] = (st.0, st.1, 0.0);
                    clipped += st.2;
                } else {
                    let im = &mut self.im[at..at + seg_len];
                    for ((dr, di), v) in re.iter_mut().zip(im.iter_mut()).zip(part.chunks_exact(2))
                    {
                        *dr = v[0].to_f32();
                        *di = v[1].to_f32();
                    }
                    let (a, b) = (lane_stats(re, clip), lane_stats(im, clip));
                    seg[s] = (a.0 + b.0, a.1, b.1);
                    clipped += a.2 + b.2;
                }
                // NaN or ±inf anywhere in the segment makes its energy non-finite.
                if !seg[s].0.is_finite() {
                    return Err(Invalid::NotANumber);
                }
            }
            let seg = &seg[..nseg];
            let energy: f64 = seg.iter().map(|s| s.0).sum();
            let sum_re: f64 = seg.iter().map(|s| s.1).sum();
            // Real input: AC energy of each segment about the *block* mean (a DC offset is no
            // signal, and real tones near DC are outside any valid band). I/Q: raw energy, as
            // a tone near 0 Hz (standstill) is mostly "DC" over a block.
            let mr = if S == 1 { sum_re / n as f64 } else { 0.0 };
            let l = seg_len as f64;
            let ac = |s: &(f64, f64, f64)| s.0 - 2.0 * mr * s.1 + l * mr * mr;
            let seg_min = seg.iter().map(ac).fold(f64::INFINITY, f64::min);
            let mean_seg = seg.iter().map(ac).sum::<f64>() / nseg as f64;
            let ratio = if mean_seg > 0.0 {
                seg_min.max(0.0) / mean_seg
            } else {
                0.0
            };
            worst_ratio = worst_ratio.min(ratio);
            self.stats[kb] = BlockStats {
                energy,
                sum: sum_re,
            };
        }
        let max_clipped = (self.cfg.max_clipped_fraction * x.len() as f64).floor() as usize;
        if clipped > max_clipped {
            return Err(Invalid::Clipped { count: clipped });
        }
        if worst_ratio < self.cfg.dropout_ratio || worst_ratio == 0.0 {
            return Err(Invalid::Dropout { ratio: worst_ratio });
        }
        Ok(())
    }

    /// FFT every sub-block, average the band power, find the peak, interpolate, validate.
    fn finish(&mut self) -> Estimate {
        let sign_assumed = self.sign_assumed();
        if self.fft_all().is_err() {
            // Only possible if buffer sizes were wrong, which `new` rules out.
            return Estimate::rejected(Invalid::NotANumber, sign_assumed);
        }
        let (lo, hi) = self.band_bins;
        let mut best = (lo, f32::NEG_INFINITY);
        for (i, p) in self.power.iter().enumerate() {
            if *p > best.1 {
                best = (lo + i as i64, *p);
            }
        }
        let k = best.0;
        let n = self.cfg.n;
        let kb = self.cfg.averaging_blocks;
        let (mut wsum, mut nu_acc, mut amp_acc, mut noise_acc, mut info) =
            (0.0, 0.0, 0.0, 0.0, 0.0);
        for b in 0..kb {
            let fine = self.fine(b, k);
            let rho = fine.amp2 / fine.noise;
            // Inverse-variance weights: var(ν) ∝ 1/ρ.
            let w = if rho.is_finite() { rho } else { 0.0 };
            wsum += w;
            nu_acc += w * fine.nu;
            amp_acc += fine.amp2;
            noise_acc += fine.noise;
            info += 1.0 / self.crlb_var_bins2(self.per_sample_snr(fine.amp2, fine.noise));
        }
        let nu = if wsum > 0.0 { nu_acc / wsum } else { k as f64 };
        let snr = self.per_sample_snr(amp_acc, noise_acc);
        let bin = self.cfg.bin_hz();
        let eff = if self.cfg.direction.is_real() {
            snr / 2.0
        } else {
            snr
        };
        let block_snr_db = 10.0 * (eff * (n * kb) as f64).log10();
        let snr_db = 10.0 * snr.log10();
        let peak_hz = nu * bin;
        let sigma_hz = bin / info.sqrt();
        let finite = [snr_db, block_snr_db, peak_hz, sigma_hz]
            .iter()
            .all(|v| v.is_finite());
        let result = if !finite {
            Err(Invalid::NotANumber)
        } else if block_snr_db < self.cfg.min_block_snr_db {
            Err(Invalid::LowSnr {
                block_snr_db,
                min_db: self.cfg.min_block_snr_db,
            })
        } else if peak_hz < self.band_hz.0 || peak_hz > self.band_hz.1 {
            Err(Invalid::OutsideBand { peak_hz })
        } else if k == lo || k == hi {
            Err(Invalid::AtBandEdge {
                bin_hz: k as f64 * bin,
            })
        } else {
            Ok(match self.cfg.direction {
                Direction::Iq => peak_hz,
                Direction::RealShift { shift_hz } => peak_hz - shift_hz,
                Direction::RealUnsigned { assumed_sign } => assumed_sign.factor() * peak_hz,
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
        if self.cfg.direction.is_real() {
            crlb_var_real_hz2(n as f64, n, snr)
        } else {
            crlb_var_complex_hz2(n as f64, n, snr)
        }
    }

    fn fft_all(&mut self) -> Result<(), realfft::FftError> {
        let n = self.cfg.n;
        let (lo, _) = self.band_bins;
        self.power.iter_mut().for_each(|p| *p = 0.0);
        for b in 0..self.cfg.averaging_blocks {
            let x = &self.re[b * self.pad..b * self.pad + n];
            let spec = &mut self.spectra[b * self.spec_len..(b + 1) * self.spec_len];
            match &self.plan {
                Plan::Real(p) => {
                    if self.cfg.window == Window::Rectangular {
                        self.fft_in.copy_from_slice(x);
                    } else {
                        for ((d, s), w) in self.fft_in.iter_mut().zip(x).zip(&self.window) {
                            *d = s * w;
                        }
                    }
                    p.process_with_scratch(&mut self.fft_in, spec, &mut self.fft_scratch)?;
                }
                Plan::Complex(p) => {
                    let im = &self.im[b * self.pad..b * self.pad + n];
                    if self.cfg.window == Window::Rectangular {
                        for ((d, r), i) in spec.iter_mut().zip(x).zip(im) {
                            *d = Complex::new(*r, *i);
                        }
                    } else {
                        for (((d, r), i), w) in spec.iter_mut().zip(x).zip(im).zip(&self.window) {
                            *d = Complex::new(r * w, i * w);
                        }
                    }
                    p.process_with_scratch(spec, &mut self.fft_scratch);
                }
            }
            // Band bins are contiguous in the spectrum, except that an I/Q band crossing 0 Hz
            // starts in the negative half (indices N+lo..N) and continues at 0.
            let start = lo.rem_euclid(self.spec_len as i64) as usize;
            let first = (self.spec_len - start).min(self.power.len());
            let (p1, p2) = self.power.split_at_mut(first);
            for (p, c) in p1.iter_mut().zip(&spec[start..]) {
                *p += c.re * c.re + c.im * c.im;
            }
            for (p, c) in p2.iter_mut().zip(spec.iter()) {
                *p += c.re * c.re + c.im * c.im;
            }
        }
        Ok(())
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
        let r = &self.re[b * self.pad..(b + 1) * self.pad];
        if self.cfg.direction.is_real() {
            self.dtft.eval_real(r, nu)
        } else {
            let i = &self.im[b * self.pad..(b + 1) * self.pad];
            self.dtft.eval_complex(r, i, nu)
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
                        let fit = RealFit::solve(x[1], self.stats[b].sum, nu, n);
                        xm -= fit.leak(nu - 0.5, nu, n);
                        xp -= fit.leak(nu + 0.5, nu, n);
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
                amp2: fit.a.norm_sqr(),
                noise: ((st.energy - proj) / (nf - 3.0)).max(noise_floor(st.energy, nf)),
            }
        } else {
            let energy = st.energy;
            Fine {
                nu,
                amp2: x0.norm_sqr() / (nf * nf),
                noise: ((energy - x0.norm_sqr() / nf) / (nf - 1.0)).max(noise_floor(energy, nf)),
            }
        }
    }
}

/// (Σv², Σv, #|v| ≥ clip) of a segment, accumulated in four f32 lanes (one SSE register) so it vectorises
/// (segments are short: f32 partial sums keep ~1e-7 relative accuracy), totals in f64.
fn lane_stats(v: &[f32], clip: f32) -> (f64, f64, usize) {
    let (chunks, rest) = v.as_chunks::<4>();
    let (mut e, mut s, mut c) = ([0.0f32; 4], [0.0f32; 4], [0.0f32; 4]);
    for ch in chunks {
        for i in 0..4 {
            e[i] += ch[i] * ch[i];
            s[i] += ch[i];
            c[i] += if ch[i].abs() >= clip { 1.0 } else { 0.0 };
        }
    }
    let mut energy: f64 = e.iter().map(|&v| v as f64).sum();
    let mut sum: f64 = s.iter().map(|&v| v as f64).sum();
    // Exact: counts per lane stay far below 2²⁴.
    let mut clipped: usize = c.iter().map(|&v| v as usize).sum();
    for &r in rest {
        energy += (r as f64) * (r as f64);
        sum += r as f64;
        clipped += usize::from(r.abs() >= clip);
    }
    (energy, sum, clipped)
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

impl RealFit {
    fn solve(x0: Complex64, sum: f64, nu: f64, n: usize) -> Self {
        let nf = n as f64;
        let s2 = dirichlet(2.0 * nu, n);
        let s1 = dirichlet(nu, n);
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
