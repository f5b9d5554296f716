//! Alias resolution of one measurement: which true Doppler each beam saw, from a predicted
//! velocity and the consistency of the beams with each other, or a refusal with its reason.
//!
//! Every beam's measured value allows several true values ([`SamplingMode::candidates`]). Around
//! a prior (a filter's prediction or a coarse speed) only those inside the *physical window*
//! are kept: per axis `gate·σ + a_max·Δt` (σ of prediction and measurement, `a_max` the
//! configured acceleration limit, `Δt` the head time since the last accepted measurement),
//! projected on the beam. Each combination of the beams' candidates is solved for a velocity
//! and kept only when that velocity lies inside the window and the physical envelope (speed,
//! reverse speed, |vy| and |vz| bounds): a wrong `k` on one beam shows up as a vz of
//! `λ·fs/(4 sin α)` (19 m/s at 40 MS/s), far outside it. The combinations left are ranked
//! by their Mahalanobis distance to the prediction in frequency space,
//! `d² = eᵀ (k² M P Mᵀ + R)⁻¹ e`.
//!
//! - none left: the jump is one no vehicle can make → [`Reason::Implausible`];
//! - one left, or the best is at least `gate²` ahead in d² of every other one that differs
//!   from it by more than the measurement noise: resolved;
//! - otherwise [`Reason::Ambiguous`]. With [`Selection::Unique`] (a coarse speed, or the
//!   whole envelope) any second distinct combination is ambiguous, whatever its d².
//!
//! Without a prior the measurement is taken as measured (in band) and only the envelope is
//! checked: the start-up assumption of [`super::Acquire::InBand`].
//!
//! Allocation-free: candidates live in fixed arrays, the solve uses [`Solver`]'s tabulated
//! subsets, the covariance is an 8×8 stack matrix.

use super::alias::MAX_CANDIDATES;
use super::config::AmbiguityConfig;
use crate::head::sampling::SamplingMode;
use crate::physics::geometry::Geometry;
use crate::physics::solve::{ComponentStatus, Solution, SolveError, Solver, MAX_BEAMS};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Most combinations of candidates examined for one measurement; more is ambiguous.
const MAX_COMBINATIONS: usize = 4096;

/// Floor of a beam's frequency σ (Hz) when the measurement gives none or a smaller one.
const SIGMA_FLOOR_HZ: f64 = 100.0;

/// A predicted head velocity a measurement is resolved against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Predicted velocity at the measurement's time (head axes, m/s).
    pub velocity: Vector3<f64>,
    /// Its covariance (m²/s²).
    pub covariance: Matrix3<f64>,
    /// Head time (s) since the prediction was last corrected by an accepted measurement:
    /// the physical window widens by the acceleration limits × this.
    pub elapsed_s: f64,
}

impl Prior {
    /// A prior from a coarse speed (e.g. wheel speed): vx within the configured tolerance,
    /// vy and vz anywhere inside the envelope at that speed.
    pub fn from_coarse_speed(speed_mps: f64, cfg: &AmbiguityConfig) -> Prior {
        let g = cfg.gate_sigma;
        let sx = cfg.coarse_tolerance(speed_mps) / g;
        let sy = cfg.max_lateral_at(speed_mps) / g;
        let sz = cfg.max_vertical_at(speed_mps) / g;
        Prior {
            velocity: Vector3::new(speed_mps, 0.0, 0.0),
            covariance: Matrix3::from_diagonal(&Vector3::new(sx * sx, sy * sy, sz * sz)),
            elapsed_s: 0.0,
        }
    }

    /// A prior covering the whole physical envelope (for a lock after a lost one: only a
    /// resolution unique inside the envelope counts).
    pub fn envelope(cfg: &AmbiguityConfig) -> Prior {
        Prior::envelope_below(cfg, cfg.max_speed_mps)
    }

    /// [`Prior::envelope`] with the top speed lowered to `max_speed_mps`.
    pub(crate) fn envelope_below(cfg: &AmbiguityConfig, max_speed_mps: f64) -> Prior {
        let g = cfg.gate_sigma;
        let top = max_speed_mps.min(cfg.max_speed_mps).max(0.0);
        let centre = (top - cfg.max_reverse_speed_mps) / 2.0;
        let sx = (top + cfg.max_reverse_speed_mps) / 2.0 / g;
        let sy = cfg.max_lateral_at(top) / g;
        let sz = cfg.max_vertical_at(top) / g;
        Prior {
            velocity: Vector3::new(centre, 0.0, 0.0),
            covariance: Matrix3::from_diagonal(&Vector3::new(sx * sx, sy * sy, sz * sz)),
            elapsed_s: 0.0,
        }
    }

    fn is_finite(&self) -> bool {
        self.velocity.iter().all(|v| v.is_finite())
            && self.covariance.iter().all(|v| v.is_finite())
            && self.elapsed_s.is_finite()
            && self.elapsed_s >= 0.0
    }
}

