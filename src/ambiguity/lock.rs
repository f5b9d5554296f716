//! The lock: whether the gateway knows which alias each beam is on, and how it came to know.
//!
//! ```text
//!            coarse speed resolves uniquely ─┐
//!  start ─▶ Unlocked ── in band at start-up ─┼─▶ Locked ── tracked: each measurement resolved
//!              ▲        (acquire = "in-band",│      │      against the prediction
//!              │         envelope holds)     │      │
//!              │        unique in envelope ──┘      │ ambiguous / implausible for
//!              └────────────────────────────────────┘ lose_lock_after_ms, or the coarse
//!                                                     speed disagrees
//! ```
//!
//! While unlocked every measurement is refused (the velocity is never sent as valid). After
//! a lost lock the start-up assumption no longer applies (the speed was last seen near or
//! beyond the band): only a coarse speed or a resolution unique inside the whole physical
//! envelope locks again.
//!
//! While locked, each measurement is resolved ([`Selection::Track`]) against the filter's
//! prediction when the caller has one, otherwise against the lock's own α-β predictor; the
//! innovation scatter of the accepted measurements adds to the prediction's covariance (the
//! DSP's σ is the tone's bound, which speckle exceeds many times).

use super::config::Acquire;
use super::predict::Predictor;
use super::resolve::{Measured, Prior, Reason, Resolution, Resolver, Selection, Verdict};
use crate::physics::solve::MAX_BEAMS;
use nalgebra::{Matrix3, Vector3};

/// Whether the aliases are known.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LockState {
    /// Not known: velocities are invalid.
    #[default]
    Unlocked,
    /// Known and tracked.
    Locked,
}

/// How a lock was acquired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Basis {
    /// At start-up, the as-measured velocity with no other alias below
    /// `start_above_band_factor` × the band edge (in the real modes: a reading below
    /// `(2 − factor)` × the edge).
    InBandAtStartup,
    /// A coarse speed resolved every beam uniquely.
    CoarseSpeed,
    /// The only resolution inside the whole physical envelope.
    Envelope,
}

impl Basis {
    /// Its code in `TLDV_Quality.LockBasis` (0 is "no lock").
    pub fn code(self) -> u8 {
        match self {
            Basis::InBandAtStartup => 1,
            Basis::CoarseSpeed => 2,
            Basis::Envelope => 3,
        }
    }
}

/// What the lock refused, since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Measurements refused as a jump no vehicle can make (or outside the envelope while
    /// locked).
    pub implausible: u32,
    /// Measurements refused as ambiguous while locked.
    pub ambiguous: u32,
    /// Locks lost.
    pub lost: u32,
    /// Locks dropped because a coarse speed disagreed with the tracked speed.
    pub coarse_disagreements: u32,
}

/// The result of one measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The resolution (accepted or refused, with the reason).
    pub resolution: Resolution,
    /// The lock state after this measurement.
    pub state: LockState,
    /// Set when this measurement acquired the lock.
    pub acquired: Option<Basis>,
    /// Beams left out of the resolution because their tone lay at a fold while other beams
    /// did not ([`Measured::at_fold`]): the solve must leave them out too.
    pub dropped: [bool; MAX_BEAMS],
}

/// The lock state machine over a stream of measurements.
#[derive(Debug, Clone)]
pub struct Lock {
    resolver: Resolver,
    state: LockState,
    lost: bool,
    last_accepted_ns: Option<u64>,
    predictor: Option<Predictor>,
    /// Head time and speed of the last accepted measurement, kept across a lost lock: a new
    /// lock is unique only among speeds the vehicle can have reached since.
    last_speed: Option<(u64, f64)>,
    /// A fold crossing under way: `Some(broken)` while some beam's tone lies at a fold (and
    /// until the side is decided after it), `broken` once a measurement contradicted the
    /// bridged prediction (the approach's acceleration did not continue: the side is unknown).
    fold: Option<bool>,
    /// What was refused so far.
    pub counters: Counters,
}

impl Lock {
    /// A lock, unlocked, for `resolver`'s geometry, sampling and limits.
    pub fn new(resolver: Resolver) -> Self {
        Lock {
            resolver,
            state: LockState::Unlocked,
            lost: false,
            last_accepted_ns: None,
            predictor: None,
            last_speed: None,
            fold: None,
            counters: Counters::default(),
        }
    }

