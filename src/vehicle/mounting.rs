//! The head's mounting on the vehicle: its position (the lever arm) and its orientation.
//!
//! Convention (SAE J670, X forward, Y right, Z down): `v_vehicle = R · v_head` with
//! `R = Rz(yaw) · Ry(pitch) · Rx(roll)`. Positive yaw turns the head's X axis to the right,
//! positive pitch raises its nose, positive roll lowers its right side. Config form:
//!
//! ```toml
//! [mounting]
//! position_m = [1.6, -0.5, 0.4]  # head in the vehicle frame, m
//! yaw_deg = 0.0
//! pitch_deg = 0.0
//! roll_deg = 0.0
//! ```

use super::VehicleError;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Largest accepted |coordinate| of a position in the vehicle frame, m.
pub const MAX_POSITION_M: f64 = 100.0;

/// Largest accepted |yaw| and |roll| of a mounting, degrees.
pub(crate) const MAX_YAW_ROLL_DEG: f64 = 180.0;

/// Largest accepted |pitch| of a mounting (exclusive), degrees: ±90° is gimbal lock.
pub(crate) const MAX_PITCH_DEG: f64 = 90.0;

/// The `[mounting]` table (of a gateway config or of a scenario).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountingConfig {
    /// Head position in the vehicle frame (m): forward, right, down from the vehicle origin.
    pub position_m: [f64; 3],
    /// Head yaw on the vehicle, degrees (positive: head X turned right).
    pub yaw_deg: f64,
    /// Head pitch on the vehicle, degrees (positive: nose up).
    pub pitch_deg: f64,
    /// Head roll on the vehicle, degrees (positive: right side down).
    pub roll_deg: f64,
}

impl MountingConfig {
    /// Validate and build; `table` names the TOML table in errors (e.g. `mounting`).
    pub fn build(&self, table: &str) -> Result<Mounting, VehicleError> {
        let position = check_position(&format!("{table}.position_m"), self.position_m)?;
        let angle = |key: &str, v: f64, limit: f64, inclusive: bool| {
            let ok = v.is_finite() && (v.abs() < limit || (inclusive && v.abs() == limit));
            if ok {
                Ok(v.to_radians())
            } else {
                Err(VehicleError::Invalid {
                    key: format!("{table}.{key}"),
                    why: format!(
                        "= {v} must be a finite angle within ±{limit}°{}",
                        if inclusive { "" } else { " (exclusive)" }
                    ),
                })
            }
        };
        Ok(Mounting::new(
            position,
            angle("yaw_deg", self.yaw_deg, MAX_YAW_ROLL_DEG, true)?,
            angle("pitch_deg", self.pitch_deg, MAX_PITCH_DEG, false)?,
            angle("roll_deg", self.roll_deg, MAX_YAW_ROLL_DEG, true)?,
        ))
    }
}

/// Check a position in the vehicle frame: finite, within ±[`MAX_POSITION_M`].
pub(crate) fn check_position(key: &str, p: [f64; 3]) -> Result<Vector3<f64>, VehicleError> {
    if let Some(v) = p
        .iter()
        .find(|v| !v.is_finite() || v.abs() > MAX_POSITION_M)
    {
        return Err(VehicleError::Invalid {
            key: key.to_string(),
            why: format!(
                "has {v}; each coordinate must be a finite number within ±{MAX_POSITION_M} m"
            ),
        });
    }
    Ok(Vector3::from(p))
}

/// `Rz(yaw) · Ry(pitch) · Rx(roll)`, angles in radians.
pub(crate) fn rotation_zyx(yaw_rad: f64, pitch_rad: f64, roll_rad: f64) -> Matrix3<f64> {
    let (sy, cy) = yaw_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let (sr, cr) = roll_rad.sin_cos();
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    rz * ry * rx
}

/// A validated mounting: head position and the rotation head → vehicle axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mounting {
    position: Vector3<f64>,
    angles_rad: [f64; 3],
    rotation: Matrix3<f64>,
}

impl Default for Mounting {
    /// The head at the vehicle origin, aligned with the vehicle axes.
    fn default() -> Self {
        Mounting::new(Vector3::zeros(), 0.0, 0.0, 0.0)
    }
}

impl Mounting {
    /// A mounting at `position` (m, vehicle frame) turned by yaw, pitch, roll (radians).
    pub fn new(position: Vector3<f64>, yaw_rad: f64, pitch_rad: f64, roll_rad: f64) -> Self {
        Mounting {
            position,
            angles_rad: [yaw_rad, pitch_rad, roll_rad],
            rotation: rotation_zyx(yaw_rad, pitch_rad, roll_rad),
        }
    }

    /// Head position in the vehicle frame, m.
    pub fn position(&self) -> Vector3<f64> {
        self.position
    }

    /// (yaw, pitch, roll) in radians.
    pub(crate) fn angles_rad(&self) -> [f64; 3] {
        self.angles_rad
    }

    /// `R`: head axes → vehicle axes.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// Whether the head axes are the vehicle axes (all angles exactly zero).
    pub(crate) fn is_aligned(&self) -> bool {
        self.angles_rad == [0.0; 3]
    }

    /// `R · v_head`: a vector in head axes expressed in vehicle axes.
    pub(crate) fn to_vehicle(self, v_head: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * v_head
    }

    /// `Rᵀ · v_vehicle`: a vector in vehicle axes expressed in head axes.
    pub fn to_head(self, v_vehicle: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * v_vehicle
    }

    /// Which head-axis components vehicle-axis component `axis` (0 x, 1 y, 2 z) depends
    /// on: those with a non-zero coefficient in row `axis` of `R`.
    pub(crate) fn depends_on(&self, axis: usize) -> [bool; 3] {
        let r = self.rotation.row(axis.min(2));
        [r[0] != 0.0, r[1] != 0.0, r[2] != 0.0]
    }
}

