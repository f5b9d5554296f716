//! `tldv export`: a candump log as files that measurement tools open.
//!
//! - [`Format::Mf4`]: ASAM MDF4 of the decoded signals, one channel group per message. Each
//!   record is one frame: a master channel `t` (s since the first frame of the log; the file
//!   header's start time is that frame's time), then one channel per DBC signal, named as in
//!   the DBC, holding the *raw* field value with the DBC unit and a linear conversion
//!   `factor · raw + offset`, so readers show physical values. A signal not on the frame's
//!   multiplexer page, or holding its not-available raw value (`VAL_ … "NA"`), has its
//!   invalidation bit set.
//! - [`Format::Mf4Bus`]: ASAM MDF4 bus logging: every frame of the log (known or not) in one
//!   group `CAN_DataFrame` with the members `CAN_DataFrame.BusChannel`, `.ID`, `.IDE`, `.DLC`,
//!   `.DataLength`, `.DataBytes`, `.Dir`, so a reader applies the DBC itself (asammdf:
//!   `extract_bus_logging`).
//! - [`Format::Csv`]: one row per decoded frame in log order: `t` (the log's Unix time in s,
//!   6 decimals, as `tldv dump` prints it), `message`, then one column per signal (named by the
//!   signal, or `Message.Signal` where two messages share a signal name) holding the value as
//!   `tldv dump` prints it; empty where the signal is not on the frame or not available.
//!
//! ```text
//! t,message,Velocity_CRC,Velocity_Counter,VxValid,…,Vx,Vy,Vz,…
//! 1700000000.000000,TLDV_Velocity,133,0,1,…,12.34,0.00,0.000,…
//! ```

pub(crate) mod mdf4;
pub mod sigmf;

use crate::bus::candump::LogRecord;
use crate::bus::Timestamp;
use crate::tools::decoded_log::{DecodedLog, MessageTable};
use crate::tools::dump::DecodedSignal;
use embedded_can::Frame as _;
use mdf4::{Channel, DataType, Group, Source};
use std::collections::HashMap;
use std::io::Write;
use std::str::FromStr;
use thiserror::Error;

/// Errors of the exporters.
#[derive(Debug, Error)]
pub enum ExportError {
    /// Writing the output failed.
    #[error("writing the export")]
    Write(#[source] std::io::Error),
    /// An unknown `--format`.
    #[error("unknown export format {0:?}: expected mf4, csv, mf4-bus or sigmf (of a recording)")]
    Format(String),
    /// The log has no frame at all (bus logging).
    #[error("the log holds no frame")]
    Empty,
}

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Decoded signals as MDF4.
    Mf4,
    /// Decoded signals as CSV.
    Csv,
    /// Raw frames as MDF4 CAN bus logging.
    Mf4Bus,
}

impl FromStr for Format {
    type Err = ExportError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mf4" => Ok(Self::Mf4),
            "csv" => Ok(Self::Csv),
            "mf4-bus" => Ok(Self::Mf4Bus),
            other => Err(ExportError::Format(other.to_string())),
        }
    }
}

fn unix_ns(t: Timestamp) -> u64 {
    t.secs
        .saturating_mul(1_000_000_000)
        .saturating_add(u64::from(t.micros) * 1000)
}

/// Bytes of the integer container holding a `len`-bit raw field: 1, 2, 4 or 8.
fn container_bytes(len: u32) -> u32 {
    match len {
        0..=8 => 1,
        9..=16 => 2,
        17..=32 => 4,
        _ => 8,
    }
}

