//! The gateway configuration file (TOML): what `tldv run` and `tldv check` read.
//!
//! Owns the schema (serde, `deny_unknown_fields` everywhere), its validation into typed
//! settings ([`InputSource`], [`OutputTarget`]), and error messages that name the file, the
//! key and what is accepted. Every key is documented in place in `config/default.toml` (the
//! embedded default) and `config/vehicle.toml`.
//!
//! ```toml
//! [input]
//! source = "sim:straight"          # or udp://127.0.0.1:5555, tcp://…, unix:PATH, file:REC, stdin, can:can1,
//!                                  # wav:PATH, sigmf:PATH, serial:/dev/ttyUSB0?baud=115200
//! format = "tldv"                  # or "raw" (headerless samples, shaped by [input.raw])
//! [output]
//! target = "log:-"                 # or a CAN interface name such as can0, or log:PATH
//! ```

pub mod heads;

use crate::ambiguity::{AmbiguityConfig, AmbiguityError};
use crate::dsp::{EstimatorConfig, Sign};
use crate::gateway::tracker::GatingConfig;
use crate::head::raw::RawFormat;
use crate::physics::geometry::GeometryConfig;
use crate::vehicle::{
    build_points, Mounting, MountingConfig, ReferencePoint, ReferencePointConfig, VehicleConfig,
    VehicleError,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};
use thiserror::Error;

/// The embedded default configuration (`config/default.toml`).
pub(crate) const DEFAULT_CONFIG: &str = include_str!("../../config/default.toml");

/// Errors reading or validating a configuration.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read (the cause is the `source`, printed after it).
    #[error("cannot read config {file}")]
    Read {
        /// The file.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key or wrong type (toml's message names key and line).
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// toml's message.
        message: String,
    },
    /// `[geometry]` does not describe a usable head.
    #[error("{file}: `geometry`")]
    Geometry {
        /// The file.
        file: String,
        /// Why.
        #[source]
        source: crate::physics::geometry::GeometryError,
    },
    /// `[dsp]` is out of range or inconsistent.
    #[error("{file}: `dsp`")]
    Dsp {
        /// The file.
        file: String,
        /// Why.
        #[source]
        source: crate::dsp::DspError,
    },
    /// `[gating]` is out of range or inconsistent.
    #[error("{file}: `gating`")]
    Gating {
        /// The file.
        file: String,
        /// Why (names the key).
        #[source]
        source: crate::gateway::tracker::GatingError,
    },
    /// A `[ambiguity]` value is out of range.
    #[error("{file}")]
    Ambiguity {
        /// The file.
        file: String,
        /// Which key and why.
        #[source]
        source: AmbiguityError,
    },
    /// A value is out of range or inconsistent.
    #[error("{file}: `{key}`: {message}")]
    Invalid {
        /// The file.
        file: String,
        /// Dotted key.
        key: String,
        /// What is wrong and what is accepted.
        message: String,
    },
    /// A `[filter]` key is out of range (the source names the key).
    #[error("{file}")]
    Filter {
        /// The file.
        file: String,
        /// Which key and why.
        #[source]
        source: crate::filter::FilterError,
    },
}

/// How a recording (`file:` input) is paced: `input.pace` and `tldv run --pace` (one
/// spelling for both, from serde and clap).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Pace {
    /// At the pace of the recorded receive timestamps.
    #[default]
    Realtime,
    /// As fast as possible.
    Fast,
}

impl std::fmt::Display for Pace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use clap::ValueEnum as _;
        match self.to_possible_value() {
            Some(v) => f.write_str(v.get_name()),
            None => Ok(()),
        }
    }
}

/// Largest `input.max_record_bytes`: a record of 2²⁰ complex f32 samples on three beams
/// (the protocol's largest block) fits with room to spare.
pub const MAX_RECORD_BYTES: usize = 32 << 20;
/// Largest `output.queue_len` (65 536 frames are about 7 MB).
pub const MAX_QUEUE_LEN: usize = 65_536;

/// `[input]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    /// Where records come from (see [`InputSource::parse`]).
    pub source: InputSource,
    /// Pacing of `file:` and `sim:` inputs.
    pub pace: Pace,
    /// Largest record accepted, bytes.
    pub max_record_bytes: usize,
    /// Sign per beam for real unsigned sampling, e.g. `["negative", "positive", "positive"]`
    /// (forward driving with the Janus layout, θ = 45°).
    pub sign_pattern: Vec<Sign>,
    /// For `sim:` inputs: run this many seconds of head time instead of the scenario's
    /// `duration_s`, shorter or longer (a soak: the motion holds its last keyframe).
    pub sim_duration_s: Option<f64>,
    /// UDP/TCP senders accepted: addresses or CIDR ranges (empty: any; the first sender of
    /// a valid record is then the head until silent for `gating.input_timeout_ms`).
    pub allowed_senders: Vec<String>,
    /// Permission bits of the `unix:` input's socket file (e.g. `0o660`).
    pub unix_socket_mode: u32,
    /// UDP input: records held between the socket and the pipeline (1..=4096). When the head
    /// sends faster than the pipeline processes, the oldest are dropped beyond this.
    pub queue_records: usize,
    /// Hold the kernel's CPU wake-up latency request (PM QoS, `/dev/cpu_dma_latency`) at
    /// this many µs while the service runs: idle CPUs then stay in states that wake within
    /// it (0: polling), so a record that arrives on an idle machine is processed at once,
    /// at the cost of power (`service::cpu_latency`). Unset: the kernel's default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu_latency_us: Option<u32>,
    /// What the byte inputs (udp, tcp, unix, stdin, file) carry: `"tldv"`, the wire protocol,
    /// or `"raw"`, headerless samples shaped by `[input.raw]`.
    #[serde(skip_serializing_if = "InputFormat::is_tldv")]
    pub format: InputFormat,
    /// `[input.raw]`: rate, block, sample type, beams and layout of a raw stream.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub raw: Option<RawFormat>,
}