/// `ω × r` for a yaw rate `ω` (rad/s) about +Z (down): `(−ω r_y, ω r_x, 0)`.
pub(crate) fn yaw_lever(yaw_rate_rad_s: f64, r: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-yaw_rate_rad_s * r.y, yaw_rate_rad_s * r.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    // Rotations are exact up to a few ulps of the entries (|entry| ≤ 1): 1e-12 is generous.
    const EPS: f64 = 1e-12;

    #[test]
    fn positive_yaw_turns_head_x_to_the_right() {
        let m = Mounting::new(Vector3::zeros(), 10f64.to_radians(), 0.0, 0.0);
        let x = m.to_vehicle(&Vector3::x());
        assert!(
            x.y > 0.0,
            "head X in vehicle axes {x:?} should point right (+Y)"
        );
        assert!((x.y - 10f64.to_radians().sin()).abs() < EPS);
    }

    #[test]
    fn positive_pitch_raises_the_nose() {
        let m = Mounting::new(Vector3::zeros(), 0.0, 5f64.to_radians(), 0.0);
        let x = m.to_vehicle(&Vector3::x());
        // Z is down: nose up is a negative Z component.
        assert!(x.z < 0.0, "head X {x:?} should point up (−Z)");
    }

    #[test]
    fn positive_roll_lowers_the_right_side() {
        let m = Mounting::new(Vector3::zeros(), 0.0, 0.0, 5f64.to_radians());
        let y = m.to_vehicle(&Vector3::y());
        assert!(y.z > 0.0, "head Y {y:?} should point down (+Z)");
    }

    #[test]
    fn rotation_order_is_z_then_y_then_x() {
        let (y, p, r) = (0.3, -0.2, 0.1);
        let m = Mounting::new(Vector3::zeros(), y, p, r);
        let expect = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), y)
            * nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), p)
            * nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), r);
        assert!((m.rotation() - expect.matrix()).abs().max() < EPS);
    }

    #[test]
    fn yaw_lever_points_the_front_right_in_a_right_turn() {
        // Turning right (ω > 0): a point ahead of the origin moves to the right.
        let v = yaw_lever(0.2, &Vector3::new(2.0, 0.0, 0.0));
        assert!((v - Vector3::new(0.0, 0.4, 0.0)).norm() < EPS);
        // A point on the right side moves backwards relative to the origin.
        let v = yaw_lever(0.2, &Vector3::new(0.0, 1.0, 0.0));
        assert!((v - Vector3::new(-0.2, 0.0, 0.0)).norm() < EPS);
    }

    #[test]
    fn aligned_mounting_depends_on_its_own_axis_only() {
        let m = Mounting::default();
        assert!(m.is_aligned());
        assert_eq!(m.depends_on(0), [true, false, false]);
        assert_eq!(m.depends_on(2), [false, false, true]);
        let m = Mounting::new(Vector3::zeros(), 0.02, 0.0, 0.0);
        assert_eq!(
            m.depends_on(0),
            [true, true, false],
            "yaw mixes x and y only"
        );
    }

    #[test]
    fn config_rejects_bad_values_naming_the_key() {
        let bad = [
            (
                MountingConfig {
                    pitch_deg: 90.0,
                    ..Default::default()
                },
                "mounting.pitch_deg",
            ),
            (
                MountingConfig {
                    yaw_deg: f64::NAN,
                    ..Default::default()
                },
                "mounting.yaw_deg",
            ),
            (
                MountingConfig {
                    roll_deg: 181.0,
                    ..Default::default()
                },
                "mounting.roll_deg",
            ),
            (
                MountingConfig {
                    position_m: [0.0, f64::INFINITY, 0.0],
                    ..Default::default()
                },
                "mounting.position_m",
            ),
            (
                MountingConfig {
                    position_m: [101.0, 0.0, 0.0],
                    ..Default::default()
                },
                "mounting.position_m",
            ),
        ];
        for (cfg, key) in bad {
            let e = cfg.build("mounting").unwrap_err();
            assert!(e.to_string().contains(key), "{e} should name {key}");
        }
    }

    proptest! {
        // R is orthonormal: to_head undoes to_vehicle and lengths are kept (1e-9 relative:
        // a few ulps of 3×3 products of values up to 1e3).
        #[test]
        fn rotation_is_orthonormal(y in -3.1f64..3.1, p in -1.5f64..1.5, r in -3.1f64..3.1,
                                   vx in -1e3f64..1e3, vy in -1e3f64..1e3, vz in -1e3f64..1e3) {
            let m = Mounting::new(Vector3::zeros(), y, p, r);
            let v = Vector3::new(vx, vy, vz);
            let back = m.to_head(&m.to_vehicle(&v));
            prop_assert!((back - v).norm() <= 1e-9 * (1.0 + v.norm()));
            prop_assert!((m.to_vehicle(&v).norm() - v.norm()).abs() <= 1e-9 * (1.0 + v.norm()));
            prop_assert!((m.rotation().determinant() - 1.0).abs() < 1e-12);
        }

        // Rigid body: v_P − v_Q = ω × (r_P − r_Q) is perpendicular to the lever arm in the
        // XY plane (1e-9: products of values up to 10 × 10).
        #[test]
        fn yaw_lever_is_perpendicular(w in -2.0f64..2.0, x in -10.0f64..10.0, y in -10.0f64..10.0) {
            let r = Vector3::new(x, y, 0.0);
            let v = yaw_lever(w, &r);
            prop_assert!(v.dot(&r).abs() < 1e-9);
            prop_assert!((v.norm() - w.abs() * r.norm()).abs() < 1e-9);
        }
    }
}
