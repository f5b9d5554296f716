//! [`RigidBodyFilter`]: the Kalman filter of the body state at the vehicle origin, fed one
//! head's velocity at a time (prediction, gate, update). The outputs are in
//! [`super::outputs`].

use nalgebra::{Cholesky, DMatrix, DVector, Matrix3, Matrix3xX, Vector3};

use super::heads::{HeadReport, HeadTrack};
use super::observability::{skew, Observability};
use super::settings::FusionSettings;
use super::FusionError;

/// The most heads one filter takes.
pub const MAX_HEADS: usize = 8;

/// Initial σ of the body acceleration (m/s²) when the filter starts: anything a road vehicle
/// does is well inside it.
const INITIAL_ACCEL_SIGMA: f64 = 10.0;
/// Initial σ of each seen component of the angular rate (rad/s) when the filter starts.
const INITIAL_RATE_SIGMA: f64 = 1.0;
/// A measurement at most this much older than the state (ns) is carried forward to it by
/// the model and folded in; an older one is refused as out of order. Heads on separate
/// links arrive out of their time order by their transit jitter, and a stalled scheduler
/// delays one head's records by tens of milliseconds.
pub const MAX_LATE_NS: u64 = 200_000_000;

/// Initial σ of the angular acceleration (rad/s²) when the filter starts.
const INITIAL_ANGULAR_ACCEL_SIGMA: f64 = 5.0;

/// What became of one measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Folded into the state; `distance` is its Mahalanobis distance from the prediction
    /// (0 for the measurement that started the filter).
    Accepted {
        /// `√(νᵀ S⁻¹ ν)`.
        distance: f64,
    },
    /// Beyond the gate: not folded in, counted against the head.
    Rejected {
        /// `√(νᵀ S⁻¹ ν)`.
        distance: f64,
    },
}

/// The posterior at one instant.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct State {
    pub(crate) t_ns: u64,
    /// `[v (3), a (3), θ (k), θ̇ (k)]`, ω = U θ.
    pub(crate) x: DVector<f64>,
    pub(crate) p: DMatrix<f64>,
}

/// A Kalman filter of one rigid body from several heads.
///
/// State at the vehicle origin, in vehicle axes: velocity `v` and acceleration `a`
/// (constant-acceleration model, white jerk), and the angular rate in the basis `U` of the
/// directions the heads can see, `ω = U θ`, with its rate `θ̇` (white angular jerk). The
/// directions no head pair sees are not in the state (pinned at 0, their possible leak added
/// to the σ of what they touch). A head `i` at lever arm `rᵢ` measures
/// `zᵢ = v + ω × rᵢ + noise = H x + noise`, `H = [I, 0, −[rᵢ]× U, 0]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBodyFilter {
    pub(crate) settings: FusionSettings,
    pub(crate) arms: Vec<Vector3<f64>>,
    /// What all heads together see (fixes the state's rate basis).
    pub(crate) all: Observability,
    /// `U`: 3 × k.
    pub(crate) basis: Matrix3xX<f64>,
    pub(crate) heads: Vec<HeadTrack>,
    pub(crate) state: Option<State>,
    /// The vehicle's yaw-rate sensor, when one is fused ([`RigidBodyFilter::with_yaw_sensor`]).
    pub(crate) yaw_sensor: Option<super::heads::YawSensor>,
}

impl RigidBodyFilter {
    /// A filter for heads at lever arms `arms` (vehicle axes, m, from the vehicle origin),
    /// head `i` being `arms[i]`. Not started: the first valid measurement starts it.
    pub fn new(arms: &[Vector3<f64>], settings: FusionSettings) -> Result<Self, FusionError> {
        settings.validate()?;
        if arms.is_empty() {
            return Err(FusionError::NoHeads);
        }
        if arms.len() > MAX_HEADS {
            return Err(FusionError::TooManyHeads(arms.len()));
        }
        if let Some(head) = arms.iter().position(|r| !r.iter().all(|c| c.is_finite())) {
            return Err(FusionError::BadLeverArm { head });
        }
        let all = Observability::of(arms, settings.min_separation_m);
        let basis = all.basis();
        Ok(RigidBodyFilter {
            settings,
            arms: arms.to_vec(),
            all,
            basis,
            heads: vec![HeadTrack::default(); arms.len()],
            state: None,
            yaw_sensor: None,
        })
    }

