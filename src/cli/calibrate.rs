//! `tldv calibrate`: the head's yaw and pitch on the vehicle from straight driving.
//!
//! ```text
//! $ tldv calibrate --config config/slalom.toml --input file:s.tldvrec
//! straight driving used: 6.00 s in 12 windows of 0.5 s (yaw rate checked)
//! # paste into [mounting] (roll cannot be seen from straight driving: measure it):
//! yaw_deg = 1.003     # σ 0.002°
//! pitch_deg = 0.598   # σ 0.001°
//! roll_deg = 0.3      # from the config, not estimated
//! $ tldv calibrate --config config/slalom.toml --input file:s.tldvrec --json
//! {"yaw_deg":1.003,"pitch_deg":0.598,"sigma_yaw_deg":0.002,"sigma_pitch_deg":0.001,"straight_s":6.0,...}
//! ```

use super::run::ConfigArgs;
use anyhow::Result;
use serde::Serialize;

/// Flags of `tldv calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    config: ConfigArgs,
    /// Print one JSON object instead of the `[mounting]` lines.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Json {
    yaw_deg: f64,
    pitch_deg: f64,
    sigma_yaw_deg: f64,
    sigma_pitch_deg: f64,
    straight_s: f64,
    windows: usize,
    roll_deg: f64,
    roll_note: &'static str,
    yaw_rate_checked: bool,
    records: u64,
}

const ROLL_NOTE: &str = "roll cannot be seen from straight driving: measure it";

/// Run the subcommand.
pub fn run(args: Args) -> Result<()> {
    let config = args.config.effective()?;
    let r = crate::tools::calibration::calibrate(&config)?;
    let c = r.calibration;
    if args.json {
        let j = Json {
            yaw_deg: c.yaw_deg,
            pitch_deg: c.pitch_deg,
            sigma_yaw_deg: c.sigma_yaw_deg,
            sigma_pitch_deg: c.sigma_pitch_deg,
            straight_s: c.straight_s,
            windows: c.windows,
            roll_deg: c.roll_deg,
            roll_note: ROLL_NOTE,
            yaw_rate_checked: c.yaw_rate_checked,
            records: r.records,
        };
        outln!("{}", serde_json::to_string(&j)?);
        return Ok(());
    }
    let s = crate::tools::calibration::settings_for(&config);
    outln!(
        "straight driving used: {:.2} s in {} windows of {} s ({})",
        c.straight_s,
        c.windows,
        s.window_s,
        if c.yaw_rate_checked {
            "yaw rate checked"
        } else {
            "NO yaw rate configured: every steady window above the speed threshold was taken as straight"
        }
    );
    outln!("# paste into [mounting] ({ROLL_NOTE}):");
    outln!("yaw_deg = {:.3}     # σ {:.3}°", c.yaw_deg, c.sigma_yaw_deg);
    outln!(
        "pitch_deg = {:.3}   # σ {:.3}°",
        c.pitch_deg,
        c.sigma_pitch_deg
    );
    outln!(
        "roll_deg = {}      # from the config, not estimated",
        c.roll_deg
    );
    Ok(())
}
