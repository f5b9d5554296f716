//! What the rigid-body filter gives at any instant (a prediction): the angular rates
//! ([`BodyRates`]) and the velocity at any point ([`PointVelocity`]), each with its σ and
//! validity.
//!
//! Validity is structural and per component: an output is valid only when the heads that
//! count now (accepted within `stale_ms`, not disagreeing) determine it, i.e. when no rate
//! those heads cannot see leaks into it by more than [`LEAK_TOLERANCE`]. With one head left
//! only the velocity at that head's point (and components along the line from it) stays
//! valid; the yaw rate needs two heads apart across Z.

use nalgebra::{DMatrix, Matrix3, Vector3};

use super::filter::RigidBodyFilter;
use super::observability::skew;

/// The largest leak of a rate the counting heads cannot see into a valid output: 0.05 rad/s
/// per rad/s into a rate, 0.05 m/s per rad/s (a 5 cm lever) into a velocity component.
/// A leak below it comes from heads almost in line (e.g. mounted 1 cm apart in height); what
/// it can add is in the output's σ (through `unobserved_rate_sigma_radps`).
pub const LEAK_TOLERANCE: f64 = 0.05;

/// One angular-rate component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateEstimate {
    /// rad/s (SAE J670 axes: roll about +X, pitch about +Y, yaw about +Z, positive turning
    /// right).
    pub value_radps: f64,
    /// Its σ (rad/s).
    pub sigma_radps: f64,
    /// Whether the counting heads determine it.
    pub valid: bool,
}

/// The angular rates of the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyRates {
    /// About +X.
    pub roll: RateEstimate,
    /// About +Y.
    pub pitch: RateEstimate,
    /// About +Z.
    pub yaw: RateEstimate,
}

/// The body velocity at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointVelocity {
    /// `v + ω × r_P` (vehicle axes, m/s).
    pub v: Vector3<f64>,
    /// Its covariance (m²/s²).
    pub cov: Matrix3<f64>,
    /// Per component (x, y, z): whether the counting heads determine it.
    pub valid: [bool; 3],
}

impl PointVelocity {
    /// σ of component `axis` (0 = x … 2 = z), m/s.
    pub fn sigma(&self, axis: usize) -> f64 {
        self.cov[(axis, axis)].max(0.0).sqrt()
    }

    /// Slip angle `atan2(vy, vx)` (rad) with its σ (first order), valid when both
    /// components are.
    pub fn slip(&self) -> (f64, f64, bool) {
        let (vx, vy) = (self.v.x, self.v.y);
        let n2 = vx * vx + vy * vy;
        let slip = vy.atan2(vx);
        if n2.is_nan() || n2 <= 0.0 {
            return (slip, f64::INFINITY, false);
        }
        // ∂/∂vx = −vy/n², ∂/∂vy = vx/n².
        let g = [-vy / n2, vx / n2];
        let c = &self.cov;
        let var = g[0] * g[0] * c[(0, 0)] + 2.0 * g[0] * g[1] * c[(0, 1)] + g[1] * g[1] * c[(1, 1)];
        (slip, var.max(0.0).sqrt(), self.valid[0] && self.valid[1])
    }
}

impl RigidBodyFilter {
    /// The angular rates predicted to `t_ns` (`None` before the first measurement).
    pub fn rates(&self, t_ns: u64) -> Option<BodyRates> {
        let s = self.predict(t_ns)?;
        let k = self.basis.ncols();
        let theta = s.x.rows(6, k);
        let w = &self.basis * theta;
        let pw = &self.basis * s.p.view((6, 6), (k, k)) * self.basis.transpose();
        let (now, any) = self.counting(t_ns);
        let su2 = self.settings.unobserved_rate_sigma_radps.powi(2);
        let est = |j: usize| {
            let leak2: f64 = self.all.unseen().iter().map(|n| n[j] * n[j]).sum();
            RateEstimate {
                value_radps: w[j],
                sigma_radps: (pw[(j, j)] + su2 * leak2).max(0.0).sqrt(),
                valid: any.is_some() && now.rate_leak(j) <= LEAK_TOLERANCE,
            }
        };
        Some(BodyRates {
            roll: est(0),
            pitch: est(1),
            yaw: est(2),
        })
    }

    /// The yaw rate predicted to `t_ns` (`None` before the first measurement).
    pub fn yaw_rate(&self, t_ns: u64) -> Option<RateEstimate> {
        self.rates(t_ns).map(|r| r.yaw)
    }

    /// The body velocity at point `p` (vehicle axes, m) predicted to `t_ns` (`None` before
    /// the first measurement; a non-finite `p` gives every component invalid).
    pub fn velocity_at(&self, t_ns: u64, p: &Vector3<f64>) -> Option<PointVelocity> {
        let s = self.predict(t_ns)?;
        let k = self.basis.ncols();
        let n = s.x.len();
        // v_P = v + ω × p = v − [p]× U θ.
        let mut j = DMatrix::<f64>::zeros(3, n);
        j.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
        j.view_mut((0, 6), (3, k))
            .copy_from(&(-skew(p) * &self.basis));
        let vp = &j * &s.x;
        let cj = &j * &s.p * j.transpose();
        let mut cov = Matrix3::from_iterator(cj.iter().copied());
        // What the rates no pair of heads sees may add: σu² Σ (n × (r₀ − p))(…)ᵀ.
        let su2 = self.settings.unobserved_rate_sigma_radps.powi(2);
        for u in self.all.unseen() {
            let g = u.cross(&(self.arms[0] - p));
            cov += g * g.transpose() * su2;
        }
        let (now, any) = self.counting(t_ns);
        let valid = match any {
            Some(r) if p.iter().all(|c| c.is_finite()) => {
                let leak = now.point_leak(&r, p);
                [0, 1, 2].map(|i| leak[i] <= LEAK_TOLERANCE)
            }
            _ => [false; 3],
        };
        Some(PointVelocity {
            v: Vector3::new(vp[0], vp[1], vp[2]),
            cov,
            valid,
        })
    }
}