/// `input.format`: what the byte inputs carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputFormat {
    /// Records of the wire protocol (`docs/laser-head-protocol.md`).
    #[default]
    Tldv,
    /// Headerless samples, cut into blocks as `[input.raw]` says
    /// ([`crate::head::raw`]).
    Raw,
}

impl InputFormat {
    fn is_tldv(&self) -> bool {
        *self == InputFormat::Tldv
    }
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            source: InputSource::Sim("straight".into()),
            pace: Pace::Realtime,
            max_record_bytes: 1 << 20,
            sign_pattern: vec![Sign::Negative, Sign::Positive, Sign::Positive],
            sim_duration_s: None,
            allowed_senders: Vec::new(),
            unix_socket_mode: 0o660,
            queue_records: 16,
            cpu_latency_us: None,
            format: InputFormat::Tldv,
            raw: None,
        }
    }
}

/// Send mode of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SendMode {
    /// At the DBC cycle time, with the newest measurement.
    Cyclic,
    /// As soon as a new measurement is ready, at most once per `min_interval_ms`.
    OnMeasurement,
}

/// `[output.messages.NAME]`: per-message overrides of the DBC.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MessageOverride {
    /// Cycle time in ms instead of the DBC's `GenMsgCycleTime`.
    pub cycle_ms: Option<u32>,
    /// Send mode instead of the DBC's `GenMsgSendType`.
    pub send: Option<SendMode>,
    /// Rate limit for `on_measurement`, ms (default 1).
    pub min_interval_ms: Option<u32>,
    /// `false` to not send this message at all.
    pub enabled: Option<bool>,
}

/// `[output]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Where frames go: one target or a list (see [`OutputTarget::parse`]); every target
    /// gets every frame, and one that fails never stops the others.
    pub target: Targets,
    /// DBC file; the embedded `dbc/tldv.dbc` when absent.
    pub dbc: Option<PathBuf>,
    /// Frames held while the bus is busy or down; the oldest are dropped beyond it.
    pub queue_len: usize,
    /// How often a down CAN interface is retried, ms.
    pub retry_ms: u64,
    /// Per-message overrides, keyed by DBC message name.
    pub messages: BTreeMap<String, MessageOverride>,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            target: Targets::one(OutputTarget::Stdout),
            dbc: None,
            queue_len: 256,
            retry_ms: 200,
            messages: BTreeMap::new(),
        }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// Seconds between one-line summaries at info level (0: none).
    pub summary_interval_s: u64,
    /// Interface name written in candump log lines.
    pub log_interface: String,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            summary_interval_s: 10,
            log_interface: "vcan0".into(),
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `[input]`.
    pub input: InputConfig,
    /// `[geometry]`.
    pub geometry: GeometryConfig,
    /// `[dsp]`: estimator settings for sample records (fs and N come from each record).
    pub dsp: EstimatorConfig,
    /// `[gating]`: timeouts and validity gates.
    pub gating: GatingConfig,
    /// `[ambiguity]`: physical limits, alias resolution and lock acquisition.
    pub ambiguity: AmbiguityConfig,
    /// `[filter]`: the cycle filter between measurements and frames.
    pub filter: crate::filter::FilterConfig,
    /// `[output]`.
    pub output: OutputConfig,
    /// `[log]`.
    pub log: LogConfig,
    /// `[mounting]`: where the head is on the vehicle and how it is turned (absent: at the
    /// vehicle origin, aligned — the bus then carries head-axis values as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mounting: Option<MountingConfig>,
    /// `[vehicle]`: where the yaw rate comes from (absent: `source = "none"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<VehicleConfig>,
    /// `[[reference_points]]`: up to 8 points of the vehicle body sent in `TLDV_RefPoint`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reference_points: Vec<ReferencePointConfig>,
    /// `[record]`: record the drive while running (absent: no recording).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<RecordConfig>,
    /// `[control]`: the local command socket and the state file (absent: neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlConfig>,
    /// `[[heads]]`: several heads on one rigid body (absent: the one head of `[input]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub heads: Vec<heads::HeadConfig>,
    /// `[fusion]`: the rigid-body filter of `[[heads]]`.
    #[serde(default, skip_serializing_if = "is_default_fusion")]
    pub fusion: heads::FusionConfig,
    /// Where this config came from (not a key).
    #[serde(skip)]
    pub origin: String,
}

fn is_default_fusion(f: &heads::FusionConfig) -> bool {
    *f == heads::FusionConfig::default()
}

/// A validated input source. In a config file it is the string [`InputSource::parse`]
/// takes (and [`Display`](std::fmt::Display) writes back), checked when the file is read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum InputSource {
    /// One record per datagram.
    Udp(SocketAddr),
    /// Length-prefixed records; the gateway listens.
    Tcp(SocketAddr),
    /// Length-prefixed records on a Unix stream socket; the gateway listens.
    Unix(PathBuf),
    /// A recording file.
    File(PathBuf),
    /// Length-prefixed records on standard input.
    Stdin,
    /// The built-in simulated head: a scenario name (`straight`, …) or a TOML path.
    Sim(String),
    /// `TLDV_HeadDoppler` frames on a CAN interface.
    Can(String),
    /// A WAV file (RIFF/WAVE): channels are beams, or I/Q pairs of beams.
    Wav(PathBuf),
    /// A SigMF recording: the `.sigmf-meta` / `.sigmf-data` pair, named by either file or by
    /// their common base.
    Sigmf(PathBuf),
    /// Lines of Doppler frequencies (the CSV form) on a serial port.
    Serial {
        /// The device, e.g. `/dev/ttyUSB0`.
        path: PathBuf,
        /// Line speed, bits per second.
        baud: u32,
    },
}

/// Line speeds a `serial:` input accepts (`?baud=`).
pub const BAUD_RATES: &[u32] = &[
    1200, 2400, 4800, 9600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 576_000,
    921_600, 1_000_000, 1_152_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000,
    4_000_000,
];

