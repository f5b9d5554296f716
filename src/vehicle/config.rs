//! The `[vehicle]` config table: where the yaw rate (and, optionally, a coarse speed) comes
//! from and how to read them.
//!
//! ```toml
//! [vehicle]
//! source = "can:can1"              # "can:IFACE" | "log:PATH" | "sim" | "none"
//! dbc = "dbc/vehicle-example.dbc"  # absent = the embedded example
//! yaw_rate = { message = "VEH_Dynamics", signal = "YawRate", unit = "deg/s", factor = 1.0 }
//! speed = { message = "VEH_Dynamics", signal = "VehicleSpeed", unit = "km/h" }  # optional
//! timeout_ms = 100
//! ```

use super::signal::{Scale, SignalUnit};
use super::speed::SpeedUnit;
use super::yaw_rate::YawRateUnit;
use super::VehicleError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The example vehicle DBC, embedded (`dbc/vehicle-example.dbc`).
pub const EXAMPLE_VEHICLE_DBC: &str = include_str!("../../dbc/vehicle-example.dbc");

/// Longest accepted yaw-rate timeout, ms.
pub(crate) const MAX_TIMEOUT_MS: u64 = 60_000;

/// Where the yaw rate comes from.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum VehicleSource {
    /// A live CAN interface (`can:IFACE`).
    Can(String),
    /// A candump log on the head clock (`log:PATH`), merged by time with file and sim inputs.
    Log(PathBuf),
    /// The simulated head's scenario (`sim`).
    Sim,
    /// No yaw rate (`none`): reference points with a lever arm are invalid.
    #[default]
    None,
}

impl TryFrom<String> for VehicleSource {
    type Error = VehicleError;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        let bad = |why: &str| VehicleError::Invalid {
            key: "vehicle.source".into(),
            why: format!("= {s:?} {why}"),
        };
        match s.as_str() {
            "sim" => Ok(VehicleSource::Sim),
            "none" => Ok(VehicleSource::None),
            _ => {
                if let Some(iface) = s.strip_prefix("can:") {
                    if iface.is_empty() || iface.len() > 15 || iface.contains(['/', ' ']) {
                        return Err(bad("needs an interface name of 1..=15 characters"));
                    }
                    Ok(VehicleSource::Can(iface.to_string()))
                } else if let Some(path) = s.strip_prefix("log:") {
                    if path.is_empty() {
                        return Err(bad("needs a path after `log:`"));
                    }
                    Ok(VehicleSource::Log(PathBuf::from(path)))
                } else {
                    Err(bad(
                        "must be \"can:IFACE\", \"log:PATH\", \"sim\" or \"none\"",
                    ))
                }
            }
        }
    }
}

impl From<VehicleSource> for String {
    fn from(s: VehicleSource) -> String {
        s.to_string()
    }
}

impl std::fmt::Display for VehicleSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            VehicleSource::Can(i) => write!(f, "can:{i}"),
            VehicleSource::Log(p) => write!(f, "log:{}", p.display()),
            VehicleSource::Sim => f.write_str("sim"),
            VehicleSource::None => f.write_str("none"),
        }
    }
}

/// `[vehicle] yaw_rate` or `speed`: which signal of the vehicle DBC carries it and how to
/// read it (`U`: the kind's units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, bound(deserialize = "U: Deserialize<'de>"))]
pub struct SignalConfig<U> {
    /// DBC message name.
    pub message: String,
    /// DBC signal name.
    pub signal: String,
    /// Unit of the signal ("deg/s" or "rad/s" for the yaw rate; "m/s", "km/h" or "mph" for
    /// the speed).
    pub unit: U,
    /// Factor applied to the signal (−1 for a yaw rate positive to the left, ISO 8855).
    #[serde(default = "one")]
    pub factor: f64,
}

/// `[vehicle] yaw_rate`.
pub type YawRateSignalConfig = SignalConfig<YawRateUnit>;
/// `[vehicle] speed`.
pub type SpeedSignalConfig = SignalConfig<SpeedUnit>;

fn one() -> f64 {
    1.0
}

impl Default for SignalConfig<YawRateUnit> {
    fn default() -> Self {
        SignalConfig {
            message: "VEH_Dynamics".into(),
            signal: "YawRate".into(),
            unit: YawRateUnit::DegPerS,
            factor: 1.0,
        }
    }
}

impl Default for SignalConfig<SpeedUnit> {
    /// The example DBC's `VEH_Dynamics.VehicleSpeed` in km/h.
    fn default() -> Self {
        SignalConfig {
            message: "VEH_Dynamics".into(),
            signal: "VehicleSpeed".into(),
            unit: SpeedUnit::KmPerH,
            factor: 1.0,
        }
    }
}

impl<U: SignalUnit> SignalConfig<U> {
    /// The scale, after checking the factor (finite, non-zero); `key` names the table in
    /// errors (`vehicle.yaw_rate`, `vehicle.speed`).
    pub fn scale(&self, key: &str) -> Result<Scale<U>, VehicleError> {
        if !self.factor.is_finite() || self.factor == 0.0 || self.factor.abs() > 1e6 {
            return Err(VehicleError::Invalid {
                key: format!("{key}.factor"),
                why: format!(
                    "= {} must be a finite, non-zero number within ±1e6",
                    self.factor
                ),
            });
        }
        Ok(Scale {
            unit: self.unit,
            factor: self.factor,
        })
    }
}

