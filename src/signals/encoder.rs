//! [`GatewayEncoder`]: the signal table resolved against a loaded DBC, encoding
//! [`GatewaySignals`] into frames with no allocation; [`FrameBuf`] holds one kind's frames.

use super::table::{check_requirements, requirements_of, table, Fill, SignalSpec};
use super::values::{GatewaySignals, MessageKind};
use super::{msg_index, page_of, sig, DEFAULT_DBC};
use crate::codec::{
    e2e::AliveCounter, CanFrame, Database, DbcError, FrameError, MessagePlan, MuxRole,
};
use embedded_can::Id;

/// Most frames one [`MessageKind`] encodes to per cycle: the reference points (8), the
/// heads (8) or the Quality pages (8 with `[[heads]]`), whichever is more.
pub(crate) const MAX_FRAMES_PER_KIND: usize = if crate::vehicle::MAX_REFERENCE_POINTS > 8 {
    crate::vehicle::MAX_REFERENCE_POINTS
} else {
    8
};

/// Fixed-capacity output of one encode: no heap.
#[derive(Debug, Clone)]
pub struct FrameBuf {
    frames: [Option<CanFrame>; MAX_FRAMES_PER_KIND],
    len: usize,
}

impl Default for FrameBuf {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameBuf {
    /// An empty buffer.
    pub fn new() -> Self {
        Self {
            frames: [None; MAX_FRAMES_PER_KIND],
            len: 0,
        }
    }

    /// Frames of the last encode, in send order.
    pub fn frames(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames[..self.len].iter().flatten()
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn clear(&mut self) {
        self.len = 0;
    }

    fn push(&mut self, f: CanFrame) {
        if self.len < MAX_FRAMES_PER_KIND {
            self.frames[self.len] = Some(f);
            self.len += 1;
        }
    }
}

/// One table entry resolved to signal indices of its message.
#[derive(Debug, Clone, Copy)]
struct Slot {
    value: usize,
    valid: Option<usize>,
    fill: Fill,
}

/// One frame of a message: the multiplexer switch (signal index, value) if paged, and the
/// signals written on it.
#[derive(Debug, Clone)]
struct FramePlan {
    mux: Option<(usize, u64)>,
    slots: Vec<Slot>,
}

#[derive(Debug, Clone)]
struct KindPlan {
    msg: usize,
    counter: AliveCounter,
    frames: Vec<FramePlan>,
}

/// Encodes [`GatewaySignals`] into DBC frames; see the module docs.
#[derive(Debug, Clone)]
pub struct GatewayEncoder {
    db: Database,
    /// Per kind in [`MessageKind::ALL`] order; `None`: a `[[heads]]` kind of an encoder
    /// built without them.
    kinds: Vec<Option<KindPlan>>,
    fused: bool,
}

/// Signal `i` of `m` may be written on a frame with switch `mux`: a plain signal anywhere,
/// a multiplexed one only on its own page. The DBC could put, say, `Beam2Snr` on another
/// page than `Beam1Snr`; refuse that instead of sending it wrong.
fn check_page(m: &MessagePlan, i: usize, mux: Option<(usize, u64)>) -> Result<(), DbcError> {
    let s = &m.signals[i];
    let ok = match (s.mux, mux) {
        (MuxRole::Plain, _) => true,
        (MuxRole::Multiplexed(v), Some((_, p))) => v == p,
        _ => false,
    };
    if ok {
        return Ok(());
    }
    Err(DbcError::Layout {
        message: m.name.clone(),
        signal: s.name.clone(),
        reason: match mux {
            Some((_, p)) => format!("must be on multiplexer page {p} (or not multiplexed)"),
            None => "must not be multiplexed".into(),
        },
    })
}

/// The frames of `kind` in `m`, resolved from the signal table (with the `[[heads]]`
/// signals when `fused`).
fn plan_frames(
    kind: MessageKind,
    m: &MessagePlan,
    fused: bool,
) -> Result<Vec<FramePlan>, DbcError> {
    let entries = || table(fused).filter(move |s| s.message == kind);
    let pages = entries().filter_map(|s| s.page).max().map_or(0, |p| p + 1);
    let resolve = |s: &SignalSpec| -> Result<Slot, DbcError> {
        Ok(Slot {
            value: sig(m, s.name)?,
            valid: s.valid.map(|v| sig(m, v)).transpose()?,
            fill: s.fill,
        })
    };
    let mut frames = Vec::new();
    for page in (0..pages.max(1)).map(|p| (pages > 0).then_some(p)) {
        let mux = match page {
            None => None,
            Some(p) => {
                let first = entries()
                    .find(|s| s.page == Some(p))
                    .ok_or(DbcError::Layout {
                        message: m.name.clone(),
                        signal: String::new(),
                        reason: format!("the signal table has no entry on page {p}"),
                    })?;
                Some(page_of(m, first.name)?)
            }
        };
        let mut slots = Vec::new();
        for s in entries().filter(|s| s.page.is_none() || s.page == page) {
            let slot = resolve(s)?;
            // Entries on every frame must not be multiplexed; paged ones on their page.
            let on = if s.page.is_none() { None } else { mux };
            check_page(m, slot.value, on)?;
            if let Some(v) = slot.valid {
                check_page(m, v, on)?;
            }
            slots.push(slot);
        }
        if !fused {
            // A `[[heads]]` signal the DBC has on a frame that is sent anyway (YawRateSigma)
            // goes out as not available, never as a raw 0 that would read as a value.
            let absent = super::table::FUSED_SIGNALS
                .iter()
                .filter(|s| s.message == kind && s.page.is_none());
            for s in absent {
                if let (Some(value), Fill::Opt(_)) = (m.signal_index(s.name), s.fill) {
                    let valid = s.valid.and_then(|v| m.signal_index(v));
                    slots.push(Slot {
                        value,
                        valid,
                        fill: Fill::Opt(|_| None),
                    });
                }
            }
        }
        frames.push(FramePlan { mux, slots });
    }
    Ok(frames)
}

impl GatewayEncoder {
    /// Build from the embedded [`DEFAULT_DBC`].
    pub fn from_default_dbc() -> Result<Self, DbcError> {
        Self::new(Database::from_dbc_str(DEFAULT_DBC)?)
    }