/// `serial:PATH?baud=N` (without the prefix) → path and speed (115200 when absent).
fn parse_serial(rest: &str) -> Result<InputSource, String> {
    let (path, query) = match rest.split_once('?') {
        Some((p, q)) => (p, Some(q)),
        None => (rest, None),
    };
    if path.is_empty() {
        return Err(format!(
            "`serial:{rest}`: the device path is empty (e.g. serial:/dev/ttyUSB0?baud=115200)"
        ));
    }
    let mut baud = 115_200;
    if let Some(q) = query {
        for kv in q.split('&') {
            match kv.split_once('=') {
                Some(("baud", v)) => {
                    baud = v
                        .parse()
                        .ok()
                        .filter(|b| BAUD_RATES.contains(b))
                        .ok_or_else(|| {
                            format!(
                                "`serial:{rest}`: baud={v} is not a line speed this port takes                                  ({})",
                                BAUD_RATES
                                    .iter()
                                    .map(|b| b.to_string())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            )
                        })?
                }
                _ => {
                    return Err(format!(
                        "`serial:{rest}`: unknown option `{kv}` (accepted: baud=N)"
                    ))
                }
            }
        }
    }
    Ok(InputSource::Serial {
        path: path.into(),
        baud,
    })
}

fn parse_addr(rest: &str) -> Result<SocketAddr, String> {
    let with_host = if rest.starts_with(':') {
        format!("127.0.0.1{rest}")
    } else {
        rest.to_string()
    };
    use std::net::ToSocketAddrs;
    with_host
        .to_socket_addrs()
        .map_err(|e| format!("`{rest}` is not HOST:PORT ({e})"))?
        .next()
        .ok_or_else(|| format!("`{rest}` resolves to no address"))
}

impl InputSource {
    /// Parse `udp://HOST:PORT`, `tcp://HOST:PORT` (`:PORT` binds 127.0.0.1), `unix:PATH`,
    /// `file:REC`, `stdin`, `sim:SCENARIO`, `can:IFACE`, `wav:PATH`, `sigmf:PATH`,
    /// `serial:DEVICE?baud=N`.
    pub fn parse(s: &str) -> Result<Self, String> {
        const ACCEPTED: &str = "udp://HOST:PORT, tcp://HOST:PORT, unix:PATH, file:PATH, stdin, \
                                sim:SCENARIO, can:IFACE, wav:PATH, sigmf:PATH, \
                                serial:DEVICE?baud=N";
        // Longer than a path can be (PATH_MAX): said without echoing it (a 10 MB `sim:`
        // name was printed twice).
        const MAX_SOURCE_BYTES: usize = 4096;
        if s.len() > MAX_SOURCE_BYTES {
            return Err(format!(
                "an input source of {} bytes is longer than any path ({MAX_SOURCE_BYTES} bytes): \
                 `{}…`",
                s.len(),
                s.chars().take(32).collect::<String>()
            ));
        }
        let nonempty = |v: &str, what: &str| {
            if v.is_empty() {
                Err(format!("`{s}`: {what} is empty (accepted: {ACCEPTED})"))
            } else {
                Ok(v.to_string())
            }
        };
        if let Some(r) = s.strip_prefix("udp://") {
            return parse_addr(r).map(InputSource::Udp);
        }
        if let Some(r) = s.strip_prefix("tcp://") {
            return parse_addr(r).map(InputSource::Tcp);
        }
        if let Some(r) = s.strip_prefix("unix:") {
            return nonempty(r, "the path").map(|p| InputSource::Unix(p.into()));
        }
        if let Some(r) = s.strip_prefix("file:") {
            return nonempty(r, "the path").map(|p| InputSource::File(p.into()));
        }
        if let Some(r) = s.strip_prefix("sim:") {
            return nonempty(r, "the scenario").map(InputSource::Sim);
        }
        if let Some(r) = s.strip_prefix("can:") {
            crate::bus::candump::check_iface_name(r)?;
            return Ok(InputSource::Can(r.to_string()));
        }
        if let Some(r) = s.strip_prefix("wav:") {
            return nonempty(r, "the path").map(|p| InputSource::Wav(p.into()));
        }
        if let Some(r) = s.strip_prefix("sigmf:") {
            return nonempty(r, "the path").map(|p| InputSource::Sigmf(p.into()));
        }
        if let Some(r) = s.strip_prefix("serial:") {
            return parse_serial(r);
        }
        if s == "stdin" || s == "-" {
            return Ok(InputSource::Stdin);
        }
        Err(format!("unknown input source `{s}` (accepted: {ACCEPTED})"))
    }
}

/// The config-file string form of a setting type (serde `try_from`/`into` `String`): parsed
/// by its `parse`, errors prefixed with the key it is read from.
macro_rules! string_form {
    ($ty:ty, $key:literal) => {
        impl TryFrom<String> for $ty {
            type Error = String;
            fn try_from(s: String) -> Result<Self, String> {
                Self::parse(&s).map_err(|e| format!(concat!($key, ": {}"), e))
            }
        }

        impl From<$ty> for String {
            fn from(v: $ty) -> String {
                v.to_string()
            }
        }
    };
}

string_form!(InputSource, "input.source");
string_form!(OutputTarget, "output.target");

/// The config-file form: `sim:straight`, `udp://127.0.0.1:5555`, …
impl std::fmt::Display for InputSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            InputSource::Udp(a) => write!(f, "udp://{a}"),
            InputSource::Tcp(a) => write!(f, "tcp://{a}"),
            InputSource::Unix(p) => write!(f, "unix:{}", p.display()),
            InputSource::File(p) => write!(f, "file:{}", p.display()),
            InputSource::Stdin => f.write_str("stdin"),
            InputSource::Sim(s) => write!(f, "sim:{s}"),
            InputSource::Can(i) => write!(f, "can:{i}"),
            InputSource::Wav(p) => write!(f, "wav:{}", p.display()),
            InputSource::Sigmf(p) => write!(f, "sigmf:{}", p.display()),
            InputSource::Serial { path, baud } => {
                write!(f, "serial:{}?baud={baud}", path.display())
            }
        }
    }
}

