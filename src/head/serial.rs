//! Doppler frequency lines from an LDV signal processor's serial port (`serial:DEVICE?baud=N`):
//! the CSV form of the protocol doc, one line per measurement, made into Doppler records.
//!
//! ```text
//! t_s,f1_hz,f2_hz,f3_hz
//! 0.000000000,-5622014.521,5622014.521,5622014.521
//! 0.001000000,-5623120.004,,5623120.004
//! ```
//!
//! A header line (`t_s,…`) may come at any time (a processor that restarts prints it again)
//! and is skipped; an empty cell is a beam without a valid measurement; a line with the wrong
//! number of fields, a cell that is not a finite number, a negative or absurd time, or bytes
//! that are not text is *garbage*: counted by the caller, never a stop. A line carries no SNR
//! (the protocol doc's CSV form has none): the records say so (flag bit 2, "no SNR"), and the
//! bus sends `BeamNSnr` as not available. The port's I/O (opening, line speed, unplug and replug) is
//! `crate::service::serial`'s.

use crate::head::protocol::record::{encode_doppler, DopplerBeam, Meta};
use crate::head::protocol::MAX_BEAMS;

/// What one line was.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    /// A measurement: time (s) and one frequency per beam (`None`: no valid measurement).
    Row {
        /// Time, seconds.
        t_s: f64,
        /// Doppler per beam, Hz.
        freqs_hz: Vec<Option<f64>>,
    },
    /// The header, or a blank line.
    Skip,
}

/// Reads the lines of one port for `beams` beams and counts them.
#[derive(Debug, Clone)]
pub struct LineParser {
    beams: usize,
    /// Lines seen (1-based number of the last one).
    pub lines: u64,
    /// Garbage lines seen.
    pub garbage: u64,
    seq: u64,
}

/// Largest time accepted, s (about 31.7 years of head time).
const MAX_T_S: f64 = 1e9;

impl LineParser {
    /// A parser for `beams` beams (1..=8).
    pub fn new(beams: usize) -> Self {
        LineParser {
            beams: beams.clamp(1, MAX_BEAMS),
            lines: 0,
            garbage: 0,
            seq: 0,
        }
    }

    /// Parse one line (without or with its `\r\n`). `Err` says why it is garbage (and counts
    /// it).
    pub fn parse(&mut self, bytes: &[u8]) -> Result<Line, String> {
        self.lines += 1;
        let r = self.parse_inner(bytes);
        if r.is_err() {
            self.garbage += 1;
        }
        r
    }

    fn parse_inner(&self, bytes: &[u8]) -> Result<Line, String> {
        let text = std::str::from_utf8(bytes)
            .map_err(|_| format!("line {}: not UTF-8 text", self.lines))?
            .trim_matches(|c: char| c.is_whitespace() || c == '\0');
        if text.is_empty() || text.starts_with("t_s") {
            return Ok(Line::Skip);
        }
        let cells: Vec<&str> = text.split(',').map(str::trim).collect();
        if cells.len() != self.beams + 1 {
            return Err(format!(
                "line {}: {} fields, expected t_s and {} frequencies",
                self.lines,
                cells.len(),
                self.beams
            ));
        }
        let num = |i: usize, c: &str| -> Result<f64, String> {
            let name = if i == 0 {
                "t_s".to_string()
            } else {
                format!("f{i}_hz")
            };
            c.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    let shown: String = c.chars().take(24).collect();
                    format!(
                        "line {}, column {name}: {shown:?} is not a finite number",
                        self.lines
                    )
                })
        };
        let t_s = num(0, cells[0])?;
        if !(0.0..=MAX_T_S).contains(&t_s) {
            return Err(format!(
                "line {}, column t_s: {t_s} is not a time in 0..={MAX_T_S} s",
                self.lines
            ));
        }
        let mut freqs_hz = Vec::with_capacity(self.beams);
        for (i, c) in cells.iter().enumerate().skip(1) {
            freqs_hz.push(if c.is_empty() { None } else { Some(num(i, c)?) });
        }
        Ok(Line::Row { t_s, freqs_hz })
    }

    /// The Doppler record of a row, appended to `out` (cleared): numbered in arrival order,
    /// at head time `t_s`, fs 0 and N 1 (the processor's own sampling is not known here).
    pub fn record(
        &mut self,
        t_s: f64,
        freqs_hz: &[Option<f64>],
        out: &mut Vec<u8>,
    ) -> Result<(), crate::head::protocol::ProtocolError> {
        out.clear();
        let mut beams = [DopplerBeam {
            frequency_hz: 0.0,
            snr_db: f32::NAN,
            valid: false,
            sign_assumed: false,
        }; MAX_BEAMS];
        for (b, f) in beams.iter_mut().zip(freqs_hz) {
            if let Some(f) = f {
                b.frequency_hz = *f;
                b.valid = true;
            }
        }
        let meta = Meta {
            sequence: self.seq,
            timestamp_ns: (t_s * 1e9) as u64,
            sample_rate_hz: 0.0,
            n: 1,
        };
        self.seq += 1;
        encode_doppler(&meta, &beams[..self.beams], out).map(|_| ())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn rows_headers_and_garbage() {
        let mut p = LineParser::new(3);
        assert_eq!(p.parse(b"t_s,f1_hz,f2_hz,f3_hz\r\n").unwrap(), Line::Skip);
        assert_eq!(
            p.parse(b"0.5,-1e6,,2e6\n").unwrap(),
            Line::Row {
                t_s: 0.5,
                freqs_hz: vec![Some(-1e6), None, Some(2e6)]
            }
        );
        for bad in [
            &b"0.5,1,2"[..],
            b"0.5,1,2,x",
            b"\xff\xfe,1,2,3",
            b"-1,1,2,3",
            b"0.1,1,2,inf",
            b"0.1,1,2,3,4",
        ] {
            let e = p.parse(bad).unwrap_err();
            assert!(e.starts_with("line "), "{e}");
        }
        assert_eq!((p.lines, p.garbage), (8, 6));
        let mut out = Vec::new();
        p.record(0.25, &[Some(-1e6), None, Some(2e6)], &mut out)
            .unwrap();
        let v = crate::head::protocol::decode(&out).unwrap();
        assert_eq!(v.header.timestamp_ns, 250_000_000);
        assert_eq!(v.doppler(1).map(|b| b.valid), Some(false));
        assert_eq!(v.doppler(2).map(|b| b.frequency_hz), Some(2e6));
        // No SNR on the line: none in the record (not a fake 0 dB).
        assert!(v.doppler(0).is_some_and(|b| b.snr_db.is_nan()));
    }
}
