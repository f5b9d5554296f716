//! The vehicle stage of one cycle: head velocity → vehicle axes → reference points.
//!
//! Input: the (filtered) head velocity in head axes with per-component availability, and the
//! yaw rate in use. Output: the head velocity in vehicle axes (what `TLDV_Velocity` and
//! `TLDV_Angles` carry), the yaw rate, and one [`PointOutput`] per reference point. A
//! vehicle-axis component is available only if every head-axis component it mixes in is;
//! with an aligned mounting (no `[mounting]`) the head velocity passes through unchanged,
//! bit for bit. Reference-point slip angles are gated at low speed with hysteresis, like
//! the head's.

use super::mounting::Mounting;
use super::points::{point_velocity, PointOutput, ReferencePoint, MAX_REFERENCE_POINTS};
use super::yaw_rate::YawRateStatus;
use nalgebra::Vector3;

/// A velocity with per-component availability.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisVelocity {
    /// vx, vy, vz in m/s (`None`: not available).
    pub v: [Option<f64>; 3],
    /// Whether the value rests on the assumption vz = 0 in head axes (degraded beams).
    pub vz_assumed: bool,
}

/// Everything the vehicle stage produces in one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleOutput {
    /// Head velocity in vehicle axes.
    pub head: AxisVelocity,
    /// The yaw rate in use.
    pub yaw_rate: YawRateStatus,
    /// Per reference point, in config order (first `point_count` entries).
    pub points: [PointOutput; MAX_REFERENCE_POINTS],
    /// Number of reference points.
    pub point_count: usize,
}

impl VehicleOutput {
    /// The reference points' outputs.
    pub fn points(&self) -> &[PointOutput] {
        &self.points[..self.point_count]
    }
}

/// Low-speed gate of slip angles: on at or above `on`, off below `off` (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipGate {
    /// Speed at which slip becomes valid, m/s.
    pub on_mps: f64,
    /// Speed below which slip becomes invalid, m/s (≤ `on_mps`).
    pub off_mps: f64,
}

/// The stage: mounting, reference points and the slip gate state per point.
#[derive(Debug, Clone)]
pub struct VehicleStage {
    mounting: Mounting,
    points: Vec<ReferencePoint>,
    levers: Vec<Vector3<f64>>,
    gate: SlipGate,
    slip_on: [bool; MAX_REFERENCE_POINTS],
}

impl VehicleStage {
    /// A stage for `mounting` and `points` (at most [`MAX_REFERENCE_POINTS`]; extra points
    /// are ignored, [`super::build_points`] refuses them), slip gated by `gate`.
    pub fn new(mounting: Mounting, points: Vec<ReferencePoint>, gate: SlipGate) -> Self {
        let mut points = points;
        points.truncate(MAX_REFERENCE_POINTS);
        let levers = points
            .iter()
            .map(|p| p.position() - mounting.position())
            .collect();
        VehicleStage {
            mounting,
            points,
            levers,
            gate,
            slip_on: [false; MAX_REFERENCE_POINTS],
        }
    }

    /// The mounting.
    pub fn mounting(&self) -> &Mounting {
        &self.mounting
    }

    /// Turn the head to a new yaw and pitch (a calibration applied live); position and
    /// roll stay.
    pub(crate) fn set_angles(&mut self, yaw_rad: f64, pitch_rad: f64) {
        let roll = self.mounting.angles_rad()[2];
        self.mounting = Mounting::new(self.mounting.position(), yaw_rad, pitch_rad, roll);
    }

    /// The reference points.
    pub fn points(&self) -> &[ReferencePoint] {
        &self.points
    }

    /// Whether any reference point has a lever arm in the XY plane (needs the yaw rate).
    #[cfg(test)]
    pub(crate) fn needs_yaw_rate(&self) -> bool {
        self.levers.iter().any(|d| d.x != 0.0 || d.y != 0.0)
    }

