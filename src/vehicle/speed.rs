//! The coarse speed's unit (`[vehicle] speed`, e.g. wheel speed): m/s, km/h or mph on the
//! vehicle bus, m/s in the gateway, `value · factor · unit`. It only resolves the Doppler
//! aliases at start-up and after a lost lock (see `crate::ambiguity`); sample handling
//! (stale, NA, range) is the shared [`super::signal`] monitor.

use super::signal::SignalUnit;
use super::VehicleError;
use serde::{Deserialize, Serialize};

/// Unit of the speed signal on the vehicle bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum SpeedUnit {
    /// Metres per second.
    MPerS,
    /// Kilometres per hour.
    KmPerH,
    /// Miles per hour.
    Mph,
}

impl SignalUnit for SpeedUnit {
    fn si_per_unit(self) -> f64 {
        match self {
            SpeedUnit::MPerS => 1.0,
            SpeedUnit::KmPerH => 1.0 / 3.6,
            // International mile: 1609.344 m.
            SpeedUnit::Mph => 1609.344 / 3600.0,
        }
    }

    fn as_str(self) -> &'static str {
        match self {
            SpeedUnit::MPerS => "m/s",
            SpeedUnit::KmPerH => "km/h",
            SpeedUnit::Mph => "mph",
        }
    }

    fn from_dbc(unit: &str) -> Option<Self> {
        match unit.trim() {
            "m/s" => Some(SpeedUnit::MPerS),
            "km/h" | "kph" | "kmh" => Some(SpeedUnit::KmPerH),
            "mph" | "mi/h" => Some(SpeedUnit::Mph),
            _ => None,
        }
    }
}

impl TryFrom<String> for SpeedUnit {
    type Error = VehicleError;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        match s.as_str() {
            "m/s" => Ok(SpeedUnit::MPerS),
            "km/h" => Ok(SpeedUnit::KmPerH),
            "mph" => Ok(SpeedUnit::Mph),
            _ => Err(VehicleError::Invalid {
                key: "vehicle.speed.unit".into(),
                why: format!("= {s:?} must be \"m/s\", \"km/h\" or \"mph\""),
            }),
        }
    }
}

impl From<SpeedUnit> for String {
    fn from(u: SpeedUnit) -> String {
        u.as_str().to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::signal::{Scale, SignalMonitor, SignalReading, SignalStatus};

    #[test]
    fn units_convert_to_m_s() {
        // Exact definitions; 1e-12 m/s covers one rounding of each product.
        let s = |unit, v| Scale { unit, factor: 1.0 }.to_si(v);
        assert!((s(SpeedUnit::KmPerH, 162.0) - 45.0).abs() < 1e-12);
        assert!((s(SpeedUnit::Mph, 100.0) - 44.704).abs() < 1e-12);
        assert_eq!(s(SpeedUnit::MPerS, 3.5), 3.5);
    }

    #[test]
    fn unknown_unit_names_the_key() {
        let e = SpeedUnit::try_from("kph".to_string())
            .unwrap_err()
            .to_string();
        assert!(e.contains("vehicle.speed.unit") && e.contains("kph"), "{e}");
        assert_eq!(SpeedUnit::from_dbc(" km/h "), Some(SpeedUnit::KmPerH));
        assert_eq!(SpeedUnit::from_dbc("deg/s"), None);
    }

    #[test]
    fn na_stale_and_out_of_range_speed_is_none() {
        const MS: u64 = 1_000_000;
        let scale = Scale {
            unit: SpeedUnit::KmPerH,
            factor: 1.0,
        };
        let mut m = SignalMonitor::new(scale, 100 * MS, Some((0.0, 655.0)));
        m.push(0, SignalReading::Value(36.0));
        // 36 km/h = 10 m/s, one rounding (1e-12).
        assert!((m.status(0).value().unwrap() - 10.0).abs() < 1e-12);
        assert_eq!(m.status(101 * MS).value(), None, "stale after 100 ms");
        m.push(110 * MS, SignalReading::NotAvailable);
        assert_eq!(m.status(110 * MS).value(), None, "NA");
        m.push(120 * MS, SignalReading::Value(-1.0));
        assert!(
            matches!(m.status(120 * MS), SignalStatus::Invalid(_)),
            "below range"
        );
        m.push(130 * MS, SignalReading::Value(700.0));
        assert_eq!(m.status(130 * MS).value(), None, "above range");
    }
}
