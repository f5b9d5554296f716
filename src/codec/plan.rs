//! A DBC compiled into encode/decode plans: one [`MessagePlan`] per `BO_`, one [`SignalPlan`]
//! per `SG_`, with everything the hot path needs precomputed (bit position, raw limits,
//! saturation limits, not-available raw value, E2E layout).

use super::bits::{self, ByteOrder};
use super::e2e;
use super::frame::{make_id, raw_id, CanFrame, FD_LENGTHS, MAX_DATA};
use super::mux::{self, Selector};
use super::DbcKind;
use super::{DbcError, FrameError};
use can_dbc::{
    AttributeDefinition, AttributeValue, AttributeValueType, Dbc, MultiplexIndicator,
    SignalExtendedValueType,
};
use embedded_can::Id;
use std::collections::HashMap;

/// How a signal's raw bits become a number (`SIG_VALTYPE_`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueKind {
    /// Two's-complement or unsigned integer (the default).
    Integer,
    /// IEEE 754 single precision (`SIG_VALTYPE_ … 1`, 32 bits).
    Float32,
    /// IEEE 754 double precision (`SIG_VALTYPE_ … 2`, 64 bits).
    Float64,
}

/// Name of the message placeholder Vector tools use for signals assigned to no frame; it is
/// skipped when a DBC is loaded (as cantools does).
pub(crate) const PLACEHOLDER_MESSAGE: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// Role of a signal in multiplexing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MuxRole {
    /// Present in every frame of the message.
    Plain,
    /// The multiplexer switch (`M`).
    Multiplexor,
    /// Present only when the switch has this value (`mN`).
    Multiplexed(u64),
}

/// One signal, compiled.
#[derive(Debug, Clone)]
pub struct SignalPlan {
    /// Signal name.
    pub name: String,
    /// DBC start bit (Intel: LSB; Motorola: MSB).
    pub start_bit: u32,
    /// Length in bits (1..=64).
    pub len: u32,
    /// Byte order.
    pub byte_order: ByteOrder,
    /// Two's-complement signed raw value.
    pub signed: bool,
    /// Physical = raw × factor + offset.
    pub factor: f64,
    /// Physical = raw × factor + offset.
    pub offset: f64,
    /// Unit string from the DBC.
    pub unit: String,
    /// Multiplexing role.
    pub mux: MuxRole,
    /// Raw value meaning "not available" (a `VAL_` entry named `NA`), if any.
    pub na_raw: Option<u64>,
    /// Value table (`VAL_`): raw value → description.
    pub choices: Vec<(i64, String)>,
    /// Lowest physical value an encode can produce (DBC min, narrowed to the raw range).
    pub phys_lo: f64,
    /// Highest physical value an encode can produce (DBC max, narrowed to the raw range).
    pub phys_hi: f64,
    /// Integer or IEEE float (`SIG_VALTYPE_`).
    pub value_kind: ValueKind,
    /// The switch and values that select this signal (any multiplexing; `None`: always
    /// present). See [`super::mux`].
    pub selector: Option<Selector>,
    /// For a switch (`M` or `mNM`): the values that select a signal or name a `VAL_` entry,
    /// as inclusive ranges; empty for other signals.
    pub pages: Vec<(u64, u64)>,
    /// `CM_ SG_` comment.
    pub comment: Option<String>,
    /// Raw limits as f64 (precomputed: i128 → f64 is a slow software conversion).
    raw_lo: f64,
    raw_hi: f64,
    /// Shift in the 8-byte payload word when the message is exactly 8 bytes (fast path).
    word_shift: Option<u32>,
    /// [`SignalPlan::step_decimals`], computed once.
    step_decimals: usize,
}

impl SignalPlan {
    /// Raw integer for a physical value. Rule: finite values (and ±∞) outside
    /// `[phys_lo, phys_hi]` saturate to the nearest limit, never wrap; NaN has no raw value
    /// and gives `None` (the caller writes the not-available raw or clears a validity bit).
    pub fn raw_from_phys(&self, phys: f64) -> Option<u64> {
        if phys.is_nan() {
            return None;
        }
        let p = phys.clamp(self.phys_lo, self.phys_hi);
        match self.value_kind {
            ValueKind::Integer => {}
            ValueKind::Float32 => {
                return Some(u64::from(
                    (((p - self.offset) / self.factor) as f32).to_bits(),
                ))
            }
            ValueKind::Float64 => return Some(((p - self.offset) / self.factor).to_bits()),
        }
        let r = ((p - self.offset) / self.factor).clamp(self.raw_lo, self.raw_hi);
        // Round half away from zero with the truncating cast (no libm call); f64 → int casts
        // saturate, so a limit rounded up to 2^63 / 2^64 still cannot wrap.
        let r = r + 0.5f64.copysign(r);
        let raw = if self.signed {
            r as i64 as u64
        } else {
            r as u64
        };
        Some(raw & bits::mask(self.len))
    }

