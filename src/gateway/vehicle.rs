//! The vehicle stage in the core: after the tracker (and its filter) has produced the head's
//! signals, rotate them into vehicle axes and add the reference points and the yaw rate.
//!
//! `TLDV_Velocity` gets `R · v_head`; `TLDV_Angles` slip `atan2(vy, vx)`, pitch
//! `atan(vz / vx)` and speed `hypot(vx, vy)` of the rotated velocity (with the tracker's
//! speed gate); the σ of `TLDV_Quality` page 1 become `sqrt(Σ_j R_ij² σ_j²)` (the tracker
//! gives no correlations). `TLDV_Distance` stays along the head's X (it differs by
//! `1 − cos(yaw)·cos(pitch)`: 3e-4 at 1.3°/0.8°). With an aligned mounting every head-level
//! value passes unchanged.
//!
//! Clock: the yaw rate is kept on the head clock. At the first measurement the stage learns
//! the offset between the core's `Instant`s and head time; live CAN frames are stamped with
//! their arrival `Instant` through the same offset, offline feeds (log, sim) are read up to
//! the head time of each send instant.

use crate::gateway::vehicle_feed::{VehicleInput, VehicleInputError};
use crate::signals::GatewaySignals;
use crate::vehicle::{AxisVelocity, VehicleError, VehicleStage, YawRateStatus};
use embedded_can::Frame;
use std::time::Instant;

/// Mounting, reference points and the yaw rate, as the core runs them.
#[derive(Debug)]
pub struct VehicleCore {
    stage: VehicleStage,
    input: VehicleInput,
    start: Instant,
    /// Head time (ns) at `start`, once known.
    offset: Option<i128>,
    /// First feed error (reported once; the yaw rate then goes stale).
    failed: bool,
}

impl VehicleCore {
    /// A stage whose clock starts at `start` (the core's schedule start).
    pub fn new(stage: VehicleStage, input: VehicleInput, start: Instant) -> Self {
        VehicleCore {
            stage,
            input,
            start,
            offset: None,
            failed: false,
        }
    }

    /// Turn the head to a calibrated yaw and pitch at once.
    pub(crate) fn set_angles(&mut self, yaw_rad: f64, pitch_rad: f64) {
        self.stage.set_angles(yaw_rad, pitch_rad);
    }

    /// The head's yaw and pitch on the vehicle, degrees.
    pub(crate) fn angles_deg(&self) -> (f64, f64) {
        let a = self.stage.mounting().angles_rad();
        (a[0].to_degrees(), a[1].to_degrees())
    }

    /// The yaw rate in use at head time `head_ns`, for the calibration.
    pub(crate) fn calibration_yaw(&self, head_ns: u64) -> crate::vehicle::CalibrationYaw {
        if self.input.is_configured() {
            self.input.status(head_ns).rad_s().map_or(
                crate::vehicle::CalibrationYaw::Missing,
                crate::vehicle::CalibrationYaw::Valid,
            )
        } else {
            crate::vehicle::CalibrationYaw::NotConfigured
        }
    }

    /// The yaw-rate input (e.g. to learn the CAN interface to read).
    pub fn input(&self) -> &VehicleInput {
        &self.input
    }

    fn since_start_ns(&self, t: Instant) -> i128 {
        t.saturating_duration_since(self.start).as_nanos() as i128
    }

    fn head_ns(&self, t: Instant) -> u64 {
        let h = self.since_start_ns(t) + self.offset.unwrap_or(0);
        u64::try_from(h.max(0)).unwrap_or(0)
    }

    /// A measurement with head time `head_time_ns` arrived at `now`.
    pub fn on_measurement(&mut self, head_time_ns: u64, now: Instant) {
        if self.offset.is_none() {
            let offset = i128::from(head_time_ns) - self.since_start_ns(now);
            self.offset = Some(offset);
            // A vehicle frame before this was stamped without the offset (a yaw rate seen as
            // hours old at the next send, or one a later frame could not replace).
            self.input.shift_live(offset);
        }
    }

    /// A frame from a live vehicle bus, received at `at`.
    pub fn on_frame(&mut self, frame: &impl Frame, at: Instant) -> Result<bool, VehicleError> {
        let t = self.head_ns(at);
        self.input.on_frame(t, frame)
    }

    /// Read the offline feed up to head time `head_now` (once it failed, never again: the
    /// signals then go stale).
    fn advance(&mut self, head_now: u64) -> Result<(), VehicleInputError> {
        if self.failed {
            return Ok(());
        }
        self.input
            .advance_to(head_now)
            .inspect_err(|_| self.failed = true)
    }

    /// The coarse speed (m/s) at the head time of a measurement, `head_time_ns`, for the
    /// alias lock: `Ok(None)` when none is configured or it is stale or invalid.
    pub fn coarse_speed(&mut self, head_time_ns: u64) -> Result<Option<f64>, VehicleInputError> {
        let result = self.advance(head_time_ns);
        let speed = self.input.speed_status(head_time_ns).value();
        result.map(|()| speed)
    }