/// How a resolution around a prior is decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The best hypothesis wins when it is `gate²` ahead in d² of every distinct other one
    /// (tracking with a filter's prediction).
    Track,
    /// Any second distinct hypothesis inside the window is ambiguous (a coarse speed or the
    /// envelope: a box, not a distribution).
    Unique,
}

/// One measurement of all beams as the estimator reported it.
#[derive(Debug, Clone, Copy)]
pub struct Measured<'a> {
    /// How the head's sampling aliases.
    pub sampling: SamplingMode,
    /// Sample rate of the record (Hz); 0 when unknown (then no alias is considered).
    pub fs_hz: f64,
    /// Reported (aliased) Doppler per beam, Hz; ignored where not valid.
    pub doppler_hz: &'a [f64],
    /// Per-beam validity.
    pub valid: &'a [bool],
    /// Per-beam frequency σ (Hz); `None` where unknown.
    pub sigma_hz: &'a [Option<f64>],
    /// Per-beam fold guard (Hz): a real-sampled tone closer than this to a fold
    /// ([`SamplingMode::fold_distance_hz`]) overlaps its own mirror image, so its estimate is
    /// biased toward the fold and which side it is on is unknown (see [`Measured::at_fold`]).
    /// Empty (or 0) where none is known.
    pub fold_guard_hz: &'a [f64],
}

impl Measured<'_> {
    /// Whether beam `i`'s tone lies within its fold guard of a fold (never for I/Q).
    pub fn at_fold(&self, i: usize) -> bool {
        let guard = self.fold_guard_hz.get(i).copied().unwrap_or(0.0);
        let Some(&f) = self.doppler_hz.get(i) else {
            return false;
        };
        guard > 0.0 && self.sampling.fold_distance_hz(f, self.fs_hz) < guard
    }

    /// Whether any valid beam is [at a fold](Measured::at_fold).
    pub fn any_at_fold(&self) -> bool {
        (0..self.doppler_hz.len().min(self.valid.len())).any(|i| self.valid[i] && self.at_fold(i))
    }
}

/// Why a measurement is not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// No beam is valid.
    NoBeams,
    /// No alias hypothesis lies inside the physical window around the prior: a jump that no
    /// vehicle can make.
    Implausible,
    /// Two or more distinct hypotheses are consistent with the prior.
    Ambiguous,
    /// The velocity (as measured, without a prior) lies outside the physical envelope: most
    /// likely an alias of a speed beyond the band.
    OutOfEnvelope,
    /// No lock and no way to acquire one now (no coarse speed, acquisition not allowed).
    NotLocked,
}

impl Reason {
    /// Its code in `TLDV_Quality.LastRefusal` (0 is "accepted").
    pub fn code(self) -> u8 {
        match self {
            Reason::NoBeams => 1,
            Reason::Implausible => 2,
            Reason::Ambiguous => 3,
            Reason::OutOfEnvelope => 4,
            Reason::NotLocked => 5,
        }
    }

    /// Short machine-readable name.
    pub fn name(self) -> &'static str {
        match self {
            Reason::NoBeams => "no-beams",
            Reason::Implausible => "implausible",
            Reason::Ambiguous => "ambiguous",
            Reason::OutOfEnvelope => "out-of-envelope",
            Reason::NotLocked => "not-locked",
        }
    }
}

/// The outcome of a resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every beam's true Doppler is the reported one (inside the band).
    InBand,
    /// At least one beam was unwrapped (`+k·fs`) or unfolded (sign at a fold).
    Unwrapped,
    /// Not accepted: the velocity must not be used.
    Rejected(Reason),
}

impl Verdict {
    /// Whether the measurement may be used.
    pub fn is_accepted(self) -> bool {
        !matches!(self, Verdict::Rejected(_))
    }
}

/// A resolved (or refused) measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolution {
    /// What was decided.
    pub verdict: Verdict,
    /// The true Doppler per beam (Hz) of the chosen hypothesis; the reported value where
    /// rejected or not valid.
    pub doppler_hz: [f64; MAX_BEAMS],
    /// The velocity of the chosen hypothesis (`None` when rejected).
    pub solution: Option<Solution>,
}

/// Resolves measurements of one geometry and sampling mode.
#[derive(Debug, Clone)]
pub struct Resolver {
    solver: Solver,
    cfg: AmbiguityConfig,
}

/// Which beams are valid, as a list.
struct ValidBeams {
    idx: [usize; MAX_BEAMS],
    n: usize,
}

/// The candidates of each valid beam (slot = position among the valid beams): their
/// values, how many, the beam's predicted Doppler, and the number of combinations.
struct Candidates {
    cand: [[f64; MAX_CANDIDATES]; MAX_BEAMS],
    count: [usize; MAX_BEAMS],
    predicted: [f64; MAX_BEAMS],
    combos: usize,
}

