//! The gateway's measurement state: newest Doppler measurement → named bus signals.
//!
//! Owns everything between "a measurement is ready" and "these are the values on the bus":
//! the velocity solve (with degraded beams), the sensor state machine, staleness (no input
//! for `input_timeout` → velocities not-available and state `no_signal`, resuming by itself
//! when data returns), sequence-gap counting, distance integrated over the *head*
//! timestamps (trapezoid rule on vx, never the wall clock), and the low-speed gate of the
//! slip and pitch angles, with hysteresis.
//!
//! The velocities sent come from the cycle filter ([`crate::filter::VelocityFilter`]): every
//! measurement is offered to it (components determined by the valid beams; a component that
//! needs the no-heave assumption only when the filter would otherwise go stale on it), and
//! each frame carries its prediction to the send instant, mapped to head time by the least
//! transit delay of the last second ([`super::head_clock`]). `filter.mode = "newest"` sends the
//! newest measurement's solution as it is.
//!
//! Pure: time comes in as `std::time::Instant` arguments, so tests drive it with any clock.

use super::head_clock::{HeadClock, HeadTimeline};
use crate::ambiguity::{
    AmbiguityConfig, Basis, Lock, LockState, Measured, Reason, Resolver, Step, Verdict,
};
use crate::filter::{
    AxisMeasurement, FilterConfig, FilterError, FilterMode, Outcome, VelocityFilter,
};
use crate::head::sampling::SamplingMode;
use crate::physics::solve::{ComponentStatus, Solution, SolveError, Solver, MAX_BEAMS};
use crate::signals::{AmbiguitySignals, DopplerSignal, GatewaySignals, InfoSignals, SensorState};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// One measurement of all beams, from a Doppler record or from the DSP of a sample record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Head timestamp (ns since the head's epoch).
    pub head_time_ns: u64,
    /// Head sequence number.
    pub sequence: u64,
    /// Number of beams filled in below.
    pub beams: usize,
    /// Signed Doppler shift per beam (Hz); ignored where `valid` is false.
    pub doppler_hz: [f64; MAX_BEAMS],
    /// Per-beam validity.
    pub valid: [bool; MAX_BEAMS],
    /// Per-beam SNR (dB) when known.
    pub snr_db: [Option<f64>; MAX_BEAMS],
    /// Per-beam frequency standard deviation (Hz) when known (CRLB from the SNR plus the
    /// scatter of a broadened line).
    pub sigma_hz: [Option<f64>; MAX_BEAMS],
    /// Per-beam spectral line width (FWHM, Hz), smoothed over the last blocks, when known.
    pub line_width_hz: [Option<f64>; MAX_BEAMS],
    /// Whether any beam's sign was assumed (real unsigned sampling).
    pub sign_assumed: bool,
    /// Sample rate of the record (Hz); 0 when unknown (no alias is then considered).
    pub fs_hz: f64,
    /// Spectral resolution of the estimate (Hz, fs/N) for sample records; 0 when unknown.
    pub bin_hz: f64,
    /// How the head's sampling aliases the Doppler shifts.
    pub sampling: SamplingMode,
    /// Which head it came from: its place in `[[heads]]` (0 with one head).
    pub head: u8,
}

/// Fold guard of a real-sampled beam in FFT bins: a clean tone's window lobe overlaps its
/// mirror image closer than this to a fold.
const FOLD_GUARD_BINS: f64 = 3.0;
/// Fold guard in line widths (FWHM): a speckle-broadened line's tails overlap its mirror
/// closer than this, which pulls the estimate toward the fold.
const FOLD_GUARD_WIDTHS: f64 = 2.5;

/// Per-beam fold guard (Hz) of `m`: the larger of [`FOLD_GUARD_BINS`] bins and
/// [`FOLD_GUARD_WIDTHS`] line widths, at least the gate of the beam's own σ; 0 where nothing
/// is known (a Doppler record without σ).
fn fold_guard_hz(m: &Measurement) -> [f64; MAX_BEAMS] {
    let mut g = [0.0; MAX_BEAMS];
    for (i, g) in g.iter_mut().enumerate().take(m.beams) {
        let width = m.line_width_hz[i].filter(|w| w.is_finite()).unwrap_or(0.0);
        let sigma = m.sigma_hz[i].filter(|s| s.is_finite()).unwrap_or(0.0);
        *g = (FOLD_GUARD_BINS * m.bin_hz)
            .max(FOLD_GUARD_WIDTHS * width)
            .max(4.0 * sigma);
    }
    g
}

impl Measurement {
    /// An empty measurement of `beams` beams, all invalid.
    pub fn empty(beams: usize, head_time_ns: u64, sequence: u64) -> Self {
        Measurement {
            head_time_ns,
            sequence,
            beams: beams.min(MAX_BEAMS),
            doppler_hz: [f64::NAN; MAX_BEAMS],
            valid: [false; MAX_BEAMS],
            snr_db: [None; MAX_BEAMS],
            sigma_hz: [None; MAX_BEAMS],
            line_width_hz: [None; MAX_BEAMS],
            sign_assumed: false,
            fs_hz: 0.0,
            bin_hz: 0.0,
            sampling: SamplingMode::Iq,
            head: 0,
        }
    }
}

/// Gating and timing settings of the tracker (the `[gating]` config table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatingConfig {
    /// No input for this long → velocities not-available, state `no_signal` (ms).
    pub input_timeout_ms: u64,
    /// Slip/pitch become valid when speed rises above this (m/s).
    pub slip_on_speed_mps: f64,
    /// Slip/pitch become invalid when speed falls below this (m/s); must be ≤ `slip_on`.
    pub slip_off_speed_mps: f64,
    /// With more than three beams, a residual above this (Hz RMS) is a fault.
    pub max_residual_hz: f64,
    /// Largest head-time step integrated into distance (ms); longer gaps are skipped.
    pub max_distance_step_ms: u64,
}

