//! The `[[heads]]` stage of the core: several heads on one rigid body.
//!
//! Every head keeps its own [`Tracker`] (its head clock, alias lock, solver, gating and cycle
//! filter: the issue 15/16 rules hold per head). Head 0's is the core's own (its beams, its
//! counters and its distance are what `TLDV_Quality` pages 0–6, `TLDV_Doppler`,
//! `TLDV_Distance` and `TLDV_Path` carry); the others live here. Each accepted measurement's
//! velocity, rotated into vehicle axes by its head's mounting, goes into one
//! [`RigidBodyFilter`] at the time it was taken on the core's clock (its arrival less its
//! age by its head clock, the least transit delay seen: jitter-free), so heads with
//! unrelated clocks share one timeline. A head's measurement that arrives after another's
//! younger one is carried forward to it by the filter's model (at most
//! [`crate::fusion::filter::MAX_LATE_NS`]).
//!
//! At each send instant the stage overwrites, from the fused state:
//!
//! - `TLDV_Velocity`, `TLDV_Angles` and the σ of `TLDV_Quality` page 1: the velocity at
//!   `fusion.output_point_m` (default the vehicle origin) with its σ and per-component
//!   validity;
//! - `TLDV_RefPoint`: `v + ω × r_P` at each reference point (valid only when the heads that
//!   count determine it);
//! - `TLDV_YawRate`: the fused yaw rate with its σ (`YawRateState` 0 valid, 2 no head pair
//!   determines it now). With `[vehicle]` giving a yaw rate, each of its samples is one
//!   more measurement (σ `fusion.vehicle_yaw_sigma_dps`), gated like a head's; while it is
//!   fresh the yaw rate is determined even by one head;
//! - `TLDV_HeadVelocity`: each head's own velocity at its point, vehicle axes (its cycle
//!   filter, rotated), and page 7 of `TLDV_Quality`: each head's state;
//! - `State`: ok with every head ok (and head 0's own state ok), degraded while at least
//!   one head is, no signal when none is.

use super::tracker::{Measurement, Tracker};
use crate::fusion::{HeadStatus, PointVelocity, RigidBodyFilter};
use crate::signals::{GatewaySignals, HeadOutput, SensorState, MAX_BUS_HEADS};
use crate::vehicle::{Mounting, PointOutput, ReferencePoint, MAX_REFERENCE_POINTS};
use nalgebra::Vector3;
use std::time::{Duration, Instant};

/// One head of `[[heads]]`.
#[derive(Debug)]
pub(crate) struct HeadLane {
    /// Its name (logs, status).
    pub(crate) name: String,
    /// Its tracker; `None` for head 0, whose tracker is the core's.
    pub(crate) tracker: Option<Tracker>,
    /// Its mounting (lever arm and rotation into vehicle axes).
    pub(crate) mounting: Mounting,
}

/// The fused stage: the heads, the rigid-body filter, the points it is read at.
#[derive(Debug)]
pub(crate) struct FusedStage {
    lanes: Vec<HeadLane>,
    filter: RigidBodyFilter,
    points: Vec<ReferencePoint>,
    output_point: Vector3<f64>,
    start: Instant,
    /// Slip is sent above this fused ground speed (m/s), and stops below `slip_off`.
    slip_on_mps: f64,
    slip_off_mps: f64,
    slip_enabled: bool,
    rejected_log: crate::logging::LogLimiter,
    /// σ (rad/s) of the vehicle's yaw rate as a measurement; `None`: not fused.
    vehicle_yaw_sigma: Option<f64>,
    /// Time (ns, core clock) of the last vehicle yaw-rate sample folded in.
    last_yaw_ns: Option<u64>,
}

impl FusedStage {
    /// A stage over `lanes` (head 0 first, without its own tracker), reading the body at
    /// `output_point` and at `points`; the clock starts at `start`.
    pub(crate) fn new(
        lanes: Vec<HeadLane>,
        filter: RigidBodyFilter,
        points: Vec<ReferencePoint>,
        output_point: Vector3<f64>,
        gating: &super::tracker::GatingConfig,
        start: Instant,
    ) -> Self {
        FusedStage {
            lanes,
            filter,
            points,
            output_point,
            start,
            slip_on_mps: gating.slip_on_speed_mps,
            slip_off_mps: gating.slip_off_speed_mps,
            slip_enabled: false,
            rejected_log: crate::logging::LogLimiter::new(5, Duration::from_secs(10)),
            vehicle_yaw_sigma: None,
            last_yaw_ns: None,
        }
    }

    /// Fuse the vehicle's yaw rate (`[vehicle]`) with σ `sigma_radps` (`None`: do not).
    pub(crate) fn with_vehicle_yaw_sigma(mut self, sigma_radps: Option<f64>) -> Self {
        self.vehicle_yaw_sigma = sigma_radps;
        self
    }

