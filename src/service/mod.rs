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
pub(crate) mod command;
pub(crate) mod control;
pub mod cpu_latency;
pub(crate) mod raw;
pub(crate) mod record_queue;
pub(crate) mod recorder;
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
use crate::gateway::commands::{Command, CommandResult};
use crate::gateway::core::{Core, RunSummary};
use crate::gateway::live_timing::{RecordKey, SendMark, TakenIn};
use crate::head::protocol::recording::RecordingEntries;
use crate::signals::AckSignals;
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
    /// The drive recorder cannot start (`[record]`, `--record`).
    #[error("recorder")]
    Recorder(#[from] recorder::RecorderError),
    /// The state file (`[control] state_file`) cannot be read.
    #[error(transparent)]
    State(#[from] control::StateError),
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
/// `stdin` inputs with `pace = "fast"` run on the head's clock instead (see `run_offline`).
/// Tells systemd (`NOTIFY_SOCKET`, if set) READY, WATCHDOG and STOPPING (`run_notified`).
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
    mut config: Config,
    shutdown: impl Future<Output = ()>,
    notify: Option<Notify>,
) -> Result<RunSummary, ServiceError> {
    config.validate()?;
    // The state kept over a restart: an applied calibration replaces [mounting]'s yaw and
    // pitch (logged), the trip distance goes on.
    let state_file = config.control.as_ref().and_then(|c| c.state_file.clone());
    let state = match &state_file {
        Some(p) => control::State::load(p)?,
        None => control::State::default(),
    };
    if let Some(m) = state.mounting.filter(|_| !config.is_fused()) {
        let mut mc = config.mounting.unwrap_or_default();
        tracing::info!(
            "mounting from the state file: yaw {:.3}°, pitch {:.3}° (the config says {:.3}°, {:.3}°)",
            m.yaw_deg,
            m.pitch_deg,
            mc.yaw_deg,
            mc.pitch_deg
        );
        mc.yaw_deg = m.yaw_deg;
        mc.pitch_deg = m.pitch_deg;
        config.mounting = Some(mc);
        config.validate()?;
    }
    if config.is_fused() && config.record.is_some() {
        return Err(ServiceError::Config(
            crate::app::config::ConfigError::Invalid {
                file: config.origin.clone(),
                key: "record".into(),
                message: "recording several heads ([[heads]]) is not supported yet: record each \
                      head with its own one-head gateway"
                    .into(),
            },
        ));
    }
    let source = config.input.source.clone();
    if config.is_fused() && config.input.pace == crate::app::config::Pace::Fast {
        return run_fast_heads(&config);
    }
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
        if config.record.is_some() || config.control.is_some() {
            tracing::warn!(
                "[record] and [control] are for live runs: at the fast pace the input is already \
                 a recording, nothing is recorded and no command is read"
            );
        }
        return run_fast(&config, &source);
    }
    let (encoder, db) = build_encoder(&config)?;
    let output = open_output(&config, LogWrites::Detached)?;
    let mut pipelines = Vec::new();
    for (i, (_, c)) in config.head_configs().iter().enumerate() {
        let p = build_pipeline(c, beam_count(c)?)?;
        pipelines.push((
            c.input.source.clone(),
            p.for_head(u8::try_from(i).unwrap_or(u8::MAX)),
        ));
    }
    let progress = Progress::new();
    let mut setup = InputSetup::from_config(&config, db)?;
    setup.heartbeat = notify.as_ref().and_then(|n| n.watchdog).map(|t| Heartbeat {
        progress: progress.clone(),
        every: watchdog::beat_period(t),
    });
    let mut extras = Extras {
        state_file,
        state,
        ..Extras::default()
    };
    let mut control_path = None;
    if let Some(c) = &config.control {
        extras.decoder = crate::gateway::commands::CommandDecoder::new(&db_for_commands(&config)?);
        if let Some(p) = &c.socket {
            let listener = input::bind_unix(p, c.socket_mode)?;
            setup
                .tasks
                .push(Box::new(move |tx| Box::pin(control::serve(listener, tx))));
            tracing::info!(
                "commands on {} (tldv ctl --socket {})",
                p.display(),
                p.display()
            );
            control_path = Some(p.clone());
        }
        if let Some(d) = &extras.decoder {
            for t in &config.output.target {
                if let crate::app::config::OutputTarget::Can(i) = t {
                    let (iface, id) = (i.clone(), d.id());
                    setup.tasks.push(Box::new(move |tx| {
                        Box::pin(control::read_can_commands(iface, id, tx))
                    }));
                }
            }
        }
    }
    let mut recorder_join = None;
    if let Some(rc) = &config.record {
        let sampling = crate::app::assemble::effective_sampling(&config)?;
        let creator = format!(
            "tldv {} run --record, input {}",
            env!("CARGO_PKG_VERSION"),
            config.input.source
        );
        let vehicle_iface = match config.vehicle_config().source {
            crate::vehicle::VehicleSource::Can(i) => i,
            _ => "can1".to_string(),
        };
        let (r, join) = recorder::Recorder::start(rc, &sampling, &creator, &vehicle_iface)?;
        setup.recorder = Some(r.clone());
        extras.recorder = Some(r);
        recorder_join = Some(join);
    }
    let (inputs, events) = input::start_heads(pipelines, setup)?;
    let result = run_loop(
        &config, encoder, output, events, shutdown, notify, progress, extras,
    )
    .await;
    // Shutdown order: the inputs first, with every DSP thread they started (all record
    // producers then have ended and dropped their recorder handles), then the recorder,
    // which writes what is queued, closes its files and logs its final counts.
    inputs.shutdown().await;
    if let Some(j) = recorder_join {
        j.finish(Duration::from_secs(2));
    }
    if let Some(p) = control_path {
        let _ = std::fs::remove_file(p);
    }
    result
}

