//! Named physical values of the gateway output, and their mapping onto the DBC messages.
//!
//! [`GatewaySignals`] is what the solver side hands over, in SI-ish units and independent of
//! bytes; `None` means "not available on the bus" (validity bit cleared or `NA` raw value).
//! Every bus signal is declared once, in the table [`SIGNALS`]: its message and page, its
//! name, the range and resolution the DBC must give it, its validity bit and how it is
//! filled from [`GatewaySignals`]. [`GatewayEncoder`] is built once from the loaded
//! [`Database`]: it checks the [`requirements`] derived from the table (refusing a DBC that
//! lacks a signal, range or resolution, naming message and signal), resolves every entry
//! to signal indices, checks each is on its page, and then encodes a [`MessageKind`] into a
//! [`FrameBuf`] with no allocation, running the E2E alive counters itself.
//!
//! Adding a signal to an existing message: one [`SIGNALS`] entry plus the field it carries
//! in [`GatewaySignals`] (and the signal in `dbc/tldv.dbc`), e.g.
//!
//! ```text
//! spec(Angles, None, "YawRate", (-180.0, 180.0), 0.01, Some("YawRateValid"),
//!      Fill::Opt(|s| s.angles.yaw_rate_dps)),
//! ```
//!
//! Adding a message: a [`MessageKind`] variant (with its name in `message_name` and in
//! `ALL`), its entries in [`SIGNALS`] (with `page: Some(k)` for a multiplexed message, one
//! frame per page in page order), and its struct in [`GatewaySignals`]. The send plan and
//! `tldv check` pick it up from the DBC's cycle time.
//!
//! Frames per kind: Velocity, Angles, Distance, VelocityRaw, YawRate one each; Quality five
//! (pages 0 SNR/age, 1 σ, 2 output counters, 3 input counters, 4 line widths); Doppler three
//! (one per beam); Info two (version, geometry); RefPoint one per reference point (the same
//! signals, its index in `RefPointIndex`: entries with a `…At` fill get the repetition number).
//!
//! [`HeadDopplerDecoder`] is the input side: `TLDV_HeadDoppler` frames from a laser head on
//! a sensor bus, e.g. beam 2 at +7.25 MHz, SNR 30 dB, valid, counter 5 (candump form):
//!
//! ```text
//! (1700000000.000100) can1 306#5150A06E00A00100
//! ```

use crate::codec::{
    e2e::AliveCounter, CanFrame, CodecError, Database, MessagePlan, MuxRole, SignalRequirement,
};
use embedded_can::{Frame, Id};

/// The DBC shipped with the gateway, embedded so the binary works from anywhere.
pub const DEFAULT_DBC: &str = include_str!("../dbc/tldv.dbc");

/// Gateway sensor state (`TLDV_Quality.State`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorState {
    /// Starting up, no solution yet.
    #[default]
    Init = 0,
    /// All beams valid.
    Ok = 1,
    /// Running on fewer beams or with assumptions (e.g. vz assumed 0).
    Degraded = 2,
    /// No usable Doppler signal.
    NoSignal = 3,
    /// Internal or input fault.
    Fault = 4,
}

/// `TLDV_Velocity`: body-frame velocity in m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocitySignals {
    /// Forward velocity.
    pub vx: Option<f64>,
    /// Lateral velocity.
    pub vy: Option<f64>,
    /// Vertical velocity (down positive).
    pub vz: Option<f64>,
    /// vz not measured and assumed 0 (degraded Janus pair).
    pub vz_assumed: bool,
}

/// `TLDV_Angles`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AngleSignals {
    /// Slip angle atan2(vy, vx) in degrees.
    pub slip_deg: Option<f64>,
    /// Bump (pitch) angle in degrees.
    pub pitch_deg: Option<f64>,
    /// Speed |v| in m/s.
    pub speed_mps: Option<f64>,
}

/// `TLDV_Quality`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct QualitySignals {
    /// Per-beam SNR in dB.
    pub beam_snr_db: [Option<f64>; 3],
    /// Per-beam validity.
    pub beam_valid: [bool; 3],
    /// Standard deviation of vx in m/s.
    pub sigma_vx: Option<f64>,
    /// Standard deviation of vy in m/s.
    pub sigma_vy: Option<f64>,
    /// Standard deviation of vz in m/s.
    pub sigma_vz: Option<f64>,
    /// Sensor state.
    pub state: SensorState,
    /// Age of the newest input at send time, ms.
    pub input_age_ms: f64,
    /// Frames the gateway could not send.
    pub frames_dropped: u32,
    /// Sequence gaps seen on the laser-head input.
    pub sequence_gaps: u32,
    /// Laser-head records or frames rejected as malformed.
    pub malformed_inputs: u32,
    /// Datagrams and connections rejected by sender control (not the head, not allowed).
    pub rejected_senders: u32,
    /// Doppler signs assumed from configuration rather than measured.
    pub sign_assumed: bool,
    /// Per-beam spectral line width (FWHM, Hz), smoothed; `None` when not measured (Doppler
    /// records).
    pub beam_line_width_hz: [Option<f64>; 3],
}

/// `TLDV_Doppler`, one beam.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DopplerSignal {
    /// Signed Doppler frequency in Hz (`None`: beam invalid).
    pub hz: Option<f64>,
    /// SNR in dB.
    pub snr_db: Option<f64>,
}