    /// Check [`requirements`](super::requirements) against `db` and resolve every signal
    /// of [`SIGNALS`](super::SIGNALS).
    pub fn new(db: Database) -> Result<Self, DbcError> {
        Self::with_heads(db, false)
    }

    /// [`GatewayEncoder::new`], and with `fused` (a `[[heads]]` config) also the signals
    /// of [`FUSED_SIGNALS`](super::FUSED_SIGNALS), which the DBC must then have.
    pub fn with_heads(db: Database, fused: bool) -> Result<Self, DbcError> {
        check_requirements(&db, &requirements_of(fused))?;
        let mut kinds = Vec::with_capacity(MessageKind::ALL.len());
        for k in MessageKind::ALL {
            if k.is_fused() && !fused {
                kinds.push(None);
                continue;
            }
            let msg = msg_index(&db, k.message_name())?;
            let m = &db.messages()[msg];
            if k.needs_e2e() && m.e2e.is_none() {
                return Err(DbcError::Layout {
                    message: m.name.clone(),
                    signal: String::new(),
                    reason: format!(
                        "needs E2E protection (attribute {})",
                        crate::codec::plan::E2E_ATTRIBUTE
                    ),
                });
            }
            kinds.push(Some(KindPlan {
                msg,
                counter: AliveCounter::new(),
                frames: plan_frames(k, m, fused)?,
            }));
        }
        Ok(Self { db, kinds, fused })
    }

    /// Whether it encodes the `[[heads]]` signals.
    pub fn is_fused(&self) -> bool {
        self.fused
    }

    /// Whether it encodes `kind` (a `[[heads]]` kind only when fused).
    pub fn has(&self, kind: MessageKind) -> bool {
        self.kinds[kind.index()].is_some()
    }

    /// The compiled DBC.
    pub fn database(&self) -> &Database {
        &self.db
    }

    /// The message plan of a kind (`None` for a `[[heads]]` kind of an encoder built
    /// without them, see [`GatewayEncoder::has`]).
    pub fn message(&self, kind: MessageKind) -> Option<&MessagePlan> {
        let plan = self.kinds[kind.index()].as_ref()?;
        Some(&self.db.messages()[plan.msg])
    }

    /// CAN identifier of a kind (from the DBC; `None` as for [`GatewayEncoder::message`]).
    pub fn id(&self, kind: MessageKind) -> Option<Id> {
        self.message(kind).map(|m| m.id)
    }

    /// `GenMsgCycleTime` of a kind in ms, if the DBC sets one (`None` also for a kind it
    /// does not encode, see [`GatewayEncoder::has`]).
    pub fn cycle_time_ms(&self, kind: MessageKind) -> Option<u32> {
        self.message(kind).and_then(|m| m.cycle_time_ms)
    }

    /// `GenMsgSendType` of a kind, if the DBC sets one.
    pub(crate) fn send_type(&self, kind: MessageKind) -> Option<&str> {
        self.message(kind).and_then(|m| m.send_type.as_deref())
    }

