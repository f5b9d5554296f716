//! The CSV text form of Doppler records, for people and scripts.
//!
//! A header line, then one line per record: time in seconds and one signed Doppler frequency
//! (Hz) per beam. An empty cell marks a beam without a valid measurement (a dropout); every
//! other cell must be a finite number.
//!
//! ```text
//! t_s,f1_hz,f2_hz,f3_hz
//! 0.000000000,-5622014.521,5622014.521,5622014.521
//! 0.001000000,-5623120.004,,5623120.004
//! ```
//!
//! The header must be `t_s` followed by `f1_hz` … `fN_hz` (1 ≤ N ≤ 8). Errors name the line
//! and the column.

use super::{ProtocolError, MAX_BEAMS};
use std::io::{BufRead, Write};

/// One CSV row: time and per-beam frequency (`None` = no valid measurement).
#[derive(Debug, Clone, PartialEq)]
pub struct CsvRow {
    /// Time, seconds.
    pub t_s: f64,
    /// Per-beam signed Doppler frequency, Hz.
    pub freqs_hz: Vec<Option<f64>>,
}

/// The header line for `beams` beams (without newline).
pub(crate) fn header_line(beams: usize) -> String {
    let mut s = String::from("t_s");
    for i in 1..=beams {
        s.push_str(&format!(",f{i}_hz"));
    }
    s
}

/// Writes Doppler CSV to any [`Write`].
#[derive(Debug)]
pub struct CsvWriter<W: Write> {
    w: W,
    beams: usize,
    line: String,
}

impl<W: Write> CsvWriter<W> {
    /// Write the header line for `beams` beams.
    pub fn new(mut w: W, beams: usize) -> Result<Self, ProtocolError> {
        if beams == 0 || beams > MAX_BEAMS {
            return Err(ProtocolError::BadBeamCount(beams));
        }
        writeln!(w, "{}", header_line(beams))
            .map_err(|e| ProtocolError::io("writing the CSV header", &e))?;
        Ok(CsvWriter {
            w,
            beams,
            line: String::new(),
        })
    }

    /// Write one row: `freqs_hz` must have one entry per beam; `None` writes an empty cell.
    /// Frequencies are written with millihertz resolution, time with nanoseconds.
    pub fn write_row(&mut self, t_s: f64, freqs_hz: &[Option<f64>]) -> Result<(), ProtocolError> {
        use std::fmt::Write as _;
        if freqs_hz.len() != self.beams {
            return Err(ProtocolError::BadBeamCount(freqs_hz.len()));
        }
        if !t_s.is_finite() {
            return Err(ProtocolError::Csv {
                line: 0,
                column: "t_s".into(),
                problem: format!("time {t_s} is not a finite number (writing)"),
            });
        }
        self.line.clear();
        // Writing into a String cannot fail.
        let _ = write!(self.line, "{t_s:.9}");
        for (i, f) in freqs_hz.iter().enumerate() {
            match f {
                Some(v) if v.is_finite() => {
                    let _ = write!(self.line, ",{v:.3}");
                }
                Some(v) => {
                    return Err(ProtocolError::NonFiniteDoppler {
                        beam: i + 1,
                        value: *v,
                    })
                }
                None => self.line.push(','),
            }
        }
        self.line.push('\n');
        self.w
            .write_all(self.line.as_bytes())
            .map_err(|e| ProtocolError::io("writing a CSV row", &e))
    }

    /// Flush and return the inner writer.
    pub fn finish(mut self) -> Result<W, ProtocolError> {
        self.w
            .flush()
            .map_err(|e| ProtocolError::io("flushing the CSV", &e))?;
        Ok(self.w)
    }
}

/// Reads Doppler CSV from any [`BufRead`].
#[derive(Debug)]
pub struct CsvReader<R: BufRead> {
    r: R,
    beams: usize,
    line_no: usize,
    line: String,
}

fn csv_err(line: usize, column: impl Into<String>, problem: impl Into<String>) -> ProtocolError {
    ProtocolError::Csv {
        line,
        column: column.into(),
        problem: problem.into(),
    }
}