    /// How many components of ω the heads together can see (0 with one head, 2 with two
    /// apart, 3 with three not on one line).
    pub fn observable_rates(&self) -> usize {
        self.basis.ncols()
    }

    /// The settings.
    pub fn settings(&self) -> &FusionSettings {
        &self.settings
    }

    /// The number of heads.
    pub fn heads(&self) -> usize {
        self.arms.len()
    }

    /// Time (ns) of the posterior, if started.
    pub fn last_update_ns(&self) -> Option<u64> {
        self.state.as_ref().map(|s| s.t_ns)
    }

    /// Head `head`'s state and counters at `t_ns` (`None` for an unknown head).
    pub fn head_report(&self, head: usize, t_ns: u64) -> Option<HeadReport> {
        let h = self.heads.get(head)?;
        Some(h.report(t_ns, self.settings.stale_ns(), self.settings.disagree_after))
    }

    /// Whether `head` counts for validity at `t_ns`: accepted within `stale_ms`, not
    /// disagreeing.
    pub(crate) fn is_active(&self, head: usize, t_ns: u64) -> bool {
        self.head_report(head, t_ns)
            .is_some_and(|r| r.status == super::HeadStatus::Ok)
    }

    /// The observability of ω from the heads that count at `t_ns`, and one of them.
    pub(crate) fn counting(&self, t_ns: u64) -> (Observability, Option<Vector3<f64>>) {
        let arms: Vec<Vector3<f64>> = (0..self.arms.len())
            .filter(|&i| self.is_active(i, t_ns))
            .map(|i| self.arms[i])
            .collect();
        let gyro = self.yaw_sensor_active(t_ns).then_some(Vector3::z());
        (
            Observability::with_rate_sensors(
                &arms,
                gyro.as_slice(),
                self.settings.min_separation_m,
            ),
            arms.first().copied(),
        )
    }

    fn k(&self) -> usize {
        self.basis.ncols()
    }

    /// The state predicted to `t_ns` (never backwards: an earlier time gives the posterior).
    pub(crate) fn predict(&self, t_ns: u64) -> Option<State> {
        let s = self.state.as_ref()?;
        let dt = t_ns.saturating_sub(s.t_ns) as f64 * 1e-9;
        let k = self.k();
        let n = 6 + 2 * k;
        let mut f = DMatrix::<f64>::identity(n, n);
        let mut q = DMatrix::<f64>::zeros(n, n);
        let qv = self.settings.jerk_mps3.powi(2);
        let qw = self.settings.angular_jerk_radps3.powi(2);
        let pairs = (0..3)
            .map(|i| (i, 3 + i, qv))
            .chain((0..k).map(|i| (6 + i, 6 + k + i, qw)));
        for (pos, rate, dens) in pairs {
            f[(pos, rate)] = dt;
            q[(pos, pos)] = dens * dt.powi(3) / 3.0;
            q[(pos, rate)] = dens * dt * dt / 2.0;
            q[(rate, pos)] = dens * dt * dt / 2.0;
            q[(rate, rate)] = dens * dt;
        }
        let x = &f * &s.x;
        let p = &f * &s.p * f.transpose() + q;
        Some(State {
            t_ns: t_ns.max(s.t_ns),
            x,
            p,
        })
    }

    /// `H` of a head at `r` (3 × n).
    pub(crate) fn h_at(&self, r: &Vector3<f64>) -> DMatrix<f64> {
        let k = self.k();
        let mut h = DMatrix::<f64>::zeros(3, 6 + 2 * k);
        h.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
        let b = -skew(r) * &self.basis;
        h.view_mut((0, 6), (3, k)).copy_from(&b);
        h
    }

