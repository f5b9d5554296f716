//! Doppler shifts → body-frame velocity, slip and pitch angles, and their uncertainty.
//!
//! Owns the inversion `v = (λ/2) M⁺ f` (least squares for N > 3, with the residual as a free
//! fault detector), the degraded solutions when beams drop out, the paper's closed forms for
//! the Janus layout (eqs. 7–9, 17, 18) and the error model (eq. 19), and the propagation of
//! per-beam frequency σ to velocity covariance `(λ/2)² W Σ Wᵀ`.
//!
//! Degraded solutions: when some beams are invalid, a velocity component `c·v` stays exact
//! whenever `c` lies in the row space of the remaining beams (the fore/aft pair 1&2 alone
//! still gives vx exactly). Components that are not determined may become determined by
//! assuming `vz = 0` (no heave); they are then flagged [`ComponentStatus::AssumesNoHeave`].
//! Every subset of beams is analysed once in [`Solver::new`], so solving allocates nothing.
//!
//! Sign convention: body frame X forward, Y right, Z down. A positive `vz` is a downward
//! velocity; the paper's "upward heave speed" of Fig. 4 is `-vz`.

use crate::physics::geometry::Geometry;
use nalgebra::{DMatrix, Matrix3, Vector3};
use thiserror::Error;

/// Most beams a solver handles (subsets are tabulated: 2^N entries): the protocol's limit.
pub use crate::head::protocol::MAX_BEAMS;

/// Relative singular-value threshold below which a direction counts as undetermined.
const RANK_TOL: f64 = 1.0e-9;

/// Errors of the velocity solution.
#[derive(Debug, Error, PartialEq)]
pub enum SolveError {
    /// The number of Doppler values does not match the geometry.
    #[error("expected {expected} Doppler shifts (one per beam), got {got}")]
    WrongBeamCount {
        /// Beams in the geometry.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A Doppler value that is marked valid is NaN or infinite.
    #[error("Doppler shift of beam {beam} is not a finite number ({value})")]
    NotFinite {
        /// 1-based beam number.
        beam: usize,
        /// The value.
        value: f64,
    },
    /// The geometry has more beams than the solver supports.
    #[error("{0} beams exceed the supported maximum of {MAX_BEAMS}")]
    TooManyBeams(usize),
    /// A Janus-only formula was asked of another geometry.
    #[error("this formula needs the Janus triple-beam layout")]
    NotJanus,
}

/// How a velocity component was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ComponentStatus {
    /// Determined by the valid beams alone.
    Exact,
    /// Determined only by also assuming `vz = 0` (flag it on the bus).
    AssumesNoHeave,
    /// Not determined by the valid beams.
    Unavailable,
}

impl ComponentStatus {
    /// Whether a value is available (exact or with the no-heave assumption).
    pub(crate) fn is_available(self) -> bool {
        self != ComponentStatus::Unavailable
    }
}

/// A velocity solution with per-component status and uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// Body-frame velocity (m/s). Components that are unavailable are NaN here; always read
    /// them through [`Solution::component`] or check [`Solution::status`].
    pub velocity: Vector3<f64>,
    /// Status of vx, vy, vz.
    pub status: [ComponentStatus; 3],
    /// Velocity covariance (m²/s²) when per-beam σ were given, for available components.
    pub covariance: Option<Matrix3<f64>>,
    /// RMS of the frequency residual (Hz) when more valid beams than unknowns.
    pub residual_rms_hz: Option<f64>,
    /// Number of beams used.
    pub beams_used: usize,
}

impl Solution {
    /// Component `axis` (0 = x, 1 = y, 2 = z) when available.
    pub fn component(&self, axis: usize) -> Option<f64> {
        self.status
            .get(axis)
            .filter(|s| s.is_available())
            .map(|_| self.velocity[axis])
    }

    /// Standard deviation of component `axis` (m/s) when known.
    pub fn sigma(&self, axis: usize) -> Option<f64> {
        let c = self.covariance?;
        self.component(axis)?;
        Some(c[(axis, axis)].max(0.0).sqrt())
    }

    /// Horizontal ground speed `hypot(vx, vy)` (m/s).
    pub fn speed(&self) -> Option<f64> {
        Some(self.component(0)?.hypot(self.component(1)?))
    }

    /// Vehicle slip angle `atan2(vy, vx)` (rad). Meaningless at standstill: gate it on speed.
    pub(crate) fn slip_angle(&self) -> Option<f64> {
        Some(self.component(1)?.atan2(self.component(0)?))
    }

