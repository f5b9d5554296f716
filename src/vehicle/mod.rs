//! Vehicle-level output: the head's mounting, reference points, the yaw rate from the vehicle
//! bus, and the mounting calibration from straight driving.
//!
//! Owns, pure and synchronous (time is an argument):
//! - [`Mounting`]: `v_vehicle = R · v_head`, `R = Rz(yaw) · Ry(pitch) · Rx(roll)` (SAE J670:
//!   X forward, Y right, Z down; positive yaw turns the head's X to the right, positive pitch
//!   raises its nose), the head's position (lever arm) in the vehicle frame;
//! - reference points ([`points`]): `v_P = v_H + ω × (r_P − r_H)` with the yaw rate `ω`
//!   about +Z (positive turning right), slip `atan2(vy, vx)` per point;
//! - the vehicle-bus signals ([`signal`], [`decode`]): the yaw rate ([`yaw_rate`], rad/s) and
//!   the optional coarse speed ([`speed`], m/s), DBC signal → SI with unit and factor,
//!   stale / not-available / out-of-range → invalid, never zero;
//! - the stage of one cycle ([`VehicleStage`]): head velocity (after the filter) → vehicle
//!   axes → reference points;
//! - the calibration estimator ([`calibrate`]): yaw and pitch of the head with σ from
//!   straight driving (roll cannot be seen from it);
//! - a recorded vehicle bus ([`log`]) replayed in step with the head's records;
//! - the `[mounting]`, `[[reference_points]]` and `[vehicle]` config tables.

pub mod calibrate;
pub mod config;
pub(crate) mod decode;
pub(crate) mod log;
pub(crate) mod mounting;
pub(crate) mod points;
pub mod signal;
pub(crate) mod speed;
pub(crate) mod stage;
pub(crate) mod yaw_rate;

pub use calibrate::{
    Calibration, CalibrationError, CalibrationSettings, CalibrationYaw, Calibrator,
};
pub use config::{
    SignalConfig, SpeedSignalConfig, VehicleConfig, VehicleSource, YawRateSignalConfig,
    EXAMPLE_VEHICLE_DBC,
};
pub use decode::{SignalCodec, YawRateCodec};
pub use log::{VehicleLog, VehicleLogError};
pub(crate) use mounting::yaw_lever;
pub use mounting::{Mounting, MountingConfig};
pub use points::{
    build_points, PointOutput, ReferencePoint, ReferencePointConfig, MAX_REFERENCE_POINTS,
};
pub use signal::{Scale, SignalFault, SignalMonitor, SignalReading, SignalStatus, SignalUnit};
pub use speed::SpeedUnit;
pub use stage::{AxisVelocity, SlipGate, VehicleOutput, VehicleStage};
pub use yaw_rate::{
    YawRateFault, YawRateMonitor, YawRateReading, YawRateScale, YawRateStatus, YawRateUnit,
};

use thiserror::Error;

/// Errors of this module.
#[derive(Debug, Error)]
pub enum VehicleError {
    /// A config value is out of range or inconsistent.
    #[error("`{key}` {why}")]
    Invalid {
        /// The key, e.g. `mounting.pitch_deg` or `reference_points[2].name`.
        key: String,
        /// What is wrong and what is accepted.
        why: String,
    },
    /// A configured signal (yaw rate, speed) is not usable in the vehicle DBC.
    #[error("vehicle DBC message {message} signal {signal}: {why}")]
    Signal {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// What is wrong.
        why: String,
    },
    /// The vehicle DBC could not be loaded.
    #[error("vehicle DBC {path}: {source}")]
    Dbc {
        /// The file (`<embedded example>` for the built-in one).
        path: String,
        /// The codec error.
        #[source]
        source: crate::codec::DbcError,
    },
    /// A vehicle-bus frame (yaw rate, speed) could not be decoded or encoded.
    #[error("vehicle-bus frame")]
    Frame {
        /// The codec error.
        #[source]
        source: crate::codec::FrameError,
    },
}