impl Default for GatingConfig {
    fn default() -> Self {
        GatingConfig {
            input_timeout_ms: 50,
            slip_on_speed_mps: 1.0,
            slip_off_speed_mps: 0.5,
            max_residual_hz: 200_000.0,
            max_distance_step_ms: 500,
        }
    }
}

impl GatingConfig {
    /// Check ranges; the error names the key.
    pub fn validate(&self) -> Result<(), GatingError> {
        if self.input_timeout_ms == 0 {
            return Err(GatingError::ZeroTimeout);
        }
        let finite_pos = |v: f64| v.is_finite() && v >= 0.0;
        if !finite_pos(self.slip_on_speed_mps) || !finite_pos(self.slip_off_speed_mps) {
            return Err(GatingError::SlipSpeed);
        }
        if self.slip_off_speed_mps > self.slip_on_speed_mps {
            return Err(GatingError::SlipHysteresis {
                off: self.slip_off_speed_mps,
                on: self.slip_on_speed_mps,
            });
        }
        if self.max_residual_hz.is_nan() || self.max_residual_hz <= 0.0 {
            return Err(GatingError::Residual);
        }
        Ok(())
    }
}

/// A `[gating]` value out of range (the message names the key).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GatingError {
    /// `gating.input_timeout_ms` is 0.
    #[error("gating.input_timeout_ms must be > 0")]
    ZeroTimeout,
    /// A slip speed is negative or not finite.
    #[error("gating.slip_on_speed_mps / slip_off_speed_mps must be finite and ≥ 0")]
    SlipSpeed,
    /// The slip hysteresis is inverted.
    #[error("gating.slip_off_speed_mps ({off}) must not exceed gating.slip_on_speed_mps ({on})")]
    SlipHysteresis {
        /// `gating.slip_off_speed_mps`.
        off: f64,
        /// `gating.slip_on_speed_mps`.
        on: f64,
    },
    /// `gating.max_residual_hz` is not positive.
    #[error("gating.max_residual_hz must be > 0")]
    Residual,
}

/// Counters the service reports on the bus and in its summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Measurements accepted.
    pub measurements: u64,
    /// Missing sequence numbers seen.
    pub sequence_gaps: u32,
    /// Frames dropped by the bus queue.
    pub frames_dropped: u32,
    /// Malformed input records.
    pub malformed: u32,
    /// Datagrams and connections rejected by sender control.
    pub rejected: u32,
}

#[derive(Debug, Clone, Copy)]
struct Latest {
    received: Instant,
    measurement: Measurement,
    solution: Solution,
    fault: bool,
    /// The alias resolution of this measurement (unwrapped Doppler, or why refused).
    ambiguity: Step,
}

/// Below this ground speed (m/s) the vehicle stands still (`TLDV_Time.Standstill`): about
/// five σ of the filtered velocity of a good head at rest.
pub(crate) const STANDSTILL_MPS: f64 = 0.05;

/// σ (m/s) given to a velocity component a measurement does not have when it goes to the
/// rigid-body filter (it then carries no information about it).
pub(crate) const UNMEASURED_SIGMA_MPS: f64 = 100.0;

/// Turns measurements into bus signals.
#[derive(Debug, Clone)]
pub struct Tracker {
    solver: Solver,
    gating: GatingConfig,
    info: InfoSignals,
    latest: Option<Latest>,
    /// Send instants → head time, for the filter's prediction.
    clock: HeadClock,
    /// Head time made continuous through head-clock faults ([`Tracker::rebase`]).
    timeline: HeadTimeline,
    distance_m: f64,
    last_distance_point: Option<(u64, f64)>,
    /// Path length over the ground (∫|v_xy| dt) since the last reset, m.
    path_m: f64,
    last_path_point: Option<(u64, f64)>,
    /// Distance resets since start.
    distance_resets: u32,
    slip_enabled: bool,
    last_sequence: Option<u64>,
    lock: Lock,
    /// How the current lock was acquired (`None` while unlocked).
    lock_basis: Option<Basis>,
    /// Whether the newest accepted measurement had a beam beyond its sampled band.
    beyond_band: bool,
    coarse_speed_mps: Option<f64>,
    filter: VelocityFilter,
    /// Per axis: whether the filter's last update of it relied on the no-heave assumption.
    assumed: [bool; 3],
    /// Resolution of vx, vy, vz on the bus (m/s): the σ sent includes their rounding.
    value_steps: [f64; 3],
    /// Counters, public for the service to add bus drops and malformed records.
    pub counters: Counters,
}

impl Tracker {
    /// A tracker for `solver`'s geometry, with the default cycle filter.
    pub fn new(solver: Solver, gating: GatingConfig, info: InfoSignals) -> Self {
        #[allow(clippy::expect_used)] // the default config is valid (tested in filter::config)
        let filter = VelocityFilter::new(&FilterConfig::default())
            .expect("the default filter config is valid");
        let lock = Lock::new(Resolver::from_solver(
            solver.clone(),
            &AmbiguityConfig::default(),
        ));
        Tracker {
            lock,
            lock_basis: None,
            beyond_band: false,
            coarse_speed_mps: None,
            solver,
            gating,
            info,
            latest: None,
            clock: HeadClock::new(),
            timeline: HeadTimeline::new(),
            distance_m: 0.0,
            last_distance_point: None,
            path_m: 0.0,
            last_path_point: None,
            distance_resets: 0,
            slip_enabled: false,
            last_sequence: None,
            filter,
            assumed: [false; 3],
            value_steps: [0.0; 3],
            counters: Counters::default(),
        }
    }