    /// Bump (pitch) angle estimate: the apparent flow angle `atan(vz / vx)`, which for the
    /// Janus layout is exactly the paper's eq. 18 (assumes no true heave).
    pub fn pitch_angle(&self) -> Option<f64> {
        let vx = self.component(0)?;
        let vz = self.component(2)?;
        (vx != 0.0).then(|| (vz / vx).atan())
    }

    /// Whether any component relies on the no-heave assumption.
    pub(crate) fn assumes_no_heave(&self) -> bool {
        self.status.contains(&ComponentStatus::AssumesNoHeave)
    }
}

/// Pre-analysed solution of one subset of beams.
#[derive(Debug, Clone, Copy)]
struct SubsetPlan {
    /// v = (λ/2) W f, columns of beams outside the subset are zero.
    w: [[f64; MAX_BEAMS]; 3],
    status: [ComponentStatus; 3],
    beams: usize,
    /// Whether a residual exists (more valid beams than the rank used).
    redundant: bool,
}

/// Velocity solver for one geometry: tabulates every beam subset once; solving is
/// allocation-free.
#[derive(Debug, Clone)]
pub struct Solver {
    geometry: Geometry,
    plans: Vec<SubsetPlan>,
}

/// The rank of `m` (from its singular values) and its pseudo-inverse. With full column
/// rank the pseudo-inverse is `R⁻¹Qᵀ` of a Householder QR, exact to about κ·ε; nalgebra's
/// SVD pseudo-inverse was off by up to 6e-9 relative on well-conditioned heads (κ < 100),
/// which the forward∘inverse property test caught. Rank-deficient subsets keep the SVD's.
fn rank_and_pinv(m: &DMatrix<f64>) -> (usize, DMatrix<f64>) {
    let svd = m.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let tol = (smax * RANK_TOL).max(f64::MIN_POSITIVE);
    let rank = svd.singular_values.iter().filter(|&&s| s > tol).count();
    if rank == m.ncols() && m.nrows() >= m.ncols() {
        let qr = m.clone().qr();
        if let Some(r_inv) = qr.r().try_inverse() {
            return (rank, r_inv * qr.q().transpose());
        }
    }
    let pinv = svd
        .pseudo_inverse(tol)
        .unwrap_or_else(|_| DMatrix::zeros(m.ncols(), m.nrows()));
    (rank, pinv)
}

/// Whether unit axis `j` lies in the row space of `m` (given its pseudo-inverse).
fn axis_in_row_space(m: &DMatrix<f64>, pinv: &DMatrix<f64>, j: usize) -> bool {
    // Projection onto the row space is pinv·m; e_j is in it iff (pinv·m) e_j = e_j.
    let p = pinv * m;
    (0..3).all(|r| {
        let want = if r == j { 1.0 } else { 0.0 };
        (p[(r, j)] - want).abs() < 1.0e-7
    })
}

fn plan_subset(geometry: &Geometry, mask: usize) -> SubsetPlan {
    let idx: Vec<usize> = (0..geometry.beam_count())
        .filter(|i| mask & (1 << i) != 0)
        .collect();
    let mut plan = SubsetPlan {
        w: [[0.0; MAX_BEAMS]; 3],
        status: [ComponentStatus::Unavailable; 3],
        beams: idx.len(),
        redundant: false,
    };
    if idx.is_empty() {
        return plan;
    }
    let m = DMatrix::from_fn(idx.len(), 3, |r, c| geometry.beams()[idx[r]][c]);
    let (rank, pinv) = rank_and_pinv(&m);
    let exact: Vec<bool> = (0..3).map(|j| axis_in_row_space(&m, &pinv, j)).collect();
    let mut solve_matrix = pinv;
    if rank < 3 {
        // Try the no-heave assumption: add the row e_z with measurement 0.
        let mut aug = m.clone().insert_row(idx.len(), 0.0);
        aug[(idx.len(), 2)] = 1.0;
        let (aug_rank, aug_pinv) = rank_and_pinv(&aug);
        if aug_rank > rank {
            solve_matrix = aug_pinv.columns(0, idx.len()).into_owned();
            let aug_exact: Vec<bool> = (0..3)
                .map(|j| axis_in_row_space(&aug, &aug_pinv, j))
                .collect();
            for j in 0..3 {
                plan.status[j] = if exact[j] {
                    ComponentStatus::Exact
                } else if aug_exact[j] && j != 2 {
                    ComponentStatus::AssumesNoHeave
                } else {
                    ComponentStatus::Unavailable
                };
            }
        } else {
            for (status, &e) in plan.status.iter_mut().zip(&exact) {
                if e {
                    *status = ComponentStatus::Exact;
                }
            }
        }
    } else {
        plan.status = [ComponentStatus::Exact; 3];
        plan.redundant = idx.len() > 3;
    }
    for (c, &beam) in idx.iter().enumerate() {
        for r in 0..3 {
            plan.w[r][beam] = solve_matrix[(r, c)];
        }
    }
    plan
}

