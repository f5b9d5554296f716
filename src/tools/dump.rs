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

use crate::bus::candump::{format_frame, push_hex, LogRecord, HEX};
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
    /// Its position in the message's `signals`.
    pub index: usize,
    /// Raw field value.
    pub raw: u64,
}

/// How a signal's value is written: the one place both the text and the JSON forms decide it.
enum Shown<'a> {
    /// The not-available raw value.
    Na,
    /// An integer with physical value = raw value, exact to 64 bits.
    Int(i128),
    /// An IEEE float signal, shortest form (`f32` for a plain `float` signal).
    F32(f32),
    /// An IEEE double signal, or a scaled float, shortest form.
    F64(f64),
    /// A scaled integer signal, `decimals` digits after the point.
    Fixed(f64, usize),
    /// Its `VAL_` description (JSON with choice names).
    Choice(&'a str),
}

/// 10^i, exact in an f64 for every i here.
const POW10: [f64; 16] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
];

/// `v` rounded to `d` decimals as (negative, digits): the same digits as `format!("{v:.d$}")`
/// (which rounds the exact binary value), computed in one multiply where that is provably
/// the same; `None` where it may not be (nearer the rounding point than the product's error,
/// 2^53 or more, not finite), and the formatter must decide.
fn fixed_digits(v: f64, d: usize) -> Option<(bool, u64)> {
    let y = v.abs() * POW10.get(d)?;
    if !y.is_finite() || y >= 9_007_199_254_740_992.0 {
        return None;
    }
    // The product is within half an ulp of the exact one, at most y·2^-53: a fraction
    // farther than twice that from one half rounds as the exact product does.
    let margin = (y - y.floor() - 0.5).abs();
    (margin > y * f64::EPSILON).then_some((v.is_sign_negative(), y.round() as u64))
}

/// Write `digits` × 10^-d with exactly `d` decimals (`d` = 0: no point).
fn push_fixed(out: &mut String, negative: bool, digits: u64, d: usize) {
    if negative {
        out.push('-');
    }
    let mut buf = itoa::Buffer::new();
    let s = buf.format(digits);
    if d == 0 {
        out.push_str(s);
    } else if s.len() <= d {
        out.push_str("0.");
        out.extend(std::iter::repeat_n('0', d - s.len()));
        out.push_str(s);
    } else {
        let (int, frac) = s.split_at(s.len() - d);
        out.push_str(int);
        out.push('.');
        out.push_str(frac);
    }
}

/// `v` with `d` decimals, as `write!(out, "{v:.d$}")` writes it.
fn push_decimals(out: &mut String, v: f64, d: usize) {
    match fixed_digits(v, d) {
        Some((neg, digits)) => push_fixed(out, neg, digits, d),
        // Writing to a String cannot fail.
        None => {
            let _ = write!(out, "{v:.d$}");
        }
    }
}

impl<'a> DecodedSignal<'a> {
    /// Physical value, `None` for the not-available raw value.
    pub fn value(&self) -> Option<f64> {
        if self.plan.na_raw == Some(self.raw) {
            None
        } else {
            Some(self.plan.phys_from_raw(self.raw))
        }
    }

