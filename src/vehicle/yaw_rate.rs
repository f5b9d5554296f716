//! The yaw rate read from the vehicle bus: units, sign factor, range and staleness.
//!
//! A yaw-rate sample arrives as the physical value of a DBC signal (`VEH_Dynamics.YawRate`
//! in `dbc/vehicle-example.dbc`, deg/s), stamped on the head clock. It is converted to rad/s
//! about +Z (SAE J670: positive turning right) as `value · factor · unit`, where `factor`
//! is e.g. −1 for a vehicle bus in ISO 8855 (positive to the left).
//!
//! [`YawRateMonitor`] keeps the newest sample and answers, for a head time, either a valid
//! yaw rate or why there is none: no sample yet, the newest one older than the timeout, the
//! newest one marked not available by its DBC (`NA` raw value), or outside the DBC range.
//! A bad newest sample is never replaced by an older good one and never by zero.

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
    pub fn rad_s_per_unit(self) -> f64 {
        match self {
            YawRateUnit::DegPerS => std::f64::consts::PI / 180.0,
            YawRateUnit::RadPerS => 1.0,
        }
    }

    /// The unit as written in config and DBC files.
    pub fn as_str(self) -> &'static str {
        match self {
            YawRateUnit::DegPerS => "deg/s",
            YawRateUnit::RadPerS => "rad/s",
        }
    }
}

/// How a physical signal value becomes a yaw rate in rad/s about +Z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawRateScale {
    /// Unit of the signal.
    pub unit: YawRateUnit,
    /// Factor applied to the signal (−1 flips ISO 8855 to SAE J670).
    pub factor: f64,
}

impl YawRateScale {
    /// `value · factor` in rad/s.
    pub fn to_rad_s(&self, value: f64) -> f64 {
        value * self.factor * self.unit.rad_s_per_unit()
    }
}

/// One decoded yaw-rate signal value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawRateReading {
    /// A physical value in the signal's unit (before `factor`).
    Value(f64),
    /// The frame carries the signal's not-available raw value (DBC `VAL_ … "NA"`).
    NotAvailable,
}

/// Why no yaw rate is in use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawRateFault {
    /// No yaw rate is configured (`[vehicle] source = "none"`).
    NotConfigured,
    /// No sample has arrived yet.
    NoData,
    /// The newest sample is older than the timeout.
    Stale {
        /// Its age at the query time, ms.
        age_ms: f64,
    },
    /// The newest sample is marked not available by its DBC.
    NotAvailable,
    /// The newest sample lies outside the signal's DBC range, or is not finite.
    OutOfRange {
        /// The value, in the signal's unit.
        value: f64,
    },
}

impl YawRateFault {
    /// The code on the bus (`TLDV_YawRate.YawRateState`): 1 not configured, 2 no data,
    /// 3 stale, 4 not available, 5 out of range (0 is "valid").
    pub fn code(self) -> u8 {
        match self {
            YawRateFault::NotConfigured => 1,
            YawRateFault::NoData => 2,
            YawRateFault::Stale { .. } => 3,
            YawRateFault::NotAvailable => 4,
            YawRateFault::OutOfRange { .. } => 5,
        }
    }
}

impl std::fmt::Display for YawRateFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            YawRateFault::NotConfigured => write!(f, "no yaw rate configured"),
            YawRateFault::NoData => write!(f, "no yaw-rate sample yet"),
            YawRateFault::Stale { age_ms } => {
                write!(f, "newest yaw-rate sample is {age_ms:.1} ms old")
            }
            YawRateFault::NotAvailable => {
                write!(f, "yaw rate marked not available (NA) by its DBC")
            }
            YawRateFault::OutOfRange { value } => {
                write!(f, "yaw rate {value} outside its DBC range")
            }
        }
    }
}

/// The yaw rate in use at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawRateStatus {
    /// A valid yaw rate, rad/s about +Z (positive turning right).
    Valid(f64),
    /// None, and why.
    Invalid(YawRateFault),
}