impl Resolver {
    /// A resolver for `geometry` with the limits of `cfg`.
    pub fn new(geometry: &Geometry, cfg: &AmbiguityConfig) -> Result<Self, SolveError> {
        Ok(Resolver {
            solver: Solver::new(geometry)?,
            cfg: cfg.clone(),
        })
    }

    /// A resolver from an already built solver (of the gateway's geometry).
    pub(crate) fn from_solver(solver: Solver, cfg: &AmbiguityConfig) -> Self {
        Resolver {
            solver,
            cfg: cfg.clone(),
        }
    }

    /// The limits in use.
    pub fn config(&self) -> &AmbiguityConfig {
        &self.cfg
    }

    /// The physical window half-widths (m/s) per axis around `prior`, before the
    /// measurement's own noise: `gate·σ_prior + a_max·Δt`.
    pub fn window(&self, prior: &Prior) -> [f64; 3] {
        let c = &self.cfg;
        let accel = [
            c.max_longitudinal_accel_mps2,
            c.max_lateral_accel_mps2,
            c.max_vertical_accel_mps2,
        ];
        let mut w = [0.0; 3];
        for (j, w) in w.iter_mut().enumerate() {
            *w = c.gate_sigma * prior.covariance[(j, j)].max(0.0).sqrt()
                + accel[j] * prior.elapsed_s;
        }
        w
    }

    /// Whether `solution` lies inside the physical envelope (speed, reverse speed, |vy|, |vz|
    /// bounds); only available components are judged.
    pub(crate) fn in_envelope(&self, s: &Solution) -> bool {
        self.in_envelope_below(s, self.cfg.max_speed_mps)
    }

    /// [`Resolver::in_envelope`] with the top speed lowered to `max_speed_mps`.
    fn in_envelope_below(&self, s: &Solution, max_speed_mps: f64) -> bool {
        let c = &self.cfg;
        let vx = s.component(0);
        let vy = s.component(1);
        if vx.is_some_and(|vx| vx < -c.max_reverse_speed_mps) {
            return false;
        }
        let speed = match (vx, vy) {
            (Some(x), Some(y)) => x.hypot(y),
            (Some(x), None) => x.abs(),
            (None, Some(y)) => y.abs(),
            (None, None) => 0.0,
        };
        if speed > max_speed_mps.min(c.max_speed_mps) {
            return false;
        }
        if let (Some(vx), Some(vy)) = (vx, vy) {
            if vy.abs() > c.max_lateral_at(vx) {
                return false;
            }
        }
        if s.status[2] == ComponentStatus::Exact && s.velocity[2].abs() > c.max_vertical_at(speed) {
            return false;
        }
        true
    }

    /// The plausibility test of a measured velocity against a prediction: every exactly
    /// determined component within the physical window (widened by the measurement's own
    /// `gate·σ`), and the whole inside the envelope.
    /// The top speed is `max_speed_mps` where that is below the envelope's.
    fn is_plausible_below(&self, s: &Solution, prior: &Prior, max_speed_mps: f64) -> bool {
        if !self.in_envelope_below(s, max_speed_mps) {
            return false;
        }
        let w = self.window(prior);
        (0..3).all(|j| {
            if s.status[j] != ComponentStatus::Exact {
                return true;
            }
            let own = s.sigma(j).unwrap_or(0.0) * self.cfg.gate_sigma;
            (s.velocity[j] - prior.velocity[j]).abs() <= w[j] + own
        })
    }

    fn valid_beams(&self, m: &Measured<'_>) -> ValidBeams {
        let n = self.solver.geometry().beam_count();
        let mut v = ValidBeams {
            idx: [0; MAX_BEAMS],
            n: 0,
        };
        for i in 0..n.min(m.valid.len()).min(m.doppler_hz.len()) {
            if m.valid[i] && m.doppler_hz[i].is_finite() {
                v.idx[v.n] = i;
                v.n += 1;
            }
        }
        v
    }

    /// Beam `i`'s σ (Hz) as the resolution uses it: the measurement's, floored, and at a
    /// fold at least the fold guard (the estimate's bias there is up to the distance to the
    /// fold, and the mirror hypothesis lies twice that away).
    fn sigma(m: &Measured<'_>, i: usize) -> f64 {
        let own = m
            .sigma_hz
            .get(i)
            .copied()
            .flatten()
            .filter(|s| s.is_finite())
            .unwrap_or(0.0)
            .max(SIGMA_FLOOR_HZ);
        if m.at_fold(i) {
            own.max(m.fold_guard_hz[i])
        } else {
            own
        }
    }

    /// [`Resolver::sigma`] of every beam, once per measurement (the combination loops
    /// solve up to [`MAX_COMBINATIONS`] times with the same σ).
    fn sigmas(m: &Measured<'_>) -> [f64; MAX_BEAMS] {
        std::array::from_fn(|i| Self::sigma(m, i))
    }

