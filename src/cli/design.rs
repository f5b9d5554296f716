//! `tldv design`: the paper's §4 design figures for a geometry and sampling plan.

use super::geometry_args::{print_json, GeometryArgs, SamplingArgs};
use crate::ambiguity::{TrackingLimits, TrackingRange};
use crate::app::design::{design, tracking, DesignReport, SamplingPlan};
use crate::head::sampling::SamplingMode;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// How the head samples the beat signal.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SamplingKind {
    /// Real samples, no optical shift (sign assumed).
    Real,
    /// Real samples with an optical shift (`--shift-hz`).
    RealShift,
    /// Complex I/Q samples.
    Iq,
}

/// Flags of `tldv design`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    geometry: GeometryArgs,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// Sampling kind: decides the unambiguous speed range.
    #[arg(long, value_enum, default_value = "real")]
    sampling_kind: SamplingKind,
    /// Optical frequency shift in Hz (with `--sampling-kind real-shift`).
    #[arg(long, value_name = "HZ")]
    shift_hz: Option<f64>,
    /// Target velocity resolution for γ_max and α_max, m/s.
    #[arg(long, value_name = "MPS", default_value_t = 0.01)]
    velocity_resolution_mps: f64,
    /// Acceleration limit for the range with tracking, m/s² (`[ambiguity]
    /// max_longitudinal_accel_mps2`).
    #[arg(long, value_name = "MPS2", default_value_t = 15.0)]
    max_accel_mps2: f64,
    /// Blocks (measurements) per second the head sends.
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    block_rate_hz: f64,
    /// Longest dropout of all beams that tracking must bridge, ms.
    #[arg(long, value_name = "MS", default_value_t = 20.0)]
    max_dropout_ms: f64,
    /// The vehicle's top speed, m/s (`[ambiguity] max_speed_mps`).
    #[arg(long, value_name = "MPS", default_value_t = 100.0)]
    max_speed_mps: f64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Also write the paper's Fig. 4 and Fig. 5 (PNG and SVG) into this folder.
    #[arg(long, value_name = "DIR")]
    plot_dir: Option<PathBuf>,
}

/// Run `tldv design`.
pub fn run(args: Args) -> Result<()> {
    let (geometry, from) = args.geometry.build()?;
    let (fs_hz, n) = args.sampling.resolve(&from);
    let sampling = match (args.sampling_kind, args.shift_hz) {
        (SamplingKind::Real, None) => SamplingMode::RealUnsigned,
        (SamplingKind::Iq, None) => SamplingMode::Iq,
        (SamplingKind::RealShift, Some(shift_hz)) => SamplingMode::RealShift { shift_hz },
        (SamplingKind::RealShift, None) => {
            anyhow::bail!("--sampling-kind real-shift needs --shift-hz")
        }
        (_, Some(_)) => {
            anyhow::bail!("--shift-hz is only meaningful with --sampling-kind real-shift")
        }
    };
    let plan = SamplingPlan { fs_hz, n, sampling };
    let r = design(&geometry, &plan, args.velocity_resolution_mps)?;
    let limits = TrackingLimits {
        max_accel_mps2: args.max_accel_mps2,
        block_rate_hz: args.block_rate_hz,
        max_dropout_s: args.max_dropout_ms * 1e-3,
        max_speed_mps: args.max_speed_mps,
    };
    let t = tracking(&geometry, &plan, &r, &limits)?;
    if let Some(dir) = &args.plot_dir {
        let files = crate::tools::plots::write_figures(dir, &geometry)
            .with_context(|| format!("writing figures to {}", dir.display()))?;
        for f in files {
            eprintln!("wrote {}", f.display());
        }
    }
    if args.json {
        return print_json(&WithTracking {
            report: &r,
            tracking: t,
        });
    }
    outln!(
        "TLDV design ({} beams, λ = {} nm, fs = {} Hz, N = {})",
        r.beam_count,
        r.wavelength_nm,
        fs_hz,
        n
    );
    outln!("  beam   γx (deg)   γy (deg)   γz (deg)");
    for (i, b) in r.beams.iter().enumerate() {
        outln!(
            "  {:>4}   {:>8.3}   {:>8.3}   {:>8.3}",
            i + 1,
            b.gamma_x_deg,
            b.gamma_y_deg,
            b.gamma_z_deg
        );
    }
    outln!(
        "  sensitivity S = 4 cos γx2 / λ   {:.6e} Hz/(m/s) = {:.4} kHz/(cm/s)",
        r.sensitivity_hz_per_mps,
        r.sensitivity_khz_per_cmps
    );
    outln!(
        "  frequency resolution F = fs/N   {:.3} Hz",
        r.frequency_resolution_hz
    );
    let [x, y, z] = r.velocity_resolution_mps;
    outln!("  velocity resolution x/y/z       {x:.5} / {y:.5} / {z:.5} m/s");
    outln!(
        "  for {} m/s resolution:  γ_max = {:.3}°, α_max = {}",
        r.target_resolution_mps,
        r.gamma_max_deg,
        r.alpha_max_deg
            .map_or("none (θ too far from 45°)".to_string(), |a| format!(
                "{a:.3}°"
            ))
    );
    outln!(
        "  unambiguous Doppler band        {:.0} … {:.0} Hz ({})",
        r.doppler_band_hz.0,
        r.doppler_band_hz.1,
        sampling
    );
    outln!(
        "  max speed straight ahead        {:.3} m/s",
        r.max_speed_mps
    );
    outln!(
        "  max speed, any heading          {:.3} m/s",
        r.max_speed_any_heading_mps
    );
    outln!(
        "  condition number of M           {:.4}",
        r.condition_number
    );
    let factor = crate::ambiguity::AmbiguityConfig::default().start_above_band_factor;
    print_tracking(&t, &limits, sampling, r.max_speed_mps, factor)?;
    Ok(())
}