impl YawRateStatus {
    /// The yaw rate in rad/s, if valid.
    pub fn rad_s(&self) -> Option<f64> {
        match self {
            YawRateStatus::Valid(w) => Some(*w),
            YawRateStatus::Invalid(_) => None,
        }
    }

    /// The bus code: 0 valid, else [`YawRateFault::code`].
    pub fn code(&self) -> u8 {
        match self {
            YawRateStatus::Valid(_) => 0,
            YawRateStatus::Invalid(f) => f.code(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Newest {
    Good(f64),
    Bad(YawRateFault),
}

/// Tracks the newest yaw-rate sample on the head clock.
#[derive(Debug, Clone, PartialEq)]
pub struct YawRateMonitor {
    scale: YawRateScale,
    timeout_ns: u64,
    range: Option<(f64, f64)>,
    newest: Option<(u64, Newest)>,
}

impl YawRateMonitor {
    /// A monitor for a signal with `scale`, `timeout_ns` of head time, and the signal's
    /// physical DBC range `range` (`None`: the DBC gives none, e.g. `[0|0]`).
    pub fn new(scale: YawRateScale, timeout_ns: u64, range: Option<(f64, f64)>) -> Self {
        YawRateMonitor {
            scale,
            timeout_ns,
            range,
            newest: None,
        }
    }

    /// Take a sample stamped `t_ns` on the head clock. A sample older than the newest one
    /// held is ignored (out-of-order frames never roll the state back).
    pub fn push(&mut self, t_ns: u64, reading: YawRateReading) {
        if matches!(self.newest, Some((t, _)) if t_ns < t) {
            return;
        }
        let state = match reading {
            YawRateReading::NotAvailable => Newest::Bad(YawRateFault::NotAvailable),
            YawRateReading::Value(v) => {
                let in_range =
                    v.is_finite() && self.range.is_none_or(|(lo, hi)| (lo..=hi).contains(&v));
                if in_range {
                    Newest::Good(self.scale.to_rad_s(v))
                } else {
                    Newest::Bad(YawRateFault::OutOfRange { value: v })
                }
            }
        };
        self.newest = Some((t_ns, state));
    }

    /// The yaw rate in use at head time `now_ns`.
    pub fn status(&self, now_ns: u64) -> YawRateStatus {
        match self.newest {
            None => YawRateStatus::Invalid(YawRateFault::NoData),
            Some((t, state)) => {
                let age = now_ns.saturating_sub(t);
                if age > self.timeout_ns {
                    return YawRateStatus::Invalid(YawRateFault::Stale {
                        age_ms: age as f64 / 1e6,
                    });
                }
                match state {
                    Newest::Good(w) => YawRateStatus::Valid(w),
                    Newest::Bad(f) => YawRateStatus::Invalid(f),
                }
            }
        }
    }

    /// Head time of the newest sample, ns.
    pub fn newest_time_ns(&self) -> Option<u64> {
        self.newest.map(|(t, _)| t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DEG: YawRateScale = YawRateScale {
        unit: YawRateUnit::DegPerS,
        factor: 1.0,
    };
    const MS: u64 = 1_000_000;

    fn monitor() -> YawRateMonitor {
        YawRateMonitor::new(DEG, 100 * MS, Some((-300.0, 300.0)))
    }

    #[test]
    fn valid_sample_converts_degrees_to_radians() {
        let mut m = monitor();
        m.push(0, YawRateReading::Value(12.0));
        let w = m.status(10 * MS).rad_s().unwrap();
        // Exact conversion up to one rounding of the product.
        assert!((w - 12f64.to_radians()).abs() < 1e-15);
    }

    #[test]
    fn factor_flips_iso_8855_to_sae() {
        let scale = YawRateScale {
            unit: YawRateUnit::RadPerS,
            factor: -1.0,
        };
        let mut m = YawRateMonitor::new(scale, 100 * MS, None);
        m.push(0, YawRateReading::Value(0.25));
        assert_eq!(m.status(0), YawRateStatus::Valid(-0.25));
    }

    #[test]
    fn no_sample_is_no_data_not_zero() {
        assert_eq!(
            monitor().status(0),
            YawRateStatus::Invalid(YawRateFault::NoData)
        );
    }

    #[test]
    fn stale_after_the_timeout() {
        let mut m = monitor();
        m.push(5 * MS, YawRateReading::Value(3.0));
        assert!(
            m.status(105 * MS).rad_s().is_some(),
            "exactly at the timeout: still valid"
        );
        match m.status(106 * MS) {
            YawRateStatus::Invalid(YawRateFault::Stale { age_ms }) => {
                assert!((age_ms - 101.0).abs() < 1e-9)
            }
            s => panic!("expected stale, got {s:?}"),
        }
    }

    #[test]
    fn na_and_out_of_range_invalidate_even_after_a_good_sample() {
        let mut m = monitor();
        m.push(0, YawRateReading::Value(3.0));
        m.push(MS, YawRateReading::NotAvailable);
        assert_eq!(
            m.status(2 * MS),
            YawRateStatus::Invalid(YawRateFault::NotAvailable)
        );
        m.push(2 * MS, YawRateReading::Value(301.0));
        assert_eq!(
            m.status(2 * MS),
            YawRateStatus::Invalid(YawRateFault::OutOfRange { value: 301.0 })
        );
        m.push(3 * MS, YawRateReading::Value(f64::NAN));
        assert_eq!(m.status(3 * MS).code(), 5, "NaN counts as out of range");
        m.push(4 * MS, YawRateReading::Value(-2.0));
        assert!(m.status(4 * MS).rad_s().is_some(), "a good sample recovers");
    }

    #[test]
    fn older_sample_does_not_roll_back() {
        let mut m = monitor();
        m.push(10 * MS, YawRateReading::NotAvailable);
        m.push(5 * MS, YawRateReading::Value(1.0));
        assert_eq!(m.status(10 * MS).code(), 4);
        assert_eq!(m.newest_time_ns(), Some(10 * MS));
    }

    #[test]
    fn codes_are_distinct() {
        let faults = [
            YawRateFault::NotConfigured,
            YawRateFault::NoData,
            YawRateFault::Stale { age_ms: 1.0 },
            YawRateFault::NotAvailable,
            YawRateFault::OutOfRange { value: 0.0 },
        ];
        let mut codes: Vec<u8> = faults.iter().map(|f| f.code()).collect();
        codes.push(YawRateStatus::Valid(0.0).code());
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), 6);
    }

    proptest! {
        // Whatever the samples, the status is valid only if the newest sample is in range,
        // available and within the timeout; and then it is exactly that sample, scaled.
        #[test]
        fn valid_only_for_a_fresh_good_newest_sample(
            samples in prop::collection::vec((0u64..1_000, prop::option::of(-400.0f64..400.0)), 1..20),
            query in 0u64..1_200,
        ) {
            let mut m = monitor();
            let mut newest: Option<(u64, Option<f64>)> = None;
            for (t, v) in &samples {
                let t_ns = t * MS;
                m.push(t_ns, v.map_or(YawRateReading::NotAvailable, YawRateReading::Value));
                if newest.is_none_or(|(nt, _)| t_ns >= nt) {
                    newest = Some((t_ns, *v));
                }
            }
            let (nt, nv) = newest.unwrap();
            let now = query * MS;
            let fresh = now.saturating_sub(nt) <= 100 * MS;
            match (m.status(now), nv) {
                (YawRateStatus::Valid(w), Some(v)) => {
                    prop_assert!(fresh && v.abs() <= 300.0);
                    prop_assert_eq!(w, DEG.to_rad_s(v));
                }
                (YawRateStatus::Valid(_), None) => prop_assert!(false, "NA sample reported valid"),
                (YawRateStatus::Invalid(_), Some(v)) => prop_assert!(!fresh || v.abs() > 300.0),
                (YawRateStatus::Invalid(_), None) => {}
            }
        }
    }
}
