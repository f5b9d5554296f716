//! A recorded vehicle bus (`[vehicle] source = "log:PATH"`): a candump log on the head clock,
//! fed to the yaw-rate and speed decoders in step with the head's records.
//!
//! The log's time stamps are head time in seconds (what `tldv simulate --vehicle-log` writes;
//! for a real drive, a log whose clock was aligned to the head's). Frames of other IDs are
//! skipped by the consumer; a line that does not parse, or a yaw-rate or speed frame that is
//! too short, is an error naming the line. [`VehicleLog::advance_to`] hands every frame
//! stamped at or before a head time to the consumer (the gateway's vehicle input), so the
//! gateway sees exactly what it would have live.
//!
//! ```text
//! (0000000000.010000) can1 130#B004000000000000
//! ```

use super::VehicleError;
use crate::bus::candump::CandumpReader;
use crate::bus::BusError;
use crate::codec::CanFrame;
use std::io::BufRead;

/// Errors reading a vehicle log.
#[derive(Debug, thiserror::Error)]
pub enum VehicleLogError {
    /// A line could not be read or parsed.
    #[error("vehicle log {file}: {source}")]
    Line {
        /// The file.
        file: String,
        /// The candump error, naming the line.
        #[source]
        source: Box<BusError>,
    },
    /// A yaw-rate or speed frame could not be decoded.
    #[error("vehicle log {file} line {line}: {source}")]
    Frame {
        /// The file.
        file: String,
        /// 1-based line number.
        line: usize,
        /// The decode error.
        #[source]
        source: Box<VehicleError>,
    },
}

/// A candump log of the vehicle bus, read ahead by one frame.
pub struct VehicleLog<R: BufRead> {
    reader: CandumpReader<R>,
    file: String,
    line: usize,
    pending: Option<(u64, CanFrame)>,
    done: bool,
    samples: u64,
}

impl<R: BufRead> VehicleLog<R> {
    /// A log read from `input` (`file` names it in errors).
    pub fn new(input: R, file: &str) -> Self {
        VehicleLog {
            reader: CandumpReader::new(input),
            file: file.to_string(),
            line: 0,
            pending: None,
            done: false,
            samples: 0,
        }
    }

    /// Frames the consumer took so far (those of the yaw-rate or speed message).
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The next frame of the log (head time ns, frame), `None` at the end.
    fn next_frame(&mut self) -> Result<Option<(u64, CanFrame)>, VehicleLogError> {
        if self.done {
            return Ok(None);
        }
        let Some(rec) = self.reader.next() else {
            self.done = true;
            return Ok(None);
        };
        self.line += 1;
        let rec = rec.map_err(|source| VehicleLogError::Line {
            file: self.file.clone(),
            source: Box::new(source),
        })?;
        let t = rec.t;
        Ok(Some((
            t.secs * 1_000_000_000 + u64::from(t.micros) * 1000,
            rec.frame,
        )))
    }

    /// Hand every frame stamped at or before head time `now_ns` to `take(t_ns, frame)`,
    /// which says whether it used the frame (counted in [`VehicleLog::samples`]) or fails
    /// to decode it (an error naming the line).
    pub fn advance_to(
        &mut self,
        now_ns: u64,
        mut take: impl FnMut(u64, &CanFrame) -> Result<bool, VehicleError>,
    ) -> Result<(), VehicleLogError> {
        loop {
            if self.pending.is_none() {
                self.pending = self.next_frame()?;
            }
            match &self.pending {
                Some((t, f)) if *t <= now_ns => {
                    let used = take(*t, f).map_err(|source| VehicleLogError::Frame {
                        file: self.file.clone(),
                        line: self.line,
                        source: Box::new(source),
                    })?;
                    self.samples += u64::from(used);
                    self.pending = None;
                }
                _ => return Ok(()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Database;
    use crate::vehicle::{
        YawRateCodec, YawRateMonitor, YawRateScale, YawRateSignalConfig, YawRateStatus,
        YawRateUnit, EXAMPLE_VEHICLE_DBC,
    };
    use std::io::Cursor;

    /// A log and a yaw-rate monitor it feeds through the example DBC's codec.
    struct Fed {
        log: VehicleLog<Cursor<String>>,
        codec: YawRateCodec,
    }

    impl Fed {
        fn advance_to(&mut self, now: u64, m: &mut YawRateMonitor) -> Result<(), VehicleLogError> {
            let codec = &self.codec;
            self.log.advance_to(now, |t, f| {
                Ok(codec.decode(f)?.map(|r| m.push(t, r)).is_some())
            })
        }

        fn samples(&self) -> u64 {
            self.log.samples()
        }
    }

    fn log(text: &str) -> Fed {
        let db = Database::from_dbc_str(EXAMPLE_VEHICLE_DBC).unwrap();
        let codec = YawRateCodec::new(&db, &YawRateSignalConfig::default()).unwrap();
        Fed {
            log: VehicleLog::new(Cursor::new(text.to_string()), "v.log"),
            codec,
        }
    }

    fn monitor() -> YawRateMonitor {
        let scale = YawRateScale {
            unit: YawRateUnit::DegPerS,
            factor: 1.0,
        };
        YawRateMonitor::new(scale, 100_000_000, Some((-300.0, 300.0)))
    }

    #[test]
    fn samples_arrive_in_step_with_head_time() {
        let mut l = log("(0000000000.000000) can1 130#0000000000000000\n\
             (0000000000.005000) can1 131#FFFF\n\
             (0000000000.010000) can1 130#B004000000000000\n\
             (0000000000.020000) can1 130#0080000000000000\n");
        let mut m = monitor();
        l.advance_to(9_999_999, &mut m).unwrap();
        assert_eq!(m.status(9_999_999), YawRateStatus::Valid(0.0));
        l.advance_to(10_000_000, &mut m).unwrap();
        // 12.00 deg/s, exact in the DBC's 0.01 steps (1e-12 rad/s rounding).
        assert!((m.status(10_000_000).rad_s().unwrap() - 12f64.to_radians()).abs() < 1e-12);
        l.advance_to(30_000_000, &mut m).unwrap();
        assert_eq!(m.status(30_000_000).code(), 4, "raw 0x8000 is NA");
        assert_eq!(l.samples(), 3);
        l.advance_to(u64::MAX, &mut m).unwrap();
        assert_eq!(l.samples(), 3, "the other ID is skipped");
    }

    #[test]
    fn bad_lines_and_short_frames_name_the_file_and_line() {
        let mut m = monitor();
        let e = log("(0.0) can1 130#00000000000000\n(garbage\n")
            .advance_to(u64::MAX, &mut m)
            .unwrap_err()
            .to_string();
        assert!(e.contains("v.log") && e.contains("line 1"), "{e}");
        let e = log("(0.0) can1 130#0000000000000000\n(garbage\n")
            .advance_to(u64::MAX, &mut m)
            .unwrap_err()
            .to_string();
        assert!(e.contains("v.log") && e.contains("line 2"), "{e}");
    }
}
