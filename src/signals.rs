//! Named physical values of the gateway output, and their mapping onto the DBC messages.
//!
//! [`GatewaySignals`] is what the solver side hands over, in SI-ish units and independent of
//! bytes; `None` means "not available on the bus" (validity bit cleared or `NA` raw value).
//! [`GatewayEncoder`] is built once from the loaded [`Database`]: it checks
//! [`REQUIREMENTS`] (refusing a DBC that lacks a signal, range or resolution, naming message
//! and signal), resolves every signal index, and then encodes a [`MessageKind`] into a
//! [`FrameBuf`] with no allocation, running the E2E alive counters itself.
//!
//! Frames per kind: Velocity, Angles, Distance one each; Quality four (pages 0 SNR/age,
//! 1 σ, 2 output counters, 3 input counters); Doppler three (one per beam); Info two
//! (version, geometry).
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
    /// Doppler signs assumed from configuration rather than measured.
    pub sign_assumed: bool,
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

/// Everything the gateway puts on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GatewaySignals {
    /// Velocity.
    pub velocity: VelocitySignals,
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
}

impl MessageKind {
    /// All kinds, in ID order.
    pub const ALL: [MessageKind; 6] = [
        Self::Velocity,
        Self::Angles,
        Self::Quality,
        Self::Doppler,
        Self::Distance,
        Self::Info,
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
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Name of the laser-head input message.
pub const HEAD_DOPPLER: &str = "TLDV_HeadDoppler";

const fn req(
    message: &'static str,
    signal: &'static str,
    min: f64,
    max: f64,
    resolution: f64,
) -> SignalRequirement {
    SignalRequirement {
        message,
        signal,
        min,
        max,
        resolution,
    }
}

const FLAG: (f64, f64, f64) = (0.0, 1.0, 1.0);
macro_rules! flag {
    ($m:expr, $s:expr) => {
        req($m, $s, FLAG.0, FLAG.1, FLAG.2)
    };
}

/// What the gateway needs of the DBC (message, signal, range, resolution). Counter and CRC
/// fields are checked by the E2E layout, mux switches by the page lookup.
pub const REQUIREMENTS: &[SignalRequirement] = &[
    req("TLDV_Velocity", "Vx", -100.0, 100.0, 0.01),
    req("TLDV_Velocity", "Vy", -50.0, 50.0, 0.01),
    req("TLDV_Velocity", "Vz", -10.0, 10.0, 0.01),
    flag!("TLDV_Velocity", "VxValid"),
    flag!("TLDV_Velocity", "VyValid"),
    flag!("TLDV_Velocity", "VzValid"),
    flag!("TLDV_Velocity", "VzAssumed"),
    req("TLDV_Angles", "SlipAngle", -180.0, 180.0, 0.01),
    req("TLDV_Angles", "PitchAngle", -45.0, 45.0, 0.01),
    req("TLDV_Angles", "Speed", 0.0, 100.0, 0.01),
    flag!("TLDV_Angles", "SlipValid"),
    flag!("TLDV_Angles", "PitchValid"),
    flag!("TLDV_Angles", "SpeedValid"),
    req("TLDV_Quality", "State", 0.0, 4.0, 1.0),
    flag!("TLDV_Quality", "SignAssumed"),
    flag!("TLDV_Quality", "Beam1Valid"),
    flag!("TLDV_Quality", "Beam2Valid"),
    flag!("TLDV_Quality", "Beam3Valid"),
    req("TLDV_Quality", "Beam1Snr", 0.0, 50.0, 0.5),
    req("TLDV_Quality", "Beam2Snr", 0.0, 50.0, 0.5),
    req("TLDV_Quality", "Beam3Snr", 0.0, 50.0, 0.5),
    req("TLDV_Quality", "InputAge", 0.0, 1000.0, 1.0),
    req("TLDV_Quality", "SigmaVx", 0.0, 1.0, 0.001),
    req("TLDV_Quality", "SigmaVy", 0.0, 1.0, 0.001),
    req("TLDV_Quality", "SigmaVz", 0.0, 1.0, 0.001),
    req("TLDV_Quality", "FramesDropped", 0.0, 65535.0, 1.0),
    req("TLDV_Quality", "SequenceGaps", 0.0, 65535.0, 1.0),
    req("TLDV_Quality", "MalformedInputs", 0.0, 65535.0, 1.0),
    req("TLDV_Doppler", "Doppler1_Freq", -50e6, 50e6, 1.0),
    req("TLDV_Doppler", "Doppler2_Freq", -50e6, 50e6, 1.0),
    req("TLDV_Doppler", "Doppler3_Freq", -50e6, 50e6, 1.0),
    req("TLDV_Doppler", "Doppler1_Snr", 0.0, 50.0, 0.5),
    req("TLDV_Doppler", "Doppler2_Snr", 0.0, 50.0, 0.5),
    req("TLDV_Doppler", "Doppler3_Snr", 0.0, 50.0, 0.5),
    flag!("TLDV_Doppler", "Doppler1_Valid"),
    flag!("TLDV_Doppler", "Doppler2_Valid"),
    flag!("TLDV_Doppler", "Doppler3_Valid"),
    req("TLDV_Distance", "Distance", -1e7, 1e9, 0.001),
    req("TLDV_Info", "SwMajor", 0.0, 255.0, 1.0),
    req("TLDV_Info", "SwMinor", 0.0, 255.0, 1.0),
    req("TLDV_Info", "SwPatch", 0.0, 255.0, 1.0),
    req("TLDV_Info", "ConfigHash", 0.0, 4294967295.0, 1.0),
    req("TLDV_Info", "Alpha", 0.0, 90.0, 0.01),
    req("TLDV_Info", "Theta", 0.0, 180.0, 0.01),
    req("TLDV_Info", "Wavelength", 200.0, 2000.0, 0.1),
];

/// Requirements of the laser-head input message.
pub const HEAD_REQUIREMENTS: &[SignalRequirement] = &[
    req(HEAD_DOPPLER, "Head1_Freq", -50e6, 50e6, 1.0),
    req(HEAD_DOPPLER, "Head2_Freq", -50e6, 50e6, 1.0),
    req(HEAD_DOPPLER, "Head3_Freq", -50e6, 50e6, 1.0),
    req(HEAD_DOPPLER, "Head1_Snr", 0.0, 50.0, 0.5),
    req(HEAD_DOPPLER, "Head2_Snr", 0.0, 50.0, 0.5),
    req(HEAD_DOPPLER, "Head3_Snr", 0.0, 50.0, 0.5),
    flag!(HEAD_DOPPLER, "Head1_Valid"),
    flag!(HEAD_DOPPLER, "Head2_Valid"),
    flag!(HEAD_DOPPLER, "Head3_Valid"),
    req(HEAD_DOPPLER, "HeadCounter", 0.0, 15.0, 1.0),
];

/// Check requirements, turning failures into one error that lists them all.
pub fn check_requirements(db: &Database, reqs: &[SignalRequirement]) -> Result<(), CodecError> {
    let failures = crate::codec::require::check(db, reqs);
    if failures.is_empty() {
        Ok(())
    } else {
        Err(CodecError::Requirements(failures))
    }
}

/// Most frames one [`MessageKind`] encodes to.
pub const MAX_FRAMES_PER_KIND: usize = 4;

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

/// A value with an optional validity bit, resolved to signal indices.
#[derive(Debug, Clone, Copy)]
struct Slot {
    value: usize,
    valid: Option<usize>,
}

/// A multiplexed page: switch value and the frame's message.
#[derive(Debug, Clone, Copy)]
struct Page {
    mux_signal: usize,
    value: u64,
}

#[derive(Debug, Clone)]
struct KindPlan {
    msg: usize,
    counter: AliveCounter,
}

/// Encodes [`GatewaySignals`] into DBC frames; see the module docs.
#[derive(Debug, Clone)]
pub struct GatewayEncoder {
    db: Database,
    kinds: Vec<KindPlan>,
    velocity: [Slot; 3],
    vz_assumed: usize,
    angles: [Slot; 3],
    q_pages: [Page; 4],
    q_state: usize,
    q_sign: usize,
    q_valid: [usize; 3],
    q_snr: [usize; 3],
    q_age: usize,
    q_sigma: [usize; 3],
    q_dropped: usize,
    q_gaps: usize,
    q_malformed: usize,
    d_pages: [Page; 3],
    d_freq: [Slot; 3],
    d_snr: [usize; 3],
    distance: usize,
    i_pages: [Page; 2],
    i_version: [usize; 3],
    i_hash: usize,
    i_geometry: [usize; 3],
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

/// The page (switch index, switch value) on which signal `name` lives.
fn page_of(m: &MessagePlan, name: &str) -> Result<Page, CodecError> {
    let s = &m.signals[sig(m, name)?];
    match (s.mux, m.multiplexor) {
        (MuxRole::Multiplexed(value), Some(mux_signal)) => Ok(Page { mux_signal, value }),
        _ => Err(CodecError::Layout {
            message: m.name.clone(),
            signal: name.into(),
            reason: "must be a multiplexed signal (mN) of this message".into(),
        }),
    }
}

impl GatewayEncoder {
    /// Build from the embedded [`DEFAULT_DBC`].
    pub fn from_default_dbc() -> Result<Self, CodecError> {
        Self::new(Database::from_dbc_str(DEFAULT_DBC)?)
    }

    /// Check [`REQUIREMENTS`] against `db` and resolve every signal.
    pub fn new(db: Database) -> Result<Self, CodecError> {
        check_requirements(&db, REQUIREMENTS)?;
        let mut kinds = Vec::with_capacity(MessageKind::ALL.len());
        for k in MessageKind::ALL {
            let msg = msg_index(&db, k.message_name())?;
            let m = &db.messages()[msg];
            if k != MessageKind::Info && m.e2e.is_none() {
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
            });
        }
        let m = |k: MessageKind| &db.messages()[kinds[k.index()].msg];
        let slot = |mp: &MessagePlan, v: &str, valid: &str| -> Result<Slot, CodecError> {
            Ok(Slot {
                value: sig(mp, v)?,
                valid: Some(sig(mp, valid)?),
            })
        };
        let vel = m(MessageKind::Velocity);
        let ang = m(MessageKind::Angles);
        let q = m(MessageKind::Quality);
        let d = m(MessageKind::Doppler);
        let i = m(MessageKind::Info);
        let enc = Self {
            velocity: [
                slot(vel, "Vx", "VxValid")?,
                slot(vel, "Vy", "VyValid")?,
                slot(vel, "Vz", "VzValid")?,
            ],
            vz_assumed: sig(vel, "VzAssumed")?,
            angles: [
                slot(ang, "SlipAngle", "SlipValid")?,
                slot(ang, "PitchAngle", "PitchValid")?,
                slot(ang, "Speed", "SpeedValid")?,
            ],
            q_pages: [
                page_of(q, "Beam1Snr")?,
                page_of(q, "SigmaVx")?,
                page_of(q, "FramesDropped")?,
                page_of(q, "MalformedInputs")?,
            ],
            q_state: sig(q, "State")?,
            q_sign: sig(q, "SignAssumed")?,
            q_valid: [
                sig(q, "Beam1Valid")?,
                sig(q, "Beam2Valid")?,
                sig(q, "Beam3Valid")?,
            ],
            q_snr: [
                sig(q, "Beam1Snr")?,
                sig(q, "Beam2Snr")?,
                sig(q, "Beam3Snr")?,
            ],
            q_age: sig(q, "InputAge")?,
            q_sigma: [sig(q, "SigmaVx")?, sig(q, "SigmaVy")?, sig(q, "SigmaVz")?],
            q_dropped: sig(q, "FramesDropped")?,
            q_gaps: sig(q, "SequenceGaps")?,
            q_malformed: sig(q, "MalformedInputs")?,
            d_pages: [
                page_of(d, "Doppler1_Freq")?,
                page_of(d, "Doppler2_Freq")?,
                page_of(d, "Doppler3_Freq")?,
            ],
            d_freq: [
                slot(d, "Doppler1_Freq", "Doppler1_Valid")?,
                slot(d, "Doppler2_Freq", "Doppler2_Valid")?,
                slot(d, "Doppler3_Freq", "Doppler3_Valid")?,
            ],
            d_snr: [
                sig(d, "Doppler1_Snr")?,
                sig(d, "Doppler2_Snr")?,
                sig(d, "Doppler3_Snr")?,
            ],
            distance: sig(m(MessageKind::Distance), "Distance")?,
            i_pages: [page_of(i, "SwMajor")?, page_of(i, "Alpha")?],
            i_version: [sig(i, "SwMajor")?, sig(i, "SwMinor")?, sig(i, "SwPatch")?],
            i_hash: sig(i, "ConfigHash")?,
            i_geometry: [sig(i, "Alpha")?, sig(i, "Theta")?, sig(i, "Wavelength")?],
            kinds,
            db,
        };
        enc.check_pages()?;
        Ok(enc)
    }

    /// Every signal is written on the frame (page) it belongs to: the DBC could put, say,
    /// `Beam2Snr` on another page than `Beam1Snr`; refuse that instead of sending it wrong.
    fn check_pages(&self) -> Result<(), CodecError> {
        let check = |kind: MessageKind, page: Option<Page>, sigs: &[usize]| {
            let m = self.message(kind);
            for &i in sigs {
                let s = &m.signals[i];
                let ok = match (s.mux, page) {
                    (MuxRole::Plain, _) => true,
                    (MuxRole::Multiplexed(v), Some(p)) => v == p.value,
                    _ => false,
                };
                if !ok {
                    return Err(CodecError::Layout {
                        message: m.name.clone(),
                        signal: s.name.clone(),
                        reason: match page {
                            Some(p) => format!(
                                "must be on multiplexer page {} (or not multiplexed)",
                                p.value
                            ),
                            None => "must not be multiplexed".into(),
                        },
                    });
                }
            }
            Ok(())
        };
        let slots = |v: &[Slot]| -> Vec<usize> {
            v.iter()
                .flat_map(|s| [Some(s.value), s.valid])
                .flatten()
                .collect()
        };
        check(
            MessageKind::Velocity,
            None,
            &[slots(&self.velocity), vec![self.vz_assumed]].concat(),
        )?;
        check(MessageKind::Angles, None, &slots(&self.angles))?;
        check(MessageKind::Distance, None, &[self.distance])?;
        let q = MessageKind::Quality;
        check(
            q,
            None,
            &[&[self.q_state, self.q_sign][..], &self.q_valid].concat(),
        )?;
        check(
            q,
            Some(self.q_pages[0]),
            &[&self.q_snr[..], &[self.q_age]].concat(),
        )?;
        check(q, Some(self.q_pages[1]), &self.q_sigma)?;
        check(q, Some(self.q_pages[2]), &[self.q_dropped, self.q_gaps])?;
        check(q, Some(self.q_pages[3]), &[self.q_malformed])?;
        for b in 0..3 {
            let sigs = [slots(&self.d_freq[b..=b]), vec![self.d_snr[b]]].concat();
            check(MessageKind::Doppler, Some(self.d_pages[b]), &sigs)?;
        }
        check(
            MessageKind::Info,
            Some(self.i_pages[0]),
            &[&self.i_version[..], &[self.i_hash]].concat(),
        )?;
        check(MessageKind::Info, Some(self.i_pages[1]), &self.i_geometry)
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

    /// Encode one kind into `out` (cleared first). No allocation on success; fails only for a
    /// NaN distance (the one value with neither validity bit nor NA raw). `Some(NaN)` in an
    /// optional value is treated as `None`.
    pub fn encode(
        &mut self,
        kind: MessageKind,
        s: &GatewaySignals,
        out: &mut FrameBuf,
    ) -> Result<(), CodecError> {
        out.clear();
        let msg = self.kinds[kind.index()].msg;
        let m = &self.db.messages()[msg];
        let counter = &mut self.kinds[kind.index()].counter;
        let mut emit =
            |fill: &mut dyn FnMut(&mut [u8]) -> Result<(), CodecError>| -> Result<(), CodecError> {
                let mut f = m.new_frame();
                fill(f.data_mut())?;
                if m.e2e.is_some() {
                    m.protect(f.data_mut(), counter.advance());
                }
                out.push(f);
                Ok(())
            };
        let sg = &m.signals;
        let opt = |d: &mut [u8], slot: Slot, v: Option<f64>| -> Result<(), CodecError> {
            let v = v.filter(|x| !x.is_nan());
            if let Some(valid) = slot.valid {
                sg[valid].encode_raw(d, u64::from(v.is_some()));
            }
            match v {
                Some(x) => sg[slot.value].encode(d, x),
                None if slot.valid.is_some() => {
                    sg[slot.value].encode_raw(d, 0);
                    Ok(())
                }
                None => sg[slot.value].encode_na(d),
            }
        };
        let na = |i: usize| Slot {
            value: i,
            valid: None,
        };
        let flag = |d: &mut [u8], i: usize, b: bool| sg[i].encode_raw(d, u64::from(b));
        let page = |d: &mut [u8], p: Page| sg[p.mux_signal].encode_raw(d, p.value);
        match kind {
            MessageKind::Velocity => emit(&mut |d| {
                let v = &s.velocity;
                opt(d, self.velocity[0], v.vx)?;
                opt(d, self.velocity[1], v.vy)?;
                opt(d, self.velocity[2], v.vz)?;
                flag(d, self.vz_assumed, v.vz_assumed);
                Ok(())
            }),
            MessageKind::Angles => emit(&mut |d| {
                let a = &s.angles;
                opt(d, self.angles[0], a.slip_deg)?;
                opt(d, self.angles[1], a.pitch_deg)?;
                opt(d, self.angles[2], a.speed_mps)
            }),
            MessageKind::Quality => {
                let q = &s.quality;
                for (p, pg) in self.q_pages.iter().enumerate() {
                    emit(&mut |d| {
                        page(d, *pg);
                        sg[self.q_state].encode_raw(d, q.state as u64);
                        flag(d, self.q_sign, q.sign_assumed);
                        for b in 0..3 {
                            flag(d, self.q_valid[b], q.beam_valid[b]);
                        }
                        match p {
                            0 => {
                                for b in 0..3 {
                                    opt(d, na(self.q_snr[b]), q.beam_snr_db[b])?;
                                }
                                sg[self.q_age].encode(d, q.input_age_ms.max(0.0))
                            }
                            1 => {
                                opt(d, na(self.q_sigma[0]), q.sigma_vx)?;
                                opt(d, na(self.q_sigma[1]), q.sigma_vy)?;
                                opt(d, na(self.q_sigma[2]), q.sigma_vz)
                            }
                            2 => {
                                sg[self.q_dropped].encode(d, f64::from(q.frames_dropped))?;
                                sg[self.q_gaps].encode(d, f64::from(q.sequence_gaps))
                            }
                            _ => sg[self.q_malformed].encode(d, f64::from(q.malformed_inputs)),
                        }
                    })?;
                }
                Ok(())
            }
            MessageKind::Doppler => {
                for b in 0..3 {
                    emit(&mut |d| {
                        page(d, self.d_pages[b]);
                        opt(d, self.d_freq[b], s.doppler[b].hz)?;
                        opt(d, na(self.d_snr[b]), s.doppler[b].snr_db)
                    })?;
                }
                Ok(())
            }
            MessageKind::Distance => emit(&mut |d| sg[self.distance].encode(d, s.distance_m)),
            MessageKind::Info => {
                let i = &s.info;
                emit(&mut |d| {
                    page(d, self.i_pages[0]);
                    let (a, b, c) = i.sw_version;
                    for (k, v) in [a, b, c].into_iter().enumerate() {
                        sg[self.i_version[k]].encode_raw(d, u64::from(v));
                    }
                    sg[self.i_hash].encode_raw(d, u64::from(i.config_hash));
                    Ok(())
                })?;
                emit(&mut |d| {
                    page(d, self.i_pages[1]);
                    for (k, v) in [i.alpha_deg, i.theta_deg, i.wavelength_nm]
                        .into_iter()
                        .enumerate()
                    {
                        sg[self.i_geometry[k]].encode(d, v)?;
                    }
                    Ok(())
                })
            }
        }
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
    /// Resolve the message in `db`, checking [`HEAD_REQUIREMENTS`].
    pub fn new(db: &Database) -> Result<Self, CodecError> {
        check_requirements(db, HEAD_REQUIREMENTS)?;
        let plan = db.messages()[msg_index(db, HEAD_DOPPLER)?].clone();
        let mut beams = [(0, 0, 0, 0); 3];
        for (b, slot) in beams.iter_mut().enumerate() {
            let n = b + 1;
            let freq = format!("Head{n}_Freq");
            *slot = (
                page_of(&plan, &freq)?.value,
                sig(&plan, &freq)?,
                sig(&plan, &format!("Head{n}_Snr"))?,
                sig(&plan, &format!("Head{n}_Valid"))?,
            );
        }
        Ok(Self {
            counter: sig(&plan, "HeadCounter")?,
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
        assert_eq!(q.len(), 4);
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