    /// The same tracker with the `[ambiguity]` limits `cfg` (alias resolution and lock).
    pub(crate) fn with_ambiguity(mut self, cfg: &AmbiguityConfig) -> Self {
        self.lock = Lock::new(Resolver::from_solver(self.solver.clone(), cfg));
        self
    }

    /// A fresh coarse speed (m/s, e.g. wheel speed from the vehicle bus), or `None` when
    /// there is none or it went stale: it resolves the aliases at start-up and after a lost
    /// lock, and drops a lock that disagrees with it.
    pub(crate) fn set_coarse_speed(&mut self, speed_mps: Option<f64>) {
        self.coarse_speed_mps = speed_mps;
    }

    /// The alias lock (state and refusal counters).
    pub fn lock(&self) -> &Lock {
        &self.lock
    }

    /// The same tracker with the cycle filter configured by `cfg` (`[filter]`).
    pub(crate) fn with_filter(mut self, cfg: &FilterConfig) -> Result<Self, FilterError> {
        self.filter = VelocityFilter::new(cfg)?;
        Ok(self)
    }

    /// The resolution of vx, vy, vz on the bus (m/s, the DBC factors): the σ the filter
    /// sends then describes the value as received, `√(σ² + step²/12)`.
    pub(crate) fn set_value_steps(&mut self, steps: [f64; 3]) {
        self.value_steps = steps.map(|s| if s.is_finite() { s.abs() } else { 0.0 });
    }

    /// The cycle filter (its prediction and σ per axis, e.g. for a plausibility gate).
    pub fn filter(&self) -> &VelocityFilter {
        &self.filter
    }

    fn locked(&self) -> bool {
        self.lock.state() == LockState::Locked
    }

    fn kalman(&self) -> bool {
        self.filter.config().mode == FilterMode::Kalman
    }

    /// Offer `solution` (of a measurement at head time `t_ns`) to the filter.
    fn feed_filter(&mut self, t_ns: u64, solution: &Solution) {
        let half_stale = (self.filter.config().stale_ms * 0.5e6) as u64;
        let mut offer = [None; 3];
        for (j, o) in offer.iter_mut().enumerate() {
            let Some(value) = solution.component(j) else {
                continue;
            };
            let fresh = self
                .filter
                .axis(j)
                .and_then(|a| a.last_update_ns())
                .is_some_and(|t0| t_ns.saturating_sub(t0) <= half_stale);
            let use_it = match solution.status[j] {
                ComponentStatus::Exact => true,
                // The no-heave assumption only bridges what would otherwise go stale.
                ComponentStatus::AssumesNoHeave => !fresh || self.assumed[j],
                ComponentStatus::Unavailable => false,
            };
            if use_it {
                *o = Some(AxisMeasurement {
                    value,
                    variance: solution.sigma(j).map(|sd| (sd * sd).max(f64::MIN_POSITIVE)),
                });
            }
        }
        let outcome = self.filter.update(t_ns, offer);
        for ((assumed, o), status) in self.assumed.iter_mut().zip(outcome).zip(solution.status) {
            if matches!(o, Outcome::Accepted | Outcome::Started) {
                *assumed = status == ComponentStatus::AssumesNoHeave;
            }
        }
    }

    /// The newest measurement's velocity (head axes, m/s) with its covariance, for the
    /// rigid-body filter of `[[heads]]`; `None` when it was refused (alias unresolved,
    /// implausible) or has no exact component. The covariance is the solver's from the
    /// beams' σ; without them (Doppler records carry none) the cycle filter's innovation
    /// scatter per axis. (Not the larger of both: the scatter holds the cycle filter's lag
    /// in a manoeuvre, and taking it as noise made the fused yaw rate lag.) A component the
    /// measurement does not have, or has only by assuming vz = 0 (a beam out), gets value 0
    /// and σ [`UNMEASURED_SIGMA_MPS`].
    pub(crate) fn fusion_input(&self) -> Option<(nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>)> {
        let l = self.latest.as_ref()?;
        if !l.ambiguity.resolution.verdict.is_accepted() {
            return None;
        }
        let sol = &l.solution;
        if sol.status.iter().all(|s| *s != ComponentStatus::Exact) {
            return None;
        }
        let mut v = nalgebra::Vector3::zeros();
        let mut cov = sol.covariance.unwrap_or_else(nalgebra::Matrix3::zeros);
        // Axis j uncorrelated with the others, at variance `var`.
        let alone = |cov: &mut nalgebra::Matrix3<f64>, j: usize, var: f64| {
            cov.row_mut(j).fill(0.0);
            cov.column_mut(j).fill(0.0);
            cov[(j, j)] = var;
        };
        for j in 0..3 {
            // A component that leans on vz = 0 (a beam out) is not measured: a mounting
            // pitch of 0.2° at 20 m/s is 7 cm/s of head-axis vz, and a two-head yaw rate
            // took 1–3 °/s spikes from it at every dropout.
            let exact = sol.status[j] == ComponentStatus::Exact;
            match sol.component(j).filter(|_| exact) {
                Some(x) => {
                    v[j] = x;
                    if cov[(j, j)] <= 0.0 {
                        let m = AxisMeasurement {
                            value: x,
                            variance: None,
                        };
                        alone(
                            &mut cov,
                            j,
                            self.filter.effective_variance(j, &m).max(1e-12),
                        );
                    }
                }
                None => alone(&mut cov, j, UNMEASURED_SIGMA_MPS * UNMEASURED_SIGMA_MPS),
            }
        }
        Some((v, cov))
    }

