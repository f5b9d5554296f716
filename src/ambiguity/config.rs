//! `[ambiguity]`: the physical limits that judge a measurement plausible and resolve its
//! aliases, and how a lock is first acquired. Every key is documented in
//! `config/default.toml`.

use super::AmbiguityError;
use serde::{Deserialize, Serialize};

/// How the gateway acquires a lock without a tracked prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Acquire {
    /// At start-up, a measurement is taken as in band when no other alias of it is a speed
    /// below `start_above_band_factor` × the band edge (the vehicle is assumed slower than
    /// that when the head powers up; in the real modes this leaves readings below
    /// `(2 − factor)` × the band edge).
    /// After a lost lock, and whenever a coarse speed is available, only an unambiguous
    /// resolution locks.
    #[default]
    InBand,
    /// Only a coarse speed (`[vehicle] speed`) or a resolution that is unique inside the
    /// physical envelope locks, also at start-up.
    CoarseSpeed,
}

/// For people, as in the TOML: `in-band`, `coarse-speed`.
impl std::fmt::Display for Acquire {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Acquire::InBand => "in-band",
            Acquire::CoarseSpeed => "coarse-speed",
        })
    }
}

/// `[ambiguity]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AmbiguityConfig {
    /// Largest longitudinal acceleration of the vehicle (m/s²): how far vx may move from the
    /// prediction per second since the last accepted measurement.
    pub max_longitudinal_accel_mps2: f64,
    /// Largest lateral acceleration (m/s²), the same for vy.
    pub max_lateral_accel_mps2: f64,
    /// Largest rate of change of the head's vertical velocity vz (m/s²): bumps and pitching.
    pub max_vertical_accel_mps2: f64,
    /// Largest |vz| (m/s) at standstill; with `max_pitch_deg` it bounds vz at speed.
    pub max_vertical_speed_mps: f64,
    /// Largest pitch of the head against the road (deg): at speed v, |vz| may reach
    /// `max_vertical_speed_mps + v·tan(max_pitch_deg)`.
    pub max_pitch_deg: f64,
    /// Largest |vy| (m/s) at standstill; with `max_slip_deg` it bounds vy at speed.
    pub max_lateral_speed_mps: f64,
    /// Largest slip angle (deg): at speed v, |vy| may reach
    /// `max_lateral_speed_mps + v·tan(max_slip_deg)`.
    pub max_slip_deg: f64,
    /// Highest speed of the vehicle (m/s); no resolution beyond it is accepted.
    pub max_speed_mps: f64,
    /// Highest reverse speed (m/s, ≥ 0); vx below −this is implausible.
    pub max_reverse_speed_mps: f64,
    /// Gate width in standard deviations of the prediction (and of the measurement) for the
    /// plausibility window, and the separation (in σ) the best alias hypothesis must have
    /// from the next one to count as resolved.
    pub gate_sigma: f64,
    /// How a lock is acquired without a tracked prediction.
    pub acquire: Acquire,
    /// The start-up assumption of `acquire = "in-band"`, as a multiple of the band edge (the
    /// straight-ahead speed where the first beam leaves the band): at start-up the vehicle is
    /// taken to be slower than this, so a reading locks only when every other alias of it
    /// would be faster. A start above the band up to this multiple is refused; in the real
    /// modes a start-up reading then locks only below `(2 − factor)` × the band edge (near
    /// standstill), in I/Q from standstill up to the edge. In [1, 2].
    pub start_above_band_factor: f64,
    /// Longest time (ms of head time) the lock's prediction bridges a fold of real sampling
    /// (measurements at the fold are used for the output, not to correct the prediction): a
    /// crossing still unresolved after this is ambiguous.
    pub max_fold_bridge_ms: u64,
    /// Error bound of the coarse speed (wheel speed vs ground speed): absolute part (m/s).
    pub coarse_speed_tolerance_mps: f64,
    /// Error bound of the coarse speed: relative part (% of the coarse speed).
    pub coarse_speed_tolerance_percent: f64,
    /// A lock whose measurements stay ambiguous or implausible for this long (ms of head
    /// time) is lost: velocities stay invalid until the lock is acquired again.
    pub lose_lock_after_ms: u64,
}

impl Default for AmbiguityConfig {
    fn default() -> Self {
        AmbiguityConfig {
            max_longitudinal_accel_mps2: 15.0,
            max_lateral_accel_mps2: 15.0,
            max_vertical_accel_mps2: 20.0,
            max_vertical_speed_mps: 1.0,
            max_pitch_deg: 5.0,
            max_lateral_speed_mps: 2.0,
            max_slip_deg: 15.0,
            max_speed_mps: 100.0,
            max_reverse_speed_mps: 5.0,
            gate_sigma: 4.0,
            acquire: Acquire::InBand,
            start_above_band_factor: 1.25,
            max_fold_bridge_ms: 1000,
            coarse_speed_tolerance_mps: 0.5,
            coarse_speed_tolerance_percent: 3.0,
            lose_lock_after_ms: 200,
        }
    }
}