    /// Apply the stage to the tracker's signals at send time `now`.
    pub fn apply(&mut self, now: Instant, s: &mut GatewaySignals) -> Result<(), VehicleInputError> {
        let head_now = self.head_ns(now);
        let result = self.advance(head_now);
        let yaw = self.input.status(head_now);
        let head = AxisVelocity {
            v: [s.velocity.vx, s.velocity.vy, s.velocity.vz],
            vz_assumed: s.velocity.vz_assumed,
        };
        let out = self.stage.process(&head, yaw);
        if !self.stage.mounting().is_aligned() {
            let [vx, vy, vz] = out.head.v;
            s.velocity.vx = vx;
            s.velocity.vy = vy;
            s.velocity.vz = vz;
            let gated = s.angles.slip_deg.is_some();
            s.angles.speed_mps = s.angles.speed_mps.and(vx.zip(vy).map(|(x, y)| x.hypot(y)));
            s.angles.slip_deg = vx
                .zip(vy)
                .filter(|_| gated)
                .map(|(x, y)| y.atan2(x).to_degrees());
            s.angles.pitch_deg = vx
                .zip(vz)
                .filter(|(x, _)| gated && *x != 0.0)
                .map(|(x, z)| (z / x).atan().to_degrees());
            let r = self.stage.mounting().rotation();
            let sig = [s.quality.sigma_vx, s.quality.sigma_vy, s.quality.sigma_vz];
            let rotated: [Option<f64>; 3] = std::array::from_fn(|i| {
                (0..3)
                    .try_fold(0.0, |acc, j| {
                        let c = r[(i, j)];
                        if c == 0.0 {
                            Some(acc)
                        } else {
                            sig[j].map(|sj| acc + c * c * sj * sj)
                        }
                    })
                    .map(f64::sqrt)
            });
            [s.quality.sigma_vx, s.quality.sigma_vy, s.quality.sigma_vz] = rotated;
        }
        s.ref_points.count = out.point_count;
        s.ref_points.points = out.points;
        s.yaw_rate.dps = yaw.rad_s().map(f64::to_degrees);
        s.yaw_rate.state = yaw.code();
        s.yaw_rate.age_ms = self
            .input
            .newest_time_ns()
            .filter(|_| {
                !matches!(
                    yaw,
                    YawRateStatus::Invalid(crate::vehicle::YawRateFault::NotConfigured)
                )
            })
            .map(|t| head_now.saturating_sub(t) as f64 / 1e6);
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::config::Config;
    use crate::vehicle::{Mounting, SlipGate};
    use std::time::Duration;

    /// A stage fed from a live bus (`can:vcan1`, the example vehicle DBC's yaw rate).
    fn live(start: Instant) -> VehicleCore {
        let c = Config::from_toml(
            "[vehicle]\nsource = \"can:vcan1\"\n\
             yaw_rate = { message = \"VEH_Dynamics\", signal = \"YawRate\", unit = \"deg/s\" }\n\
             timeout_ms = 100\n",
            "gw.toml",
        )
        .unwrap();
        let input = VehicleInput::new(c.vehicle_config(), &c.origin, None).unwrap();
        let gate = SlipGate {
            on_mps: 1.0,
            off_mps: 0.5,
        };
        VehicleCore::new(
            VehicleStage::new(Mounting::default(), vec![], gate),
            input,
            start,
        )
    }

    /// `VEH_Dynamics` with a yaw rate of 10.00 deg/s (raw 1000, Intel).
    fn yaw_frame() -> crate::codec::CanFrame {
        let id = crate::codec::make_id(0x130, false).unwrap();
        crate::codec::CanFrame::new_data(id, &[0xE8, 0x03, 0, 0, 0, 0, 0, 0]).unwrap()
    }

    #[test]
    fn a_yaw_rate_seen_before_the_first_measurement_is_on_the_head_clock_after_it() {
        let start = Instant::now();
        let ms = Duration::from_millis;
        let mut v = live(start);
        // The yaw rate arrives 1 ms before the first measurement, whose head time (a receive
        // time since the Unix epoch, as for a CAN head) is far from the core's start.
        assert!(v.on_frame(&yaw_frame(), start + ms(10)).unwrap());
        v.on_measurement(1_798_000_000_000_000_000, start + ms(11));
        let mut s = GatewaySignals::default();
        v.apply(start + ms(12), &mut s).unwrap();
        // Exact to the ns the Instants carry: 2 ms old, valid at 10 deg/s (DBC step 0.01).
        assert_eq!(s.yaw_rate.state, 0, "{:?}", s.yaw_rate);
        assert!((s.yaw_rate.dps.unwrap() - 10.0).abs() < 1e-9);
        assert!(
            (s.yaw_rate.age_ms.unwrap() - 2.0).abs() < 1e-6,
            "{:?}",
            s.yaw_rate
        );
        // A later frame replaces it (it is newer on the same clock), and 100 ms after the
        // last one the yaw rate is stale (state 3).
        assert!(v.on_frame(&yaw_frame(), start + ms(20)).unwrap());
        v.apply(start + ms(21), &mut s).unwrap();
        assert!(
            (s.yaw_rate.age_ms.unwrap() - 1.0).abs() < 1e-6,
            "{:?}",
            s.yaw_rate
        );
        v.apply(start + ms(121), &mut s).unwrap();
        assert_eq!(s.yaw_rate.state, 3, "{:?}", s.yaw_rate);
    }
}