/// The DBC the commands are decoded with (the gateway's).
fn db_for_commands(config: &Config) -> Result<crate::codec::Database, ServiceError> {
    Ok(crate::app::assemble::load_dbc(config)?.0)
}

/// What the live service loop has beside the core: the recorder's handle (for the vehicle
/// frames it uses), the command decoder and the state kept over a restart.
#[derive(Default)]
pub(crate) struct Extras {
    recorder: Option<recorder::Recorder>,
    decoder: Option<crate::gateway::commands::CommandDecoder>,
    state_file: Option<std::path::PathBuf>,
    state: control::State,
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
        Extras::default(),
    )
    .await
}

/// The service loop, telling `notify` (READY at once: the input and output are up when
/// this is called), beating `progress` for the watchdog.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn run_loop(
    config: &Config,
    encoder: GatewayEncoder,
    output: Output,
    mut events: tokio::sync::mpsc::Receiver<InputEvent>,
    shutdown: impl Future<Output = ()>,
    notify: Option<Notify>,
    progress: Arc<Progress>,
    extras: Extras,
) -> Result<RunSummary, ServiceError> {
    // Held until the loop returns (`input.cpu_latency_us`).
    let _latency = config
        .input
        .cpu_latency_us
        .and_then(cpu_latency::hold_logged);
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
    let result = service_loop(
        config,
        encoder,
        output,
        &mut events,
        shutdown,
        &progress,
        extras,
    )
    .await;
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
    extras: Extras,
) -> Result<RunSummary, ServiceError> {
    let Extras {
        recorder,
        decoder,
        state_file,
        mut state,
    } = extras;
    // The newest measurement's head time and arrival: vehicle frames are recorded on the
    // head clock through it, as `[vehicle] source = "log:…"` replays them.
    let mut last_head: Option<(u64, std::time::Instant)> = None;
    // The newest record taken in, for the recorder's send instants.
    let mut last_key: Option<RecordKey> = None;
    // The alive counter of the last `TLDV_Command` with a good CRC.
    let mut last_counter: Option<u8> = None;
    let now = || tokio::time::Instant::now().into_std();
    let start = now();
    let mut core: Core = build_core(config, encoder, output, start, SystemTime::now())?;
    if let Some(r) = &recorder {
        r.schedule_start(recorder::wall_ns(core.wall_at(start)));
    }
    // A tick, and the recorder told when it sent frames (`tldv-replay offline` replays them).
    let tick = |core: &mut Core, t, last_key| -> Result<(), ServiceError> {
        let before = core.sending_ticks();
        core.tick(t)?;
        if let Some(r) = recorder.as_ref().filter(|_| core.sending_ticks() != before) {
            r.send_mark(SendMark {
                wall_ns: recorder::wall_ns(core.wall_at(t)),
                after: last_key,
            });
        }
        Ok(())
    };
    core.tracker
        .restore_distance(state.distance_m, state.path_length_m);
    if let Some(m) = state.mounting {
        // The calibration from the state file is in the config: also the one applied.
        tracing::debug!("calibration kept: {m:?}");
    }
    let save_every = Duration::from_secs(5);
    let mut next_save = now() + save_every;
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
                Some(InputEvent::Measurement(m)) => {
                    let t = now();
                    last_head = Some((m.head_time_ns, t));
                    let key = RecordKey { sequence: m.sequence, head_time_ns: m.head_time_ns };
                    last_key = Some(key);
                    core.on_measurement(&m, t);
                    if let Some(r) = &recorder {
                        r.taken_in(TakenIn { wall_ns: recorder::wall_ns(core.wall_at(t)), key });
                    }
                }
                Some(InputEvent::Malformed(why)) => core.on_malformed(&why, now()),
                Some(InputEvent::Rejected(why)) => core.on_rejected(&why, now()),
                Some(InputEvent::Overrun(n)) => core.on_overrun(n, now()),
                Some(InputEvent::VehicleFrame(frame, at)) => {
                    if let (Some(r), Some((head_ns, t))) = (&recorder, last_head) {
                        let d = at.saturating_duration_since(t).as_nanos();
                        r.vehicle_frame(&frame, head_ns.saturating_add(d as u64));
                    }
                    if let Some(v) = core.vehicle_mut() {
                        if let Err(e) = v.on_frame(&frame, at) {
                            core.on_malformed(&input::MalformedInput::VehicleFrame(e), at);
                        }
                    }
                }
                Some(InputEvent::CanCommand(frame)) => {
                    if let Some(cf) = decoder.as_ref().and_then(|d| d.decode(&frame)) {
                        let t = now();
                        // E2E: a counter equal to the last good command's is the same frame
                        // again (a stuck or replaying sender): refused, never done twice.
                        let repeated = cf.crc_ok && last_counter.replace(cf.counter) == Some(cf.counter);
                        let result = if repeated {
                            core.on_malformed(
                                &input::MalformedInput::CommandRepeated { counter: cf.counter },
                                t,
                            );
                            CommandResult::BadE2e
                        } else if cf.crc_ok {
                            let o = core.command(Command::from_code(cf.code));
                            tracing::info!("TLDV_Command {} (counter {}): {}", cf.code, cf.counter, o.message);
                            after_command(&mut core, &o, &mut state, state_file.as_deref(), t);
                            o.result
                        } else {
                            core.on_malformed(
                                &input::MalformedInput::CommandE2e { counter: cf.counter },
                                t,
                            );
                            CommandResult::BadE2e
                        };
                        core.send_ack(
                            AckSignals {
                                command: cf.code,
                                counter: cf.counter,
                                result: result.code(),
                                calibration: core.calibration_state(),
                            },
                            t,
                        );
                    }
                }
                Some(InputEvent::Control(p)) => {
                    let t = now();
                    let reply = control_reply(&mut core, p.request, &mut state, state_file.as_deref(), t);
                    let _ = p.reply.send(reply);
                }
                Some(InputEvent::Failed(e)) => return Err(e.into()),
                Some(InputEvent::End) | None => {
                    tracing::info!("input ended");
                    tick(&mut core, now(), last_key)?;
                    break;
                }
            },
            () = sleep => {}
        }
        let t = now();
        progress.beat(Stage::Schedule);
        // Only when something is due (a cycle, an on-measurement message, a retry): after any
        // other input event (a vehicle-bus frame, a command) building every signal again
        // sends nothing.
        if core.next_deadline().is_some_and(|d| d <= t) {
            tick(&mut core, t, last_key)?;
        }
        if t >= next_save {
            next_save = t + save_every;
            save_distance(&core, &mut state, state_file.as_deref());
        }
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
    save_distance(&core, &mut state, state_file.as_deref());
    core.output.close(now(), Duration::from_millis(500))?;
    // The recorder's own line comes once it has written the last record
    // (`RecorderJoin::finish`, after the inputs and their DSP threads have ended).
    drop(recorder);
    Ok(core.summary())
}

