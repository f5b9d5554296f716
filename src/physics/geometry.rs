//! Beam geometry of the laser head and the forward (Doppler) model.
//!
//! Owns: the body frame (X forward, Y right, Z down, origin at the centre of gravity), beam
//! unit vectors `A_i = (cos α_i cos θ_i, cos α_i sin θ_i, sin α_i)` (paper eq. 3), the Janus
//! layout (θ2 = θ, θ1 = π − θ, θ3 = −θ, all α_i = α), the attitude rotation
//! `R = R_β R_φ` (eqs. 10–12) and the forward model `f_i = (2/λ) (R A_i) · v` (eqs. 1, 13).
//!
//! A geometry is checked once when built: unit vectors must be unit, at least three beams, and
//! the beam matrix must be well conditioned enough to invert (its 2-norm condition number is
//! reported when it is not).
//!
//! Config form (TOML), the same in scenarios and in the service config:
//!
//! ```toml
//! [geometry]
//! wavelength_nm = 1550.0
//! alpha_deg = 55.0     # Janus layout ...
//! theta_deg = 45.0
//! # ... or explicit beams, any N >= 3:
//! # beams = [ { alpha_deg = 55, theta_deg = 135 }, { unit = [0.4, 0.4, 0.82] }, ... ]
//! ```

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Largest accepted 2-norm condition number of the beam matrix.
pub(crate) const MAX_CONDITION_NUMBER: f64 = 1.0e6;

/// How far a given "unit" vector's norm may stray from 1.
pub(crate) const UNIT_TOLERANCE: f64 = 1.0e-6;

/// Errors in building a geometry.
#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    /// Fewer than three beams cannot determine a 3-D velocity.
    #[error("need at least 3 beams to solve for a 3-D velocity, got {0}")]
    TooFewBeams(usize),
    /// A beam given as a vector is not of unit length.
    #[error("beam {beam} is not a unit vector: |A| = {norm} (expected 1 ± {UNIT_TOLERANCE})")]
    NotUnit {
        /// 1-based beam number.
        beam: usize,
        /// Its norm.
        norm: f64,
    },
    /// Beams are (nearly) coplanar, so velocity is not determined.
    #[error(
        "beam directions are coplanar or ill-conditioned: condition number {condition:.3e} \
         exceeds {MAX_CONDITION_NUMBER:.0e}"
    )]
    IllConditioned {
        /// 2-norm condition number of the beam matrix (infinite when singular).
        condition: f64,
    },
    /// A parameter is NaN, infinite or outside its physical range.
    #[error("{name} = {value} is invalid: {why}")]
    BadParameter {
        /// The parameter's name as in the config.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is accepted.
        why: &'static str,
    },
    /// A beam entry of the config gives neither angles nor a vector, or both.
    #[error(
        "beam {beam}: give either `alpha_deg` and `theta_deg`, or `unit`, not both or neither"
    )]
    AmbiguousBeam {
        /// 1-based beam number.
        beam: usize,
    },
}

/// Vehicle attitude relative to the level road: bump (pitch) β about Y, shake (roll) φ about X.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Attitude {
    /// Bump (pitch) angle β in radians (paper's β).
    pub pitch_rad: f64,
    /// Shake (roll) angle φ in radians (paper's φ).
    pub roll_rad: f64,
}

impl Attitude {
    /// Level attitude (β = φ = 0).
    pub const LEVEL: Attitude = Attitude {
        pitch_rad: 0.0,
        roll_rad: 0.0,
    };

    /// Attitude from degrees.
    pub fn from_degrees(pitch_deg: f64, roll_deg: f64) -> Self {
        Attitude {
            pitch_rad: pitch_deg.to_radians(),
            roll_rad: roll_deg.to_radians(),
        }
    }

    /// `R_β` of eq. 10 (rotation about Y).
    pub(crate) fn r_pitch(&self) -> Matrix3<f64> {
        let (s, c) = self.pitch_rad.sin_cos();
        Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
    }

    /// `R_φ` of eq. 11 (rotation about X).
    pub(crate) fn r_roll(&self) -> Matrix3<f64> {
        let (s, c) = self.roll_rad.sin_cos();
        Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    }

    /// `R = R_β R_φ` of eq. 12, applied to beam vectors (eq. 13).
    pub fn rotation(&self) -> Matrix3<f64> {
        self.r_pitch() * self.r_roll()
    }
}

