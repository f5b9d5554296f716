//! Design metrics of a beam geometry and a sampling plan (paper §4).
//!
//! Owns: the angles γ between each beam and the body axes, the paper's sensitivity
//! `S = 4 cos γx2 / λ` (eq. 21), the frequency resolution `F = fs/N` (eq. 23), the velocity
//! resolution per axis, the largest γ and α that still resolve a target velocity step
//! (eqs. 24–26), and the speed range whose Doppler shifts stay unambiguous for the chosen
//! sampling (real, real with an optical shift, or complex I/Q), and the range with tracking
//! beyond it ([`tracking`], bounded by the acceleration limit, the block rate and the
//! dropouts to bridge; see [`crate::ambiguity`]).
//!
//! Velocity resolution of axis j is `(λ/2) · F · max_i |W_ji|` with `W = M⁺`: the velocity
//! step on that axis that moves the beam combination measuring it by one frequency bin. For
//! the Janus layout this is exactly the paper's `F / S` for vx (and the analogue for vy, vz).

use crate::ambiguity::{tracking_range, TrackingLimits, TrackingRange};
use crate::head::sampling::SamplingMode;
use crate::physics::geometry::Geometry;
use serde::Serialize;
use thiserror::Error;

/// The signed Doppler band `(min, max)` in Hz that `sampling` measures unambiguously: ±fs/2
/// for I/Q and for real unsigned samples (the sign assumed from the driving direction),
/// `−shift < f < fs/2 − shift` with an optical shift.
fn doppler_band_hz(sampling: SamplingMode, fs_hz: f64) -> (f64, f64) {
    let nyq = fs_hz / 2.0;
    match sampling {
        SamplingMode::RealUnsigned | SamplingMode::Iq => (-nyq, nyq),
        SamplingMode::RealShift { shift_hz } => (-shift_hz, nyq - shift_hz),
    }
}

/// Errors of the design computation.
#[derive(Debug, Error, PartialEq)]
pub enum DesignError {
    /// A parameter is out of range.
    #[error("{name} = {value} is invalid: {why}")]
    BadParameter {
        /// Flag or key name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is accepted.
        why: &'static str,
    },
    /// The requested velocity resolution cannot be reached with this sampling at all.
    #[error(
        "a velocity resolution of {resolution_mps} m/s needs cos γ ≥ {needed:.4} > 1: \
         increase N or lower fs"
    )]
    Unreachable {
        /// Requested resolution.
        resolution_mps: f64,
        /// Required cos γ.
        needed: f64,
    },
}

/// Sampling plan for the design check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplingPlan {
    /// Sample rate in Hz.
    pub fs_hz: f64,
    /// FFT length N.
    pub n: usize,
    /// How samples are taken.
    pub sampling: SamplingMode,
}

/// Angles of one beam to the body axes (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BeamAngles {
    /// γx: angle to the X (forward) axis.
    pub gamma_x_deg: f64,
    /// γy: angle to the Y (right) axis.
    pub gamma_y_deg: f64,
    /// γz: angle to the Z (down) axis.
    pub gamma_z_deg: f64,
}

/// All design figures of one geometry and sampling plan. Field names are the `--json` keys.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DesignReport {
    /// Laser wavelength (nm).
    pub wavelength_nm: f64,
    /// Number of beams.
    pub beam_count: usize,
    /// Per-beam angles to the axes.
    pub beams: Vec<BeamAngles>,
    /// γx of beam 2 (the paper's γx2), degrees.
    pub gamma_x_deg: f64,
    /// γy of beam 2 (the paper's γy2), degrees.
    pub gamma_y_deg: f64,
    /// The paper's S = 4 cos γx2 / λ, Hz per m/s.
    pub sensitivity_hz_per_mps: f64,
    /// The same in the paper's unit, kHz per cm/s.
    pub sensitivity_khz_per_cmps: f64,
    /// F = fs / N, Hz.
    pub frequency_resolution_hz: f64,
    /// Velocity resolution along x, y, z (m/s).
    pub velocity_resolution_mps: [f64; 3],
    /// Target velocity resolution used for γ_max and α_max (m/s).
    pub target_resolution_mps: f64,
    /// Largest γx2 (= γy2) that resolves the target: `acos(λ F / (4 Δv))`, degrees (eq. 24).
    pub gamma_max_deg: f64,
    /// Largest α with θ as given that keeps both γx2 and γy2 ≤ γ_max, degrees (eq. 26).
    /// `None` when no α does (θ too far from 45°).
    pub alpha_max_deg: Option<f64>,
    /// Largest straight-ahead speed whose shifts all stay in the unambiguous band (m/s).
    pub max_speed_mps: f64,
    /// Largest speed in any horizontal direction that stays in the band (m/s).
    pub max_speed_any_heading_mps: f64,
    /// Signed Doppler band measured unambiguously (Hz).
    pub doppler_band_hz: (f64, f64),
    /// 2-norm condition number of the beam matrix.
    pub condition_number: f64,
}

