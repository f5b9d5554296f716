//! `tldv run`: the gateway service.

use crate::app::config::{Config, InputSource, OutputTarget};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Config flags shared by `tldv run` and `tldv check`.
#[derive(Debug, clap::Args)]
pub struct ConfigArgs {
    /// Configuration file [default: the embedded config/default.toml: simulated head,
    /// candump lines on stdout].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Output: a CAN interface (`can0`, `vcan0`), `log:PATH`, or `log:-` (stdout).
    /// Overrides `output.target`.
    #[arg(long, value_name = "TARGET", value_parser = OutputTarget::parse)]
    pub output: Option<OutputTarget>,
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
}

impl ConfigArgs {
    /// Load the config named by `--config` (or the embedded default) and apply overrides.
    pub fn effective(&self) -> Result<Config> {
        let mut c = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::embedded_default()?,
        };
        if let Some(o) = &self.output {
            c.output.target = o.clone();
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
    let config = args.config.effective()?;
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