    fn solve(
        &self,
        m: &Measured<'_>,
        f: &[f64; MAX_BEAMS],
        sig: &[f64; MAX_BEAMS],
    ) -> Option<Solution> {
        let n = self.solver.geometry().beam_count();
        let mut valid = [false; MAX_BEAMS];
        for (v, &mv) in valid.iter_mut().zip(m.valid).take(n) {
            *v = mv;
        }
        self.solver
            .solve_masked(&f[..n], &valid[..n], Some(&sig[..n]))
            .ok()
    }

    /// A refusal of `m` for `reason` (the reported values kept).
    pub(crate) fn rejected(m: &Measured<'_>, reason: Reason) -> Resolution {
        let mut doppler_hz = [f64::NAN; MAX_BEAMS];
        for (d, &v) in doppler_hz.iter_mut().zip(m.doppler_hz) {
            *d = v;
        }
        Resolution {
            verdict: Verdict::Rejected(reason),
            doppler_hz,
            solution: None,
        }
    }

    /// Resolve `m` against `prior` (`None`: take it as measured and check the envelope).
    pub fn resolve(
        &self,
        m: &Measured<'_>,
        prior: Option<&Prior>,
        selection: Selection,
    ) -> Resolution {
        self.resolve_below(m, prior, selection, self.cfg.max_speed_mps, false)
    }

    /// The straight-ahead speed (m/s) at which the first beam's Doppler leaves the band that
    /// `m`'s sampling reports as itself ([`SamplingMode::band_hz`], the assumed sign of real
    /// unsigned sampling taken from the beam's direction); infinite without a sample rate.
    pub fn band_edge_mps(&self, m: &Measured<'_>) -> f64 {
        let g = self.solver.geometry();
        let k = g.doppler_scale();
        let mut edge = f64::INFINITY;
        if !(m.fs_hz.is_finite() && m.fs_hz > 0.0) {
            return edge;
        }
        for a in g.beams() {
            let p = k * a.x;
            if p.abs() < f64::EPSILON {
                continue;
            }
            let sign = if p > 0.0 {
                crate::dsp::Sign::Positive
            } else {
                crate::dsp::Sign::Negative
            };
            let (lo, hi) = m.sampling.band_hz(m.fs_hz, sign);
            let limit = if p > 0.0 { hi } else { -lo };
            edge = edge.min(limit / p.abs());
        }
        edge
    }

    /// [`Resolver::resolve`] with the envelope's top speed lowered to `max_speed_mps` (an
    /// acquisition that assumes the vehicle is no faster than that); `assumed_sign`: real
    /// unsigned candidates keep the reported sign ([`SamplingMode::candidates_with`]).
    pub(crate) fn resolve_below(
        &self,
        m: &Measured<'_>,
        prior: Option<&Prior>,
        selection: Selection,
        max_speed_mps: f64,
        assumed_sign: bool,
    ) -> Resolution {
        let beams = self.valid_beams(m);
        if beams.n == 0 {
            return Self::rejected(m, Reason::NoBeams);
        }
        let Some(prior) = prior else {
            return self.as_measured(m);
        };
        if !prior.is_finite() {
            return Self::rejected(m, Reason::NotLocked);
        }
        let gate = self.cfg.gate_sigma;
        let sig = Self::sigmas(m);
        let Candidates {
            cand,
            count,
            predicted,
            combos,
        } = match self.window_candidates(m, &beams, prior, &sig, assumed_sign) {
            Ok(c) => c,
            Err(reason) => return Self::rejected(m, reason),
        };
        let Some(chol) = self.innovation_cholesky(&sig, &beams, prior) else {
            return Self::rejected(m, Reason::NotLocked);
        };
        let d2_of = |f: &[f64; MAX_BEAMS]| -> f64 {
            let mut e = SVector::<f64, MAX_BEAMS>::zeros();
            for (slot, &i) in beams.idx[..beams.n].iter().enumerate() {
                e[slot] = f[i] - predicted[slot];
            }
            chol.l()
                .solve_lower_triangular(&e)
                .map_or(f64::INFINITY, |z| z.norm_squared())
        };
        let mut f = [f64::NAN; MAX_BEAMS];
        for (d, &v) in f.iter_mut().zip(m.doppler_hz) {
            *d = v;
        }
        // Pass 1: the best plausible combination.
        let mut best: Option<(f64, [f64; MAX_BEAMS], Solution)> = None;
        for c in 0..combos {
            self.fill(&mut f, c, &beams, &cand, &count);
            let Some(s) = self.solve(m, &f, &sig) else {
                continue;
            };
            if !self.is_plausible_below(&s, prior, max_speed_mps) {
                continue;
            }
            let d2 = d2_of(&f);
            if best.as_ref().is_none_or(|b| d2 < b.0) {
                best = Some((d2, f, s));
            }
        }
        let Some((d2_best, f_best, s_best)) = best else {
            return Self::rejected(m, Reason::Implausible);
        };
        // Pass 2: the best plausible combination that differs from it beyond the noise.
        let mut runner = f64::INFINITY;
        for c in 0..combos {
            self.fill(&mut f, c, &beams, &cand, &count);
            let distinct = beams.idx[..beams.n]
                .iter()
                .any(|&i| (f[i] - f_best[i]).abs() > gate * sig[i]);
            if !distinct {
                continue;
            }
            let Some(s) = self.solve(m, &f, &sig) else {
                continue;
            };
            if !self.is_plausible_below(&s, prior, max_speed_mps) {
                continue;
            }
            runner = runner.min(d2_of(&f));
        }
        let resolved = match selection {
            Selection::Unique => runner.is_infinite(),
            Selection::Track => runner - d2_best >= gate * gate,
        };
        if !resolved {
            return Self::rejected(m, Reason::Ambiguous);
        }
        let as_measured = beams.idx[..beams.n]
            .iter()
            .all(|&i| (f_best[i] - m.doppler_hz[i]).abs() < 1.0);
        Resolution {
            verdict: if as_measured {
                Verdict::InBand
            } else {
                Verdict::Unwrapped
            },
            doppler_hz: f_best,
            solution: Some(s_best),
        }
    }