/// `TLDV_Info`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InfoSignals {
    /// Software version (major, minor, patch).
    pub sw_version: (u8, u8, u8),
    /// First 32 bits of the effective configuration's hash.
    pub config_hash: u32,
    /// Beam elevation α in degrees.
    pub alpha_deg: f64,
    /// Beam azimuth θ in degrees.
    pub theta_deg: f64,
    /// Laser wavelength in nm.
    pub wavelength_nm: f64,
}

/// `TLDV_RefPoint`: one frame per reference point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefPointSignals {
    /// Number of configured points (frames per cycle).
    pub count: usize,
    /// Per point, in config order.
    pub points: [crate::vehicle::PointOutput; crate::vehicle::MAX_REFERENCE_POINTS],
}

/// `TLDV_YawRate`: the yaw rate in use.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct YawRateSignals {
    /// Yaw rate in deg/s about +Z (positive turning right), `None` when not valid.
    pub dps: Option<f64>,
    /// State code (0 valid, see [`crate::vehicle::YawRateFault::code`]).
    pub state: u8,
    /// Age of the newest sample at send time, ms.
    pub age_ms: Option<f64>,
}

/// Everything the gateway puts on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GatewaySignals {
    /// Velocity (filtered, at the send instant).
    pub velocity: VelocitySignals,
    /// `TLDV_VelocityRaw`: the newest measurement's own velocity, unfiltered.
    pub velocity_raw: VelocitySignals,
    /// Angles and speed.
    pub angles: AngleSignals,
    /// Quality.
    pub quality: QualitySignals,
    /// Diagnostic Doppler frequencies, beams 1..3.
    pub doppler: [DopplerSignal; 3],
    /// Distance travelled in m.
    pub distance_m: f64,
    /// Static information.
    pub info: InfoSignals,
    /// Reference points (vehicle stage).
    pub ref_points: RefPointSignals,
    /// The yaw rate in use (vehicle stage).
    pub yaw_rate: YawRateSignals,
}

/// The gateway's output messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `TLDV_Velocity`.
    Velocity,
    /// `TLDV_Angles`.
    Angles,
    /// `TLDV_Quality`.
    Quality,
    /// `TLDV_Doppler`.
    Doppler,
    /// `TLDV_Distance`.
    Distance,
    /// `TLDV_Info`.
    Info,
    /// `TLDV_VelocityRaw`: unfiltered, on measurement, disabled unless configured.
    VelocityRaw,
    /// `TLDV_RefPoint` (one frame per reference point).
    RefPoint,
    /// `TLDV_YawRate`.
    YawRate,
}

impl MessageKind {
    /// All kinds, in ID order.
    pub const ALL: [MessageKind; 9] = [
        Self::Velocity,
        Self::Angles,
        Self::Quality,
        Self::Doppler,
        Self::Distance,
        Self::Info,
        Self::VelocityRaw,
        Self::RefPoint,
        Self::YawRate,
    ];