/// The design report with the tracking figures, as one JSON object.
#[derive(serde::Serialize)]
struct WithTracking<'a> {
    #[serde(flatten)]
    report: &'a DesignReport,
    tracking: TrackingRange,
}

/// The range-with-tracking lines shared by `tldv design` and `tldv check`.
///
/// `edge_mps`: the band edge straight ahead; `start_factor`: `[ambiguity]
/// start_above_band_factor`.
pub fn print_tracking(
    t: &TrackingRange,
    limits: &TrackingLimits,
    sampling: SamplingMode,
    edge_mps: f64,
    start_factor: f64,
) -> Result<()> {
    outln!(
        "  tracking beyond the band        steps ≤ {:.3} m/s along a beam between accepted blocks",
        t.max_step_along_beam_mps
    );
    outln!(
        "    longest gap bridged           {:.1} ms at {} m/s² ({:.0} blocks at {} Hz; \
         up to {:.0} m/s² with no dropout)",
        t.max_gap_ms,
        limits.max_accel_mps2,
        t.max_gap_blocks,
        limits.block_rate_hz,
        t.max_accel_tracked_mps2
    );
    if t.dropout_bridged {
        outln!(
            "    speed range with tracking     {:.3} m/s (top speed), with dropouts ≤ {} ms",
            t.tracked_speed_mps,
            t.dropout_ms
        );
    } else {
        outln!(
            "    speed range with tracking     {:.3} m/s only: a {} ms dropout is longer than \
             tracking bridges",
            t.tracked_speed_mps,
            t.dropout_ms
        );
    }
    let fast = start_factor * edge_mps;
    if sampling == SamplingMode::Iq {
        outln!(
            "    start above the band          up to {fast:.3} m/s ({start_factor}× the edge) reads \
             as a fast reverse speed or lies beyond the start-up assumption: no valid velocity \
             until a coarse speed ([vehicle] speed) resolves it; a start in band locks at once"
        );
    } else {
        outln!(
            "    start above the band          up to {fast:.3} m/s ({start_factor}× the edge) folds \
             onto a lower speed: refused as ambiguous, no valid velocity until a coarse speed \
             ([vehicle] speed) resolves it; without one a start-up reading locks only below \
             {:.3} m/s (its mirror is then faster than the start-up assumption) and is \
             tracked from there",
            (2.0 - start_factor) * edge_mps
        );
    }
    if sampling == SamplingMode::Iq {
        return Ok(());
    }
    outln!(
        "    at the fold                   a line within 2.5 widths (3 bins) of a fold is sent \
         with σ widened over it and bridged by the approach's acceleration; a side it cannot \
         decide (hovering at the fold) is invalid until the lock is acquired again"
    );
    Ok(())
}
