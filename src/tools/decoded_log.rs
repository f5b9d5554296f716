//! A candump log decoded with a DBC into per-message columns: what `tldv plot` and
//! `tldv export` work from.
//!
//! Every frame of a known message that decodes (see [`crate::tools::dump::Dumper`]) becomes one row of
//! its message's table: the time in seconds since the first frame of the log, the multiplexer
//! value, and per DBC signal the raw field value, or nothing when the signal is not on the
//! frame's multiplexer page. Unknown IDs and frames that do not decode (short, unknown page)
//! are counted, not tabled. The log
//!
//! ```text
//! (1700000000.000000) vcan0 300#8510D20400000000
//! (1700000000.010000) vcan0 300#86A3D20400000001
//! ```
//!
//! gives one table `TLDV_Velocity` with two rows at 0.00 s and 0.01 s, `Vx` = 12.34 m/s in both.
//!
//! Validity flags pair with the values they vouch for by name ([`validity_flag`]): a 1-bit
//! signal `PValid` or `P_Valid` covers the other signals of its message whose name starts with
//! `P` (`VxValid` → `Vx`, `SlipValid` → `SlipAngle`, `Doppler1_Valid` → `Doppler1_Freq`,
//! `RefValid` → `RefSlipAngle`), so new messages that follow the convention need no code.

use crate::bus::candump::{CandumpReader, LogRecord};
use crate::bus::{BusError, Timestamp};
use crate::codec::{Database, MessagePlan, SignalPlan};
use crate::tools::dump::Dumper;
use embedded_can::Frame as _;
use std::io::BufRead;
use thiserror::Error;

/// Errors while reading a log.
#[derive(Debug, Error)]
pub enum DecodedLogError {
    /// A line of the log is not a candump line, or the log could not be read.
    #[error("reading the candump log")]
    Read(#[source] BusError),
    /// The log holds no frame of any message of the DBC.
    #[error("the log has no frame of any message in the DBC ({frames} frames read)")]
    NoKnownFrames {
        /// Frames read.
        frames: u64,
    },
}

/// One message's frames as columns.
#[derive(Debug, Clone)]
pub struct MessageTable {
    /// The message as compiled from the DBC.
    pub plan: MessagePlan,
    /// Time of each row, seconds since the first frame of the log.
    pub t: Vec<f64>,
    /// Log timestamp of each row.
    pub at: Vec<Timestamp>,
    /// Multiplexer value of each row (`None` for a message without multiplexor).
    pub mux: Vec<Option<u64>>,
    /// Per signal of `plan.signals` (same order), per row: the raw value, `None` when the
    /// signal is not on the row's page.
    pub raw: Vec<Vec<Option<u64>>>,
    /// Index into [`DecodedLog::order`] of each row (its position in the log).
    pub seq: Vec<usize>,
}

impl MessageTable {
    fn new(plan: &MessagePlan) -> Self {
        Self {
            raw: vec![Vec::new(); plan.signals.len()],
            plan: plan.clone(),
            t: Vec::new(),
            at: Vec::new(),
            mux: Vec::new(),
            seq: Vec::new(),
        }
    }

    /// Number of rows (frames).
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True when no frame was tabled.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The physical value of signal `sig` in row `row`: `None` when the signal is not on the
    /// row's page or holds its not-available raw value.
    pub fn value(&self, sig: usize, row: usize) -> Option<f64> {
        let p = &self.plan.signals[sig];
        let raw = self.raw[sig][row]?;
        (p.na_raw != Some(raw)).then(|| p.phys_from_raw(raw))
    }

