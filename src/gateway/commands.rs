//! Commands to the gateway, from the ECU (`TLDV_Command` on the bus, E2E-protected) and from
//! the laptop (`tldv ctl`, through the service's local socket): reset the distance, start,
//! stop (apply) and cancel a mounting calibration. Each is answered with a result that goes
//! out in `TLDV_CommandAck` (command, its counter, done / refused / bad E2E / busy).
//!
//! ```text
//! (1797590000.000000) vcan0 30C#5B00010000000000   TLDV_Command counter 0, reset_distance
//! (1797590000.001000) vcan0 30D#..00010000000000   TLDV_CommandAck AckCommand 1, AckResult 0 (done)
//! ```
//!
//! The calibration is the straight-driving estimator of [`crate::vehicle::calibrate`] fed
//! live ([`LiveCalibration`]): every measurement's head velocity (all three components
//! solved) and the yaw rate in use at its head time. Stopping applies yaw and pitch to the
//! mounting at once; the service keeps them (and the trip distance) in the state file.
//! Pure: no I/O, time is an argument.

use crate::codec::{CanFrame, Database};
use crate::gateway::tracker::Measurement;
use crate::physics::solve::{ComponentStatus, Solver};
use crate::vehicle::{
    Calibration, CalibrationError, CalibrationSettings, CalibrationYaw, Calibrator,
};
use embedded_can::Frame;
use nalgebra::Vector3;

/// The command codes of `TLDV_Command.Command` (the DBC's value table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// 1: distance and path length to 0 (the start line).
    ResetDistance,
    /// 2: start a mounting calibration (drive straight).
    CalibrationStart,
    /// 3: stop the calibration and apply its yaw and pitch.
    CalibrationStop,
    /// 4: stop the calibration, keep the mounting.
    CalibrationCancel,
}

impl Command {
    /// From the bus code; `None` for an unknown code.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            1 => Self::ResetDistance,
            2 => Self::CalibrationStart,
            3 => Self::CalibrationStop,
            4 => Self::CalibrationCancel,
            _ => return None,
        })
    }

    /// The bus code.
    pub fn code(self) -> u8 {
        match self {
            Self::ResetDistance => 1,
            Self::CalibrationStart => 2,
            Self::CalibrationStop => 3,
            Self::CalibrationCancel => 4,
        }
    }
}

/// `TLDV_CommandAck.AckResult`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandResult {
    /// 0: done.
    Done,
    /// 1: refused (unknown command, nothing to stop, too little straight driving).
    Refused,
    /// 2: the frame's E2E CRC did not match: not executed.
    BadE2e,
    /// 3: a calibration is already running.
    Busy,
}

impl CommandResult {
    /// The bus code.
    pub fn code(self) -> u8 {
        match self {
            Self::Done => 0,
            Self::Refused => 1,
            Self::BadE2e => 2,
            Self::Busy => 3,
        }
    }
}

/// A `TLDV_Command` frame, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandFrame {
    /// The command code as sent (unknown codes too: they are refused).
    pub code: u8,
    /// `Command_Counter`.
    pub counter: u8,
    /// Whether the E2E CRC matched.
    pub crc_ok: bool,
}

/// Finds and decodes `TLDV_Command` frames with the DBC.
#[derive(Debug, Clone)]
pub struct CommandDecoder {
    db: Database,
    id: embedded_can::Id,
    command: usize,
}

impl CommandDecoder {
    /// From the gateway's DBC; `None` when it has no `TLDV_Command` with a `Command` signal.
    pub fn new(db: &Database) -> Option<Self> {
        let m = db.message_by_name("TLDV_Command")?;
        Some(CommandDecoder {
            id: m.id,
            command: m.signal_index("Command")?,
            db: db.clone(),
        })
    }

    /// The CAN ID of `TLDV_Command`.
    pub fn id(&self) -> embedded_can::Id {
        self.id
    }

    /// The command in `frame`, `None` when it is another message.
    pub fn decode(&self, frame: &CanFrame) -> Option<CommandFrame> {
        if frame.id() != self.id {
            return None;
        }
        let m = self.db.message(self.id)?;
        let data = frame.data();
        let crc_ok = m.crc_ok(data).unwrap_or(false);
        Some(CommandFrame {
            code: u8::try_from(m.signals[self.command].decode_raw(data)).unwrap_or(u8::MAX),
            counter: m.counter(data).unwrap_or(15),
            crc_ok,
        })
    }