/// A validated set of N ≥ 3 beams with the laser wavelength.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    wavelength_m: f64,
    beams: Vec<Vector3<f64>>,
    /// N×3 matrix whose rows are the beam unit vectors.
    matrix: DMatrix<f64>,
    /// 3×N pseudo-inverse of `matrix` (the exact inverse when N = 3).
    pinv: DMatrix<f64>,
    condition: f64,
    /// `Some((alpha, theta))` when built by [`Geometry::janus`].
    janus: Option<(f64, f64)>,
}

/// Unit vector of a beam with elevation `alpha` (below the horizontal) and azimuth `theta`.
pub(crate) fn beam_vector(alpha_rad: f64, theta_rad: f64) -> Vector3<f64> {
    let (sa, ca) = alpha_rad.sin_cos();
    let (st, ct) = theta_rad.sin_cos();
    Vector3::new(ca * ct, ca * st, sa)
}

fn check_finite(name: &'static str, value: f64) -> Result<f64, GeometryError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(GeometryError::BadParameter {
            name,
            value,
            why: "must be a finite number",
        })
    }
}

fn check_wavelength(wavelength_m: f64) -> Result<f64, GeometryError> {
    check_finite("wavelength", wavelength_m)?;
    if wavelength_m <= 0.0 || wavelength_m > 1.0e-3 {
        return Err(GeometryError::BadParameter {
            name: "wavelength",
            value: wavelength_m,
            why: "must be an optical wavelength in (0, 1 mm]",
        });
    }
    Ok(wavelength_m)
}

impl Geometry {
    /// The paper's Janus triple beam: θ2 = θ, θ1 = π − θ, θ3 = −θ, all at elevation α.
    ///
    /// α must lie in (0°, 90°) and θ in (0°, 90°): otherwise the three beams are coplanar.
    pub fn janus(wavelength_m: f64, alpha_rad: f64, theta_rad: f64) -> Result<Self, GeometryError> {
        for (name, v) in [("alpha", alpha_rad), ("theta", theta_rad)] {
            check_finite(name, v)?;
            if v <= 0.0 || v >= std::f64::consts::FRAC_PI_2 {
                return Err(GeometryError::BadParameter {
                    name,
                    value: v.to_degrees(),
                    why: "Janus angles must lie strictly between 0 and 90 degrees",
                });
            }
        }
        let pi = std::f64::consts::PI;
        let mut g = Self::from_angles(
            wavelength_m,
            &[
                (alpha_rad, pi - theta_rad),
                (alpha_rad, theta_rad),
                (alpha_rad, -theta_rad),
            ],
        )?;
        g.janus = Some((alpha_rad, theta_rad));
        Ok(g)
    }

    /// Beams from per-beam (α_i, θ_i) in radians.
    pub(crate) fn from_angles(
        wavelength_m: f64,
        angles: &[(f64, f64)],
    ) -> Result<Self, GeometryError> {
        let mut beams = Vec::with_capacity(angles.len());
        for &(a, t) in angles {
            check_finite("alpha", a)?;
            check_finite("theta", t)?;
            beams.push(beam_vector(a, t));
        }
        Self::from_vectors(wavelength_m, beams)
    }

    /// Beams from explicit unit vectors in the body frame.
    pub fn from_unit_vectors(wavelength_m: f64, units: &[[f64; 3]]) -> Result<Self, GeometryError> {
        let mut beams = Vec::with_capacity(units.len());
        for (i, u) in units.iter().enumerate() {
            let v = Vector3::from(*u);
            let norm = v.norm();
            if !norm.is_finite() || (norm - 1.0).abs() > UNIT_TOLERANCE {
                return Err(GeometryError::NotUnit { beam: i + 1, norm });
            }
            beams.push(v);
        }
        Self::from_vectors(wavelength_m, beams)
    }