    /// The resolver in use.
    pub fn resolver(&self) -> &Resolver {
        &self.resolver
    }

    /// Current state.
    pub fn state(&self) -> LockState {
        self.state
    }

    /// Whether a lock has been lost since start (the start-up assumption is then spent).
    #[cfg(test)]
    pub(crate) fn has_lost_lock(&self) -> bool {
        self.lost
    }

    /// Seconds of head time from the last accepted measurement to `t_ns`.
    fn elapsed_s(&self, t_ns: u64) -> f64 {
        self.last_accepted_ns
            .map_or(0.0, |t0| t_ns.saturating_sub(t0) as f64 * 1e-9)
    }

    /// One measurement at head time `t_ns`. `prediction`: the filter's predicted velocity and
    /// covariance at `t_ns`, when it has one; `coarse_mps`: a fresh coarse speed (e.g. wheel
    /// speed), when there is one.
    pub fn step(
        &mut self,
        t_ns: u64,
        m: &Measured<'_>,
        prediction: Option<(Vector3<f64>, Matrix3<f64>)>,
        coarse_mps: Option<f64>,
    ) -> Step {
        let coarse_mps = coarse_mps.filter(|s| s.is_finite() && *s >= 0.0);
        if self.state == LockState::Locked {
            let step = self.track(t_ns, m, prediction);
            let Some(speed) = coarse_mps else {
                return step;
            };
            // A coarse speed must agree with what is tracked; if not, the lock was wrong
            // (e.g. acquired in band at start-up above the band) and is acquired again.
            let agrees = step
                .resolution
                .solution
                .and_then(|s| s.speed())
                .is_none_or(|v| {
                    (v - speed).abs() <= self.resolver.config().coarse_tolerance(speed)
                });
            if agrees {
                return step;
            }
            self.counters.coarse_disagreements += 1;
            self.unlock();
        }
        self.acquire(t_ns, m, coarse_mps)
    }

    fn unlock(&mut self) {
        self.fold = None;
        self.state = LockState::Unlocked;
        self.lost = true;
        self.predictor = None;
        self.last_accepted_ns = None;
        self.counters.lost += 1;
    }

    /// Take `r` as the truth at `t_ns`; `steer`: also correct the prediction with it (not
    /// at a fold, where the estimate is biased toward the fold).
    fn accept(&mut self, t_ns: u64, r: &Resolution, steer: bool) {
        if let Some(s) = &r.solution {
            match &mut self.predictor {
                Some(p) if steer => p.update(t_ns, s),
                Some(_) => {}
                None => self.predictor = Some(Predictor::start(t_ns, s)),
            }
            if let Some(v) = s.speed() {
                self.last_speed = Some((t_ns, v));
            }
        }
        self.last_accepted_ns = Some(t_ns);
        self.state = LockState::Locked;
    }

