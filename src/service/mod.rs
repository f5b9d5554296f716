//! The gateway service: laser head in, DBC-defined CAN frames out.
//!
//! `run(config, shutdown)` wires input → pipeline (decode, DSP) → tracker (solve, state) →
//! schedule → codec → output (queue, sink). The pieces:
//! - [`input`]: sources (UDP, TCP, Unix, stdin, file, simulator, CAN) → [`tracker::Measurement`];
//! - [`pipeline`]: one record's bytes → measurement;
//! - [`tracker`]: measurements → bus signals, with state, staleness and gating;
//! - [`schedule`]: when each message leaves (cyclic / on measurement);
//! - [`output`]: bounded drop-oldest queue, sink, interface retry.
//!
//! [`Core`] holds the part that is the same whether time is the wall clock (the live
//! service) or the head's own timestamps ([`run_offline`], used to turn a recording into a
//! candump log as fast as possible).

pub mod input;
pub mod output;
pub mod pipeline;
pub mod schedule;
pub mod tracker;

use crate::bus::candump::CandumpSink;
use crate::bus::socketcan::SocketCanSink;
use crate::bus::Timestamp;
use crate::codec::Database;
use crate::config::{Config, InputSource, OutputTarget, SendMode};
use crate::dsp::Direction;
use crate::protocol::recording::RecordingReader;
use crate::signals::{
    FrameBuf, GatewayEncoder, GatewaySignals, InfoSignals, MessageKind, DEFAULT_DBC,
};
use crate::solve::Solver;
use input::{InputEvent, InputSetup};
use output::{BoxSink, Output, Reopen};
use pipeline::Pipeline;
use schedule::{Mode, Planned, Schedule};
use std::future::Future;
use std::time::{Duration, Instant, SystemTime};
use thiserror::Error;
use tracker::{Measurement, Tracker};

