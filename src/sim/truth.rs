//! Ground truth of simulated records and its sidecar CSV (`REC.truth.csv`).
//!
//! ```text
//! seq,t_s,vx_mps,vy_mps,vz_mps,pitch_deg,roll_deg,f1_hz,f2_hz,f3_hz,signal1,signal2,signal3,yaw_rate_dps
//! 0,0.000000000,5.000000000,0.000000000,0.000000000,0.000000000,0.000000000,-2616643.791,2616643.791,2616643.791,1,1,1,0.000000000
//! ```
//!
//! `seq` is the record's sequence number, `t_s` its head timestamp in seconds, `v*_mps` the
//! velocity of the vehicle origin in vehicle axes (the head's own when the scenario has no
//! `[mounting]`), `fN_hz` the true signed Doppler of beam N (what an ideal estimator returns,
//! before any optical shift), `signalN` 1 when beam N carries signal and 0 during a dropout,
//! `yaw_rate_dps` the yaw rate about +Z (positive turning right). Files written before the
//! yaw-rate column existed (no last column) are read with a yaw rate of 0.

use super::SimError;
use crate::head::protocol::MAX_BEAMS;
use std::io::{BufRead, Write};

/// What was simulated for one record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Sequence number of the record.
    pub sequence: u64,
    /// Block timestamp, seconds.
    pub t_s: f64,
    /// Body velocity (vx, vy, vz), m/s.
    pub v_mps: [f64; 3],
    /// Pitch (bump) β, degrees.
    pub pitch_deg: f64,
    /// Roll (shake) φ, degrees.
    pub roll_deg: f64,
    /// Yaw rate about +Z, deg/s (positive turning right).
    pub yaw_rate_dps: f64,
    /// Number of beams used in the arrays below.
    pub beams: usize,
    /// True signed Doppler per beam, Hz (first `beams` entries).
    pub doppler_hz: [f64; MAX_BEAMS],
    /// Whether each beam carries signal (false during a dropout).
    pub signal: [bool; MAX_BEAMS],
}

impl Truth {
    /// True Doppler of the beams.
    pub fn doppler(&self) -> &[f64] {
        &self.doppler_hz[..self.beams]
    }

    /// Signal presence of the beams.
    pub fn signal(&self) -> &[bool] {
        &self.signal[..self.beams]
    }
}

/// The truth CSV header for `beams` beams.
pub(crate) fn header_line(beams: usize) -> String {
    let mut s = String::from("seq,t_s,vx_mps,vy_mps,vz_mps,pitch_deg,roll_deg");
    for i in 1..=beams {
        s.push_str(&format!(",f{i}_hz"));
    }
    for i in 1..=beams {
        s.push_str(&format!(",signal{i}"));
    }
    s.push_str(",yaw_rate_dps");
    s
}

/// Write the header line.
pub fn write_header<W: Write>(w: &mut W, beams: usize) -> std::io::Result<()> {
    writeln!(w, "{}", header_line(beams))
}

/// Write one truth row.
pub fn write_row<W: Write>(w: &mut W, t: &Truth) -> std::io::Result<()> {
    write!(
        w,
        "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
        t.sequence, t.t_s, t.v_mps[0], t.v_mps[1], t.v_mps[2], t.pitch_deg, t.roll_deg
    )?;
    for f in t.doppler() {
        write!(w, ",{f:.3}")?;
    }
    for s in t.signal() {
        write!(w, ",{}", u8::from(*s))?;
    }
    writeln!(w, ",{:.9}", t.yaw_rate_dps)
}

/// Read a whole truth CSV (as written by [`write_row`]).
pub fn read_all<R: BufRead>(r: R) -> Result<Vec<Truth>, SimError> {
    let err = |line: usize, why: String| SimError::TruthCsv { line, why };
    let mut lines = r.lines();
    let header = match lines.next() {
        Some(h) => h.map_err(|e| err(1, e.to_string()))?,
        None => return Err(err(1, "empty file".into())),
    };
    let cols = header.trim_end().split(',').count();
    // 7 + 2·beams columns, plus yaw_rate_dps in files of this version (8 + 2·beams: even).
    let has_yaw = cols % 2 == 0;
    let per_beam = cols.saturating_sub(7 + usize::from(has_yaw));
    if cols < 9 || per_beam / 2 > MAX_BEAMS {
        return Err(err(
            1,
            format!("header has {cols} columns, not 7 + 2·beams (+ yaw_rate_dps)"),
        ));
    }
    let beams = per_beam / 2;
    let expect = if has_yaw {
        header_line(beams)
    } else {
        header_line(beams).replace(",yaw_rate_dps", "")
    };
    if header.trim_end() != expect {
        return Err(err(1, format!("header is not {expect:?}")));
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let ln = i + 2;
        let line = line.map_err(|e| err(ln, e.to_string()))?;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.trim_end().split(',').collect();
        if f.len() != cols {
            return Err(err(ln, format!("{} fields, header has {cols}", f.len())));
        }
        let num = |j: usize| -> Result<f64, SimError> {
            f[j].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        ln,
                        format!("column {}: {:?} is not a finite number", j + 1, f[j]),
                    )
                })
        };
        let mut t = Truth {
            sequence: f[0]
                .parse()
                .map_err(|_| err(ln, format!("column 1: {:?} is not a sequence number", f[0])))?,
            t_s: num(1)?,
            v_mps: [num(2)?, num(3)?, num(4)?],
            pitch_deg: num(5)?,
            roll_deg: num(6)?,
            yaw_rate_dps: if has_yaw { num(7 + 2 * beams)? } else { 0.0 },
            beams,
            doppler_hz: [0.0; MAX_BEAMS],
            signal: [false; MAX_BEAMS],
        };
        for b in 0..beams {
            t.doppler_hz[b] = num(7 + b)?;
            t.signal[b] = match f[7 + beams + b] {
                "1" => true,
                "0" => false,
                s => {
                    return Err(err(
                        ln,
                        format!("column {}: {s:?} is not 0 or 1", 8 + beams + b),
                    ))
                }
            };
        }
        out.push(t);
    }
    Ok(out)
}
