//! Multiplexing beyond one switch: which signals a payload carries when multiplexers are
//! nested (`mNM`), several switches share a message, or `SG_MUL_VAL_` gives value ranges.
//!
//! Each signal may have a [`Selector`]: the switch signal it hangs under and the switch
//! values (ranges) that select it. The rules are cantools' (so that both read a file the same
//! way): if a message has exactly one signal marked `M` or `mNM`, every other marked signal
//! hangs under it, selected by its own `mN` value plus any `SG_MUL_VAL_` ranges; otherwise
//! each signal's switch and values come from `SG_MUL_VAL_` only. A signal with no selector
//! is always present; one whose switch is absent from the frame is absent too. A switch
//! value is the switch's raw value (its physical value, truncated, if it is scaled) and must
//! be one of the values that select a signal or name a `VAL_` entry, else the frame is an
//! [`super::FrameError::UnknownMux`] (decoding is [`super::demux`]'s).
//!
//! ```text
//! BO_ 200 Nested: 8 A
//!  SG_ Top M : 0|4@1+ (1,0) [0|15] "" A
//!  SG_ Inner m1M : 4|4@1+ (1,0) [0|15] "" A
//!  SG_ Leaf m2 : 8|8@1+ (1,0) [0|255] "" A
//! SG_MUL_VAL_ 200 Inner Top 1-1;
//! SG_MUL_VAL_ 200 Leaf Inner 2-3;
//! ```

use can_dbc::{Dbc, MultiplexIndicator};

/// Where a multiplexed signal hangs: its switch and the switch values that select it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Selector {
    /// Index of the switch signal in [`super::MessagePlan::signals`].
    pub switch: usize,
    /// Inclusive ranges of switch values that select the signal (sorted, merged).
    pub ranges: Vec<(u64, u64)>,
}

impl Selector {
    /// Whether switch value `v` selects the signal.
    pub fn contains(&self, v: u64) -> bool {
        self.ranges.iter().any(|&(lo, hi)| lo <= v && v <= hi)
    }
}

fn merge(mut r: Vec<(u64, u64)>) -> Vec<(u64, u64)> {
    r.sort_unstable();
    let mut out: Vec<(u64, u64)> = Vec::with_capacity(r.len());
    for (lo, hi) in r {
        match out.last_mut() {
            Some(last) if lo <= last.1.saturating_add(1) => last.1 = last.1.max(hi),
            _ => out.push((lo, hi)),
        }
    }
    out
}

/// Selectors for the signals of `m` (same order), by cantools' rules (see the module doc).
pub(crate) fn selectors(dbc: &Dbc, m: &can_dbc::Message) -> Vec<Option<Selector>> {
    let marked =
        |s: &can_dbc::Signal| !matches!(s.multiplexer_indicator, MultiplexIndicator::Plain);
    let is_switch = |s: &can_dbc::Signal| {
        matches!(
            s.multiplexer_indicator,
            MultiplexIndicator::Multiplexor
                | MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
        )
    };
    let switches: Vec<usize> = (0..m.signals.len())
        .filter(|&i| is_switch(&m.signals[i]))
        .collect();
    let single = match switches.as_slice() {
        [one] => Some(*one),
        _ => None,
    };
    let index = |name: &str| m.signals.iter().position(|s| s.name == name);
    // SG_MUL_VAL_ of this message: signal -> (switch name, ranges); a later line replaces an
    // earlier one for the same signal and switch, as in cantools.
    let ext: Vec<&can_dbc::ExtendedMultiplex> = dbc
        .extended_multiplex
        .iter()
        .filter(|e| e.message_id == m.id)
        .collect();
    let ranges_for = |signal: &str, switch: &str| -> Vec<(u64, u64)> {
        ext.iter()
            .rev()
            .find(|e| e.signal_name == signal && e.multiplexor_signal_name == switch)
            .map(|e| {
                e.mappings
                    .iter()
                    .filter(|r| r.min_value <= r.max_value)
                    .map(|r| (r.min_value, r.max_value))
                    .collect()
            })
            .unwrap_or_default()
    };
    let switch_of = |signal: &str| {
        ext.iter()
            .rev()
            .find(|e| e.signal_name == signal)
            .map(|e| e.multiplexor_signal_name.as_str())
    };
    m.signals
        .iter()
        .enumerate()
        .map(|(i, s)| {
            if !marked(s) {
                return None;
            }
            let (switch, mut ranges) = match single {
                Some(sw) if sw == i => return None,
                Some(sw) => {
                    let mut r = ranges_for(&s.name, &m.signals[sw].name);
                    if let MultiplexIndicator::MultiplexedSignal(v) = s.multiplexer_indicator {
                        r.push((v, v));
                    }
                    (sw, r)
                }
                None => {
                    let name = switch_of(&s.name)?;
                    (index(name)?, ranges_for(&s.name, name))
                }
            };
            if switch == i {
                return None;
            }
            ranges = merge(ranges);
            // A signal under a switch with no selecting values is never present (cantools).
            Some(Selector { switch, ranges })
        })
        .collect()
}

