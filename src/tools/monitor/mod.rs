//! `tldv monitor`: the live view of a bus, as state ([`MonitorState`], fed frame by frame on a
//! reader thread) and its rendering ([`view`], ratatui, drawn at most 20 times a second).
//!
//! One row per message ID seen: the latest value of every decoded signal with its unit
//! (signals of all multiplexer pages are kept, each with its latest value), the frame rate
//! over the last second of the stream's clock, the age of the newest frame, the E2E state
//! (last verdict, CRC errors and counter jumps counted) and the cycle-time violations counted
//! (gap above 1.5× or below 0.5× `GenMsgCycleTime`, as `tldv dump` flags them). A value is
//! marked invalid (`!`) when it is the NA raw value or its validity flag is 0 (see
//! [`crate::tools::decoded_log::validity_flag`]). IDs not in the DBC get a row with their raw data.
//!
//! [`head`] is the laser-head view of `tldv monitor --head`.

pub mod head;
pub mod view;

use crate::bus::candump::LogRecord;
use crate::bus::Timestamp;
use crate::codec::Database;
use crate::tools::decoded_log::validity_flag;
use crate::tools::dump::{Dumper, E2eVerdict};
use embedded_can::Frame as _;
use std::collections::{HashMap, VecDeque};

/// The latest value of one signal.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalCell {
    /// Signal name.
    pub name: String,
    /// Value as `tldv dump` prints it (`NA` for not available), with the unit.
    pub text: String,
    /// Invalid: the NA raw value, or the validity flag is 0.
    pub invalid: bool,
}

/// One message's row.
#[derive(Debug, Clone)]
pub struct MessageRow {
    /// Message name (`<unknown>` for an ID not in the DBC).
    pub name: String,
    /// CAN ID.
    pub id: u32,
    /// Extended (29-bit) ID.
    pub extended: bool,
    /// Latest values, in DBC order of first appearance.
    pub signals: Vec<SignalCell>,
    /// Frames seen.
    pub count: u64,
    /// Time of the newest frame.
    pub last: Timestamp,
    /// Frame times within the last second (µs), for the rate.
    recent: VecDeque<i128>,
    /// Last E2E verdict (`None`: no E2E on this message).
    pub e2e: Option<&'static str>,
    /// Frames with a wrong CRC.
    pub crc_errors: u64,
    /// Frames with an unexpected alive counter.
    pub counter_jumps: u64,
    /// Cycle-time violations.
    pub cycle_violations: u64,
    /// Why the latest frame could not be decoded.
    pub error: Option<String>,
    /// Raw data of the latest frame (hex), for unknown IDs.
    pub data: String,
}

impl MessageRow {
    /// Frames per second over the last second before `now`.
    pub fn rate(&self, now: Timestamp) -> f64 {
        let now = micros(now);
        self.recent
            .iter()
            .filter(|&&t| now - t <= 1_000_000)
            .count() as f64
    }
}

fn micros(t: Timestamp) -> i128 {
    i128::from(t.secs) * 1_000_000 + i128::from(t.micros)
}

/// Rows (distinct CAN IDs) the monitor keeps; frames of further IDs are only counted
/// ([`MonitorState::untracked`]), so a stream of random IDs cannot grow it without end.
pub const MAX_ROWS: usize = 4096;

/// Frame times a row keeps for its rate (a second's worth; more only when many frames
/// share a time stamp): the rate shown saturates here instead of memory growing.
pub const MAX_RECENT: usize = 65_536;

/// Everything the monitor shows.
#[derive(Debug)]
pub struct MonitorState {
    dumper: Dumper,
    /// Rows in order of first appearance.
    pub rows: Vec<MessageRow>,
    index: HashMap<(u32, bool), usize>,
    /// Frames processed.
    pub frames: u64,
    /// Input lines that were not candump lines.
    pub bad_lines: u64,
    /// Frames of IDs beyond the first [`MAX_ROWS`] (not shown).
    pub untracked: u64,
    /// The last such line's error.
    pub last_error: Option<String>,
    /// Time of the newest frame (the stream's clock).
    pub newest: Timestamp,
    /// The input ended.
    pub eof: bool,
}

impl MonitorState {
    /// An empty monitor decoding with `db`.
    pub fn new(db: Database) -> Self {
        Self {
            dumper: Dumper::new(db),
            rows: Vec::new(),
            index: HashMap::new(),
            frames: 0,
            bad_lines: 0,
            untracked: 0,
            last_error: None,
            newest: Timestamp::default(),
            eof: false,
        }
    }