    /// Whether row `row` of signal `sig` is vouched for by its validity flag: `Some(false)`
    /// when the flag is on the frame and 0, `None` when the signal has no flag (or the flag is
    /// not on the row's page).
    pub(crate) fn flagged_valid(&self, sig: usize, row: usize) -> Option<bool> {
        let flag = validity_flag(&self.plan, sig)?;
        self.raw[flag][row].map(|r| r != 0)
    }
}

/// A whole log decoded.
#[derive(Debug, Clone)]
pub struct DecodedLog {
    /// Time of the first frame of the log (the zero of every table's `t`).
    pub start: Timestamp,
    /// Tables in order of first appearance.
    pub tables: Vec<MessageTable>,
    /// Each tabled frame in log order: `(table index, row)`.
    pub order: Vec<(usize, usize)>,
    /// Frames read.
    pub frames: u64,
    /// Frames whose ID is not in the DBC.
    pub unknown: u64,
    /// Frames of a known message that did not decode (short frame, unknown page, remote).
    pub undecodable: u64,
}

/// Seconds from `a` to `b` (negative when `b` is earlier), exact to the microsecond.
pub(crate) fn secs_since(a: Timestamp, b: Timestamp) -> f64 {
    let us = |t: Timestamp| i128::from(t.secs) * 1_000_000 + i128::from(t.micros);
    (us(b) - us(a)) as f64 / 1e6
}

impl DecodedLog {
    /// Decode the candump log read from `input` with `db`.
    pub fn read(input: impl BufRead, db: Database) -> Result<Self, DecodedLogError> {
        let mut b = Builder::new(db);
        for rec in CandumpReader::new(input) {
            b.push(&rec.map_err(DecodedLogError::Read)?);
        }
        b.finish()
    }

    /// Decode records already parsed.
    pub fn from_records<'a>(
        records: impl IntoIterator<Item = &'a LogRecord>,
        db: Database,
    ) -> Result<Self, DecodedLogError> {
        let mut b = Builder::new(db);
        for rec in records {
            b.push(rec);
        }
        b.finish()
    }

    /// The table of the message named `name`.
    pub fn table(&self, name: &str) -> Option<&MessageTable> {
        self.tables.iter().find(|t| t.plan.name == name)
    }

    /// Find a signal by name: `(table index, signal index)` of the first message that has it.
    pub(crate) fn find_signal(&self, name: &str) -> Option<(usize, usize)> {
        self.tables.iter().enumerate().find_map(|(i, t)| {
            t.plan
                .signal_index(name)
                .map(|s| (i, s))
                .filter(|_| !t.is_empty())
        })
    }

    /// Time of the last tabled frame, s since [`DecodedLog::start`].
    pub fn duration(&self) -> f64 {
        self.order
            .last()
            .map_or(0.0, |&(ti, row)| self.tables[ti].t[row])
    }
}

struct Builder {
    dumper: Dumper,
    log: DecodedLog,
}

impl Builder {
    fn new(db: Database) -> Self {
        Self {
            dumper: Dumper::new(db),
            log: DecodedLog {
                start: Timestamp::default(),
                tables: Vec::new(),
                order: Vec::new(),
                frames: 0,
                unknown: 0,
                undecodable: 0,
            },
        }
    }

    fn push(&mut self, rec: &LogRecord) {
        let log = &mut self.log;
        if log.frames == 0 {
            log.start = rec.t;
        }
        log.frames += 1;
        let r = self.dumper.process(rec);
        let Some(m) = r.msg else {
            log.unknown += 1;
            return;
        };
        if r.error.is_some() {
            log.undecodable += 1;
            return;
        }
        let ti = match log.tables.iter().position(|t| t.plan.name == m.name) {
            Some(i) => i,
            None => {
                log.tables.push(MessageTable::new(m));
                log.tables.len() - 1
            }
        };
        let table = &mut log.tables[ti];
        let row = table.t.len();
        table.t.push(secs_since(log.start, rec.t));
        table.at.push(rec.t);
        table.mux.push(m.mux_value(rec.frame.data()));
        for col in &mut table.raw {
            col.push(None);
        }
        for d in &r.signals {
            if let Some(si) = table.plan.signal_index(&d.plan.name) {
                table.raw[si][row] = Some(d.raw);
            }
        }
        table.seq.push(log.order.len());
        log.order.push((ti, row));
    }

    fn finish(self) -> Result<DecodedLog, DecodedLogError> {
        if self.log.order.is_empty() {
            return Err(DecodedLogError::NoKnownFrames {
                frames: self.log.frames,
            });
        }
        Ok(self.log)
    }
}

/// The index of the validity flag covering signal `sig` of `m` (see the module doc).
pub fn validity_flag(m: &MessagePlan, sig: usize) -> Option<usize> {
    let name = &m.signals[sig].name;
    m.signals.iter().position(|f| {
        f.len == 1
            && f.name != *name
            && flag_prefix(f).is_some_and(|p| !p.is_empty() && name.starts_with(p))
    })
}

