//! [`FusionSettings`]: the process noise, the gate, staleness and the geometry thresholds of
//! the rigid-body filter, with their validation.

use super::FusionError;

/// Settings of a [`super::RigidBodyFilter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionSettings {
    /// Process noise of the body velocity: spectral density of the jerk per axis, as its
    /// square root ((m/s³)/√Hz), as in the cycle filter.
    pub jerk_mps3: f64,
    /// Process noise of the angular rate: spectral density of the angular jerk per axis, as
    /// its square root ((rad/s³)/√Hz).
    pub angular_jerk_radps3: f64,
    /// Innovation gate: a head's measurement whose Mahalanobis distance `√(νᵀ S⁻¹ ν)` (3
    /// degrees of freedom) from the prediction exceeds this is rejected, not averaged in.
    /// At 5 a consistent measurement is rejected with probability ≈ 1.5·10⁻⁵.
    pub gate_sigma: f64,
    /// After this many consecutive rejections a head is flagged as disagreeing (a single
    /// outlier is only rejected).
    pub disagree_after: u32,
    /// A head none of whose measurements was accepted for this long (ms) no longer counts
    /// for the validity of the outputs. It must exceed every head's measurement period: a
    /// measurement arriving when every head is stale restarts the filter.
    pub stale_ms: f64,
    /// The smallest lever-arm separation (m) that makes a component of the angular rate
    /// observable (threshold on the square root of the eigenvalues of `Σ [dᵢ]×ᵀ[dᵢ]×`,
    /// `dᵢ = rᵢ − r₀`).
    pub min_separation_m: f64,
    /// σ (rad/s) assumed for the rate components no head pair can see (kept out of the
    /// state, pinned at 0): what they may leak into an output is added to its σ. The rate
    /// directions the heads counting now cannot see are held within twice it.
    pub unobserved_rate_sigma_radps: f64,
}

impl Default for FusionSettings {
    fn default() -> Self {
        FusionSettings {
            jerk_mps3: 20.0,
            angular_jerk_radps3: 1.0,
            gate_sigma: 5.0,
            disagree_after: 5,
            stale_ms: 50.0,
            min_separation_m: 0.3,
            unobserved_rate_sigma_radps: 0.3,
        }
    }
}

impl FusionSettings {
    /// Every value finite and in range.
    pub fn validate(&self) -> Result<(), FusionError> {
        let pos = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(FusionError::Setting {
                    key,
                    why: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        pos("jerk_mps3", self.jerk_mps3)?;
        pos("angular_jerk_radps3", self.angular_jerk_radps3)?;
        pos("gate_sigma", self.gate_sigma)?;
        pos("stale_ms", self.stale_ms)?;
        pos("min_separation_m", self.min_separation_m)?;
        pos(
            "unobserved_rate_sigma_radps",
            self.unobserved_rate_sigma_radps,
        )?;
        if self.disagree_after == 0 {
            return Err(FusionError::Setting {
                key: "disagree_after",
                why: "must be ≥ 1".into(),
            });
        }
        Ok(())
    }

    /// `stale_ms` in ns.
    pub(crate) fn stale_ns(&self) -> u64 {
        (self.stale_ms * 1e6) as u64
    }
}