    /// Fold in head `head`'s velocity `v_meas` (vehicle axes, m/s, already rotated from the
    /// head's axes) with covariance `cov` (m²/s²), taken at `t_ns`. The state is predicted
    /// to `t_ns` first; a measurement beyond the gate is rejected and counted. Input errors
    /// (unknown head, non-finite value, covariance not symmetric positive definite, a time
    /// before the state's) change nothing but the head's counters.
    ///
    /// The filter starts (or restarts, when every head is stale) from the first valid
    /// measurement: `v = z − ω × r` with the prior rate σ carried into `v`'s covariance.
    pub fn update(
        &mut self,
        head: usize,
        t_ns: u64,
        v_meas: Vector3<f64>,
        cov: Matrix3<f64>,
    ) -> Result<Verdict, FusionError> {
        let Some(r) = self.arms.get(head).copied() else {
            return Err(FusionError::UnknownHead(head));
        };
        let checked = check_input(head, &v_meas, &cov);
        let cov = match checked {
            Ok(c) => c,
            Err(e) => {
                self.heads[head].counters.invalid += 1;
                return Err(e);
            }
        };
        let (t_ns, v_meas) = match &self.state {
            Some(s) if t_ns < s.t_ns => {
                let late = s.t_ns - t_ns;
                if late > MAX_LATE_NS {
                    self.heads[head].counters.out_of_order += 1;
                    return Err(FusionError::OutOfOrder {
                        head,
                        t_ns,
                        state_ns: s.t_ns,
                    });
                }
                // A measurement a little older than the state (heads on different links
                // arrive out of their time order): carried to the state's time by the
                // model, z + δ·(a − [r]× U θ̇), and folded in there.
                let k = self.k();
                let dt = late as f64 * 1e-9;
                let a = Vector3::new(s.x[3], s.x[4], s.x[5]);
                let w_dot = &self.basis * s.x.rows(6 + k, k);
                let w_dot = Vector3::new(w_dot[0], w_dot[1], w_dot[2]);
                (s.t_ns, v_meas + (a - skew(&r) * w_dot) * dt)
            }
            _ => (t_ns, v_meas),
        };
        let any_active = (0..self.arms.len()).any(|i| self.is_active(i, t_ns));
        let prior = match self.predict(t_ns) {
            Some(p) if any_active => p,
            _ => {
                self.start(head, t_ns, &r, &v_meas, &cov);
                return Ok(Verdict::Accepted { distance: 0.0 });
            }
        };
        let h = self.h_at(&r);
        let nu = DVector::from_column_slice(v_meas.as_slice()) - &h * &prior.x;
        let rm = DMatrix::from_column_slice(3, 3, cov.as_slice());
        let s = &h * &prior.p * h.transpose() + &rm;
        let Some(chol) = Cholesky::new(s) else {
            // The prediction lost positive definiteness (cannot happen with r > 0 and a
            // PSD P, but never a panic): start again from this measurement.
            self.start(head, t_ns, &r, &v_meas, &cov);
            return Ok(Verdict::Accepted { distance: 0.0 });
        };
        let distance = nu.dot(&chol.solve(&nu)).max(0.0).sqrt();
        if distance.is_nan() || distance > self.settings.gate_sigma {
            self.heads[head].reject(self.settings.disagree_after);
            return Ok(Verdict::Rejected { distance });
        }
        // K = P Hᵀ S⁻¹, i.e. Kᵀ = S⁻¹ H P (P symmetric).
        let kt = chol.solve(&(&h * &prior.p));
        let kg = kt.transpose();
        let x = &prior.x + &kg * &nu;
        let n = x.len();
        let ikh = DMatrix::<f64>::identity(n, n) - &kg * &h;
        // Joseph form, then symmetrised.
        let p = &ikh * &prior.p * ikh.transpose() + &kg * &rm * kg.transpose();
        let p = (&p + p.transpose()) * 0.5;
        self.state = Some(State { t_ns, x, p });
        self.heads[head].accept(t_ns);
        self.cap_unseen(t_ns);
        Ok(Verdict::Accepted { distance })
    }