    fn track(
        &mut self,
        t_ns: u64,
        m: &Measured<'_>,
        prediction: Option<(Vector3<f64>, Matrix3<f64>)>,
    ) -> Step {
        let elapsed_s = self.elapsed_s(t_ns);
        let Some(own) = self.predictor else {
            // Locked without any velocity (cannot happen through `accept`): start over.
            self.unlock();
            return Step {
                resolution: self.resolver.resolve(m, None, Selection::Unique),
                state: self.state,
                acquired: None,
                dropped: [false; MAX_BEAMS],
            };
        };
        let prior = track_prior(&own, t_ns, prediction, elapsed_s);
        let selection = Selection::Track;
        // Beams at a fold: when others are not, they are left out (the others decide, and
        // steer the prediction); when every beam is, the measurement is resolved with σ
        // widened over the fold and does not steer the prediction, which bridges the fold.
        let n = m.valid.len().min(m.doppler_hz.len()).min(MAX_BEAMS);
        let mut dropped = [false; MAX_BEAMS];
        for (i, d) in dropped.iter_mut().enumerate().take(n) {
            *d = m.valid[i] && m.at_fold(i);
        }
        let near = dropped.iter().any(|&d| d);
        if near && self.fold.is_none() {
            self.fold = Some(false);
        }
        let kept = (0..n).filter(|&i| m.valid[i] && !dropped[i]).count();
        // One beam alone has no consistency to check an alias against: it bridges too.
        let mut at_fold = kept < 2 && near;
        let bridge_ms = t_ns.saturating_sub(own.updated_ns()) as f64 * 1e-6;
        let too_long = bridge_ms > self.resolver.config().max_fold_bridge_ms as f64;
        let mut resolution = if too_long || self.fold == Some(true) {
            // The prediction has not been corrected for too long (a fold hovered over), or
            // a measurement at the fold contradicted it: its extrapolation no longer decides
            // a side.
            Resolver::rejected(m, Reason::Ambiguous)
        } else {
            let mut r = None;
            if near && !at_fold {
                let clear: [bool; MAX_BEAMS] =
                    std::array::from_fn(|i| i < n && m.valid[i] && !dropped[i]);
                let kept_only = Measured {
                    valid: &clear[..n],
                    ..*m
                };
                let k = self.resolver.resolve(&kept_only, Some(&prior), selection);
                // The beams clear of their folds must give vx themselves (beams 1 and 3,
                // both seeing vx − vy, do not); otherwise every beam bridges.
                let vx_exact = k
                    .solution
                    .is_some_and(|s| s.status[0] == crate::physics::solve::ComponentStatus::Exact);
                if vx_exact || !k.verdict.is_accepted() {
                    r = Some(k);
                } else {
                    at_fold = true;
                }
            }
            r.unwrap_or_else(|| self.resolver.resolve(m, Some(&prior), selection))
        };
        if at_fold {
            dropped = [false; MAX_BEAMS];
        }
        self.check_fold_exit(&mut resolution, m, &prior, near);
        self.settle(t_ns, &mut resolution, !near && !at_fold, elapsed_s);
        Step {
            resolution,
            state: self.state,
            acquired: None,
            dropped,
        }
    }

    /// While a fold is being bridged: a measurement at the fold the bridged prediction
    /// cannot explain breaks the bridge; past the fold, the side decided must lie on the
    /// prediction, or the bridge breaks and `resolution` is refused as ambiguous.
    fn check_fold_exit(
        &mut self,
        resolution: &mut Resolution,
        m: &Measured<'_>,
        prior: &Prior,
        near: bool,
    ) {
        let gate_sigma = self.resolver.config().gate_sigma;
        if let Some(broken) = &mut self.fold {
            if matches!(
                resolution.verdict,
                Verdict::Rejected(Reason::Implausible | Reason::OutOfEnvelope)
            ) {
                // The bridged prediction failed to explain a measurement at the fold.
                *broken = true;
            } else if !near && !*broken && resolution.verdict.is_accepted() {
                // Past the fold with the side decided against the bridged prediction. The
                // side it picked must also lie *on* that prediction (within 3/4 of the gate):
                // a vehicle that turned inside the fold leaves it on the entry side, where
                // the mirror of the reading sits far ahead of or behind the extrapolation.
                // A broken bridge ends only with the lock (every measurement is refused).
                if resolution
                    .solution
                    .is_some_and(|s| on_prediction(&s, prior, 0.75 * gate_sigma))
                {
                    self.fold = None;
                } else {
                    *broken = true;
                    *resolution = Resolver::rejected(m, Reason::Ambiguous);
                }
            }
        }
    }

    /// Accepts `resolution` (steering the prediction with it if `steer`), or counts its
    /// refusal and unlocks after `lose_lock_after_ms` of refusals (`elapsed_s` since the last
    /// accepted measurement).
    fn settle(&mut self, t_ns: u64, resolution: &mut Resolution, steer: bool, elapsed_s: f64) {
        // A velocity whose only unavailable component is vz is still judged component-wise
        // by the resolver; the degraded components beyond that are the solver's business.
        match resolution.verdict {
            Verdict::InBand | Verdict::Unwrapped => {
                // At a fold (also with the beams there left out, as the others lie near
                // their folds too) the estimate does not steer the prediction.
                self.accept(t_ns, resolution, steer)
            }
            Verdict::Rejected(reason) => {
                match reason {
                    Reason::Implausible | Reason::OutOfEnvelope => self.counters.implausible += 1,
                    Reason::Ambiguous => self.counters.ambiguous += 1,
                    Reason::NoBeams | Reason::NotLocked => {}
                }
                let counts = !matches!(reason, Reason::NoBeams);
                let limit = self.resolver.config().lose_lock_after_ms as f64 * 1e-3;
                if counts && elapsed_s > limit {
                    self.unlock();
                    resolution.verdict = Verdict::Rejected(Reason::NotLocked);
                }
            }
        }
    }

