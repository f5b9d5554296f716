//! Assembling the gateway from a validated [`Config`]: the DBC and its encoder, the send
//! plan, the record pipeline, the tracker, the output queue and its sink, and the offline
//! run that ties them together without tokio.
//!
//! The layer between the configuration and the components (as ripgrep builds its matcher,
//! searcher and printer from its validated arguments): [`crate::gateway`] knows nothing of
//! the config file, [`crate::service`] and [`crate::tools::replay`] call this module.

use crate::app::config::{Config, ConfigError, InputFormat, InputSource, OutputTarget, SendMode};
use crate::bus::candump::CandumpSink;
use crate::bus::detached::DetachedLogSink;
use crate::bus::queue::{BoxSink, Output, Reopen};
use crate::bus::socketcan::SocketCanSink;
use crate::bus::{BusError, FrameSink, Timestamp};
use crate::codec::{CanFrame, Database, DbcError};
use crate::gateway::core::{self, Core, RunSummary};
use crate::gateway::pipeline::Pipeline;
use crate::gateway::schedule::{Mode, Planned};
use crate::gateway::tracker::Tracker;
use crate::gateway::vehicle::VehicleCore;
use crate::gateway::vehicle_feed::VehicleInput;
use crate::head::sampling::{SamplingError, SamplingHeader};
use crate::physics::solve::Solver;
use crate::signals::{names, GatewayEncoder, InfoSignals, MessageKind, DEFAULT_DBC};
use crate::sim::Scenario;
use crate::vehicle::{SlipGate, VehicleStage};
use std::path::Path;
use std::time::{Duration, Instant, SystemTime};
use thiserror::Error;