    /// When, on the local clock, the measurement of head time `head_ns` was taken: `now`
    /// less its age by the head clock (the least transit delay seen), so network jitter and
    /// a stalled scheduler do not move it; `now` while the head clock is not known yet.
    pub(crate) fn measured_at(&self, head_ns: u64, now: Instant) -> Instant {
        let age = self
            .head_time_at(now)
            .map_or(0, |h| h.saturating_sub(head_ns));
        now.checked_sub(Duration::from_nanos(age)).unwrap_or(now)
    }

    /// Head time (ns) corresponding to `now`, by the least transit delay of the last second
    /// ([`HeadClock`]).
    fn head_time_at(&self, now: Instant) -> Option<u64> {
        self.clock.head_time_at(now)
    }

    /// The measurement with its head time made continuous through faults of the head's
    /// clock (jumps, reboots, stalls: [`HeadTimeline`]), or `None` when its time cannot be
    /// known yet and it is left out (counted on `TLDV_Quality` page 6 with its fault). Every
    /// later stage (alias lock, filter, distance, send-time mapping, the offline schedule)
    /// sees only this time.
    pub fn rebase(&mut self, m: &Measurement, now: Instant) -> Option<Measurement> {
        let t = self.timeline.rebase(m.sequence, m.head_time_ns, now)?;
        Some(Measurement {
            head_time_ns: t,
            ..*m
        })
    }

    /// Records left out by [`Tracker::rebase`] since start.
    pub fn held_back(&self) -> u64 {
        self.timeline.held_back()
    }

    /// Number of beams expected.
    pub fn beam_count(&self) -> usize {
        self.solver.geometry().beam_count()
    }

    /// Accept a measurement received at `now`.
    pub fn update(&mut self, m: &Measurement, now: Instant) -> Result<&Solution, SolveError> {
        let n = self.beam_count();
        if m.beams != n {
            return Err(SolveError::WrongBeamCount {
                expected: n,
                got: m.beams,
            });
        }
        let sigma_known = m.sigma_hz[..n]
            .iter()
            .zip(&m.valid[..n])
            .all(|(s, v)| !v || s.is_some());
        let mut sigma = [0.0; MAX_BEAMS];
        for (s, o) in sigma.iter_mut().zip(&m.sigma_hz) {
            *s = o.unwrap_or(0.0);
        }
        // Unwrap each beam's alias (or refuse the measurement) before the solve. The lock
        // predicts with its own α-β tracker and innovation scatter, not with the cycle
        // filter's prediction: measured on fold_real, the filter's smaller σ picked the wrong
        // mirror at the real-unsigned fold (132 of 174 valid frames wrong by > 0.3 m/s),
        // the lock's own prediction none.
        let prediction = None;
        let guard = fold_guard_hz(m);
        let measured = Measured {
            sampling: m.sampling,
            fs_hz: m.fs_hz,
            doppler_hz: &m.doppler_hz[..n],
            valid: &m.valid[..n],
            sigma_hz: &m.sigma_hz[..n],
            fold_guard_hz: &guard[..n],
        };
        let ambiguity =
            self.lock
                .step(m.head_time_ns, &measured, prediction, self.coarse_speed_mps);
        self.note_lock(&ambiguity);
        let trusted = ambiguity.resolution.verdict.is_accepted();
        // A tone at a fold is biased toward it by up to its distance: its σ covers that, so
        // the filter leans on its prediction there.
        for (i, s) in sigma.iter_mut().enumerate().take(n) {
            if m.valid[i] && measured.at_fold(i) {
                *s = s.max(guard[i]);
            }
        }
        let mut m = *m;
        if trusted {
            m.doppler_hz[..n].copy_from_slice(&ambiguity.resolution.doppler_hz[..n]);
        }
        for (v, &d) in m.valid.iter_mut().zip(&ambiguity.dropped).take(n) {
            *v &= !d;
        }
        let solution = self.solver.solve_masked(
            &m.doppler_hz[..n],
            &m.valid[..n],
            sigma_known.then_some(&sigma[..n]),
        )?;
        if let Some(prev) = self.last_sequence {
            let gap = m.sequence.wrapping_sub(prev).wrapping_sub(1);
            if m.sequence > prev && gap > 0 {
                self.counters.sequence_gaps = self
                    .counters
                    .sequence_gaps
                    .saturating_add(u32::try_from(gap).unwrap_or(u32::MAX));
            }
        }
        self.last_sequence = Some(m.sequence);
        self.counters.measurements += 1;
        // A refused measurement (alias unresolved, implausible jump) carries no velocity: not
        // integrated, not offered to the filter.
        if trusted {
            self.integrate_distance(m.head_time_ns, solution.component(0));
            let ground = solution
                .component(0)
                .zip(solution.component(1))
                .map(|(x, y)| x.hypot(y));
            self.integrate_path(m.head_time_ns, ground);
            // Without per-beam σ (Doppler records carry none) the filter learns the noise
            // from its innovations.
            self.feed_filter(m.head_time_ns, &solution);
        }
        let speed = if !self.locked() {
            None
        } else if self.kalman() {
            let o = self.filter.outputs(m.head_time_ns);
            o[0].zip(o[1]).map(|(x, y)| x.value.hypot(y.value))
        } else {
            solution.speed().filter(|_| trusted)
        };
        if let Some(speed) = speed {
            if speed >= self.gating.slip_on_speed_mps {
                self.slip_enabled = true;
            } else if speed < self.gating.slip_off_speed_mps {
                self.slip_enabled = false;
            }
        } else {
            self.slip_enabled = false;
        }
        let fault = solution
            .residual_rms_hz
            .is_some_and(|r| r > self.gating.max_residual_hz);
        self.clock.arrived(m.head_time_ns, now);
        let latest = self.latest.insert(Latest {
            received: now,
            measurement: m,
            solution,
            fault,
            ambiguity,
        });
        Ok(&latest.solution)
    }