    fn shown(&self, choice_names: bool) -> Shown<'a> {
        let p = self.plan;
        if choice_names {
            if let Some(c) = p.choice(self.raw) {
                return Shown::Choice(c);
            }
        }
        match self.value() {
            None => Shown::Na,
            Some(_) if p.is_identity_integer() => Shown::Int(p.raw_value(self.raw)),
            Some(v) if p.value_kind == ValueKind::Float32 && p.factor == 1.0 && p.offset == 0.0 => {
                Shown::F32(v as f32)
            }
            Some(v) if p.value_kind != ValueKind::Integer => Shown::F64(v),
            Some(v) => Shown::Fixed(v, decimals_for(p, v)),
        }
    }

    /// The value printed with the precision its scale implies (see [`decimals`]); integers
    /// of up to 64 bits exactly; IEEE floats in their shortest exact form; `NA` for the
    /// not-available raw value.
    pub(crate) fn value_text(&self) -> String {
        let mut s = String::new();
        self.push_value_text(&mut s);
        s
    }

    /// [`DecodedSignal::value_text`], appended to `out`.
    fn push_value_text(&self, out: &mut String) {
        match self.shown(false) {
            Shown::Na | Shown::Choice(_) => out.push_str("NA"),
            Shown::Int(i) => out.push_str(itoa::Buffer::new().format(i)),
            // Writing to a String cannot fail.
            Shown::F32(x) => {
                let _ = write!(out, "{x}");
            }
            Shown::F64(x) => {
                let _ = write!(out, "{x}");
            }
            Shown::Fixed(v, d) => push_decimals(out, v, d),
        }
    }

    /// The JSON number (or string, or null) of this signal.
    fn json_scalar(&self, choice_names: bool) -> JsonScalar<'a> {
        match self.shown(choice_names) {
            Shown::Choice(c) => JsonScalar::Str(c),
            Shown::Na => JsonScalar::Null,
            Shown::Int(i) => i64::try_from(i)
                .map(JsonScalar::I64)
                .or_else(|_| u64::try_from(i).map(JsonScalar::U64))
                .unwrap_or(JsonScalar::Null),
            Shown::F32(x) => JsonScalar::F64(f64::from(x)),
            Shown::F64(x) => JsonScalar::F64(x),
            // The number the text shows: the digits over 10^d is that decimal correctly
            // rounded, as parsing the text gives it.
            Shown::Fixed(v, d) => match fixed_digits(v, d) {
                Some((neg, digits)) => {
                    let x = digits as f64 / POW10[d];
                    JsonScalar::F64(if neg { -x } else { x })
                }
                None => format!("{v:.d$}")
                    .parse::<f64>()
                    .map_or(JsonScalar::Null, JsonScalar::F64),
            },
        }
    }

    /// The `VAL_` description of the raw value, if it has one.
    pub fn choice(&self) -> Option<&str> {
        self.plan.choice(self.raw)
    }
}

/// One signal's value in JSON.
#[derive(Clone, Copy)]
enum JsonScalar<'a> {
    Null,
    Str(&'a str),
    I64(i64),
    U64(u64),
    F64(f64),
}

impl From<JsonScalar<'_>> for Value {
    fn from(j: JsonScalar<'_>) -> Self {
        match j {
            JsonScalar::Null => Value::Null,
            JsonScalar::Str(s) => Value::from(s),
            JsonScalar::I64(i) => Value::from(i),
            JsonScalar::U64(u) => Value::from(u),
            JsonScalar::F64(x) => json!(x),
        }
    }
}

/// Decimals that show every step of a signal exactly: as many as its factor and offset have
/// in their shortest decimal form (factor 0.01 → 2, 9.53e-07 → 9, 2^-20 → 20).
pub fn decimals(s: &SignalPlan) -> usize {
    s.step_decimals()
}