/// The `[vehicle]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    /// Where the yaw rate comes from.
    pub source: VehicleSource,
    /// The vehicle DBC (absent: [`EXAMPLE_VEHICLE_DBC`]).
    pub dbc: Option<PathBuf>,
    /// The yaw-rate signal.
    pub yaw_rate: YawRateSignalConfig,
    /// The coarse speed signal (e.g. wheel speed), optional: it resolves the Doppler aliases
    /// at start-up and after a lost lock.
    pub speed: Option<SpeedSignalConfig>,
    /// A yaw-rate or speed sample older than this (head time) is stale, ms.
    pub timeout_ms: u64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            source: VehicleSource::None,
            dbc: None,
            yaw_rate: YawRateSignalConfig::default(),
            speed: None,
            timeout_ms: 100,
        }
    }
}

impl VehicleConfig {
    /// Check the values (the source was checked when parsed).
    pub fn validate(&self) -> Result<(), VehicleError> {
        self.yaw_rate.scale("vehicle.yaw_rate")?;
        if let Some(s) = &self.speed {
            s.scale("vehicle.speed")?;
        }
        if self.timeout_ms == 0 || self.timeout_ms > MAX_TIMEOUT_MS {
            return Err(VehicleError::Invalid {
                key: "vehicle.timeout_ms".into(),
                why: format!("= {} must lie in 1..={MAX_TIMEOUT_MS}", self.timeout_ms),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_source_form() {
        let parse = |s: &str| VehicleSource::try_from(s.to_string());
        assert_eq!(
            parse("can:can1").unwrap(),
            VehicleSource::Can("can1".into())
        );
        assert_eq!(
            parse("log:drive.log").unwrap(),
            VehicleSource::Log("drive.log".into())
        );
        assert_eq!(parse("sim").unwrap(), VehicleSource::Sim);
        assert_eq!(parse("none").unwrap(), VehicleSource::None);
        for bad in ["can:", "log:", "udp://x", "can:a_very_long_iface_name", ""] {
            let e = parse(bad).unwrap_err().to_string();
            assert!(e.contains("vehicle.source"), "{bad}: {e}");
        }
        assert_eq!(parse("can:vcan1").unwrap().to_string(), "can:vcan1");
    }

    #[test]
    fn toml_form_with_defaults_and_unknown_keys() {
        let c: VehicleConfig = toml::from_str(
            r#"source = "can:can1"
               yaw_rate = { message = "M", signal = "S", unit = "rad/s", factor = -1 }"#,
        )
        .unwrap();
        assert_eq!(c.timeout_ms, 100);
        assert_eq!(c.yaw_rate.unit, YawRateUnit::RadPerS);
        assert_eq!(c.yaw_rate.factor, -1.0);
        c.validate().unwrap();
        let e = toml::from_str::<VehicleConfig>(
            "yaw_rate = { message = \"M\", signal = \"S\", unit = \"deg/h\" }",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("deg/h"), "{e}");
        assert!(toml::from_str::<VehicleConfig>("timeout = 3").is_err());
        let c = VehicleConfig {
            timeout_ms: 0,
            ..Default::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("vehicle.timeout_ms"));
        let mut c = VehicleConfig::default();
        c.yaw_rate.factor = 0.0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("vehicle.yaw_rate.factor"));
    }

    #[test]
    fn speed_is_optional_and_its_errors_name_the_key() {
        let c: VehicleConfig = toml::from_str("source = \"sim\"").unwrap();
        assert_eq!(c.speed, None);
        let c: VehicleConfig = toml::from_str(
            r#"speed = { message = "VEH_Dynamics", signal = "VehicleSpeed", unit = "mph", factor = 1.02 }"#,
        )
        .unwrap();
        let s = c.speed.clone().unwrap();
        assert_eq!((s.unit, s.factor), (SpeedUnit::Mph, 1.02));
        c.validate().unwrap();
        let e = toml::from_str::<VehicleConfig>(
            r#"speed = { message = "M", signal = "S", unit = "knots" }"#,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("vehicle.speed.unit") && e.contains("knots"),
            "{e}"
        );
        let e = toml::from_str::<VehicleConfig>(
            r#"speed = { message = "M", signal = "S", unit = "m/s", offset = 1 }"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("offset"), "{e}");
        assert!(
            toml::from_str::<VehicleConfig>(r#"speed = { message = "M", unit = "m/s" }"#)
                .unwrap_err()
                .to_string()
                .contains("signal")
        );
        let mut c = VehicleConfig {
            speed: Some(SpeedSignalConfig::default()),
            ..Default::default()
        };
        c.speed.as_mut().unwrap().factor = f64::INFINITY;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("vehicle.speed.factor"), "{e}");
    }

    #[test]
    fn example_dbc_has_the_default_signal() {
        let db = crate::codec::Database::from_dbc_str(EXAMPLE_VEHICLE_DBC).unwrap();
        let d = YawRateSignalConfig::default();
        let m = db.message_by_name(&d.message).unwrap();
        let s = &m.signals[m.signal_index(&d.signal).unwrap()];
        assert_eq!(s.unit, "deg/s");
        let d = SpeedSignalConfig::default();
        let s = &m.signals[m.signal_index(&d.signal).unwrap()];
        assert_eq!(s.unit, "km/h");
    }
}