    /// Physical value of a raw integer (as read from the frame, before sign extension).
    pub fn phys_from_raw(&self, raw: u64) -> f64 {
        let r = match self.value_kind {
            ValueKind::Integer => self.int_raw_f64(raw),
            ValueKind::Float32 => f64::from(f32::from_bits(raw as u32)),
            ValueKind::Float64 => f64::from_bits(raw),
        };
        r * self.factor + self.offset
    }

    fn int_raw_f64(&self, raw: u64) -> f64 {
        if self.signed {
            bits::sign_extend(raw, self.len) as f64
        } else {
            raw as f64
        }
    }

    /// Decimals that show every step of the signal exactly: as many as its factor and offset
    /// have in their shortest decimal form (factor 0.01 → 2, 9.53e-07 → 9, 2^-20 → 20).
    pub fn step_decimals(&self) -> usize {
        self.step_decimals
    }

    /// Whether physical values are exactly the raw integers (factor 1, offset 0, integer).
    pub(crate) fn is_identity_integer(&self) -> bool {
        self.value_kind == ValueKind::Integer && self.factor == 1.0 && self.offset == 0.0
    }

    /// The number a switch's raw value selects pages by: the raw value, or for a scaled
    /// switch its physical value truncated (cantools' rule); `None` if negative or not finite.
    pub(crate) fn mux_key(&self, raw: u64) -> Option<u64> {
        if self.is_identity_integer() {
            return u64::try_from(self.raw_value(raw)).ok();
        }
        let p = self.phys_from_raw(raw).trunc();
        (0.0..18_446_744_073_709_551_616.0)
            .contains(&p)
            .then_some(p as u64)
    }

    /// The raw integer with sign extension applied.
    pub(crate) fn raw_value(&self, raw: u64) -> i128 {
        if self.signed {
            i128::from(bits::sign_extend(raw, self.len))
        } else {
            i128::from(raw)
        }
    }

    /// Write a physical value (saturating, see [`SignalPlan::raw_from_phys`]); NaN writes the
    /// not-available raw value, or fails if the signal has none.
    pub fn encode(&self, data: &mut [u8], phys: f64) -> Result<(), FrameError> {
        match self.raw_from_phys(phys) {
            Some(raw) => {
                self.encode_raw(data, raw);
                Ok(())
            }
            None => self.encode_na(data),
        }
    }

    /// Write the not-available raw value; an error if the DBC defines none for this signal.
    pub(crate) fn encode_na(&self, data: &mut [u8]) -> Result<(), FrameError> {
        match self.na_raw {
            Some(raw) => {
                self.encode_raw(data, raw);
                Ok(())
            }
            None => Err(FrameError::NoNotAvailable {
                signal: self.name.clone(),
            }),
        }
    }

    /// Write a raw integer (low `len` bits).
    pub(crate) fn encode_raw(&self, data: &mut [u8], raw: u64) {
        if let (Some(shift), Ok(word)) = (self.word_shift, <&mut [u8; 8]>::try_from(&mut *data)) {
            bits::insert_word(word, self.byte_order, shift, self.len, raw);
        } else {
            bits::insert(data, self.byte_order, self.start_bit, self.len, raw);
        }
    }

    /// Read the raw integer (unsigned, not sign-extended).
    pub fn decode_raw(&self, data: &[u8]) -> u64 {
        if let (Some(shift), Ok(word)) = (self.word_shift, <&[u8; 8]>::try_from(data)) {
            bits::extract_word(word, self.byte_order, shift, self.len)
        } else {
            bits::extract(data, self.byte_order, self.start_bit, self.len)
        }
    }

    /// Read the physical value; `None` when the frame carries the not-available raw value.
    pub fn decode(&self, data: &[u8]) -> Option<f64> {
        let raw = self.decode_raw(data);
        if self.na_raw == Some(raw) {
            None
        } else {
            Some(self.phys_from_raw(raw))
        }
    }