    /// Take one frame.
    pub fn process(&mut self, rec: &LogRecord) {
        self.frames += 1;
        self.newest = self.newest.max(rec.t);
        let r = self.dumper.process(rec);
        let key = rec.frame.raw_id();
        if self.rows.len() >= MAX_ROWS && !self.index.contains_key(&key) {
            self.untracked += 1;
            return;
        }
        let i = *self.index.entry(key).or_insert_with(|| {
            self.rows.push(MessageRow {
                name: r.msg.map_or("<unknown>".into(), |m| m.name.clone()),
                id: key.0,
                extended: key.1,
                signals: Vec::new(),
                count: 0,
                last: rec.t,
                recent: VecDeque::new(),
                e2e: None,
                crc_errors: 0,
                counter_jumps: 0,
                cycle_violations: 0,
                error: None,
                data: String::new(),
            });
            self.rows.len() - 1
        });
        let row = &mut self.rows[i];
        row.count += 1;
        row.last = rec.t;
        let now = micros(rec.t);
        row.recent.push_back(now);
        while row.recent.front().is_some_and(|&t| now - t > 1_000_000)
            || row.recent.len() > MAX_RECENT
        {
            row.recent.pop_front();
        }
        row.data = rec
            .frame
            .data()
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect();
        row.error = r.error.clone();
        if let Some(v) = &r.e2e {
            row.e2e = Some(v.as_str());
            match v {
                E2eVerdict::CrcError => row.crc_errors += 1,
                E2eVerdict::CounterJump(_) => row.counter_jumps += 1,
                E2eVerdict::Ok => {}
            }
        }
        if r.cycle.is_some() {
            row.cycle_violations += 1;
        }
        let Some(m) = r.msg else { return };
        for d in &r.signals {
            let flag_zero = m
                .signal_index(&d.plan.name)
                .and_then(|si| validity_flag(m, si))
                .and_then(|fi| r.signals.iter().find(|x| x.plan.name == m.signals[fi].name))
                .is_some_and(|f| f.raw == 0);
            let mut text = d.value_text();
            if d.value().is_some() && !d.plan.unit.is_empty() {
                text.push(' ');
                text.push_str(&d.plan.unit);
            }
            let cell = SignalCell {
                name: d.plan.name.clone(),
                text,
                invalid: d.value().is_none() || flag_zero,
            };
            match row.signals.iter_mut().find(|c| c.name == cell.name) {
                Some(c) => *c = cell,
                None => row.signals.push(cell),
            }
        }
    }

    /// Note an input line that could not be parsed.
    pub fn bad_line(&mut self, why: String) {
        self.bad_lines += 1;
        self.last_error = Some(why);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::candump::parse_line;
    use crate::signals::DEFAULT_DBC;

    /// A stream of frames that all share one time stamp, and one of ever new IDs: memory
    /// stays at the caps (it grew by every frame), the rest is counted.
    #[test]
    fn rows_and_rates_are_bounded() {
        let mut m = MonitorState::new(Database::from_dbc_str(DEFAULT_DBC).unwrap());
        let rec = parse_line("(1700000000.000000) vcan0 123#00", 1).unwrap();
        for _ in 0..MAX_RECENT + 1000 {
            m.process(&rec);
        }
        assert_eq!(m.rows[0].recent.len(), MAX_RECENT);
        assert_eq!(m.rows[0].count, (MAX_RECENT + 1000) as u64);
        for id in 0..(MAX_ROWS as u32 + 100) {
            let line = format!("(1700000000.000000) vcan0 {:08X}#00", 0x1000 + id);
            m.process(&parse_line(&line, 1).unwrap());
        }
        assert_eq!(m.rows.len(), MAX_ROWS);
        assert_eq!(m.untracked, 101, "the first ID had a row already");
        assert!(view::status_line(&m, "stdin").contains("101 frames of further IDs"));
    }

    #[test]
    fn rows_count_rate_e2e_and_invalid_values() {
        let mut m = MonitorState::new(Database::from_dbc_str(DEFAULT_DBC).unwrap());
        for (k, line) in [
            "(1700000000.000000) vcan0 300#8510D20400000000",
            "(1700000000.010000) vcan0 300#8510D20400000000",
            "(1700000000.050000) vcan0 300#8510D20500000000",
            "(1700000000.060000) vcan0 123#DEADBEEF",
        ]
        .iter()
        .enumerate()
        {
            m.process(&parse_line(line, k + 1).unwrap());
        }
        assert_eq!(m.rows.len(), 2);
        let v = &m.rows[0];
        assert_eq!((v.name.as_str(), v.count), ("TLDV_Velocity", 3));
        // Frame 2 repeats counter 0; frame 3 has a bad CRC and comes 40 ms after (cycle 10 ms).
        assert_eq!(
            (v.crc_errors, v.counter_jumps, v.cycle_violations),
            (1, 1, 1)
        );
        assert_eq!(v.e2e, Some("crc_error"));
        let cell = |n: &str| v.signals.iter().find(|c| c.name == n).unwrap();
        // The CRC-error frame still decodes: raw 0x05D2 = 1490 × 0.01.
        assert_eq!(cell("Vx").text, "14.90 m/s");
        assert!(!cell("Vx").invalid && cell("Vy").invalid, "VyValid is 0");
        // Three frames within one second of the newest.
        assert_eq!(v.rate(m.newest), 3.0);
        // 1.005 s: the frame at 0.000 s is more than a second old.
        let later = Timestamp {
            secs: 1_700_000_001,
            micros: 5_000,
        };
        assert_eq!(v.rate(later), 2.0);
        assert_eq!(
            (m.rows[1].name.as_str(), m.rows[1].data.as_str()),
            ("<unknown>", "DEADBEEF")
        );
    }
}
