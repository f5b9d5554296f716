//! `[[heads]]` and `[fusion]`: several laser heads on one rigid body (issue 24).
//!
//! ```toml
//! [[heads]]
//! name = "front"
//! source = "udp://0.0.0.0:5701"
//! [heads.mounting]
//! position_m = [1.4, 0.0, 0.5]
//! yaw_deg = 0.4
//!
//! [[heads]]
//! name = "rear"
//! source = "udp://0.0.0.0:5702"
//! geometry = { wavelength_nm = 1550.0, alpha_deg = 55.0, theta_deg = 45.0 }   # its own
//! [heads.mounting]
//! position_m = [-1.4, 0.0, 0.5]
//!
//! [fusion]            # optional: the rigid-body filter's settings (defaults shown)
//! gate_sigma = 5.0
//! stale_ms = 50.0
//! ```
//!
//! Each head has a `name`, an input `source` (any input of the gateway, as `input.source`),
//! optionally its own `[heads.geometry]` and `[heads.dsp]` (default: the top-level
//! `[geometry]` and `[dsp]`), and its own `[heads.mounting]` (required). Everything else
//! (`[input]` settings but the source, `[gating]`, `[filter]`, `[ambiguity]`, `[output]`,
//! …) is shared. Without `[[heads]]` the config is the one-head config it always was. With
//! it, `input.source` and a top-level `[mounting]` are not used: giving `[mounting]` is an
//! error, so a mounting is never silently ignored.
//!
//! [`Config::head_configs`] gives each head the one-head config it runs with (the shared
//! settings, its source, geometry, dsp and mounting): per head the gateway builds the same
//! pipeline and tracker as for one head, and then fuses their velocities
//! ([`crate::gateway::fused`]).

use super::{Config, ConfigError, InputSource};
use crate::dsp::EstimatorConfig;
use crate::fusion::{FusionSettings, MAX_HEADS};
use crate::physics::geometry::GeometryConfig;
use crate::vehicle::MountingConfig;
use serde::{Deserialize, Serialize};

/// One `[[heads]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadConfig {
    /// Unique name (ASCII letters, digits, `_`, `-`; at most 16 characters).
    pub name: String,
    /// Its input (the forms of `input.source`).
    pub source: InputSource,
    /// Its beam geometry (default: `[geometry]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometry: Option<GeometryConfig>,
    /// Its estimator settings (default: `[dsp]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dsp: Option<EstimatorConfig>,
    /// Where it sits on the vehicle and how it is turned.
    pub mounting: MountingConfig,
}

/// The `[fusion]` table: [`FusionSettings`] as TOML keys.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// See [`FusionSettings::jerk_mps3`].
    pub jerk_mps3: f64,
    /// See [`FusionSettings::angular_jerk_radps3`].
    pub angular_jerk_radps3: f64,
    /// See [`FusionSettings::gate_sigma`].
    pub gate_sigma: f64,
    /// See [`FusionSettings::disagree_after`].
    pub disagree_after: u32,
    /// See [`FusionSettings::stale_ms`].
    pub stale_ms: f64,
    /// See [`FusionSettings::min_separation_m`].
    pub min_separation_m: f64,
    /// See [`FusionSettings::unobserved_rate_sigma_radps`].
    pub unobserved_rate_sigma_radps: f64,
    /// With `[vehicle]` giving a yaw rate: its σ as a measurement of the body's yaw rate,
    /// deg/s (a gyro's bias included: a few tenths of a °/s is common); `0`: not fused.
    pub vehicle_yaw_sigma_dps: f64,
    /// The point whose velocity `TLDV_Velocity` and `TLDV_Angles` carry (vehicle axes, m).
    /// Default: the vehicle origin in X and Y, at the heads' mean height. Two heads along X
    /// cannot see the roll rate, and a roll rate moves a point above or below them
    /// sideways: the vy of a point not at the heads' height is then not determined (sent
    /// invalid), so reference points of a two-head car belong at the heads' height too.
    pub output_point_m: Option<[f64; 3]>,
}

