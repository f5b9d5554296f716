//! Geometry and sampling flags shared by `design`, `solve` and `error-model`.
//!
//! Precedence: explicit flags override the `[geometry]` table of `--config`, which overrides
//! the paper's defaults (λ 1550 nm, α 55°, θ 45°, fs 10 MHz, N 1024).

use crate::physics::geometry::{Geometry, GeometryConfig};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Beam geometry flags.
#[derive(Debug, Clone, clap::Args)]
pub struct GeometryArgs {
    /// Gateway config file whose `[geometry]` table (and `[dsp]` fs_hz / n) to use.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Laser wavelength λ in nm [default: 1550].
    #[arg(long, value_name = "NM")]
    pub wavelength_nm: Option<f64>,
    /// Janus beam elevation α below the horizontal, degrees [default: 55].
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub alpha_deg: Option<f64>,
    /// Janus beam azimuth θ, degrees [default: 45].
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub theta_deg: Option<f64>,
}

/// Sampling flags.
#[derive(Debug, Clone, clap::Args)]
pub struct SamplingArgs {
    /// Sample rate fs in Hz [default: 10e6].
    #[arg(long, value_name = "HZ")]
    pub fs_hz: Option<f64>,
    /// FFT length N [default: 1024].
    #[arg(long, value_name = "N")]
    pub n: Option<usize>,
}

/// What a config file contributes.
#[derive(Debug, Default)]
pub struct FromConfig {
    /// The `[geometry]` table.
    pub geometry: Option<GeometryConfig>,
    /// `[dsp] fs_hz`.
    pub fs_hz: Option<f64>,
    /// `[dsp] n`.
    pub n: Option<usize>,
}

fn read_config(path: &std::path::Path) -> Result<FromConfig> {
    let text = crate::limits::read_text_file(path, crate::limits::MAX_CONFIG_BYTES)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    let value: toml::Table =
        toml::from_str(&text).with_context(|| format!("{}: invalid TOML", path.display()))?;
    let geometry = value
        .get("geometry")
        .map(|g| g.clone().try_into::<GeometryConfig>())
        .transpose()
        .with_context(|| format!("{}: in [geometry]", path.display()))?;
    let dsp = value.get("dsp").and_then(|d| d.as_table());
    let fs_hz = dsp
        .and_then(|d| d.get("fs_hz"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
    let n = dsp
        .and_then(|d| d.get("n"))
        .and_then(|v| v.as_integer())
        .and_then(|i| usize::try_from(i).ok());
    Ok(FromConfig { geometry, fs_hz, n })
}

impl GeometryArgs {
    /// The config file's contribution (empty without `--config`).
    pub fn config_values(&self) -> Result<FromConfig> {
        match &self.config {
            Some(p) => read_config(p),
            None => Ok(FromConfig::default()),
        }
    }

    /// The effective geometry config.
    pub fn geometry_config(&self, from: &FromConfig) -> GeometryConfig {
        let mut g = from.geometry.clone().unwrap_or_default();
        if let Some(v) = self.wavelength_nm {
            g.wavelength_nm = v;
        }
        if self.alpha_deg.is_some() || self.theta_deg.is_some() {
            g.beams = None;
        }
        if let Some(v) = self.alpha_deg {
            g.alpha_deg = v;
        }
        if let Some(v) = self.theta_deg {
            g.theta_deg = v;
        }
        g
    }

    /// Build the validated geometry.
    pub fn build(&self) -> Result<(Geometry, FromConfig)> {
        let from = self.config_values()?;
        let g = self
            .geometry_config(&from)
            .build()
            .context("invalid beam geometry")?;
        Ok((g, from))
    }
}

impl SamplingArgs {
    /// `(fs_hz, n)` after flags, config and defaults.
    pub fn resolve(&self, from: &FromConfig) -> (f64, usize) {
        (
            self.fs_hz.or(from.fs_hz).unwrap_or(10e6),
            self.n.or(from.n).unwrap_or(1024),
        )
    }
}

/// Print `value` as one JSON object on stdout.
pub fn print_json<T: serde::Serialize>(value: &T) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    serde_json::to_writer(&mut out, value)?;
    writeln!(out)?;
    Ok(())
}