    /// A `TLDV_Command` frame for `code` with `counter` (tests).
    #[cfg(test)]
    pub(crate) fn encode(&self, code: u8, counter: u8) -> Option<CanFrame> {
        let m = self.db.message(self.id)?;
        let mut f = m.encode_named(&[("Command", f64::from(code))]).ok()?;
        m.protect(f.data_mut(), counter);
        Some(f)
    }
}

/// Progress of a running calibration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CalibrationProgress {
    /// Straight driving so far, s.
    pub straight_s: f64,
    /// Straight windows so far.
    pub windows: usize,
    /// Measurements seen.
    pub samples: u64,
    /// The estimate so far (once there are enough windows).
    pub yaw_deg: Option<f64>,
    /// Its σ.
    pub sigma_yaw_deg: Option<f64>,
    /// The pitch so far.
    pub pitch_deg: Option<f64>,
    /// Its σ.
    pub sigma_pitch_deg: Option<f64>,
}

/// The straight-driving estimator fed from live measurements.
#[derive(Debug, Clone)]
pub struct LiveCalibration {
    solver: Solver,
    cal: Calibrator,
    samples: u64,
}

impl LiveCalibration {
    /// A calibration with `settings`, solving with `solver`; `yaw_configured` says whether
    /// samples carry a yaw rate.
    pub fn new(
        solver: Solver,
        settings: CalibrationSettings,
        yaw_configured: bool,
    ) -> Result<Self, CalibrationError> {
        Ok(LiveCalibration {
            solver,
            cal: Calibrator::new(settings, yaw_configured)?,
            samples: 0,
        })
    }

    /// One measurement and the yaw rate in use at its head time.
    pub fn push(&mut self, m: &Measurement, yaw: CalibrationYaw) {
        self.samples += 1;
        let n = m.beams;
        let v = self
            .solver
            .solve_masked(&m.doppler_hz[..n], &m.valid[..n], None)
            .ok()
            .filter(|s| s.status.iter().all(|c| *c == ComponentStatus::Exact))
            .map(|s| Vector3::new(s.velocity.x, s.velocity.y, s.velocity.z));
        self.cal.push(m.head_time_ns as f64 * 1e-9, v, yaw);
    }

    /// Where it stands (the estimate of what has been seen, if there is one yet).
    pub fn progress(&self) -> CalibrationProgress {
        let mut p = CalibrationProgress {
            straight_s: 0.0,
            windows: self.cal.windows(),
            samples: self.samples,
            yaw_deg: None,
            sigma_yaw_deg: None,
            pitch_deg: None,
            sigma_pitch_deg: None,
        };
        match self.cal.clone().finish() {
            Ok(c) => {
                p.straight_s = c.straight_s;
                p.windows = c.windows;
                p.yaw_deg = Some(c.yaw_deg);
                p.sigma_yaw_deg = Some(c.sigma_yaw_deg);
                p.pitch_deg = Some(c.pitch_deg);
                p.sigma_pitch_deg = Some(c.sigma_pitch_deg);
            }
            Err(CalibrationError::TooLittleStraight {
                straight_s,
                windows,
                ..
            }) => {
                p.straight_s = straight_s;
                p.windows = windows;
            }
            Err(_) => {}
        }
        p
    }

    /// The estimate, or why there is none.
    pub fn finish(self) -> Result<Calibration, CalibrationError> {
        self.cal.finish()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Frames round-trip through the DBC; a flipped bit fails the CRC; unknown codes decode
    /// (and are refused by the caller); other IDs are not commands.
    #[test]
    fn command_frames_decode_with_their_e2e_verdict() {
        let db = Database::from_dbc_str(crate::signals::DEFAULT_DBC).unwrap();
        let d = CommandDecoder::new(&db).unwrap();
        for (code, counter) in [(1, 0), (2, 7), (4, 14), (9, 3)] {
            let f = d.encode(code, counter).unwrap();
            assert_eq!(
                d.decode(&f),
                Some(CommandFrame {
                    code,
                    counter,
                    crc_ok: true
                })
            );
            let mut bad = f;
            bad.data_mut()[2] ^= 0x01;
            assert!(!d.decode(&bad).unwrap().crc_ok);
        }
        let other = CanFrame::new_data(crate::codec::make_id(0x300, false).unwrap(), &[0; 8]);
        assert_eq!(d.decode(&other.unwrap()), None);
        assert_eq!(Command::from_code(3), Some(Command::CalibrationStop));
        assert_eq!(Command::from_code(0), None);
        for c in [1, 2, 3, 4] {
            assert_eq!(Command::from_code(c).unwrap().code(), c);
        }
    }
}
