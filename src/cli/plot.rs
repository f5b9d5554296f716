//! `tldv plot LOG [--dbc F] [--out drive.png|drive.svg] [--signals A,B,…] [--from S --to S]`:
//! a quick-look figure of a drive (see `crate::tools::drive_plot`). LOG is a `candump -L` log, or a
//! laser-head recording (`.tldvrec`, recognised by its magic), which is first run through the
//! gateway pipeline on the head's clock (`--config`, default the embedded one).

use super::see_input::{load_db, open_log};
use crate::head::protocol::recording::FILE_MAGIC;
use crate::tools::decoded_log::DecodedLog;
use crate::tools::drive_plot::{build_figure, write_figure, PlotOptions};
use anyhow::Context;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Flags of this subcommand.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A `candump -L` log (`-` for stdin) or a laser-head recording (`.tldvrec`).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// DBC file (default: the DBC built into tldv, `dbc/tldv.dbc`).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// Output image, .png or .svg.
    #[arg(long, value_name = "FILE", default_value = "drive.png")]
    out: PathBuf,
    /// One panel per listed signal instead of the default panels (comma-separated DBC names).
    #[arg(long, value_name = "A,B,…", value_delimiter = ',')]
    signals: Option<Vec<String>>,
    /// Start of the window, seconds since the first frame.
    #[arg(long, value_name = "S")]
    from: Option<f64>,
    /// End of the window, seconds since the first frame.
    #[arg(long, value_name = "S")]
    to: Option<f64>,
    /// Gateway configuration for a recording (default: the embedded config/default.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn is_recording(path: &Path) -> bool {
    let mut magic = [0u8; 8];
    path.as_os_str() != "-"
        && std::fs::File::open(path)
            .and_then(|mut f| f.read_exact(&mut magic))
            .is_ok()
        && magic == FILE_MAGIC
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let db = load_db(args.dbc.as_deref())?;
    let log = if is_recording(&args.log) {
        let config = match &args.config {
            Some(p) => crate::app::config::Config::load(p)?,
            None => crate::app::config::Config::embedded_default()?,
        };
        let tmp = tempfile::NamedTempFile::new().context("creating a temporary candump log")?;
        let out = tmp.path().to_string_lossy().into_owned();
        let bar = indicatif::ProgressBar::hidden();
        crate::tools::replay::replay_offline(&args.log, config, &out, &bar)
            .with_context(|| format!("running {} through the pipeline", args.log.display()))?;
        DecodedLog::read(open_log(tmp.path())?, db)
            .with_context(|| format!("decoding {}", args.log.display()))?
    } else {
        DecodedLog::read(open_log(&args.log)?, db).map_err(|e| {
            let what = match e {
                crate::tools::decoded_log::DecodedLogError::Read(_) => format!(
                    "reading {} as a candump log (it is not a recording either: no TLDVREC \
                     header)",
                    args.log.display()
                ),
                _ => format!("decoding {}", args.log.display()),
            };
            anyhow::Error::new(e).context(what)
        })?
    };
    let opts = PlotOptions {
        signals: args.signals,
        from: args.from,
        to: args.to,
        title: format!(
            "{} — {} frames, {:.1} s",
            args.log.display(),
            log.frames,
            log.duration()
        ),
    };
    let fig = build_figure(&log, &opts)?;
    write_figure(&fig, &args.out)?;
    eprintln!(
        "tldv plot: wrote {} ({} panels)",
        args.out.display(),
        fig.panels.len()
    );
    Ok(())
}
