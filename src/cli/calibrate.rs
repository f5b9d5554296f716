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
//! $ tldv calibrate --config /etc/tldv/vehicle.toml --write-config /etc/tldv/vehicle.toml
//! calibrating live on udp://0.0.0.0:5555: drive straight at a steady speed; Ctrl-C ends
//! straight 2.5 s (5 windows), yaw 1.004° ± 0.012°, pitch 0.597° ± 0.006°
//! …
//! ```
//!
//! A live input (UDP, TCP, unix or CAN head) is calibrated live: progress once a second on
//! stderr, until both σ reach `--sigma-deg`, `--max-s` passes, or Ctrl-C. `--write-config F`
//! writes the angles into F's `[mounting]`, keeping its comments and layout.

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
    /// Live input: stop once the σ of both yaw and pitch are at most this, degrees.
    #[arg(long, value_name = "DEG", default_value_t = 0.01)]
    sigma_deg: f64,
    /// Live input: stop after this many seconds at the latest.
    #[arg(long, value_name = "S")]
    max_s: Option<f64>,
    /// Write the yaw and pitch into this config file's `[mounting]` (comments and layout
    /// kept; written atomically).
    #[arg(long, value_name = "FILE")]
    write_config: Option<std::path::PathBuf>,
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
    if !(args.sigma_deg.is_finite() && args.sigma_deg > 0.0) {
        anyhow::bail!(
            "--sigma-deg {}: must be a positive number of degrees",
            args.sigma_deg
        );
    }
    if let Some(m) = args.max_s {
        if !(m.is_finite() && m > 0.0) {
            anyhow::bail!("--max-s {m}: must be a positive number of seconds");
        }
    }
    if config.is_fused() {
        return run_heads(&config, &args);
    }
    let r = if crate::tools::calibration::is_live(&config) {
        eprintln!(
            "calibrating live on {}: drive straight at a steady speed; Ctrl-C ends",
            config.input.source
        );
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?;
        let r = rt.block_on(crate::tools::calibration::calibrate_live(
            &config,
            args.sigma_deg,
            args.max_s,
            async {
                let _ = tokio::signal::ctrl_c().await;
            },
            |p| {
                let est = match (p.yaw_deg, p.sigma_yaw_deg, p.pitch_deg, p.sigma_pitch_deg) {
                    (Some(y), Some(sy), Some(q), Some(sq)) => {
                        format!(", yaw {y:.3}° ± {sy:.3}°, pitch {q:.3}° ± {sq:.3}°")
                    }
                    _ => String::new(),
                };
                eprintln!(
                    "straight {:.1} s ({} windows, {} measurements){est}",
                    p.straight_s.abs(),
                    p.windows,
                    p.samples
                );
            },
        ));
        rt.shutdown_background();
        r?
    } else {
        crate::tools::calibration::calibrate(&config)?
    };
    let c = r.calibration;
    if let Some(f) = &args.write_config {
        write_config(f, &c)?;
        eprintln!(
            "wrote yaw_deg and pitch_deg into [mounting] of {}",
            f.display()
        );
    }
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
    print_angles(&c)?;
    outln!(
        "roll_deg = {}      # from the config, not estimated",
        c.roll_deg
    );
    Ok(())
}

/// The `yaw_deg` and `pitch_deg` lines to paste into a mounting table.
fn print_angles(c: &crate::vehicle::Calibration) -> Result<()> {
    outln!("yaw_deg = {:.3}     # σ {:.3}°", c.yaw_deg, c.sigma_yaw_deg);
    outln!(
        "pitch_deg = {:.3}   # σ {:.3}°",
        c.pitch_deg,
        c.sigma_pitch_deg
    );
    Ok(())
}

/// `tldv calibrate` of a `[[heads]]` config: each head's yaw and pitch from the one drive,
/// then the agreement check; exit status 1 when a head disagrees.
fn run_heads(config: &crate::app::config::Config, args: &Args) -> Result<()> {
    if args.write_config.is_some() {
        anyhow::bail!(
            "--write-config edits [mounting]; with [[heads]] paste each head's lines into its \
             [heads.mounting]"
        );
    }
    if config
        .head_configs()
        .iter()
        .any(|(_, c)| crate::tools::calibration::is_live(c))
    {
        anyhow::bail!(
            "with [[heads]], calibrate from a recording of each head (source = \"file:…\"); \
             live calibration takes one head at a time (a one-head config per head)"
        );
    }
    let r = crate::tools::calibration::calibrate_heads(config)?;
    if args.json {
        let heads: Vec<_> = r
            .heads
            .iter()
            .zip(&r.agreement)
            .map(|(h, a)| {
                let c = h.run.calibration;
                serde_json::json!({
                    "name": h.name, "yaw_deg": c.yaw_deg, "pitch_deg": c.pitch_deg,
                    "sigma_yaw_deg": c.sigma_yaw_deg, "sigma_pitch_deg": c.sigma_pitch_deg,
                    "straight_s": c.straight_s, "windows": c.windows, "roll_deg": c.roll_deg,
                    "yaw_rate_checked": c.yaw_rate_checked, "records": h.run.records,
                    "accepted": a.accepted, "rejected": a.rejected, "flagged": a.flagged,
                    "agrees": a.agrees,
                })
            })
            .collect();
        outln!(
            "{}",
            serde_json::json!({ "heads": heads, "roll_note": ROLL_NOTE })
        );
    } else {
        for (h, a) in r.heads.iter().zip(&r.agreement) {
            let c = h.run.calibration;
            outln!(
                "# [[heads]] {}: {:.2} s of straight driving in {} windows ({}); \
                 paste into its [heads.mounting]:",
                h.name,
                c.straight_s,
                c.windows,
                if c.yaw_rate_checked {
                    "yaw rate checked"
                } else {
                    "NO yaw rate configured: steady windows taken as straight"
                }
            );
            print_angles(&c)?;
            outln!(
                "# agreement with the other heads (calibrated): {} accepted, {} rejected, \
                 flagged {} times: {}",
                a.accepted,
                a.rejected,
                a.flagged,
                if a.agrees { "agrees" } else { "DISAGREES" }
            );
        }
    }
    if let Some(a) = r.agreement.iter().find(|a| !a.agrees) {
        anyhow::bail!(
            "head {} contradicts the others' rigid-body solution ({} of {} measurements \
             rejected, flagged {} times): check its mounting, lever arm and wavelength",
            a.name,
            a.rejected,
            a.accepted + a.rejected,
            a.flagged
        );
    }
    Ok(())
}

/// Edit `[mounting]` of the config file `path` (atomically: a temporary file renamed over it).
fn write_config(path: &std::path::Path, c: &crate::vehicle::Calibration) -> Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--write-config: cannot read {}", path.display()))?;
    let edited = crate::tools::calibration::write_mounting(&text, c)
        .map_err(|e| anyhow::anyhow!("--write-config {}: {e}", path.display()))?;
    // The result must still be a valid config.
    crate::app::config::Config::from_toml(&edited, &path.display().to_string())
        .and_then(|cfg| cfg.validate().map(|()| cfg))
        .with_context(|| {
            format!(
                "--write-config: the edited {} would not be valid",
                path.display()
            )
        })?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("--write-config: cannot write in {}", dir.display()))?;
    tmp.write_all(edited.as_bytes())?;
    tmp.as_file().sync_all()?;
    if let Ok(m) = std::fs::metadata(path) {
        let _ = std::fs::set_permissions(tmp.path(), m.permissions());
    }
    tmp.persist(path)
        .map_err(|e| e.error)
        .with_context(|| format!("--write-config: cannot replace {}", path.display()))?;
    Ok(())
}