/// A validated output target; in a config file the string [`OutputTarget::parse`] takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum OutputTarget {
    /// A SocketCAN interface.
    Can(String),
    /// A candump log file.
    LogFile(PathBuf),
    /// candump log lines on standard output.
    Stdout,
}

/// The config-file form: `log:-`, `log:PATH` or the interface name.
impl std::fmt::Display for OutputTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            OutputTarget::Can(i) => f.write_str(i),
            OutputTarget::LogFile(p) => write!(f, "log:{}", p.display()),
            OutputTarget::Stdout => f.write_str("log:-"),
        }
    }
}

impl OutputTarget {
    /// Parse `log:-`, `log:PATH`, or a CAN interface name (`can0`, `vcan0`, `can:can0`).
    pub fn parse(s: &str) -> Result<Self, String> {
        if s == "log:-" || s == "-" {
            return Ok(OutputTarget::Stdout);
        }
        if let Some(p) = s.strip_prefix("log:") {
            if p.is_empty() {
                return Err("`log:` needs a path or `-`".into());
            }
            return Ok(OutputTarget::LogFile(p.into()));
        }
        let iface = s.strip_prefix("can:").unwrap_or(s);
        let ok = !iface.is_empty()
            && iface.len() < 16
            && iface
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.');
        if ok {
            Ok(OutputTarget::Can(iface.to_string()))
        } else {
            Err(format!(
                "`{s}` is neither `log:-`, `log:PATH` nor a CAN interface name (≤ 15 characters)"
            ))
        }
    }
}

/// `[record]`: the drive recorder of `tldv run` (see `crate::service::recorder`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordConfig {
    /// The recording's path; may hold `%Y %m %d %H %M %S` (UTC). The vehicle-bus log is
    /// `PATH.vehicle.log`.
    pub path: String,
    /// Start a new file when one reaches this many MB (10⁶ bytes); absent: never.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_mb: Option<u64>,
    /// Keep only this many recordings of this run (with `max_mb`); absent: all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep: Option<usize>,
}

impl RecordConfig {
    /// Check the keys: `Err((key, why))` names the key under `record.`.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.path.trim().is_empty() {
            return Err((
                "path",
                "is empty (a file path, e.g. /var/log/tldv/drive-%Y%m%d-%H%M%S.tldvrec)".into(),
            ));
        }
        expand_pattern(&self.path, SystemTime::UNIX_EPOCH).map_err(|why| ("path", why))?;
        if let Some(mb) = self.max_mb {
            if !(1..=1_000_000).contains(&mb) {
                return Err(("max_mb", format!("= {mb} must be within 1..=1000000")));
            }
        }
        if let Some(k) = self.keep {
            if k == 0 {
                return Err((
                    "keep",
                    "= 0 would delete every recording; at least 1".into(),
                ));
            }
            if self.max_mb.is_none() {
                return Err((
                    "keep",
                    "needs `record.max_mb` (without rotation there is one file)".into(),
                ));
            }
        }
        Ok(())
    }
}

/// `path` with its time pattern expanded for `at` (UTC).
pub fn expand_pattern(path: &str, at: SystemTime) -> Result<String, String> {
    let secs = at.duration_since(UNIX_EPOCH).unwrap_or_default().as_secs();
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    let mut out = String::with_capacity(path.len() + 8);
    let mut chars = path.chars();
    while let Some(c) = chars.next() {
        if c != '%' {
            out.push(c);
            continue;
        }
        match chars.next() {
            Some('Y') => out.push_str(&format!("{y:04}")),
            Some('m') => out.push_str(&format!("{m:02}")),
            Some('d') => out.push_str(&format!("{d:02}")),
            Some('H') => out.push_str(&format!("{:02}", rem / 3600)),
            Some('M') => out.push_str(&format!("{:02}", rem / 60 % 60)),
            Some('S') => out.push_str(&format!("{:02}", rem % 60)),
            Some('%') => out.push('%'),
            Some(o) => {
                return Err(format!(
                    "`%{o}` in `{path}` is not a time field (accepted: %Y %m %d %H %M %S %%)"
                ))
            }
            None => return Err(format!("`{path}` ends in a lone `%` (write `%%` for one)")),
        }
    }
    Ok(out)
}

/// Year, month, day of a day count since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// `[control]`: commands from the laptop (`tldv ctl`) and the state that survives a
/// restart (the applied mounting calibration, the trip distance).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// The local command socket (`tldv ctl --socket PATH`), a Unix stream socket; absent:
    /// commands only from the CAN bus (`TLDV_Command`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub socket: Option<PathBuf>,
    /// Its permission bits (default 0o660: the service's user and group).
    #[serde(default = "default_control_mode")]
    pub socket_mode: u32,
    /// Where the applied calibration and the trip distance are kept (written atomically);
    /// absent: not kept over a restart.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_file: Option<PathBuf>,
}

fn default_control_mode() -> u32 {
    0o660
}

/// `output.target`: one [`OutputTarget`] (`target = "can0"`) or several (`target = ["can0",
/// "log:/var/log/tldv/drive.log"]`). Never empty; the first is the primary one (its sent
/// count is the summary's). Written back as a string when there is one target, so a config
/// with one target keeps its `TLDV_Info.ConfigHash`.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets(Vec<OutputTarget>);

impl Targets {
    /// One target.
    pub fn one(t: OutputTarget) -> Self {
        Targets(vec![t])
    }

    /// Several targets; an error when `ts` is empty or names one target twice.
    pub fn new(ts: Vec<OutputTarget>) -> Result<Self, String> {
        if ts.is_empty() {
            return Err("needs at least one target (a CAN interface, log:PATH or log:-)".into());
        }
        for (i, t) in ts.iter().enumerate() {
            if ts[..i].contains(t) {
                return Err(format!("`{t}` is given twice"));
            }
        }
        if ts.iter().filter(|t| **t == OutputTarget::Stdout).count() > 1 {
            return Err("`log:-` (stdout) can be given once".into());
        }
        Ok(Targets(ts))
    }

