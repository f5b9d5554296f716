//! `tldv solve`: three (or N) Doppler shifts → body-frame velocity, slip and pitch angles.

use super::geometry_args::{print_json, GeometryArgs};
use crate::physics::solve::Solver;
use anyhow::{Context, Result};
use serde::Serialize;

/// Flags of `tldv solve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Signed Doppler shifts of the beams in Hz, comma-separated (F1,F2,F3).
    #[arg(
        long,
        value_name = "F1,F2,F3",
        value_delimiter = ',',
        required = true,
        allow_hyphen_values = true
    )]
    doppler_hz: Vec<f64>,
    #[command(flatten)]
    geometry: GeometryArgs,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// JSON output of `tldv solve`.
#[derive(Debug, Serialize)]
struct Output {
    vx_mps: f64,
    vy_mps: f64,
    vz_mps: f64,
    speed_mps: f64,
    slip_angle_deg: f64,
    pitch_angle_deg: Option<f64>,
    level_speed_mps: f64,
    residual_rms_hz: Option<f64>,
}

/// Run `tldv solve`.
pub fn run(args: Args) -> Result<()> {
    let (geometry, _) = args.geometry.build()?;
    let solver = Solver::new(&geometry)?;
    let sol = solver
        .solve(&args.doppler_hz)
        .context("cannot solve for velocity")?;
    let v = sol.velocity;
    let out = Output {
        vx_mps: v.x,
        vy_mps: v.y,
        vz_mps: v.z,
        speed_mps: v.x.hypot(v.y),
        slip_angle_deg: v.y.atan2(v.x).to_degrees(),
        pitch_angle_deg: sol.pitch_angle().map(f64::to_degrees),
        level_speed_mps: v.x.hypot(v.z).copysign(v.x),
        residual_rms_hz: sol.residual_rms_hz,
    };
    if args.json {
        return print_json(&out);
    }
    outln!("vx    {:>12.5} m/s", out.vx_mps);
    outln!("vy    {:>12.5} m/s", out.vy_mps);
    outln!("vz    {:>12.5} m/s   (body Z points down)", out.vz_mps);
    outln!("speed {:>12.5} m/s   (hypot(vx, vy))", out.speed_mps);
    outln!("slip  {:>12.5} deg   (atan2(vy, vx))", out.slip_angle_deg);
    match out.pitch_angle_deg {
        Some(p) => outln!("pitch {p:>12.5} deg   (eq. 18: atan(vz/vx), assumes no heave)"),
        None => outln!("pitch          n/a   (vx = 0)"),
    }
    outln!(
        "level {:>12.5} m/s   (eq. 17: vx / cos β)",
        out.level_speed_mps
    );
    if let Some(r) = out.residual_rms_hz {
        outln!(
            "residual {r:>9.3} Hz RMS (least squares over {} beams)",
            geometry.beam_count()
        );
    }
    Ok(())
}
