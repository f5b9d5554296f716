//! The signal table: every bus signal declared once ([`SIGNALS`]), and the DBC
//! requirements derived from it.

use super::values::{GatewaySignals, MessageKind};
use crate::codec::{Database, DbcError, SignalRequirement};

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

pub(super) const FLAG: (f64, f64) = (0.0, 1.0);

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
    Angles, CommandAck, Distance, Doppler, HeadVelocity, Info, Path, Quality, RefPoint, Time,
    Velocity, VelocityRaw, YawRate,
};

/// Names of the signals other modules read back by name (the drive plot's panels, the σ
/// resolution of the velocities); the table's entries use the same constants.
pub(crate) mod names {
    /// `Vx`.
    pub(crate) const VX: &str = "Vx";
    /// `Vy`.
    pub(crate) const VY: &str = "Vy";
    /// `Vz`.
    pub(crate) const VZ: &str = "Vz";
    /// `SlipAngle`.
    pub(crate) const SLIP_ANGLE: &str = "SlipAngle";
    /// `PitchAngle`.
    pub(crate) const PITCH_ANGLE: &str = "PitchAngle";
    /// `Speed`.
    pub(crate) const SPEED: &str = "Speed";
    /// `State`.
    pub(crate) const STATE: &str = "State";
    /// `Distance`.
    pub(crate) const DISTANCE: &str = "Distance";
    /// `RefSlipAngle`.
    pub(crate) const REF_SLIP_ANGLE: &str = "RefSlipAngle";
}

/// Every signal the gateway sends: message, page, name, required range and resolution,
/// validity bit, and how it is filled. The DBC requirements ([`requirements`]), the
/// encoder's signal indices and its page checks are all derived from this table.
///
/// Adding a signal is one entry here plus the field it carries in [`GatewaySignals`];
/// adding a message is also one [`MessageKind`] variant (name, and whether it needs E2E).
/// Entries of a multiplexed message's pages are sent in page order, one frame per page.
#[rustfmt::skip]
pub const SIGNALS: &[SignalSpec] = &[
    spec(Velocity, None, names::VX, (-100.0, 100.0), 0.01, Some("VxValid"), Fill::Opt(|s| s.velocity.vx)),
    spec(Velocity, None, names::VY, (-50.0, 50.0), 0.01, Some("VyValid"), Fill::Opt(|s| s.velocity.vy)),
    spec(Velocity, None, names::VZ, (-10.0, 10.0), 0.01, Some("VzValid"), Fill::Opt(|s| s.velocity.vz)),
    flag(Velocity, "VzAssumed", |s| s.velocity.vz_assumed),
    spec(Angles, None, names::SLIP_ANGLE, (-180.0, 180.0), 0.01, Some("SlipValid"), Fill::Opt(|s| s.angles.slip_deg)),
    spec(Angles, None, names::PITCH_ANGLE, (-45.0, 45.0), 0.01, Some("PitchValid"), Fill::Opt(|s| s.angles.pitch_deg)),
    spec(Angles, None, names::SPEED, (0.0, 100.0), 0.01, Some("SpeedValid"), Fill::Opt(|s| s.angles.speed_mps)),
    spec(Quality, None, names::STATE, (0.0, 4.0), 1.0, None, Fill::Raw(|s| s.quality.state as u64)),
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
    spec(Quality, Some(5), "AmbiguityState", (0.0, 2.0), 1.0, None, Fill::Raw(|s| u64::from(s.quality.ambiguity.state))),
    spec(Quality, Some(5), "LockBasis", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.quality.ambiguity.basis))),
    spec(Quality, Some(5), "LastRefusal", (0.0, 5.0), 1.0, None, Fill::Raw(|s| u64::from(s.quality.ambiguity.last_refusal))),
    spec(Quality, Some(5), "ImplausibleCount", (0.0, 65535.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.ambiguity.implausible))),
    spec(Quality, Some(5), "AmbiguousCount", (0.0, 255.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.ambiguity.ambiguous))),
    spec(Quality, Some(5), "LockLosses", (0.0, 255.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.ambiguity.locks_lost))),
    spec(Quality, Some(6), "ClockJumpsAhead", (0.0, 255.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.head_clock.jumps_ahead))),
    spec(Quality, Some(6), "ClockJumpsBack", (0.0, 255.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.head_clock.jumps_back))),
    spec(Quality, Some(6), "HeadReboots", (0.0, 255.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.head_clock.reboots))),
    spec(Quality, Some(6), "ClockStalls", (0.0, 255.0), 1.0, None, Fill::Phys(|s| f64::from(s.quality.head_clock.stalls))),
    spec(Doppler, Some(0), "Doppler1_Freq", (-50e6, 50e6), 1.0, Some("Doppler1_Valid"), Fill::Opt(|s| s.doppler[0].hz)),
    spec(Doppler, Some(0), "Doppler1_Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.doppler[0].snr_db)),
    spec(Doppler, Some(1), "Doppler2_Freq", (-50e6, 50e6), 1.0, Some("Doppler2_Valid"), Fill::Opt(|s| s.doppler[1].hz)),
    spec(Doppler, Some(1), "Doppler2_Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.doppler[1].snr_db)),
    spec(Doppler, Some(2), "Doppler3_Freq", (-50e6, 50e6), 1.0, Some("Doppler3_Valid"), Fill::Opt(|s| s.doppler[2].hz)),
    spec(Doppler, Some(2), "Doppler3_Snr", (0.0, 50.0), 0.5, None, Fill::Opt(|s| s.doppler[2].snr_db)),
    spec(Distance, None, names::DISTANCE, (-1e7, 1e9), 0.001, None, Fill::Phys(|s| s.distance_m)),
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
    spec(RefPoint, None, names::REF_SLIP_ANGLE, (-180.0, 180.0), 0.01, None, Fill::OptAt(|s, i| s.ref_points.points[i].slip_deg)),
    spec(YawRate, None, "YawRate", (-300.0, 300.0), 0.01, Some("YawRateValid"), Fill::Opt(|s| s.yaw_rate.dps)),
    spec(YawRate, None, "YawRateState", (0.0, 5.0), 1.0, None, Fill::Raw(|s| u64::from(s.yaw_rate.state))),
    spec(YawRate, None, "YawRateAge", (0.0, 6000.0), 0.1, None, Fill::Opt(|s| s.yaw_rate.age_ms)),
    // 42 bits of ms reach 2109; f64 holds them exactly.
    spec(Time, None, "TimeUtc", (0.0, 4.0e12), 1.0, Some("TimeValid"), Fill::Opt(|s| s.time.utc_ms)),
    spec(Time, None, "TimeAge", (0.0, 62.0), 1.0, None, Fill::Opt(|s| s.time.age_ms)),
    flag(Time, "Standstill", |s| s.time.standstill),
    spec(Time, None, "Direction", (0.0, 2.0), 1.0, None, Fill::Raw(|s| u64::from(s.time.direction))),
    spec(Path, None, "PathLength", (0.0, 1e9), 0.001, None, Fill::Phys(|s| s.path_length_m)),
    spec(Path, None, "DistanceResets", (0.0, 255.0), 1.0, None, Fill::Raw(|s| u64::from(s.distance_resets % 256))),
    spec(CommandAck, None, "AckCommand", (0.0, 255.0), 1.0, None, Fill::Raw(|s| u64::from(s.ack.command))),
    spec(CommandAck, None, "AckCounter", (0.0, 15.0), 1.0, None, Fill::Raw(|s| u64::from(s.ack.counter))),
    spec(CommandAck, None, "AckResult", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.ack.result))),
    spec(CommandAck, None, "CalibrationState", (0.0, 2.0), 1.0, None, Fill::Raw(|s| u64::from(s.ack.calibration))),
];