    /// The vehicle stage's yaw rate at `now` (`dps`, valid; `age_ms` of its newest sample):
    /// each new sample is folded in once, at its own time.
    fn fuse_vehicle_yaw(&mut self, now: Instant, dps: Option<f64>, age_ms: Option<f64>) {
        let (Some(sigma), Some(dps), Some(age)) = (self.vehicle_yaw_sigma, dps, age_ms) else {
            return;
        };
        let t = self.t_ns(now).saturating_sub((age.max(0.0) * 1e6) as u64);
        if self.last_yaw_ns.is_some_and(|l| t <= l) {
            return;
        }
        self.last_yaw_ns = Some(t);
        match self
            .filter
            .update_yaw_rate(t, dps.to_radians(), sigma * sigma)
        {
            Ok(Some(crate::fusion::Verdict::Rejected { distance })) => {
                if let Some(left_out) = self.rejected_log.allow(now) {
                    tracing::warn!(
                        "vehicle yaw rate {dps:.2} °/s rejected by the rigid-body check \
                         ({distance:.1} σ from the heads'; {left_out} not logged)"
                    );
                }
            }
            Ok(_) => {}
            Err(e) => tracing::debug!("vehicle yaw rate not fused: {e}"),
        }
    }

    /// Measurements the heads other than head 0 have had accepted by their trackers.
    pub(crate) fn other_measurements(&self) -> u64 {
        self.lanes
            .iter()
            .filter_map(|l| l.tracker.as_ref())
            .map(|t| t.counters.measurements)
            .sum()
    }

    /// Sequence gaps of the heads other than head 0.
    pub(crate) fn other_gaps(&self) -> u32 {
        self.lanes
            .iter()
            .filter_map(|l| l.tracker.as_ref())
            .fold(0u32, |a, t| a.saturating_add(t.counters.sequence_gaps))
    }

    /// Per head, in `[[heads]]` order: its name and its state and counters in the
    /// rigid-body filter at `now` (`tldv ctl status`).
    pub(crate) fn reports(&self, now: Instant) -> Vec<(&str, crate::fusion::HeadReport)> {
        let t = self.t_ns(now);
        self.lanes
            .iter()
            .enumerate()
            .filter_map(|(i, l)| Some((l.name.as_str(), self.filter.head_report(i, t)?)))
            .collect()
    }

    fn t_ns(&self, now: Instant) -> u64 {
        now.saturating_duration_since(self.start).as_nanos() as u64
    }

    /// Head `m.head` ≥ 1's measurement with its head time made continuous by that head's
    /// own tracker (`Tracker::rebase`); `None` while its time cannot be known, or for a head
    /// this stage does not have.
    pub(crate) fn rebase(&mut self, m: &Measurement, now: Instant) -> Option<Measurement> {
        self.lane_tracker(m.head)?.rebase(m, now)
    }

    /// A measurement of head `m.head` ≥ 1, rebased ([`FusedStage::rebase`]), arrived at
    /// `now`: through its own tracker, then into the filter. `Err` for a measurement its
    /// solver refused (counted as malformed).
    pub(crate) fn on_rebased(
        &mut self,
        m: &Measurement,
        now: Instant,
    ) -> Result<(), crate::physics::solve::SolveError> {
        let Some(tracker) = self.lane_tracker(m.head) else {
            return Ok(());
        };
        tracker.update(m, now)?;
        let input = tracker.fusion_input();
        let at = tracker.measured_at(m.head_time_ns, now);
        self.fuse(usize::from(m.head), input, at, now);
        Ok(())
    }

    fn lane_tracker(&mut self, head: u8) -> Option<&mut Tracker> {
        self.lanes.get_mut(usize::from(head))?.tracker.as_mut()
    }

    /// Fold head `head`'s newest velocity (head axes, with covariance), taken at `at` on
    /// the local clock (its head time through the head clock), in; `now` is its arrival.
    pub(crate) fn fuse(
        &mut self,
        head: usize,
        input: Option<(Vector3<f64>, nalgebra::Matrix3<f64>)>,
        at: Instant,
        now: Instant,
    ) {
        let Some((v, cov)) = input else { return };
        let Some(lane) = self.lanes.get(head) else {
            return;
        };
        let r = lane.mounting.rotation();
        let z = r * v;
        let c = r * cov * r.transpose();
        let c = (c + c.transpose()) * 0.5;
        let t = self.t_ns(at);
        match self.filter.update(head, t, z, c) {
            Ok(crate::fusion::Verdict::Accepted { .. }) => {}
            Ok(crate::fusion::Verdict::Rejected { distance }) => {
                if let Some(left_out) = self.rejected_log.allow(now) {
                    tracing::warn!(
                        "head {}: velocity rejected by the rigid-body check ({distance:.1} σ \
                         from the others' solution; {left_out} not logged)",
                        lane.name
                    );
                }
            }
            Err(e) => {
                if let Some(left_out) = self.rejected_log.allow(now) {
                    tracing::warn!("head {}: {e} ({left_out} not logged)", lane.name);
                }
            }
        }
    }