    /// Remember how the lock stands after `step` (for [`Tracker::ambiguity_signals`]).
    fn note_lock(&mut self, step: &Step) {
        if let Some(b) = step.acquired {
            self.lock_basis = Some(b);
        }
        if step.state == LockState::Unlocked {
            self.lock_basis = None;
            self.beyond_band = false;
        }
        match step.resolution.verdict {
            Verdict::InBand => self.beyond_band = false,
            Verdict::Unwrapped => self.beyond_band = true,
            Verdict::Rejected(_) => {}
        }
    }

    /// `TLDV_Quality` page 5: lock state, how it was acquired, the newest refusal and the
    /// refusal counters.
    pub fn ambiguity_signals(&self) -> AmbiguitySignals {
        let c = self.lock.counters;
        AmbiguitySignals {
            state: match (self.locked(), self.beyond_band) {
                (false, _) => 0,
                (true, false) => 1,
                (true, true) => 2,
            },
            basis: self.lock_basis.map_or(0, Basis::code),
            last_refusal: self.latest.as_ref().map_or(0, |l| {
                match l.ambiguity.resolution.verdict {
                    Verdict::Rejected(r) => r.code(),
                    _ => 0,
                }
            }),
            implausible: c.implausible,
            ambiguous: c.ambiguous,
            locks_lost: c.lost,
        }
    }

    /// Trapezoid rule over head time between consecutive measurements *with* vx. One without
    /// vx (a dropout, too few beams) leaves the last point in place, so the next valid one
    /// bridges the gap linearly, as long as it is at most `max_distance_step_ms` long;
    /// resetting instead made the distance read short by every dropout's share of the run.
    fn integrate_distance(&mut self, t_ns: u64, vx: Option<f64>) {
        let Some(vx) = vx else {
            return;
        };
        if let Some((t0, v0)) = self.last_distance_point {
            if t_ns > t0 {
                let dt = (t_ns - t0) as f64 * 1e-9;
                if dt * 1000.0 <= self.gating.max_distance_step_ms as f64 {
                    self.distance_m += 0.5 * (v0 + vx) * dt;
                }
            }
        }
        self.last_distance_point = Some((t_ns, vx));
    }

    /// [`Tracker::integrate_distance`] for the path length, of the ground speed |v_xy|.
    fn integrate_path(&mut self, t_ns: u64, ground: Option<f64>) {
        let Some(g) = ground else {
            return;
        };
        if let Some((t0, g0)) = self.last_path_point {
            if t_ns > t0 {
                let dt = (t_ns - t0) as f64 * 1e-9;
                if dt * 1000.0 <= self.gating.max_distance_step_ms as f64 {
                    self.path_m += 0.5 * (g0 + g) * dt;
                }
            }
        }
        self.last_path_point = Some((t_ns, g));
    }

    /// Distance travelled so far (m), integrated over head time.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Path length over the ground since the last reset (m).
    pub fn path_length_m(&self) -> f64 {
        self.path_m
    }

    /// Reset the distance and the path length to 0 (the start line); integration goes on
    /// from the newest measurement.
    pub(crate) fn reset_distance(&mut self) {
        self.distance_m = 0.0;
        self.path_m = 0.0;
        self.distance_resets = self.distance_resets.wrapping_add(1);
    }

    /// Start from a distance and path length kept over a restart (`[control] state_file`).
    pub(crate) fn restore_distance(&mut self, distance_m: f64, path_m: f64) {
        if distance_m.is_finite() && path_m.is_finite() && path_m >= 0.0 {
            self.distance_m = distance_m;
            self.path_m = path_m;
        }
    }

    /// The time of the velocity sent at `now` and the motion state ([`TimeSignals`]);
    /// `wall_now` is the system time of `now`.
    pub(crate) fn time_signals(
        &self,
        now: Instant,
        wall_now: std::time::SystemTime,
        velocity: &crate::signals::VelocitySignals,
    ) -> crate::signals::TimeSignals {
        let mut t = crate::signals::TimeSignals::default();
        let ground = velocity.vx.zip(velocity.vy).map(|(x, y)| x.hypot(y));
        t.standstill = ground.is_some_and(|g| g < STANDSTILL_MPS);
        t.direction = match velocity.vx {
            Some(_) if t.standstill => 0,
            Some(vx) if vx > 0.0 => 1,
            Some(_) => 2,
            None => 0,
        };
        let (Some(l), Some(h_now)) = (&self.latest, self.head_time_at(now)) else {
            return t;
        };
        // The head time the velocity describes: the send instant's (the filter predicts to
        // it), or the newest measurement's (without the filter).
        let newest = l.measurement.head_time_ns;
        let described = if self.kalman() { h_now } else { newest };
        let back = Duration::from_nanos(h_now.saturating_sub(described));
        let utc = wall_now
            .checked_sub(back)
            .and_then(|w| w.duration_since(std::time::UNIX_EPOCH).ok());
        t.utc_ms = utc.map(|d| d.as_millis() as f64);
        t.age_ms = Some(h_now.saturating_sub(newest) as f64 * 1e-6).filter(|a| *a <= 62.0);
        t
    }

