//! Reference points: the velocity and slip angle at chosen points of the rigid vehicle body.
//!
//! From the head's velocity `v_H` in vehicle axes and the yaw rate `ω` (about +Z), the
//! velocity at point P is `v_P = v_H + ω × (r_P − r_H)`, i.e. `vx_P = vx_H − ω·Δy`,
//! `vy_P = vy_H + ω·Δx` (only the yaw rate is known, so roll and pitch rates are taken as
//! zero). A point with a lever arm (Δx or Δy ≠ 0) needs a valid yaw rate; a point straight
//! above or below the head does not. Config form (up to [`MAX_REFERENCE_POINTS`], sent in
//! this order):
//!
//! ```toml
//! [[reference_points]]
//! name = "rear_axle"
//! position_m = [0.0, 0.0, 0.0]
//! ```

use super::mounting::check_position;
use super::VehicleError;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Most reference points (OxTS and ADMA offer 8).
pub const MAX_REFERENCE_POINTS: usize = 8;

/// Longest reference-point name, bytes.
pub(crate) const MAX_NAME_LEN: usize = 32;

/// One `[[reference_points]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferencePointConfig {
    /// Name (unique, ASCII letters, digits, `_` and `-`).
    pub name: String,
    /// Position in the vehicle frame (m): forward, right, down from the vehicle origin.
    pub position_m: [f64; 3],
}

/// A validated reference point.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferencePoint {
    name: String,
    position: Vector3<f64>,
}

impl ReferencePoint {
    /// The point's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Position in the vehicle frame, m.
    pub fn position(&self) -> Vector3<f64> {
        self.position
    }
}

/// Validate `[[reference_points]]`: at most [`MAX_REFERENCE_POINTS`], unique plain names,
/// finite positions. Errors name the key, e.g. `reference_points[2].name`.
pub fn build_points(cfgs: &[ReferencePointConfig]) -> Result<Vec<ReferencePoint>, VehicleError> {
    if cfgs.len() > MAX_REFERENCE_POINTS {
        return Err(VehicleError::Invalid {
            key: "reference_points".into(),
            why: format!(
                "has {} entries; at most {MAX_REFERENCE_POINTS} are sent",
                cfgs.len()
            ),
        });
    }
    let mut out: Vec<ReferencePoint> = Vec::with_capacity(cfgs.len());
    for (i, c) in cfgs.iter().enumerate() {
        let key = |k: &str| format!("reference_points[{i}].{k}");
        let plain = c
            .name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if c.name.is_empty() || c.name.len() > MAX_NAME_LEN || !plain {
            return Err(VehicleError::Invalid {
                key: key("name"),
                why: format!(
                    "= {:?} must be 1..={MAX_NAME_LEN} ASCII letters, digits, `_` or `-`",
                    c.name
                ),
            });
        }
        if out.iter().any(|p| p.name == c.name) {
            return Err(VehicleError::Invalid {
                key: key("name"),
                why: format!("= {:?} is used twice", c.name),
            });
        }
        out.push(ReferencePoint {
            name: c.name.clone(),
            position: check_position(&key("position_m"), c.position_m)?,
        });
    }
    Ok(out)
}

/// What is sent for one reference point (`TLDV_RefPoint`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointOutput {
    /// Longitudinal velocity at the point, vehicle axes, m/s.
    pub vx: Option<f64>,
    /// Lateral velocity at the point, vehicle axes, m/s.
    pub vy: Option<f64>,
    /// Slip angle `atan2(vy, vx)` at the point, degrees (gated at low speed).
    pub slip_deg: Option<f64>,
}

impl PointOutput {
    /// `RefValid`: both velocity components are available.
    pub fn valid(&self) -> bool {
        self.vx.is_some() && self.vy.is_some()
    }
}