/// [`decimals`], but no more than 17 significant digits of `v` (what an f64 holds).
fn decimals_for(s: &SignalPlan, v: f64) -> usize {
    let d = decimals(s);
    // Below 10^(15 - d), v has at most 16 digits before its d decimals: no cap (the test
    // keeps a decade's margin from the log10 below).
    if v == 0.0
        || !v.is_finite()
        || POW10
            .get(15usize.wrapping_sub(d))
            .is_some_and(|&l| v.abs() < l)
    {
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

/// One known CAN ID: which message decodes it, and what has been seen of it.
#[derive(Debug)]
struct IdState {
    /// Index into `Dumper::dbs`.
    db: usize,
    /// Index into that database's messages.
    msg: usize,
    counter: CounterMonitor,
    last: Vec<(Option<u64>, Timestamp)>,
}

/// No entry in `Dumper::standard`.
const NO_ENTRY: u32 = u32::MAX;

/// Stateful decoder over a stream of frames.
pub struct Dumper {
    dbs: Vec<Database>,
    /// One entry per CAN ID some database knows.
    ids: Vec<IdState>,
    /// Entry of each standard ID (0..0x800), or [`NO_ENTRY`].
    standard: Vec<u32>,
    /// Entry of each extended ID.
    extended: HashMap<u32, u32>,
}

debug_fields!(Dumper { dbs, ids, .. });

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
        let mut ids = Vec::new();
        let mut standard = vec![NO_ENTRY; 0x800];
        let mut extended = HashMap::new();
        for (di, db) in dbs.iter().enumerate() {
            for m in db.messages() {
                let (id, ext) = crate::codec::raw_id(m.id);
                let slot = if ext {
                    extended.entry(id).or_insert(NO_ENTRY)
                } else {
                    &mut standard[id as usize]
                };
                // The first database with the ID; in it, the message it decodes the ID as.
                if let (NO_ENTRY, Some(msg)) = (*slot, db.message_index(m.id)) {
                    *slot = ids.len() as u32;
                    ids.push(IdState {
                        db: di,
                        msg,
                        counter: CounterMonitor::default(),
                        last: Vec::new(),
                    });
                }
            }
        }
        Self {
            dbs,
            ids,
            standard,
            extended,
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
        let entry = match f.raw_id() {
            (id, false) => self.standard.get(id as usize).copied(),
            (id, true) => self.extended.get(&id).copied(),
        };
        let Some(st) = entry.and_then(|e| self.ids.get_mut(e as usize)) else {
            return out;
        };
        let m = &self.dbs[st.db].messages()[st.msg];
        out.msg = Some(m);
        if f.is_remote_frame() {
            out.error = Some("remote frame".into());
            return out;
        }
        let data = f.data();
        let mut signals = Vec::with_capacity(m.signals.len());
        let present = m.for_each_present(data, |index, plan| {
            signals.push(DecodedSignal {
                plan,
                index,
                raw: plan.decode_raw(data),
            })
        });
        if let Err(e) = present {
            out.error = Some(e.to_string());
            return out;
        }
        out.signals = signals;
        let mux = m.mux_value(data);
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

/// `n` in decimal, zero-padded to `width` digits.
fn push_padded(out: &mut String, n: u64, width: usize) {
    let mut buf = itoa::Buffer::new();
    let s = buf.format(n);
    out.extend(std::iter::repeat_n('0', width.saturating_sub(s.len())));
    out.push_str(s);
}

/// Render a record as one text line (no newline).
pub fn text_line(r: &DumpRecord<'_>) -> String {
    let mut s = String::with_capacity(256);
    push_text_line(&mut s, r);
    s
}

/// [`text_line`], appended to `s` (reuse one buffer for a stream of records).
pub fn push_text_line(s: &mut String, r: &DumpRecord<'_>) {
    // As `Timestamp`'s Display: "{:010}.{:06}".
    s.push('(');
    push_padded(s, r.rec.t.secs, 10);
    s.push('.');
    push_padded(s, u64::from(r.rec.t.micros), 6);
    s.push_str(") ");
    s.push_str(r.rec.iface.as_str());
    s.push(' ');
    format_frame(s, &r.rec.frame);
    let Some(m) = r.msg else {
        s.push_str(" <unknown>");
        return;
    };
    s.push(' ');
    s.push_str(&m.name);
    for d in &r.signals {
        s.push(' ');
        s.push_str(&d.plan.name);
        s.push('=');
        d.push_value_text(s);
        if d.value().is_some() {
            if !d.plan.unit.is_empty() {
                s.push(' ');
                s.push_str(&d.plan.unit);
            }
            if let Some(c) = d.plan.choice(d.raw) {
                s.push_str(" (");
                s.push_str(c);
                s.push(')');
            }
        }
    }
    // Writing to a String cannot fail.
    match &r.e2e {
        Some(E2eVerdict::CounterJump(why)) => {
            let _ = write!(s, " [e2e counter_jump: {why}]");
        }
        Some(v) => {
            s.push_str(" [e2e ");
            s.push_str(v.as_str());
            s.push(']');
        }
        None => {}
    }
    if let Some(c) = r.cycle {
        // " [cycle {:.1} ms, expected {} ms]"
        s.push_str(" [cycle ");
        push_decimals(s, c.dt_ms, 1);
        s.push_str(" ms, expected ");
        s.push_str(itoa::Buffer::new().format(c.expected_ms));
        s.push_str(" ms]");
    }
    if let Some(e) = &r.error {
        let _ = write!(s, " [error: {e}]");
    }
}

/// The signals of a record in JSON key order (sorted by name; of several signals of one name
/// the last, which a map keeps), calling `f` on each.
fn for_each_by_name<'a>(r: &DumpRecord<'a>, mut f: impl FnMut(&DecodedSignal<'a>)) {
    let Some(m) = r.msg else { return };
    let n = r.signals.len();
    // (name rank, position in r.signals); most frames fit the stack.
    let mut small = [(0usize, 0usize); 64];
    let mut large = Vec::new();
    let keyed: &mut [(usize, usize)] = if n <= small.len() {
        &mut small[..n]
    } else {
        large.resize(n, (0, 0));
        &mut large
    };
    for (k, (pos, d)) in keyed.iter_mut().zip(r.signals.iter().enumerate()) {
        *k = (m.name_rank(d.index), pos);
    }
    keyed.sort_unstable();
    for (i, &(rank, pos)) in keyed.iter().enumerate() {
        if keyed.get(i + 1).is_none_or(|&(next, _)| next != rank) {
            f(&r.signals[pos]);
        }
    }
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
    for_each_by_name(r, |d| {
        signals.insert(d.plan.name.clone(), d.json_scalar(choice_names).into());
    });
    let mut data = String::with_capacity(2 * r.rec.frame.len());
    push_hex(&mut data, r.rec.frame.data());
    json!({
        "t": r.rec.t.as_secs_f64(),
        "iface": r.rec.iface.as_str(),
        "id": id,
        "extended": ext,
        "data": data,
        "name": r.msg.map(|m| m.name.as_str()),
        "signals": signals,
        "e2e": r.e2e.as_ref().map(E2eVerdict::as_str),
        "cycle": r.cycle.map(|c| json!({"dt_ms": c.dt_ms, "expected_ms": c.expected_ms})),
        "error": r.error,
    })
}

/// Write a JSON value as `serde_json` does (strings escaped, non-finite floats `null`).
fn push_json<T: serde::Serialize + ?Sized>(out: &mut Vec<u8>, v: &T) {
    // Serializing a str or a number into a Vec cannot fail.
    let _ = serde_json::to_writer(&mut *out, v);
}

fn push_json_opt_str(out: &mut Vec<u8>, v: Option<&str>) {
    match v {
        Some(s) => push_json(out, s),
        None => out.extend_from_slice(b"null"),
    }
}

/// [`json_value_opts`] rendered (one line, no newline) and appended to `out`, byte for byte
/// what `json_value_opts(r, choice_names).to_string()` gives, without building the value.
pub fn push_json_line(out: &mut Vec<u8>, r: &DumpRecord<'_>, choice_names: bool) {
    let (id, ext) = r.rec.frame.raw_id();
    // Keys in sorted order, as serde_json's map writes them.
    out.extend_from_slice(b"{\"cycle\":");
    match r.cycle {
        Some(c) => {
            out.extend_from_slice(b"{\"dt_ms\":");
            push_json(out, &c.dt_ms);
            out.extend_from_slice(b",\"expected_ms\":");
            out.extend_from_slice(itoa::Buffer::new().format(c.expected_ms).as_bytes());
            out.push(b'}');
        }
        None => out.extend_from_slice(b"null"),
    }
    out.extend_from_slice(b",\"data\":\"");
    for b in r.rec.frame.data() {
        out.push(HEX[usize::from(b >> 4)]);
        out.push(HEX[usize::from(b & 0xF)]);
    }
    out.extend_from_slice(b"\",\"e2e\":");
    push_json_opt_str(out, r.e2e.as_ref().map(E2eVerdict::as_str));
    out.extend_from_slice(b",\"error\":");
    push_json_opt_str(out, r.error.as_deref());
    out.extend_from_slice(if ext {
        b",\"extended\":true,\"id\":"
    } else {
        b",\"extended\":false,\"id\":"
    });
    out.extend_from_slice(itoa::Buffer::new().format(id).as_bytes());
    out.extend_from_slice(b",\"iface\":");
    push_json(out, r.rec.iface.as_str());
    out.extend_from_slice(b",\"name\":");
    push_json_opt_str(out, r.msg.map(|m| m.name.as_str()));
    out.extend_from_slice(b",\"signals\":{");
    let mut first = true;
    for_each_by_name(r, |d| {
        if !first {
            out.push(b',');
        }
        first = false;
        push_json(out, d.plan.name.as_str());
        out.push(b':');
        match d.json_scalar(choice_names) {
            JsonScalar::Null => out.extend_from_slice(b"null"),
            JsonScalar::Str(s) => push_json(out, s),
            JsonScalar::I64(i) => out.extend_from_slice(itoa::Buffer::new().format(i).as_bytes()),
            JsonScalar::U64(u) => out.extend_from_slice(itoa::Buffer::new().format(u).as_bytes()),
            JsonScalar::F64(x) => push_json(out, &x),
        }
    });
    out.extend_from_slice(b"},\"t\":");
    push_json(out, &r.rec.t.as_secs_f64());
    out.push(b'}');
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

    /// A small deterministic generator (xorshift64*), for the comparisons below.
    fn next(state: &mut u64) -> u64 {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    #[test]
    fn fixed_digits_give_the_formatters_text_and_number() {
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let factors = [
            1.0,
            0.1,
            0.01,
            0.001,
            9.53e-07,
            0.125,
            0.5,
            1e-5,
            0.05,
            0.0625,
            0.3,
            0.25,
            1e-9,
            0.000_976_562_5,
            2.5,
            1e-15,
        ];
        let offsets = [0.0, -100.0, 0.5, -40.0, 273.15, -0.05, 1e-3, -1e6];
        let (mut fast, mut total) = (0, 0);
        let mut check = |v: f64, d: usize, counted: bool| {
            let want = format!("{v:.d$}");
            total += usize::from(counted);
            if let Some((neg, digits)) = fixed_digits(v, d) {
                fast += usize::from(counted);
                let mut got = String::new();
                push_fixed(&mut got, neg, digits, d);
                assert_eq!(got, want, "{v:e} with {d} decimals");
                let x = digits as f64 / POW10[d];
                let x = if neg { -x } else { x };
                let parsed: f64 = want.parse().unwrap();
                assert_eq!(x.to_bits(), parsed.to_bits(), "{v:e} with {d} decimals");
            }
        };
        for &f in &factors {
            for &o in &offsets {
                let d = {
                    let digits = |x: f64| {
                        let t = x.abs().to_string();
                        t.split_once('.').map_or(0, |(_, f)| f.len())
                    };
                    digits(f).max(digits(o))
                };
                // Fields of up to 32 bits (nearly all take the fast path), then up to 63.
                for max_bits in [32, 63] {
                    for _ in 0..2000 {
                        let bits = 1 + next(&mut rng) % max_bits;
                        let raw = (next(&mut rng) >> (64 - bits)) as i64;
                        let raw = if next(&mut rng) & 1 == 1 { -raw } else { raw };
                        check(raw as f64 * f + o, d, max_bits == 32);
                    }
                }
            }
        }
        // Ties, near-ties, zeros of both signs, huge and tiny values, every decimal count.
        for d in 0..=16 {
            for v in [
                0.125,
                -0.125,
                0.5,
                2.5,
                -2.5,
                1.005,
                0.0,
                -0.0,
                -0.001,
                1e-300,
                4.35,
                1e15,
                -9.007_199_254_740_993e15,
                123_456.789_012_345,
                f64::NAN,
                f64::INFINITY,
            ] {
                check(v, d, false);
            }
            for _ in 0..2000 {
                check(f64::from_bits(next(&mut rng)), d, false);
                let m = (next(&mut rng) % 1_000_000) as f64 + 0.5;
                check(m / POW10[d.min(15)], d, false);
            }
        }
        assert!(fast * 10 > total * 9, "{fast} of {total} on the fast path");
    }

    #[test]
    fn written_json_lines_are_the_json_values() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/dbc");
        let mut dbs = vec![Database::from_dbc_str(DEFAULT_DBC).unwrap()];
        for name in [
            "candb_vendor_cp1252.dbc",
            "extended_mux.dbc",
            "float_double.dbc",
            "j1939_fd_utf8_bom.dbc",
        ] {
            dbs.push(Database::load_file(&dir.join(name), crate::codec::DbcKind::Decode).unwrap());
        }
        let mut rng = 7u64;
        let mut bytes = Vec::new();
        for db in dbs {
            let frames: Vec<_> = db.messages().iter().map(|m| m.new_frame()).collect();
            let mut d = Dumper::new(db);
            for k in 0..3000u32 {
                let mut f = frames[k as usize % frames.len()];
                f.data_mut()
                    .iter_mut()
                    .for_each(|b| *b = next(&mut rng) as u8);
                let rec = LogRecord {
                    t: Timestamp {
                        secs: 1_700_000_000 + u64::from(k / 7),
                        micros: k * 997 % 1_000_000,
                    },
                    iface: crate::bus::candump::IfaceName::new("vcan0").unwrap(),
                    frame: f,
                };
                let r = d.process(&rec);
                for choice_names in [false, true] {
                    bytes.clear();
                    push_json_line(&mut bytes, &r, choice_names);
                    let want = json_value_opts(&r, choice_names).to_string();
                    assert_eq!(std::str::from_utf8(&bytes).unwrap(), want);
                }
            }
        }
    }
}