/// Reads line `line_no` into `out` (cleared; the newline dropped) with at most
/// [`crate::limits::MAX_LINE_BYTES`] bytes; `Ok(false)` at the end of input. A longer line or
/// one that is not UTF-8 is an error naming it.
fn next_line<R: BufRead>(
    r: &mut R,
    out: &mut String,
    line_no: usize,
    what: &'static str,
) -> Result<bool, ProtocolError> {
    use crate::limits::{read_line, Line, MAX_LINE_BYTES};
    let mut buf = std::mem::take(out).into_bytes();
    let got = read_line(r, &mut buf, MAX_LINE_BYTES).map_err(|e| ProtocolError::io(what, &e))?;
    match got {
        Line::Eof => Ok(false),
        Line::TooLong => Err(csv_err(
            line_no,
            "1",
            format!("line longer than the limit of {MAX_LINE_BYTES} bytes"),
        )),
        Line::Read => {
            *out = String::from_utf8(buf).map_err(|_| csv_err(line_no, "1", "not UTF-8 text"))?;
            Ok(true)
        }
    }
}

impl<R: BufRead> CsvReader<R> {
    /// Read and check the header line.
    pub fn new(mut r: R) -> Result<Self, ProtocolError> {
        let mut line = String::new();
        if !next_line(&mut r, &mut line, 1, "reading the CSV header")? {
            return Err(csv_err(
                1,
                "1",
                "empty input: expected the header t_s,f1_hz,…",
            ));
        }
        let cols: Vec<&str> = line.trim_end_matches(['\r', '\n']).split(',').collect();
        if cols.first().map(|c| c.trim()) != Some("t_s") {
            return Err(csv_err(
                1,
                "1",
                format!("first header column is {:?}, expected \"t_s\"", cols[0]),
            ));
        }
        let beams = cols.len() - 1;
        if beams == 0 || beams > MAX_BEAMS {
            return Err(csv_err(
                1,
                format!("{}", cols.len()),
                format!("header has {beams} frequency columns, expected 1..={MAX_BEAMS}"),
            ));
        }
        for (i, c) in cols.iter().enumerate().skip(1) {
            let want = format!("f{i}_hz");
            if c.trim() != want {
                return Err(csv_err(
                    1,
                    format!("{}", i + 1),
                    format!("header column is {c:?}, expected {want:?}"),
                ));
            }
        }
        Ok(CsvReader {
            r,
            beams,
            line_no: 1,
            line,
        })
    }

    /// Number of beams the header declares.
    pub fn beams(&self) -> usize {
        self.beams
    }

    /// Read the next row into `row` (reusing its vector). `Ok(false)` at the end of input.
    /// Blank lines are skipped.
    pub fn read_row(&mut self, row: &mut CsvRow) -> Result<bool, ProtocolError> {
        loop {
            self.line_no += 1;
            if !next_line(
                &mut self.r,
                &mut self.line,
                self.line_no,
                "reading a CSV row",
            )? {
                return Ok(false);
            }
            if !self.line.trim().is_empty() {
                break;
            }
        }
        let line_no = self.line_no;
        let text = self.line.trim_end_matches(['\r', '\n']);
        let ncols = text.split(',').count();
        if ncols != self.beams + 1 {
            let problem = if ncols < self.beams + 1 {
                "missing column"
            } else {
                "extra column"
            };
            let col = if ncols < self.beams + 1 {
                format!("f{}_hz", ncols)
            } else {
                format!("{}", self.beams + 2)
            };
            return Err(csv_err(
                line_no,
                col,
                format!(
                    "{problem}: {ncols} fields, the header has {}",
                    self.beams + 1
                ),
            ));
        }
        row.freqs_hz.clear();
        for (i, cell) in text.split(',').enumerate() {
            let name = if i == 0 {
                "t_s".to_string()
            } else {
                format!("f{i}_hz")
            };
            let cell = cell.trim();
            if cell.is_empty() {
                if i == 0 {
                    return Err(csv_err(line_no, name, "time is empty"));
                }
                row.freqs_hz.push(None);
                continue;
            }
            let v: f64 = cell
                .parse()
                .map_err(|_| csv_err(line_no, name.clone(), format!("{cell:?} is not a number")))?;
            if !v.is_finite() {
                return Err(csv_err(
                    line_no,
                    name,
                    format!("{cell:?} is not a finite number"),
                ));
            }
            if i == 0 {
                row.t_s = v;
            } else {
                row.freqs_hz.push(Some(v));
            }
        }
        Ok(true)
    }
}