/// `P` of a flag named `PValid` or `P_Valid`.
fn flag_prefix(f: &SignalPlan) -> Option<&str> {
    f.name
        .strip_suffix("_Valid")
        .or_else(|| f.name.strip_suffix("Valid"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::DEFAULT_DBC;

    fn db() -> Database {
        Database::from_dbc_str(DEFAULT_DBC).unwrap()
    }

    #[test]
    fn module_doc_sample() {
        let text = "(1700000000.000000) vcan0 300#8510D20400000000\n\
                    (1700000000.010000) vcan0 300#86A3D20400000001\n\
                    (1700000000.020000) vcan0 123#00\n";
        let log = DecodedLog::read(text.as_bytes(), db()).unwrap();
        assert_eq!((log.frames, log.unknown, log.undecodable), (3, 1, 0));
        let t = log.table("TLDV_Velocity").unwrap();
        assert_eq!(t.t, vec![0.0, 0.01]);
        let vx = t.plan.signal_index("Vx").unwrap();
        // Raw 1234 × 0.01: the same f64 product on both sides, so within 1e-12.
        assert!((t.value(vx, 1).unwrap() - 12.34).abs() < 1e-12);
        assert_eq!(t.flagged_valid(vx, 0), Some(true));
        let vy = t.plan.signal_index("Vy").unwrap();
        assert_eq!(t.flagged_valid(vy, 0), Some(false));
        assert_eq!(log.order, vec![(0, 0), (0, 1)]);
    }

    #[test]
    fn multiplexed_rows_hold_only_their_page() {
        // TLDV_Quality page 0 (SNR) then page 1 (sigma): Beam1Snr only in row 0.
        let d = db();
        let m = d.message_by_name("TLDV_Quality").unwrap();
        let mut recs = Vec::new();
        for (i, page) in [0.0, 1.0].into_iter().enumerate() {
            let mut f = m.new_frame();
            let data = f.data_mut();
            m.signals[m.multiplexor.unwrap()]
                .encode(data, page)
                .unwrap();
            m.protect(data, i as u8);
            recs.push(LogRecord {
                t: Timestamp {
                    secs: 1,
                    micros: 100_000 * i as u32,
                },
                iface: crate::bus::candump::IfaceName::new("vcan0").unwrap(),
                frame: f,
            });
        }
        let log = DecodedLog::from_records(&recs, d.clone()).unwrap();
        let t = log.table("TLDV_Quality").unwrap();
        let snr = t.plan.signal_index("Beam1Snr").unwrap();
        let sigma = t.plan.signal_index("SigmaVx").unwrap();
        assert!(t.raw[snr][0].is_some() && t.raw[snr][1].is_none());
        assert!(t.raw[sigma][0].is_none() && t.raw[sigma][1].is_some());
        assert_eq!(t.mux, vec![Some(0), Some(1)]);
    }

    #[test]
    fn empty_or_foreign_log_is_an_error() {
        let e = DecodedLog::read("(1.000000) vcan0 123#00\n".as_bytes(), db()).unwrap_err();
        assert!(e.to_string().contains("1 frames read"), "{e}");
        let e = DecodedLog::read("garbage\n".as_bytes(), db()).unwrap_err();
        assert!(matches!(e, DecodedLogError::Read(_)));
    }

    #[test]
    fn validity_flags_pair_by_name() {
        let d = db();
        let pairs = |msg: &str| {
            let m = d.message_by_name(msg).unwrap();
            (0..m.signals.len())
                .filter_map(|s| {
                    validity_flag(m, s)
                        .map(|f| (m.signals[s].name.clone(), m.signals[f].name.clone()))
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(
            pairs("TLDV_Angles"),
            [
                ("SlipAngle", "SlipValid"),
                ("PitchAngle", "PitchValid"),
                ("Speed", "SpeedValid")
            ]
            .map(|(a, b)| (a.to_string(), b.to_string()))
        );
        assert!(pairs("TLDV_Doppler").contains(&("Doppler2_Snr".into(), "Doppler2_Valid".into())));
        assert!(pairs("TLDV_Distance").is_empty());
    }
}
