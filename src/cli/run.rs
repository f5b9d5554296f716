//! `tldv run`: the gateway service.

use crate::app::config::{Config, InputSource, OutputTarget, Targets};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Config flags shared by `tldv run` and `tldv check`.
#[derive(Debug, clap::Args)]
pub struct ConfigArgs {
    /// Configuration file [default: the embedded config/default.toml: simulated head,
    /// candump lines on stdout].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Output: a CAN interface (`can0`, `vcan0`), `log:PATH`, or `log:-` (stdout); give it
    /// more than once for several outputs at once. Overrides `output.target`.
    #[arg(long, value_name = "TARGET", value_parser = OutputTarget::parse)]
    pub output: Vec<OutputTarget>,
    /// Input source, overriding `input.source` (e.g. `udp://127.0.0.1:5555`, `sim:cornering`,
    /// `file:run.rec`, `can:vcan1`).
    #[arg(long, value_name = "SOURCE", value_parser = InputSource::parse)]
    pub input: Option<InputSource>,
    /// Pace of file:/sim:/stdin inputs: realtime or fast (on the head's clock). Overrides
    /// `input.pace`.
    #[arg(long, value_name = "PACE")]
    pub pace: Option<crate::app::config::Pace>,
}

/// Flags of `tldv run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    config: ConfigArgs,
    /// Record the drive: every head record as received into PATH (a recording, as
    /// `tldv simulate --out` writes), the vehicle-bus frames used into PATH.vehicle.log.
    /// PATH may hold a UTC time pattern (%Y%m%d-%H%M%S). Overrides `record.path`.
    #[arg(long, value_name = "PATH")]
    record: Option<String>,
    /// The local command socket for `tldv ctl` (mode `control.socket_mode`, default 0660).
    /// Overrides `control.socket`.
    #[arg(long, value_name = "PATH")]
    control: Option<PathBuf>,
}

impl ConfigArgs {
    /// Load the config named by `--config` (or the embedded default) and apply overrides.
    pub fn effective(&self) -> Result<Config> {
        let mut c = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::embedded_default()?,
        };
        if !self.output.is_empty() {
            c.output.target =
                Targets::new(self.output.clone()).map_err(|e| anyhow::anyhow!("--output: {e}"))?;
        }
        if let Some(i) = &self.input {
            c.input.source = i.clone();
        }
        if let Some(p) = self.pace {
            c.input.pace = p;
        }
        c.validate()
            .with_context(|| "after applying command-line overrides")?;
        Ok(c)
    }
}

async fn shutdown_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    let term = signal(SignalKind::terminate());
    let int = signal(SignalKind::interrupt());
    match (term, int) {
        (Ok(mut t), Ok(mut i)) => {
            tokio::select! {
                _ = t.recv() => {}
                _ = i.recv() => {}
            }
        }
        _ => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// Run `tldv run`.
pub fn run(args: Args) -> Result<()> {
    let mut config = args.config.effective()?;
    if let Some(p) = args.record {
        match config.record.as_mut() {
            Some(r) => r.path = p,
            None => {
                config.record = Some(crate::app::config::RecordConfig {
                    path: p,
                    max_mb: None,
                    keep: None,
                })
            }
        }
    }
    if let Some(p) = args.control {
        match config.control.as_mut() {
            Some(c) => c.socket = Some(p),
            None => {
                config.control = Some(crate::app::config::ControlConfig {
                    socket: Some(p),
                    socket_mode: 0o660,
                    state_file: None,
                })
            }
        }
    }
    config
        .validate()
        .context("after applying --record / --control")?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let summary = rt.block_on(crate::service::run(config, shutdown_signal()))?;
    // Every counter, including the senders rejected by sender control (it was missing).
    tracing::info!("done: {summary}");
    // Every input task has ended (`service::run` shut them down). Only tokio's stdin reader
    // can still sit in a read on its blocking-pool thread (a blocking read cannot be
    // interrupted); do not join that thread: the process exits now.
    rt.shutdown_background();
    Ok(())
}