/// The signals sent only with `[[heads]]` (several heads fused): a DBC needs them only
/// then. `TLDV_HeadVelocity` is one frame per head (its index in `HeadIndex`); the head
/// states are `TLDV_Quality` page 7; the yaw rate's σ rides in `TLDV_YawRate`.
#[rustfmt::skip]
pub const FUSED_SIGNALS: &[SignalSpec] = &[
    spec(Quality, Some(7), "Head1State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(0)))),
    spec(Quality, Some(7), "Head2State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(1)))),
    spec(Quality, Some(7), "Head3State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(2)))),
    spec(Quality, Some(7), "Head4State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(3)))),
    spec(Quality, Some(7), "Head5State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(4)))),
    spec(Quality, Some(7), "Head6State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(5)))),
    spec(Quality, Some(7), "Head7State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(6)))),
    spec(Quality, Some(7), "Head8State", (0.0, 3.0), 1.0, None, Fill::Raw(|s| u64::from(s.heads.state(7)))),
    spec(Quality, Some(7), "HeadCount", (0.0, 8.0), 1.0, None, Fill::Raw(|s| s.heads.count as u64)),
    spec(YawRate, None, "YawRateSigma", (0.0, 20.0), 0.01, None, Fill::Opt(|s| s.yaw_rate.sigma_dps)),
    spec(HeadVelocity, None, "HeadIndex", (0.0, 7.0), 1.0, None, Fill::RawAt(|_, i| i as u64)),
    spec(HeadVelocity, None, "HeadVx", (-100.0, 100.0), 0.01, Some("HeadVxValid"), Fill::OptAt(|s, i| s.heads.heads[i].v[0])),
    spec(HeadVelocity, None, "HeadVy", (-50.0, 50.0), 0.01, Some("HeadVyValid"), Fill::OptAt(|s, i| s.heads.heads[i].v[1])),
    spec(HeadVelocity, None, "HeadVz", (-10.0, 10.0), 0.01, Some("HeadVzValid"), Fill::OptAt(|s, i| s.heads.heads[i].v[2])),
];

/// The signal table in use: [`SIGNALS`], and [`FUSED_SIGNALS`] with `[[heads]]`.
pub(crate) fn table(fused: bool) -> impl Iterator<Item = &'static SignalSpec> + Clone {
    let extra: &'static [SignalSpec] = if fused { FUSED_SIGNALS } else { &[] };
    SIGNALS.iter().chain(extra)
}

/// What the gateway needs of the DBC, derived from [`SIGNALS`]: each signal's range and
/// resolution, and each validity bit as a flag. Counter and CRC fields are checked by the
/// E2E layout, mux switches by the page lookup.
pub fn requirements() -> Vec<SignalRequirement> {
    requirements_of(false)
}

/// [`requirements`], with those of [`FUSED_SIGNALS`] when `fused`.
pub fn requirements_of(fused: bool) -> Vec<SignalRequirement> {
    let mut out = Vec::with_capacity(SIGNALS.len() * 2);
    for s in table(fused) {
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

/// Check requirements, turning failures into one error that lists them all.
pub(crate) fn check_requirements(
    db: &Database,
    reqs: &[SignalRequirement],
) -> Result<(), DbcError> {
    let failures = crate::codec::require::check(db, reqs);
    if failures.is_empty() {
        Ok(())
    } else {
        Err(DbcError::Requirements(failures))
    }
}
