//! Per-beam Doppler frequency estimation from raw samples (DESIGN §2, issue 3 item 1).
//!
//! This module owns the path *block of samples → signed Doppler frequency, SNR, validity*:
//! window → FFT (planned once) → averaged power over K blocks → peak search in a band →
//! sub-bin interpolation (Aboutanios–Mulgrew by default, or a three-bin estimator) → SNR from
//! a least-squares tone fit → validity. Real input gets a fit of the negative-frequency image
//! and DC so the estimate stays unbiased near DC and Nyquist.
//!
//! Speckle broadens the line (a Lorentzian, 0.2–1.5 % of the Doppler wide): each block's line
//! width is measured from the samples and smoothed over ~16 blocks; a line wider than
//! [`WIDE_LINE_BINS`] is gated on its power integrated over the line (not the fitted tone's)
//! and estimated at its power centroid; and `sigma_hz` adds the scatter the width causes
//! ([`KAPPA`]·Γ bins²) to the CRLB, so it stays the standard deviation of the error under
//! speckle too. A pure tone takes exactly the path it took before.
//!
//! ```
//! use tldv::dsp::{BeamEstimator, EstimatorConfig};
//! use tldv::head::sampling::SamplingMode;
//! let cfg = EstimatorConfig { fs_hz: 10e6, n: 1024, direction: SamplingMode::Iq,
//!                             ..Default::default() };
//! let mut est = BeamEstimator::new(&cfg).unwrap();
//! let f = 1.234_5e6;
//! let iq: Vec<f32> = (0..1024).flat_map(|i| {
//!     let ph = 2.0 * std::f64::consts::PI * f * i as f64 / 10e6;
//!     [ph.cos() as f32, ph.sin() as f32]
//! }).collect();
//! let e = est.estimate_iq_f32(&iq);
//! assert!((e.result.unwrap() - f).abs() < 1.0);
//! ```
//!
//! The `tldv estimate --json` line of one block:
//!
//! ```text
//! {"block":0,"valid":true,"frequency_hz":1234500.02,"snr_db":20.0,"block_snr_db":50.1,"peak_hz":1234500.02,"sigma_hz":3.1,"line_width_hz":0.4,"line_snr_db":50.0,"sign_assumed":false}
//! {"block":1,"valid":false,"reason":"low-snr","message":"low SNR: 9.2 dB < 18.0 dB",...}
//! ```

mod config;
mod dtft;
mod estimator;
mod fft;
mod interp;
mod line;
mod simd;

pub use crate::head::sampling::Sign;
pub use config::{EstimatorConfig, EstimatorKind, Window};
pub use dtft::Dtft;
pub use estimator::{BeamEstimator, Estimate, FftPlans, Invalid, Sample, WIDE_LINE_BINS};
pub use interp::{
    crlb_var_complex_hz2, crlb_var_hz2, crlb_var_real_hz2, jacobsen, macleod, quinn2,
    three_bin_offset,
};
pub use line::KAPPA;

/// Errors of this module (configuration only: bad blocks give `Invalid`, not errors).
#[derive(Debug, thiserror::Error)]
pub enum DspError {
    /// A configuration field is out of range or inconsistent.
    #[error("dsp config: `{field}`: {message}")]
    Config {
        /// The offending field.
        field: &'static str,
        /// What is wrong and what is accepted.
        message: String,
    },
}