/// Velocity at a point with lever arm `d = r_P − r_H` from the head, given the head's
/// (vx, vy) in vehicle axes and the yaw rate (rad/s). `None` where an input it needs is
/// missing: the yaw rate is needed only when `d` has an x or y component.
pub(crate) fn point_velocity(
    head: [Option<f64>; 2],
    yaw_rate_rad_s: Option<f64>,
    d: &Vector3<f64>,
) -> [Option<f64>; 2] {
    let lever = |coef: f64| -> Option<f64> {
        if coef == 0.0 {
            Some(0.0)
        } else {
            yaw_rate_rad_s.map(|w| w * coef)
        }
    };
    [
        head[0].zip(lever(-d.y)).map(|(v, l)| v + l),
        head[1].zip(lever(d.x)).map(|(v, l)| v + l),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cfg(name: &str, p: [f64; 3]) -> ReferencePointConfig {
        ReferencePointConfig {
            name: name.into(),
            position_m: p,
        }
    }

    #[test]
    fn builds_in_order() {
        let pts = build_points(&[cfg("rear_axle", [0.0; 3]), cfg("cog", [1.3, 0.0, 0.0])]).unwrap();
        assert_eq!(pts[0].name(), "rear_axle");
        assert_eq!(pts[1].position(), Vector3::new(1.3, 0.0, 0.0));
    }

    #[test]
    fn rejects_too_many_duplicates_bad_names_and_positions() {
        let nine: Vec<_> = (0..9).map(|i| cfg(&format!("p{i}"), [0.0; 3])).collect();
        let e = build_points(&nine).unwrap_err().to_string();
        assert!(
            e.contains("reference_points") && e.contains("at most 8"),
            "{e}"
        );
        let e = build_points(&[cfg("a", [0.0; 3]), cfg("a", [1.0; 3])])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("reference_points[1].name") && e.contains("twice"),
            "{e}"
        );
        for bad in ["", "rear axle", "x;y", &"n".repeat(33)] {
            let e = build_points(&[cfg(bad, [0.0; 3])]).unwrap_err().to_string();
            assert!(e.contains("reference_points[0].name"), "{e}");
        }
        let e = build_points(&[cfg("a", [0.0, f64::NAN, 0.0])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("reference_points[0].position_m"), "{e}");
    }

    #[test]
    fn lever_arm_needs_the_yaw_rate() {
        let head = [Some(20.0), Some(0.5)];
        let d = Vector3::new(-1.6, 0.5, 0.0);
        assert_eq!(point_velocity(head, None, &d), [None, None]);
        // Only Δx ≠ 0: vx needs no yaw rate, vy does.
        let d = Vector3::new(-1.6, 0.0, 0.3);
        assert_eq!(point_velocity(head, None, &d), [Some(20.0), None]);
        // Straight below the head: nothing needs the yaw rate.
        let d = Vector3::new(0.0, 0.0, 0.4);
        assert_eq!(point_velocity(head, None, &d), [Some(20.0), Some(0.5)]);
    }

    #[test]
    fn rear_axle_in_a_steady_turn() {
        // Head 1.6 m ahead of the rear axle at 12°/s, 20 m/s: the head sees
        // vy = 1.6 m × 0.209 rad/s = 0.335 m/s that the rear axle does not (the issue's
        // example). Exact to rounding (1e-12 m/s).
        let w = 12f64.to_radians();
        let head = [Some(20.0), Some(1.6 * w)];
        let [vx, vy] = point_velocity(head, Some(w), &Vector3::new(-1.6, 0.0, 0.0));
        assert_eq!(vx, Some(20.0));
        assert!(vy.unwrap().abs() < 1e-12);
        assert!((1.6 * w - 0.335).abs() < 0.001);
    }

    proptest! {
        // Rigid body: going head → P → Q equals going head → Q (1e-9 m/s: sums of products
        // of values up to 50 × 20).
        #[test]
        fn transport_composes(vx in -50.0f64..50.0, vy in -50.0f64..50.0, w in -2.0f64..2.0,
                              px in -10.0f64..10.0, py in -10.0f64..10.0,
                              qx in -10.0f64..10.0, qy in -10.0f64..10.0) {
            let p = Vector3::new(px, py, 0.0);
            let q = Vector3::new(qx, qy, 0.0);
            let at_p = point_velocity([Some(vx), Some(vy)], Some(w), &p);
            let at_q = point_velocity([Some(vx), Some(vy)], Some(w), &q);
            let via_p = point_velocity(at_p, Some(w), &(q - p));
            for k in 0..2 {
                prop_assert!((via_p[k].unwrap() - at_q[k].unwrap()).abs() < 1e-9);
            }
        }
    }
}