    /// Whether the newest measurement is older than the input timeout at `now` (or absent).
    pub(crate) fn is_stale(&self, now: Instant) -> bool {
        self.age(now)
            .is_none_or(|a| a > Duration::from_millis(self.gating.input_timeout_ms))
    }

    /// Age of the newest measurement at `now`.
    pub fn age(&self, now: Instant) -> Option<Duration> {
        self.latest
            .map(|l| now.saturating_duration_since(l.received))
    }

    /// The sensor state at `now`.
    pub fn state(&self, now: Instant) -> SensorState {
        let Some(l) = &self.latest else {
            return SensorState::Init;
        };
        if self.is_stale(now) {
            return SensorState::NoSignal;
        }
        if l.fault {
            return SensorState::Fault;
        }
        let refused = !l.ambiguity.resolution.verdict.is_accepted()
            && l.measurement.valid[..self.beam_count()].iter().any(|v| *v);
        if !self.locked() || refused {
            // Signal present, but the speed is not known (or this block was implausible).
            return SensorState::Degraded;
        }
        let n = self.beam_count();
        let valid = l.measurement.valid[..n].iter().filter(|v| **v).count();
        if valid == 0 || l.solution.status.iter().all(|s| !s.is_available()) {
            // With the filter, a bad newest block does not end the signal: the values the
            // filter still predicts (from measurements within `filter.stale_ms`) are sent.
            let bridged = self.kalman()
                && self
                    .head_time_at(now)
                    .is_some_and(|t| self.filter.outputs(t).iter().any(Option::is_some));
            if bridged {
                SensorState::Degraded
            } else {
                SensorState::NoSignal
            }
        } else if valid < n || l.solution.assumes_no_heave() {
            SensorState::Degraded
        } else {
            SensorState::Ok
        }
    }

    /// Fill every bus signal as of `now`.
    pub fn signals(&self, now: Instant, out: &mut GatewaySignals) {
        let state = self.state(now);
        *out = GatewaySignals::default();
        out.info = self.info;
        out.distance_m = self.distance_m;
        out.path_length_m = self.path_m;
        out.distance_resets = self.distance_resets;
        out.quality.state = state;
        out.quality.frames_dropped = self.counters.frames_dropped;
        out.quality.sequence_gaps = self.counters.sequence_gaps;
        out.quality.malformed_inputs = self.counters.malformed;
        out.quality.rejected_senders = self.counters.rejected;
        out.quality.ambiguity = self.ambiguity_signals();
        out.quality.head_clock = self.timeline.counts;
        out.quality.input_age_ms = self
            .age(now)
            .map_or(f64::INFINITY, |a| a.as_secs_f64() * 1000.0);
        let Some(l) = &self.latest else {
            return;
        };
        let m = &l.measurement;
        for b in 0..m.beams.min(3) {
            out.quality.beam_snr_db[b] = m.snr_db[b];
            out.quality.beam_valid[b] = m.valid[b];
            out.doppler[b] = DopplerSignal {
                hz: m.valid[b].then_some(m.doppler_hz[b]),
                snr_db: m.snr_db[b],
            };
        }
        out.quality.sign_assumed = m.sign_assumed;
        for (w, src) in out
            .quality
            .beam_line_width_hz
            .iter_mut()
            .zip(&m.line_width_hz)
        {
            *w = src.map(|h| h.max(0.0));
        }
        let trusted = l.ambiguity.resolution.verdict.is_accepted();
        if !self.locked() {
            // Aliases unknown: no velocity at all, raw or filtered.
            return;
        }
        // TLDV_VelocityRaw: this measurement's own solution, whatever the filter does (none
        // when the measurement was refused).
        let s = &l.solution;
        if trusted {
            out.velocity_raw.vx = s.component(0);
            out.velocity_raw.vy = s.component(1);
            out.velocity_raw.vz = s.component(2);
            out.velocity_raw.vz_assumed = s.assumes_no_heave();
        }
        if matches!(
            state,
            SensorState::NoSignal | SensorState::Fault | SensorState::Init
        ) {
            return;
        }
        if l.ambiguity.resolution.verdict == Verdict::Rejected(Reason::Ambiguous) {
            // Which alias (which side of a fold) is unknown right now: the filter's value,
            // last corrected before, may be on the wrong one; nothing is sent until resolved.
            return;
        }
        if self.kalman() {
            self.filtered_signals(now, out);
            return;
        }
        if !trusted {
            return;
        }
        out.velocity.vx = s.component(0);
        out.velocity.vy = s.component(1);
        out.velocity.vz = s.component(2);
        out.velocity.vz_assumed = s.assumes_no_heave();
        out.quality.sigma_vx = s.sigma(0);
        out.quality.sigma_vy = s.sigma(1);
        out.quality.sigma_vz = s.sigma(2);
        out.angles.speed_mps = s.speed();
        if self.slip_enabled {
            out.angles.slip_deg = s.slip_angle().map(f64::to_degrees);
            out.angles.pitch_deg = s.pitch_angle().map(f64::to_degrees);
        }
    }