fn message_group(t: &MessageTable) -> Group {
    let mut time = Channel::new("t", DataType::FloatLe, 0, 8);
    time.master = true;
    time.unit = "s".into();
    let mut channels = vec![time];
    let mut offset = 8u32;
    for (i, s) in t.plan.signals.iter().enumerate() {
        let bytes = container_bytes(s.len);
        let ty = if s.signed {
            DataType::IntLe
        } else {
            DataType::UintLe
        };
        let mut ch = Channel::new(&s.name, ty, offset, bytes);
        ch.unit = s.unit.clone();
        ch.linear = (s.factor != 1.0 || s.offset != 0.0).then_some((s.factor, s.offset));
        ch.inval_bit = Some(i as u32);
        channels.push(ch);
        offset += bytes;
    }
    let inval_bytes = (t.plan.signals.len() as u32).div_ceil(8);
    let mut records = Vec::with_capacity((offset + inval_bytes) as usize * t.len());
    for row in 0..t.len() {
        records.extend_from_slice(&t.t[row].to_le_bytes());
        let mut inval = vec![0u8; inval_bytes as usize];
        for (i, s) in t.plan.signals.iter().enumerate() {
            let bytes = container_bytes(s.len) as usize;
            let raw = t.raw[i][row];
            if raw.is_none() || raw == s.na_raw {
                inval[i / 8] |= 1 << (i % 8);
            }
            // Signed fields are stored sign-extended to the container, as two's complement.
            let v = raw.map_or(0, |r| s.raw_value(r) as u64);
            records.extend_from_slice(&v.to_le_bytes()[..bytes]);
        }
        records.extend_from_slice(&inval);
    }
    Group {
        name: t.plan.name.clone(),
        source: Source::Tool,
        bus_event: false,
        channels,
        data_bytes: offset,
        inval_bytes,
        records,
    }
}

/// Write the decoded signals as MDF4 (see the module doc).
pub fn write_mf4(log: &DecodedLog, out: &mut impl Write) -> Result<(), ExportError> {
    let groups: Vec<Group> = log.tables.iter().map(message_group).collect();
    mdf4::write(out, unix_ns(log.start), &groups).map_err(ExportError::Write)
}

/// CAN FD DLC code of a payload length.
fn dlc_code(len: usize) -> u8 {
    match len {
        0..=8 => len as u8,
        9..=12 => 9,
        13..=16 => 10,
        17..=20 => 11,
        21..=24 => 12,
        25..=32 => 13,
        33..=48 => 14,
        _ => 15,
    }
}