/// Errors that stop the service (everything else is counted and logged).
#[derive(Debug, Error)]
pub enum ServiceError {
    /// The DBC lacks something or cannot be read.
    #[error("DBC {origin}: {source}")]
    Dbc {
        /// Which DBC.
        origin: String,
        /// Why.
        source: crate::codec::CodecError,
    },
    /// A send-plan setting is inconsistent with the DBC.
    #[error("{0}")]
    Plan(String),
    /// The input could not be started or failed for good.
    #[error("input: {0}")]
    Input(String),
    /// The output failed for good (e.g. stdout closed, log file unwritable).
    #[error("output: {0}")]
    Output(#[from] crate::bus::BusError),
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

/// What a finished run reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Measurements accepted.
    pub measurements: u64,
    /// Records or frames rejected.
    pub malformed: u64,
    /// Frames handed to the bus.
    pub frames_sent: u64,
    /// Frames dropped by the queue.
    pub frames_dropped: u64,
    /// Sequence gaps seen.
    pub sequence_gaps: u32,
}

/// Load the configured DBC (or the embedded one).
pub fn load_dbc(config: &Config) -> Result<(Database, String), ServiceError> {
    match &config.output.dbc {
        Some(p) => {
            let origin = p.display().to_string();
            Database::from_file(p)
                .map(|d| (d, origin.clone()))
                .map_err(|source| ServiceError::Dbc { origin, source })
        }
        None => {
            let origin = "<embedded dbc/tldv.dbc>".to_string();
            Database::from_dbc_str(DEFAULT_DBC)
                .map(|d| (d, origin.clone()))
                .map_err(|source| ServiceError::Dbc { origin, source })
        }
    }
}

/// The effective send plan: DBC cycle times and send types, overridden by the config.
pub fn send_plan(config: &Config, encoder: &GatewayEncoder) -> Result<Vec<Planned>, ServiceError> {
    for name in config.output.messages.keys() {
        if !MessageKind::ALL.iter().any(|k| k.message_name() == name) {
            let known: Vec<_> = MessageKind::ALL.iter().map(|k| k.message_name()).collect();
            return Err(ServiceError::Plan(format!(
                "{}: `output.messages.{name}` is not an output message (accepted: {})",
                config.origin,
                known.join(", ")
            )));
        }
    }
    let mut plan = Vec::new();
    for kind in MessageKind::ALL {
        let name = kind.message_name();
        let o = config
            .output
            .messages
            .get(name)
            .cloned()
            .unwrap_or_default();
        if o.enabled == Some(false) {
            continue;
        }
        let dbc_mode = match encoder.send_type(kind) {
            Some("Event") | Some("OnChange") | Some("OnMeasurement") => SendMode::OnMeasurement,
            _ => SendMode::Cyclic,
        };
        let mode = match o.send.unwrap_or(dbc_mode) {
            SendMode::Cyclic => {
                let ms = o.cycle_ms.or(encoder.cycle_time_ms(kind)).filter(|ms| *ms > 0).ok_or_else(|| {
                    ServiceError::Plan(format!(
                        "{name} is cyclic but the DBC gives no GenMsgCycleTime: set output.messages.{name}.cycle_ms"
                    ))
                })?;
                Mode::Cyclic(Duration::from_millis(u64::from(ms)))
            }
            SendMode::OnMeasurement => Mode::OnMeasurement(Duration::from_millis(u64::from(
                o.min_interval_ms.unwrap_or(1),
            ))),
        };
        plan.push(Planned { kind, mode });
    }
    Ok(plan)
}

/// `TLDV_Info` contents for a config.
pub fn info_signals(config: &Config) -> InfoSignals {
    let v = |s: &str| s.parse::<u8>().unwrap_or(0);
    InfoSignals {
        sw_version: (
            v(env!("CARGO_PKG_VERSION_MAJOR")),
            v(env!("CARGO_PKG_VERSION_MINOR")),
            v(env!("CARGO_PKG_VERSION_PATCH")),
        ),
        config_hash: config.hash32(),
        alpha_deg: config.geometry.alpha_deg,
        theta_deg: config.geometry.theta_deg,
        wavelength_nm: config.geometry.wavelength_nm,
    }
}

/// The record pipeline for a config (for `sim:` inputs the scenario's own sampling mode
/// replaces `dsp.direction`, since the built-in head knows how it samples).
pub fn build_pipeline(config: &Config, beams: usize) -> Result<Pipeline, ServiceError> {
    let mut dsp = config.dsp.clone();
    if let InputSource::Sim(name) = config.input_source()? {
        let sc = input::load_scenario(&name).map_err(|e| ServiceError::Input(e.to_string()))?;
        dsp.direction = match sc.mode {
            crate::sim::Mode::Iq => Direction::Iq,
            crate::sim::Mode::Real => Direction::RealShift {
                shift_hz: sc.shift_hz,
            },
            crate::sim::Mode::RealUnsigned => Direction::RealUnsigned {
                assumed_sign: crate::dsp::Sign::Positive,
            },
        };
    }
    Ok(Pipeline::new(beams, dsp, config.input.sign_pattern.clone()))
}

/// Everything between a measurement and the sink, independent of what time is.
pub struct Core {
    /// Measurement state.
    pub tracker: Tracker,
    encoder: GatewayEncoder,
    schedule: Schedule,
    /// Bus output.
    pub output: Output,
    signals: GatewaySignals,
    frames: FrameBuf,
    malformed: u64,
    malformed_logged: u64,
    last_malformed_log: Option<Instant>,
    epoch: (Instant, SystemTime),
}

impl std::fmt::Debug for Core {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Core")
            .field("output", &self.output)
            .finish()
    }
}

impl Core {
    /// Build from a config's parts; `start` is time zero of the schedule and `wall` the
    /// wall-clock time that corresponds to it (for candump timestamps).
    pub fn new(
        config: &Config,
        encoder: GatewayEncoder,
        output: Output,
        start: Instant,
        wall: SystemTime,
    ) -> Result<Self, ServiceError> {
        let geometry = config
            .geometry
            .build()
            .map_err(|e| ServiceError::Plan(e.to_string()))?;
        let solver = Solver::new(&geometry).map_err(|e| ServiceError::Plan(e.to_string()))?;
        let plan = send_plan(config, &encoder)?;
        Ok(Core {
            tracker: Tracker::new(solver, config.gating.clone(), info_signals(config))
                .with_ambiguity(&config.ambiguity),
            encoder,
            schedule: Schedule::new(&plan, start),
            output,
            signals: GatewaySignals::default(),
            frames: FrameBuf::new(),
            malformed: 0,
            malformed_logged: 0,
            last_malformed_log: None,
            epoch: (start, wall),
        })
    }

    fn timestamp(&self, now: Instant) -> Timestamp {
        Timestamp::from_system_time(self.epoch.1 + now.saturating_duration_since(self.epoch.0))
    }

    /// A measurement arrived at `now`.
    pub fn on_measurement(&mut self, m: &Measurement, now: Instant) {
        match self.tracker.update(m, now) {
            Ok(_) => self.schedule.on_measurement(now),
            Err(e) => self.on_malformed(&format!("measurement rejected: {e}"), now),
        }
    }

