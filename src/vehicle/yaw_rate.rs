//! The yaw rate's unit: the vehicle bus gives it in deg/s or rad/s; the gateway uses rad/s
//! about +Z (SAE J670: positive turning right), `value · factor · unit`, where `factor` is
//! e.g. −1 for a vehicle bus in ISO 8855 (positive to the left). Sample handling (stale, NA,
//! range) is the shared [`super::signal`] monitor.

use super::signal::{Scale, SignalFault, SignalMonitor, SignalReading, SignalStatus, SignalUnit};
use serde::{Deserialize, Serialize};

/// Unit of the yaw-rate signal on the vehicle bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum YawRateUnit {
    /// Degrees per second.
    #[default]
    #[serde(rename = "deg/s")]
    DegPerS,
    /// Radians per second.
    #[serde(rename = "rad/s")]
    RadPerS,
}

impl YawRateUnit {
    /// Radians per second per unit.
    pub(crate) fn rad_s_per_unit(self) -> f64 {
        match self {
            YawRateUnit::DegPerS => std::f64::consts::PI / 180.0,
            YawRateUnit::RadPerS => 1.0,
        }
    }
}

impl SignalUnit for YawRateUnit {
    fn si_per_unit(self) -> f64 {
        self.rad_s_per_unit()
    }

    fn as_str(self) -> &'static str {
        match self {
            YawRateUnit::DegPerS => "deg/s",
            YawRateUnit::RadPerS => "rad/s",
        }
    }

    fn from_dbc(unit: &str) -> Option<Self> {
        match unit.trim() {
            "deg/s" | "°/s" | "degree/s" => Some(YawRateUnit::DegPerS),
            "rad/s" => Some(YawRateUnit::RadPerS),
            _ => None,
        }
    }
}

/// How a yaw-rate signal value becomes rad/s about +Z.
pub type YawRateScale = Scale<YawRateUnit>;
/// One decoded yaw-rate value.
pub type YawRateReading = SignalReading;
/// Why no yaw rate is in use.
pub type YawRateFault = SignalFault;
/// The yaw rate in use at one instant (rad/s).
pub type YawRateStatus = SignalStatus;
/// Tracks the newest yaw-rate sample on the head clock.
pub type YawRateMonitor = SignalMonitor;