/// Keep the trip distance in the state file when it changed (an error is logged: the bus
/// goes on).
fn save_distance(core: &Core, state: &mut control::State, file: Option<&std::path::Path>) {
    let Some(p) = file else { return };
    let (d, l) = (core.tracker.distance_m(), core.tracker.path_length_m());
    if d == state.distance_m && l == state.path_length_m {
        return;
    }
    state.distance_m = d;
    state.path_length_m = l;
    if let Err(e) = state.save(p) {
        tracing::error!("{}", crate::report::chain(&e));
    }
}

/// After a command: keep what it changed (the distance at once, an applied calibration).
fn after_command(
    core: &mut Core,
    o: &crate::gateway::core::CommandOutcome,
    state: &mut control::State,
    file: Option<&std::path::Path>,
    _now: std::time::Instant,
) {
    if let Some(c) = o.applied {
        state.mounting = Some(control::KeptMounting {
            yaw_deg: c.yaw_deg,
            pitch_deg: c.pitch_deg,
        });
        // Forces the save below.
        state.distance_m = f64::NAN;
    }
    if o.result == CommandResult::Done {
        save_distance(core, state, file);
    }
}

/// The reply to one control-socket request (a JSON line), after executing it.
fn control_reply(
    core: &mut Core,
    request: Result<control::Request, String>,
    state: &mut control::State,
    file: Option<&std::path::Path>,
    now: std::time::Instant,
) -> String {
    let req = match request {
        Ok(r) => r,
        Err(why) => {
            return serde_json::json!({"result": "refused", "message": why}).to_string();
        }
    };
    let command = match req.command.as_str() {
        "status" => return status_json(core, now),
        "reset-distance" => Some(Command::ResetDistance),
        "calibrate-start" => Some(Command::CalibrationStart),
        "calibrate-stop" => Some(Command::CalibrationStop),
        "calibrate-cancel" => Some(Command::CalibrationCancel),
        other => {
            return serde_json::json!({
                "result": "refused",
                "message": format!(
                    "unknown command {other:?} (accepted: reset-distance, calibrate-start, \
                     calibrate-stop, calibrate-cancel, status)"
                )
            })
            .to_string();
        }
    };
    let o = core.command(command);
    tracing::info!("control socket: {}: {}", req.command, o.message);
    after_command(core, &o, state, file, now);
    core.send_ack(
        AckSignals {
            command: command.map_or(0, Command::code),
            counter: 15,
            result: o.result.code(),
            calibration: core.calibration_state(),
        },
        now,
    );
    let mut j = serde_json::json!({"result": o.result, "message": o.message});
    if let Some(c) = o.applied {
        j["yaw_deg"] = c.yaw_deg.into();
        j["pitch_deg"] = c.pitch_deg.into();
        j["sigma_yaw_deg"] = c.sigma_yaw_deg.into();
        j["sigma_pitch_deg"] = c.sigma_pitch_deg.into();
    }
    j.to_string()
}