    fn from_vectors(wavelength_m: f64, beams: Vec<Vector3<f64>>) -> Result<Self, GeometryError> {
        let wavelength_m = check_wavelength(wavelength_m)?;
        if beams.len() < 3 {
            return Err(GeometryError::TooFewBeams(beams.len()));
        }
        let n = beams.len();
        let matrix = DMatrix::from_fn(n, 3, |r, c| beams[r][c]);
        let sv = matrix.clone().svd(false, false).singular_values;
        let smax = sv.max();
        let smin = sv.min();
        let condition = if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        };
        // NaN or infinite counts as ill-conditioned too.
        if condition.is_nan() || condition > MAX_CONDITION_NUMBER {
            return Err(GeometryError::IllConditioned { condition });
        }
        // (MᵀM)⁻¹Mᵀ; MᵀM is 3×3 and well conditioned (κ² ≤ 1e12) after the check above.
        let mtm = matrix.transpose() * &matrix;
        let inv = mtm
            .try_inverse()
            .ok_or(GeometryError::IllConditioned { condition })?;
        let pinv = inv * matrix.transpose();
        Ok(Geometry {
            wavelength_m,
            beams,
            matrix,
            pinv,
            condition,
            janus: None,
        })
    }

    /// Laser wavelength λ in metres.
    pub fn wavelength_m(&self) -> f64 {
        self.wavelength_m
    }

    /// Number of beams N.
    pub fn beam_count(&self) -> usize {
        self.beams.len()
    }

    /// Beam unit vectors in the body frame (level attitude).
    pub fn beams(&self) -> &[Vector3<f64>] {
        &self.beams
    }

    /// N×3 beam matrix M (rows are A_i).
    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.matrix
    }

    /// 3×N pseudo-inverse of M.
    pub(crate) fn pseudo_inverse(&self) -> &DMatrix<f64> {
        &self.pinv
    }

    /// 2-norm condition number of M.
    pub fn condition_number(&self) -> f64 {
        self.condition
    }

    /// `(α, θ)` in radians when this is a Janus layout built by [`Geometry::janus`].
    pub(crate) fn janus_angles(&self) -> Option<(f64, f64)> {
        self.janus
    }

    /// Doppler shift scale 2/λ in Hz per (m/s).
    pub(crate) fn doppler_scale(&self) -> f64 {
        2.0 / self.wavelength_m
    }

    /// Forward model: Doppler shifts (Hz) of every beam for body velocity `v` (m/s) when the
    /// head is tilted by `attitude` (eq. 13), written into `out` (length N).
    ///
    /// Returns an error naming the lengths when `out` has the wrong length.
    pub fn forward_into(
        &self,
        v: &Vector3<f64>,
        attitude: &Attitude,
        out: &mut [f64],
    ) -> Result<(), GeometryError> {
        if out.len() != self.beams.len() {
            return Err(GeometryError::BadParameter {
                name: "output length",
                value: out.len() as f64,
                why: "must equal the number of beams",
            });
        }
        let r = attitude.rotation();
        let k = self.doppler_scale();
        for (o, a) in out.iter_mut().zip(&self.beams) {
            *o = k * (r * a).dot(v);
        }
        Ok(())
    }

    /// Forward model returning a new vector (see [`Geometry::forward_into`]).
    pub fn forward(&self, v: &Vector3<f64>, attitude: &Attitude) -> Vec<f64> {
        let r = attitude.rotation();
        let k = self.doppler_scale();
        self.beams.iter().map(|a| k * (r * a).dot(v)).collect()
    }
}

/// One beam of a [`GeometryConfig`]: angles in degrees or an explicit unit vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamConfig {
    /// Elevation below the horizontal plane, degrees.
    pub alpha_deg: Option<f64>,
    /// Azimuth from the X (forward) axis towards Y (right), degrees.
    pub theta_deg: Option<f64>,
    /// Explicit unit vector in the body frame (instead of the angles).
    pub unit: Option<[f64; 3]>,
}

/// Serde form of a geometry: the Janus layout by default, or explicit beams.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeometryConfig {
    /// Laser wavelength λ in nanometres.
    pub wavelength_nm: f64,
    /// Janus elevation α in degrees (ignored when `beams` is given).
    pub alpha_deg: f64,
    /// Janus azimuth θ in degrees (ignored when `beams` is given).
    pub theta_deg: f64,
    /// Explicit beams (any N ≥ 3) instead of the Janus layout.
    pub beams: Option<Vec<BeamConfig>>,
}

impl Default for GeometryConfig {
    /// The paper's design: λ = 1550 nm, α = 55°, θ = 45°.
    fn default() -> Self {
        GeometryConfig {
            wavelength_nm: 1550.0,
            alpha_deg: 55.0,
            theta_deg: 45.0,
            beams: None,
        }
    }
}

impl GeometryConfig {
    /// Validate and build the geometry.
    pub fn build(&self) -> Result<Geometry, GeometryError> {
        let lambda = check_finite("wavelength_nm", self.wavelength_nm)? * 1.0e-9;
        let Some(beams) = &self.beams else {
            return Geometry::janus(
                lambda,
                self.alpha_deg.to_radians(),
                self.theta_deg.to_radians(),
            );
        };
        let mut vectors = Vec::with_capacity(beams.len());
        for (i, b) in beams.iter().enumerate() {
            let v = match (b.alpha_deg, b.theta_deg, b.unit) {
                (Some(a), Some(t), None) => {
                    let v = beam_vector(
                        check_finite("alpha_deg", a)?.to_radians(),
                        check_finite("theta_deg", t)?.to_radians(),
                    );
                    [v.x, v.y, v.z]
                }
                (None, None, Some(u)) => u,
                _ => return Err(GeometryError::AmbiguousBeam { beam: i + 1 }),
            };
            vectors.push(v);
        }
        Geometry::from_unit_vectors(lambda, &vectors)
    }
}

