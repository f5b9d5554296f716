//! The cycle filter between measurements and frames (issue 10): every valid measurement
//! since the last frame contributes, and the value sent refers to the *send instant*.
//!
//! Owns [`VelocityFilter`] — per velocity axis a constant-acceleration Kalman filter
//! ([`AxisFilter`]) on head time — its measurement-noise rule, outlier gate, staleness and
//! optional extra smoothing, and its `[filter]` configuration ([`FilterConfig`]).
//!
//! Measurement noise comes from the data, twice: each measurement brings its variance from
//! the DSP (tone CRLB plus the scatter a broadened line adds, propagated through the
//! geometry), and the filter also averages the scatter of its own innovations
//! (`E[ν²] − P⁻`, an unbiased estimate of the noise when the model fits). It uses the larger
//! of the two, so σ stays honest when speckle is worse than the DSP believes.
//!
//! Invalid blocks, dropouts and beam losses are skipped (an axis without a value, or only
//! with the no-heave assumption, does not update); a measurement more than `gate_sigma` σ
//! from the prediction is an outlier and is skipped too. An axis is available at a send
//! instant when its last accepted measurement is at most `stale_ms` old; its value and σ
//! are then the prediction to that instant.
//!
//! `mode = "newest"` keeps the behaviour before the filter: the newest measurement's values
//! and σ as they are.
//!
//! Pure: head time in nanoseconds comes in as arguments; no allocation after construction.

mod axis;
mod config;

pub use axis::{AxisFilter, AxisState, Innovation};
pub use config::{FilterConfig, FilterMode};

/// Errors of this module (configuration only; bad measurements are skipped, not errors).
#[derive(Debug, thiserror::Error)]
pub enum FilterError {
    /// A `[filter]` key is out of range.
    #[error("filter.{key}: {message}")]
    Config {
        /// The offending key.
        key: &'static str,
        /// What is wrong and what is accepted.
        message: String,
    },
}

/// One axis of a measurement: value (m/s) and variance (m²/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMeasurement {
    /// Measured velocity component (m/s).
    pub value: f64,
    /// Its variance (m²/s², > 0) from the measurement itself, or `None` when the source
    /// gives no σ (Doppler records without one): the filter then uses the scatter of its
    /// innovations alone, starting from [`UNKNOWN_VARIANCE`].
    pub variance: Option<f64>,
}

/// Measurement variance assumed for a measurement without σ until the innovation scatter
/// has been learnt ((0.1 m/s)²: coarse, so the gate does not reject a good start).
pub const UNKNOWN_VARIANCE: f64 = 0.01;

/// What the filter gives for one axis at a send instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisOutput {
    /// Velocity component (m/s).
    pub value: f64,
    /// Standard deviation of its error (m/s).
    pub sigma: f64,
}

/// Per axis: what happened to the last measurement offered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Outcome {
    /// No value was offered for this axis.
    #[default]
    Missing,
    /// Folded in.
    Accepted,
    /// Rejected by the innovation gate.
    Rejected,
    /// The filter (re)started from this measurement.
    Started,
}

/// Counters of the filter, for diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FilterStats {
    /// Measurements folded in, per axis.
    pub accepted: [u64; 3],
    /// Measurements rejected by the gate, per axis.
    pub rejected: [u64; 3],
    /// Restarts (first measurement, after staleness or after `max_rejects` rejections).
    pub restarts: [u64; 3],
}

#[derive(Debug, Clone, Copy)]
struct Axis {
    kf: AxisFilter,
    /// Averaged innovation scatter E[ν² − P⁻] (m²/s²), if any yet.
    scatter: Option<f64>,
    rejects_in_row: u32,
    /// Newest measurement as it came (for `newest` mode), with its head time.
    newest: Option<(u64, AxisMeasurement)>,
    /// Extra smoothing state: (head time ns, smoothed value).
    smooth: Option<(u64, f64)>,
}