    /// The targets, primary first.
    pub fn iter(&self) -> std::slice::Iter<'_, OutputTarget> {
        self.0.iter()
    }

    /// Number of targets (≥ 1).
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Always `false` (a `Targets` is never empty); for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl<'a> IntoIterator for &'a Targets {
    type Item = &'a OutputTarget;
    type IntoIter = std::slice::Iter<'a, OutputTarget>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

/// The config-file form, comma-separated (`can0, log:/tmp/drive.log`).
impl std::fmt::Display for Targets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, t) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{t}")?;
        }
        Ok(())
    }
}

impl Serialize for Targets {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0.as_slice() {
            [one] => one.serialize(s),
            many => many.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Targets {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            One(String),
            Many(Vec<String>),
        }
        let many = match Form::deserialize(d).map_err(|_| {
            serde::de::Error::custom(
                "output.target: expected a string (`can0`, `log:PATH`, `log:-`) or a list of them",
            )
        })? {
            Form::One(s) => vec![s],
            Form::Many(v) => v,
        };
        let ts = many
            .into_iter()
            .map(OutputTarget::try_from)
            .collect::<Result<Vec<_>, _>>()
            .map_err(serde::de::Error::custom)?;
        Targets::new(ts).map_err(|e| serde::de::Error::custom(format!("output.target: {e}")))
    }
}