    /// Each valid beam's candidates inside the prior's window projected on that beam (widened
    /// by the gate times the beam's σ `sig`), refused when a beam has none (implausible), too
    /// many, or the beams together more than [`MAX_COMBINATIONS`] (ambiguous).
    fn window_candidates(
        &self,
        m: &Measured<'_>,
        beams: &ValidBeams,
        prior: &Prior,
        sig: &[f64; MAX_BEAMS],
        assumed_sign: bool,
    ) -> Result<Candidates, Reason> {
        let geometry = self.solver.geometry();
        let k = geometry.doppler_scale();
        let w = self.window(prior);
        let gate = self.cfg.gate_sigma;
        let mut c = Candidates {
            cand: [[0.0; MAX_CANDIDATES]; MAX_BEAMS],
            count: [0usize; MAX_BEAMS],
            predicted: [0.0; MAX_BEAMS],
            combos: 1,
        };
        for (slot, &i) in beams.idx[..beams.n].iter().enumerate() {
            let a = geometry.beams()[i];
            let f_hat = k * a.dot(&prior.velocity);
            let half = k * (a.x.abs() * w[0] + a.y.abs() * w[1] + a.z.abs() * w[2]) + gate * sig[i];
            c.predicted[slot] = f_hat;
            match m.sampling.candidates_with(
                m.doppler_hz[i],
                m.fs_hz,
                f_hat - half,
                f_hat + half,
                &mut c.cand[slot],
                assumed_sign,
            ) {
                Ok(0) => return Err(Reason::Implausible),
                Ok(n) => c.count[slot] = n,
                Err(_) => return Err(Reason::Ambiguous),
            }
            c.combos = c.combos.saturating_mul(c.count[slot]);
        }
        if c.combos > MAX_COMBINATIONS {
            return Err(Reason::Ambiguous);
        }
        Ok(c)
    }

    /// Combination number `c` of the candidates into `f` (mixed-radix digits per beam).
    fn fill(
        &self,
        f: &mut [f64; MAX_BEAMS],
        mut c: usize,
        beams: &ValidBeams,
        cand: &[[f64; MAX_CANDIDATES]; MAX_BEAMS],
        count: &[usize; MAX_BEAMS],
    ) {
        for (slot, &i) in beams.idx[..beams.n].iter().enumerate() {
            f[i] = cand[slot][c % count[slot]];
            c /= count[slot];
        }
    }

    /// Cholesky factor of `k² M P Mᵀ + R` over the valid beams (identity padding).
    fn innovation_cholesky(
        &self,
        sig: &[f64; MAX_BEAMS],
        beams: &ValidBeams,
        prior: &Prior,
    ) -> Option<nalgebra::Cholesky<f64, nalgebra::Const<MAX_BEAMS>>> {
        let geometry = self.solver.geometry();
        let k = geometry.doppler_scale();
        let mut s = SMatrix::<f64, MAX_BEAMS, MAX_BEAMS>::identity();
        for (r, &i) in beams.idx[..beams.n].iter().enumerate() {
            let ai = geometry.beams()[i];
            for (c, &j) in beams.idx[..beams.n].iter().enumerate() {
                let aj = geometry.beams()[j];
                s[(r, c)] = k * k * (ai.transpose() * prior.covariance * aj)[(0, 0)];
            }
            s[(r, r)] += sig[i] * sig[i];
        }
        s.cholesky()
    }

