//! Several laser heads on one rigid body (issue 24): one body state from all of them, the
//! yaw rate (and, with three heads or more, the pitch and roll rates) with no gyro, and the
//! velocity at any point. The pure-math core only: no config, bus or service here.
//!
//! # The model
//!
//! Every head `i` sits at lever arm `rᵢ` from the vehicle origin (vehicle axes, SAE J670: X
//! forward, Y right, Z down) and measures, in vehicle axes (its mounting already applied),
//! the velocity of its own point:
//!
//! ```text
//! zᵢ = v + ω × rᵢ + nᵢ,      nᵢ ~ N(0, Rᵢ)
//! ```
//!
//! The state at the origin is `x = [v, a, θ, θ̇]`: the velocity and its rate
//! (constant-acceleration model, white jerk of density `jerk_mps3²` per axis, as
//! `filter::axis` does per axis), and the angular rate `ω = U θ` with its rate (white angular
//! jerk of density `angular_jerk_radps3²`). With `v` unknown, ω shows only through
//! `ω × (rᵢ − r₀)`: a rotation about an axis parallel to every head difference changes no
//! difference and is unobservable. `U` is an orthonormal basis of the directions the heads
//! see ([`Observability`]): two heads along X see yaw (from their lateral velocities) and
//! pitch (from their vertical ones), not roll; roll needs heads apart in Y or Z; three heads
//! not on one line see all three. The unseen directions are kept out of the state (pinned at
//! 0); what they could leak into an output is added to its σ. The directions the heads
//! counting *now* cannot see (one head stale or disagreeing) stay in the state but are held
//! within twice `unobserved_rate_sigma_radps` by a pseudo-measurement, so that a head lost
//! for the rest of a drive does not let their variance grow without bound.
//!
//! Each measurement is folded in at its own time: predict to `t` (`F`, `Q` of the CA model),
//! innovation `ν = zᵢ − H x`, `S = H P Hᵀ + Rᵢ`, `H = [I, 0, −[rᵢ]× U, 0]`; a measurement with
//! `√(νᵀ S⁻¹ ν)` beyond `gate_sigma` is rejected and counted against its head
//! ([`HeadStatus::Disagreeing`] after `disagree_after` in a row); otherwise the Kalman update
//! (Joseph form).
//!
//! Outputs at any `t` are predictions: the rates, and `v_P = v + ω × r_P` with its 3×3
//! covariance at any point. Validity is per component and structural: only the heads
//! accepted within `stale_ms` and not disagreeing count, and an output is valid only when
//! they determine it (see [`outputs`]).
//!
//! # What two heads cannot tell
//!
//! With two heads, a bias of one head is mostly indistinguishable from a rate: the heads'
//! difference is `ω × d`, and only its component along `d` (the rigid distance between
//! them, `Δv · d = 0`) is a check. The gate rejects a sudden jump, but a bias the state has
//! absorbed (present from the start, growing slowly, or let back in once the other head's
//! silence has widened the prediction) shifts the yaw rate by its least-squares share
//! (`b d_x / |d|²` for a lateral bias `b`). Three heads not on one line over-determine the
//! lateral velocities and flag it. A head that disagrees from the very start is a
//! calibration check's job (issue 24, item 5), not the gate's: the gate compares with the
//! state the heads built together.

pub mod filter;
pub mod heads;
pub mod observability;
pub mod outputs;
pub mod settings;
pub mod yaw_sensor;

#[cfg(test)]
mod tests;

pub use filter::{RigidBodyFilter, Verdict, MAX_HEADS};
pub use heads::{HeadCounters, HeadReport, HeadStatus};
pub use observability::Observability;
pub use outputs::{BodyRates, PointVelocity, RateEstimate, LEAK_TOLERANCE};
pub use settings::FusionSettings;

use thiserror::Error;

/// Errors of the rigid-body filter: bad construction, or a measurement refused as input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FusionError {
    /// No lever arm given.
    #[error("no heads")]
    NoHeads,
    /// More than [`MAX_HEADS`] heads.
    #[error("{0} heads, at most {MAX_HEADS} are supported")]
    TooManyHeads(usize),
    /// A lever arm with a non-finite component.
    #[error("head {head}: lever arm is not finite")]
    BadLeverArm {
        /// The head's index.
        head: usize,
    },
    /// A setting out of range.
    #[error("`{key}` {why}")]
    Setting {
        /// The setting.
        key: &'static str,
        /// What is wrong.
        why: String,
    },
    /// A head index the filter was not built with.
    #[error("head {0} is not one of the filter's heads")]
    UnknownHead(usize),
    /// A velocity with a NaN or infinite component.
    #[error("head {head}: velocity is not finite")]
    NonFinite {
        /// The head's index.
        head: usize,
    },
    /// A covariance that is not finite, symmetric and positive definite.
    #[error("head {head}: covariance is not symmetric positive definite")]
    NotPositiveDefinite {
        /// The head's index.
        head: usize,
    },
    /// A measurement older than the state (the filter does not go back in time).
    #[error("head {head}: measurement at {t_ns} ns is older than the state at {state_ns} ns")]
    OutOfOrder {
        /// The head's index.
        head: usize,
        /// The measurement's time.
        t_ns: u64,
        /// The state's time.
        state_ns: u64,
    },
}