/// `tldv ctl status`: the gateway's state as one JSON object.
fn status_json(core: &Core, now: std::time::Instant) -> String {
    let s = core.summary();
    let cal = core.command_setup().map(|c| {
        let state = match core.calibration_state() {
            1 => "running",
            2 => "applied",
            _ => "idle",
        };
        serde_json::json!({
            "state": state,
            "progress": c.running.as_ref().map(|r| r.progress()),
            "applied": c.applied.map(|a| serde_json::json!({
                "yaw_deg": a.yaw_deg, "pitch_deg": a.pitch_deg,
                "sigma_yaw_deg": a.sigma_yaw_deg, "sigma_pitch_deg": a.sigma_pitch_deg,
                "straight_s": a.straight_s,
            })),
        })
    });
    serde_json::json!({
        "result": "done",
        "state": core.tracker.state(now),
        "distance_m": core.tracker.distance_m(),
        "path_length_m": core.tracker.path_length_m(),
        "measurements": s.measurements,
        "frames_sent": s.frames_sent,
        "frames_dropped": s.frames_dropped,
        "malformed": s.malformed,
        "sequence_gaps": s.sequence_gaps,
        "mounting": core.mounting_angles_deg().map(|(y, p)| serde_json::json!({"yaw_deg": y, "pitch_deg": p})),
        "calibration": cal,
        "heads": core.fused().map(|f| f.reports(now).into_iter().map(|(name, r)| {
            let state = match r.status {
                crate::fusion::HeadStatus::Ok => "ok",
                crate::fusion::HeadStatus::Stale => "stale",
                crate::fusion::HeadStatus::Disagreeing => "disagreeing",
            };
            serde_json::json!({
                "name": name, "state": state,
                "accepted": r.counters.accepted, "rejected": r.counters.rejected,
                "flagged": r.counters.flagged, "invalid": r.counters.invalid,
                "out_of_order": r.counters.out_of_order,
            })
        }).collect::<Vec<_>>()),
    })
    .to_string()
}

