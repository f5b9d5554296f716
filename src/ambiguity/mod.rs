//! Doppler ambiguity beyond the sampled band: which true shift each beam saw, whether a new
//! measurement is physically plausible, and when the gateway may trust a speed at all.
//!
//! A sampled Doppler is known only modulo fs (I/Q, real with shift) or folded at 0 and fs/2
//! (real unsigned). Above the band the tone aliases: at 40 MS/s I/Q, 45 m/s straight ahead
//! reads as −31.4 m/s with every beam consistent with the others. This module owns
//!
//! - the aliasing model of each sampling mode ([`SamplingMode`](crate::head::sampling::SamplingMode): forward, and every true shift a
//!   reported one allows);
//! - the resolution of one measurement against a prior — a filter's prediction with its σ,
//!   or a coarse speed from the vehicle bus — using the physical limits of `[ambiguity]`
//!   and the beams' consistency with each other ([`Resolver`]);
//! - the lock: acquired in band at start-up (or from a coarse speed), kept by tracking,
//!   lost after persistent ambiguity, with counters of what was refused ([`Lock`]);
//! - the speed range with tracking that `tldv design` and `tldv check` print
//!   ([`tracking_range`]).
//!
//! Pure and allocation-free per measurement; time comes in as head nanoseconds.
//!
//! ```
//! use tldv::ambiguity::{AmbiguityConfig, Measured, Prior, Resolver, Selection, Verdict};
//! use tldv::head::sampling::SamplingMode;
//! use tldv::physics::geometry::{Attitude, GeometryConfig};
//! use nalgebra::Vector3;
//! let g = GeometryConfig::default().build()?;
//! let r = Resolver::new(&g, &AmbiguityConfig::default())?;
//! // 45 m/s straight ahead, sampled I/Q at 40 MS/s: every beam aliases.
//! let truth = g.forward(&Vector3::new(45.0, 0.0, 0.0), &Attitude::LEVEL);
//! let seen: Vec<f64> = truth.iter().map(|&f| SamplingMode::Iq.observe(f, 40e6, tldv::dsp::Sign::Positive)).collect();
//! let m = Measured { sampling: SamplingMode::Iq, fs_hz: 40e6, doppler_hz: &seen, valid: &[true; 3], sigma_hz: &[Some(1e3); 3], fold_guard_hz: &[] };
//! // As measured it is −31.4 m/s, a reverse speed no car does: refused.
//! assert!(!r.resolve(&m, None, Selection::Track).verdict.is_accepted());
//! // With a coarse speed of 44 m/s it unwraps to 45 m/s.
//! let res = r.resolve(&m, Some(&Prior::from_coarse_speed(44.0, r.config())), Selection::Unique);
//! assert_eq!(res.verdict, Verdict::Unwrapped);
//! assert!((res.solution.unwrap().velocity.x - 45.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod alias;
mod config;
mod lock;
mod predict;
mod range;
mod resolve;
#[cfg(test)]
mod sweep_tests;

pub use alias::{fold, wrap, TooManyCandidates, MAX_CANDIDATES};
pub use config::{Acquire, AmbiguityConfig};
pub use lock::{Basis, Counters, Lock, LockState, Step};
pub use predict::Predictor;
pub use range::{tracking_range, TrackingLimits, TrackingRange};
pub use resolve::{Measured, Prior, Reason, Resolution, Resolver, Selection, Verdict};

use thiserror::Error;

/// Errors of this module (configuration only: measurements give a [`Verdict`]).
#[derive(Debug, Error, PartialEq)]
pub enum AmbiguityError {
    /// A `[ambiguity]` value is out of range.
    #[error("ambiguity.{key} {why}")]
    Config {
        /// The key.
        key: &'static str,
        /// What is wrong and what is accepted.
        why: String,
    },
}
