//! The speed range with tracking: what continuity allows where Nyquist stops.
//!
//! Tracking picks, per beam, the alias nearest the prediction. That is right as long as the
//! true Doppler stays within half the alias spacing of the prediction. Between two accepted
//! measurements `Δt` apart the velocity can leave a prediction by at most `a_max·Δt` (the
//! acceleration limit), so along a beam (unit vector, Doppler `2/λ` per m/s):
//!
//! - I/Q: aliases are fs apart → the largest step is `λ·fs/4` along a beam;
//! - real (shift or unsigned): a tone and its mirror are `2p` and `fs − 2p` apart, fs/2 at
//!   mid-band, so `λ·fs/8` there; at a fold they merge (both give nearly the same speed) and
//!   the beams' consistency and the prediction's σ decide.
//!
//! The longest gap bridged is `step / a_max`; as long as every dropout (plus one block) is
//! shorter, the speed range is the vehicle's envelope (`max_speed_mps`), not the band.

use crate::head::sampling::SamplingMode;
use serde::Serialize;

/// What bounds tracking: the acceleration limit, the block rate, the dropouts to survive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingLimits {
    /// Acceleration limit (m/s²), the largest of longitudinal and lateral.
    pub max_accel_mps2: f64,
    /// Blocks (measurements) per second.
    pub block_rate_hz: f64,
    /// Longest dropout (all beams lost) to bridge, seconds.
    pub max_dropout_s: f64,
    /// The vehicle's top speed (m/s).
    pub max_speed_mps: f64,
}

/// Tracking figures of one sampling plan. Field names are the `--json` keys.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackingRange {
    /// Largest velocity change along a beam between accepted measurements that tracking
    /// still resolves (m/s): `λ·fs/4` (I/Q) or `λ·fs/8` at mid-band (real).
    pub max_step_along_beam_mps: f64,
    /// Longest gap between accepted measurements at the acceleration limit (ms).
    pub max_gap_ms: f64,
    /// The same in blocks at the block rate.
    pub max_gap_blocks: f64,
    /// Largest acceleration tracked with no dropout (one block between measurements), m/s².
    pub max_accel_tracked_mps2: f64,
    /// The dropout length assumed (ms).
    pub dropout_ms: f64,
    /// Whether a dropout of that length (plus one block) is bridged.
    pub dropout_bridged: bool,
    /// Speed range with tracking (m/s): the vehicle's top speed when the dropout is bridged,
    /// otherwise only what the band measures unambiguously.
    pub tracked_speed_mps: f64,
}

/// The tracking figures for `aliasing` at `fs_hz` with wavelength `wavelength_m`, given the
/// band's own unambiguous speed `unambiguous_mps` (from the design report).
pub fn tracking_range(
    sampling: SamplingMode,
    wavelength_m: f64,
    fs_hz: f64,
    unambiguous_mps: f64,
    limits: &TrackingLimits,
) -> TrackingRange {
    let spacing = match sampling {
        SamplingMode::Iq => fs_hz,
        SamplingMode::RealShift { .. } | SamplingMode::RealUnsigned => fs_hz / 2.0,
    };
    // Half the spacing, in m/s along a beam (Doppler 2/λ per m/s).
    let step = spacing / 2.0 * wavelength_m / 2.0;
    let gap_s = step / limits.max_accel_mps2;
    let block_s = 1.0 / limits.block_rate_hz;
    let bridged = limits.max_dropout_s + block_s <= gap_s;
    TrackingRange {
        max_step_along_beam_mps: step,
        max_gap_ms: gap_s * 1e3,
        max_gap_blocks: gap_s * limits.block_rate_hz,
        max_accel_tracked_mps2: step * limits.block_rate_hz,
        dropout_ms: limits.max_dropout_s * 1e3,
        dropout_bridged: bridged,
        tracked_speed_mps: if bridged {
            limits.max_speed_mps.max(unambiguous_mps)
        } else {
            unambiguous_mps
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: TrackingLimits = TrackingLimits {
        max_accel_mps2: 15.0,
        block_rate_hz: 1000.0,
        max_dropout_s: 0.02,
        max_speed_mps: 100.0,
    };

    #[test]
    fn iq_at_40_msps_bridges_a_second_and_real_at_10_msps_an_eighth() {
        // I/Q: λ fs / 4 = 1550e-9 · 40e6 / 4 = 15.5 m/s; / 15 m/s² = 1.0333 s (relative 1e-12).
        let r = tracking_range(SamplingMode::Iq, 1550e-9, 40e6, 38.2, &LIMITS);
        assert!((r.max_step_along_beam_mps / 15.5 - 1.0).abs() < 1e-12);
        assert!((r.max_gap_ms / 1_033.333_333_333 - 1.0).abs() < 1e-9);
        assert!(r.dropout_bridged);
        assert_eq!(r.tracked_speed_mps, 100.0);
        // Real unsigned: λ fs / 8 = 1.9375 m/s, 129.2 ms at 15 m/s².
        let r = tracking_range(SamplingMode::RealUnsigned, 1550e-9, 10e6, 9.55, &LIMITS);
        assert!((r.max_step_along_beam_mps / 1.9375 - 1.0).abs() < 1e-12);
        assert!((r.max_gap_ms / 129.166_666_667 - 1.0).abs() < 1e-9);
        // A 200 ms dropout is not bridged: the range falls back to the band.
        let long = TrackingLimits {
            max_dropout_s: 0.2,
            ..LIMITS
        };
        let r = tracking_range(SamplingMode::RealUnsigned, 1550e-9, 10e6, 9.55, &long);
        assert!(!r.dropout_bridged);
        assert_eq!(r.tracked_speed_mps, 9.55);
    }
}