    /// Encode one kind into `out` (cleared first), one frame per page. No allocation on
    /// success; fails only for a NaN in a value that is always there (distance, geometry)
    /// or a missing value with neither validity bit nor NA raw. `Some(NaN)` in an optional
    /// value is treated as `None`.
    pub fn encode(
        &mut self,
        kind: MessageKind,
        s: &GatewaySignals,
        out: &mut FrameBuf,
    ) -> Result<(), FrameError> {
        out.clear();
        let Some(plan) = self.kinds[kind.index()].as_mut() else {
            // A `[[heads]]` message without them: nothing to send.
            return Ok(());
        };
        let m = &self.db.messages()[plan.msg];
        let sg = &m.signals;
        for (i, frame) in (0..kind.repeats(s)).flat_map(|i| plan.frames.iter().map(move |f| (i, f)))
        {
            let mut f = m.new_frame();
            let d = f.data_mut();
            if let Some((switch, value)) = frame.mux {
                sg[switch].encode_raw(d, value);
            }
            for slot in &frame.slots {
                let value = &sg[slot.value];
                let opt = match slot.fill {
                    Fill::Opt(get) => Some(get(s)),
                    Fill::OptAt(get) => Some(get(s, i)),
                    Fill::Phys(get) => {
                        value.encode(d, get(s))?;
                        None
                    }
                    Fill::Raw(get) => {
                        value.encode_raw(d, get(s));
                        None
                    }
                    Fill::RawAt(get) => {
                        value.encode_raw(d, get(s, i));
                        None
                    }
                    Fill::Flag(get) => {
                        value.encode_raw(d, u64::from(get(s)));
                        None
                    }
                };
                if let Some(v) = opt {
                    let v = v.filter(|x| !x.is_nan());
                    if let Some(valid) = slot.valid {
                        sg[valid].encode_raw(d, u64::from(v.is_some()));
                    }
                    match v {
                        Some(x) => value.encode(d, x)?,
                        None if slot.valid.is_some() => value.encode_raw(d, 0),
                        None => value.encode_na(d)?,
                    }
                }
            }
            if m.e2e.is_some() {
                m.protect(f.data_mut(), plan.counter.advance());
            }
            out.push(f);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::make_id;
    use crate::signals::{AmbiguitySignals, DopplerSignal, VelocitySignals};
    use embedded_can::Frame;

    fn encoder() -> GatewayEncoder {
        GatewayEncoder::from_default_dbc().unwrap()
    }

    fn decode(enc: &GatewayEncoder, f: &CanFrame, name: &str) -> Option<f64> {
        let m = enc.database().message(f.id()).unwrap();
        let mux = m.check_payload(f.data()).unwrap();
        let s = m.active_signals(mux).find(|s| s.name == name)?;
        s.decode(f.data())
    }

    fn hex(f: &CanFrame) -> String {
        f.data().iter().map(|b| format!("{b:02X}")).collect()
    }

    #[test]
    fn velocity_roundtrip_validity_and_saturation() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let s = GatewaySignals {
            velocity: VelocitySignals {
                vx: Some(12.34),
                vy: Some(-400.0),
                vz: None,
                vz_assumed: true,
            },
            ..GatewaySignals::default()
        };
        enc.encode(MessageKind::Velocity, &s, &mut out).unwrap();
        assert_eq!(out.len(), 1);
        let f = out.frames().next().unwrap();
        // Tolerance: half a resolution step (0.01 m/s) of the DBC scale.
        assert!((decode(&enc, f, "Vx").unwrap() - 12.34).abs() <= 0.005);
        // Saturates at the DBC minimum instead of wrapping.
        assert_eq!(decode(&enc, f, "Vy"), Some(-327.68));
        assert_eq!(decode(&enc, f, "VzValid"), Some(0.0));
        assert_eq!(decode(&enc, f, "VxValid"), Some(1.0));
        assert_eq!(decode(&enc, f, "VzAssumed"), Some(1.0));
        let m = enc.message(MessageKind::Velocity).unwrap().clone();
        assert_eq!(m.crc_ok(f.data()), Some(true));
        assert_eq!(m.counter(f.data()), Some(0));
        enc.encode(MessageKind::Velocity, &s, &mut out).unwrap();
        assert_eq!(m.counter(out.frames().next().unwrap().data()), Some(1));
    }

    #[test]
    fn module_doc_sample_frame() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let mut s = GatewaySignals::default();
        s.velocity.vx = Some(12.34);
        enc.encode(MessageKind::Velocity, &s, &mut out).unwrap();
        let f = out.frames().next().unwrap();
        assert_eq!(f.raw_id(), (0x300, false));
        // As printed in the codec module docs (CRC 0x85 cross-checked with a bitwise CRC).
        assert_eq!(hex(f), "8510D20400000000");
    }