    /// Description of a raw value from the value table.
    pub fn choice(&self, raw: u64) -> Option<&str> {
        let v = self.raw_value(raw);
        self.choices
            .iter()
            .find(|(k, _)| i128::from(*k) == v)
            .map(|(_, s)| s.as_str())
    }

    /// Whether this signal is present in a frame whose multiplexer reads `mux`.
    /// For a message with one switch level only; [`MessagePlan::present_signals`] handles all.
    pub fn active(&self, mux: Option<u64>) -> bool {
        match (&self.selector, self.mux) {
            (Some(sel), _) => mux.is_some_and(|v| sel.contains(v)),
            (None, MuxRole::Plain | MuxRole::Multiplexor) => true,
            (None, MuxRole::Multiplexed(v)) => mux == Some(v),
        }
    }
}

/// Where the E2E Profile 11 fields of a message sit.
#[derive(Debug, Clone)]
pub struct E2eLayout {
    /// Profile 11 Data ID (DBC attribute `TLDV_E2EDataID`).
    pub data_id: u16,
    /// Byte holding the CRC.
    pub crc_byte: usize,
    /// Index of the CRC signal in [`MessagePlan::signals`].
    pub crc_signal: usize,
    /// Index of the alive-counter signal in [`MessagePlan::signals`].
    pub counter_signal: usize,
}

/// One message, compiled.
#[derive(Debug, Clone)]
pub struct MessagePlan {
    /// Message name.
    pub name: String,
    /// CAN identifier.
    pub id: Id,
    /// Payload length in bytes (DBC DLC field).
    pub size: usize,
    /// Sent as CAN FD (payload > 8 bytes, or a `VFrameFormat` attribute naming FD).
    pub fd: bool,
    /// `GenMsgCycleTime` in ms, if set and non-zero.
    pub cycle_time_ms: Option<u32>,
    /// `GenMsgSendType` as its enum label, if set.
    pub send_type: Option<String>,
    /// Signals in DBC order.
    pub signals: Vec<SignalPlan>,
    /// Index of the multiplexer switch, if the message is multiplexed.
    pub multiplexor: Option<usize>,
    /// Multiplexer values that select at least one signal.
    pub mux_values: Vec<u64>,
    /// E2E Profile 11 layout, if the message is protected.
    pub e2e: Option<E2eLayout>,
    /// `CM_ BO_` comment.
    pub comment: Option<String>,
    template: CanFrame,
    /// [`MessagePlan::name_rank`] of each signal.
    name_rank: Vec<u32>,
}

impl MessagePlan {
    /// Rank of the name of signal `i` (an index into `signals`) among the message's distinct
    /// signal names in byte order: the order of keys in a sorted map such as a JSON object.
    /// Signals of the same name share a rank.
    pub fn name_rank(&self, i: usize) -> usize {
        self.name_rank[i] as usize
    }

    /// Index of a signal by name.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    /// A zeroed frame of this message's ID, length and FD-ness.
    pub fn new_frame(&self) -> CanFrame {
        self.template
    }

    /// Multiplexer value of a payload, if the message is multiplexed.
    pub fn mux_value(&self, data: &[u8]) -> Option<u64> {
        self.multiplexor.map(|i| self.signals[i].decode_raw(data))
    }

    /// Check a received payload before decoding: long enough, and a known multiplexer value.
    /// Returns the multiplexer value.
    pub fn check_payload(&self, data: &[u8]) -> Result<Option<u64>, FrameError> {
        if data.len() < self.size {
            return Err(FrameError::ShortFrame {
                message: self.name.clone(),
                len: data.len(),
                need: self.size,
            });
        }
        let mux = self.mux_value(data);
        if let Some(v) = mux {
            if !self.mux_values.contains(&v) {
                return Err(FrameError::UnknownMux {
                    message: self.name.clone(),
                    value: v,
                });
            }
        }
        Ok(mux)
    }

