//! `tldv error-model`: vx error from bump and heave, eq. 19 next to full simulation.

use super::geometry_args::{print_json, GeometryArgs};
use crate::physics::geometry::Attitude;
use crate::physics::solve::{relative_error_eq19, simulated_relative_error};
use anyhow::Result;
use nalgebra::Vector3;
use serde::Serialize;

/// Flags of `tldv error-model`. Velocities are body frame: X forward, Y right, Z down, so
/// the paper's upward heave of 0.2 m/s is `--vz-mps -0.2`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Forward speed vx, m/s.
    #[arg(long, value_name = "MPS", allow_negative_numbers = true)]
    vx_mps: f64,
    /// Lateral speed vy, m/s (the error does not depend on it).
    #[arg(
        long,
        value_name = "MPS",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    vy_mps: f64,
    /// Vertical speed vz, m/s, positive down (paper's upward heave = −vz).
    #[arg(long, value_name = "MPS", allow_negative_numbers = true)]
    vz_mps: f64,
    /// Bump (pitch) angle β, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    bump_deg: f64,
    /// Shake (roll) angle φ, degrees (the error does not depend on it).
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    roll_deg: f64,
    #[command(flatten)]
    geometry: GeometryArgs,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Output {
    relative_error: f64,
    simulated_relative_error: f64,
    relative_error_percent: f64,
    vx_mps: f64,
    vz_mps: f64,
    bump_deg: f64,
    roll_deg: f64,
}

/// Run `tldv error-model`.
pub fn run(args: Args) -> Result<()> {
    for (name, v) in [
        ("--vx-mps", args.vx_mps),
        ("--vy-mps", args.vy_mps),
        ("--vz-mps", args.vz_mps),
        ("--bump-deg", args.bump_deg),
        ("--roll-deg", args.roll_deg),
    ] {
        anyhow::ensure!(v.is_finite(), "{name} must be a finite number, got {v}");
    }
    anyhow::ensure!(
        args.vx_mps != 0.0,
        "--vx-mps must be non-zero: the error is relative to vx"
    );
    anyhow::ensure!(
        args.bump_deg.abs() < 90.0,
        "--bump-deg must lie in (−90, 90)"
    );
    let (geometry, _) = args.geometry.build()?;
    let att = Attitude::from_degrees(args.bump_deg, args.roll_deg);
    let eq19 = relative_error_eq19(args.vx_mps, args.vz_mps, att.pitch_rad);
    let sim = simulated_relative_error(
        &geometry,
        Vector3::new(args.vx_mps, args.vy_mps, args.vz_mps),
        &att,
    )?;
    let out = Output {
        relative_error: eq19,
        simulated_relative_error: sim,
        relative_error_percent: eq19 * 100.0,
        vx_mps: args.vx_mps,
        vz_mps: args.vz_mps,
        bump_deg: args.bump_deg,
        roll_deg: args.roll_deg,
    };
    if args.json {
        return print_json(&out);
    }
    outln!(
        "eq. 19  Δvx/vx = −(vz/vx)·tan β = {:+.6} ({:+.4} %)",
        eq19,
        eq19 * 100.0
    );
    outln!(
        "simulated (rotated beams, eq. 17) = {:+.6} ({:+.4} %)",
        sim,
        sim * 100.0
    );
    outln!("(body frame, Z down: the paper's upward heave v_up is −vz)");
    Ok(())
}
