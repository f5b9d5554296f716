//! The lock's own predictor: an α-β tracker per axis on head time, and the scatter of its
//! innovations as the noise of the accepted measurements.
//!
//! It makes the lock work on its own (and covers the instants a cycle filter has no state);
//! with a filter, the filter's prediction replaces the mean and its σ adds to the scatter
//! here. Gains: α = 0.05 at 1 kHz blocks (scaled to the same smoothing time at other rates),
//! β = α²/(2 − α) (Benedict–Bordner), so a velocity ramp is followed
//! without lag; the scatter is an exponential average over ~50 accepted measurements.

use crate::physics::solve::{ComponentStatus, Solution};
use nalgebra::{Matrix3, Vector3};

/// Position gain of the α-β tracker at [`GAIN_INTERVAL_S`] between updates; at other block
/// rates the gain is scaled so the smoothing time stays the same (≈ 20 ms): at 4 kHz a fixed
/// per-block gain would follow the noise four times as fast and make the rate four times as
/// noisy, which is what decides a fold crossing.
const ALPHA: f64 = 0.05;
/// The update interval [`ALPHA`] is for (1 kHz blocks).
const GAIN_INTERVAL_S: f64 = 1e-3;
/// Weight of one innovation in the scatter average.
const SCATTER_WEIGHT: f64 = 0.02;
/// Scatter (m²/s²) assumed before any innovation is seen: (0.1 m/s)², coarse on purpose.
const INITIAL_SCATTER: f64 = 0.01;
/// Scatter (m²/s²) of an axis the first measurement did not determine: (3 m/s)², so any
/// plausible value of it passes until measured.
const UNKNOWN_SCATTER: f64 = 9.0;
/// Smallest scatter (m²/s²): (2 mm/s)², the DBC step's order of magnitude.
const MIN_SCATTER: f64 = 4e-6;
/// The gains `(α, β)` for updates `interval_s` apart: `α = 1 − (1 − ALPHA)^(interval / 1 ms)`
/// (the same smoothing time), `β = α²/(2 − α)` (Benedict–Bordner).
fn gains(interval_s: f64) -> (f64, f64) {
    let k = if interval_s > 0.0 {
        interval_s / GAIN_INTERVAL_S
    } else {
        1.0
    };
    let alpha = (1.0 - (1.0 - ALPHA).powf(k)).clamp(0.005, 0.5);
    (alpha, alpha * alpha / (2.0 - alpha))
}

/// Steady-state variance of the α-β rate estimate per unit measurement variance, times the
/// update interval squared: `2β² / (α (4 − 2α − β))` (Kalata 1984, white noise).
fn rate_variance_gain(alpha: f64, beta: f64) -> f64 {
    2.0 * beta * beta / (alpha * (4.0 - 2.0 * alpha - beta))
}
/// The white-noise rate variance above, widened for noise that is correlated from block to
/// block (speckle fades over ~10 ms, several blocks): ×4 in variance, ×2 in σ.
const RATE_VARIANCE_MARGIN: f64 = 4.0;
/// Smallest rate σ assumed (m/s²).
const MIN_RATE_SIGMA: f64 = 0.05;
/// Weight of one update interval in its running average.
const INTERVAL_WEIGHT: f64 = 0.05;

/// Velocity, rate and innovation scatter per axis, as of the last accepted measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predictor {
    t_ns: u64,
    v: Vector3<f64>,
    a: Vector3<f64>,
    scatter: Vector3<f64>,
    /// Running average of the interval between updates (s); 0 before the second.
    interval_s: f64,
}

impl Predictor {
    /// Start from an accepted measurement at `t_ns`.
    pub fn start(t_ns: u64, s: &Solution) -> Self {
        let exact = |j: usize| s.status[j] == ComponentStatus::Exact;
        Predictor {
            t_ns,
            v: Vector3::from_fn(|j, _| s.component(j).unwrap_or(0.0)),
            a: Vector3::zeros(),
            interval_s: 0.0,
            scatter: Vector3::from_fn(|j, _| {
                if exact(j) {
                    INITIAL_SCATTER
                } else {
                    UNKNOWN_SCATTER
                }
            }),
        }
    }

    /// The predicted velocity at `t_ns`.
    pub(crate) fn velocity_at(&self, t_ns: u64) -> Vector3<f64> {
        let dt = t_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        self.v + self.a * dt
    }