/// The paper's geometry (λ 1550 nm, Janus α 55°, θ 45°), for unit tests.
#[cfg(test)]
pub(crate) fn paper() -> Geometry {
    GeometryConfig::default().build().unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn janus_vectors_follow_eq_3() {
        let g = paper();
        let (a, t) = (55f64.to_radians(), 45f64.to_radians());
        let expect = [
            [-a.cos() * t.cos(), a.cos() * t.sin(), a.sin()],
            [a.cos() * t.cos(), a.cos() * t.sin(), a.sin()],
            [a.cos() * t.cos(), -a.cos() * t.sin(), a.sin()],
        ];
        for (b, e) in g.beams().iter().zip(expect) {
            for k in 0..3 {
                // 1e-12: a few ulps of trigonometric round-off.
                assert!((b[k] - e[k]).abs() < 1e-12, "{b:?} vs {e:?}");
            }
        }
    }

    #[test]
    fn forward_matches_eqs_4_to_6() {
        let g = paper();
        let (a, t) = (55f64.to_radians(), 45f64.to_radians());
        let (vx, vy, vz) = (15.0, 1.2, -0.3);
        let k = 2.0 / 1550e-9;
        let f = g.forward(&Vector3::new(vx, vy, vz), &Attitude::LEVEL);
        let ca = a.cos();
        let e = [
            k * (-vx * ca * t.cos() + vy * ca * t.sin() + vz * a.sin()),
            k * (vx * ca * t.cos() + vy * ca * t.sin() + vz * a.sin()),
            k * (vx * ca * t.cos() - vy * ca * t.sin() + vz * a.sin()),
        ];
        for (x, y) in f.iter().zip(e) {
            // Relative 1e-12: pure round-off of ~10 MHz values.
            assert!((x - y).abs() < 1e-12 * y.abs().max(1.0), "{x} vs {y}");
        }
    }

    #[test]
    fn rotation_matches_eq_12() {
        let att = Attitude::from_degrees(7.0, -4.0);
        let (b, p) = (att.pitch_rad, att.roll_rad);
        let e = Matrix3::new(
            b.cos(),
            b.sin() * p.sin(),
            b.sin() * p.cos(),
            0.0,
            p.cos(),
            -p.sin(),
            -b.sin(),
            b.cos() * p.sin(),
            b.cos() * p.cos(),
        );
        // 1e-15 absolute on entries of magnitude ≤ 1: round-off only.
        assert!((att.rotation() - e).abs().max() < 1e-15);
    }

    #[test]
    fn coplanar_beams_are_rejected_with_condition_number() {
        let err = Geometry::from_unit_vectors(
            1550e-9,
            &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]],
        )
        .unwrap_err();
        match err {
            GeometryError::IllConditioned { condition } => assert!(condition > 1e6),
            e => panic!("wrong error {e}"),
        }
        assert!(err.to_string().contains("condition number"));
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert_eq!(
            Geometry::from_unit_vectors(1550e-9, &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
            Err(GeometryError::TooFewBeams(2))
        );
        assert!(matches!(
            Geometry::from_unit_vectors(
                1550e-9,
                &[[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
            ),
            Err(GeometryError::NotUnit { beam: 1, .. })
        ));
        assert!(Geometry::janus(f64::NAN, 1.0, 0.5).is_err());
        assert!(Geometry::janus(-1.0, 1.0, 0.5).is_err());
        assert!(Geometry::janus(1550e-9, 0.0, 0.5).is_err());
        assert!(Geometry::janus(1550e-9, 1.0, std::f64::consts::FRAC_PI_2).is_err());
        let cfg = GeometryConfig {
            beams: Some(vec![
                BeamConfig {
                    alpha_deg: Some(50.0),
                    theta_deg: None,
                    unit: None,
                };
                3
            ]),
            ..GeometryConfig::default()
        };
        assert_eq!(cfg.build(), Err(GeometryError::AmbiguousBeam { beam: 1 }));
    }

    #[test]
    fn config_rejects_unknown_keys() {
        let e = toml::from_str::<GeometryConfig>("wavelength_nm = 1550\nalpah_deg = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("alpah_deg"), "{e}");
    }
}