    /// The head velocity in vehicle axes (unchanged when the mounting is aligned).
    pub(crate) fn to_vehicle_axes(&self, head: &AxisVelocity) -> AxisVelocity {
        if self.mounting.is_aligned() {
            return *head;
        }
        let v = Vector3::new(
            head.v[0].unwrap_or(0.0),
            head.v[1].unwrap_or(0.0),
            head.v[2].unwrap_or(0.0),
        );
        let rv = self.mounting.to_vehicle(&v);
        let mut out = AxisVelocity {
            v: [None; 3],
            vz_assumed: head.vz_assumed,
        };
        for (axis, slot) in out.v.iter_mut().enumerate() {
            let needs = self.mounting.depends_on(axis);
            let have = (0..3).all(|j| !needs[j] || head.v[j].is_some());
            *slot = have.then_some(rv[axis]);
        }
        out
    }

    /// One cycle: rotate the head velocity and move it to every reference point.
    pub fn process(&mut self, head: &AxisVelocity, yaw_rate: YawRateStatus) -> VehicleOutput {
        let vehicle = self.to_vehicle_axes(head);
        let w = yaw_rate.rad_s();
        let mut out = VehicleOutput {
            head: vehicle,
            yaw_rate,
            points: [PointOutput::default(); MAX_REFERENCE_POINTS],
            point_count: self.points.len(),
        };
        for (i, d) in self.levers.iter().enumerate() {
            let [vx, vy] = point_velocity([vehicle.v[0], vehicle.v[1]], w, d);
            let on = &mut self.slip_on[i];
            let slip_deg = match (vx, vy) {
                (Some(x), Some(y)) => {
                    let speed = x.hypot(y);
                    if speed >= self.gate.on_mps {
                        *on = true;
                    } else if speed < self.gate.off_mps {
                        *on = false;
                    }
                    on.then(|| y.atan2(x).to_degrees())
                }
                _ => {
                    *on = false;
                    None
                }
            };
            out.points[i] = PointOutput { vx, vy, slip_deg };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::yaw_rate::YawRateFault;
    use crate::vehicle::{build_points, ReferencePointConfig};
    use proptest::prelude::*;

    const GATE: SlipGate = SlipGate {
        on_mps: 1.0,
        off_mps: 0.5,
    };

    fn stage(m: Mounting, pts: &[(&str, [f64; 3])]) -> VehicleStage {
        let cfgs: Vec<_> = pts
            .iter()
            .map(|(n, p)| ReferencePointConfig {
                name: (*n).into(),
                position_m: *p,
            })
            .collect();
        VehicleStage::new(m, build_points(&cfgs).unwrap(), GATE)
    }

    fn full(v: [f64; 3]) -> AxisVelocity {
        AxisVelocity {
            v: v.map(Some),
            vz_assumed: false,
        }
    }

    #[test]
    fn aligned_mounting_passes_through_bit_for_bit() {
        let s = stage(Mounting::default(), &[]);
        let h = AxisVelocity {
            v: [Some(0.1 + 0.2), None, Some(-0.0)],
            vz_assumed: true,
        };
        assert_eq!(s.to_vehicle_axes(&h), h);
        assert!(s.to_vehicle_axes(&h).v[2].unwrap().is_sign_negative());
    }

    #[test]
    fn yawed_head_reads_no_slip_in_vehicle_axes() {
        // A head turned 1.3° right sees the straight road go 1.3° to its left.
        let yaw = 1.3f64.to_radians();
        let m = Mounting::new(Vector3::zeros(), yaw, 0.0, 0.0);
        let head = m.to_head(&Vector3::new(20.0, 0.0, 0.0));
        assert!((head.y.atan2(head.x).to_degrees() + 1.3).abs() < 1e-9);
        let s = stage(m, &[]);
        let v = s.to_vehicle_axes(&full([head.x, head.y, head.z]));
        // Rotation round trip: 1e-12 m/s at 20 m/s.
        assert!(v.v[1].unwrap().abs() < 1e-12);
        assert!((v.v[0].unwrap() - 20.0).abs() < 1e-12);
    }

    #[test]
    fn missing_vz_removes_what_pitch_mixes_it_into() {
        // Pitch alone: R = Ry mixes vz into vx and vz, never into vy.
        let m = Mounting::new(Vector3::zeros(), 0.0, 0.014, 0.0);
        let s = stage(m, &[]);
        let v = s.to_vehicle_axes(&AxisVelocity {
            v: [Some(20.0), Some(0.0), None],
            vz_assumed: false,
        });
        assert_eq!(v.v[0], None, "vx mixes in vz through the pitch");
        assert!(v.v[1].is_some(), "vy does not (no yaw, no roll)");
        assert_eq!(v.v[2], None);
    }

    #[test]
    fn no_yaw_rate_invalidates_only_points_with_a_lever_arm() {
        let m = Mounting::new(Vector3::new(1.6, -0.5, 0.4), 0.0, 0.0, 0.0);
        let mut s = stage(
            m,
            &[("rear_axle", [0.0; 3]), ("below_head", [1.6, -0.5, 0.0])],
        );
        assert!(s.needs_yaw_rate());
        let o = s.process(
            &full([20.0, 0.3, 0.0]),
            YawRateStatus::Invalid(YawRateFault::NotConfigured),
        );
        assert!(!o.points()[0].valid());
        assert_eq!(o.points()[0].slip_deg, None);
        assert!(o.points()[1].valid());
        assert_eq!(o.points()[1].vy, Some(0.3));
        assert_eq!(o.head.v[0], Some(20.0), "head-level values unaffected");
    }

    #[test]
    fn slip_gate_has_hysteresis_per_point() {
        let mut s = stage(Mounting::default(), &[("a", [0.0; 3])]);
        let mut slip = |vx: f64| {
            s.process(&full([vx, 0.0, 0.0]), YawRateStatus::Valid(0.0))
                .points[0]
                .slip_deg
                .is_some()
        };
        assert!(!slip(0.8), "below on");
        assert!(slip(1.2), "above on");
        assert!(slip(0.8), "between: stays on");
        assert!(!slip(0.4), "below off");
    }

    proptest! {
        // The sim's forward model and the stage are inverses: a head mounted anywhere at any
        // small angle (vx ≥ 5 m/s and |ω × r| ≤ 3 m/s keep every point above the slip gate),
        // reporting v_head = Rᵀ (v_O + ω × r_H), gives back v_O + ω × r_P at each
        // point (1e-9 m/s: rotations of values up to 60 m/s).
        #[test]
        fn recovers_the_rigid_body_velocity_at_every_point(
            vx in 5.0f64..60.0, vy in -5.0f64..5.0, vz in -1.0f64..1.0, w in -1.0f64..1.0,
            yaw in -0.2f64..0.2, pitch in -0.2f64..0.2, roll in -0.2f64..0.2,
            hx in -3.0f64..3.0, hy in -1.0f64..1.0, hz in -1.0f64..1.0,
            px in -3.0f64..3.0, py in -1.0f64..1.0,
        ) {
            let r_h = Vector3::new(hx, hy, hz);
            let m = Mounting::new(r_h, yaw, pitch, roll);
            let v_o = Vector3::new(vx, vy, vz);
            let lever = |r: &Vector3<f64>| Vector3::new(-w * r.y, w * r.x, 0.0);
            let head = m.to_head(&(v_o + lever(&r_h)));
            let mut s = stage(m, &[("p", [px, py, 0.0])]);
            let o = s.process(&full([head.x, head.y, head.z]), YawRateStatus::Valid(w));
            let truth = v_o + lever(&Vector3::new(px, py, 0.0));
            let p = o.points()[0];
            prop_assert!((p.vx.unwrap() - truth.x).abs() < 1e-9);
            prop_assert!((p.vy.unwrap() - truth.y).abs() < 1e-9);
            prop_assert!((p.slip_deg.unwrap() - truth.y.atan2(truth.x).to_degrees()).abs() < 1e-7);
        }
    }
}