    #[test]
    fn multiplexed_kinds_yield_pages_with_one_counter_sequence() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let mut s = GatewaySignals::default();
        s.doppler[1] = DopplerSignal {
            hz: Some(7.25e6),
            snr_db: None,
        };
        s.quality.sigma_vx = Some(0.012);
        s.quality.beam_line_width_hz[1] = Some(71_930.0);
        s.quality.malformed_inputs = 2_000_000; // beyond the 20-bit field: saturates
        s.quality.ambiguity = AmbiguitySignals {
            state: 2,
            basis: 2,
            last_refusal: 3,
            implausible: 70_000, // beyond the 16-bit field: saturates
            ambiguous: 4,
            locks_lost: 1,
        };
        s.quality.head_clock = super::super::HeadClockSignals {
            jumps_ahead: 3,
            jumps_back: 0,
            reboots: 5_000, // beyond the 10-bit field: saturates
            stalls: 1,
        };
        enc.encode(MessageKind::Doppler, &s, &mut out).unwrap();
        let fs: Vec<CanFrame> = out.frames().copied().collect();
        assert_eq!(fs.len(), 3);
        let m = enc.message(MessageKind::Doppler).unwrap().clone();
        let counters: Vec<u8> = fs.iter().map(|f| m.counter(f.data()).unwrap()).collect();
        assert_eq!(counters, [0, 1, 2]);
        assert_eq!(decode(&enc, &fs[1], "Doppler2_Freq"), Some(7.25e6));
        assert_eq!(decode(&enc, &fs[1], "Doppler2_Snr"), None);
        assert_eq!(decode(&enc, &fs[0], "Doppler1_Valid"), Some(0.0));
        enc.encode(MessageKind::Quality, &s, &mut out).unwrap();
        let q: Vec<CanFrame> = out.frames().copied().collect();
        assert_eq!(q.len(), 7);
        // Line width step 100 Hz: exact to half a step; a beam without one reads NA.
        assert!((decode(&enc, &q[4], "Beam2LineWidth").unwrap() - 71_930.0).abs() <= 50.0);
        assert_eq!(decode(&enc, &q[4], "Beam1LineWidth"), None);
        // σ step 0.001 m/s: exact to half a step.
        assert!((decode(&enc, &q[1], "SigmaVx").unwrap() - 0.012).abs() <= 0.0005);
        assert_eq!(decode(&enc, &q[1], "SigmaVy"), None);
        // Counters are integers: exact, saturating at the field's 2^20 − 1.
        assert_eq!(decode(&enc, &q[3], "MalformedInputs"), Some(1_048_575.0));
        // Page 5: codes and counters exact, ImplausibleCount saturating at 2^16 − 1.
        for (name, want) in [
            ("AmbiguityState", 2.0),
            ("LockBasis", 2.0),
            ("LastRefusal", 3.0),
            ("ImplausibleCount", 65_535.0),
            ("AmbiguousCount", 4.0),
            ("LockLosses", 1.0),
        ] {
            assert_eq!(decode(&enc, &q[5], name), Some(want), "{name}");
        }
        // Page 6: head-clock faults, exact, HeadReboots saturating at 2^10 − 1.
        for (name, want) in [
            ("ClockJumpsAhead", 3.0),
            ("ClockJumpsBack", 0.0),
            ("HeadReboots", 1023.0),
            ("ClockStalls", 1.0),
        ] {
            assert_eq!(decode(&enc, &q[6], name), Some(want), "{name}");
        }
        enc.encode(MessageKind::Info, &s, &mut out).unwrap();
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn nan_distance_is_an_error_not_a_number() {
        let mut enc = encoder();
        let mut out = FrameBuf::new();
        let s = GatewaySignals {
            distance_m: f64::NAN,
            ..Default::default()
        };
        let e = enc.encode(MessageKind::Distance, &s, &mut out).unwrap_err();
        assert!(e.to_string().contains("Distance"), "{e}");
    }

    #[test]
    fn accessors_come_from_the_dbc() {
        let enc = encoder();
        assert_eq!(enc.cycle_time_ms(MessageKind::Velocity), Some(10));
        assert_eq!(enc.cycle_time_ms(MessageKind::Quality), Some(100));
        assert_eq!(enc.cycle_time_ms(MessageKind::Info), Some(1000));
        assert_eq!(enc.send_type(MessageKind::Angles), Some("Cyclic"));
        assert_eq!(enc.id(MessageKind::Info), make_id(0x305, false));
    }
}