/// Why the gateway cannot be assembled from a config.
#[derive(Debug, Error)]
pub enum AssembleError {
    /// The DBC lacks something or cannot be read (the cause is the `source`).
    #[error("DBC {origin}")]
    Dbc {
        /// Which DBC.
        origin: String,
        /// Why.
        source: DbcError,
    },
    /// `output.messages.NAME` names no output message.
    #[error("{origin}: `output.messages.{name}` is not an output message (accepted: {known})")]
    UnknownMessage {
        /// Which config.
        origin: String,
        /// The key's message name.
        name: String,
        /// The output messages, comma-separated.
        known: String,
    },
    /// A cyclic message has no cycle time in the DBC or the config.
    #[error(
        "{name} is cyclic but the DBC gives no GenMsgCycleTime: set output.messages.{name}.cycle_ms"
    )]
    NoCycleTime {
        /// The message.
        name: &'static str,
    },
    /// The `[geometry]` does not describe a usable head.
    #[error("geometry")]
    Geometry(#[source] crate::physics::geometry::GeometryError),
    /// No velocity solver exists for the geometry.
    #[error("velocity solver")]
    Solver(#[source] crate::physics::solve::SolveError),
    /// The `sim:` scenario cannot be loaded.
    #[error("input sim:{name}")]
    Scenario {
        /// The scenario name or path.
        name: String,
        /// Why.
        #[source]
        source: crate::sim::SimError,
    },
    /// A recording's sampling text does not parse.
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    /// The output cannot be opened, or failed in an offline run.
    #[error("output")]
    Output(#[from] BusError),
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The yaw-rate input cannot be set up.
    #[error(transparent)]
    Vehicle(#[from] Box<crate::gateway::vehicle_feed::VehicleInputError>),
}

/// Built-in scenarios, embedded so `sim:NAME` works from any directory.
pub(crate) const BUILTIN_SCENARIOS: &[(&str, &str)] = &[
    (
        "straight",
        include_str!("../../config/scenarios/straight.toml"),
    ),
    (
        "cornering",
        include_str!("../../config/scenarios/cornering.toml"),
    ),
    ("bumpy", include_str!("../../config/scenarios/bumpy.toml")),
    (
        "standstill",
        include_str!("../../config/scenarios/standstill.toml"),
    ),
    (
        "edge_crossing",
        include_str!("../../config/scenarios/edge_crossing.toml"),
    ),
    (
        "fold_real",
        include_str!("../../config/scenarios/fold_real.toml"),
    ),
    ("slalom", include_str!("../../config/scenarios/slalom.toml")),
    (
        "two_heads",
        include_str!("../../config/scenarios/two_heads.toml"),
    ),
];

/// Load `sim:NAME` (a built-in scenario) or `sim:PATH` (a scenario TOML); `NAME#HEAD` or
/// `PATH#HEAD` is head `HEAD` of a scenario with `[[heads]]` (what one head of it sends).
pub fn load_scenario(name: &str) -> Result<Scenario, crate::sim::SimError> {
    if let Some((base, head)) = name.rsplit_once('#') {
        return load_scenario(base)?.for_head(head);
    }
    if let Some((n, text)) = BUILTIN_SCENARIOS.iter().find(|(n, _)| *n == name) {
        return Scenario::from_toml_str(text, &format!("<built-in scenario {n}>"));
    }
    read_scenario(Path::new(name))
}

/// Read, parse and validate a scenario file of at most [`crate::limits::MAX_CONFIG_BYTES`]
/// (`Scenario::load` reads any length; an endless file must be an error, not all memory).
pub fn read_scenario(path: &Path) -> Result<Scenario, crate::sim::SimError> {
    let file = path.display().to_string();
    let text =
        crate::limits::read_text_file(path, crate::limits::MAX_CONFIG_BYTES).map_err(|e| {
            crate::sim::SimError::Read {
                file: file.clone(),
                message: e.to_string(),
            }
        })?;
    Scenario::from_toml_str(&text, &file)
}

/// Load the configured DBC (or the embedded one).
pub(crate) fn load_dbc(config: &Config) -> Result<(Database, String), AssembleError> {
    match &config.output.dbc {
        Some(p) => {
            let origin = p.display().to_string();
            Database::from_file(p)
                .map(|d| (d, origin.clone()))
                .map_err(|source| AssembleError::Dbc { origin, source })
        }
        None => {
            let origin = "<embedded dbc/tldv.dbc>".to_string();
            Database::from_dbc_str(DEFAULT_DBC)
                .map(|d| (d, origin.clone()))
                .map_err(|source| AssembleError::Dbc { origin, source })
        }
    }
}

/// Build the encoder (checking the DBC against what the gateway needs).
pub fn build_encoder(config: &Config) -> Result<(GatewayEncoder, Database), AssembleError> {
    let (db, origin) = load_dbc(config)?;
    let enc = GatewayEncoder::with_heads(db.clone(), config.is_fused())
        .map_err(|source| AssembleError::Dbc { origin, source })?;
    Ok((enc, db))
}

/// The effective send plan: DBC cycle times and send types, overridden by the config.
pub fn send_plan(config: &Config, encoder: &GatewayEncoder) -> Result<Vec<Planned>, AssembleError> {
    for name in config.output.messages.keys() {
        if !MessageKind::ALL.iter().any(|k| k.message_name() == name) {
            let known: Vec<_> = MessageKind::ALL.iter().map(|k| k.message_name()).collect();
            return Err(AssembleError::UnknownMessage {
                origin: config.origin.clone(),
                name: name.clone(),
                known: known.join(", "),
            });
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
        if kind.is_event()
            || !encoder.has(kind)
            || !o.enabled.unwrap_or(kind.default_enabled())
            || (kind.is_vehicle()
                && config.reference_points.is_empty()
                && !(kind == MessageKind::YawRate && config.is_fused()))
        {
            continue;
        }
        let dbc_mode = match encoder.send_type(kind) {
            Some("Event") | Some("OnChange") | Some("OnMeasurement") => SendMode::OnMeasurement,
            _ => SendMode::Cyclic,
        };
        let mode = match o.send.unwrap_or(dbc_mode) {
            SendMode::Cyclic => {
                let ms = o
                    .cycle_ms
                    .or(encoder.cycle_time_ms(kind))
                    .filter(|ms| *ms > 0)
                    .ok_or(AssembleError::NoCycleTime { name })?;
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
pub(crate) fn info_signals(config: &Config) -> InfoSignals {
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

/// Number of beams of the configured geometry.
pub fn beam_count(config: &Config) -> Result<usize, AssembleError> {
    Ok(config
        .geometry
        .build()
        .map_err(AssembleError::Geometry)?
        .beam_count())
}

/// The `sim:NAME` input's scenario.
fn input_scenario(name: &str) -> Result<Scenario, AssembleError> {
    load_scenario(name).map_err(|source| AssembleError::Scenario {
        name: name.to_owned(),
        source,
    })
}

/// The record pipeline for a config. The sampling mode is `dsp.direction` and
/// `input.sign_pattern`, except that a `sim:` scenario's own mode replaces them (the built-in
/// head knows how it samples), and a `file:` recording's header mode replaces the default
/// `"iq"` (see [`crate::head::sampling`]).
pub fn build_pipeline(config: &Config, beams: usize) -> Result<Pipeline, AssembleError> {
    let mut dsp = config.dsp.clone();
    let s = effective_sampling(config)?;
    dsp.direction = s.direction;
    Ok(Pipeline::new(
        beams,
        dsp,
        s.sign_pattern
            .unwrap_or_else(|| config.input.sign_pattern.clone()),
    ))
}

/// The sampling mode the pipeline runs with (see [`build_pipeline`]), as a recording's
/// header carries it: what the drive recorder writes, so that its recording replays with
/// the mode the live run used.
pub(crate) fn effective_sampling(config: &Config) -> Result<SamplingHeader, AssembleError> {
    let mut direction = config.dsp.direction;
    let mut signs = config.input.sign_pattern.clone();
    match &config.input.source {
        InputSource::Sim(name) => {
            let s = input_scenario(name)?.sampling_header();
            direction = s.direction;
            if let Some(p) = s.sign_pattern {
                signs = p;
            }
        }
        InputSource::File(path) if config.input.format == InputFormat::Tldv => {
            if let Some(s) = SamplingHeader::of_recording(path)? {
                s.apply(&mut direction, &mut signs);
            }
        }
        _ => {
            // WAV, SigMF and raw streams: complex samples are I/Q (the records say so);
            // real ones make the default "iq" give way to real-unsigned with
            // input.sign_pattern, and a real mode set in the config wins.
            if source_sample_type(config).is_some_and(|t| !t.complex) {
                let real = SamplingHeader {
                    direction: crate::head::sampling::SamplingMode::RealUnsigned,
                    sign_pattern: None,
                };
                real.apply(&mut direction, &mut signs);
            }
        }
    }
    Ok(SamplingHeader {
        direction,
        sign_pattern: Some(signs),
    })
}

/// The sample type of a `wav:` or `sigmf:` input (from its header; `None` when it cannot be
/// read: the input says why when it starts) or of a raw stream (`[input.raw]`).
pub fn source_sample_type(config: &Config) -> Option<crate::head::raw::SampleType> {
    let beams = beam_count(config).ok()?;
    match &config.input.source {
        InputSource::Wav(p) => crate::head::wav::WavInfo::open(p, beams, config.dsp.n)
            .ok()
            .map(|(i, _)| i.format.sample),
        InputSource::Sigmf(p) => crate::head::sigmf::SigmfInfo::open(p, beams, config.dsp.n)
            .ok()
            .map(|(i, _)| i.format.sample),
        _ => (config.input.format == InputFormat::Raw)
            .then_some(config.input.raw)
            .flatten()
            .map(|r| r.sample),
    }
}

/// The gateway core for a config: tracker (geometry, gating, cycle filter, info), send plan, `encoder` and
/// `output`; `start` is time zero of the schedule and `wall` its wall-clock time.
pub fn build_core(
    config: &Config,
    encoder: GatewayEncoder,
    output: Output,
    start: Instant,
    wall: SystemTime,
) -> Result<Core, AssembleError> {
    let plan = send_plan(config, &encoder)?;
    let heads = config.head_configs();
    let fused = config
        .is_fused()
        .then(|| build_fused(&heads, &encoder, start))
        .transpose()?;
    // With `[[heads]]`, head 0's one-head config is the core's; the others are lanes.
    let config = &heads[0].1;
    let tracker = build_tracker(config, &encoder)?;
    let mut core = Core::new(tracker, encoder, &plan, output, start, wall);
    if let Some(f) = fused {
        core = core.with_fused(f);
    }
    if config.control.is_some() {
        let m = config.mounting.unwrap_or_default();
        let settings = crate::vehicle::CalibrationSettings {
            roll_deg: m.roll_deg,
            head_position_m: m.position_m,
            ..crate::vehicle::CalibrationSettings::default()
        };
        let yaw = !matches!(
            config.vehicle_config().source,
            crate::vehicle::VehicleSource::None
        );
        let template =
            crate::gateway::commands::LiveCalibration::new(solver_for(config)?, settings, yaw)
                .map_err(|e| {
                    AssembleError::Config(ConfigError::Invalid {
                        file: config.origin.clone(),
                        key: "control".into(),
                        message: e.to_string(),
                    })
                })?;
        core = core.with_commands(template);
    }
    Ok(match build_vehicle(config, start)? {
        Some(v) => core.with_vehicle(v),
        None => core,
    })
}

/// The tracker of a one-head config (solver, gating, alias lock, cycle filter), its σ
/// resolution taken from `encoder`'s `TLDV_Velocity`.
fn build_tracker(config: &Config, encoder: &GatewayEncoder) -> Result<Tracker, AssembleError> {
    let geometry = config.geometry.build().map_err(AssembleError::Geometry)?;
    let solver = Solver::new(&geometry).map_err(AssembleError::Solver)?;
    let mut tracker = Tracker::new(solver, config.gating.clone(), info_signals(config))
        .with_ambiguity(&config.ambiguity)
        .with_filter(&config.filter)
        .map_err(|source| ConfigError::Filter {
            file: config.origin.clone(),
            source,
        })?;
    // The σ sent describes the value as the bus carries it, rounding included.
    if let Some(vel) = encoder.message(MessageKind::Velocity) {
        tracker.set_value_steps(
            [names::VX, names::VY, names::VZ]
                .map(|n| vel.signal_index(n).map_or(0.0, |i| vel.signals[i].factor)),
        );
    }
    Ok(tracker)
}

/// The `[[heads]]` stage: a lane per head (head 0's tracker is the core's), the
/// rigid-body filter over their lever arms, the reference points and output point.
fn build_fused(
    heads: &[(String, Config)],
    encoder: &GatewayEncoder,
    start: Instant,
) -> Result<crate::gateway::fused::FusedStage, AssembleError> {
    let first = &heads[0].1;
    let mut lanes = Vec::with_capacity(heads.len());
    let mut arms = Vec::with_capacity(heads.len());
    let positions: Vec<[f64; 3]> = heads
        .iter()
        .map(|(_, c)| c.mounting.unwrap_or_default().position_m)
        .collect();
    for (i, (name, c)) in heads.iter().enumerate() {
        let mounting = c.mounting()?;
        arms.push(mounting.position());
        lanes.push(crate::gateway::fused::HeadLane {
            name: name.clone(),
            tracker: (i > 0).then(|| build_tracker(c, encoder)).transpose()?,
            mounting,
        });
    }
    let gyro = !matches!(
        first.vehicle_config().source,
        crate::vehicle::VehicleSource::None
    ) && first.fusion.vehicle_yaw_sigma_dps > 0.0;
    let settings = first.fusion.settings();
    let filter = if gyro {
        crate::fusion::RigidBodyFilter::with_yaw_sensor(&arms, settings)
    } else {
        crate::fusion::RigidBodyFilter::new(&arms, settings)
    }
    .map_err(|e| {
        AssembleError::Config(ConfigError::Invalid {
            file: first.origin.clone(),
            key: "heads".into(),
            message: e.to_string(),
        })
    })?;
    Ok(crate::gateway::fused::FusedStage::new(
        lanes,
        filter,
        first.reference_points()?,
        nalgebra::Vector3::from(first.fusion.output_point(&positions)),
        &first.gating,
        start,
    )
    .with_vehicle_yaw_sigma(gyro.then(|| first.fusion.vehicle_yaw_sigma_dps.to_radians())))
}

/// The velocity solver of the configured geometry.
pub(crate) fn solver_for(config: &Config) -> Result<Solver, AssembleError> {
    let geometry = config.geometry.build().map_err(AssembleError::Geometry)?;
    Solver::new(&geometry).map_err(AssembleError::Solver)
}

/// The vehicle stage for a config, or `None` when it has none of `[mounting]`,
/// `[[reference_points]]`, `[vehicle]` (the bus is then exactly as without the stage).
pub fn build_vehicle(
    config: &Config,
    start: Instant,
) -> Result<Option<VehicleCore>, AssembleError> {
    if config.mounting.is_none()
        && config.reference_points.is_empty()
        && config.vehicle.is_none()
        && config.control.is_none()
    {
        return Ok(None);
    }
    let scenario = match &config.input.source {
        InputSource::Sim(name) => {
            let mut sc = input_scenario(name)?;
            if let Some(d) = config.input.sim_duration_s {
                sc.duration_s = d;
            }
            Some(sc)
        }
        _ => None,
    };
    let input = VehicleInput::new(config.vehicle_config(), &config.origin, scenario.as_ref())
        .map_err(Box::new)?;
    let gate = SlipGate {
        on_mps: config.gating.slip_on_speed_mps,
        off_mps: config.gating.slip_off_speed_mps,
    };
    let stage = VehicleStage::new(config.mounting()?, config.reference_points()?, gate);
    Ok(Some(VehicleCore::new(stage, input, start)))
}

/// How a candump log output (`log:PATH`, `log:-`) is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LogWrites {
    /// In the caller's thread: offline runs, where a slow disk slows the run and no frame
    /// may be dropped.
    Blocking,
    /// From a thread of its own ([`crate::bus::detached`]): the live service, which must
    /// never wait for a reader; a stalled one drops frames like a full CAN queue.
    Detached,
}

/// Open the configured outputs (`output.target`, one or several): each gets a queue of its
/// own in the [`Output`], and every frame goes to each.
pub(crate) fn open_output(config: &Config, writes: LogWrites) -> Result<Output, AssembleError> {
    let queue = config.output.queue_len;
    let retry = Duration::from_millis(config.output.retry_ms);
    let mut output: Option<Output> = None;
    for target in &config.output.target {
        let (sink, reopen) = open_target(config, target, writes)?;
        let what = target.to_string();
        match output.as_mut() {
            None => output = Some(Output::new(sink, reopen, queue, retry).named(&what)),
            Some(o) => o.add_named(&what, sink, reopen),
        }
    }
    output.ok_or_else(|| {
        AssembleError::Config(ConfigError::Invalid {
            file: config.origin.clone(),
            key: "output.target".into(),
            message: "needs at least one target".into(),
        })
    })
}

/// Open one output target: its sink and, for CAN, how to reopen it.
fn open_target(
    config: &Config,
    target: &OutputTarget,
    writes: LogWrites,
) -> Result<(BoxSink, Option<Reopen>), AssembleError> {
    let iface = config.log.log_interface.clone();
    Ok(match (target, writes) {
        (OutputTarget::Stdout, LogWrites::Detached) => (
            Box::new(DetachedLogSink::spawn(
                Box::new(|| Ok(Box::new(std::io::stdout()) as Box<dyn std::io::Write + Send>)),
                &iface,
                "stdout",
            )?),
            None,
        ),
        (OutputTarget::LogFile(p), LogWrites::Detached) => {
            let what = p.display().to_string();
            let path = p.clone();
            // A FIFO is opened by the writer thread (opening blocks until a reader opens
            // it); a file here, so that a path that cannot be created stops the start.
            let open: crate::bus::detached::OpenWriter = if is_fifo(p) {
                Box::new(move || {
                    let f = std::fs::OpenOptions::new().write(true).open(&path)?;
                    Ok(Box::new(f) as Box<dyn std::io::Write + Send>)
                })
            } else {
                let f = create_log(p)?;
                Box::new(move || Ok(Box::new(f) as Box<dyn std::io::Write + Send>))
            };
            (Box::new(DetachedLogSink::spawn(open, &iface, &what)?), None)
        }
        (OutputTarget::Stdout, LogWrites::Blocking) => (
            Box::new(CandumpSink::new(std::io::stdout(), &iface, "stdout")),
            None,
        ),
        (OutputTarget::LogFile(p), LogWrites::Blocking) => {
            let f = create_log(p)?;
            let what = p.display().to_string();
            (
                Box::new(CandumpSink::new(std::io::BufWriter::new(f), &iface, &what)),
                None,
            )
        }
        (OutputTarget::Can(name), _) => {
            let reopen_name = name.clone();
            let reopen: Reopen =
                Box::new(move || SocketCanSink::open(&reopen_name).map(|s| Box::new(s) as BoxSink));
            let sink: BoxSink = match SocketCanSink::open(name) {
                Ok(s) => Box::new(s),
                Err(e) => {
                    // Start anyway: the interface may come up later; Output retries.
                    tracing::warn!("{}; will retry", crate::report::chain(&e));
                    Box::new(DownSink(name.clone()))
                }
            };
            (sink, Some(reopen))
        }
    })
}

fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::metadata(p).is_ok_and(|m| m.file_type().is_fifo())
}

fn create_log(p: &Path) -> Result<std::fs::File, BusError> {
    std::fs::File::create(p).map_err(|source| BusError::Io {
        context: format!("creating candump log {}", p.display()),
        source,
    })
}

/// Stand-in for an interface that could not be opened at start-up.
struct DownSink(String);

impl FrameSink for DownSink {
    fn send(&mut self, _: &CanFrame, _: Timestamp) -> Result<(), BusError> {
        Err(BusError::InterfaceDown {
            iface: self.0.clone(),
            source: std::io::Error::from_raw_os_error(libc::ENODEV),
        })
    }
}

/// Run a sequence of records through the gateway on the head's own clock, as fast as
/// possible (see `core::run_offline`). `records` yields raw record bytes; a recording file is
/// read with [`run_offline_from`] and a [`RecordingEntries`](crate::RecordingEntries) instead.
pub fn run_offline<B: AsRef<[u8]>>(
    config: &Config,
    records: impl IntoIterator<Item = B>,
    output: Output,
) -> Result<RunSummary, AssembleError> {
    let mut it = records.into_iter();
    run_offline_from(
        config,
        |buf| {
            let b = it.next()?;
            buf.clear();
            buf.extend_from_slice(b.as_ref());
            Some(Ok::<(), std::convert::Infallible>(()))
        },
        output,
    )
}

/// [`run_offline`] over a pull source: `next(buf)` fills `buf` with the next record and
/// returns `Some(Ok(()))`, `Some(Err(e))` for an entry it could not read (counted as malformed
/// input), or `None` at the end.
pub fn run_offline_from<E: std::error::Error + 'static>(
    config: &Config,
    next: impl FnMut(&mut Vec<u8>) -> Option<Result<(), E>>,
    output: Output,
) -> Result<RunSummary, AssembleError> {
    run_offline_at(config, next, output, None)
}

/// [`run_offline_from`] with the first record at system time `wall` (frame times and
/// `TLDV_Time`); `None`: now.
pub(crate) fn run_offline_at<E: std::error::Error + 'static>(
    config: &Config,
    next: impl FnMut(&mut Vec<u8>) -> Option<Result<(), E>>,
    output: Output,
    wall: Option<SystemTime>,
) -> Result<RunSummary, AssembleError> {
    let (encoder, _db) = build_encoder(config)?;
    let mut pipeline = build_pipeline(config, beam_count(config)?)?;
    let base = Instant::now();
    let core = build_core(
        config,
        encoder,
        output,
        base,
        wall.unwrap_or_else(SystemTime::now),
    )?;
    Ok(core::run_offline(&mut pipeline, core, base, next)?)
}

/// One pipeline per head of `config` (one for a one-head config), each stamping its head's
/// index on its measurements.
pub fn head_pipelines(config: &Config) -> Result<Vec<Pipeline>, AssembleError> {
    config
        .head_configs()
        .iter()
        .enumerate()
        .map(|(i, (_, c))| {
            let p = build_pipeline(c, beam_count(c)?)?;
            Ok(p.for_head(u8::try_from(i).unwrap_or(u8::MAX)))
        })
        .collect()
}

/// [`run_offline_from`] for a `[[heads]]` config: `next(buf)` fills `buf` with the next
/// record in time order and says which head (its place in `[[heads]]`) it is of.
pub fn run_offline_heads<E: std::error::Error + 'static>(
    config: &Config,
    next: impl FnMut(&mut Vec<u8>) -> Option<Result<usize, E>>,
    output: Output,
) -> Result<RunSummary, AssembleError> {
    let (encoder, _db) = build_encoder(config)?;
    let mut pipelines = head_pipelines(config)?;
    let base = Instant::now();
    let core = build_core(config, encoder, output, base, SystemTime::now())?;
    Ok(core::run_offline_heads(&mut pipelines, core, base, next)?)
}

/// [`run_offline_heads`], returning each head's report from the rigid-body filter at the
/// end of the drive (name, state and counters), for `tldv calibrate`'s agreement check.
pub(crate) fn run_offline_heads_reports<E: std::error::Error + 'static>(
    config: &Config,
    next: impl FnMut(&mut Vec<u8>) -> Option<Result<usize, E>>,
    output: Output,
) -> Result<Vec<(String, crate::fusion::HeadReport)>, AssembleError> {
    let (encoder, _db) = build_encoder(config)?;
    let mut pipelines = head_pipelines(config)?;
    let base = Instant::now();
    let core = build_core(config, encoder, output, base, SystemTime::now())?;
    let (_, core, end) = core::run_offline_heads_core(&mut pipelines, core, base, next)?;
    Ok(core
        .fused()
        .map(|f| {
            f.reports(end)
                .into_iter()
                .map(|(n, r)| (n.to_string(), r))
                .collect()
        })
        .unwrap_or_default())
}

/// A recording made by `tldv run --record` re-processed on the live run's send instants
/// (see [`crate::gateway::live_timing`]): `next(buf)` fills `buf` with the next record and
/// returns its receive time (ns since the Unix epoch).
pub(crate) fn run_offline_live<E: std::error::Error + 'static>(
    config: &Config,
    next: impl FnMut(&mut Vec<u8>) -> Option<Result<u64, E>>,
    output: Output,
    timeline: &crate::gateway::live_timing::Timeline,
) -> Result<RunSummary, AssembleError> {
    let (encoder, _db) = build_encoder(config)?;
    let mut pipeline = build_pipeline(config, beam_count(config)?)?;
    let base = Instant::now();
    let wall = std::time::UNIX_EPOCH + std::time::Duration::from_nanos(timeline.start_ns);
    let core = build_core(config, encoder, output, base, wall)?;
    Ok(crate::gateway::live_timing::run_offline_live(
        &mut pipeline,
        core,
        base,
        timeline,
        next,
    )?)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::gateway::commands::{Command, CommandResult};

    /// A calibration started and stopped by command on the simulated slalom (3 s straight
    /// first) finds its true mounting (yaw 1.0°, pitch 0.6°) and is applied to the vehicle
    /// stage at once; start twice is busy, cancel without a run refused, reset zeroes the
    /// distance.
    #[test]
    fn commands_calibrate_apply_and_reset_in_the_core() {
        let text =
            "[input]\nsource = \"sim:slalom\"\n[control]\n[mounting]\nposition_m = [1.5, -0.4, 0.45]\n\
             roll_deg = 0.3\n[vehicle]\nsource = \"sim\"\n\
             yaw_rate = { message = \"VEH_Dynamics\", signal = \"YawRate\", unit = \"deg/s\" }\n";
        let config = Config::from_toml(text, "t.toml").unwrap();
        config.validate().unwrap();
        let (encoder, _) = build_encoder(&config).unwrap();
        let output = Output::new(
            Box::new(crate::bus::memory::MemorySink::new()),
            None,
            4096,
            Duration::from_millis(200),
        );
        let base = Instant::now();
        let mut core = build_core(&config, encoder, output, base, SystemTime::now()).unwrap();
        let mut pipeline = build_pipeline(&config, 3).unwrap();
        let mut sim = crate::sim::Simulator::new(&load_scenario("slalom").unwrap()).unwrap();
        assert_eq!(
            core.command(Some(Command::CalibrationCancel)).result,
            CommandResult::Refused
        );
        assert_eq!(
            core.command(Some(Command::CalibrationStart)).result,
            CommandResult::Done
        );
        assert_eq!(
            core.command(Some(Command::CalibrationStart)).result,
            CommandResult::Busy
        );
        assert_eq!(core.calibration_state(), 1);
        let mut buf = Vec::new();
        // 3.5 s: the 3 s straight, then the turn in (its windows are refused as turning).
        for _ in 0..3500 {
            sim.next_record(&mut buf).unwrap().unwrap();
            let m = pipeline.process(&buf).unwrap();
            let t = base + Duration::from_nanos(m.head_time_ns);
            core.on_measurement(&m, t);
        }
        let o = core.command(Some(Command::CalibrationStop));
        assert_eq!(o.result, CommandResult::Done, "{}", o.message);
        let c = o.applied.unwrap();
        // Tolerances of issue 11 (0.05° yaw, 0.1° pitch); measured ≈ 0.003°.
        assert!((c.yaw_deg - 1.0).abs() < 0.05, "{c:?}");
        assert!((c.pitch_deg - 0.6).abs() < 0.1, "{c:?}");
        let (y, p) = core.mounting_angles_deg().unwrap();
        assert!((y - c.yaw_deg).abs() < 1e-9 && (p - c.pitch_deg).abs() < 1e-9);
        assert_eq!(core.calibration_state(), 2);
        assert!(core.tracker.distance_m() > 50.0);
        assert_eq!(
            core.command(Some(Command::ResetDistance)).result,
            CommandResult::Done
        );
        assert_eq!(core.tracker.distance_m(), 0.0);
        assert_eq!(core.command(None).result, CommandResult::Refused);
    }
}
