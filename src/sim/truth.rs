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
//!
//! A head of a `[[heads]]` scenario (each has a mounting) adds
//! `vx_point_mps,vy_point_mps,vz_point_mps`: the true velocity of the head's point in vehicle
//! axes, `v + ω × r` ([`Truth::point_v_mps`]). A single-head scenario's truth is unchanged
//! (with a `[mounting]`, too); files without the columns read with `None`.
//!
//! The body's truth of a multi-head scenario (`P.body.csv` beside `P.<head>.tldvrec`,
//! [`write_body`]) is one row per block of the scenario's block rate (`t_s = k /
//! block_rate_hz`, body time, the grid every head's blocks sit on, cut or not): the vehicle
//! origin's velocity in vehicle axes and the yaw rate.
//!
//! ```text
//! t_s,vx_mps,vy_mps,vz_mps,yaw_rate_dps
//! 0.000000000,20.000000000,0.000000000,0.000000000,0.000000000
//! ```

use super::scenario::Scenario;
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
    /// The true velocity of the head's point in vehicle axes, `v + ω × r`, m/s, for a head
    /// of `[[heads]]` ([`crate::sim::Scenario::for_head`]); `None` for a single-head
    /// scenario (its truth as before heads existed).
    pub point_v_mps: Option<[f64; 3]>,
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

/// The columns a head with a mounting appends.
const POINT_COLUMNS: &str = ",vx_point_mps,vy_point_mps,vz_point_mps";

/// Write the header line (no point-velocity columns).
pub fn write_header<W: Write>(w: &mut W, beams: usize) -> std::io::Result<()> {
    writeln!(w, "{}", header_line(beams))
}

/// Write the header line, with the point-velocity columns when `point` (the head has a
/// mounting, so its rows carry [`Truth::point_v_mps`]).
pub fn write_header_with<W: Write>(w: &mut W, beams: usize, point: bool) -> std::io::Result<()> {
    if point {
        writeln!(w, "{}{POINT_COLUMNS}", header_line(beams))
    } else {
        write_header(w, beams)
    }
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
    write!(w, ",{:.9}", t.yaw_rate_dps)?;
    if let Some(p) = t.point_v_mps {
        write!(w, ",{:.9},{:.9},{:.9}", p[0], p[1], p[2])?;
    }
    writeln!(w)
}

/// Read a whole truth CSV (as written by [`write_row`]).
pub fn read_all<R: BufRead>(r: R) -> Result<Vec<Truth>, SimError> {
    let err = |line: usize, why: String| SimError::TruthCsv { line, why };
    let mut lines = r.lines();
    let header = match lines.next() {
        Some(h) => h.map_err(|e| err(1, e.to_string()))?,
        None => return Err(err(1, "empty file".into())),
    };
    let (header, point) = match header.trim_end().strip_suffix(POINT_COLUMNS) {
        Some(h) => (h.to_string(), true),
        None => (header, false),
    };
    let extra = if point { 3 } else { 0 };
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
        if f.len() != cols + extra {
            return Err(err(
                ln,
                format!("{} fields, header has {}", f.len(), cols + extra),
            ));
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
            point_v_mps: if point {
                Some([num(cols)?, num(cols + 1)?, num(cols + 2)?])
            } else {
                None
            },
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

/// The body truth CSV's header.
pub const BODY_HEADER: &str = "t_s,vx_mps,vy_mps,vz_mps,yaw_rate_dps";

/// One row of the body truth: the vehicle origin at one instant of body time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyTruth {
    /// Body time, seconds.
    pub t_s: f64,
    /// Velocity of the vehicle origin (vx, vy, vz) in vehicle axes, m/s.
    pub v_mps: [f64; 3],
    /// Yaw rate about +Z, deg/s (positive turning right).
    pub yaw_rate_dps: f64,
}

/// Write the body truth of `scenario` for its first `blocks` blocks: the header and one row
/// per block at `t_s = k / block_rate_hz`.
pub fn write_body<W: Write>(w: &mut W, scenario: &Scenario, blocks: u64) -> Result<(), SimError> {
    let profile = scenario.profile()?;
    let io = |e: std::io::Error| SimError::TruthCsv {
        line: 0,
        why: format!("writing the body truth: {e}"),
    };
    writeln!(w, "{BODY_HEADER}").map_err(io)?;
    for k in 0..blocks {
        let t_s = k as f64 / scenario.block_rate_hz;
        let m = profile.at(t_s);
        writeln!(
            w,
            "{t_s:.9},{:.9},{:.9},{:.9},{:.9}",
            m.v.x, m.v.y, m.v.z, m.yaw_rate_dps
        )
        .map_err(io)?;
    }
    Ok(())
}

/// Read a whole body truth CSV (as written by [`write_body`]).
pub fn read_body<R: BufRead>(r: R) -> Result<Vec<BodyTruth>, SimError> {
    let err = |line: usize, why: String| SimError::TruthCsv { line, why };
    let mut lines = r.lines();
    match lines.next() {
        Some(Ok(h)) if h.trim_end() == BODY_HEADER => {}
        Some(Err(e)) => return Err(err(1, e.to_string())),
        _ => return Err(err(1, format!("header is not {BODY_HEADER:?}"))),
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let ln = i + 2;
        let line = line.map_err(|e| err(ln, e.to_string()))?;
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .trim_end()
            .split(',')
            .map(|f| f.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| err(ln, "a field is not a finite number".into()))?;
        let [t_s, vx, vy, vz, yaw] = v[..] else {
            return Err(err(ln, format!("{} fields, header has 5", v.len())));
        };
        out.push(BodyTruth {
            t_s,
            v_mps: [vx, vy, vz],
            yaw_rate_dps: yaw,
        });
    }
    Ok(out)
}
