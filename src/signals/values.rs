//! The gateway's output values, independent of bytes ([`GatewaySignals`] and its parts), and
//! the messages they go out in ([`MessageKind`]).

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

impl SensorState {
    /// The state `TLDV_Quality` carries on a bus in `bus`'s condition: bus-off is a fault
    /// whatever the sensor says; an impaired bus (error passive, just restarted) degrades an
    /// `ok` sensor and hides no worse state (see [`crate::bus::health`]).
    pub fn on_bus(self, bus: crate::bus::health::BusCondition) -> SensorState {
        use crate::bus::health::BusCondition;
        match bus {
            BusCondition::Off => SensorState::Fault,
            BusCondition::Impaired if self == SensorState::Ok => SensorState::Degraded,
            _ => self,
        }
    }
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
    /// The Doppler ambiguity (page 5).
    pub ambiguity: AmbiguitySignals,
    /// Faults of the head's clock (page 6).
    pub head_clock: HeadClockSignals,
}

/// `TLDV_Quality` page 6: faults of the head's clock seen since start, by kind (each fault
/// counted once, however many records it spans; 10 bit on the bus, saturating).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HeadClockSignals {
    /// Records further ahead than their sequence number says.
    pub jumps_ahead: u32,
    /// Records behind the previous one (not near 0).
    pub jumps_back: u32,
    /// Head clock back near 0: the head restarted.
    pub reboots: u32,
    /// Head time repeated with a later sequence number.
    pub stalls: u32,
}

/// `TLDV_Quality` page 5: whether the Doppler aliases are known, and what was refused. The
/// codes are the DBC's value tables (`crate::ambiguity` names them).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AmbiguitySignals {
    /// 0 unlocked (velocities invalid), 1 locked with every beam in the sampled band,
    /// 2 locked with a beam tracked beyond it.
    pub state: u8,
    /// How the lock was acquired: 0 none, 1 in band at start-up, 2 coarse speed, 3 the only
    /// resolution in the envelope.
    pub basis: u8,
    /// Why the newest measurement was refused: 0 accepted, 1 no beams, 2 implausible,
    /// 3 ambiguous, 4 out of envelope, 5 not locked.
    pub last_refusal: u8,
    /// Measurements refused as implausible (or outside the envelope) while locked.
    pub implausible: u32,
    /// Measurements refused as ambiguous while locked.
    pub ambiguous: u32,
    /// Locks lost.
    pub locks_lost: u32,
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
    /// Its σ, deg/s (`[[heads]]` only: the rigid-body filter's).
    pub sigma_dps: Option<f64>,
}

/// The most heads `TLDV_HeadVelocity` and `TLDV_Quality` page 7 carry.
pub const MAX_BUS_HEADS: usize = 8;

/// One head of `[[heads]]`: its own velocity and its state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadOutput {
    /// The velocity of the head's point from its own measurements (its cycle filter,
    /// rotated into vehicle axes), m/s.
    pub v: [Option<f64>; 3],
    /// 0 ok, 1 stale (nothing accepted within `fusion.stale_ms`), 2 disagreeing (rejected
    /// by the rigid-body check), 3 not configured.
    pub state: u8,
}

/// `TLDV_HeadVelocity` and the head states of `TLDV_Quality` page 7 (`[[heads]]` only).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadSignals {
    /// Heads configured (frames of `TLDV_HeadVelocity` per cycle).
    pub count: usize,
    /// Per head, in `[[heads]]` order.
    pub heads: [HeadOutput; MAX_BUS_HEADS],
}

impl HeadSignals {
    /// The state code of head `i` (3 beyond the configured ones).
    pub fn state(&self, i: usize) -> u8 {
        if i < self.count {
            self.heads[i].state
        } else {
            3
        }
    }
}

/// `TLDV_Time`: the time of the measurement `TLDV_Velocity` carries, and the motion state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TimeSignals {
    /// UTC time of that measurement, ms since the epoch (`None`: no head time yet).
    pub utc_ms: Option<f64>,
    /// Age of the newest measurement at send time, ms (`None`: older than 62 ms, or none).
    pub age_ms: Option<f64>,
    /// The vehicle stands still.
    pub standstill: bool,
    /// 0 unknown, 1 forward, 2 reverse.
    pub direction: u8,
}