    /// DBC message name.
    pub fn message_name(self) -> &'static str {
        match self {
            Self::Velocity => "TLDV_Velocity",
            Self::Angles => "TLDV_Angles",
            Self::Quality => "TLDV_Quality",
            Self::Doppler => "TLDV_Doppler",
            Self::Distance => "TLDV_Distance",
            Self::Info => "TLDV_Info",
            Self::VelocityRaw => "TLDV_VelocityRaw",
            Self::RefPoint => "TLDV_RefPoint",
            Self::YawRate => "TLDV_YawRate",
        }
    }

    /// Whether the message is part of the vehicle-level output (sent only when the config
    /// has reference points).
    pub fn is_vehicle(self) -> bool {
        matches!(self, Self::RefPoint | Self::YawRate)
    }

    /// How many times its frames are sent per cycle: once per reference point for
    /// `TLDV_RefPoint` (the index is the fill's argument), once for the others.
    pub fn repeats(self, s: &GatewaySignals) -> usize {
        match self {
            Self::RefPoint => s.ref_points.count.min(crate::vehicle::MAX_REFERENCE_POINTS),
            _ => 1,
        }
    }

    /// Whether the message is sent when the config says nothing
    /// (`output.messages.NAME.enabled`): all but `TLDV_VelocityRaw`.
    pub fn default_enabled(self) -> bool {
        self != Self::VelocityRaw
    }

    /// Whether the message must carry E2E protection (counter and CRC) in the DBC.
    pub fn needs_e2e(self) -> bool {
        self != Self::Info
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Name of the laser-head input message.
pub const HEAD_DOPPLER: &str = "TLDV_HeadDoppler";

/// How one bus signal gets its value from [`GatewaySignals`].
#[derive(Debug, Clone, Copy)]
pub enum Fill {
    /// A value that may be unavailable (`None`, or NaN). With a validity bit the bit says
    /// whether it is there and the value is raw 0 when not; without one, the DBC's NA raw.
    Opt(fn(&GatewaySignals) -> Option<f64>),
    /// A value that is always there (NaN is an encoding error).
    Phys(fn(&GatewaySignals) -> f64),
    /// A raw integer (state codes, version numbers, hashes).
    Raw(fn(&GatewaySignals) -> u64),
    /// A one-bit flag.
    Flag(fn(&GatewaySignals) -> bool),
    /// [`Fill::Opt`] of repetition `i` (see [`MessageKind::repeats`]).
    OptAt(fn(&GatewaySignals, usize) -> Option<f64>),
    /// [`Fill::Raw`] of repetition `i`.
    RawAt(fn(&GatewaySignals, usize) -> u64),
}

/// One bus signal of the gateway's output, declared once in [`SIGNALS`].
#[derive(Debug, Clone, Copy)]
pub struct SignalSpec {
    /// The message it is sent in.
    pub message: MessageKind,
    /// Multiplexer page (0-based position among the message's pages, in send order), or
    /// `None` for a signal on every frame of the message (it must not be multiplexed). The
    /// switch value of a page is the DBC's `mN` of the page's first entry in the table.
    pub page: Option<u8>,
    /// DBC signal name.
    pub name: &'static str,
    /// Physical range `[min, max]` the DBC signal must cover.
    pub range: (f64, f64),
    /// Step the DBC signal must resolve (at most).
    pub resolution: f64,
    /// Name of the one-bit validity signal set alongside it, if any.
    pub valid: Option<&'static str>,
    /// How its value is filled.
    pub fill: Fill,
}

const FLAG: (f64, f64) = (0.0, 1.0);

const fn spec(
    message: MessageKind,
    page: Option<u8>,
    name: &'static str,
    range: (f64, f64),
    resolution: f64,
    valid: Option<&'static str>,
    fill: Fill,
) -> SignalSpec {
    SignalSpec {
        message,
        page,
        name,
        range,
        resolution,
        valid,
        fill,
    }
}

/// A flag on every frame of `message`.
const fn flag(
    message: MessageKind,
    name: &'static str,
    f: fn(&GatewaySignals) -> bool,
) -> SignalSpec {
    spec(message, None, name, FLAG, 1.0, None, Fill::Flag(f))
}

use MessageKind::{
    Angles, Distance, Doppler, Info, Quality, RefPoint, Velocity, VelocityRaw, YawRate,
};

/// Every signal the gateway sends: message, page, name, required range and resolution,
/// validity bit, and how it is filled. The DBC requirements ([`requirements`]), the
/// encoder's signal indices and its page checks are all derived from this table.
///
/// Adding a signal is one entry here plus the field it carries in [`GatewaySignals`];
/// adding a message is also one [`MessageKind`] variant (name, and whether it needs E2E).
/// Entries of a multiplexed message's pages are sent in page order, one frame per page.
#[rustfmt::skip]
pub const SIGNALS: &[SignalSpec] = &[
    spec(Velocity, None, "Vx", (-100.0, 100.0), 0.01, Some("VxValid"), Fill::Opt(|s| s.velocity.vx)),
    spec(Velocity, None, "Vy", (-50.0, 50.0), 0.01, Some("VyValid"), Fill::Opt(|s| s.velocity.vy)),
    spec(Velocity, None, "Vz", (-10.0, 10.0), 0.01, Some("VzValid"), Fill::Opt(|s| s.velocity.vz)),
    flag(Velocity, "VzAssumed", |s| s.velocity.vz_assumed),
    spec(Angles, None, "SlipAngle", (-180.0, 180.0), 0.01, Some("SlipValid"), Fill::Opt(|s| s.angles.slip_deg)),
    spec(Angles, None, "PitchAngle", (-45.0, 45.0), 0.01, Some("PitchValid"), Fill::Opt(|s| s.angles.pitch_deg)),
    spec(Angles, None, "Speed", (0.0, 100.0), 0.01, Some("SpeedValid"), Fill::Opt(|s| s.angles.speed_mps)),
    spec(Quality, None, "State", (0.0, 4.0), 1.0, None, Fill::Raw(|s| s.quality.state as u64)),
    flag(Quality, "SignAssumed", |s| s.quality.sign_assumed),
    flag(Quality, "Beam1Valid", |s| s.quality.beam_valid[0]),
    flag(Quality, "Beam2Valid", |s| s.quality.beam_valid[1]),
    flag(Quality, "Beam3Valid", |s| s.quality.beam_valid[2]),
    spec(Quality, Some(0), "Beam1Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.quality.beam_snr_db[0])),
    spec(Quality, Some(0), "Beam2Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.quality.beam_snr_db[1])),
    spec(Quality, Some(0), "Beam3Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.quality.beam_snr_db[2])),
    spec(Quality, Some(0), "InputAge", (0.0, 1000.0), 1.0, None, Fill::Phys(|s| s.quality.input_age_ms.max(0.0))),
    spec(Quality, Some(1), "SigmaVx", (0.0, 1.0), 0.001, None, Fill::Opt(|s| s.quality.sigma_vx)),
    spec(Quality, Some(1), "SigmaVy", (0.0, 1.0), 0.001, None, Fill::Opt(|s| s.quality.sigma_vy)),
    spec(Quality, Some(1), "SigmaVz", (0.0, 1.0), 0.001, None, Fill::Opt(|s| s.quality.sigma_vz)),
    spec(Quality, Some(2), "FramesDropped", (0.0, 65535.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.frames_dropped))),
    spec(Quality, Some(2), "SequenceGaps", (0.0, 65535.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.sequence_gaps))),
    spec(Quality, Some(3), "MalformedInputs", (0.0, 65535.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.malformed_inputs))),
    spec(Quality, Some(3), "RejectedSenders", (0.0, 65535.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.rejected_senders))),
    spec(Quality, Some(4), "Beam1LineWidth", (0.0, 500e3), 100.0, None, Fill::Opt(|s| s.quality.beam_line_width_hz[0])),
    spec(Quality, Some(4), "Beam2LineWidth", (0.0, 500e3), 100.0, None, Fill::Opt(|s| s.quality.beam_line_width_hz[1])),
    spec(Quality, Some(4), "Beam3LineWidth", (0.0, 500e3), 100.0, None, Fill::Opt(|s| s.quality.beam_line_width_hz[2])),
    spec(Doppler, Some(0), "Doppler1_Freq", (-50e6, 50e6), 1.0, Some("Doppler1_Valid"), Fill::Opt(|s| s.doppler[0].hz)),
    spec(Doppler, Some(0), "Doppler1_Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.doppler[0].snr_db)),
    spec(Doppler, Some(1), "Doppler2_Freq", (-50e6, 50e6), 1.0, Some("Doppler2_Valid"), Fill::Opt(|s| s.doppler[1].hz)),
    spec(Doppler, Some(1), "Doppler2_Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.doppler[1].snr_db)),
    spec(Doppler, Some(2), "Doppler3_Freq", (-50e6, 50e6), 1.0, Some("Doppler3_Valid"), Fill::Opt(|s| s.doppler[2].hz)),
    spec(Doppler, Some(2), "Doppler3_Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.doppler[2].snr_db)),
    spec(Distance, None, "Distance", (-1e7, 1e9), 0.001, None, Fill::Phys(|s| s.distance_m)),
    spec(Info, Some(0), "SwMajor", (0.0, 255.0), 1.0, None, Fill::Raw(|s| u64::from(s.info.sw_version.0))),
    spec(Info, Some(0), "SwMinor", (0.0, 255.0), 1.0, None, Fill::Raw(|s| u64::from(s.info.sw_version.1))),
    spec(Info, Some(0), "SwPatch", (0.0, 255.0), 1.0, None, Fill::Raw(|s| u64::from(s.info.sw_version.2))),
    spec(Info, Some(0), "ConfigHash", (0.0, 4294967295.0), 1.0, None, Fill::Raw(|s| u64::from(s.info.config_hash))),
    spec(Info, Some(1), "Alpha", (0.0, 90.0), 0.01, None, Fill::Phys(|s| s.info.alpha_deg)),
    spec(Info, Some(1), "Theta", (0.0, 180.0), 0.01, None, Fill::Phys(|s| s.info.theta_deg)),
    spec(Info, Some(1), "Wavelength", (200.0, 2000.0), 0.1, None, Fill::Phys(|s| s.info.wavelength_nm)),
    spec(VelocityRaw, None, "RawVx", (-100.0, 100.0), 0.01, Some("RawVxValid"), Fill::Opt(|s| s.velocity_raw.vx)),
    spec(VelocityRaw, None, "RawVy", (-50.0, 50.0), 0.01, Some("RawVyValid"), Fill::Opt(|s| s.velocity_raw.vy)),
    spec(VelocityRaw, None, "RawVz", (-10.0, 10.0), 0.01, Some("RawVzValid"), Fill::Opt(|s| s.velocity_raw.vz)),
    flag(VelocityRaw, "RawVzAssumed", |s| s.velocity_raw.vz_assumed),
    spec(RefPoint, None, "RefPointIndex", (0.0, 7.0), 1.0, None, Fill::RawAt(|_, i| i as u64)),
    // RefValid is written by both velocity slots with the same value: the point's validity.
    spec(RefPoint, None, "RefVx", (-100.0, 100.0), 0.01, Some("RefValid"), Fill::OptAt(|s, i| s.ref_points.points[i].vx.filter(|_| s.ref_points.points[i].valid()))),
    spec(RefPoint, None, "RefVy", (-50.0, 50.0), 0.01, Some("RefValid"), Fill::OptAt(|s, i| s.ref_points.points[i].vy.filter(|_| s.ref_points.points[i].valid()))),
    spec(RefPoint, None, "RefSlipAngle", (-180.0, 180.0), 0.01, None, Fill::OptAt(|s, i| s.ref_points.points[i].slip_deg)),
    spec(YawRate, None, "YawRate", (-300.0, 300.0), 0.01, Some("YawRateValid"), Fill::Opt(|s| s.yaw_rate.dps)),
    spec(YawRate, None, "YawRateState", (0.0, 5.0), 1.0, None, Fill::Raw(|s| u64::from(s.yaw_rate.state))),
    spec(YawRate, None, "YawRateAge", (0.0, 6000.0), 0.1, None, Fill::Opt(|s| s.yaw_rate.age_ms)),
];

/// What the gateway needs of the DBC, derived from [`SIGNALS`]: each signal's range and
/// resolution, and each validity bit as a flag. Counter and CRC fields are checked by the
/// E2E layout, mux switches by the page lookup.
pub fn requirements() -> Vec<SignalRequirement> {
    let mut out = Vec::with_capacity(SIGNALS.len() * 2);
    for s in SIGNALS {
        let message = s.message.message_name();
        out.push(SignalRequirement {
            message,
            signal: s.name,
            min: s.range.0,
            max: s.range.1,
            resolution: s.resolution,
        });
        if let Some(valid) = s.valid {
            out.push(SignalRequirement {
                message,
                signal: valid,
                min: FLAG.0,
                max: FLAG.1,
                resolution: 1.0,
            });
        }
    }
    out
}

/// The laser-head input signals per beam: (frequency, SNR, validity bit).
const HEAD_BEAMS: [(&str, &str, &str); 3] = [
    ("Head1_Freq", "Head1_Snr", "Head1_Valid"),
    ("Head2_Freq", "Head2_Snr", "Head2_Valid"),
    ("Head3_Freq", "Head3_Snr", "Head3_Valid"),
];

/// The laser-head input's per-beam counter.
const HEAD_COUNTER: &str = "HeadCounter";

/// Requirements of the laser-head input message (derived from its signal names).
pub fn head_requirements() -> Vec<SignalRequirement> {
    let req = |signal, (min, max), resolution| SignalRequirement {
        message: HEAD_DOPPLER,
        signal,
        min,
        max,
        resolution,
    };
    let mut out: Vec<_> = HEAD_BEAMS
        .iter()
        .flat_map(|&(freq, snr, valid)| {
            [
                req(freq, (-50e6, 50e6), 1.0),
                req(snr, (0.0, 50.0), 0.5),
                req(valid, FLAG, 1.0),
            ]
        })
        .collect();
    out.push(req(HEAD_COUNTER, (0.0, 15.0), 1.0));
    out
}

/// Check requirements, turning failures into one error that lists them all.
pub fn check_requirements(db: &Database, reqs: &[SignalRequirement]) -> Result<(), CodecError> {
    let failures = crate::codec::require::check(db, reqs);
    if failures.is_empty() {
        Ok(())
    } else {
        Err(CodecError::Requirements(failures))
    }
}

/// Most frames one [`MessageKind`] encodes to per cycle: the reference points (8) or the
/// Quality pages (5), whichever is more.
pub const MAX_FRAMES_PER_KIND: usize = if crate::vehicle::MAX_REFERENCE_POINTS > 5 {
    crate::vehicle::MAX_REFERENCE_POINTS
} else {
    5
};

/// Fixed-capacity output of one encode: no heap.
#[derive(Debug, Clone)]
pub struct FrameBuf {
    frames: [Option<CanFrame>; MAX_FRAMES_PER_KIND],
    len: usize,
}

impl Default for FrameBuf {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameBuf {
    /// An empty buffer.
    pub fn new() -> Self {
        Self {
            frames: [None; MAX_FRAMES_PER_KIND],
            len: 0,
        }
    }

    /// Frames of the last encode, in send order.
    pub fn frames(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames[..self.len].iter().flatten()
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn clear(&mut self) {
        self.len = 0;
    }

    fn push(&mut self, f: CanFrame) {
        if self.len < MAX_FRAMES_PER_KIND {
            self.frames[self.len] = Some(f);
            self.len += 1;
        }
    }
}

/// One table entry resolved to signal indices of its message.
#[derive(Debug, Clone, Copy)]
struct Slot {
    value: usize,
    valid: Option<usize>,
    fill: Fill,
}

/// One frame of a message: the multiplexer switch (signal index, value) if paged, and the
/// signals written on it.
#[derive(Debug, Clone)]
struct FramePlan {
    mux: Option<(usize, u64)>,
    slots: Vec<Slot>,
}

#[derive(Debug, Clone)]
struct KindPlan {
    msg: usize,
    counter: AliveCounter,
    frames: Vec<FramePlan>,
}

/// Encodes [`GatewaySignals`] into DBC frames; see the module docs.
#[derive(Debug, Clone)]
pub struct GatewayEncoder {
    db: Database,
    kinds: Vec<KindPlan>,
}

fn msg_index(db: &Database, name: &str) -> Result<usize, CodecError> {
    db.messages()
        .iter()
        .position(|m| m.name == name)
        .ok_or_else(|| {
            CodecError::Requirements(vec![crate::codec::RequirementFailure::MissingMessage {
                message: name.into(),
            }])
        })
}

fn sig(m: &MessagePlan, name: &str) -> Result<usize, CodecError> {
    m.signal_index(name).ok_or_else(|| {
        CodecError::Requirements(vec![crate::codec::RequirementFailure::MissingSignal {
            message: m.name.clone(),
            signal: name.into(),
        }])
    })
}

/// The multiplexer switch (signal index, value) of the page on which signal `name` lives.
fn page_of(m: &MessagePlan, name: &str) -> Result<(usize, u64), CodecError> {
    let s = &m.signals[sig(m, name)?];
    match (s.mux, m.multiplexor) {
        (MuxRole::Multiplexed(value), Some(mux_signal)) => Ok((mux_signal, value)),
        _ => Err(CodecError::Layout {
            message: m.name.clone(),
            signal: name.into(),
            reason: "must be a multiplexed signal (mN) of this message".into(),
        }),
    }
}

/// Signal `i` of `m` may be written on a frame with switch `mux`: a plain signal anywhere,
/// a multiplexed one only on its own page. The DBC could put, say, `Beam2Snr` on another
/// page than `Beam1Snr`; refuse that instead of sending it wrong.
fn check_page(m: &MessagePlan, i: usize, mux: Option<(usize, u64)>) -> Result<(), CodecError> {
    let s = &m.signals[i];
    let ok = match (s.mux, mux) {
        (MuxRole::Plain, _) => true,
        (MuxRole::Multiplexed(v), Some((_, p))) => v == p,
        _ => false,
    };
    if ok {
        return Ok(());
    }
    Err(CodecError::Layout {
        message: m.name.clone(),
        signal: s.name.clone(),
        reason: match mux {
            Some((_, p)) => format!("must be on multiplexer page {p} (or not multiplexed)"),
            None => "must not be multiplexed".into(),
        },
    })
}

/// The frames of `kind` in `m`, resolved from [`SIGNALS`].
fn plan_frames(kind: MessageKind, m: &MessagePlan) -> Result<Vec<FramePlan>, CodecError> {
    let entries = || SIGNALS.iter().filter(move |s| s.message == kind);
    let pages = entries().filter_map(|s| s.page).max().map_or(0, |p| p + 1);
    let resolve = |s: &SignalSpec| -> Result<Slot, CodecError> {
        Ok(Slot {
            value: sig(m, s.name)?,
            valid: s.valid.map(|v| sig(m, v)).transpose()?,
            fill: s.fill,
        })
    };
    let mut frames = Vec::new();
    for page in (0..pages.max(1)).map(|p| (pages > 0).then_some(p)) {
        let mux = match page {
            None => None,
            Some(p) => {
                let first = entries()
                    .find(|s| s.page == Some(p))
                    .ok_or(CodecError::Layout {
                        message: m.name.clone(),
                        signal: String::new(),
                        reason: format!("the signal table has no entry on page {p}"),
                    })?;
                Some(page_of(m, first.name)?)
            }
        };
        let mut slots = Vec::new();
        for s in entries().filter(|s| s.page.is_none() || s.page == page) {
            let slot = resolve(s)?;
            // Entries on every frame must not be multiplexed; paged ones on their page.
            let on = if s.page.is_none() { None } else { mux };
            check_page(m, slot.value, on)?;
            if let Some(v) = slot.valid {
                check_page(m, v, on)?;
            }
            slots.push(slot);
        }
        frames.push(FramePlan { mux, slots });
    }
    Ok(frames)
}

impl GatewayEncoder {
    /// Build from the embedded [`DEFAULT_DBC`].
    pub fn from_default_dbc() -> Result<Self, CodecError> {
        Self::new(Database::from_dbc_str(DEFAULT_DBC)?)
    }

    /// Check [`requirements`] against `db` and resolve every signal of [`SIGNALS`].
    pub fn new(db: Database) -> Result<Self, CodecError> {
        check_requirements(&db, &requirements())?;
        let mut kinds = Vec::with_capacity(MessageKind::ALL.len());
        for k in MessageKind::ALL {
            let msg = msg_index(&db, k.message_name())?;
            let m = &db.messages()[msg];
            if k.needs_e2e() && m.e2e.is_none() {
                return Err(CodecError::Layout {
                    message: m.name.clone(),
                    signal: String::new(),
                    reason: format!(
                        "needs E2E protection (attribute {})",
                        crate::codec::plan::E2E_ATTRIBUTE
                    ),
                });
            }
            kinds.push(KindPlan {
                msg,
                counter: AliveCounter::new(),
                frames: plan_frames(k, m)?,
            });
        }
        Ok(Self { db, kinds })
    }

    /// The compiled DBC.
    pub fn database(&self) -> &Database {
        &self.db
    }

    /// The message plan of a kind.
    pub fn message(&self, kind: MessageKind) -> &MessagePlan {
        &self.db.messages()[self.kinds[kind.index()].msg]
    }

    /// CAN identifier of a kind (from the DBC).
    pub fn id(&self, kind: MessageKind) -> Id {
        self.message(kind).id
    }

    /// `GenMsgCycleTime` of a kind in ms, if the DBC sets one.
    pub fn cycle_time_ms(&self, kind: MessageKind) -> Option<u32> {
        self.message(kind).cycle_time_ms
    }

    /// `GenMsgSendType` of a kind, if the DBC sets one.
    pub fn send_type(&self, kind: MessageKind) -> Option<&str> {
        self.message(kind).send_type.as_deref()
    }

    /// Encode one kind into `out` (cleared first), one frame per page. No allocation on
    /// success; fails only for a NaN in a value that is always there (distance, geometry)
    /// or a missing value with neither validity bit nor NA raw. `Some(NaN)` in an optional
    /// value is treated as `None`.
    pub fn encode(
        &mut self,
        kind: MessageKind,
        s: &GatewaySignals,
        out: &mut FrameBuf,
    ) -> Result<(), CodecError> {
        out.clear();
        let plan = &mut self.kinds[kind.index()];
        let m = &self.db.messages()[plan.msg];
        let sg = &m.signals;
        for (i, frame) in (0..kind.repeats(s)).flat_map(|i| plan.frames.iter().map(move |f| (i, f)))
        {
            let mut f = m.new_frame();
            let d = f.data_mut();
            if let Some((switch, value)) = frame.mux {
                sg[switch].encode_raw(d, value);
            }
            for slot in &frame.slots {
                let value = &sg[slot.value];
                let opt = match slot.fill {
                    Fill::Opt(get) => Some(get(s)),
                    Fill::OptAt(get) => Some(get(s, i)),
                    Fill::Phys(get) => {
                        value.encode(d, get(s))?;
                        None
                    }
                    Fill::Raw(get) => {
                        value.encode_raw(d, get(s));
                        None
                    }
                    Fill::RawAt(get) => {
                        value.encode_raw(d, get(s, i));
                        None
                    }
                    Fill::Flag(get) => {
                        value.encode_raw(d, u64::from(get(s)));
                        None
                    }
                };
                if let Some(v) = opt {
                    let v = v.filter(|x| !x.is_nan());
                    if let Some(valid) = slot.valid {
                        sg[valid].encode_raw(d, u64::from(v.is_some()));
                    }
                    match v {
                        Some(x) => value.encode(d, x)?,
                        None if slot.valid.is_some() => value.encode_raw(d, 0),
                        None => value.encode_na(d)?,
                    }
                }
            }
            if m.e2e.is_some() {
                m.protect(f.data_mut(), plan.counter.advance());
            }
            out.push(f);
        }
        Ok(())
    }
}

/// One decoded `TLDV_HeadDoppler` frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadDoppler {
    /// Beam index, 0-based (0..=2).
    pub beam: usize,
    /// Signed Doppler frequency, Hz.
    pub doppler_hz: f64,
    /// SNR in dB (`None`: NA raw).
    pub snr_db: Option<f64>,
    /// The head's validity bit.
    pub valid: bool,
    /// The head's per-beam counter.
    pub counter: u8,
    /// Frames of this beam lost since the previous one (0 on the first frame).
    pub missed: u8,
}

/// Decoder of `TLDV_HeadDoppler` frames for the service's CAN input.
#[derive(Debug, Clone)]
pub struct HeadDopplerDecoder {
    plan: MessagePlan,
    counter: usize,
    beams: [(u64, usize, usize, usize); 3],
    last: [Option<u8>; 3],
}

impl HeadDopplerDecoder {
    /// Resolve the message in `db`, checking [`head_requirements`].
    pub fn new(db: &Database) -> Result<Self, CodecError> {
        check_requirements(db, &head_requirements())?;
        let plan = db.messages()[msg_index(db, HEAD_DOPPLER)?].clone();
        let mut beams = [(0, 0, 0, 0); 3];
        for (slot, (freq, snr, valid)) in beams.iter_mut().zip(HEAD_BEAMS) {
            *slot = (
                page_of(&plan, freq)?.1,
                sig(&plan, freq)?,
                sig(&plan, snr)?,
                sig(&plan, valid)?,
            );
        }
        Ok(Self {
            counter: sig(&plan, HEAD_COUNTER)?,
            plan,
            beams,
            last: [None; 3],
        })
    }

    /// CAN identifier of the input message.
    pub fn id(&self) -> Id {
        self.plan.id
    }

    /// Decode one frame. Errors: another ID, a short frame, a multiplexer value naming no
    /// beam, or a counter equal to the previous one of the same beam (stale/duplicate).
    pub fn decode(&mut self, frame: &impl Frame) -> Result<HeadDoppler, CodecError> {
        if crate::codec::raw_id(frame.id()) != crate::codec::raw_id(self.plan.id) {
            return Err(CodecError::WrongId {
                message: self.plan.name.clone(),
                id: crate::codec::raw_id(frame.id()).0,
            });
        }
        let data = frame.data();
        let mux = self.plan.check_payload(data)?;
        let beam = self
            .beams
            .iter()
            .position(|b| Some(b.0) == mux)
            .ok_or_else(|| CodecError::UnknownMux {
                message: self.plan.name.clone(),
                value: mux.unwrap_or(0),
            })?;
        let (_, fi, si, vi) = self.beams[beam];
        let sg = &self.plan.signals;
        let cs = &sg[self.counter];
        let counter = cs.decode_raw(data) as u8;
        let modulo = 1u16 << cs.len.min(8);
        let missed = match self.last[beam] {
            None => 0,
            Some(prev) => {
                let delta = (u16::from(counter) + modulo - u16::from(prev)) % modulo;
                if delta == 0 {
                    return Err(CodecError::RepeatedCounter {
                        message: self.plan.name.clone(),
                        beam,
                        counter,
                    });
                }
                (delta - 1) as u8
            }
        };
        self.last[beam] = Some(counter);
        Ok(HeadDoppler {
            beam,
            doppler_hz: sg[fi].phys_from_raw(sg[fi].decode_raw(data)),
            snr_db: sg[si].decode(data),
            valid: sg[vi].decode_raw(data) != 0,
            counter,
            missed,
        })
    }
}

#[cfg(test)]
#[allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::field_reassign_with_default
)]
mod tests {
    use super::*;
    use crate::codec::make_id;

    fn encoder() -> GatewayEncoder {
        GatewayEncoder::from_default_dbc().unwrap()
    }

    fn decode(enc: &GatewayEncoder, f: &CanFrame, name: &str) -> Option<f64> {
        let m = enc.database().message(f.id()).unwrap();
        let mux = m.check_payload(f.data()).unwrap();
        let s = m.active_signals(mux).find(|s| s.name == name)?;
        s.decode(f.data())
    }

    fn hex(f: &CanFrame) -> String {
        f.data().iter().map(|b| format!("{b:02X}")).collect()
    }

    #[test]
    fn velocity_roundtrip_validity_and_saturation() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let mut s = GatewaySignals::default();
        s.velocity = VelocitySignals {
            vx: Some(12.34),
            vy: Some(-400.0),
            vz: None,
            vz_assumed: true,
        };
        enc.encode(MessageKind::Velocity, &s, &mut out).unwrap();
        assert_eq!(out.len(), 1);
        let f = out.frames().next().unwrap();
        // Tolerance: half a resolution step (0.01 m/s) of the DBC scale.
        assert!((decode(&enc, f, "Vx").unwrap() - 12.34).abs() <= 0.005);
        // Saturates at the DBC minimum instead of wrapping.
        assert_eq!(decode(&enc, f, "Vy"), Some(-327.68));
        assert_eq!(decode(&enc, f, "VzValid"), Some(0.0));
        assert_eq!(decode(&enc, f, "VxValid"), Some(1.0));
        assert_eq!(decode(&enc, f, "VzAssumed"), Some(1.0));
        let m = enc.message(MessageKind::Velocity).clone();
        assert_eq!(m.crc_ok(f.data()), Some(true));
        assert_eq!(m.counter(f.data()), Some(0));
        enc.encode(MessageKind::Velocity, &s, &mut out).unwrap();
        assert_eq!(m.counter(out.frames().next().unwrap().data()), Some(1));
    }

    #[test]
    fn module_doc_sample_frame() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let mut s = GatewaySignals::default();
        s.velocity.vx = Some(12.34);
        enc.encode(MessageKind::Velocity, &s, &mut out).unwrap();
        let f = out.frames().next().unwrap();
        assert_eq!(f.raw_id(), (0x300, false));
        // As printed in the codec module docs (CRC 0x85 cross-checked with a bitwise CRC).
        assert_eq!(hex(f), "8510D20400000000");
    }

    #[test]
    fn multiplexed_kinds_yield_pages_with_one_counter_sequence() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let mut s = GatewaySignals::default();
        s.doppler[1] = DopplerSignal {
            hz: Some(7.25e6),
            snr_db: None,
        };
        s.quality.sigma_vx = Some(0.012);
        s.quality.beam_line_width_hz[1] = Some(71_930.0);
        s.quality.malformed_inputs = 2_000_000; // beyond the 20-bit field: saturates
        enc.encode(MessageKind::Doppler, &s, &mut out).unwrap();
        let fs: Vec<CanFrame> = out.frames().copied().collect();
        assert_eq!(fs.len(), 3);
        let m = enc.message(MessageKind::Doppler).clone();
        let counters: Vec<u8> = fs.iter().map(|f| m.counter(f.data()).unwrap()).collect();
        assert_eq!(counters, [0, 1, 2]);
        assert_eq!(decode(&enc, &fs[1], "Doppler2_Freq"), Some(7.25e6));
        assert_eq!(decode(&enc, &fs[1], "Doppler2_Snr"), None);
        assert_eq!(decode(&enc, &fs[0], "Doppler1_Valid"), Some(0.0));
        enc.encode(MessageKind::Quality, &s, &mut out).unwrap();
        let q: Vec<CanFrame> = out.frames().copied().collect();
        assert_eq!(q.len(), 5);
        // Line width step 100 Hz: exact to half a step; a beam without one reads NA.
        assert!((decode(&enc, &q[4], "Beam2LineWidth").unwrap() - 71_930.0).abs() <= 50.0);
        assert_eq!(decode(&enc, &q[4], "Beam1LineWidth"), None);
        // σ step 0.001 m/s: exact to half a step.
        assert!((decode(&enc, &q[1], "SigmaVx").unwrap() - 0.012).abs() <= 0.0005);
        assert_eq!(decode(&enc, &q[1], "SigmaVy"), None);
        // Counters are integers: exact, saturating at the field's 2^20 − 1.
        assert_eq!(decode(&enc, &q[3], "MalformedInputs"), Some(1_048_575.0));
        enc.encode(MessageKind::Info, &s, &mut out).unwrap();
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn nan_distance_is_an_error_not_a_number() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let s = GatewaySignals {
            distance_m: f64::NAN,
            ..Default::default()
        };
        let e = enc.encode(MessageKind::Distance, &s, &mut out).unwrap_err();
        assert!(e.to_string().contains("Distance"), "{e}");
    }

    #[test]
    fn accessors_come_from_the_dbc() {
        let enc = encoder();
        assert_eq!(enc.cycle_time_ms(MessageKind::Velocity), Some(10));
        assert_eq!(enc.cycle_time_ms(MessageKind::Quality), Some(100));
        assert_eq!(enc.cycle_time_ms(MessageKind::Info), Some(1000));
        assert_eq!(enc.send_type(MessageKind::Angles), Some("Cyclic"));
        assert_eq!(enc.id(MessageKind::Info), make_id(0x305, false).unwrap());
    }

    #[test]
    fn head_doppler_decoder() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut dec = HeadDopplerDecoder::new(&db).unwrap();
        let m = db.message_by_name(HEAD_DOPPLER).unwrap();
        let mk = |beam: u64, counter: u64, hz: f64| {
            let mut f = m.new_frame();
            let sg = &m.signals;
            let n = beam + 1;
            let d = f.data_mut();
            sg[m.signal_index("HeadBeam").unwrap()].encode_raw(d, beam);
            sg[m.signal_index("HeadCounter").unwrap()].encode_raw(d, counter);
            sg[m.signal_index(&format!("Head{n}_Freq")).unwrap()]
                .encode(d, hz)
                .unwrap();
            sg[m.signal_index(&format!("Head{n}_Snr")).unwrap()]
                .encode(d, 30.0)
                .unwrap();
            sg[m.signal_index(&format!("Head{n}_Valid")).unwrap()].encode_raw(d, 1);
            f
        };
        let f = mk(1, 5, 7.25e6);
        // The frame shown in the module docs.
        assert_eq!(hex(&f), "5150A06E00A00100");
        let h = dec.decode(&f).unwrap();
        assert_eq!(
            (h.beam, h.doppler_hz, h.snr_db, h.valid, h.counter, h.missed),
            (1, 7.25e6, Some(30.0), true, 5, 0)
        );
        assert!(matches!(
            dec.decode(&f),
            Err(CodecError::RepeatedCounter {
                beam: 1,
                counter: 5,
                ..
            })
        ));
        assert_eq!(dec.decode(&mk(1, 8, -1.0)).unwrap().missed, 2);
        assert_eq!(dec.decode(&mk(1, 0, -1.0)).unwrap().missed, 7);
        let short = CanFrame::new_data(m.id, &[0x01, 0, 0]).unwrap();
        assert!(matches!(
            dec.decode(&short),
            Err(CodecError::ShortFrame {
                len: 3,
                need: 8,
                ..
            })
        ));
        let bad = CanFrame::new_data(m.id, &[0x07, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(matches!(
            dec.decode(&bad),
            Err(CodecError::UnknownMux { value: 7, .. })
        ));
        let other = CanFrame::new_data(make_id(0x300, false).unwrap(), &[0; 8]).unwrap();
        assert!(matches!(
            dec.decode(&other),
            Err(CodecError::WrongId { id: 0x300, .. })
        ));
    }
}
