//! The gateway service: tokio I/O and wiring around the pure [`crate::gateway`] core.
//!
//! `run(config, shutdown)` assembles the parts ([`crate::app::assemble`]), starts the [`input`]
//! tasks (UDP, TCP, Unix, stdin, file, simulator, CAN → [`crate::gateway::tracker::Measurement`];
//! the vehicle bus → frames for the core's vehicle stage) and drives the [`Core`] on the
//! wall clock: measurements in, due messages out at each deadline; it tells systemd READY,
//! WATCHDOG (only while the [`watchdog`] sees progress) and STOPPING, and shuts the input
//! tasks down when it ends. `file:` and `sim:` inputs at `pace = "fast"` run on the head's
//! clock instead ([`crate::app::assemble::run_offline_from`]).

pub mod input;
pub(crate) mod raw;
pub(crate) mod record_queue;
pub mod sdnotify;
pub(crate) mod senders;
pub mod serial;
pub(crate) mod watchdog;

use crate::service::sdnotify::{watchdog_timeout, Notifier};
use std::sync::Arc;
use watchdog::{Progress, Stage};

use crate::app::assemble::{
    beam_count, build_core, build_encoder, build_pipeline, open_output, run_offline_from,
    AssembleError, LogWrites,
};
use crate::app::config::{Config, InputSource};
use crate::bus::queue::Output;
use crate::gateway::core::{Core, RunSummary};
use crate::signals::GatewayEncoder;
use input::{Heartbeat, InputError, InputEvent, InputSetup};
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
    Config(#[from] crate::app::config::ConfigError),
    /// The watchdog thread cannot be started.
    #[error("cannot start the watchdog")]
    Watchdog(#[source] std::io::Error),
}

/// The service manager to tell about the service's life (`sd_notify`).
#[derive(Debug, Clone)]
pub struct Notify {
    /// Where notifications go.
    pub notifier: Arc<Notifier>,
    /// `WatchdogSec` as systemd passed it (`WATCHDOG_USEC`); `None`: no watchdog.
    pub watchdog: Option<Duration>,
}

impl Notify {
    /// From the environment (`NOTIFY_SOCKET`, `WATCHDOG_USEC`, `WATCHDOG_PID`); `None` when
    /// not run by systemd with `Type=notify`. A malformed variable is logged and ignored.
    pub fn from_env() -> Option<Self> {
        let notifier = match Notifier::from_env() {
            Ok(n) => n?,
            Err(e) => {
                tracing::warn!("sd_notify disabled: {}", crate::report::chain(&e));
                return None;
            }
        };
        let watchdog = watchdog_timeout().unwrap_or_else(|e| {
            tracing::warn!("watchdog disabled: {}", crate::report::chain(&e));
            None
        });
        Some(Notify {
            notifier: Arc::new(notifier),
            watchdog,
        })
    }

    fn send(&self, what: impl Fn(&Notifier) -> Result<(), crate::service::sdnotify::NotifyError>) {
        if let Err(e) = what(&self.notifier) {
            tracing::warn!("sd_notify: {}", crate::report::chain(&e));
        }
    }
}

/// Run the gateway until `shutdown` resolves or a finite input ends. `file:`, `sim:` and
/// `stdin` inputs with `pace = "fast"` run on the head's clock instead (see [`run_offline`]).
/// Tells systemd (`NOTIFY_SOCKET`, if set) READY, WATCHDOG and STOPPING ([`run_notified`]).
pub async fn run(
    config: Config,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, ServiceError> {
    run_notified(config, shutdown, Notify::from_env()).await
}

/// [`run`] telling `notify`: `READY=1` once the input and the output are up, `WATCHDOG=1`
/// every half watchdog interval while the input, the schedule and the output all make
/// progress ([`watchdog`]), `STOPPING=1` on shutdown.
pub async fn run_notified(
    config: Config,
    shutdown: impl Future<Output = ()>,
    notify: Option<Notify>,
) -> Result<RunSummary, ServiceError> {
    config.validate()?;
    let source = config.input.source.clone();
    if config.input.pace == crate::app::config::Pace::Fast
        && matches!(
            source,
            InputSource::File(_)
                | InputSource::Sim(_)
                | InputSource::Stdin
                | InputSource::Wav(_)
                | InputSource::Sigmf(_)
        )
    {
        return run_fast(&config, &source);
    }
    let (encoder, db) = build_encoder(&config)?;
    let output = open_output(&config, LogWrites::Detached)?;
    let pipeline = build_pipeline(&config, beam_count(&config)?)?;
    let progress = Progress::new();
    let mut setup = InputSetup::from_config(&config, db)?;
    setup.heartbeat = notify.as_ref().and_then(|n| n.watchdog).map(|t| Heartbeat {
        progress: progress.clone(),
        every: watchdog::beat_period(t),
    });
    let (inputs, events) = input::start(&source, pipeline, setup)?;
    let result = run_loop(&config, encoder, output, events, shutdown, notify, progress).await;
    inputs.shutdown().await;
    result
}

/// The service loop over given parts (tests pass an in-memory output and their own events).
pub async fn run_with(
    config: &Config,
    encoder: GatewayEncoder,
    output: Output,
    events: tokio::sync::mpsc::Receiver<InputEvent>,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, ServiceError> {
    run_loop(
        config,
        encoder,
        output,
        events,
        shutdown,
        None,
        Progress::new(),
    )
    .await
}

/// The service loop, telling `notify` (READY at once: the input and output are up when
/// this is called), beating `progress` for the watchdog.
pub async fn run_loop(
    config: &Config,
    encoder: GatewayEncoder,
    output: Output,
    mut events: tokio::sync::mpsc::Receiver<InputEvent>,
    shutdown: impl Future<Output = ()>,
    notify: Option<Notify>,
    progress: Arc<Progress>,
) -> Result<RunSummary, ServiceError> {
    let mut dog = None;
    if let Some(n) = &notify {
        n.send(Notifier::ready);
        if let Some(timeout) = n.watchdog {
            dog = Some(
                watchdog::spawn(n.notifier.clone(), progress.clone(), timeout)
                    .map_err(ServiceError::Watchdog)?,
            );
        }
    }
    let result = service_loop(config, encoder, output, &mut events, shutdown, &progress).await;
    if let Some(n) = &notify {
        n.send(Notifier::stopping);
    }
    progress.stop();
    if let Some(h) = dog {
        let _ = h.join();
    }
    result
}

async fn service_loop(
    config: &Config,
    encoder: GatewayEncoder,
    output: Output,
    events: &mut tokio::sync::mpsc::Receiver<InputEvent>,
    shutdown: impl Future<Output = ()>,
    progress: &Progress,
) -> Result<RunSummary, ServiceError> {
    let now = || tokio::time::Instant::now().into_std();
    let mut core: Core = build_core(config, encoder, output, now(), SystemTime::now())?;
    let summary_every = Duration::from_secs(config.log.summary_interval_s);
    let mut next_summary = (!summary_every.is_zero()).then(|| now() + summary_every);
    let mut last = core.summary();
    tokio::pin!(shutdown);
    loop {
        // At least every 250 ms, so an idle schedule still shows the watchdog it is alive.
        let idle = Some(now() + Duration::from_millis(250));
        let deadline = [core.next_deadline(), next_summary, idle]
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
                Some(InputEvent::Rejected(why)) => core.on_rejected(&why, now()),
                Some(InputEvent::Overrun(n)) => core.on_overrun(n, now()),
                Some(InputEvent::VehicleFrame(frame, at)) => {
                    if let Some(v) = core.vehicle_mut() {
                        if let Err(e) = v.on_frame(&frame, at) {
                            let why = format!("vehicle bus: {}", crate::report::chain(&e));
                            core.on_malformed(&why, at);
                        }
                    }
                }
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
        progress.beat(Stage::Schedule);
        core.tick(t)?;
        progress.beat(Stage::Output);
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
    // Drain: give the bus what is queued, once, and wait a little for a log's writer
    // (bounded: a reader that does not read must not hold up SIGTERM past 1 s).
    core.output.close(now(), Duration::from_millis(500))?;
    Ok(core.summary())
}

/// `file:` and `sim:` inputs at `pace = "fast"`: as fast as possible on the head's clock.
fn run_fast(config: &Config, source: &InputSource) -> Result<RunSummary, ServiceError> {
    let output = open_output(config, LogWrites::Blocking)?;
    let mut blocks = input::open_blocks(config)?;
    if blocks.is_none() && *source == InputSource::Stdin {
        if let (crate::app::config::InputFormat::Raw, Some(f)) =
            (config.input.format, config.input.raw)
        {
            let r = std::io::BufReader::with_capacity(1 << 20, std::io::stdin());
            blocks = Some(Box::new(crate::head::raw::RawReader::new(
                r, "stdin", f, 0, None,
            )));
        }
    }
    if let Some(mut src) = blocks {
        tracing::info!("reading {} as fast as possible", src.describe());
        let mut failed = false;
        return Ok(run_offline_from(
            config,
            |buf| {
                if failed {
                    return None;
                }
                match src.next_record(buf) {
                    Ok(true) => Some(Ok(())),
                    Ok(false) => None,
                    Err(e) => {
                        failed = true;
                        Some(Err(crate::report::chain(&e)))
                    }
                }
            },
            output,
        )?);
    }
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
        InputSource::Stdin => {
            // A pipe from a recorded or simulated head (`tldv simulate --framed - | tldv run
            // --input stdin --pace fast`): on the head's clock, like a recording. At the
            // realtime pace the records are taken as they arrive, on the system clock.
            let mut r = std::io::BufReader::with_capacity(input::STREAM_BUFFER, std::io::stdin());
            let mut failed = false;
            Ok(run_offline_from(
                config,
                |buf| {
                    if failed {
                        return None;
                    }
                    match crate::head::protocol::stream::read_framed(&mut r, buf) {
                        Ok(true) => Some(Ok(())),
                        Ok(false) => None,
                        Err(e) => {
                            // Framing is lost after a bad length prefix: count it and stop.
                            failed = true;
                            Some(Err(format!("stdin: {e}")))
                        }
                    }
                },
                output,
            )?)
        }
        _ => Err(InputError::FastPace.into()),
    }
}