    /// Signals present in `data` (after [`MessagePlan::check_payload`]).
    pub fn active_signals<'a>(
        &'a self,
        mux: Option<u64>,
    ) -> impl Iterator<Item = &'a SignalPlan> + 'a {
        self.signals.iter().filter(move |s| s.active(mux))
    }

    /// A frame with the given physical values (by signal name), every other bit 0. Switches
    /// are ordinary signals here: give them the page value. Saturation and NaN follow
    /// [`SignalPlan::encode`].
    pub fn encode_named(&self, values: &[(&str, f64)]) -> Result<CanFrame, FrameError> {
        let mut f = self.new_frame();
        for &(name, v) in values {
            let s = self
                .signals
                .iter()
                .find(|s| s.name == name)
                .ok_or_else(|| FrameError::UnknownSignal {
                    message: self.name.clone(),
                    signal: name.to_string(),
                })?;
            s.encode(f.data_mut(), v)?;
        }
        Ok(f)
    }

    /// Fill in the alive counter and then the CRC (no-op for unprotected messages).
    pub fn protect(&self, data: &mut [u8], counter: u8) {
        if let Some(e) = &self.e2e {
            self.signals[e.counter_signal].encode_raw(data, u64::from(counter));
            data[e.crc_byte] = e2e::crc(e.data_id, data, e.crc_byte);
        }
    }

    /// Whether the CRC of a received payload is right; `None` if the message has no E2E or
    /// the payload is shorter than the message.
    pub fn crc_ok(&self, data: &[u8]) -> Option<bool> {
        let e = self.e2e.as_ref()?;
        let data = data.get(..self.size)?;
        Some(data[e.crc_byte] == e2e::crc(e.data_id, data, e.crc_byte))
    }

    /// Alive counter of a received payload, if the message has E2E.
    pub fn counter(&self, data: &[u8]) -> Option<u8> {
        let e = self.e2e.as_ref()?;
        Some(self.signals[e.counter_signal].decode_raw(data) as u8)
    }
}

/// A whole DBC, compiled.
#[derive(Debug, Clone)]
pub struct Database {
    messages: Vec<MessagePlan>,
    by_id: HashMap<(u32, bool), usize>,
    kind: DbcKind,
}

/// Name of the message attribute holding the Profile 11 Data ID (−1 or absent: no E2E).
pub(crate) const E2E_ATTRIBUTE: &str = "TLDV_E2EDataID";

impl Database {
    /// Parse and compile DBC text as a send database ([`DbcKind::Send`]).
    pub fn from_dbc_str(text: &str) -> Result<Self, DbcError> {
        Self::from_dbc_str_kind(text, DbcKind::Send)
    }

    /// Parse and compile DBC text of the given kind.
    pub fn from_dbc_str_kind(text: &str, kind: DbcKind) -> Result<Self, DbcError> {
        // The parser's own message (for a syntax error: line, column and the line itself),
        // not its Debug form (`Pest(Error { .. })`).
        let dbc = Dbc::try_from(text).map_err(DbcError::Parse)?;
        Self::compile_kind(&dbc, kind)
    }

    /// Read, parse and compile a send DBC file (any encoding, see
    /// `super::load::decode_text`).
    pub fn from_file(path: &std::path::Path) -> Result<Self, DbcError> {
        Self::load_file(path, DbcKind::Send)
    }

    /// Compile a parsed DBC as a send database.
    pub fn compile(dbc: &Dbc) -> Result<Self, DbcError> {
        Self::compile_kind(dbc, DbcKind::Send)
    }

    /// Compile a parsed DBC of the given kind.
    pub(crate) fn compile_kind(dbc: &Dbc, kind: DbcKind) -> Result<Self, DbcError> {
        let mut messages: Vec<MessagePlan> = Vec::with_capacity(dbc.messages.len());
        let mut by_id = HashMap::new();
        for m in &dbc.messages {
            if m.name == PLACEHOLDER_MESSAGE {
                tracing::debug!(
                    "DBC message {PLACEHOLDER_MESSAGE} (signals assigned to no frame) skipped"
                );
                continue;
            }
            let plan = compile_message(dbc, m, kind)?;
            match by_id.insert(raw_id(plan.id), messages.len()) {
                Some(old) if kind == DbcKind::Send => {
                    return Err(DbcError::Layout {
                        message: plan.name,
                        signal: String::new(),
                        reason: format!("duplicate CAN ID (also {})", messages[old].name),
                    })
                }
                Some(old) => tracing::debug!(
                    "DBC messages {} and {} share a CAN ID; frames decode as {}",
                    messages[old].name,
                    plan.name,
                    plan.name
                ),
                None => {}
            }
            messages.push(plan);
        }
        Ok(Self {
            messages,
            by_id,
            kind,
        })
    }

    /// Which rules this database was compiled under.
    pub fn kind(&self) -> DbcKind {
        self.kind
    }

    /// All messages in DBC order.
    pub fn messages(&self) -> &[MessagePlan] {
        &self.messages
    }