/// For each switch (by index), the values that select something: the selectors' ranges
/// expanded plus the switch's own `VAL_` keys. Very wide ranges are kept as ranges.
pub(crate) fn switch_pages(
    choices: &[(i64, String)],
    sel: &[Option<Selector>],
    i: usize,
) -> Vec<(u64, u64)> {
    let mut r: Vec<(u64, u64)> = sel
        .iter()
        .flatten()
        .filter(|s| s.switch == i)
        .flat_map(|s| s.ranges.iter().copied())
        .collect();
    r.extend(
        choices
            .iter()
            .filter_map(|(k, _)| u64::try_from(*k).ok())
            .map(|k| (k, k)),
    );
    merge(r)
}

#[cfg(test)]
mod tests {
    use crate::codec::{Database, DbcKind};

    /// The node list and message of the nested-multiplexing DBC (after [`dbc`]'s header).
    const NESTED: &str = r#"BO_ 200 Nested: 8 A
 SG_ Top M : 0|4@1+ (1,0) [0|15] "" A
 SG_ Inner m1M : 4|4@1+ (1,0) [0|15] "" A
 SG_ Leaf m2 : 8|8@1+ (1,0) [0|255] "" A
 SG_ Other m0 : 8|8@1+ (1,0) [0|255] "" A
 SG_ Always : 16|8@1+ (1,0) [0|255] "" A
SG_MUL_VAL_ 200 Inner Top 1-1;
SG_MUL_VAL_ 200 Leaf Inner 2-3;
SG_MUL_VAL_ 200 Other Top 0-0, 5-6;
"#;

    /// A DBC file of node `A` with the messages and attributes `body`.
    fn dbc(body: &str) -> String {
        format!("VERSION \"\"\nNS_ :\nBS_:\nBU_: A\n{body}")
    }

    fn names(db: &Database, data: [u8; 8]) -> Result<Vec<String>, String> {
        db.messages()[0]
            .present_signals(&data)
            .map(|v| v.iter().map(|s| s.name.clone()).collect())
            .map_err(|e| e.to_string())
    }

    #[test]
    fn nested_and_ranges() {
        let db = Database::from_dbc_str_kind(&dbc(NESTED), DbcKind::Decode).unwrap();
        assert_eq!(
            names(&db, [0x21, 9, 0, 0, 0, 0, 0, 0]).unwrap(),
            ["Top", "Inner", "Leaf", "Always"]
        );
        assert_eq!(
            names(&db, [0x31, 9, 0, 0, 0, 0, 0, 0]).unwrap(),
            ["Top", "Inner", "Leaf", "Always"]
        );
        assert_eq!(
            names(&db, [0x06, 9, 0, 0, 0, 0, 0, 0]).unwrap(),
            ["Top", "Other", "Always"]
        );
        // Inner = 4 selects nothing: an error, as in cantools.
        assert!(names(&db, [0x41, 0, 0, 0, 0, 0, 0, 0])
            .unwrap_err()
            .contains("multiplexer value 4"));
        // Top = 3 selects nothing.
        assert!(names(&db, [0x03, 0, 0, 0, 0, 0, 0, 0]).is_err());
    }

    #[test]
    fn value_named_only_in_val_table_decodes_the_switch() {
        let text = r#"BO_ 1 M: 2 A
 SG_ Sel M : 0|8@1+ (1,0) [0|0] "" A
 SG_ X m0 : 8|8@1+ (1,0) [0|0] "" A
VAL_ 1 Sel 0 "zero" 7 "seven_no_signals" ;
"#;
        let db = Database::from_dbc_str_kind(&dbc(text), DbcKind::Decode).unwrap();
        let m = &db.messages()[0];
        let p = m.present_signals(&[7, 1]).unwrap();
        assert_eq!(
            p.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
            ["Sel"]
        );
        assert!(m.present_signals(&[8, 1]).is_err());
    }
}