    /// The innovation scatter per axis (m²/s²): measurement noise plus prediction error.
    pub fn scatter(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&self.scatter)
    }

    /// Head time (ns) of the last update: the prediction extrapolates from here.
    pub(crate) fn updated_ns(&self) -> u64 {
        self.t_ns
    }

    /// Covariance (m²/s²) the rate's own uncertainty adds to the prediction at `t_ns`:
    /// `σ_a² · Δt²` per axis, Δt since the last update. One block ahead it is negligible; over
    /// a bridged fold it is what decides whether the side is certain.
    pub(crate) fn extrapolation_covariance(&self, t_ns: u64) -> Matrix3<f64> {
        let dt = t_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        let t = self.interval_s.max(1e-4);
        let (alpha, beta) = gains(t);
        let gain = rate_variance_gain(alpha, beta) * RATE_VARIANCE_MARGIN / (t * t);
        Matrix3::from_diagonal(&self.scatter.map(|s| {
            let var = (s * gain).max(MIN_RATE_SIGMA * MIN_RATE_SIGMA);
            var * dt * dt
        }))
    }

    /// Fold in an accepted measurement at `t_ns`; axes not measured exactly are predicted.
    pub fn update(&mut self, t_ns: u64, s: &Solution) {
        let dt = t_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        let predicted = self.velocity_at(t_ns);
        let (alpha, beta) = gains(self.interval_s);
        if dt > 0.0 {
            // Gaps (dropouts, a bridged fold) are not block intervals: left out.
            if self.interval_s <= 0.0 {
                self.interval_s = dt;
            } else if dt < 4.0 * self.interval_s {
                self.interval_s += INTERVAL_WEIGHT * (dt - self.interval_s);
            }
        }
        for j in 0..3 {
            self.v[j] = predicted[j];
            if s.status[j] != ComponentStatus::Exact || dt <= 0.0 {
                continue;
            }
            let r = s.velocity[j] - predicted[j];
            if !r.is_finite() {
                continue;
            }
            if self.scatter[j] >= UNKNOWN_SCATTER {
                // First value of an axis that was unknown: take it as it is.
                self.v[j] = s.velocity[j];
                self.scatter[j] = INITIAL_SCATTER;
                continue;
            }
            self.scatter[j] =
                (self.scatter[j] + SCATTER_WEIGHT * (r * r - self.scatter[j])).max(MIN_SCATTER);
            self.v[j] += alpha * r;
            self.a[j] += beta * r / dt;
        }
        self.t_ns = t_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::geometry::{Attitude, GeometryConfig};
    use crate::physics::solve::Solver;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A 6 m/s² ramp measured with 40 mm/s of noise at 1 kHz: after 1 s the prediction one
    /// block ahead is within 2 cm/s of the truth (the α-β tracker follows a ramp without
    /// lag; its noise is ≈ √(α/2) · 40 mm/s ≈ 6 mm/s, so 2 cm/s is > 3σ). The scatter,
    /// averaged over the last 200 blocks, is the innovation variance: measurement noise plus
    /// that prediction noise, (40 mm/s)² · (1 + α/2) ≈ (40.5 mm/s)², within 25 % in RMS
    /// (the 50-sample average has a relative σ of 20 % in variance, 10 % in RMS).
    #[test]
    fn follows_a_ramp_without_lag_and_learns_the_noise() {
        let g = GeometryConfig::default().build().unwrap();
        let solver = Solver::new(&g).unwrap();
        let noise = Normal::new(0.0, 0.04).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut p: Option<Predictor> = None;
        let mut scatter_sum = 0.0;
        for b in 0..1000u64 {
            let t = b as f64 * 1e-3;
            let v = Vector3::new(20.0 + 6.0 * t + noise.sample(&mut rng), 0.0, 0.0);
            let s = solver.solve(&g.forward(&v, &Attitude::LEVEL)).unwrap();
            match &mut p {
                None => p = Some(Predictor::start(b * 1_000_000, &s)),
                Some(p) => p.update(b * 1_000_000, &s),
            }
            if b >= 800 {
                scatter_sum += p.unwrap().scatter()[(0, 0)];
            }
        }
        let p = p.unwrap();
        let ahead = p.velocity_at(1_000_000_000).x;
        assert!((ahead - 26.0).abs() < 0.02, "{ahead}");
        let rms = (scatter_sum / 200.0).sqrt();
        assert!((rms / 0.04 - 1.0).abs() < 0.25, "scatter {rms}");
    }
}