fn positive(name: &'static str, value: f64) -> Result<f64, DesignError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(DesignError::BadParameter {
            name,
            value,
            why: "must be a positive finite number",
        })
    }
}

/// Largest angle γ between a beam and the axis it measures that still resolves
/// `resolution_mps` with bins of `bin_hz` (eq. 24 with S of eq. 21), radians.
pub(crate) fn gamma_max(
    wavelength_m: f64,
    bin_hz: f64,
    resolution_mps: f64,
) -> Result<f64, DesignError> {
    let needed = wavelength_m * bin_hz / (4.0 * resolution_mps);
    if needed > 1.0 {
        return Err(DesignError::Unreachable {
            resolution_mps,
            needed,
        });
    }
    Ok(needed.acos())
}

/// Largest speed along unit direction `u` (body frame) whose shifts all stay in `band`.
fn max_speed_along(geometry: &Geometry, u: [f64; 3], band: (f64, f64)) -> f64 {
    let k = geometry.doppler_scale();
    geometry
        .beams()
        .iter()
        .map(|a| {
            let rate = k * (a.x * u[0] + a.y * u[1] + a.z * u[2]);
            if rate > 0.0 {
                band.1 / rate
            } else if rate < 0.0 {
                band.0 / rate
            } else {
                f64::INFINITY
            }
        })
        .fold(f64::INFINITY, f64::min)
        .max(0.0)
}

/// Compute the design report.
pub fn design(
    geometry: &Geometry,
    plan: &SamplingPlan,
    target_resolution_mps: f64,
) -> Result<DesignReport, DesignError> {
    let fs = positive("fs_hz", plan.fs_hz)?;
    if plan.n < 2 {
        return Err(DesignError::BadParameter {
            name: "n",
            value: plan.n as f64,
            why: "must be at least 2",
        });
    }
    let target = positive("velocity_resolution_mps", target_resolution_mps)?;
    if let SamplingMode::RealShift { shift_hz } = plan.sampling {
        if !(shift_hz > 0.0 && shift_hz < fs / 2.0) {
            return Err(DesignError::BadParameter {
                name: "shift_hz",
                value: shift_hz,
                why: "must lie strictly between 0 and fs/2",
            });
        }
    }
    let lambda = geometry.wavelength_m();
    let bin = fs / plan.n as f64;
    let beams: Vec<BeamAngles> = geometry
        .beams()
        .iter()
        .map(|a| BeamAngles {
            gamma_x_deg: a.x.clamp(-1.0, 1.0).acos().to_degrees(),
            gamma_y_deg: a.y.clamp(-1.0, 1.0).acos().to_degrees(),
            gamma_z_deg: a.z.clamp(-1.0, 1.0).acos().to_degrees(),
        })
        .collect();
    // Beam 2 is the paper's reference beam; with other layouts the second beam stands in.
    let b2 = geometry.beams()[1.min(geometry.beam_count() - 1)];
    let sensitivity = 4.0 * b2.x.abs() / lambda;
    let w = geometry.pseudo_inverse();
    let mut velocity_resolution = [0.0; 3];
    for (j, r) in velocity_resolution.iter_mut().enumerate() {
        let max_w = w.row(j).iter().fold(0.0f64, |m, x| m.max(x.abs()));
        *r = lambda / 2.0 * bin * max_w;
    }
    let gmax = gamma_max(lambda, bin, target)?;
    let alpha_max_deg = {
        let theta = b2.y.atan2(b2.x).abs();
        let limit = theta.cos().min(theta.sin());
        let c = gmax.cos() / limit;
        (limit > 0.0 && c <= 1.0).then(|| c.acos().to_degrees())
    };
    let band = doppler_band_hz(plan.sampling, fs);
    let forward = max_speed_along(geometry, [1.0, 0.0, 0.0], band);
    let any = (0..3600)
        .map(|i| {
            let h = (i as f64 / 10.0).to_radians();
            max_speed_along(geometry, [h.cos(), h.sin(), 0.0], band)
        })
        .fold(f64::INFINITY, f64::min);
    Ok(DesignReport {
        // Rounded to 1 fm so 1550 nm prints as 1550, not 1550.0000000000002.
        wavelength_nm: (lambda * 1e15).round() / 1e6,
        beam_count: geometry.beam_count(),
        gamma_x_deg: beams[1.min(beams.len() - 1)].gamma_x_deg,
        gamma_y_deg: beams[1.min(beams.len() - 1)].gamma_y_deg,
        beams,
        sensitivity_hz_per_mps: sensitivity,
        sensitivity_khz_per_cmps: sensitivity * 0.01 / 1000.0,
        frequency_resolution_hz: bin,
        velocity_resolution_mps: velocity_resolution,
        target_resolution_mps: target,
        gamma_max_deg: gmax.to_degrees(),
        alpha_max_deg,
        max_speed_mps: forward,
        max_speed_any_heading_mps: any,
        doppler_band_hz: band,
        condition_number: geometry.condition_number(),
    })
}

