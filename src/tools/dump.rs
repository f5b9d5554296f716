//! The candump-style inspector behind `tldv dump`: decodes frames with one or more DBCs
//! (the first that has a frame's ID decodes it), checks E2E (CRC, alive-counter jumps) and
//! cycle times, and renders text or JSON lines. Each value is printed with the precision its
//! scale implies ([`decimals`]: scale 0.01 → 2 decimals, 9.53e-07 → 9, never beyond 17
//! significant digits), integers exactly, IEEE floats in their shortest exact form; a value
//! with a `VAL_` description shows it (text: `State=2 (degraded)`; JSON with
//! [`json_value_opts`]`(.., true)`: `"State":"degraded"`, as `cantools decode`). A
//! multiplexer value named in its value table but selecting no signal decodes the
//! multiplexer (and the unmultiplexed signals) alone.
//!
//! Text (one line per frame; unknown IDs are shown raw):
//!
//! ```text
//! (1700000000.000000) vcan0 300#8510D20400000000 TLDV_Velocity Velocity_CRC=133 Velocity_Counter=0 VxValid=1 VyValid=0 VzValid=0 VzAssumed=0 Vx=12.34 m/s Vy=0.00 m/s Vz=0.000 m/s [e2e ok]
//! (1700000000.030000) vcan0 300#... TLDV_Velocity ... [e2e counter_jump: 0 -> 2, 1 lost] [cycle 30.0 ms, expected 10 ms]
//! (1700000000.040000) vcan0 123#DEADBEEF <unknown>
//! ```
//!
//! JSON (`--json`, one object per line, keys sorted; integer signals as integers, NA as null):
//!
//! ```text
//! {"cycle":null,"data":"8510D20400000000","e2e":"ok","error":null,"extended":false,"id":768,"iface":"vcan0","name":"TLDV_Velocity","signals":{"Velocity_CRC":133,"Velocity_Counter":0,"Vx":12.34,"VxValid":1,...},"t":1700000000.0}
//! ```
//!
//! `e2e` is `ok`, `crc_error`, `counter_jump` (also for a repeated or invalid counter) or
//! `null` for messages without E2E. The first frame of an ID is `ok` if its CRC is right. A
//! cycle note appears when the gap since the previous frame of the same ID and multiplexer
//! page is above 1.5× or below 0.5× the DBC `GenMsgCycleTime`.

use crate::bus::candump::{format_frame, LogRecord};
use crate::bus::Timestamp;
use crate::codec::e2e::{CounterMonitor, CounterStatus};
use crate::codec::{Database, MessagePlan, SignalPlan, ValueKind};
use embedded_can::Frame;
use serde_json::{json, Map, Value};
use std::collections::HashMap;
use std::fmt::Write as _;

/// E2E verdict on one frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum E2eVerdict {
    /// CRC right and counter as expected (or first frame).
    Ok,
    /// CRC wrong.
    CrcError,
    /// CRC right, counter not previous + 1.
    CounterJump(String),
}

impl E2eVerdict {
    /// The JSON word.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::CrcError => "crc_error",
            Self::CounterJump(_) => "counter_jump",
        }
    }
}

/// A cycle-time violation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleNote {
    /// Gap since the previous frame of the same ID and page, ms.
    pub dt_ms: f64,
    /// `GenMsgCycleTime`, ms.
    pub expected_ms: u32,
}

/// One decoded signal.
#[derive(Debug, Clone, Copy)]
pub struct DecodedSignal<'a> {
    /// The signal's plan.
    pub plan: &'a SignalPlan,
    /// Raw field value.
    pub raw: u64,
}

impl DecodedSignal<'_> {
    /// Physical value, `None` for the not-available raw value.
    pub fn value(&self) -> Option<f64> {
        if self.plan.na_raw == Some(self.raw) {
            None
        } else {
            Some(self.plan.phys_from_raw(self.raw))
        }
    }

    /// The value printed with the precision its scale implies (see [`decimals`]); integers
    /// of up to 64 bits exactly; IEEE floats in their shortest exact form; `NA` for the
    /// not-available raw value.
    pub(crate) fn value_text(&self) -> String {
        let p = self.plan;
        match self.value() {
            None => "NA".into(),
            Some(_) if p.is_identity_integer() => p.raw_value(self.raw).to_string(),
            Some(v) if p.value_kind == ValueKind::Float32 && p.factor == 1.0 && p.offset == 0.0 => {
                (v as f32).to_string()
            }
            Some(v) if p.value_kind != ValueKind::Integer => v.to_string(),
            Some(v) => format!("{:.*}", decimals_for(p, v), v),
        }
    }

    /// The `VAL_` description of the raw value, if it has one.
    pub fn choice(&self) -> Option<&str> {
        self.plan.choice(self.raw)
    }
}

/// Decimals that show every step of a signal exactly: as many as its factor and offset have
/// in their shortest decimal form (factor 0.01 → 2, 9.53e-07 → 9, 2^-20 → 20).
pub fn decimals(s: &SignalPlan) -> usize {
    fn frac_digits(x: f64) -> usize {
        let t = x.abs().to_string();
        t.split_once('.').map_or(0, |(_, f)| f.len())
    }
    frac_digits(s.factor).max(frac_digits(s.offset))
}

