//! The `[filter]` configuration table: which filter, its process noise, the measurement
//! noise rule, the outlier gate, staleness and the optional extra smoothing.

use serde::{Deserialize, Serialize};

use super::FilterError;

/// Which value the gateway sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterMode {
    /// Constant-acceleration Kalman filter per axis on head time, predicted to the send
    /// instant (default).
    #[default]
    Kalman,
    /// The newest measurement as it is, with its own σ (the gateway before issue 10).
    Newest,
}

/// The `[filter]` table. Unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// `"kalman"` (default) or `"newest"`.
    pub mode: FilterMode,
    /// Process noise: spectral density of the jerk per axis, as its square root
    /// (m/s³/√Hz). Larger follows faster changes of acceleration with more noise.
    pub jerk_mps3: f64,
    /// Innovation gate: a measurement further than this many σ of the predicted innovation
    /// from the prediction is rejected as an outlier (> 0).
    pub gate_sigma: f64,
    /// After this many consecutive rejected measurements of an axis the filter restarts
    /// from the next one (a real jump, not an outlier), ≥ 1.
    pub max_rejects: u32,
    /// Measurements over which the scatter of the innovations is averaged to estimate the
    /// measurement noise (the noise used is the larger of that and the per-measurement
    /// σ from the DSP), ≥ 1.
    pub scatter_measurements: u32,
    /// An axis whose last accepted measurement is older than this (head time, ms) is not
    /// available, and the filter restarts on the next one (> 0).
    pub stale_ms: f64,
    /// Optional extra smoothing of the sent value (ms, 0 = none): an exponential average
    /// with time constant `smoothing_ms / 2`, whose group delay is `smoothing_ms / 2` —
    /// the same as a moving mean over `smoothing_ms` (VBOX-style window). Not compensated;
    /// σ stays the unsmoothed filter's (its noise part only: the lag is not in it).
    pub smoothing_ms: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            mode: FilterMode::Kalman,
            jerk_mps3: 20.0,
            gate_sigma: 5.0,
            max_rejects: 5,
            scatter_measurements: 200,
            stale_ms: 50.0,
            smoothing_ms: 0.0,
        }
    }
}

fn bad(key: &'static str, message: String) -> FilterError {
    FilterError::Config { key, message }
}

impl FilterConfig {
    /// Check every key; the error names it.
    pub fn validate(&self) -> Result<(), FilterError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.jerk_mps3) {
            return Err(bad(
                "jerk_mps3",
                format!("must be > 0, got {}", self.jerk_mps3),
            ));
        }
        if !pos(self.gate_sigma) {
            return Err(bad(
                "gate_sigma",
                format!("must be > 0, got {}", self.gate_sigma),
            ));
        }
        if self.max_rejects == 0 {
            return Err(bad("max_rejects", "must be ≥ 1, got 0".into()));
        }
        if self.scatter_measurements == 0 {
            return Err(bad("scatter_measurements", "must be ≥ 1, got 0".into()));
        }
        if !pos(self.stale_ms) {
            return Err(bad(
                "stale_ms",
                format!("must be > 0, got {}", self.stale_ms),
            ));
        }
        if !(self.smoothing_ms.is_finite() && self.smoothing_ms >= 0.0) {
            return Err(bad(
                "smoothing_ms",
                format!("must be ≥ 0, got {}", self.smoothing_ms),
            ));
        }
        Ok(())
    }
}