impl AmbiguityConfig {
    /// Check every value; the error names the key.
    pub fn validate(&self) -> Result<(), AmbiguityError> {
        let positive = [
            (
                "max_longitudinal_accel_mps2",
                self.max_longitudinal_accel_mps2,
            ),
            ("max_lateral_accel_mps2", self.max_lateral_accel_mps2),
            ("max_vertical_accel_mps2", self.max_vertical_accel_mps2),
            ("max_vertical_speed_mps", self.max_vertical_speed_mps),
            ("max_lateral_speed_mps", self.max_lateral_speed_mps),
            ("max_speed_mps", self.max_speed_mps),
            ("gate_sigma", self.gate_sigma),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(AmbiguityError::Config {
                    key,
                    why: format!("= {v} must be a finite number > 0"),
                });
            }
        }
        let non_negative = [
            ("max_reverse_speed_mps", self.max_reverse_speed_mps),
            (
                "coarse_speed_tolerance_mps",
                self.coarse_speed_tolerance_mps,
            ),
            (
                "coarse_speed_tolerance_percent",
                self.coarse_speed_tolerance_percent,
            ),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(AmbiguityError::Config {
                    key,
                    why: format!("= {v} must be a finite number ≥ 0"),
                });
            }
        }
        for (key, v) in [
            ("max_pitch_deg", self.max_pitch_deg),
            ("max_slip_deg", self.max_slip_deg),
        ] {
            if !(v.is_finite() && (0.0..60.0).contains(&v)) {
                return Err(AmbiguityError::Config {
                    key,
                    why: format!("= {v} must lie in [0, 60)"),
                });
            }
        }
        let f = self.start_above_band_factor;
        if !(f.is_finite() && (1.0..=2.0).contains(&f)) {
            return Err(AmbiguityError::Config {
                key: "start_above_band_factor",
                why: format!("= {f} must lie in [1, 2]"),
            });
        }
        if !(1..=60_000).contains(&self.max_fold_bridge_ms) {
            return Err(AmbiguityError::Config {
                key: "max_fold_bridge_ms",
                why: format!("= {} must lie in [1, 60000]", self.max_fold_bridge_ms),
            });
        }
        if self.lose_lock_after_ms == 0 {
            return Err(AmbiguityError::Config {
                key: "lose_lock_after_ms",
                why: "must be > 0".into(),
            });
        }
        Ok(())
    }

    /// Half-width (m/s) of the window a coarse speed `speed_mps` puts around vx.
    pub(crate) fn coarse_tolerance(&self, speed_mps: f64) -> f64 {
        self.coarse_speed_tolerance_mps
            + self.coarse_speed_tolerance_percent / 100.0 * speed_mps.abs()
    }

    /// Largest plausible |vz| (m/s) at horizontal speed `speed_mps`.
    pub(crate) fn max_vertical_at(&self, speed_mps: f64) -> f64 {
        self.max_vertical_speed_mps + speed_mps.abs() * self.max_pitch_deg.to_radians().tan()
    }

    /// Largest plausible |vy| (m/s) at longitudinal speed `vx_mps`.
    pub(crate) fn max_lateral_at(&self, vx_mps: f64) -> f64 {
        self.max_lateral_speed_mps + vx_mps.abs() * self.max_slip_deg.to_radians().tan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_name_their_key() {
        AmbiguityConfig::default().validate().unwrap();
        let bad = |f: fn(&mut AmbiguityConfig), key: &str| {
            let mut c = AmbiguityConfig::default();
            f(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        };
        bad(
            |c| c.max_longitudinal_accel_mps2 = 0.0,
            "max_longitudinal_accel_mps2",
        );
        bad(|c| c.gate_sigma = f64::NAN, "gate_sigma");
        bad(|c| c.max_reverse_speed_mps = -1.0, "max_reverse_speed_mps");
        bad(|c| c.max_pitch_deg = 75.0, "max_pitch_deg");
        bad(|c| c.lose_lock_after_ms = 0, "lose_lock_after_ms");
        bad(
            |c| c.start_above_band_factor = 2.5,
            "start_above_band_factor",
        );
        bad(|c| c.max_fold_bridge_ms = 0, "max_fold_bridge_ms");
    }

    #[test]
    fn toml_keys_parse_and_unknown_keys_are_refused() {
        let c: AmbiguityConfig =
            toml::from_str("acquire = \"coarse-speed\"\nmax_speed_mps = 70.0\n").unwrap();
        assert_eq!(c.acquire, Acquire::CoarseSpeed);
        assert_eq!(c.max_speed_mps, 70.0);
        let e = toml::from_str::<AmbiguityConfig>("max_accel = 3.0\n").unwrap_err();
        assert!(e.to_string().contains("max_accel"), "{e}");
    }

    /// `config/default.toml` documents every key of `[ambiguity]` with its default value.
    #[test]
    fn default_toml_lists_every_key_with_its_default() {
        let t: toml::Table = toml::from_str(crate::app::config::DEFAULT_CONFIG).unwrap();
        let table = t["ambiguity"].as_table().unwrap();
        let parsed: AmbiguityConfig = toml::Value::Table(table.clone()).try_into().unwrap();
        assert_eq!(parsed, AmbiguityConfig::default());
        let all: toml::Table = toml::from_str(&toml::to_string(&parsed).unwrap()).unwrap();
        let missing: Vec<_> = all.keys().filter(|k| !table.contains_key(*k)).collect();
        assert!(missing.is_empty(), "undocumented: {missing:?}");
    }

    #[test]
    fn coarse_tolerance_and_vertical_limit() {
        let c = AmbiguityConfig::default();
        // 0.5 m/s + 3 % of 40 m/s = 1.7 m/s (exact in binary to 1e-12).
        assert!((c.coarse_tolerance(40.0) - 1.7).abs() < 1e-12);
        // 1 m/s + 40 m/s · tan 5° = 4.4995 m/s (to 1e-4).
        assert!((c.max_vertical_at(40.0) - 4.4995).abs() < 1e-4);
    }
}