/// [`decimals`], but no more than 17 significant digits of `v` (what an f64 holds).
fn decimals_for(s: &SignalPlan, v: f64) -> usize {
    let d = decimals(s);
    if v == 0.0 || !v.is_finite() {
        return d;
    }
    // Digits after the point that are still within 17 significant digits of v.
    let cap = 16 - v.abs().log10().floor() as i64;
    d.min(usize::try_from(cap).unwrap_or(0))
}

/// Everything known about one frame.
#[derive(Debug, Clone)]
pub struct DumpRecord<'a> {
    /// The log record.
    pub rec: LogRecord,
    /// The message, `None` for an unknown ID.
    pub msg: Option<&'a MessagePlan>,
    /// Signals present in the frame, in DBC order.
    pub signals: Vec<DecodedSignal<'a>>,
    /// E2E verdict (`None`: no E2E on this message, or not decodable).
    pub e2e: Option<E2eVerdict>,
    /// Cycle-time violation.
    pub cycle: Option<CycleNote>,
    /// Why the frame could not be decoded (short frame, unknown multiplexer value).
    pub error: Option<String>,
}

#[derive(Debug, Default)]
struct IdState {
    counter: CounterMonitor,
    last: Vec<(Option<u64>, Timestamp)>,
}

/// Stateful decoder over a stream of frames.
#[derive(Debug)]
pub struct Dumper {
    dbs: Vec<Database>,
    ids: HashMap<(u32, bool), IdState>,
}

fn micros(t: Timestamp) -> i128 {
    i128::from(t.secs) * 1_000_000 + i128::from(t.micros)
}

impl Dumper {
    /// A dumper for this DBC.
    pub fn new(db: Database) -> Self {
        Self::with_databases(vec![db])
    }

    /// A dumper for several DBCs (a vehicle bus carries several ECUs' messages): a frame is
    /// decoded with the first DBC, in the order given, that has its ID.
    pub fn with_databases(dbs: Vec<Database>) -> Self {
        Self {
            dbs,
            ids: HashMap::new(),
        }
    }

    /// Decode and check one frame.
    pub fn process(&mut self, rec: &LogRecord) -> DumpRecord<'_> {
        let mut out = DumpRecord {
            rec: *rec,
            msg: None,
            signals: Vec::new(),
            e2e: None,
            cycle: None,
            error: None,
        };
        let f = &rec.frame;
        let Some(m) = self.dbs.iter().find_map(|db| db.message(f.id())) else {
            return out;
        };
        out.msg = Some(m);
        if f.is_remote_frame() {
            out.error = Some("remote frame".into());
            return out;
        }
        let data = f.data();
        match m.present_signals(data) {
            Ok(present) => {
                out.signals = present
                    .into_iter()
                    .map(|plan| DecodedSignal {
                        plan,
                        raw: plan.decode_raw(data),
                    })
                    .collect();
            }
            Err(e) => {
                out.error = Some(e.to_string());
                return out;
            }
        }
        let mux = m.mux_value(data);
        let st = self.ids.entry(f.raw_id()).or_default();
        if let (Some(crc_ok), Some(counter)) = (m.crc_ok(data), m.counter(data)) {
            out.e2e = Some(if !crc_ok {
                E2eVerdict::CrcError
            } else {
                let prev = st.counter.clone();
                match st.counter.observe(counter) {
                    CounterStatus::First | CounterStatus::Ok => E2eVerdict::Ok,
                    CounterStatus::Repeated => {
                        E2eVerdict::CounterJump(format!("counter {counter} repeated"))
                    }
                    CounterStatus::Invalid => {
                        st.counter = prev;
                        E2eVerdict::CounterJump(format!("counter {counter} out of range 0..14"))
                    }
                    CounterStatus::Jump { lost } => E2eVerdict::CounterJump(format!(
                        "{} -> {counter}, {lost} lost",
                        (i32::from(counter) - i32::from(lost) - 1).rem_euclid(15)
                    )),
                }
            });
        }
        if let Some(cycle) = m.cycle_time_ms {
            match st.last.iter_mut().find(|(p, _)| *p == mux) {
                Some((_, last)) => {
                    let dt_ms = (micros(rec.t) - micros(*last)) as f64 / 1000.0;
                    let c = f64::from(cycle);
                    if dt_ms > 1.5 * c || dt_ms < 0.5 * c {
                        out.cycle = Some(CycleNote {
                            dt_ms,
                            expected_ms: cycle,
                        });
                    }
                    *last = rec.t;
                }
                None => st.last.push((mux, rec.t)),
            }
        }
        out
    }
}

fn data_hex(f: &crate::codec::CanFrame) -> String {
    f.data()
        .iter()
        .fold(String::with_capacity(2 * f.len()), |mut s, b| {
            let _ = write!(s, "{b:02X}");
            s
        })
}

