//! The gateway's measurement state: newest Doppler measurement → named bus signals.
//!
//! Owns everything between "a measurement is ready" and "these are the values on the bus":
//! the velocity solve (with degraded beams), the sensor state machine, staleness (no input
//! for `input_timeout` → velocities not-available and state `no_signal`, resuming by itself
//! when data returns), sequence-gap counting, distance integrated over the *head*
//! timestamps (trapezoid rule on vx, never the wall clock), and the low-speed gate of the
//! slip and pitch angles, with hysteresis.
//!
//! Pure: time comes in as `std::time::Instant` arguments, so tests drive it with any clock.

use crate::signals::{DopplerSignal, GatewaySignals, InfoSignals, SensorState};
use crate::solve::{Solution, SolveError, Solver, MAX_BEAMS};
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
    /// Per-beam frequency standard deviation (Hz) when known (CRLB from the SNR).
    pub sigma_hz: [Option<f64>; MAX_BEAMS],
    /// Whether any beam's sign was assumed (real unsigned sampling).
    pub sign_assumed: bool,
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
            sign_assumed: false,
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
}

#[derive(Debug, Clone, Copy)]
struct Latest {
    received: Instant,
    measurement: Measurement,
    solution: Solution,
    fault: bool,
}

/// Turns measurements into bus signals.
#[derive(Debug, Clone)]
pub struct Tracker {
    solver: Solver,
    gating: GatingConfig,
    info: InfoSignals,
    latest: Option<Latest>,
    distance_m: f64,
    last_distance_point: Option<(u64, f64)>,
    slip_enabled: bool,
    last_sequence: Option<u64>,
    /// Counters, public for the service to add bus drops and malformed records.
    pub counters: Counters,
}

impl Tracker {
    /// A tracker for `solver`'s geometry.
    pub fn new(solver: Solver, gating: GatingConfig, info: InfoSignals) -> Self {
        Tracker {
            solver,
            gating,
            info,
            latest: None,
            distance_m: 0.0,
            last_distance_point: None,
            slip_enabled: false,
            last_sequence: None,
            counters: Counters::default(),
        }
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
        self.integrate_distance(m.head_time_ns, solution.component(0));
        if let Some(speed) = solution.speed() {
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
        let latest = self.latest.insert(Latest {
            received: now,
            measurement: *m,
            solution,
            fault,
        });
        Ok(&latest.solution)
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

    /// Distance travelled so far (m), integrated over head time.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Whether the newest measurement is older than the input timeout at `now` (or absent).
    pub fn is_stale(&self, now: Instant) -> bool {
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
        let n = self.beam_count();
        let valid = l.measurement.valid[..n].iter().filter(|v| **v).count();
        if valid == 0 || l.solution.status.iter().all(|s| !s.is_available()) {
            SensorState::NoSignal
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
        out.quality.state = state;
        out.quality.frames_dropped = self.counters.frames_dropped;
        out.quality.sequence_gaps = self.counters.sequence_gaps;
        out.quality.malformed_inputs = self.counters.malformed;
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
        if matches!(
            state,
            SensorState::NoSignal | SensorState::Fault | SensorState::Init
        ) {
            return;
        }
        let s = &l.solution;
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Attitude, GeometryConfig};
    use nalgebra::Vector3;

    fn tracker() -> (Tracker, crate::geometry::Geometry) {
        let g = GeometryConfig::default().build().unwrap();
        let t = Tracker::new(
            Solver::new(&g).unwrap(),
            GatingConfig::default(),
            InfoSignals::default(),
        );
        (t, g)
    }

    fn meas(g: &crate::geometry::Geometry, v: Vector3<f64>, t_ns: u64, seq: u64) -> Measurement {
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
        let (mut t, g) = tracker();
        let now = Instant::now();
        let mut s = GatewaySignals::default();
        let mut step = |t: &mut Tracker, speed: f64, seq: u64| {
            t.update(
                &meas(&g, Vector3::new(speed, 0.01, 0.0), seq * 10_000_000, seq),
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
