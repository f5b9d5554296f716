//! A signal read from the vehicle bus (the yaw rate, the coarse speed): unit, factor, range and
//! staleness, shared by every such signal.
//!
//! A sample arrives as the physical value of a DBC signal, stamped on the head clock. It is
//! converted to SI (rad/s, m/s) as `value · factor · unit` ([`Scale`], with a [`SignalUnit`]
//! such as [`super::YawRateUnit`] or [`super::SpeedUnit`]).
//!
//! [`SignalMonitor`] keeps the newest sample and answers, for a head time, either a valid
//! value or why there is none: no sample yet, the newest one older than the timeout, the
//! newest one marked not available by its DBC (`NA` raw value), or outside the DBC range.
//! A bad newest sample is never replaced by an older good one and never by zero.

/// The unit of a vehicle-bus signal: how it converts to SI and how DBC files name it.
pub trait SignalUnit: Copy + PartialEq + std::fmt::Debug {
    /// SI units (rad/s, m/s) per unit.
    fn si_per_unit(self) -> f64;
    /// The unit as written in config files.
    fn as_str(self) -> &'static str;
    /// The unit a DBC unit string names, if it is one of this kind's.
    fn from_dbc(unit: &str) -> Option<Self>;
}

/// How a physical signal value becomes an SI value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale<U> {
    /// Unit of the signal.
    pub unit: U,
    /// Factor applied to the signal (e.g. −1 flips an ISO 8855 yaw rate to SAE J670).
    pub factor: f64,
}

impl<U: SignalUnit> Scale<U> {
    /// `value · factor` in SI units.
    pub fn to_si(self, value: f64) -> f64 {
        value * self.factor * self.unit.si_per_unit()
    }
}

/// One decoded signal value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SignalReading {
    /// A physical value in the signal's unit (before `factor`).
    Value(f64),
    /// The frame carries the signal's not-available raw value (DBC `VAL_ … "NA"`).
    NotAvailable,
}

/// Why no value of a signal is in use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SignalFault {
    /// The signal is not configured (`[vehicle] source = "none"`, or no `speed`).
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

impl SignalFault {
    /// The code on the bus (`TLDV_YawRate.YawRateState`): 1 not configured, 2 no data,
    /// 3 stale, 4 not available, 5 out of range (0 is "valid").
    pub fn code(self) -> u8 {
        match self {
            SignalFault::NotConfigured => 1,
            SignalFault::NoData => 2,
            SignalFault::Stale { .. } => 3,
            SignalFault::NotAvailable => 4,
            SignalFault::OutOfRange { .. } => 5,
        }
    }
}

impl std::fmt::Display for SignalFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SignalFault::NotConfigured => write!(f, "not configured"),
            SignalFault::NoData => write!(f, "no sample yet"),
            SignalFault::Stale { age_ms } => write!(f, "newest sample is {age_ms:.1} ms old"),
            SignalFault::NotAvailable => write!(f, "marked not available (NA) by its DBC"),
            SignalFault::OutOfRange { value } => write!(f, "{value} outside its DBC range"),
        }
    }
}

/// The value of a signal in use at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SignalStatus {
    /// A valid value, SI units (rad/s about +Z for the yaw rate, m/s for the speed).
    Valid(f64),
    /// None, and why.
    Invalid(SignalFault),
}

impl SignalStatus {
    /// The value in SI units, if valid.
    pub fn value(&self) -> Option<f64> {
        match self {
            SignalStatus::Valid(w) => Some(*w),
            SignalStatus::Invalid(_) => None,
        }
    }

    /// The yaw rate in rad/s, if valid (the same as [`SignalStatus::value`]).
    pub(crate) fn rad_s(&self) -> Option<f64> {
        self.value()
    }