/// A record source for [`run_offline_from`] from `read` (`Ok(false)` at the end): the first
/// error is handed on as `wrap` makes it, and the source ends there.
fn until_error<E>(
    mut read: impl FnMut(&mut Vec<u8>) -> Result<bool, E>,
    wrap: impl Fn(E) -> input::MalformedInput,
) -> impl FnMut(&mut Vec<u8>) -> Option<Result<(), input::MalformedInput>> {
    let mut failed = false;
    move |buf| {
        if failed {
            return None;
        }
        match read(buf) {
            Ok(true) => Some(Ok(())),
            Ok(false) => None,
            Err(e) => {
                failed = true;
                Some(Err(wrap(e)))
            }
        }
    }
}

/// `[[heads]]` at `pace = "fast"`: every head a `file:` or `sim:` input, their records
/// merged in head-time order (the heads are taken to share one clock, as simulated heads
/// and heads synchronised by PTP do), as fast as possible.
fn run_fast_heads(config: &Config) -> Result<RunSummary, ServiceError> {
    let output = open_output(config, LogWrites::Blocking)?;
    let mut merge = crate::app::merge::TimeMerge::new(head_pulls(config)?);
    Ok(crate::app::assemble::run_offline_heads(
        config,
        |buf| merge.next_into(buf),
        output,
    )?)
}

/// Each head's `file:` or `sim:` input of a `[[heads]]` config as a pull source (for
/// [`crate::app::merge::TimeMerge`]); any other input is an error naming the head.
pub(crate) fn head_pulls(
    config: &Config,
) -> Result<Vec<crate::app::merge::Pull<'static>>, ServiceError> {
    let mut pulls = Vec::new();
    for (name, c) in config.head_configs() {
        let Some(pull) = record_pull(&c.input.source, config)? else {
            tracing::error!(
                "head {name}: {} cannot be read at the fast pace",
                c.input.source
            );
            return Err(InputError::FastPace.into());
        };
        pulls.push(pull);
    }
    Ok(pulls)
}

/// A `file:` recording or a `sim:` scenario as a pull source of records (a corrupt entry
/// is counted and ends the recording, as the live `file:` input does); `None` for any other
/// input.
fn record_pull(
    source: &InputSource,
    config: &Config,
) -> Result<Option<crate::app::merge::Pull<'static>>, ServiceError> {
    use crate::app::merge::SourceError;
    Ok(match source {
        InputSource::File(path) => {
            let mut entries = RecordingEntries::new(input::open_recording(path)?, path);
            Some(Box::new(move |buf| {
                entries
                    .next_into(buf)
                    .map(|r| r.map_err(|e| e as SourceError))
            }))
        }
        InputSource::Sim(scenario) => {
            let (mut sim, _) = input::open_simulator(scenario, config.input.sim_duration_s)?;
            Some(Box::new(move |buf| match sim.next_record(buf) {
                Ok(Some(_)) => Some(Ok(())),
                Ok(None) => None,
                Err(e) => Some(Err(
                    Arc::new(input::MalformedInput::Simulator(e)) as SourceError
                )),
            }))
        }
        _ => None,
    })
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
        return Ok(run_offline_from(
            config,
            until_error(|buf| src.next_record(buf), input::MalformedInput::Block),
            output,
        )?);
    }
    if let Some(mut pull) = record_pull(source, config)? {
        return Ok(run_offline_from(config, |buf| pull(buf), output)?);
    }
    match source {
        InputSource::Stdin => {
            // A pipe from a recorded or simulated head (`tldv simulate --framed - | tldv run
            // --input stdin --pace fast`): on the head's clock, like a recording. At the
            // realtime pace the records are taken as they arrive, on the system clock.
            let mut r = std::io::BufReader::with_capacity(input::STREAM_BUFFER, std::io::stdin());
            // Framing is lost after a bad length prefix: counted, and the input stops.
            Ok(run_offline_from(
                config,
                until_error(
                    |buf| crate::head::protocol::stream::read_framed(&mut r, buf),
                    input::MalformedInput::Framing,
                ),
                output,
            )?)
        }
        _ => Err(InputError::FastPace.into()),
    }
}