impl Default for FusionConfig {
    fn default() -> Self {
        let s = FusionSettings::default();
        FusionConfig {
            jerk_mps3: s.jerk_mps3,
            angular_jerk_radps3: s.angular_jerk_radps3,
            gate_sigma: s.gate_sigma,
            disagree_after: s.disagree_after,
            stale_ms: s.stale_ms,
            min_separation_m: s.min_separation_m,
            unobserved_rate_sigma_radps: s.unobserved_rate_sigma_radps,
            vehicle_yaw_sigma_dps: DEFAULT_VEHICLE_YAW_SIGMA_DPS,
            output_point_m: None,
        }
    }
}

impl FusionConfig {
    /// The point `TLDV_Velocity` carries (see [`FusionConfig::output_point_m`]) for heads
    /// at `positions`.
    pub fn output_point(&self, positions: &[[f64; 3]]) -> [f64; 3] {
        self.output_point_m.unwrap_or_else(|| {
            let n = positions.len().max(1) as f64;
            [0.0, 0.0, positions.iter().map(|p| p[2]).sum::<f64>() / n]
        })
    }

    /// The filter settings.
    pub fn settings(&self) -> FusionSettings {
        FusionSettings {
            jerk_mps3: self.jerk_mps3,
            angular_jerk_radps3: self.angular_jerk_radps3,
            gate_sigma: self.gate_sigma,
            disagree_after: self.disagree_after,
            stale_ms: self.stale_ms,
            min_separation_m: self.min_separation_m,
            unobserved_rate_sigma_radps: self.unobserved_rate_sigma_radps,
        }
    }
}

/// Default `fusion.vehicle_yaw_sigma_dps`: a vehicle gyro's noise and bias together.
pub const DEFAULT_VEHICLE_YAW_SIGMA_DPS: f64 = 0.3;

/// Longest head name (it is shown in logs and `tldv ctl status`).
pub const MAX_HEAD_NAME: usize = 16;

impl Config {
    /// Whether the config fuses several heads (`[[heads]]` given).
    pub fn is_fused(&self) -> bool {
        !self.heads.is_empty()
    }

    /// Per head, in `[[heads]]` order: its name and the one-head config it runs with. A
    /// config without `[[heads]]` gives itself, named `head`.
    pub fn head_configs(&self) -> Vec<(String, Config)> {
        if self.heads.is_empty() {
            return vec![("head".into(), self.clone())];
        }
        self.heads
            .iter()
            .map(|h| {
                let mut c = self.clone();
                c.heads.clear();
                c.input.source = h.source.clone();
                if let Some(g) = &h.geometry {
                    c.geometry = g.clone();
                }
                if let Some(d) = &h.dsp {
                    c.dsp = d.clone();
                }
                c.mounting = Some(h.mounting);
                c.origin = format!("{} [[heads]] {}", self.origin, h.name);
                (h.name.clone(), c)
            })
            .collect()
    }

    /// `[[heads]]` and `[fusion]`: names unique and well formed, each head's own config
    /// valid, no two heads on one listening input, the filter's settings in range.
    pub(crate) fn validate_heads(&self) -> Result<(), ConfigError> {
        if let Err(e) = self.fusion.settings().validate() {
            return Err(self.invalid_key("fusion", e.to_string()));
        }
        let g = self.fusion.vehicle_yaw_sigma_dps;
        if !(g.is_finite() && g >= 0.0) {
            return Err(self.invalid_key(
                "fusion.vehicle_yaw_sigma_dps",
                format!("= {g} must be ≥ 0 deg/s (0: the vehicle yaw rate is not fused)"),
            ));
        }
        if self
            .fusion
            .output_point_m
            .is_some_and(|p| p.iter().any(|v| !v.is_finite()))
        {
            return Err(self.invalid_key("fusion.output_point_m", "must be finite (m)"));
        }
        if self.heads.is_empty() {
            return Ok(());
        }
        if self.heads.len() > MAX_HEADS {
            return Err(self.invalid_key(
                "heads",
                format!("{} heads, at most {MAX_HEADS}", self.heads.len()),
            ));
        }
        if self.mounting.is_some() {
            return Err(self.invalid_key(
                "mounting",
                "is not used with [[heads]]: give each head its own [heads.mounting]",
            ));
        }
        let mut seen: Vec<&str> = Vec::new();
        let mut sources: Vec<String> = Vec::new();
        for (i, h) in self.heads.iter().enumerate() {
            let key = format!("heads[{i}].name");
            let ok = !h.name.is_empty()
                && h.name.len() <= MAX_HEAD_NAME
                && h.name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
            if !ok {
                return Err(self.invalid_key(
                    &key,
                    format!(
                        "= {:?}: 1 to {MAX_HEAD_NAME} ASCII letters, digits, `_` or `-`",
                        h.name
                    ),
                ));
            }
            if seen.contains(&h.name.as_str()) {
                return Err(self.invalid_key(&key, format!("= {:?} is used twice", h.name)));
            }
            seen.push(&h.name);
            let listens = matches!(
                h.source,
                InputSource::Udp(_) | InputSource::Tcp(_) | InputSource::Unix(_)
            );
            let s = h.source.to_string();
            if (listens || h.source == InputSource::Stdin) && sources.contains(&s) {
                return Err(self.invalid_key(
                    &format!("heads[{i}].source"),
                    format!("= {s} is another head's input too: each head needs its own"),
                ));
            }
            sources.push(s);
            if let InputSource::Can(_) = h.source {
                return Err(self.invalid_key(
                    &format!("heads[{i}].source"),
                    "a `can:` head is not supported in [[heads]] yet (TLDV_HeadDoppler has no \
                     head index)",
                ));
            }
        }
        for (_, c) in self.head_configs() {
            c.validate()?;
        }
        Ok(())
    }