    /// The bus code: 0 valid, else [`SignalFault::code`].
    pub fn code(&self) -> u8 {
        match self {
            SignalStatus::Valid(_) => 0,
            SignalStatus::Invalid(f) => f.code(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Newest {
    Good(f64),
    Bad(SignalFault),
}

/// Tracks the newest sample of a signal on the head clock.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalMonitor {
    /// `factor` and SI per unit, applied in that order (as [`Scale::to_si`]).
    factor: f64,
    per_unit: f64,
    timeout_ns: u64,
    range: Option<(f64, f64)>,
    newest: Option<(u64, Newest)>,
}

impl SignalMonitor {
    /// A monitor for a signal with `scale`, `timeout_ns` of head time, and the signal's
    /// physical DBC range `range` (`None`: the DBC gives none, e.g. `[0|0]`).
    pub fn new<U: SignalUnit>(scale: Scale<U>, timeout_ns: u64, range: Option<(f64, f64)>) -> Self {
        SignalMonitor {
            factor: scale.factor,
            per_unit: scale.unit.si_per_unit(),
            timeout_ns,
            range,
            newest: None,
        }
    }
    /// Take a sample stamped `t_ns` on the head clock. A sample older than the newest one
    /// held is ignored (out-of-order frames never roll the state back).
    pub fn push(&mut self, t_ns: u64, reading: SignalReading) {
        if matches!(self.newest, Some((t, _)) if t_ns < t) {
            return;
        }
        let state = match reading {
            SignalReading::NotAvailable => Newest::Bad(SignalFault::NotAvailable),
            SignalReading::Value(v) => {
                let in_range =
                    v.is_finite() && self.range.is_none_or(|(lo, hi)| (lo..=hi).contains(&v));
                if in_range {
                    Newest::Good(v * self.factor * self.per_unit)
                } else {
                    Newest::Bad(SignalFault::OutOfRange { value: v })
                }
            }
        };
        self.newest = Some((t_ns, state));
    }

    /// The value in use at head time `now_ns`.
    pub fn status(&self, now_ns: u64) -> SignalStatus {
        match self.newest {
            None => SignalStatus::Invalid(SignalFault::NoData),
            Some((t, state)) => {
                let age = now_ns.saturating_sub(t);
                if age > self.timeout_ns {
                    return SignalStatus::Invalid(SignalFault::Stale {
                        age_ms: age as f64 / 1e6,
                    });
                }
                match state {
                    Newest::Good(w) => SignalStatus::Valid(w),
                    Newest::Bad(f) => SignalStatus::Invalid(f),
                }
            }
        }
    }

    /// Move the newest sample's time by `delta_ns` (it was stamped on a clock that turned out
    /// to be `delta_ns` off the head clock).
    pub(crate) fn shift(&mut self, delta_ns: i128) {
        if let Some((t, _)) = &mut self.newest {
            *t = u64::try_from((i128::from(*t) + delta_ns).max(0)).unwrap_or(u64::MAX);
        }
    }

    /// Head time of the newest sample, ns.
    pub(crate) fn newest_time_ns(&self) -> Option<u64> {
        self.newest.map(|(t, _)| t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::YawRateUnit;
    use proptest::prelude::*;

    const DEG: Scale<YawRateUnit> = Scale {
        unit: YawRateUnit::DegPerS,
        factor: 1.0,
    };
    const MS: u64 = 1_000_000;

    fn monitor() -> SignalMonitor {
        SignalMonitor::new(DEG, 100 * MS, Some((-300.0, 300.0)))
    }

    #[test]
    fn valid_sample_converts_degrees_to_radians() {
        let mut m = monitor();
        m.push(0, SignalReading::Value(12.0));
        let w = m.status(10 * MS).rad_s().unwrap();
        // Exact conversion up to one rounding of the product.
        assert!((w - 12f64.to_radians()).abs() < 1e-15);
    }

    #[test]
    fn factor_flips_iso_8855_to_sae() {
        let scale = Scale {
            unit: YawRateUnit::RadPerS,
            factor: -1.0,
        };
        let mut m = SignalMonitor::new(scale, 100 * MS, None);
        m.push(0, SignalReading::Value(0.25));
        assert_eq!(m.status(0), SignalStatus::Valid(-0.25));
    }

    #[test]
    fn no_sample_is_no_data_not_zero() {
        assert_eq!(
            monitor().status(0),
            SignalStatus::Invalid(SignalFault::NoData)
        );
    }

    #[test]
    fn stale_after_the_timeout() {
        let mut m = monitor();
        m.push(5 * MS, SignalReading::Value(3.0));
        assert!(
            m.status(105 * MS).rad_s().is_some(),
            "exactly at the timeout: still valid"
        );
        match m.status(106 * MS) {
            SignalStatus::Invalid(SignalFault::Stale { age_ms }) => {
                assert!((age_ms - 101.0).abs() < 1e-9)
            }
            s => panic!("expected stale, got {s:?}"),
        }
    }

    #[test]
    fn na_and_out_of_range_invalidate_even_after_a_good_sample() {
        let mut m = monitor();
        m.push(0, SignalReading::Value(3.0));
        m.push(MS, SignalReading::NotAvailable);
        assert_eq!(
            m.status(2 * MS),
            SignalStatus::Invalid(SignalFault::NotAvailable)
        );
        m.push(2 * MS, SignalReading::Value(301.0));
        assert_eq!(
            m.status(2 * MS),
            SignalStatus::Invalid(SignalFault::OutOfRange { value: 301.0 })
        );
        m.push(3 * MS, SignalReading::Value(f64::NAN));
        assert_eq!(m.status(3 * MS).code(), 5, "NaN counts as out of range");
        m.push(4 * MS, SignalReading::Value(-2.0));
        assert!(m.status(4 * MS).rad_s().is_some(), "a good sample recovers");
    }

    #[test]
    fn older_sample_does_not_roll_back() {
        let mut m = monitor();
        m.push(10 * MS, SignalReading::NotAvailable);
        m.push(5 * MS, SignalReading::Value(1.0));
        assert_eq!(m.status(10 * MS).code(), 4);
        assert_eq!(m.newest_time_ns(), Some(10 * MS));
    }

    #[test]
    fn codes_are_distinct() {
        let faults = [
            SignalFault::NotConfigured,
            SignalFault::NoData,
            SignalFault::Stale { age_ms: 1.0 },
            SignalFault::NotAvailable,
            SignalFault::OutOfRange { value: 0.0 },
        ];
        let mut codes: Vec<u8> = faults.iter().map(|f| f.code()).collect();
        codes.push(SignalStatus::Valid(0.0).code());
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
                m.push(t_ns, v.map_or(SignalReading::NotAvailable, SignalReading::Value));
                if newest.is_none_or(|(nt, _)| t_ns >= nt) {
                    newest = Some((t_ns, *v));
                }
            }
            let (nt, nv) = newest.unwrap();
            let now = query * MS;
            let fresh = now.saturating_sub(nt) <= 100 * MS;
            match (m.status(now), nv) {
                (SignalStatus::Valid(w), Some(v)) => {
                    prop_assert!(fresh && v.abs() <= 300.0);
                    prop_assert_eq!(w, DEG.to_si(v));
                }
                (SignalStatus::Valid(_), None) => prop_assert!(false, "NA sample reported valid"),
                (SignalStatus::Invalid(_), Some(v)) => prop_assert!(!fresh || v.abs() > 300.0),
                (SignalStatus::Invalid(_), None) => {}
            }
        }
    }
}