impl Config {
    /// Parse TOML text; `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut c: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        c.origin = origin.to_string();
        c.validate()?;
        Ok(c)
    }

    /// The embedded default (`config/default.toml`).
    pub fn embedded_default() -> Result<Self, ConfigError> {
        Self::from_toml(DEFAULT_CONFIG, "<embedded config/default.toml>")
    }

    /// Read and validate a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = crate::limits::read_text_file(path, crate::limits::MAX_CONFIG_BYTES).map_err(
            |source| ConfigError::Read {
                file: file.clone(),
                source,
            },
        )?;
        Self::from_toml(&text, &file)
    }

    fn invalid(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            file: self.origin.clone(),
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// `Err` naming `key` unless `value` is within `range`.
    fn within<T: PartialOrd + std::fmt::Display>(
        &self,
        key: &str,
        value: T,
        range: std::ops::RangeInclusive<T>,
    ) -> Result<(), ConfigError> {
        if range.contains(&value) {
            return Ok(());
        }
        Err(self.invalid(
            key,
            format!(
                "= {value} must be within {}..={}",
                range.start(),
                range.end()
            ),
        ))
    }

    /// Check every value; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let file = || self.origin.clone();
        self.geometry
            .build()
            .map_err(|source| ConfigError::Geometry {
                file: file(),
                source,
            })?;
        self.dsp.validate().map_err(|source| ConfigError::Dsp {
            file: file(),
            source,
        })?;
        self.gating
            .validate()
            .map_err(|source| ConfigError::Gating {
                file: file(),
                source,
            })?;
        self.ambiguity
            .validate()
            .map_err(|source| ConfigError::Ambiguity {
                file: file(),
                source,
            })?;
        self.filter
            .validate()
            .map_err(|source| ConfigError::Filter {
                file: file(),
                source,
            })?;
        self.within(
            "input.max_record_bytes",
            self.input.max_record_bytes,
            64..=MAX_RECORD_BYTES,
        )?;
        self.within("output.queue_len", self.output.queue_len, 1..=MAX_QUEUE_LEN)?;
        self.within("output.retry_ms", self.output.retry_ms, 1..=60_000)?;
        self.within(
            "log.summary_interval_s",
            self.log.summary_interval_s,
            0..=86_400,
        )?;
        crate::bus::candump::check_iface_name(&self.log.log_interface)
            .map_err(|m| self.invalid("log.log_interface", m))?;
        self.allowed_senders()?;
        self.within("input.queue_records", self.input.queue_records, 1..=4096)?;
        if let Some(us) = self.input.cpu_latency_us {
            self.within("input.cpu_latency_us", us, 0..=1_000_000)?;
        }
        if self.input.unix_socket_mode > 0o777 {
            return Err(self.invalid(
                "input.unix_socket_mode",
                format!(
                    "{:#o} is not a permission mode (0o000 ..= 0o777, e.g. 0o660)",
                    self.input.unix_socket_mode
                ),
            ));
        }
        if let Some(d) = self.input.sim_duration_s {
            // At most a scenario's own longest `duration_s` (1e7 s, 116 days).
            if !(d.is_finite() && d > 0.0 && d <= 1e7) {
                return Err(self.invalid(
                    "input.sim_duration_s",
                    format!("= {d} must be a positive number of seconds, at most 1e7"),
                ));
            }
        }
        for (name, o) in &self.output.messages {
            if o.cycle_ms == Some(0) {
                return Err(
                    self.invalid(&format!("output.messages.{name}.cycle_ms"), "must be ≥ 1")
                );
            }
        }
        if let Some(r) = &self.record {
            r.validate()
                .map_err(|(key, why)| self.invalid(&format!("record.{key}"), why))?;
        }
        if let Some(c) = &self.control {
            if c.socket.as_ref().is_some_and(|s| s.as_os_str().is_empty()) {
                return Err(self.invalid("control.socket", "is empty (a path, e.g. /run/tldv/ctl)"));
            }
            if c.socket_mode > 0o777 {
                return Err(self.invalid(
                    "control.socket_mode",
                    format!("{:#o} is not a permission mode (e.g. 0o660)", c.socket_mode),
                ));
            }
        }
        self.validate_raw()?;
        self.mounting()?;
        self.reference_points()?;
        self.vehicle_config()
            .validate()
            .map_err(|e| self.vehicle_invalid(e))?;
        self.validate_heads()
    }

    /// `input.format` and `[input.raw]`: a raw stream needs its table, a byte input, and as
    /// many beams as the geometry.
    fn validate_raw(&self) -> Result<(), ConfigError> {
        match (self.input.format, &self.input.raw) {
            (InputFormat::Tldv, None) => Ok(()),
            (InputFormat::Tldv, Some(_)) => Err(self.invalid(
                "input.raw",
                "is set but input.format is \"tldv\": set input.format = \"raw\" to read a \
                 headerless stream, or remove [input.raw]",
            )),
            (InputFormat::Raw, None) => Err(self.invalid(
                "input.raw",
                "input.format = \"raw\" needs [input.raw] with fs_hz, block, sample, beams \
                 (and layout)",
            )),
            (InputFormat::Raw, Some(raw)) => {
                let byte_input = matches!(
                    self.input.source,
                    InputSource::Udp(_)
                        | InputSource::Tcp(_)
                        | InputSource::Unix(_)
                        | InputSource::Stdin
                        | InputSource::File(_)
                );
                if !byte_input {
                    return Err(self.invalid(
                        "input.format",
                        format!(
                            "= \"raw\" applies to udp://, tcp://, unix:, stdin and file: \
                             inputs, not {}",
                            self.input.source
                        ),
                    ));
                }
                raw.validate("input.raw").map_err(|e| match e {
                    crate::head::raw::RawError::Setting { key, message } => {
                        self.invalid(&key, message)
                    }
                    other => self.invalid("input.raw", other.to_string()),
                })?;
                let beams = self.geometry.build().map(|g| g.beam_count()).unwrap_or(0);
                if raw.beams != beams {
                    return Err(self.invalid(
                        "input.raw.beams",
                        format!("= {} but [geometry] has {beams} beams", raw.beams),
                    ));
                }
                Ok(())
            }
        }
    }

    fn vehicle_invalid(&self, e: VehicleError) -> ConfigError {
        match e {
            VehicleError::Invalid { key, why } => self.invalid(&key, why),
            other => self.invalid("vehicle", other.to_string()),
        }
    }

    /// The head's mounting (the aligned default when `[mounting]` is absent).
    pub fn mounting(&self) -> Result<Mounting, ConfigError> {
        self.mounting
            .map_or(Ok(Mounting::default()), |m| m.build("mounting"))
            .map_err(|e| self.vehicle_invalid(e))
    }

    /// The validated reference points, in config order.
    pub fn reference_points(&self) -> Result<Vec<ReferencePoint>, ConfigError> {
        build_points(&self.reference_points).map_err(|e| self.vehicle_invalid(e))
    }

    /// The `[vehicle]` table (its defaults, `source = "none"`, when absent).
    pub fn vehicle_config(&self) -> VehicleConfig {
        self.vehicle.clone().unwrap_or_default()
    }

    /// `input.allowed_senders`, parsed (empty: any address).
    pub fn allowed_senders(&self) -> Result<Vec<crate::app::ip_range::IpRange>, ConfigError> {
        crate::app::ip_range::parse_allowed(&self.input.allowed_senders)
            .map_err(|e| self.invalid("input.allowed_senders", e))
    }

    /// A 32-bit FNV-1a hash of the effective settings, sent in `TLDV_Info.ConfigHash`.
    ///
    /// Covers what decides the values on the bus; leaves out where the frames go
    /// (`output.target`) and the `[log]` table, so the same config gives the same hash on
    /// every run, whatever log file or interface it writes to.
    pub(crate) fn hash32(&self) -> u32 {
        let mut hashed = self.clone();
        hashed.output.target = Targets::one(OutputTarget::Stdout);
        hashed.log = LogConfig::default();
        // Where the drive is recorded and commanded from is not what the bus says either.
        hashed.record = None;
        hashed.control = None;
        // The hash is of the text with an empty target, as it was while the target was a
        // plain string: every config keeps the hash an ECU may have learnt for it.
        let text = toml::to_string(&hashed).unwrap_or_default().replacen(
            "[output]\ntarget = \"log:-\"\n",
            "[output]\ntarget = \"\"\n",
            1,
        );
        text.bytes().fold(0x811c_9dc5u32, |h, b| {
            (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_tables_parse_and_stay_out_of_the_hash_when_absent() {
        let c = Config::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/config/slalom.toml"
        )))
        .unwrap();
        assert_eq!(c.reference_points().unwrap().len(), 3);
        let m = c.mounting().unwrap();
        assert!((m.angles_rad()[0].to_degrees() - 1.0).abs() < 1e-12);
        assert_eq!(
            c.vehicle_config().source,
            crate::vehicle::VehicleSource::Log("s.log".into())
        );
        // Without the tables nothing of them is serialised: the ConfigHash is unchanged.
        let d = Config::embedded_default().unwrap();
        let text = toml::to_string(&d).unwrap();
        assert!(
            !text.contains("mounting") && !text.contains("vehicle") && !text.contains("reference")
        );
        assert!(toml::to_string(&c)
            .unwrap()
            .contains("[[reference_points]]"));
    }

    #[test]
    fn vehicle_errors_name_file_and_key() {
        for (extra, key) in [
            ("[mounting]\npitch_deg = 91.0\n", "mounting.pitch_deg"),
            ("[vehicle]\nsource = \"bus\"\n", "vehicle.source"),
            ("[vehicle]\ntimeout_ms = 0\n", "vehicle.timeout_ms"),
            (
                "[[reference_points]]\nname = \"a b\"\nposition_m = [0.0, 0.0, 0.0]\n",
                "reference_points[0].name",
            ),
            ("[mounting]\nposition = [0.0, 0.0, 0.0]\n", "position"),
        ] {
            let e = Config::from_toml(&format!("{DEFAULT_CONFIG}\n{extra}"), "x.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains("x.toml") && e.contains(key), "{e}");
        }
    }

    #[test]
    fn input_queue_out_of_range_names_the_key() {
        for n in [0, 4097] {
            let text =
                DEFAULT_CONFIG.replace("queue_records = 16", &format!("queue_records = {n}"));
            assert!(text.contains(&format!("queue_records = {n}")));
            let e = Config::from_toml(&text, "x.toml").unwrap_err().to_string();
            assert!(
                e.contains("x.toml") && e.contains("input.queue_records"),
                "{e}"
            );
        }
    }

    #[test]
    fn cpu_latency_request_is_optional_bounded_and_typed() {
        let with = |v: &str| {
            let text =
                DEFAULT_CONFIG.replace("# cpu_latency_us = 0", &format!("cpu_latency_us = {v}"));
            assert!(text.contains(&format!("cpu_latency_us = {v}")));
            Config::from_toml(&text, "x.toml")
        };
        assert_eq!(
            Config::embedded_default().unwrap().input.cpu_latency_us,
            None
        );
        assert_eq!(with("0").unwrap().input.cpu_latency_us, Some(0));
        for bad in ["2000000", "-1", "\"fast\""] {
            let e = with(bad).unwrap_err().to_string();
            assert!(
                e.contains("x.toml") && e.contains("cpu_latency_us"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn embedded_default_is_valid_and_runs_the_simulator_to_stdout() {
        let c = Config::embedded_default().unwrap();
        assert!(matches!(c.input.source, InputSource::Sim(_)));
        assert_eq!(c.output.target, Targets::one(OutputTarget::Stdout));
    }

    #[test]
    fn shipped_configs_parse() {
        for f in ["config/default.toml", "config/vehicle.toml"] {
            let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
            Config::load(&p).unwrap_or_else(|e| panic!("{f}: {e}"));
        }
    }

    #[test]
    fn typo_names_file_and_key_and_accepted_ones() {
        let e = Config::from_toml("[input]\nsorce = \"stdin\"\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("my.toml") && e.contains("sorce") && e.contains("source"),
            "{e}"
        );
    }

    #[test]
    fn bad_values_name_the_key() {
        for (text, key) in [
            ("[input]\nsource = \"http://x\"\n", "input.source"),
            ("[output]\ntarget = \"log:\"\n", "output.target"),
            ("[geometry]\nalpha_deg = 120\n", "geometry"),
            (
                "[gating]\nslip_on_speed_mps = 0.1\nslip_off_speed_mps = 0.5\n",
                "gating",
            ),
            ("[output]\nqueue_len = 0\n", "output.queue_len"),
            // 10⁹ frames passed `check`, then `run` aborted allocating 112 GB.
            ("[output]\nqueue_len = 1000000000\n", "output.queue_len"),
            (
                "[output]\nretry_ms = 18446744073709551615\n",
                "output.retry_ms",
            ),
            (
                "[input]\nmax_record_bytes = 1000000000000\n",
                "input.max_record_bytes",
            ),
            (
                "[log]\nsummary_interval_s = 18446744073709551615\n",
                "log.summary_interval_s",
            ),
            ("[input]\nsim_duration_s = 1e300\n", "input.sim_duration_s"),
            // Accepted before; `tldv dump` then rejected every line the gateway wrote.
            ("[log]\nlog_interface = \"a b)c\"\n", "log.log_interface"),
            ("[log]\nlog_interface = \"\"\n", "log.log_interface"),
            (
                "[ambiguity]\nmax_lateral_accel_mps2 = -1\n",
                "ambiguity.max_lateral_accel_mps2",
            ),
        ] {
            let e = crate::report::chain(&Config::from_toml(text, "x.toml").unwrap_err());
            assert!(e.contains(key) && e.contains("x.toml"), "{text}: {e}");
        }
    }

    #[test]
    fn the_largest_accepted_values_load() {
        let text = format!(
            "[output]\nqueue_len = {MAX_QUEUE_LEN}\n[input]\nmax_record_bytes = {MAX_RECORD_BYTES}\n"
        );
        let c = Config::from_toml(&text, "x.toml").unwrap();
        assert_eq!(c.output.queue_len, MAX_QUEUE_LEN);
    }

    #[test]
    fn a_config_file_past_the_size_limit_is_an_error_naming_it() {
        let e = crate::report::chain(&Config::load(Path::new("/dev/zero")).unwrap_err());
        assert!(e.contains("/dev/zero") && e.contains("limit"), "{e}");
    }

    #[test]
    fn sources_and_targets_print_as_written() {
        for s in [
            "sim:straight",
            "udp://127.0.0.1:5555",
            "tcp://127.0.0.1:7000",
            "unix:/tmp/h.sock",
            "file:run.tldvrec",
            "stdin",
            "can:vcan1",
        ] {
            assert_eq!(InputSource::parse(s).unwrap().to_string(), s);
        }
        for s in ["log:-", "log:/tmp/x.log", "vcan0"] {
            assert_eq!(OutputTarget::parse(s).unwrap().to_string(), s);
        }
        assert_eq!(Pace::Fast.to_string(), "fast");
    }

    #[test]
    fn head_sources_and_raw_settings_parse_and_name_their_keys() {
        for src in ["wav:x.wav", "sigmf:rec", "serial:/dev/ttyUSB0?baud=921600"] {
            assert_eq!(InputSource::parse(src).unwrap().to_string(), src);
        }
        assert_eq!(
            InputSource::parse("serial:/dev/ttyS0").unwrap(),
            InputSource::Serial {
                path: "/dev/ttyS0".into(),
                baud: 115_200
            }
        );
        for bad in [
            "serial:/dev/x?baud=12345",
            "serial:?baud=9600",
            "serial:/d?parity=odd",
        ] {
            assert!(InputSource::parse(bad).is_err(), "{bad}");
        }
        let raw = "[input]\nsource = \"tcp://:7000\"\nformat = \"raw\"\n[input.raw]\n\
                   fs_hz = 10e6\nblock = 1024\nsample = \"ci16_be\"\nbeams = 3\n";
        let c = Config::from_toml(raw, "x.toml").unwrap();
        assert_eq!(
            c.input.raw.map(|r| r.sample.to_string()).as_deref(),
            Some("ci16_be")
        );
        // The raw table stays in the hash's text only when it is there.
        assert!(toml::to_string(&c).unwrap().contains("[input.raw]"));
        for (text, key) in [
            (raw.replace("beams = 3", "beams = 2"), "input.raw.beams"),
            (raw.replace("block = 1024", "block = 4"), "input.raw.block"),
            (raw.replace("ci16_be", "i12"), "i12"),
            (raw.replace("format = \"raw\"\n", ""), "input.raw"),
            (raw.replace("tcp://:7000", "sim:straight"), "input.format"),
            ("[input]\nformat = \"raw\"\n".to_string(), "input.raw"),
        ] {
            let e = crate::report::chain(&Config::from_toml(&text, "x.toml").unwrap_err());
            assert!(e.contains(key) && e.contains("x.toml"), "{text}: {e}");
        }
    }

    #[test]
    fn config_hash_ignores_where_frames_go_but_not_what_they_say() {
        let a = Config::embedded_default().unwrap();
        let mut b = a.clone();
        b.output.target = Targets::one(OutputTarget::LogFile("/tmp/elsewhere.log".into()));
        b.log.summary_interval_s = 0;
        assert_eq!(a.hash32(), b.hash32());
        b.geometry.alpha_deg += 1.0;
        assert_ne!(a.hash32(), b.hash32());
    }

    #[test]
    fn sources_and_targets_parse() {
        assert_eq!(
            InputSource::parse("udp://:5555").unwrap(),
            InputSource::Udp("127.0.0.1:5555".parse().unwrap())
        );
        assert_eq!(
            InputSource::parse("can:vcan1").unwrap(),
            InputSource::Can("vcan1".into())
        );
        assert_eq!(InputSource::parse("stdin").unwrap(), InputSource::Stdin);
        assert!(InputSource::parse("file:").is_err());
        assert!(InputSource::parse("can:a b").is_err());
        let e = InputSource::parse(&format!("sim:{}", "a".repeat(10 << 20))).unwrap_err();
        assert!(e.len() < 200 && e.contains("10485764 bytes"), "{e}");
        assert_eq!(
            OutputTarget::parse("vcan0").unwrap(),
            OutputTarget::Can("vcan0".into())
        );
        assert_eq!(
            OutputTarget::parse("log:/tmp/x.log").unwrap(),
            OutputTarget::LogFile("/tmp/x.log".into())
        );
        assert!(OutputTarget::parse("this-name-is-far-too-long").is_err());
    }

    /// `output.target` takes a string or a list; a list is every target in order; bad
    /// lists are errors naming the key.
    #[test]
    fn output_target_is_a_string_or_a_list() {
        let one = Config::from_toml("[output]\ntarget = \"vcan0\"\n", "x.toml").unwrap();
        assert_eq!(
            one.output.target,
            Targets::one(OutputTarget::Can("vcan0".into()))
        );
        let two = Config::from_toml(
            "[output]\ntarget = [\"vcan0\", \"log:/tmp/d.log\"]\n",
            "x.toml",
        )
        .unwrap();
        let ts: Vec<_> = two.output.target.iter().cloned().collect();
        assert_eq!(
            ts,
            vec![
                OutputTarget::Can("vcan0".into()),
                OutputTarget::LogFile("/tmp/d.log".into())
            ]
        );
        assert_eq!(two.output.target.to_string(), "vcan0, log:/tmp/d.log");
        // One target serialises as the string it always was (the ConfigHash is kept).
        assert!(toml::to_string(&one)
            .unwrap()
            .contains("target = \"vcan0\""));
        for (text, needle) in [
            ("target = []", "at least one"),
            ("target = [\"vcan0\", \"vcan0\"]", "twice"),
            ("target = [\"log:-\", \"-\"]", "twice"),
            ("target = [\"vcan0\", \"log:\"]", "needs a path"),
            ("target = 3", "a string"),
        ] {
            let e = Config::from_toml(&format!("[output]\n{text}\n"), "x.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("x.toml") && e.contains("output.target") && e.contains(needle),
                "{text}: {e}"
            );
        }
    }
    #[test]
    fn time_patterns_expand_in_utc_and_bad_ones_are_named() {
        // 2026-12-18 08:15:07 UTC.
        let t = UNIX_EPOCH + std::time::Duration::from_secs(1_797_581_707);
        assert_eq!(
            expand_pattern("/d/drive-%Y%m%d-%H%M%S%%.rec", t).unwrap(),
            "/d/drive-20261218-081507%.rec"
        );
        assert_eq!(expand_pattern("a-%Y", UNIX_EPOCH).unwrap(), "a-1970");
        assert!(expand_pattern("a%q", t).unwrap_err().contains("%q"));
        assert!(expand_pattern("a%", t).unwrap_err().contains("lone"));
    }

    #[test]
    fn bad_keys_are_errors_naming_the_key() {
        for (table, key) in [
            ("[record]\npath = \"\"", "record.path"),
            ("[record]\npath = \"x%j\"", "record.path"),
            ("[record]\npath = \"x\"\nmax_mb = 0", "record.max_mb"),
            (
                "[record]\npath = \"x\"\nmax_mb = 10\nkeep = 0",
                "record.keep",
            ),
            ("[record]\npath = \"x\"\nkeep = 3", "record.keep"),
            ("[record]\npath = \"x\"\nevery = 3", "every"),
            ("[control]\nsocket = \"\"", "control.socket"),
            ("[control]\nsocket_mode = 4096", "control.socket_mode"),
        ] {
            let e = Config::from_toml(table, "x.toml")
                .and_then(|c| c.validate())
                .unwrap_err();
            let e = crate::report::chain(&e);
            assert!(e.contains(key) && e.contains("x.toml"), "{table}: {e}");
        }
        let ok = Config::from_toml(
            "[record]\npath = \"/tmp/d-%H.rec\"\nmax_mb = 100\nkeep = 3\n[control]\nsocket = \"/tmp/c\"\nstate_file = \"/tmp/s.json\"\n",
            "x.toml",
        )
        .unwrap();
        ok.validate().unwrap();
        assert_eq!(ok.control.as_ref().unwrap().socket_mode, 0o660);
        // Neither table changes what the bus says, so neither changes the ConfigHash.
        assert_eq!(
            ok.hash32(),
            Config::from_toml("", "x.toml").unwrap().hash32()
        );
    }
}