    /// Overwrite the body-level signals of `s` from the fused state at `now`; `head0` is
    /// head 0's own velocity (head axes), as the core's tracker gave it for this instant.
    pub(crate) fn apply(
        &mut self,
        now: Instant,
        head0: crate::signals::VelocitySignals,
        s: &mut GatewaySignals,
    ) {
        // The vehicle stage has just put its yaw rate in `s`: fold it in before reading.
        self.fuse_vehicle_yaw(now, s.yaw_rate.dps, s.yaw_rate.age_ms);
        let t = self.t_ns(now);
        let out = self.filter.velocity_at(t, &self.output_point);
        let get =
            |p: &Option<PointVelocity>, j: usize| p.as_ref().filter(|p| p.valid[j]).map(|p| p.v[j]);
        s.velocity.vx = get(&out, 0);
        s.velocity.vy = get(&out, 1);
        s.velocity.vz = get(&out, 2);
        s.velocity.vz_assumed = false;
        let sig = |j: usize| out.as_ref().filter(|p| p.valid[j]).map(|p| p.sigma(j));
        s.quality.sigma_vx = sig(0);
        s.quality.sigma_vy = sig(1);
        s.quality.sigma_vz = sig(2);
        let speed = s.velocity.vx.zip(s.velocity.vy).map(|(x, y)| x.hypot(y));
        match speed {
            Some(v) if v >= self.slip_on_mps => self.slip_enabled = true,
            Some(v) if v < self.slip_off_mps => self.slip_enabled = false,
            None => self.slip_enabled = false,
            _ => {}
        }
        s.angles.speed_mps = speed;
        s.angles.slip_deg = s
            .velocity
            .vx
            .zip(s.velocity.vy)
            .filter(|_| self.slip_enabled)
            .map(|(x, y)| y.atan2(x).to_degrees());
        s.angles.pitch_deg = s
            .velocity
            .vx
            .zip(s.velocity.vz)
            .filter(|(x, _)| self.slip_enabled && *x != 0.0)
            .map(|(x, z)| (z / x).atan().to_degrees());
        // Reference points from the body state.
        s.ref_points.count = self.points.len().min(MAX_REFERENCE_POINTS);
        for (i, p) in self.points.iter().take(MAX_REFERENCE_POINTS).enumerate() {
            let pv = self.filter.velocity_at(t, &p.position());
            let vx = get(&pv, 0);
            let vy = get(&pv, 1);
            let slip = vx
                .zip(vy)
                .filter(|_| self.slip_enabled)
                .map(|(x, y)| y.atan2(x).to_degrees());
            s.ref_points.points[i] = PointOutput {
                vx,
                vy,
                slip_deg: slip,
            };
        }
        // The yaw rate.
        match self.filter.yaw_rate(t) {
            Some(y) if y.valid => {
                s.yaw_rate.dps = Some(y.value_radps.to_degrees());
                s.yaw_rate.sigma_dps = Some(y.sigma_radps.to_degrees());
                s.yaw_rate.state = 0;
            }
            _ => {
                s.yaw_rate.dps = None;
                s.yaw_rate.sigma_dps = None;
                s.yaw_rate.state = crate::vehicle::YawRateFault::NoData.code();
            }
        }
        s.yaw_rate.age_ms = self
            .filter
            .last_update_ns()
            .map(|u| t.saturating_sub(u) as f64 / 1e6);
        // Each head.
        s.heads.count = self.lanes.len().min(MAX_BUS_HEADS);
        let mut all_ok = true;
        for (i, lane) in self.lanes.iter().take(MAX_BUS_HEADS).enumerate() {
            let own = match &lane.tracker {
                Some(tracker) => {
                    let mut own = GatewaySignals::default();
                    tracker.signals(now, &mut own);
                    own.velocity
                }
                None => head0,
            };
            let hv = [own.vx, own.vy, own.vz];
            let v = match hv {
                [Some(x), Some(y), z] => {
                    let r = lane.mounting.rotation();
                    let w = r * Vector3::new(x, y, z.unwrap_or(0.0));
                    [Some(w.x), Some(w.y), z.map(|_| w.z)]
                }
                _ => [None; 3],
            };
            let status = self
                .filter
                .head_report(i, t)
                .map_or(HeadStatus::Stale, |r| r.status);
            all_ok &= status == HeadStatus::Ok;
            s.heads.heads[i] = HeadOutput {
                v,
                state: match status {
                    HeadStatus::Ok => 0,
                    HeadStatus::Stale => 1,
                    HeadStatus::Disagreeing => 2,
                },
            };
        }
        let any_ok = s.heads.heads[..s.heads.count].iter().any(|h| h.state == 0);
        s.quality.state = if self.filter.last_update_ns().is_none() {
            SensorState::Init
        } else if !any_ok {
            SensorState::NoSignal
        } else if all_ok && s.quality.state == SensorState::Ok && s.velocity.vx.is_some() {
            SensorState::Ok
        } else {
            SensorState::Degraded
        };
    }
}