    /// The top speed an acquisition without a coarse speed may assume at `t_ns`: at
    /// start-up `start_above_band_factor` × the band edge; after a lost lock the last speed
    /// seen plus what the acceleration limit allows since; never above `max_speed_mps`.
    fn acquisition_cap_mps(&self, t_ns: u64, m: &Measured<'_>) -> (f64, Basis) {
        let cfg = self.resolver.config();
        if cfg.acquire == Acquire::InBand && !self.lost {
            let edge = self.resolver.band_edge_mps(m);
            return (cfg.start_above_band_factor * edge, Basis::InBandAtStartup);
        }
        let reach = self.last_speed.map_or(f64::INFINITY, |(t0, v)| {
            let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
            v + cfg
                .max_longitudinal_accel_mps2
                .max(cfg.max_lateral_accel_mps2)
                * dt
        });
        (reach, Basis::Envelope)
    }

    /// The start-up resolution of `m`: the reading as measured, in the envelope, and the only
    /// reading of the *whole head* below `cap` — every alias that keeps the measured |vy| and
    /// |vz| (a speed alias: all beams folded or wrapped together, which at most flips vy's
    /// and vz's signs). Aliases of single beams, which would add metres per second of lateral
    /// or vertical speed, are the in-band assumption's to take, as each beam is assumed in
    /// band at start-up; what the start-up assumption guards against is a vehicle faster than
    /// the band.
    fn startup_resolution(&self, m: &Measured<'_>, cap: f64) -> Resolution {
        let cfg = self.resolver.config();
        let as_measured = self.resolver.resolve(m, None, Selection::Unique);
        let Some(s0) = as_measured.solution else {
            return as_measured;
        };
        // Half-widths: the measured |vy| and |vz| plus the measurement noise and a margin.
        const MARGIN_MPS: f64 = 0.3;
        let half = |j: usize| {
            s0.component(j).map_or(MARGIN_MPS, |v| v.abs())
                + cfg.gate_sigma * s0.sigma(j).unwrap_or(0.0)
                + MARGIN_MPS
        };
        // The envelope's box in vx, narrowed to the measured |vy| and |vz|.
        let mut prior = Prior::envelope_below(cfg, cap);
        for j in [1, 2] {
            prior.covariance[(j, j)] = (half(j) / cfg.gate_sigma).powi(2);
        }
        self.resolver
            .resolve_below(m, Some(&prior), Selection::Unique, cap, true)
    }

    fn acquire(&mut self, t_ns: u64, m: &Measured<'_>, coarse_mps: Option<f64>) -> Step {
        let cfg = self.resolver.config();
        let (resolution, basis) = if m.any_at_fold() {
            // A tone at a fold overlaps its mirror: its side is unknown, nothing to lock on.
            (Resolver::rejected(m, Reason::NotLocked), Basis::Envelope)
        } else if let Some(speed) = coarse_mps {
            let prior = Prior::from_coarse_speed(speed, cfg);
            (
                self.resolver.resolve(m, Some(&prior), Selection::Unique),
                Basis::CoarseSpeed,
            )
        } else {
            // Unique among every alias the envelope allows up to the speed the vehicle can
            // have: a reading alone is never taken as in band when an alias of it is a speed
            // the vehicle might be driving (in the real modes, any in-band reading has one
            // just above the band).
            let (cap, basis) = self.acquisition_cap_mps(t_ns, m);
            let within = |cap: f64| {
                let prior = Prior::envelope_below(cfg, cap);
                self.resolver
                    .resolve_below(m, Some(&prior), Selection::Unique, cap, true)
            };
            let mut r = if basis == Basis::Envelope {
                within(cfg.max_speed_mps)
            } else {
                self.startup_resolution(m, cap)
            };
            // After a lost lock: unique in the whole envelope, or else among the speeds
            // reachable since the last one seen (the real modes' mirrors are too many in the
            // whole envelope).
            if basis == Basis::Envelope && !r.verdict.is_accepted() && cap < cfg.max_speed_mps {
                r = within(cap);
            }
            // At start-up only the reading as measured locks: a start above the band stays
            // unlocked even where the cap would leave a single alias of it.
            let startup_alias = basis == Basis::InBandAtStartup && r.verdict == Verdict::Unwrapped;
            if r.verdict == Verdict::Rejected(Reason::Ambiguous) || startup_alias {
                r.verdict = Verdict::Rejected(Reason::NotLocked);
                r.solution = None;
            }
            (r, basis)
        };
        // A lock needs vx determined by the beams themselves (the fore/aft pair at least);
        // components it lacks start the predictor as unknown.
        let complete = resolution
            .solution
            .is_some_and(|s| s.status[0] == crate::physics::solve::ComponentStatus::Exact);
        let mut resolution = resolution;
        // And the next measurements must track from it: near standstill in real unsigned
        // sampling each beam's sign is open to tracking, and a lock whose first prediction
        // (coarse on purpose) cannot tell the signs apart would be refused at once and lost.
        let trackable = resolution.solution.is_some_and(|s| {
            let p = Predictor::start(t_ns, &s);
            let prior = Prior {
                velocity: p.velocity_at(t_ns),
                covariance: p.scatter(),
                elapsed_s: 0.0,
            };
            self.resolver
                .resolve(m, Some(&prior), Selection::Track)
                .verdict
                != Verdict::Rejected(Reason::Ambiguous)
        });
        if resolution.verdict.is_accepted() && !(complete && trackable) {
            resolution.verdict = Verdict::Rejected(Reason::NotLocked);
            resolution.solution = None;
        }
        let acquired = resolution.verdict.is_accepted().then_some(basis);
        if acquired.is_some() {
            self.accept(t_ns, &resolution, true);
        }
        Step {
            resolution,
            state: self.state,
            acquired,
            dropped: [false; MAX_BEAMS],
        }
    }
}