    /// Velocities, σ and angles from the filter's prediction to the send instant `now`.
    fn filtered_signals(&self, now: Instant, out: &mut GatewaySignals) {
        let Some(t) = self.head_time_at(now) else {
            return;
        };
        let o = self.filter.outputs(t);
        let v = o.map(|a| a.map(|a| a.value));
        out.velocity.vx = v[0];
        out.velocity.vy = v[1];
        out.velocity.vz = v[2];
        out.velocity.vz_assumed =
            (v[0].is_some() && self.assumed[0]) || (v[1].is_some() && self.assumed[1]);
        let sigma = |j: usize| {
            let q = self.value_steps[j];
            o[j].map(|a| (a.sigma * a.sigma + q * q / 12.0).sqrt())
        };
        out.quality.sigma_vx = sigma(0);
        out.quality.sigma_vy = sigma(1);
        out.quality.sigma_vz = sigma(2);
        out.angles.speed_mps = v[0].zip(v[1]).map(|(x, y)| x.hypot(y));
        if self.slip_enabled {
            out.angles.slip_deg = v[0].zip(v[1]).map(|(x, y)| y.atan2(x).to_degrees());
            // As Solution::pitch_angle: the apparent flow angle atan(vz / vx).
            out.angles.pitch_deg = v[0]
                .zip(v[2])
                .filter(|(x, _)| *x != 0.0)
                .map(|(x, z)| (z / x).atan().to_degrees());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::geometry::{Attitude, GeometryConfig};
    use nalgebra::Vector3;

    fn tracker() -> (Tracker, crate::physics::geometry::Geometry) {
        let g = GeometryConfig::default().build().unwrap();
        let t = Tracker::new(
            Solver::new(&g).unwrap(),
            GatingConfig::default(),
            InfoSignals::default(),
        );
        (t, g)
    }

    fn meas(
        g: &crate::physics::geometry::Geometry,
        v: Vector3<f64>,
        t_ns: u64,
        seq: u64,
    ) -> Measurement {
        let mut m = Measurement::empty(3, t_ns, seq);
        let f = g.forward(&v, &Attitude::LEVEL);
        for (b, &fb) in f.iter().enumerate() {
            m.doppler_hz[b] = fb;
            m.valid[b] = true;
            m.snr_db[b] = Some(30.0);
            m.sigma_hz[b] = Some(100.0);
        }
        m
    }

    #[test]
    fn fresh_measurement_is_ok_then_goes_stale_and_recovers() {
        let (mut t, g) = tracker();
        let t0 = Instant::now();
        let mut s = GatewaySignals::default();
        t.signals(t0, &mut s);
        assert_eq!(s.quality.state, SensorState::Init);
        t.update(&meas(&g, Vector3::new(10.0, 0.5, 0.0), 0, 1), t0)
            .unwrap();
        t.signals(t0 + Duration::from_millis(10), &mut s);
        assert_eq!(s.quality.state, SensorState::Ok);
        // 1e-9 m/s: exact inversion, round-off only.
        assert!((s.velocity.vx.unwrap() - 10.0).abs() < 1e-9);
        assert!(s.angles.slip_deg.is_some());
        t.signals(t0 + Duration::from_millis(51), &mut s);
        assert_eq!(s.quality.state, SensorState::NoSignal);
        assert!(s.velocity.vx.is_none() && s.angles.speed_mps.is_none());
        let t1 = t0 + Duration::from_millis(200);
        t.update(&meas(&g, Vector3::new(10.0, 0.5, 0.0), 200_000_000, 2), t1)
            .unwrap();
        t.signals(t1, &mut s);
        assert_eq!(s.quality.state, SensorState::Ok);
    }

    #[test]
    fn one_beam_out_degrades_and_flags_the_assumption() {
        let (mut t, g) = tracker();
        let now = Instant::now();
        let mut m = meas(&g, Vector3::new(10.0, 0.5, 0.2), 0, 1);
        m.valid[2] = false;
        t.update(&m, now).unwrap();
        let mut s = GatewaySignals::default();
        t.signals(now, &mut s);
        assert_eq!(s.quality.state, SensorState::Degraded);
        assert!(
            (s.velocity.vx.unwrap() - 10.0).abs() < 1e-9,
            "vx exact from the fore/aft pair"
        );
        assert!(s.velocity.vy.is_some() && s.velocity.vz_assumed);
        assert!(s.velocity.vz.is_none());
        assert!(!s.quality.beam_valid[2] && s.doppler[2].hz.is_none());
    }

    #[test]
    fn slip_is_gated_at_low_speed_with_hysteresis() {
        // The gate acts on whatever speed is sent; with `newest` that is each measurement's
        // own, so every step below is seen at once (the filter would smooth the jumps).
        let (t, g) = tracker();
        let newest = FilterConfig {
            mode: FilterMode::Newest,
            ..FilterConfig::default()
        };
        let mut t = t.with_filter(&newest).unwrap();
        let now = Instant::now();
        let mut s = GatewaySignals::default();
        let mut step = |t: &mut Tracker, speed: f64, seq: u64| {
            t.update(
                // 1 s apart: the speed steps stay within the acceleration limit of the
                // alias lock.
                &meas(&g, Vector3::new(speed, 0.01, 0.0), seq * 1_000_000_000, seq),
                now,
            )
            .unwrap();
            t.signals(now, &mut s);
            s.angles.slip_deg.is_some()
        };
        assert!(!step(&mut t, 0.2, 1), "standstill: slip invalid");
        assert!(
            !step(&mut t, 0.8, 2),
            "between thresholds from below: still invalid"
        );
        assert!(step(&mut t, 1.2, 3), "above slip_on: valid");
        assert!(
            step(&mut t, 0.8, 4),
            "between thresholds from above: stays valid"
        );
        assert!(!step(&mut t, 0.4, 5), "below slip_off: invalid");
    }

    #[test]
    fn distance_integrates_head_time_and_gaps_are_counted() {
        let (mut t, g) = tracker();
        let now = Instant::now();
        // 101 records, 10 ms apart on the head clock, at 20 m/s: 1 s → 20 m, whatever the
        // wall clock says (all arrive at the same `now`).
        for k in 0..=100u64 {
            let seq = if k >= 50 { k + 3 } else { k };
            t.update(
                &meas(&g, Vector3::new(20.0, 0.0, 0.0), k * 10_000_000, seq),
                now,
            )
            .unwrap();
        }
        // Trapezoid on constant speed is exact: 1e-9 m is round-off.
        assert!((t.distance_m() - 20.0).abs() < 1e-9, "{}", t.distance_m());
        assert_eq!(t.counters.sequence_gaps, 3);
    }

    /// 20 m/s on a 10 ms head clock for 1 s, with vx missing (all beams invalid) in the
    /// middle: a 60 ms gap is bridged (constant speed, so exactly 20 m), a 620 ms gap is
    /// longer than max_distance_step_ms (500 ms) and is not integrated (0.38 s of 1 s).
    #[test]
    fn distance_bridges_short_vx_gaps_and_skips_long_ones() {
        for (gap, want) in [(45..=50u64, 20.0), (20..=80, 20.0 * 0.38)] {
            let (mut t, g) = tracker();
            let now = Instant::now();
            for k in 0..=100u64 {
                let mut m = meas(&g, Vector3::new(20.0, 0.0, 0.0), k * 10_000_000, k);
                if gap.contains(&k) {
                    m.valid = [false; MAX_BEAMS];
                }
                t.update(&m, now).unwrap();
            }
            // Trapezoids of a constant speed are exact: 1e-9 m is round-off.
            assert!(
                (t.distance_m() - want).abs() < 1e-9,
                "gap {gap:?}: {} m, want {want}",
                t.distance_m()
            );
        }
    }

    /// Signals at `ms` milliseconds of head time after a measurement at head time 0 arrived
    /// at `t0` (head time and wall time run together, as offline).
    fn at(t: &Tracker, t0: Instant, ms: f64) -> GatewaySignals {
        let mut s = GatewaySignals::default();
        t.signals(t0 + Duration::from_secs_f64(ms * 1e-3), &mut s);
        s
    }

    #[test]
    fn a_ramp_through_the_filter_has_no_lag() {
        // 5 m/s² from 10 m/s, a measurement every ms (σ 100 Hz per beam, noise-free values),
        // frames every 10 ms half-way between two measurements. The newest measurement
        // would be 0.5 ms old there (2.5 mm/s behind), a cycle mean 5 ms (25 mm/s). The
        // filter predicts to the send instant: after 0.3 s to settle, every frame must be
        // within 0.5 mm/s of the truth at its own time (≤ 0.1 ms of equivalent lag).
        let (mut t, g) = tracker();
        let t0 = Instant::now();
        let mut worst = 0.0f64;
        for k in 0..1000u64 {
            let v = 10.0 + 5.0 * k as f64 * 1e-3;
            let now = t0 + Duration::from_millis(k);
            t.update(&meas(&g, Vector3::new(v, 0.0, 0.0), k * 1_000_000, k), now)
                .unwrap();
            if k % 10 == 0 && k >= 300 {
                let ms = k as f64 + 0.5;
                let s = at(&t, t0, ms);
                let want = 10.0 + 5.0 * ms * 1e-3;
                worst = worst.max((s.velocity.vx.unwrap() - want).abs());
            }
        }
        assert!(worst < 5e-4, "worst frame error {worst} m/s");
    }

    #[test]
    fn every_third_block_invalid_still_gives_valid_frames() {
        // 1 kHz, every third block with no valid beam (the newest measurement at a frame
        // is then often invalid): every frame must still carry vx, vy, vz and σ, and the
        // state must not be no_signal.
        let (mut t, g) = tracker();
        let t0 = Instant::now();
        for k in 0..600u64 {
            let mut m = meas(&g, Vector3::new(20.0, 0.5, 0.1), k * 1_000_000, k);
            if k % 3 == 2 {
                m.valid = [false; MAX_BEAMS];
            }
            t.update(&m, t0 + Duration::from_millis(k)).unwrap();
            if k % 10 == 2 {
                let s = at(&t, t0, k as f64 + 0.5);
                assert!(
                    s.velocity.vx.is_some() && s.velocity.vy.is_some() && s.velocity.vz.is_some(),
                    "frame after block {k}: {:?}",
                    s.velocity
                );
                assert!(s.quality.sigma_vx.is_some());
                assert_ne!(s.quality.state, SensorState::NoSignal, "block {k}");
                // 1e-3 m/s: σ of the noise-free filtered value is ~1e-5, quantisation-free.
                assert!((s.velocity.vx.unwrap() - 20.0).abs() < 1e-3);
            }
        }
        // 50 ms (filter.stale_ms) after the last valid block the values go.
        let s = at(&t, t0, 598.0 + 51.0);
        assert!(s.velocity.vx.is_none());
    }

    #[test]
    fn wrong_beam_count_and_nan_are_errors() {
        let (mut t, g) = tracker();
        let now = Instant::now();
        let mut m = meas(&g, Vector3::new(5.0, 0.0, 0.0), 0, 1);
        m.beams = 2;
        assert!(t.update(&m, now).is_err());
        let mut m = meas(&g, Vector3::new(5.0, 0.0, 0.0), 0, 1);
        m.doppler_hz[1] = f64::NAN;
        assert!(t.update(&m, now).is_err());
        let mut s = GatewaySignals::default();
        t.signals(now, &mut s);
        assert_eq!(
            s.quality.state,
            SensorState::Init,
            "rejected input leaves no solution"
        );
    }
}