    /// Keeps the state bounded in the rate directions the counting heads cannot see now (a
    /// head stale or disagreeing for the rest of a drive would otherwise let their variance
    /// grow as t³, and with it the cancellation in the velocity they are tied to): when the
    /// σ of such a direction passes twice `unobserved_rate_sigma_radps` (of its rate: twice
    /// the initial angular-acceleration σ), a pseudo-measurement "0 ± that σ" is folded in.
    /// Nothing valid depends on those directions.
    fn cap_unseen(&mut self, t_ns: u64) {
        let (now, _) = self.counting(t_ns);
        let k = self.k();
        let su = self.settings.unobserved_rate_sigma_radps;
        for n in now.unseen() {
            let c = self.basis.transpose() * n;
            if c.norm() < 1e-9 {
                continue; // Not in the state at all.
            }
            for (offset, sigma) in [(6, su), (6 + k, INITIAL_ANGULAR_ACCEL_SIGMA)] {
                let Some(s) = self.state.as_mut() else { return };
                let mut h = DVector::<f64>::zeros(s.x.len());
                h.rows_mut(offset, k).copy_from(&c);
                let ph = &s.p * &h;
                let var = h.dot(&ph);
                let r = sigma * sigma;
                if var.is_finite() && var > 4.0 * r {
                    pseudo_update(s, &h, &ph, var, r);
                }
            }
        }
    }

    fn start(
        &mut self,
        head: usize,
        t_ns: u64,
        r: &Vector3<f64>,
        z: &Vector3<f64>,
        cov: &Matrix3<f64>,
    ) {
        let k = self.k();
        let n = 6 + 2 * k;
        let mut x = DVector::<f64>::zeros(n);
        x.rows_mut(0, 3).copy_from(z);
        // v = z + [r]× U θ with θ ~ N(0, σω² I): Cov(v) = R + σω² B Bᵀ, Cov(v, θ) = σω² B.
        let b = skew(r) * &self.basis;
        let w2 = INITIAL_RATE_SIGMA * INITIAL_RATE_SIGMA;
        let mut p = DMatrix::<f64>::zeros(n, n);
        p.view_mut((0, 0), (3, 3))
            .copy_from(&(cov + &b * b.transpose() * w2));
        p.view_mut((0, 6), (3, k)).copy_from(&(&b * w2));
        p.view_mut((6, 0), (k, 3)).copy_from(&(b.transpose() * w2));
        for i in 0..3 {
            p[(3 + i, 3 + i)] = INITIAL_ACCEL_SIGMA * INITIAL_ACCEL_SIGMA;
        }
        for i in 0..k {
            p[(6 + i, 6 + i)] = w2;
            p[(6 + k + i, 6 + k + i)] = INITIAL_ANGULAR_ACCEL_SIGMA * INITIAL_ANGULAR_ACCEL_SIGMA;
        }
        self.state = Some(State { t_ns, x, p });
        self.heads[head].accept(t_ns);
    }
}

/// Folds the scalar pseudo-measurement `hᵀ x = 0` with variance `r` into `s` (`ph = P h`,
/// `var = hᵀ P h`).
fn pseudo_update(s: &mut State, h: &DVector<f64>, ph: &DVector<f64>, var: f64, r: f64) {
    let sv = var + r;
    let kg = ph / sv;
    let nu = -h.dot(&s.x);
    s.x += &kg * nu;
    // Joseph form for a scalar: (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ.
    let n = s.x.len();
    let ikh = DMatrix::<f64>::identity(n, n) - &kg * h.transpose();
    let p = &ikh * &s.p * ikh.transpose() + &kg * kg.transpose() * r;
    s.p = (&p + p.transpose()) * 0.5;
}

/// The measurement checked: every value finite, the covariance symmetric (to 1e-9 of its
/// largest entry) and positive definite; returned symmetrised.
fn check_input(
    head: usize,
    v: &Vector3<f64>,
    cov: &Matrix3<f64>,
) -> Result<Matrix3<f64>, FusionError> {
    if !v.iter().all(|c| c.is_finite()) {
        return Err(FusionError::NonFinite { head });
    }
    if !cov.iter().all(|c| c.is_finite()) {
        return Err(FusionError::NotPositiveDefinite { head });
    }
    let scale = cov.amax();
    if (cov - cov.transpose()).amax() > 1e-9 * scale {
        return Err(FusionError::NotPositiveDefinite { head });
    }
    let c = (cov + cov.transpose()) * 0.5;
    if scale > 0.0 && Cholesky::new(c).is_some() {
        Ok(c)
    } else {
        Err(FusionError::NotPositiveDefinite { head })
    }
}