/// The range with tracking of `plan` for `geometry` (whose unambiguous speed `report`
/// already holds): the longest gap tracking bridges at `limits.max_accel_mps2`, and whether
/// the speed range is then the vehicle's (`limits.max_speed_mps`) or only the band's.
pub fn tracking(
    geometry: &Geometry,
    plan: &SamplingPlan,
    report: &DesignReport,
    limits: &TrackingLimits,
) -> Result<TrackingRange, DesignError> {
    positive("max_accel_mps2", limits.max_accel_mps2)?;
    positive("block_rate_hz", limits.block_rate_hz)?;
    positive("max_speed_mps", limits.max_speed_mps)?;
    if !(limits.max_dropout_s.is_finite() && limits.max_dropout_s >= 0.0) {
        return Err(DesignError::BadParameter {
            name: "max_dropout_ms",
            value: limits.max_dropout_s * 1e3,
            why: "must be a finite number ≥ 0",
        });
    }
    Ok(tracking_range(
        plan.sampling,
        geometry.wavelength_m(),
        positive("fs_hz", plan.fs_hz)?,
        report.max_speed_mps,
        limits,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::geometry::GeometryConfig;

    fn paper_report(sampling: SamplingMode) -> DesignReport {
        let g = GeometryConfig::default().build().unwrap();
        let plan = SamplingPlan {
            fs_hz: 10e6,
            n: 1024,
            sampling,
        };
        design(&g, &plan, 0.01).unwrap()
    }

    #[test]
    fn paper_section_4_numbers() {
        let r = paper_report(SamplingMode::RealUnsigned);
        // Paper: γx2 = γy2 = 66° (rounded); exact value 66.07°, ±0.005° for print rounding.
        assert!((r.gamma_x_deg - 66.07).abs() < 0.005, "{}", r.gamma_x_deg);
        assert!((r.gamma_y_deg - 66.07).abs() < 0.005);
        // F = fs/N = 9765.625 Hz exactly.
        assert_eq!(r.frequency_resolution_hz, 9765.625);
        // Paper prints γx2 ≤ 67.7°; exact 67.76° (±0.005° rounding of our reference value).
        assert!(
            (r.gamma_max_deg - 67.76).abs() < 0.005,
            "{}",
            r.gamma_max_deg
        );
        // Paper prints α ≤ 57.5° (it rounds γ to 67.7° first); exact 57.645°, ±0.001°.
        let a = r.alpha_max_deg.unwrap();
        assert!((a - 57.645).abs() < 0.001, "{a}");
        // With the paper's rounded γ = 67.7° eq. 26 gives 57.5° to print precision.
        let paper_alpha = (67.7f64.to_radians().cos() / 45f64.to_radians().sin())
            .acos()
            .to_degrees();
        assert!((paper_alpha - 57.5).abs() < 0.05, "{paper_alpha}");
        // S = 4 cos γx2 / λ = 1.0467 MHz per m/s = 10.47 kHz per cm/s (±0.005).
        assert!((r.sensitivity_khz_per_cmps - 10.467).abs() < 0.005);
        // Velocity resolution of vx is F / S (the paper's criterion): relative 1e-12.
        let vres = r.frequency_resolution_hz / r.sensitivity_hz_per_mps;
        assert!((r.velocity_resolution_mps[0] / vres - 1.0).abs() < 1e-12);
    }

    #[test]
    fn speed_range_by_sampling() {
        // Straight ahead, the largest shift is beam 2/3's: (2/λ) cos α cos θ · v.
        let k = 2.0 / 1550e-9 * 55f64.to_radians().cos() * 45f64.to_radians().cos();
        let real = paper_report(SamplingMode::RealUnsigned);
        // Relative 1e-12: closed form vs the same formula evaluated per beam.
        assert!((real.max_speed_mps / (5e6 / k) - 1.0).abs() < 1e-12);
        assert!(
            real.max_speed_mps < 15.0,
            "15 m/s is out of band for real 10 MHz sampling"
        );
        let iq = paper_report(SamplingMode::Iq);
        assert_eq!(iq.max_speed_mps, real.max_speed_mps);
        let shifted = paper_report(SamplingMode::RealShift { shift_hz: 2.5e6 });
        // Beam 1 goes negative down to −2.5 MHz, beams 2/3 up to +2.5 MHz: half the range.
        assert!((shifted.max_speed_mps / (2.5e6 / k) - 1.0).abs() < 1e-12);
        // Any heading is never better than straight ahead.
        assert!(real.max_speed_any_heading_mps <= real.max_speed_mps + 1e-9);
    }

    /// The issue-15 heads: I/Q at 40 MS/s measures 38.2 m/s unambiguously and, tracking at
    /// 15 m/s², bridges gaps of 1.03 s; real unsigned at 10 MS/s 9.55 m/s and 129 ms. With
    /// 20 ms dropouts both then reach the vehicle's top speed.
    #[test]
    fn tracking_range_of_the_issue_heads() {
        let g = GeometryConfig::default().build().unwrap();
        let limits = TrackingLimits {
            max_accel_mps2: 15.0,
            block_rate_hz: 1000.0,
            max_dropout_s: 0.02,
            max_speed_mps: 70.0,
        };
        for (fs_hz, sampling, band, gap_ms) in [
            (40e6, SamplingMode::Iq, 38.217, 1033.3),
            (10e6, SamplingMode::RealUnsigned, 9.554, 129.2),
        ] {
            let plan = SamplingPlan {
                fs_hz,
                n: 1024,
                sampling,
            };
            // 5 cm/s: 40 MS/s with N = 1024 cannot resolve 1 cm/s (γ_max does not exist).
            let r = design(&g, &plan, 0.05).unwrap();
            // Bands to print rounding (±0.001 m/s), the gaps to 0.1 ms.
            assert!(
                (r.max_speed_mps - band).abs() < 0.001,
                "{}",
                r.max_speed_mps
            );
            let t = tracking(&g, &plan, &r, &limits).unwrap();
            assert!((t.max_gap_ms - gap_ms).abs() < 0.1, "{}", t.max_gap_ms);
            assert!(t.dropout_bridged);
            assert_eq!(t.tracked_speed_mps, 70.0);
        }
        let plan = SamplingPlan {
            fs_hz: 10e6,
            n: 1024,
            sampling: SamplingMode::Iq,
        };
        let r = design(&g, &plan, 0.01).unwrap();
        let bad = TrackingLimits {
            max_accel_mps2: 0.0,
            ..limits
        };
        assert!(tracking(&g, &plan, &r, &bad).is_err());
    }

    #[test]
    fn bad_parameters_are_errors() {
        let g = GeometryConfig::default().build().unwrap();
        let plan = |fs_hz, n, sampling| SamplingPlan { fs_hz, n, sampling };
        assert!(design(&g, &plan(f64::NAN, 1024, SamplingMode::Iq), 0.01).is_err());
        assert!(design(&g, &plan(10e6, 1, SamplingMode::Iq), 0.01).is_err());
        assert!(design(&g, &plan(10e6, 1024, SamplingMode::Iq), -1.0).is_err());
        let shift = SamplingMode::RealShift { shift_hz: 6e6 };
        assert!(design(&g, &plan(10e6, 1024, shift), 0.01).is_err());
        // 1 µm/s with 9.8 kHz bins is unreachable.
        assert!(matches!(
            design(&g, &plan(10e6, 1024, SamplingMode::Iq), 1e-6),
            Err(DesignError::Unreachable { .. })
        ));
    }
}