/// Whether every exactly measured component of `s` lies within `gate` standard deviations
/// (the prior's and the solution's own, combined) of `prior`.
fn on_prediction(s: &crate::physics::solve::Solution, prior: &Prior, gate: f64) -> bool {
    (0..3).all(|j| {
        if s.status[j] != crate::physics::solve::ComponentStatus::Exact {
            return true;
        }
        let own = s.sigma(j).unwrap_or(0.0);
        let var = prior.covariance[(j, j)].max(0.0) + own * own;
        (s.velocity[j] - prior.velocity[j]).abs() <= gate * var.sqrt()
    })
}

/// The prior of a tracked measurement at `t_ns`: the predictor's velocity (or the vehicle's
/// `prediction`, with its covariance) with the predictor's scatter and the rate's uncertainty
/// over the time since the prediction was last corrected (one block normally, the whole
/// bridge across a fold).
fn track_prior(
    own: &Predictor,
    t_ns: u64,
    prediction: Option<(Vector3<f64>, Matrix3<f64>)>,
    elapsed_s: f64,
) -> Prior {
    let spread = own.extrapolation_covariance(t_ns);
    let (velocity, covariance) = match prediction {
        Some((v, p)) => (v, p + own.scatter() + spread),
        None => (own.velocity_at(t_ns), own.scatter() + spread),
    };
    Prior {
        velocity,
        covariance,
        elapsed_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ambiguity::AmbiguityConfig;
    use crate::dsp::Sign;
    use crate::head::sampling::SamplingMode;
    use crate::physics::geometry::{Attitude, Geometry, GeometryConfig};

    /// A measurement of three valid beams, each with σ = 1 kHz.
    fn three_valid(sampling: SamplingMode, fs_hz: f64, doppler_hz: &[f64]) -> Measured<'_> {
        Measured {
            sampling,
            fs_hz,
            doppler_hz,
            valid: &[true; 3],
            sigma_hz: &[Some(1e3); 3],
            fold_guard_hz: &[],
        }
    }

    const SIGNS: [Sign; 3] = [Sign::Negative, Sign::Positive, Sign::Positive];

    fn lock(cfg: AmbiguityConfig) -> (Geometry, Lock) {
        let g = GeometryConfig::default().build().unwrap();
        let r = Resolver::new(&g, &cfg).unwrap();
        (g, Lock::new(r))
    }

    fn seen(g: &Geometry, a: SamplingMode, fs: f64, vx: f64) -> [f64; 3] {
        let f = g.forward(&Vector3::new(vx, 0.0, 0.0), &Attitude::LEVEL);
        [0, 1, 2].map(|i| a.observe(f[i], fs, SIGNS[i]))
    }

    /// Drive `lock` along `speed(t)` (1 kHz blocks, no filter: the fallback prior) and return
    /// (accepted, accepted-and-wrong by > 1 cm/s) counts.
    fn drive(
        g: &Geometry,
        l: &mut Lock,
        a: SamplingMode,
        fs: f64,
        blocks: u64,
        speed: impl Fn(f64) -> f64,
        coarse: impl Fn(f64) -> Option<f64>,
    ) -> (usize, usize) {
        let (mut ok, mut wrong) = (0, 0);
        for b in 0..blocks {
            let t = b as f64 * 1e-3;
            let f = seen(g, a, fs, speed(t));
            let m = three_valid(a, fs, &f);
            let s = l.step(b * 1_000_000, &m, None, coarse(t));
            if let Some(sol) = s.resolution.solution {
                ok += 1;
                // 1 cm/s: noise-free input, round-off only; anything else is a wrong alias.
                if (sol.velocity.x - speed(t)).abs() > 0.01 {
                    wrong += 1;
                }
            }
        }
        (ok, wrong)
    }

    #[test]
    fn in_band_start_tracks_up_through_the_edge_and_back_down() {
        let (g, mut l) = lock(AmbiguityConfig::default());
        // 30 → 48 → 30 m/s at 6 m/s² (the edge is 38.2 m/s), 6 s at 1 kHz.
        let v = |t: f64| {
            if t < 3.0 {
                30.0 + 6.0 * t
            } else {
                48.0 - 6.0 * (t - 3.0)
            }
        };
        let (ok, wrong) = drive(&g, &mut l, SamplingMode::Iq, 40e6, 6000, v, |_| None);
        assert_eq!(wrong, 0);
        assert_eq!(ok, 6000, "every block resolved");
        assert_eq!(l.counters, Counters::default());
    }

    #[test]
    fn a_start_above_the_band_waits_for_a_coarse_speed() {
        let (g, mut l) = lock(AmbiguityConfig::default());
        // 45 m/s from the start: nothing accepted in the first second.
        let (ok, _) = drive(&g, &mut l, SamplingMode::Iq, 40e6, 1000, |_| 45.0, |_| None);
        assert_eq!(ok, 0);
        assert_eq!(l.state(), LockState::Unlocked);
        // A coarse speed from t = 0.5 s on: locked from then, and right.
        let (g, mut l) = lock(AmbiguityConfig::default());
        let coarse = |t: f64| (t >= 0.5).then_some(44.2);
        let (ok, wrong) = drive(&g, &mut l, SamplingMode::Iq, 40e6, 1000, |_| 45.0, coarse);
        assert_eq!((ok, wrong), (500, 0));
    }

    /// Real unsigned at 10 MS/s started at 14.5 m/s reads 4.6 m/s, whose mirror (14.5 m/s,
    /// 1.52× the band edge) is beyond the start-up assumption (1.25×): taken as in band at
    /// start-up (nothing in the signal tells), but a coarse speed that arrives later
    /// disagrees, drops the wrong lock and locks on the truth.
    #[test]
    fn a_coarse_speed_corrects_a_wrong_start_up_assumption() {
        let a = SamplingMode::RealUnsigned;
        let (g, mut l) = lock(AmbiguityConfig::default());
        let coarse = |t: f64| (t >= 0.1).then_some(14.3);
        let mut wrong_after = 0;
        for b in 0..300u64 {
            let t = b as f64 * 1e-3;
            let f = seen(&g, a, 10e6, 14.5);
            let m = three_valid(a, 10e6, &f);
            let s = l.step(b * 1_000_000, &m, None, coarse(t));
            if let (true, Some(sol)) = (t >= 0.1, s.resolution.solution) {
                // 1 cm/s: noise-free input.
                wrong_after += usize::from((sol.velocity.x - 14.5).abs() > 0.01);
            }
        }
        assert_eq!(wrong_after, 0);
        assert_eq!(l.counters.coarse_disagreements, 1);
        assert_eq!(l.state(), LockState::Locked);
    }

    /// Real unsigned at 10 MS/s started at 11 m/s (1.15× the band edge) reads 8.1 m/s, whose
    /// mirror 11 m/s is within the start-up assumption: refused (it once locked on 8.1 m/s,
    /// valid and wrong). Even a coarse speed does not resolve it this close to the fold: one
    /// beam's mirror alone is a plausible vy/vz within the envelope.
    #[test]
    fn a_start_just_above_a_real_band_is_refused() {
        let a = SamplingMode::RealUnsigned;
        let (g, mut l) = lock(AmbiguityConfig::default());
        let (ok, _) = drive(&g, &mut l, a, 10e6, 1000, |_| 11.0, |_| None);
        assert_eq!(ok, 0);
        assert_eq!(l.state(), LockState::Unlocked);
        // Near standstill the same head locks (the mirror of 0.5 m/s is 18.6 m/s, beyond
        // 1.25× the band edge) and tracks from there.
        let (g, mut l) = lock(AmbiguityConfig::default());
        let (ok, wrong) = drive(&g, &mut l, a, 10e6, 1000, |t| 0.5 + 5.0 * t, |_| None);
        assert_eq!((ok, wrong), (1000, 0));
    }

    /// Beams 1 and 3 alone do not determine vx: no lock from them, even in band; the
    /// fore/aft pair 1 and 2 does, and the next complete measurement tracks.
    #[test]
    fn a_lock_needs_vx_from_the_beams() {
        let a = SamplingMode::Iq;
        let (g, mut l) = lock(AmbiguityConfig::default());
        let f = seen(&g, a, 40e6, 10.0);
        let m = Measured {
            sampling: a,
            fs_hz: 40e6,
            doppler_hz: &f,
            valid: &[true, false, true],
            sigma_hz: &[Some(1e3); 3],
            fold_guard_hz: &[],
        };
        let s = l.step(0, &m, None, None);
        assert_eq!(s.resolution.verdict, Verdict::Rejected(Reason::NotLocked));
        assert_eq!(s.state, LockState::Unlocked);
        let m = Measured {
            valid: &[true, true, false],
            ..m
        };
        assert_eq!(
            l.step(1_000_000, &m, None, None).acquired,
            Some(Basis::InBandAtStartup)
        );
        let m = Measured {
            valid: &[true; 3],
            ..m
        };
        let s = l.step(2_000_000, &m, None, None);
        assert_eq!(s.resolution.verdict, Verdict::InBand);
    }

    #[test]
    fn acquire_coarse_speed_refuses_the_in_band_assumption() {
        let cfg = AmbiguityConfig {
            acquire: Acquire::CoarseSpeed,
            ..AmbiguityConfig::default()
        };
        // Real unsigned at 7 m/s: 7 and 12.1 m/s both inside the envelope → never locked.
        let (g, mut l) = lock(cfg.clone());
        let (ok, _) = drive(
            &g,
            &mut l,
            SamplingMode::RealUnsigned,
            10e6,
            200,
            |_| 7.0,
            |_| None,
        );
        assert_eq!(ok, 0);
        // I/Q at 40 MS/s at 30 m/s: the alias 106 m/s is beyond max_speed 100: unique.
        let (g, mut l) = lock(cfg);
        let (ok, wrong) = drive(&g, &mut l, SamplingMode::Iq, 40e6, 200, |_| 30.0, |_| None);
        assert_eq!((ok, wrong), (200, 0));
    }

    /// A gap with no measurement above the band, then a jump: the lock refuses what no
    /// vehicle can do, counts it, and after lose_lock_after_ms of refusals is lost; the
    /// start-up assumption is then spent, so an in-band reading no longer locks by itself.
    #[test]
    fn persistent_implausible_jumps_lose_the_lock() {
        let a = SamplingMode::Iq;
        let (g, mut l) = lock(AmbiguityConfig::default());
        let (ok, _) = drive(&g, &mut l, a, 40e6, 10, |_| 20.0, |_| None);
        assert_eq!(ok, 10);
        // From block 10 on the head reports 30 m/s: 10 m/s in 1 ms.
        let mut last = None;
        for b in 10..400u64 {
            let f = seen(&g, a, 40e6, 30.0);
            let m = three_valid(a, 40e6, &f);
            last = Some(l.step(b * 1_000_000, &m, None, None));
            if b < 200 {
                assert!(last.unwrap().resolution.solution.is_none(), "block {b}");
            }
        }
        assert!(l.has_lost_lock());
        assert_eq!(l.counters.lost, 1);
        // 30 m/s (alias 106.4 m/s > max_speed) is unique in the envelope: locked again.
        assert_eq!(last.unwrap().state, LockState::Locked);
        assert!(l.counters.implausible >= 190, "{:?}", l.counters);
    }
}