impl Solver {
    /// Analyse every subset of the geometry's beams.
    pub fn new(geometry: &Geometry) -> Result<Self, SolveError> {
        let n = geometry.beam_count();
        if n > MAX_BEAMS {
            return Err(SolveError::TooManyBeams(n));
        }
        let plans = (0..(1usize << n))
            .map(|mask| plan_subset(geometry, mask))
            .collect();
        Ok(Solver {
            geometry: geometry.clone(),
            plans,
        })
    }

    /// The geometry solved for.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// Solve with every beam valid.
    pub fn solve(&self, doppler_hz: &[f64]) -> Result<Solution, SolveError> {
        let all = [true; MAX_BEAMS];
        self.solve_masked(doppler_hz, &all[..doppler_hz.len().min(MAX_BEAMS)], None)
    }

    /// Solve from the beams marked valid, optionally with per-beam frequency σ (Hz) for the
    /// covariance. Invalid beams' values are ignored (they may be NaN).
    pub fn solve_masked(
        &self,
        doppler_hz: &[f64],
        valid: &[bool],
        sigma_hz: Option<&[f64]>,
    ) -> Result<Solution, SolveError> {
        let n = self.geometry.beam_count();
        for got in [doppler_hz.len(), valid.len()]
            .into_iter()
            .chain(sigma_hz.map(<[f64]>::len))
        {
            if got != n {
                return Err(SolveError::WrongBeamCount { expected: n, got });
            }
        }
        let mut mask = 0usize;
        for (i, (&f, &ok)) in doppler_hz.iter().zip(valid).enumerate() {
            if ok {
                if !f.is_finite() {
                    return Err(SolveError::NotFinite {
                        beam: i + 1,
                        value: f,
                    });
                }
                mask |= 1 << i;
            }
        }
        let plan = &self.plans[mask];
        let half_lambda = self.geometry.wavelength_m() / 2.0;
        let mut v = Vector3::zeros();
        for (r, row) in plan.w.iter().enumerate() {
            let mut acc = 0.0;
            for i in 0..n {
                if mask & (1 << i) != 0 {
                    acc += row[i] * doppler_hz[i];
                }
            }
            v[r] = if plan.status[r].is_available() {
                half_lambda * acc
            } else {
                f64::NAN
            };
        }
        let covariance = sigma_hz.map(|s| {
            let mut c = Matrix3::zeros();
            for i in (0..n).filter(|i| mask & (1 << i) != 0) {
                let var = s[i] * s[i];
                for r in 0..3 {
                    for k in 0..3 {
                        c[(r, k)] += half_lambda * half_lambda * plan.w[r][i] * plan.w[k][i] * var;
                    }
                }
            }
            c
        });
        let residual_rms_hz = plan.redundant.then(|| {
            let k = self.geometry.doppler_scale();
            let mut ss = 0.0;
            for i in (0..n).filter(|i| mask & (1 << i) != 0) {
                let model = k * self.geometry.beams()[i].dot(&v);
                ss += (doppler_hz[i] - model).powi(2);
            }
            (ss / plan.beams as f64).sqrt()
        });
        Ok(Solution {
            velocity: v,
            status: plan.status,
            covariance,
            residual_rms_hz,
            beams_used: plan.beams,
        })
    }
}

/// Janus closed form, eqs. 7–9: `(vx, vy, vz)` from `f = [f1, f2, f3]` (Hz).
pub fn janus_closed_form(
    wavelength_m: f64,
    alpha_rad: f64,
    theta_rad: f64,
    f: [f64; 3],
) -> Vector3<f64> {
    let l4 = wavelength_m / 4.0;
    let (sa, ca) = alpha_rad.sin_cos();
    let (st, ct) = theta_rad.sin_cos();
    Vector3::new(
        l4 * (f[1] - f[0]) / (ca * ct),
        l4 * (f[1] - f[2]) / (ca * st),
        l4 * (f[0] + f[2]) / sa,
    )
}

/// The paper's bump-angle estimate, eq. 18: `atan((f1+f3) cos θ / ((f2−f1) tan α))` (rad).
/// `None` when `f2 = f1` (no forward motion: the angle is undefined).
pub fn janus_pitch_eq18(alpha_rad: f64, theta_rad: f64, f: [f64; 3]) -> Option<f64> {
    let den = (f[1] - f[0]) * alpha_rad.tan();
    (den != 0.0).then(|| ((f[0] + f[2]) * theta_rad.cos() / den).atan())
}