    /// A record was rejected: count it; log the first few, then at most every 10 s.
    pub fn on_malformed(&mut self, why: &str, now: Instant) {
        self.malformed += 1;
        self.tracker.counters.malformed = u32::try_from(self.malformed).unwrap_or(u32::MAX);
        let quiet = self
            .last_malformed_log
            .is_some_and(|t| now.saturating_duration_since(t) < Duration::from_secs(10));
        if self.malformed_logged < 5 || !quiet {
            tracing::warn!("malformed input ({} so far): {why}", self.malformed);
            self.malformed_logged += 1;
            self.last_malformed_log = Some(now);
        }
    }

    /// Send whatever is due at `now` and flush the output.
    pub fn tick(&mut self, now: Instant) -> Result<(), ServiceError> {
        self.tracker.counters.frames_dropped =
            u32::try_from(self.output.stats.dropped).unwrap_or(u32::MAX);
        self.tracker.signals(now, &mut self.signals);
        let at = self.timestamp(now);
        let (encoder, output, signals, frames) = (
            &mut self.encoder,
            &mut self.output,
            &self.signals,
            &mut self.frames,
        );
        self.schedule
            .take_due(now, |kind| match encoder.encode(kind, signals, frames) {
                Ok(()) => {
                    for f in frames.frames() {
                        output.push(*f, now, at);
                    }
                }
                Err(e) => tracing::error!("encoding {}: {e}", kind.message_name()),
            });
        self.output.flush(now)?;
        Ok(())
    }