/// Three velocity axes (vx, vy, vz) filtered on head time.
#[derive(Debug, Clone)]
pub struct VelocityFilter {
    cfg: FilterConfig,
    axes: [Axis; 3],
    /// Head time of the newest measurement offered (any axis), for `newest` mode.
    newest_ns: Option<u64>,
    stats: FilterStats,
}

impl VelocityFilter {
    /// A filter with the given settings (validated).
    pub fn new(cfg: &FilterConfig) -> Result<Self, FilterError> {
        cfg.validate()?;
        let axis = Axis {
            kf: AxisFilter::new(cfg.jerk_mps3),
            scatter: None,
            rejects_in_row: 0,
            newest: None,
            smooth: None,
        };
        Ok(VelocityFilter {
            cfg: cfg.clone(),
            axes: [axis; 3],
            newest_ns: None,
            stats: FilterStats::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// Counters so far.
    pub fn stats(&self) -> FilterStats {
        self.stats
    }

    /// The Kalman filter of axis `axis` (0 vx, 1 vy, 2 vz), e.g. for an external gate.
    pub fn axis(&self, axis: usize) -> Option<&AxisFilter> {
        self.axes.get(axis).map(|a| &a.kf)
    }

    /// The measurement variance the filter uses for `m` on `axis`: the larger of the
    /// measurement's own and the averaged innovation scatter.
    pub(crate) fn effective_variance(&self, axis: usize, m: &AxisMeasurement) -> f64 {
        let s = self.axes.get(axis).and_then(|a| a.scatter);
        match m.variance.filter(|v| *v > 0.0) {
            Some(v) => v.max(s.unwrap_or(0.0)),
            None => s.unwrap_or(UNKNOWN_VARIANCE),
        }
    }

    fn stale_ns(&self) -> u64 {
        (self.cfg.stale_ms * 1e6) as u64
    }

    /// Offer one measurement taken at head time `t_ns`: per axis a value, or `None` where
    /// the measurement has none (beam loss, invalid block). Returns what became of each axis.
    pub fn update(&mut self, t_ns: u64, m: [Option<AxisMeasurement>; 3]) -> [Outcome; 3] {
        self.newest_ns = Some(self.newest_ns.map_or(t_ns, |t| t.max(t_ns)));
        let stale = self.stale_ns();
        let mut out = [Outcome::Missing; 3];
        for (i, z) in m.iter().enumerate() {
            let ax = &mut self.axes[i];
            ax.newest = z.map(|z| (t_ns, z));
            let Some(z) = z.filter(|z| {
                z.value.is_finite() && z.variance.is_none_or(|v| v.is_finite() && v > 0.0)
            }) else {
                continue;
            };
            // Too old to predict from: start again.
            if ax
                .kf
                .last_update_ns()
                .is_some_and(|t0| t_ns.saturating_sub(t0) > stale)
            {
                ax.kf.reset();
                ax.smooth = None;
            }
            let r = match z.variance {
                Some(v) => v.max(ax.scatter.unwrap_or(0.0)),
                None => ax.scatter.unwrap_or(UNKNOWN_VARIANCE),
            };
            let Some(inn) = ax.kf.innovation(t_ns, z.value, r) else {
                ax.kf.update(t_ns, z.value, r);
                self.stats.restarts[i] += 1;
                ax.rejects_in_row = 0;
                out[i] = Outcome::Started;
                continue;
            };
            if inn.sigmas() > self.cfg.gate_sigma {
                ax.rejects_in_row += 1;
                self.stats.rejected[i] += 1;
                out[i] = Outcome::Rejected;
                if ax.rejects_in_row >= self.cfg.max_rejects {
                    ax.kf.reset();
                    ax.smooth = None;
                    ax.rejects_in_row = 0;
                }
                continue;
            }
            ax.rejects_in_row = 0;
            // Innovation scatter: ν² − P⁻ estimates the measurement variance.
            let sample = (inn.nu * inn.nu - (inn.s - r)).max(0.0);
            let w = 1.0 / f64::from(self.cfg.scatter_measurements);
            ax.scatter = Some(match ax.scatter {
                None => z.variance.unwrap_or(UNKNOWN_VARIANCE),
                Some(s) => s + w * (sample - s),
            });
            ax.kf.update(t_ns, z.value, r);
            self.stats.accepted[i] += 1;
            out[i] = Outcome::Accepted;
            if self.cfg.smoothing_ms > 0.0 {
                if let Some(p) = ax.kf.predict(t_ns) {
                    let tau = self.cfg.smoothing_ms * 0.5e-3;
                    ax.smooth = Some(match ax.smooth {
                        None => (t_ns, p.v),
                        Some((t0, s)) => {
                            let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
                            let g = 1.0 - (-dt / tau).exp();
                            (t_ns, s + g * (p.v - s))
                        }
                    });
                }
            }
        }
        out
    }

    /// The value of `axis` (0 vx, 1 vy, 2 vz) to send at head time `t_ns`, or `None` when
    /// it is not available (never measured, or stale).
    pub fn output(&self, axis: usize, t_ns: u64) -> Option<AxisOutput> {
        let ax = self.axes.get(axis)?;
        match self.cfg.mode {
            FilterMode::Newest => {
                let (t, m) = ax.newest?;
                // Only the newest measurement counts: an axis it lacks is not available.
                (Some(t) == self.newest_ns).then_some(AxisOutput {
                    value: m.value,
                    sigma: m.variance.map_or(f64::NAN, f64::sqrt),
                })
            }
            FilterMode::Kalman => {
                let t0 = ax.kf.last_update_ns()?;
                if t_ns.saturating_sub(t0) > self.stale_ns() {
                    return None;
                }
                let p = ax.kf.predict(t_ns)?;
                let value = match ax.smooth {
                    Some((_, s)) if self.cfg.smoothing_ms > 0.0 => s,
                    _ => p.v,
                };
                Some(AxisOutput {
                    value,
                    sigma: p.sigma(),
                })
            }
        }
    }

    /// [`VelocityFilter::output`] of all three axes.
    pub fn outputs(&self, t_ns: u64) -> [Option<AxisOutput>; 3] {
        [0, 1, 2].map(|i| self.output(i, t_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn m(v: f64, sd: f64) -> Option<AxisMeasurement> {
        Some(AxisMeasurement {
            value: v,
            variance: Some(sd * sd),
        })
    }

    #[test]
    fn newest_mode_reproduces_the_newest_measurement() {
        let cfg = FilterConfig {
            mode: FilterMode::Newest,
            ..Default::default()
        };
        let mut f = VelocityFilter::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
        f.update(0, [m(10.0, 0.01), m(1.0, 0.02), None]);
        f.update(MS, [m(11.0, 0.01), None, m(0.1, 0.03)]);
        let o = f.outputs(5 * MS);
        assert_eq!(o[0].map(|o| o.value), Some(11.0));
        assert!(o[1].is_none(), "vy missing in the newest measurement");
        assert_eq!(o[2].map(|o| o.sigma), Some(0.03));
    }

    #[test]
    fn every_third_block_invalid_still_gives_values_and_staleness_ends_them() {
        let mut f = VelocityFilter::new(&FilterConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        for k in 0..300u64 {
            let z = if k % 3 == 2 { None } else { m(20.0, 0.04) };
            f.update(k * MS, [z, z, z]);
            // A frame every 10 ms, between measurements.
            if k % 10 == 9 {
                assert!(f.output(0, k * MS + MS / 2).is_some(), "frame at {k} ms");
            }
        }
        // 50 ms after the last accepted measurement (k = 298) the axis is stale.
        assert!(f.output(0, 298 * MS + 50 * MS).is_some());
        assert!(f.output(0, 298 * MS + 51 * MS).is_none());
    }

    #[test]
    fn an_outlier_is_rejected_and_a_real_jump_restarts() {
        let cfg = FilterConfig::default();
        let mut f = VelocityFilter::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
        for k in 0..100u64 {
            f.update(k * MS, [m(10.0, 0.01), None, None]);
        }
        assert_eq!(
            f.update(100 * MS, [m(12.0, 0.01), None, None])[0],
            Outcome::Rejected
        );
        let v = f.output(0, 100 * MS).map(|o| o.value).unwrap_or(f64::NAN);
        // The outlier left the estimate at 10 m/s (σ of 100 averaged 10 mm/s values ≈ 2 mm/s).
        assert!((v - 10.0).abs() < 0.01, "{v}");
        // A lasting jump: max_rejects (5) rejections, then a restart at the new level.
        for k in 101..110u64 {
            f.update(k * MS, [m(12.0, 0.01), None, None]);
        }
        let v = f.output(0, 110 * MS).map(|o| o.value).unwrap_or(f64::NAN);
        assert!((v - 12.0).abs() < 0.05, "{v}");
        assert_eq!(f.stats().restarts[0], 2);
    }

    #[test]
    fn scatter_raises_the_noise_when_the_measurements_understate_it() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        // True scatter 40 mm/s, measurements claim 10 mm/s: after 2000 measurements the
        // averaged innovation scatter (200-measurement average, ≈ 10 % scatter) must have
        // brought the variance used to within 30 % of the true 1.6e-3 m²/s².
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.04).unwrap_or_else(|_| panic!("normal"));
        let cfg = FilterConfig {
            gate_sigma: 50.0,
            ..Default::default()
        };
        let mut f = VelocityFilter::new(&cfg).unwrap_or_else(|e| panic!("{e}"));
        for k in 0..2000u64 {
            f.update(k * MS, [m(15.0 + noise.sample(&mut rng), 0.01), None, None]);
        }
        let r = f.effective_variance(
            0,
            &AxisMeasurement {
                value: 0.0,
                variance: Some(1e-4),
            },
        );
        assert!((r / 1.6e-3 - 1.0).abs() < 0.3, "{r}");
    }

    #[test]
    fn measurements_without_sigma_learn_the_noise_from_the_scatter() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        // Doppler records give no σ: 5 mm/s true scatter, learnt from 2000 innovations
        // (200-measurement average: ≈ 10 % scatter), so the variance used must come down
        // from the 0.01 m²/s² start to within 30 % of 2.5e-5.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let noise = Normal::new(0.0, 0.005).unwrap_or_else(|_| panic!("normal"));
        let mut f = VelocityFilter::new(&FilterConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let z = |v: f64| {
            Some(AxisMeasurement {
                value: v,
                variance: None,
            })
        };
        for k in 0..2000u64 {
            f.update(k * MS, [z(8.0 + noise.sample(&mut rng)), None, None]);
        }
        let r = f.effective_variance(
            0,
            &AxisMeasurement {
                value: 0.0,
                variance: None,
            },
        );
        assert!((r / 2.5e-5 - 1.0).abs() < 0.3, "{r}");
        let o = f
            .output(0, 2000 * MS)
            .unwrap_or_else(|| panic!("available"));
        assert!((o.value - 8.0).abs() < 0.005 && o.sigma < 0.005, "{o:?}");
    }

    #[test]
    fn config_errors_name_the_key() {
        let bad = FilterConfig {
            stale_ms: 0.0,
            ..Default::default()
        };
        let e = VelocityFilter::new(&bad)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("filter.stale_ms"), "{e}");
        let e = toml::from_str::<FilterConfig>("mode = \"median\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("median"), "{e}");
        let e = toml::from_str::<FilterConfig>("jerk = 3.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("jerk"), "{e}");
    }
}