/// The paper's level-corrected forward speed, eq. 17: `λ(f2−f1) / (4 cos α cos θ cos β)`.
pub(crate) fn janus_vx_eq17(
    wavelength_m: f64,
    alpha_rad: f64,
    theta_rad: f64,
    pitch_rad: f64,
    f: [f64; 3],
) -> f64 {
    wavelength_m * (f[1] - f[0]) / (4.0 * alpha_rad.cos() * theta_rad.cos() * pitch_rad.cos())
}

/// Relative vx error from bump β with heave, eq. 19, in this crate's body frame (Z down):
/// `Δvx/vx = −(vz/vx) tan β`. With the paper's upward heave speed `v_up = −vz` this is the
/// paper's `(v_up/vx) tan β`.
pub fn relative_error_eq19(vx_mps: f64, vz_mps: f64, pitch_rad: f64) -> f64 {
    -(vz_mps / vx_mps) * pitch_rad.tan()
}

/// Relative vx error by full simulation: forward model with the rotated beams (eq. 13), then
/// eq. 17 with the true β. Needs a Janus geometry.
pub fn simulated_relative_error(
    geometry: &Geometry,
    velocity: Vector3<f64>,
    attitude: &crate::physics::geometry::Attitude,
) -> Result<f64, SolveError> {
    let (alpha, theta) = geometry.janus_angles().ok_or(SolveError::NotJanus)?;
    let f = geometry.forward(&velocity, attitude);
    let vx = janus_vx_eq17(
        geometry.wavelength_m(),
        alpha,
        theta,
        attitude.pitch_rad,
        [f[0], f[1], f[2]],
    );
    Ok((vx - velocity.x) / velocity.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::geometry::{paper, Attitude, GeometryConfig};

    #[test]
    fn general_inverse_agrees_with_closed_form() {
        let g = paper();
        let s = Solver::new(&g).unwrap();
        let v = Vector3::new(23.0, -1.7, 0.4);
        let f = g.forward(&v, &Attitude::LEVEL);
        let sol = s.solve(&f).unwrap();
        let (a, t) = g.janus_angles().unwrap();
        let cf = janus_closed_form(g.wavelength_m(), a, t, [f[0], f[1], f[2]]);
        // 1e-9 m/s: both are exact inversions; only round-off of ~1e7 Hz inputs differs.
        assert!((sol.velocity - v).norm() < 1e-9);
        assert!((cf - v).norm() < 1e-9);
        assert_eq!(sol.status, [ComponentStatus::Exact; 3]);
        assert!(sol.residual_rms_hz.is_none());
    }

    #[test]
    fn eq18_equals_flow_angle() {
        let g = paper();
        let s = Solver::new(&g).unwrap();
        let att = Attitude::from_degrees(6.0, 0.0);
        let f = g.forward(&Vector3::new(15.0, 0.0, 0.0), &att);
        let sol = s.solve(&f).unwrap();
        let (a, t) = g.janus_angles().unwrap();
        let eq18 = janus_pitch_eq18(a, t, [f[0], f[1], f[2]]).unwrap();
        // With no heave and no roll eq. 18 is exact: 1e-12 rad is round-off.
        assert!((eq18 - 6f64.to_radians()).abs() < 1e-12);
        assert!((sol.pitch_angle().unwrap() - eq18).abs() < 1e-12);
    }

    /// The paper geometry's solver, a velocity with slip and heave, and its Doppler shifts
    /// (level).
    fn solver_and_shifts() -> (Solver, Vector3<f64>, Vec<f64>) {
        let g = paper();
        let v = Vector3::new(12.0, 0.8, 0.3);
        let f = g.forward(&v, &Attitude::LEVEL);
        (Solver::new(&g).unwrap(), v, f)
    }

    #[test]
    fn fore_aft_pair_alone_gives_exact_vx() {
        let (s, v, f) = solver_and_shifts();
        let sol = s.solve_masked(&f, &[true, true, false], None).unwrap();
        assert_eq!(sol.status[0], ComponentStatus::Exact);
        assert_eq!(sol.status[1], ComponentStatus::AssumesNoHeave);
        assert_eq!(sol.status[2], ComponentStatus::Unavailable);
        // vx is exact: round-off only.
        assert!((sol.component(0).unwrap() - v.x).abs() < 1e-9);
        assert!(sol.component(2).is_none());
        // vy carries the heave error: vz sinα / (cosα sinθ) folded in.
        assert!((sol.component(1).unwrap() - v.y).abs() > 0.1);
        assert!(sol.assumes_no_heave());
    }

    #[test]
    fn outer_pair_gives_vz_only() {
        let (s, v, f) = solver_and_shifts();
        let sol = s.solve_masked(&f, &[true, false, true], None).unwrap();
        assert_eq!(
            sol.status,
            [
                ComponentStatus::Unavailable,
                ComponentStatus::Unavailable,
                ComponentStatus::Exact
            ]
        );
        assert!((sol.component(2).unwrap() - v.z).abs() < 1e-9);
        let none = s.solve_masked(&f, &[false; 3], None).unwrap();
        assert!(none.speed().is_none() && none.component(2).is_none());
    }

    #[test]
    fn invalid_beam_values_are_ignored_but_valid_nan_is_an_error() {
        let g = paper();
        let s = Solver::new(&g).unwrap();
        let f = [1.0e6, f64::NAN, 2.0e6];
        assert!(s.solve_masked(&f, &[true, false, true], None).is_ok());
        assert!(matches!(
            s.solve(&f),
            Err(SolveError::NotFinite { beam: 2, .. })
        ));
        assert_eq!(
            s.solve(&[1.0, 2.0]).unwrap_err(),
            SolveError::WrongBeamCount {
                expected: 3,
                got: 2
            }
        );
    }

    #[test]
    fn covariance_matches_closed_form_for_janus() {
        let g = paper();
        let s = Solver::new(&g).unwrap();
        let sigma = 1000.0;
        let f = g.forward(&Vector3::new(10.0, 0.0, 0.0), &Attitude::LEVEL);
        let sol = s.solve_masked(&f, &[true; 3], Some(&[sigma; 3])).unwrap();
        let (a, t) = g.janus_angles().unwrap();
        // vx = λ(f2−f1)/(4 cosα cosθ): σ = λ √2 σf / (4 cosα cosθ).
        let want = g.wavelength_m() * 2f64.sqrt() * sigma / (4.0 * a.cos() * t.cos());
        // Relative 1e-9: same linear algebra, different order of operations.
        assert!((sol.sigma(0).unwrap() / want - 1.0).abs() < 1e-9);
    }

    #[test]
    fn redundant_beams_give_a_residual_that_flags_a_fault() {
        let mut beams = vec![];
        for (a, t) in [(55.0, 135.0), (55.0, 45.0), (55.0, -45.0), (55.0, -135.0)] {
            beams.push(crate::physics::geometry::BeamConfig {
                alpha_deg: Some(a),
                theta_deg: Some(t),
                unit: None,
            });
        }
        let g = GeometryConfig {
            beams: Some(beams),
            ..Default::default()
        }
        .build()
        .unwrap();
        let s = Solver::new(&g).unwrap();
        let v = Vector3::new(20.0, 1.0, -0.2);
        let mut f = g.forward(&v, &Attitude::LEVEL);
        let clean = s.solve(&f).unwrap();
        // Consistent data: residual is round-off (< 1e-6 Hz on ~1e7 Hz shifts).
        assert!(clean.residual_rms_hz.unwrap() < 1e-6);
        assert!((clean.velocity - v).norm() < 1e-9);
        f[3] += 50_000.0;
        let faulty = s.solve(&f).unwrap();
        // By symmetry each of the four beams has leverage 3/4, so a fault δ leaves a residual
        // vector of norm δ·√(1 − 3/4) = δ/2 and an RMS over 4 beams of δ/4 = 12.5 kHz.
        // Relative 1e-9: exact linear algebra, round-off only.
        let rms = faulty.residual_rms_hz.unwrap();
        assert!((rms / 12_500.0 - 1.0).abs() < 1e-9, "{rms}");
    }

    #[test]
    fn paper_eq19_example() {
        // Paper Fig. 4 example: vx 15 m/s, upward heave 0.2 m/s (vz = −0.2 here), β 10°.
        let e = relative_error_eq19(15.0, -0.2, 10f64.to_radians());
        // Paper prints 0.2351 %: four significant digits, so ±5e-8 as a fraction.
        assert!((e - 0.002351).abs() < 5e-8, "{e}");
        let g = paper();
        let sim = simulated_relative_error(
            &g,
            Vector3::new(15.0, 0.0, -0.2),
            &Attitude::from_degrees(10.0, 0.0),
        )
        .unwrap();
        // eq. 17 with the true β is exact for the Janus pair: agreement to round-off.
        assert!((sim - e).abs() < 1e-12, "{sim} vs {e}");
    }
}