    /// The next time `tick` has work.
    pub fn next_deadline(&self) -> Option<Instant> {
        match (self.schedule.next_deadline(), self.output.next_retry()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Counters so far.
    pub fn summary(&self) -> RunSummary {
        RunSummary {
            measurements: self.tracker.counters.measurements,
            malformed: self.malformed,
            frames_sent: self.output.stats.sent,
            frames_dropped: self.output.stats.dropped,
            sequence_gaps: self.tracker.counters.sequence_gaps,
        }
    }
}

/// Open the configured output.
pub fn open_output(config: &Config) -> Result<Output, ServiceError> {
    let queue = config.output.queue_len;
    let retry = Duration::from_millis(config.output.retry_ms);
    let iface = config.log.log_interface.clone();
    let (sink, reopen): (BoxSink, Option<Reopen>) = match config.output_target()? {
        OutputTarget::Stdout => (
            Box::new(CandumpSink::new(std::io::stdout(), &iface, "stdout")),
            None,
        ),
        OutputTarget::LogFile(p) => {
            let f = std::fs::File::create(&p).map_err(|source| crate::bus::BusError::Io {
                context: format!("creating candump log {}", p.display()),
                source,
            })?;
            let what = p.display().to_string();
            (
                Box::new(CandumpSink::new(std::io::BufWriter::new(f), &iface, &what)),
                None,
            )
        }
        OutputTarget::Can(name) => {
            let reopen_name = name.clone();
            let reopen: Reopen =
                Box::new(move || SocketCanSink::open(&reopen_name).map(|s| Box::new(s) as BoxSink));
            let sink: BoxSink = match SocketCanSink::open(&name) {
                Ok(s) => Box::new(s),
                Err(e) => {
                    // Start anyway: the interface may come up later; Output retries.
                    tracing::warn!("{e}");
                    Box::new(DownSink(name.clone()))
                }
            };
            (sink, Some(reopen))
        }
    };
    Ok(Output::new(sink, reopen, queue, retry))
}

/// Stand-in for an interface that could not be opened at start-up.
struct DownSink(String);

impl crate::bus::FrameSink for DownSink {
    fn send(
        &mut self,
        _: &crate::codec::CanFrame,
        _: Timestamp,
    ) -> Result<(), crate::bus::BusError> {
        Err(crate::bus::BusError::InterfaceDown {
            iface: self.0.clone(),
            source: std::io::Error::from_raw_os_error(libc::ENODEV),
        })
    }
}

/// Build the encoder (checking the DBC against what the gateway needs).
pub fn build_encoder(config: &Config) -> Result<(GatewayEncoder, Database), ServiceError> {
    let (db, origin) = load_dbc(config)?;
    let enc =
        GatewayEncoder::new(db.clone()).map_err(|source| ServiceError::Dbc { origin, source })?;
    Ok((enc, db))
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
    let beams = config
        .geometry
        .build()
        .map_err(|e| ServiceError::Plan(e.to_string()))?
        .beam_count();
    let pipeline = build_pipeline(&config, beams)?;
    let setup = InputSetup {
        pace: config.input.pace,
        max_record_bytes: config.input.max_record_bytes,
        sim_duration_s: config.input.sim_duration_s,
        db,
    };
    let events =
        input::start(&config.input_source()?, pipeline, setup).map_err(ServiceError::Input)?;
    run_with(&config, encoder, output, events, shutdown).await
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
    let mut core = Core::new(config, encoder, output, now(), SystemTime::now())?;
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
                Some(InputEvent::Failed(why)) => return Err(ServiceError::Input(why)),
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

/// Run a recording (or any record sequence) through the gateway on the head's own clock,
/// as fast as possible: cyclic messages fall at head-time deadlines, so the candump log
/// looks as if recorded live. `records` yields raw record bytes.
pub fn run_offline<B: AsRef<[u8]>>(
    config: &Config,
    records: impl IntoIterator<Item = Result<B, String>>,
    output: Output,
) -> Result<RunSummary, ServiceError> {
    let mut it = records.into_iter();
    run_offline_from(
        config,
        |buf| {
            it.next().map(|r| {
                r.map(|b| {
                    buf.clear();
                    buf.extend_from_slice(b.as_ref());
                })
            })
        },
        output,
    )
}

/// [`run_offline`] over a pull source: `next(buf)` fills `buf` with the next record and
/// returns `Some(Ok(()))`, `Some(Err(why))` for a rejected entry (counted), or `None` at the
/// end. The buffer is reused, so a long recording allocates nothing per record.
pub fn run_offline_from(
    config: &Config,
    mut next: impl FnMut(&mut Vec<u8>) -> Option<Result<(), String>>,
    output: Output,
) -> Result<RunSummary, ServiceError> {
    let (encoder, _db) = build_encoder(config)?;
    let beams = config
        .geometry
        .build()
        .map_err(|e| ServiceError::Plan(e.to_string()))?
        .beam_count();
    let mut pipeline = build_pipeline(config, beams)?;
    let base = Instant::now();
    let mut core = Core::new(config, encoder, output, base, SystemTime::now())?;
    let mut first: Option<u64> = None;
    let mut t = base;
    let mut buf = Vec::new();
    while let Some(r) = next(&mut buf) {
        if let Err(why) = r {
            core.on_malformed(&why, t);
            continue;
        }
        match pipeline.process(&buf) {
            Ok(m) => {
                let t0 = *first.get_or_insert(m.head_time_ns);
                t = t.max(base + Duration::from_nanos(m.head_time_ns.saturating_sub(t0)));
                while let Some(d) = core.next_deadline().filter(|d| *d < t) {
                    core.tick(d)?;
                }
                core.on_measurement(&m, t);
                core.tick(t)?;
            }
            Err(e) => core.on_malformed(&e.to_string(), t),
        }
    }
    core.output.flush(t)?;
    Ok(core.summary())
}

/// `file:` and `sim:` inputs at `pace = "fast"`: as fast as possible on the head's clock.
fn run_fast(config: &Config, source: &InputSource) -> Result<RunSummary, ServiceError> {
    let output = open_output(config)?;
    match source {
        InputSource::File(path) => {
            let file = std::fs::File::open(path).map_err(|e| {
                ServiceError::Input(format!("cannot open recording {}: {e}", path.display()))
            })?;
            let mut reader = RecordingReader::new(std::io::BufReader::new(file))
                .map_err(|e| ServiceError::Input(format!("{}: {e}", path.display())))?;
            let mut failed = false;
            run_offline_from(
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
            )
        }
        InputSource::Sim(name) => {
            let scenario =
                input::load_scenario(name).map_err(|e| ServiceError::Input(e.to_string()))?;
            let mut sim = crate::sim::Simulator::new(&scenario)
                .map_err(|e| ServiceError::Input(e.to_string()))?;
            if let Some(d) = config.input.sim_duration_s {
                sim.limit_blocks((d * scenario.block_rate_hz).ceil() as u64);
            }
            run_offline_from(
                config,
                |buf| match sim.next_record(buf) {
                    Ok(Some(_)) => Some(Ok(())),
                    Ok(None) => None,
                    Err(e) => Some(Err(format!("simulator: {e}"))),
                },
                output,
            )
        }
        _ => Err(ServiceError::Plan(
            "pace = \"fast\" applies to file: and sim: inputs only".into(),
        )),
    }
}