    /// No prior: the reported values as they are, accepted when inside the envelope.
    fn as_measured(&self, m: &Measured<'_>) -> Resolution {
        let mut f = [f64::NAN; MAX_BEAMS];
        for (d, &v) in f.iter_mut().zip(m.doppler_hz) {
            *d = v;
        }
        match self.solve(m, &f, &Self::sigmas(m)) {
            Some(s) if self.in_envelope(&s) => Resolution {
                verdict: Verdict::InBand,
                doppler_hz: f,
                solution: Some(s),
            },
            _ => Self::rejected(m, Reason::OutOfEnvelope),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::Sign;
    use crate::physics::geometry::{Attitude, GeometryConfig};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    const MODES: [(SamplingMode, f64); 4] = [
        (SamplingMode::Iq, 40e6),
        (SamplingMode::Iq, 20e6),
        (SamplingMode::RealShift { shift_hz: 2.5e6 }, 10e6),
        (SamplingMode::RealUnsigned, 10e6),
    ];
    const SIGNS: [Sign; 3] = [Sign::Negative, Sign::Positive, Sign::Positive];

    fn setup() -> (Geometry, Resolver) {
        let g = GeometryConfig::default().build().unwrap();
        let r = Resolver::new(&g, &AmbiguityConfig::default()).unwrap();
        (g, r)
    }

    /// What the head reports for true velocity `v`, with Gaussian noise of `sigma_hz`.
    fn observe(
        g: &Geometry,
        sampling: SamplingMode,
        fs: f64,
        v: Vector3<f64>,
        sigma_hz: f64,
        rng: &mut ChaCha8Rng,
    ) -> [f64; 3] {
        let f = g.forward(&v, &Attitude::LEVEL);
        let mut out = [0.0; 3];
        for i in 0..3 {
            let noisy = f[i] + sigma_hz * rng.sample::<f64, _>(StandardNormal);
            out[i] = sampling.observe(noisy, fs, SIGNS[i]);
        }
        out
    }

    /// The speed straight ahead at which beams 2/3 reach the fold (fs/2, or fs/2 − shift).
    fn edge_speed(g: &Geometry, sampling: SamplingMode, fs: f64) -> f64 {
        let rate = g.forward(&Vector3::x(), &Attitude::LEVEL)[1];
        let edge = match sampling {
            SamplingMode::RealShift { shift_hz } => (fs / 2.0 - shift_hz).min(shift_hz),
            _ => fs / 2.0,
        };
        edge / rate
    }

    fn prior(v: Vector3<f64>, sigma: f64, elapsed_s: f64) -> Prior {
        Prior {
            velocity: v,
            covariance: Matrix3::identity() * sigma * sigma,
            elapsed_s,
        }
    }

    /// Distance (Hz) of the tone of true Doppler `f` from the nearest fold (0 or fs/2 in the
    /// folded spectrum) of a real sampling mode; infinite for I/Q, which has none.
    fn fold_distance(sampling: SamplingMode, fs: f64, f: f64) -> f64 {
        let tone = match sampling {
            SamplingMode::Iq => return f64::INFINITY,
            SamplingMode::RealShift { shift_hz } => shift_hz + f,
            SamplingMode::RealUnsigned => f,
        };
        let p = crate::ambiguity::fold(tone, fs);
        p.min(fs / 2.0 - p)
    }

    /// Three valid beams, each with σ from `sigma_hz`.
    fn three_valid<'a>(
        sampling: SamplingMode,
        fs_hz: f64,
        doppler_hz: &'a [f64],
        sigma_hz: &'a [Option<f64>],
    ) -> Measured<'a> {
        Measured {
            sampling,
            fs_hz,
            doppler_hz,
            valid: &[true; 3],
            sigma_hz,
            fold_guard_hz: &[],
        }
    }

    /// Property: random velocities within ±3 m/s of the band edge (straight, with slip and
    /// heave), a prediction off by up to 3σ (σ = 1 cm/s per axis), one block (1 ms) since
    /// the last accepted measurement, measurement noise σ_f = 2 kHz, every sampling mode:
    /// - every accepted resolution is the truth: velocity within 3 cm/s (σ_f = 2 kHz is
    ///   ≤ 4 mm/s per axis, so 3 cm/s is > 7σ; a wrong alias is metres per second off);
    /// - I/Q accepts every trial (its aliases are fs apart);
    /// - real modes refuse only where a beam's tone is within 80 kHz of a fold: there the
    ///   tone and its mirror are closer than the prediction can tell apart (4 σ of 13 kHz,
    ///   plus the 3σ offset of the prediction, 39 kHz).
    #[test]
    fn random_velocities_across_the_band_edge_resolve_to_the_truth() {
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        for (sampling, fs) in MODES {
            let (g, r) = setup();
            let edge = edge_speed(&g, sampling, fs);
            let sigma_hz = 2_000.0;
            let sigma_pred = 0.01;
            let (mut accepted, mut unwrapped, trials) = (0, 0, 3000);
            for _ in 0..trials {
                let v = Vector3::new(
                    edge + rng.random_range(-3.0..3.0),
                    rng.random_range(-1.5..1.5),
                    rng.random_range(-0.3..0.3),
                );
                let meas = observe(&g, sampling, fs, v, sigma_hz, &mut rng);
                let off = Vector3::from_fn(|_, _| {
                    sigma_pred * rng.sample::<f64, _>(StandardNormal).clamp(-3.0, 3.0)
                });
                let p = prior(v + off, sigma_pred, 0.001);
                let sig = [Some(sigma_hz); 3];
                let m = Measured {
                    sampling,
                    fs_hz: fs,
                    doppler_hz: &meas,
                    valid: &[true; 3],
                    sigma_hz: &sig,
                    fold_guard_hz: &[],
                };
                let res = r.resolve(&m, Some(&p), Selection::Track);
                if let Some(s) = res.solution {
                    accepted += 1;
                    unwrapped += usize::from(res.verdict == Verdict::Unwrapped);
                    let err = (s.velocity - v).amax();
                    assert!(err < 0.03, "{sampling:?} fs {fs}: v {v} got {}", s.velocity);
                } else {
                    let f = g.forward(&v, &Attitude::LEVEL);
                    let near = f.iter().map(|&fi| fold_distance(sampling, fs, fi));
                    let nearest = near.fold(f64::INFINITY, f64::min);
                    assert!(
                        nearest < 80e3,
                        "{sampling:?} fs {fs}: v {v} refused ({:?}) {nearest:.0} Hz from a fold",
                        res.verdict
                    );
                }
            }
            // Half the trials lie above the edge: they must have been unwrapped.
            assert!(
                unwrapped > trials / 3,
                "{sampling:?}: {unwrapped} unwrapped"
            );
            eprintln!("{sampling:?} fs {fs}: {accepted}/{trials} accepted");
        }
    }

