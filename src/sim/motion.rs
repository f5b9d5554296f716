//! Piecewise-linear motion profile: keyframes of the vehicle origin's velocity, attitude and
//! yaw rate over time.

use crate::physics::geometry::Attitude;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Largest |yaw rate| of a keyframe, deg/s.
pub(crate) const MAX_YAW_RATE_DPS: f64 = 1000.0;

/// One keyframe of the motion profile (`[[motion]]` in a scenario).
///
/// Velocities are those of the vehicle origin, in vehicle axes; with a `[mounting]` the
/// head moves at `v + ω × r_head` (see [`crate::sim`]). Between keyframes every quantity is interpolated linearly in time; before the first
/// keyframe and after the last the nearest keyframe is held.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    /// Time, seconds from the start of the scenario.
    pub t_s: f64,
    /// Forward velocity vx of the vehicle origin (vehicle X), m/s.
    pub vx_mps: f64,
    /// Lateral velocity vy of the vehicle origin (vehicle Y, right), m/s.
    #[serde(default)]
    pub vy_mps: f64,
    /// Vertical velocity vz of the vehicle origin (vehicle Z, down), m/s.
    #[serde(default)]
    pub vz_mps: f64,
    /// Bump (pitch) angle β, degrees.
    #[serde(default)]
    pub pitch_deg: f64,
    /// Shake (roll) angle φ, degrees.
    #[serde(default)]
    pub roll_deg: f64,
    /// Yaw rate about +Z (down), deg/s, positive turning right (SAE J670).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub yaw_rate_dps: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The state of motion at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// Velocity of the vehicle origin in vehicle axes (m/s).
    pub v: Vector3<f64>,
    /// Pitch (bump) β, degrees.
    pub pitch_deg: f64,
    /// Roll (shake) φ, degrees.
    pub roll_deg: f64,
    /// Yaw rate about +Z, deg/s (positive turning right).
    pub yaw_rate_dps: f64,
}

impl MotionState {
    /// The attitude in radians.
    pub fn attitude(&self) -> Attitude {
        Attitude::from_degrees(self.pitch_deg, self.roll_deg)
    }
}

/// A validated, time-ordered list of keyframes.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionProfile {
    keys: Vec<Keyframe>,
}

fn state_of(k: &Keyframe) -> MotionState {
    MotionState {
        v: Vector3::new(k.vx_mps, k.vy_mps, k.vz_mps),
        pitch_deg: k.pitch_deg,
        roll_deg: k.roll_deg,
        yaw_rate_dps: k.yaw_rate_dps,
    }
}

impl MotionProfile {
    /// Build from keyframes; `Err((index, why))` names the first bad keyframe (0-based).
    pub fn new(keys: Vec<Keyframe>) -> Result<Self, (usize, String)> {
        if keys.is_empty() {
            return Err((0, "needs at least one keyframe".into()));
        }
        for (i, k) in keys.iter().enumerate() {
            let vals = [
                ("t_s", k.t_s),
                ("vx_mps", k.vx_mps),
                ("vy_mps", k.vy_mps),
                ("vz_mps", k.vz_mps),
                ("pitch_deg", k.pitch_deg),
                ("roll_deg", k.roll_deg),
                ("yaw_rate_dps", k.yaw_rate_dps),
            ];
            if let Some((name, v)) = vals.iter().find(|(_, v)| !v.is_finite()) {
                return Err((i, format!("{name} = {v} is not a finite number")));
            }
            if k.pitch_deg.abs() >= 90.0 || k.roll_deg.abs() >= 90.0 {
                return Err((i, "pitch_deg and roll_deg must lie within ±90°".into()));
            }
            if k.yaw_rate_dps.abs() > MAX_YAW_RATE_DPS {
                return Err((
                    i,
                    format!("yaw_rate_dps must lie within ±{MAX_YAW_RATE_DPS} deg/s"),
                ));
            }
            if i > 0 && k.t_s <= keys[i - 1].t_s {
                return Err((
                    i,
                    format!(
                        "t_s = {} must be later than the previous keyframe's {}",
                        k.t_s,
                        keys[i - 1].t_s
                    ),
                ));
            }
        }
        Ok(MotionProfile { keys })
    }

    /// The keyframes.
    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keys
    }

    /// The interpolated state at time `t_s`.
    pub fn at(&self, t_s: f64) -> MotionState {
        let i = self.keys.partition_point(|k| k.t_s <= t_s);
        if i == 0 {
            return state_of(&self.keys[0]);
        }
        if i == self.keys.len() {
            return state_of(&self.keys[i - 1]);
        }
        let (a, b) = (&self.keys[i - 1], &self.keys[i]);
        let w = (t_s - a.t_s) / (b.t_s - a.t_s);
        let lerp = |x: f64, y: f64| x + w * (y - x);
        MotionState {
            v: Vector3::new(
                lerp(a.vx_mps, b.vx_mps),
                lerp(a.vy_mps, b.vy_mps),
                lerp(a.vz_mps, b.vz_mps),
            ),
            pitch_deg: lerp(a.pitch_deg, b.pitch_deg),
            roll_deg: lerp(a.roll_deg, b.roll_deg),
            yaw_rate_dps: lerp(a.yaw_rate_dps, b.yaw_rate_dps),
        }
    }
}