    fn invalid_key(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            file: self.origin.clone(),
            key: key.to_string(),
            message: message.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"
[[heads]]
name = "front"
source = "udp://127.0.0.1:5701"
[heads.mounting]
position_m = [1.4, 0.0, 0.5]
yaw_deg = 0.5

[[heads]]
name = "rear"
source = "udp://127.0.0.1:5702"
[heads.mounting]
position_m = [-1.4, 0.0, 0.5]
"#;

    fn err(text: &str) -> String {
        Config::from_toml(text, "t.toml").unwrap_err().to_string()
    }

    #[test]
    fn two_heads_give_two_one_head_configs() {
        let c = Config::from_toml(TWO, "t.toml").unwrap();
        assert!(c.is_fused());
        let heads = c.head_configs();
        assert_eq!(heads.len(), 2);
        assert_eq!(heads[0].0, "front");
        assert_eq!(heads[1].1.input.source.to_string(), "udp://127.0.0.1:5702");
        assert_eq!(heads[0].1.mounting.unwrap().yaw_deg, 0.5);
        assert!(heads[1].1.heads.is_empty());
        // One head is today's config.
        let one = Config::embedded_default().unwrap();
        assert!(!one.is_fused());
        assert_eq!(one.head_configs()[0].1, one);
    }

    #[test]
    fn bad_heads_are_errors_naming_the_key() {
        let dup = TWO.replace("\"rear\"", "\"front\"");
        assert!(err(&dup).contains("heads[1].name"), "{}", err(&dup));
        let same = TWO.replace("5702", "5701");
        assert!(err(&same).contains("heads[1].source"), "{}", err(&same));
        let bad = TWO.replace("\"rear\"", "\"re ar\"");
        assert!(err(&bad).contains("heads[1].name"));
        let with_mounting = format!("[mounting]\nyaw_deg = 1.0\n{TWO}");
        assert!(err(&with_mounting).contains("mounting"));
        let no_mounting = r#"
[[heads]]
name = "front"
source = "udp://127.0.0.1:5701"
"#;
        assert!(
            err(no_mounting).contains("mounting"),
            "{}",
            err(no_mounting)
        );
        let typo = TWO.replace("yaw_deg = 0.5", "yaw_dge = 0.5");
        assert!(err(&typo).contains("yaw_dge"));
        let bad_mount = TWO.replace("yaw_deg = 0.5", "yaw_deg = 400.0");
        assert!(err(&bad_mount).contains("yaw_deg"), "{}", err(&bad_mount));
        let gate = format!("{TWO}\n[fusion]\ngate_sigma = -1.0\n");
        assert!(err(&gate).contains("gate_sigma"), "{}", err(&gate));
        let can = TWO.replace("udp://127.0.0.1:5702", "can:vcan1");
        assert!(err(&can).contains("can:"), "{}", err(&can));
    }
}