/// Render a record as one text line (no newline).
pub fn text_line(r: &DumpRecord<'_>) -> String {
    let mut s = format!("({}) {} ", r.rec.t, r.rec.iface);
    format_frame(&mut s, &r.rec.frame);
    let Some(m) = r.msg else {
        s.push_str(" <unknown>");
        return s;
    };
    let _ = write!(s, " {}", m.name);
    for d in &r.signals {
        let _ = write!(s, " {}={}", d.plan.name, d.value_text());
        if !d.plan.unit.is_empty() && d.value().is_some() {
            let _ = write!(s, " {}", d.plan.unit);
        }
        if let Some(c) = d.plan.choice(d.raw) {
            if d.value().is_some() {
                let _ = write!(s, " ({c})");
            }
        }
    }
    match &r.e2e {
        Some(E2eVerdict::CounterJump(why)) => {
            let _ = write!(s, " [e2e counter_jump: {why}]");
        }
        Some(v) => {
            let _ = write!(s, " [e2e {}]", v.as_str());
        }
        None => {}
    }
    if let Some(c) = r.cycle {
        let _ = write!(
            s,
            " [cycle {:.1} ms, expected {} ms]",
            c.dt_ms, c.expected_ms
        );
    }
    if let Some(e) = &r.error {
        let _ = write!(s, " [error: {e}]");
    }
    s
}

/// Render a record as a JSON object (signals as numbers).
pub fn json_value(r: &DumpRecord<'_>) -> Value {
    json_value_opts(r, false)
}

/// Render a record as a JSON object; with `choice_names`, a signal whose raw value has a
/// `VAL_` description is that description (a string), as `cantools decode` shows it.
pub fn json_value_opts(r: &DumpRecord<'_>, choice_names: bool) -> Value {
    let (id, ext) = r.rec.frame.raw_id();
    let mut signals = Map::new();
    for d in &r.signals {
        let p = d.plan;
        let v = match (d.choice(), d.value()) {
            (Some(c), _) if choice_names => Value::from(c),
            (_, None) => Value::Null,
            // Integer signals stay integers (exact up to 64 bits).
            (_, Some(v)) if p.value_kind != ValueKind::Integer => json!(v),
            (_, Some(_)) if p.is_identity_integer() => {
                let r = p.raw_value(d.raw);
                i64::try_from(r)
                    .map(Value::from)
                    .or_else(|_| u64::try_from(r).map(Value::from))
                    .unwrap_or(Value::Null)
            }
            (_, Some(_)) => d
                .value_text()
                .parse::<f64>()
                .map_or(Value::Null, |x| json!(x)),
        };
        signals.insert(d.plan.name.clone(), v);
    }
    json!({
        "t": r.rec.t.as_secs_f64(),
        "iface": r.rec.iface.as_str(),
        "id": id,
        "extended": ext,
        "data": data_hex(&r.rec.frame),
        "name": r.msg.map(|m| m.name.as_str()),
        "signals": signals,
        "e2e": r.e2e.as_ref().map(E2eVerdict::as_str),
        "cycle": r.cycle.map(|c| json!({"dt_ms": c.dt_ms, "expected_ms": c.expected_ms})),
        "error": r.error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::candump::parse_line;
    use crate::signals::DEFAULT_DBC;

    fn dumper() -> Dumper {
        Dumper::new(Database::from_dbc_str(DEFAULT_DBC).unwrap())
    }

    #[test]
    fn module_doc_sample_and_checks() {
        let mut d = dumper();
        let r = parse_line("(1700000000.000000) vcan0 300#8510D20400000000", 1).unwrap();
        let line = text_line(&d.process(&r));
        assert_eq!(line, "(1700000000.000000) vcan0 300#8510D20400000000 TLDV_Velocity Velocity_CRC=133 Velocity_Counter=0 VxValid=1 VyValid=0 VzValid=0 VzAssumed=0 Vx=12.34 m/s Vy=0.00 m/s Vz=0.000 m/s [e2e ok]");
        // Same frame again 10 ms later: counter repeated.
        let r = parse_line("(1700000000.010000) vcan0 300#8510D20400000000", 2).unwrap();
        assert_eq!(d.process(&r).e2e.map(|e| e.as_str()), Some("counter_jump"));
        // Corrupted byte: CRC error; 40 ms gap: cycle note.
        let r = parse_line("(1700000000.050000) vcan0 300#8510D20500000000", 3).unwrap();
        let p = d.process(&r);
        assert_eq!(p.e2e, Some(E2eVerdict::CrcError));
        assert!(p
            .cycle
            .is_some_and(|c| (c.dt_ms - 40.0).abs() < 1e-9 && c.expected_ms == 10));
        let r = parse_line("(1700000000.060000) vcan0 123#DEADBEEF", 4).unwrap();
        assert_eq!(
            text_line(&d.process(&r)),
            "(1700000000.060000) vcan0 123#DEADBEEF <unknown>"
        );
        let r = parse_line("(1700000000.060000) vcan0 300#85", 5).unwrap();
        let p = d.process(&r);
        assert!(p
            .error
            .as_deref()
            .is_some_and(|e| e.contains("1 bytes, message needs 8")));
        assert_eq!(json_value(&p)["signals"], json!({}));
    }
}