/// `TLDV_CommandAck`: the acknowledgement of one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AckSignals {
    /// The command (`TLDV_Command.Command`).
    pub command: u8,
    /// Its `Command_Counter` (15: from the local socket).
    pub counter: u8,
    /// 0 done, 1 refused, 2 bad E2E, 3 busy.
    pub result: u8,
    /// 0 idle, 1 running, 2 applied.
    pub calibration: u8,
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
    /// Distance travelled along X in m (signed; reset by the distance reset command).
    pub distance_m: f64,
    /// Path length over the ground (∫|v_xy| dt) since the last reset, m.
    pub path_length_m: f64,
    /// Distance resets since start.
    pub distance_resets: u32,
    /// `TLDV_Time`.
    pub time: TimeSignals,
    /// `TLDV_CommandAck` (sent on a command, not cyclically).
    pub ack: AckSignals,
    /// Static information.
    pub info: InfoSignals,
    /// Reference points (vehicle stage).
    pub ref_points: RefPointSignals,
    /// The yaw rate in use (vehicle stage, or the rigid-body filter of `[[heads]]`).
    pub yaw_rate: YawRateSignals,
    /// The heads of `[[heads]]`.
    pub heads: HeadSignals,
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
    /// `TLDV_Time`: measurement time (UTC) and motion state.
    Time,
    /// `TLDV_Path`: path length over the ground.
    Path,
    /// `TLDV_CommandAck`: sent once per command, never on the schedule.
    CommandAck,
    /// `TLDV_HeadVelocity`: one frame per head of `[[heads]]` (sent only with them).
    HeadVelocity,
}

impl MessageKind {
    /// All kinds, in ID order.
    pub const ALL: [MessageKind; 13] = [
        Self::Velocity,
        Self::Angles,
        Self::Quality,
        Self::Doppler,
        Self::Distance,
        Self::Info,
        Self::VelocityRaw,
        Self::RefPoint,
        Self::YawRate,
        Self::Time,
        Self::Path,
        Self::CommandAck,
        Self::HeadVelocity,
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
            Self::Time => "TLDV_Time",
            Self::Path => "TLDV_Path",
            Self::CommandAck => "TLDV_CommandAck",
            Self::HeadVelocity => "TLDV_HeadVelocity",
        }
    }

    /// Whether the message is part of the vehicle-level output (sent only when the config
    /// has reference points).
    pub(crate) fn is_vehicle(self) -> bool {
        matches!(self, Self::RefPoint | Self::YawRate)
    }

    /// How many times its frames are sent per cycle: once per reference point for
    /// `TLDV_RefPoint` (the index is the fill's argument), once for the others.
    pub fn repeats(self, s: &GatewaySignals) -> usize {
        match self {
            Self::RefPoint => s.ref_points.count.min(crate::vehicle::MAX_REFERENCE_POINTS),
            Self::HeadVelocity => s.heads.count.min(MAX_BUS_HEADS),
            _ => 1,
        }
    }

    /// Whether the message exists only with `[[heads]]` (a DBC may lack it otherwise).
    pub(crate) fn is_fused(self) -> bool {
        self == Self::HeadVelocity
    }

    /// Whether the message is sent when the config says nothing
    /// (`output.messages.NAME.enabled`): all but `TLDV_VelocityRaw`.
    pub(crate) fn default_enabled(self) -> bool {
        self != Self::VelocityRaw
    }

    /// Whether the message is sent on an event of its own (a command), never planned.
    pub(crate) fn is_event(self) -> bool {
        self == Self::CommandAck
    }

    /// Whether the message must carry E2E protection (counter and CRC) in the DBC.
    pub(crate) fn needs_e2e(self) -> bool {
        self != Self::Info
    }

    pub(super) fn index(self) -> usize {
        self as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::health::BusCondition;

    #[test]
    fn the_bus_condition_folds_into_the_sensor_state() {
        use SensorState::*;
        for (sensor, healthy, impaired) in [
            (Init, Init, Init),
            (Ok, Ok, Degraded),
            (Degraded, Degraded, Degraded),
            (NoSignal, NoSignal, NoSignal),
            (Fault, Fault, Fault),
        ] {
            assert_eq!(sensor.on_bus(BusCondition::Healthy), healthy);
            assert_eq!(
                sensor.on_bus(BusCondition::Impaired),
                impaired,
                "{sensor:?}"
            );
            assert_eq!(sensor.on_bus(BusCondition::Off), Fault);
        }
    }
}
