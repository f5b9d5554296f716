//! The gateway service: tokio I/O and wiring around the pure [`crate::gateway`] core.
//!
//! `run(config, shutdown)` assembles the parts ([`crate::assemble`]), starts the [`input`]
//! (UDP, TCP, Unix, stdin, file, simulator, CAN → [`crate::gateway::tracker::Measurement`]) and drives the
//! [`Core`] on the wall clock: measurements in, due messages out at each deadline. `file:`
//! and `sim:` inputs at `pace = "fast"` run on the head's clock instead
//! ([`crate::assemble::run_offline_from`]).

pub mod input;

use crate::assemble::{
    beam_count, build_core, build_encoder, build_pipeline, open_output, run_offline_from,
    AssembleError,
};
use crate::bus::queue::Output;
use crate::config::{Config, InputSource};
use crate::gateway::core::{Core, RunSummary};
use crate::signals::GatewayEncoder;
use input::{InputError, InputEvent, InputSetup};
use std::future::Future;
use std::time::{Duration, SystemTime};
use thiserror::Error;

/// Errors that stop the service (everything else is counted and logged).
#[derive(Debug, Error)]
pub enum ServiceError {
    /// The gateway cannot be built from the config (DBC, send plan, scenario, output).
    #[error(transparent)]
    Assemble(#[from] AssembleError),
    /// The input could not be started or failed for good.
    #[error("input")]
    Input(#[from] InputError),
    /// The output failed for good (e.g. stdout closed, log file unwritable).
    #[error("output")]
    Output(#[from] crate::bus::BusError),
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

/// Run the gateway until `shutdown` resolves or a finite input ends. `file:` and `sim:`
/// inputs with `pace = "fast"` run on the head's clock instead (see [`run_offline`]).
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, ServiceError> {
    config.validate()?;
    let source = config.input_source()?;
    if config.input.pace == crate::config::Pace::Fast
        && matches!(source, InputSource::File(_) | InputSource::Sim(_))
    {
        return run_fast(&config, &source);
    }
    let (encoder, db) = build_encoder(&config)?;
    let output = open_output(&config)?;
    let pipeline = build_pipeline(&config, beam_count(&config)?)?;
    let setup = InputSetup {
        pace: config.input.pace,
        max_record_bytes: config.input.max_record_bytes,
        sim_duration_s: config.input.sim_duration_s,
        db,
    };
    let (inputs, events) = input::start(&source, pipeline, setup).map_err(ServiceError::Input)?;
    let result = run_with(&config, encoder, output, events, shutdown).await;
    inputs.shutdown().await;
    result
}

/// The service loop over given parts (tests pass an in-memory output and their own events).
pub async fn run_with(
    config: &Config,
    encoder: GatewayEncoder,
    output: Output,
    mut events: tokio::sync::mpsc::Receiver<InputEvent>,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, ServiceError> {
    let now = || tokio::time::Instant::now().into_std();
    let mut core: Core = build_core(config, encoder, output, now(), SystemTime::now())?;
    let summary_every = Duration::from_secs(config.log.summary_interval_s);
    let mut next_summary = (!summary_every.is_zero()).then(|| now() + summary_every);
    let mut last = core.summary();
    tokio::pin!(shutdown);
    loop {
        let deadline = [core.next_deadline(), next_summary]
            .into_iter()
            .flatten()
            .min();
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d.into()).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            () = &mut shutdown => {
                tracing::info!("shutting down");
                break;
            }
            ev = events.recv() => match ev {
                Some(InputEvent::Measurement(m)) => core.on_measurement(&m, now()),
                Some(InputEvent::Malformed(why)) => core.on_malformed(&why, now()),
                Some(InputEvent::Failed(e)) => return Err(e.into()),
                Some(InputEvent::End) | None => {
                    tracing::info!("input ended");
                    core.tick(now())?;
                    break;
                }
            },
            () = sleep => {}
        }
        let t = now();
        core.tick(t)?;
        if let Some(ns) = next_summary.filter(|ns| t >= *ns) {
            let s = core.summary();
            let secs = summary_every.as_secs_f64();
            tracing::info!(
                "{:.0} meas/s, {:.0} frames/s, state {:?}, malformed {}, dropped {}, gaps {}",
                (s.measurements - last.measurements) as f64 / secs,
                (s.frames_sent - last.frames_sent) as f64 / secs,
                core.tracker.state(t),
                s.malformed,
                s.frames_dropped,
                s.sequence_gaps
            );
            last = s;
            next_summary = Some(ns + summary_every);
        }
    }
    // Drain: give the bus what is queued, once.
    core.output.flush(now())?;
    Ok(core.summary())
}

/// `file:` and `sim:` inputs at `pace = "fast"`: as fast as possible on the head's clock.
fn run_fast(config: &Config, source: &InputSource) -> Result<RunSummary, ServiceError> {
    let output = open_output(config)?;
    match source {
        InputSource::File(path) => {
            let mut reader = input::open_recording(path)?;
            let mut failed = false;
            Ok(run_offline_from(
                config,
                |buf| {
                    if failed {
                        return None;
                    }
                    match reader.next_raw() {
                        Ok(Some((_, bytes))) => {
                            buf.clear();
                            buf.extend_from_slice(bytes);
                            Some(Ok(()))
                        }
                        Ok(None) => None,
                        Err(e) => {
                            // Framing is lost after a bad entry: count it and stop.
                            failed = true;
                            Some(Err(format!(
                                "{} entry {}: {e}",
                                path.display(),
                                reader.entry_number()
                            )))
                        }
                    }
                },
                output,
            )?)
        }
        InputSource::Sim(name) => {
            let (mut sim, _) = input::open_simulator(name, config.input.sim_duration_s)?;
            Ok(run_offline_from(
                config,
                |buf| match sim.next_record(buf) {
                    Ok(Some(_)) => Some(Ok(())),
                    Ok(None) => None,
                    Err(e) => Some(Err(format!("simulator: {}", crate::report::chain(&e)))),
                },
                output,
            )?)
        }
        _ => Err(InputError::FastPace.into()),
    }
}