/// Write every frame as MDF4 CAN bus logging (see the module doc).
pub fn write_mf4_bus(records: &[LogRecord], out: &mut impl Write) -> Result<(), ExportError> {
    let first = records.first().ok_or(ExportError::Empty)?;
    let width = records
        .iter()
        .map(|r| r.frame.len())
        .max()
        .unwrap_or(8)
        .max(8) as u32;
    let member = |name: &str, ty, at, bytes| Channel::new(name, ty, at, bytes);
    let mut frame = Channel::new("CAN_DataFrame", DataType::ByteArray, 0, 9 + width);
    frame.bus_event = true;
    frame.members = vec![
        member("CAN_DataFrame.BusChannel", DataType::UintLe, 0, 1),
        member("CAN_DataFrame.ID", DataType::UintLe, 1, 4),
        member("CAN_DataFrame.IDE", DataType::UintLe, 5, 1),
        member("CAN_DataFrame.DLC", DataType::UintLe, 6, 1),
        member("CAN_DataFrame.DataLength", DataType::UintLe, 7, 1),
        member("CAN_DataFrame.DataBytes", DataType::ByteArray, 8, width),
        member("CAN_DataFrame.Dir", DataType::UintLe, 8 + width, 1),
    ];
    let mut time = Channel::new("t", DataType::FloatLe, 9 + width, 8);
    time.master = true;
    time.unit = "s".into();
    let size = 17 + width as usize;
    let mut bytes = Vec::with_capacity(size * records.len());
    // Interfaces numbered 1, 2, … in order of appearance (bus channel 0 means "any" to readers).
    let mut buses: HashMap<&str, u8> = HashMap::new();
    for r in records {
        let n = buses.len();
        let bus = *buses
            .entry(r.iface.as_str())
            .or_insert_with(|| u8::try_from(n + 1).unwrap_or(u8::MAX));
        let (id, ext) = r.frame.raw_id();
        let data = r.frame.data();
        bytes.push(bus);
        bytes.extend_from_slice(&id.to_le_bytes());
        bytes.push(u8::from(ext));
        bytes.push(dlc_code(data.len()));
        bytes.push(data.len() as u8);
        bytes.extend_from_slice(data);
        bytes.resize(bytes.len() + width as usize - data.len(), 0);
        bytes.push(1); // Dir: 1 = Tx (frames the gateway sent)
        let t = crate::tools::decoded_log::secs_since(first.t, r.t);
        bytes.extend_from_slice(&t.to_le_bytes());
    }
    let group = Group {
        name: "CAN1".into(),
        source: Source::CanBus,
        bus_event: true,
        channels: vec![frame, time],
        data_bytes: size as u32,
        inval_bytes: 0,
        records: bytes,
    };
    mdf4::write(out, unix_ns(first.t), &[group]).map_err(ExportError::Write)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Write the decoded signals as CSV (see the module doc).
pub fn write_csv(log: &DecodedLog, out: &mut impl Write) -> Result<(), ExportError> {
    let mut count: HashMap<&str, usize> = HashMap::new();
    for t in &log.tables {
        for s in &t.plan.signals {
            *count.entry(s.name.as_str()).or_default() += 1;
        }
    }
    // Column of each (table, signal).
    let mut header = vec!["t".to_string(), "message".to_string()];
    let mut col: Vec<Vec<usize>> = Vec::new();
    for t in &log.tables {
        let mut c = Vec::new();
        for s in &t.plan.signals {
            c.push(header.len());
            header.push(if count[s.name.as_str()] > 1 {
                format!("{}.{}", t.plan.name, s.name)
            } else {
                s.name.clone()
            });
        }
        col.push(c);
    }
    let w = |out: &mut dyn Write, line: &str| writeln!(out, "{line}").map_err(ExportError::Write);
    w(
        out,
        &header
            .iter()
            .map(|h| csv_field(h))
            .collect::<Vec<_>>()
            .join(","),
    )?;
    let mut row = vec![String::new(); header.len()];
    for &(ti, r) in &log.order {
        let t = &log.tables[ti];
        row.iter_mut().for_each(String::clear);
        row[0] = t.at[r].to_string();
        row[1] = csv_field(&t.plan.name);
        for (si, s) in t.plan.signals.iter().enumerate() {
            if let Some(raw) = t.raw[si][r] {
                let d = DecodedSignal {
                    plan: s,
                    index: si,
                    raw,
                };
                if d.value().is_some() {
                    row[col[ti][si]] = d.value_text();
                }
            }
        }
        w(out, &row.join(","))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::candump::parse_line;
    use crate::codec::Database;
    use crate::signals::DEFAULT_DBC;

    #[test]
    fn formats_and_empty_input_are_errors_not_files() {
        assert_eq!("mf4-bus".parse::<Format>().unwrap(), Format::Mf4Bus);
        let e = "mdf".parse::<Format>().unwrap_err();
        assert!(e
            .to_string()
            .contains("expected mf4, csv, mf4-bus or sigmf"));
        let mut out = Vec::new();
        assert!(matches!(
            write_mf4_bus(&[], &mut out),
            Err(ExportError::Empty)
        ));
        assert!(out.is_empty());
    }

    #[test]
    fn containers_dlc_and_csv_quoting() {
        assert_eq!(
            [1, 8, 9, 16, 17, 32, 33, 64].map(container_bytes),
            [1, 1, 2, 2, 4, 4, 8, 8]
        );
        assert_eq!(
            [8, 12, 16, 20, 24, 32, 48, 64].map(dlc_code),
            [8, 9, 10, 11, 12, 13, 14, 15]
        );
        assert_eq!(csv_field("a,b\"c"), "\"a,b\"\"c\"");
        assert_eq!(csv_field("Vx"), "Vx");
    }

    #[test]
    fn csv_of_the_doc_sample() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let r = parse_line("(1700000000.000000) vcan0 300#8510D20400000000", 1).unwrap();
        let log = DecodedLog::from_records(&[r], db).unwrap();
        let mut out = Vec::new();
        write_csv(&log, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "t,message,Velocity_CRC,Velocity_Counter,VxValid,VyValid,VzValid,VzAssumed,Vx,Vy,Vz"
        );
        assert_eq!(
            lines.next().unwrap(),
            "1700000000.000000,TLDV_Velocity,133,0,1,0,0,0,12.34,0.00,0.000"
        );
    }
}