    /// The message with this identifier.
    pub fn message(&self, id: Id) -> Option<&MessagePlan> {
        self.message_index(id).map(|i| &self.messages[i])
    }

    /// Position in [`Database::messages`] of the message with this identifier (of several
    /// that share it, the one frames decode as).
    pub fn message_index(&self, id: Id) -> Option<usize> {
        self.by_id.get(&raw_id(id)).copied()
    }

    /// The message with this name.
    pub fn message_by_name(&self, name: &str) -> Option<&MessagePlan> {
        self.messages.iter().find(|m| m.name == name)
    }
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

fn attr_number(v: &AttributeValue) -> Option<f64> {
    match v {
        AttributeValue::Uint(u) => Some(*u as f64),
        AttributeValue::Int(i) => Some(*i as f64),
        AttributeValue::Double(d) => Some(*d),
        AttributeValue::String(s) => s.trim().parse().ok(),
    }
}

fn attr_string(v: Option<&AttributeValue>) -> Option<String> {
    match v {
        Some(AttributeValue::String(s)) if !s.is_empty() => Some(unescape(s)),
        _ => None,
    }
}

/// A DBC string's text: `\"` stands for `"` (the only escape; cantools reads it the same).
fn unescape(s: &str) -> String {
    s.replace("\\\"", "\"")
}

/// An enum attribute's value as its label (values are indices; defaults are labels).
fn attr_label(dbc: &Dbc, name: &str, v: &AttributeValue) -> Option<String> {
    let labels = dbc.attribute_definitions.iter().find_map(|d| match d {
        AttributeDefinition::Message(n, AttributeValueType::Enum(l)) if n == name => Some(l),
        _ => None,
    });
    match (v, labels) {
        (AttributeValue::String(s), _) => Some(s.clone()),
        (v, Some(l)) => attr_number(v).and_then(|i| l.get(i as usize).cloned()),
        (v, None) => attr_number(v).map(|n| n.to_string()),
    }
}

/// The frame template of a message: its own length, or for a decode database whose DBC
/// gives a length no frame has (9..11, 13..15, ... bytes), the next CAN FD length.
fn template(id: Id, size: usize, fd: bool, kind: DbcKind) -> Option<CanFrame> {
    CanFrame::zeroed(id, size, fd).or_else(|| match kind {
        DbcKind::Send => None,
        DbcKind::Decode => {
            let len = FD_LENGTHS
                .iter()
                .copied()
                .find(|&l| l >= size)
                .unwrap_or(MAX_DATA);
            CanFrame::zeroed(id, len, true)
        }
    })
}

fn compile_message(
    dbc: &Dbc,
    m: &can_dbc::Message,
    kind: DbcKind,
) -> Result<MessagePlan, DbcError> {
    let name = attr_string(dbc.message_attribute(m.id, "SystemMessageLongSymbol"))
        .unwrap_or_else(|| m.name.clone());
    let layout_err = |signal: &str, reason: String| DbcError::Layout {
        message: name.clone(),
        signal: signal.to_string(),
        reason,
    };
    let (raw, ext) = match m.id {
        can_dbc::MessageId::Standard(s) => (u32::from(s), false),
        can_dbc::MessageId::Extended(e) => (e, true),
    };
    let id =
        make_id(raw, ext).ok_or_else(|| layout_err("", format!("CAN ID {raw:#X} out of range")))?;
    let size = usize::try_from(m.size).unwrap_or(usize::MAX);
    let fd_attr = dbc
        .resolved_message_attribute(m.id, "VFrameFormat")
        .and_then(|v| attr_label(dbc, "VFrameFormat", v))
        .is_some_and(|l| l.contains("FD") || l == "14" || l == "15");
    let fd = size > 8 || fd_attr;
    let template = template(id, size, fd, kind).ok_or_else(|| {
        layout_err(
            "",
            format!(
                "length {size} bytes is not a CAN (0..8) or CAN FD (12,16,20,24,32,48,64) length"
            ),
        )
    })?;
    let cycle_time_ms = dbc
        .resolved_message_attribute(m.id, "GenMsgCycleTime")
        .and_then(attr_number)
        .filter(|&c| c > 0.0)
        .map(|c| c as u32);
    let send_type = dbc
        .resolved_message_attribute(m.id, "GenMsgSendType")
        .and_then(|v| attr_label(dbc, "GenMsgSendType", v));

    let mut signals: Vec<SignalPlan> = Vec::with_capacity(m.signals.len());
    for s in &m.signals {
        let plan = compile_signal(dbc, m, &name, s, kind)?;
        // Decoders key values by signal name (JSON objects, CSV columns `MSG.SIG`): a second
        // signal of the same name would overwrite the first or make two columns of one name.
        if signals.iter().any(|o| o.name == plan.name) {
            return Err(layout_err(
                &plan.name,
                "the message has two signals of this name (signal names must be unique \
                 within a message)"
                    .to_string(),
            ));
        }
        signals.push(plan);
    }
    let selectors = mux::selectors(dbc, m);
    for (i, sel) in selectors.iter().enumerate() {
        signals[i].selector = sel.clone();
    }
    for (i, (plan, sig)) in signals.iter_mut().zip(&m.signals).enumerate() {
        if matches!(
            sig.multiplexer_indicator,
            MultiplexIndicator::Multiplexor
                | MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
        ) {
            plan.pages = mux::switch_pages(&plan.choices, &selectors, i);
        }
    }
    let multiplexor = signals.iter().position(|s| s.mux == MuxRole::Multiplexor);
    let mut mux_values: Vec<u64> = match multiplexor {
        Some(i) => signals
            .iter()
            .filter_map(|s| match (s.mux, &s.selector) {
                (MuxRole::Multiplexed(v), Some(sel)) if sel.switch == i => Some(v),
                _ => None,
            })
            .chain(
                signals[i]
                    .choices
                    .iter()
                    .filter_map(|(k, _)| u64::try_from(*k).ok()),
            )
            .collect(),
        None => Vec::new(),
    };
    mux_values.sort_unstable();
    mux_values.dedup();
    if kind == DbcKind::Send {
        send_rules(&name, &signals, size)?;
    }
    let e2e = match dbc
        .resolved_message_attribute(m.id, E2E_ATTRIBUTE)
        .and_then(attr_number)
    {
        Some(d) if d >= 0.0 => match (e2e_layout(&name, &signals, d), kind) {
            (Ok(l), _) => Some(l),
            (Err(e), DbcKind::Send) => return Err(e),
            (Err(e), DbcKind::Decode) => {
                tracing::debug!("E2E not checked: {e}");
                None
            }
        },
        _ => None,
    };
    Ok(MessagePlan {
        name,
        id,
        size,
        fd,
        cycle_time_ms,
        send_type,
        multiplexor,
        mux_values,
        e2e,
        comment: dbc.message_comment(m.id).map(unescape),
        template,
        name_rank: name_ranks(&signals),
        signals,
    })
}

/// The layout rules a send database must meet: at most one top-level switch, no `mN`
/// without it, and no two signals on the same bit in the same frame.
fn send_rules(name: &str, signals: &[SignalPlan], size: usize) -> Result<(), DbcError> {
    let err = |reason: &str| DbcError::Layout {
        message: name.to_string(),
        signal: String::new(),
        reason: reason.into(),
    };
    let switches = signals
        .iter()
        .filter(|s| s.mux == MuxRole::Multiplexor)
        .count();
    if switches > 1 {
        return Err(err("more than one multiplexer switch"));
    }
    let multiplexed = signals
        .iter()
        .any(|s| matches!(s.mux, MuxRole::Multiplexed(_)));
    if multiplexed && switches == 0 {
        return Err(err("multiplexed signals but no multiplexer switch (M)"));
    }
    check_overlap(name, signals, size)
}

fn e2e_layout(name: &str, signals: &[SignalPlan], data_id: f64) -> Result<E2eLayout, DbcError> {
    let err = |reason: String| DbcError::Layout {
        message: name.to_string(),
        signal: String::new(),
        reason,
    };
    if data_id > f64::from(u16::MAX) || data_id.fract() != 0.0 {
        return Err(err(format!(
            "{E2E_ATTRIBUTE} {data_id} is not a 16-bit Data ID"
        )));
    }
    let find = |suffix: &str| {
        signals
            .iter()
            .position(|s| s.name.ends_with(suffix))
            .ok_or_else(|| err(format!("has {E2E_ATTRIBUTE} but no signal named *{suffix}")))
    };
    let crc_signal = find("_CRC")?;
    let counter_signal = find("_Counter")?;
    let c = &signals[crc_signal];
    let byte_aligned = match c.byte_order {
        ByteOrder::Intel => c.start_bit.is_multiple_of(8),
        ByteOrder::Motorola => c.start_bit % 8 == 7,
    };
    if c.len != 8 || !byte_aligned || c.mux != MuxRole::Plain {
        return Err(err(format!(
            "E2E CRC signal {} must be 8 bits on a byte boundary, not multiplexed",
            c.name
        )));
    }
    let k = &signals[counter_signal];
    if k.len != 4 || k.mux != MuxRole::Plain || k.signed {
        return Err(err(format!(
            "E2E counter signal {} must be 4 bits unsigned, not multiplexed",
            k.name
        )));
    }
    Ok(E2eLayout {
        data_id: data_id as u16,
        crc_byte: (c.start_bit / 8) as usize,
        crc_signal,
        counter_signal,
    })
}

fn compile_signal(
    dbc: &Dbc,
    m: &can_dbc::Message,
    message: &str,
    s: &can_dbc::Signal,
    kind: DbcKind,
) -> Result<SignalPlan, DbcError> {
    let name = attr_string(dbc.signal_attribute(m.id, &s.name, "SystemSignalLongSymbol"))
        .unwrap_or_else(|| s.name.clone());
    let err = |reason: String| DbcError::Layout {
        message: message.to_string(),
        signal: name.clone(),
        reason,
    };
    let len = u32::try_from(s.size).unwrap_or(u32::MAX);
    let value_kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
        None | Some(SignalExtendedValueType::SignedOrUnsignedInteger) => ValueKind::Integer,
        Some(SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
        Some(SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
    };
    let float_len = match value_kind {
        ValueKind::Integer => None,
        ValueKind::Float32 => Some(32),
        ValueKind::Float64 => Some(64),
    };
    if float_len.is_some_and(|l| l != len) {
        return Err(DbcError::Unsupported {
            message: message.to_string(),
            signal: name,
            what: format!("an IEEE float (SIG_VALTYPE_) of {len} bits"),
        });
    }
    let mux = match s.multiplexer_indicator {
        MultiplexIndicator::Plain => MuxRole::Plain,
        MultiplexIndicator::Multiplexor => MuxRole::Multiplexor,
        MultiplexIndicator::MultiplexedSignal(v)
        | MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => MuxRole::Multiplexed(v),
    };
    let start_bit = u32::try_from(s.start_bit).unwrap_or(u32::MAX);
    let byte_order = match s.byte_order {
        can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
        can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
    };
    let size = usize::try_from(m.size).unwrap_or(usize::MAX);
    if !bits::fits(byte_order, start_bit, len, size) {
        return Err(err(format!(
            "{len} bits from start bit {start_bit} do not fit in {size} bytes (1..64 bits)"
        )));
    }
    let usable = s.factor.is_finite() && s.offset.is_finite();
    if !usable || (s.factor == 0.0 && kind == DbcKind::Send) {
        return Err(err(format!(
            "factor {} / offset {} unusable",
            s.factor, s.offset
        )));
    }
    let signed = s.value_type == can_dbc::ValueType::Signed;
    let (raw_lo, raw_hi): (i128, i128) = if signed {
        (-(1i128 << (len - 1)), (1i128 << (len - 1)) - 1)
    } else {
        (0, (1i128 << len) - 1)
    };
    let choices: Vec<(i64, String)> = dbc
        .value_descriptions_for_signal(m.id, &s.name)
        .map(|v| v.iter().map(|d| (d.id, unescape(&d.description))).collect())
        .unwrap_or_default();
    let na = choices
        .iter()
        .find(|(_, d)| d.eq_ignore_ascii_case("NA") || d.eq_ignore_ascii_case("not_available"))
        .map(|(k, _)| *k);
    let na_raw = na.map(|k| (k as u64) & bits::mask(len));
    let (phys_lo, phys_hi) =
        physical_range(s, kind, value_kind, (raw_lo as f64, raw_hi as f64), na).map_err(err)?;
    Ok(SignalPlan {
        name,
        start_bit,
        len,
        byte_order,
        signed,
        factor: s.factor,
        offset: s.offset,
        unit: unescape(&s.unit),
        mux,
        na_raw,
        choices,
        phys_lo,
        phys_hi,
        value_kind,
        selector: None,
        pages: Vec::new(),
        comment: dbc.signal_comment(m.id, &s.name).map(unescape),
        raw_lo: raw_lo as f64,
        raw_hi: raw_hi as f64,
        word_shift: if size == 8 {
            bits::word_shift(byte_order, start_bit, len)
        } else {
            None
        },
        step_decimals: frac_digits(s.factor).max(frac_digits(s.offset)),
    })
}

/// Digits after the point in the shortest decimal form of `x`.
fn frac_digits(x: f64) -> usize {
    let t = x.abs().to_string();
    t.split_once('.').map_or(0, |(_, f)| f.len())
}

/// For each signal, the rank of its name among the distinct names (byte order).
fn name_ranks(signals: &[SignalPlan]) -> Vec<u32> {
    let mut names: Vec<&str> = signals.iter().map(|s| s.name.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    signals
        .iter()
        .map(|s| {
            names
                .binary_search(&s.name.as_str())
                .map_or(0, |i| i as u32)
        })
        .collect()
}

/// The valid physical range `[lo, hi]` of signal `s`: the DBC's minimum and maximum (none
/// when both are 0) within what the raw field `raw` spans, less the not-available raw value
/// `na` where it sits at an end. The error is the reason, for [`CodecError::Layout`]; a decode
/// database keeps limits a send database refuses and falls back to the raw span.
fn physical_range(
    s: &can_dbc::Signal,
    kind: DbcKind,
    value_kind: ValueKind,
    (raw_lo, raw_hi): (f64, f64),
    na: Option<i64>,
) -> Result<(f64, f64), String> {
    // Physical span of the raw range (factor may be negative).
    let (rep_lo, rep_hi) = match value_kind {
        ValueKind::Integer => {
            let a = raw_lo * s.factor + s.offset;
            let b = raw_hi * s.factor + s.offset;
            (a.min(b), a.max(b))
        }
        ValueKind::Float32 | ValueKind::Float64 => (f64::NEG_INFINITY, f64::INFINITY),
    };
    let (dmin, dmax) = (numeric(&s.min), numeric(&s.max));
    let (mut phys_lo, mut phys_hi) = if dmin == 0.0 && dmax == 0.0 {
        (rep_lo, rep_hi)
    } else if dmin > dmax {
        match kind {
            DbcKind::Send => return Err(format!("minimum {dmin} above maximum {dmax}")),
            // cantools keeps such limits; decoding does not use them.
            DbcKind::Decode => (rep_lo, rep_hi),
        }
    } else {
        (dmin.max(rep_lo), dmax.min(rep_hi))
    };
    if let (Some(k), DbcKind::Send) = (na, kind) {
        let na_phys = k as f64 * s.factor + s.offset;
        let step = s.factor.abs();
        if (na_phys - phys_hi).abs() < step / 2.0 {
            phys_hi -= step;
        } else if (na_phys - phys_lo).abs() < step / 2.0 {
            phys_lo += step;
        } else if na_phys > phys_lo && na_phys < phys_hi {
            return Err(format!(
                "not-available raw {k} (= {na_phys}) lies inside the valid range [{phys_lo}, {phys_hi}]"
            ));
        }
    }
    // Inverted (or NaN) limits: nothing the raw field holds is inside them.
    if phys_lo.partial_cmp(&phys_hi).is_none_or(|o| o.is_gt()) {
        match kind {
            DbcKind::Send => {
                return Err(format!(
                    "range [{dmin}, {dmax}] leaves nothing the raw field [{rep_lo}, {rep_hi}] can encode"
                ))
            }
            DbcKind::Decode => (phys_lo, phys_hi) = (rep_lo, rep_hi),
        }
    }
    Ok((phys_lo, phys_hi))
}

/// Reject two signals that occupy the same bit and can appear in the same frame.
fn check_overlap(name: &str, signals: &[SignalPlan], size: usize) -> Result<(), DbcError> {
    let occupancy = |s: &SignalPlan| {
        let mut d = vec![0u8; size];
        bits::insert(&mut d, s.byte_order, s.start_bit, s.len, u64::MAX);
        d
    };
    let maps: Vec<Vec<u8>> = signals.iter().map(occupancy).collect();
    for i in 0..signals.len() {
        for j in i + 1..signals.len() {
            let coexist = match (signals[i].mux, signals[j].mux) {
                (MuxRole::Multiplexed(a), MuxRole::Multiplexed(b)) => a == b,
                _ => true,
            };
            if coexist && maps[i].iter().zip(&maps[j]).any(|(a, b)| a & b != 0) {
                return Err(DbcError::Layout {
                    message: name.to_string(),
                    signal: signals[j].name.clone(),
                    reason: format!("overlaps signal {}", signals[i].name),
                });
            }
        }
    }
    Ok(())
}