    /// One beam with a wrong k (or the wrong sign at the fold) is inconsistent with the
    /// other two: with a prior whose window covers the alias, the geometry still refuses it.
    #[test]
    fn one_beam_off_by_fs_is_implausible_even_with_a_wide_prior() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (g, r) = setup();
        let v = Vector3::new(30.0, 0.0, 0.0);
        let meas = observe(&g, SamplingMode::Iq, 40e6, v, 0.0, &mut rng);
        let m_ok = three_valid(SamplingMode::Iq, 40e6, &meas, &[Some(1e3); 3]);
        // A coarse speed of 30 m/s resolves the true measurement uniquely.
        let coarse = Prior::from_coarse_speed(30.0, r.config());
        let res = r.resolve(&m_ok, Some(&coarse), Selection::Unique);
        assert_eq!(res.verdict, Verdict::InBand);
        // The same with beam 1 replaced by a tone 12 MHz off (a spurious peak): no
        // combination of k explains all three beams inside the envelope.
        let mut bad = meas;
        bad[0] = SamplingMode::Iq.observe(meas[0] + 12e6, 40e6, Sign::Positive);
        let m_bad = Measured {
            doppler_hz: &bad,
            ..m_ok
        };
        let res = r.resolve(&m_bad, Some(&coarse), Selection::Unique);
        assert_eq!(res.verdict, Verdict::Rejected(Reason::Implausible));
    }

    #[test]
    fn a_jump_no_vehicle_can_make_is_implausible() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (g, r) = setup();
        // Predicted 20 m/s, measured 21 m/s 1 ms later: 1000 m/s², far above 15 m/s².
        let meas = observe(
            &g,
            SamplingMode::Iq,
            40e6,
            Vector3::new(21.0, 0.0, 0.0),
            0.0,
            &mut rng,
        );
        let m = three_valid(SamplingMode::Iq, 40e6, &meas, &[Some(1e3); 3]);
        let p = prior(Vector3::new(20.0, 0.0, 0.0), 0.01, 0.001);
        assert_eq!(
            r.resolve(&m, Some(&p), Selection::Track).verdict,
            Verdict::Rejected(Reason::Implausible)
        );
        // The same 1 m/s after 100 ms is 10 m/s²: plausible.
        let p = prior(Vector3::new(20.0, 0.0, 0.0), 0.01, 0.1);
        assert_eq!(
            r.resolve(&m, Some(&p), Selection::Track).verdict,
            Verdict::InBand
        );
    }

    /// I/Q at 40 MS/s, straight at 45 m/s: reported as −31.4 m/s. Without a prior that is a
    /// reverse speed beyond the envelope (refused); with a coarse speed it unwraps to 45.
    #[test]
    fn a_start_above_the_band_is_refused_without_and_resolved_with_a_coarse_speed() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (g, r) = setup();
        let v = Vector3::new(45.0, 0.0, 0.0);
        let meas = observe(&g, SamplingMode::Iq, 40e6, v, 1e3, &mut rng);
        let m = three_valid(SamplingMode::Iq, 40e6, &meas, &[Some(1e3); 3]);
        assert_eq!(
            r.resolve(&m, None, Selection::Track).verdict,
            Verdict::Rejected(Reason::OutOfEnvelope)
        );
        let coarse = Prior::from_coarse_speed(44.0, r.config());
        let res = r.resolve(&m, Some(&coarse), Selection::Unique);
        assert_eq!(res.verdict, Verdict::Unwrapped);
        // σ_f = 1 kHz: σ_vx ≈ 1.4 mm/s; 1 cm/s is 7σ.
        assert!((res.solution.unwrap().velocity - v).amax() < 0.01);
        // The whole envelope (up to 100 m/s) holds 45 and 45 + 76.4 > 100 only once: unique.
        let env = Prior::envelope(r.config());
        let res = r.resolve(&m, Some(&env), Selection::Unique);
        assert_eq!(res.verdict, Verdict::Unwrapped);
    }

    /// Real unsigned at 10 MS/s: 14.5 m/s reads as 4.6 m/s (7.59 MHz folds to 2.41 MHz), a
    /// plausible in-band speed the start-up assumption cannot see through, and the envelope
    /// holds both. A coarse speed of 14 m/s resolves it: every other combination either
    /// moves vx out of the coarse window or, mirroring one beam alone, puts |vz| at 2.45 m/s,
    /// beyond 1 m/s + 14.5 m/s · tan 5°. At 12 m/s the mirror of beam 3 alone only means
    /// vz = −1.2 m/s, vy = 2.4 m/s, both plausible: a coarse speed cannot decide there.
    #[test]
    fn real_unsigned_fold_needs_a_coarse_speed_and_the_geometry() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let (g, r) = setup();
        let measure = |vx: f64, rng: &mut ChaCha8Rng| {
            observe(
                &g,
                SamplingMode::RealUnsigned,
                10e6,
                Vector3::new(vx, 0.0, 0.0),
                0.0,
                rng,
            )
        };
        let meas = measure(14.5, &mut rng);
        let m = three_valid(SamplingMode::RealUnsigned, 10e6, &meas, &[Some(1e3); 3]);
        let as_measured = r.resolve(&m, None, Selection::Track);
        assert_eq!(as_measured.verdict, Verdict::InBand, "looks in band");
        let env = Prior::envelope(r.config());
        assert_eq!(
            r.resolve(&m, Some(&env), Selection::Unique).verdict,
            Verdict::Rejected(Reason::Ambiguous)
        );
        let coarse = Prior::from_coarse_speed(14.0, r.config());
        let res = r.resolve(&m, Some(&coarse), Selection::Unique);
        assert_eq!(res.verdict, Verdict::Unwrapped);
        // Noise-free input: 1e-6 m/s is round-off.
        assert!((res.solution.unwrap().velocity.x - 14.5).abs() < 1e-6);
        let meas = measure(12.0, &mut rng);
        let m = Measured {
            doppler_hz: &meas,
            ..m
        };
        let coarse = Prior::from_coarse_speed(11.8, r.config());
        assert_eq!(
            r.resolve(&m, Some(&coarse), Selection::Unique).verdict,
            Verdict::Rejected(Reason::Ambiguous)
        );
    }

    /// Sign ambiguity at 0 in real unsigned sampling: reversing slowly, every beam's sign
    /// is the opposite of the assumed one (the as-measured velocity is +0.8 m/s); a car
    /// sliding sideways has beams 1 and 3 pass through zero. The prediction says on which
    /// side of zero each beam is.
    #[test]
    fn real_unsigned_sign_at_zero_follows_the_prediction() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (g, r) = setup();
        for v in [Vector3::new(-0.8, 0.0, 0.0), Vector3::new(1.0, 1.1, 0.0)] {
            let meas = observe(&g, SamplingMode::RealUnsigned, 10e6, v, 500.0, &mut rng);
            let m = three_valid(SamplingMode::RealUnsigned, 10e6, &meas, &[Some(500.0); 3]);
            let as_measured = r.resolve(&m, None, Selection::Track).solution.unwrap();
            assert!(
                (as_measured.velocity - v).amax() > 0.1,
                "{v}: signs flipped"
            );
            let p = prior(v + Vector3::new(0.01, -0.01, 0.0), 0.01, 0.001);
            let res = r.resolve(&m, Some(&p), Selection::Track);
            assert_eq!(res.verdict, Verdict::Unwrapped, "{v}");
            // 1 cm/s: 500 Hz of noise is ≈ 1 mm/s of velocity.
            assert!((res.solution.unwrap().velocity - v).amax() < 0.01, "{v}");
        }
    }

    #[test]
    fn no_valid_beam_and_a_nan_prior_are_refused() {
        let (_, r) = setup();
        let m = Measured {
            sampling: SamplingMode::Iq,
            fs_hz: 40e6,
            doppler_hz: &[1e6, 2e6, 3e6],
            valid: &[false; 3],
            sigma_hz: &[None; 3],
            fold_guard_hz: &[],
        };
        assert_eq!(
            r.resolve(&m, None, Selection::Track).verdict,
            Verdict::Rejected(Reason::NoBeams)
        );
        let m = Measured {
            valid: &[true; 3],
            ..m
        };
        let p = prior(Vector3::new(f64::NAN, 0.0, 0.0), 0.01, 0.0);
        assert_eq!(
            r.resolve(&m, Some(&p), Selection::Track).verdict,
            Verdict::Rejected(Reason::NotLocked)
        );
    }
}
