//! Which signals one payload carries: the multiplexer tree of [`super::mux`] evaluated on a
//! frame's bytes ([`MessagePlan::present_signals`]).

use super::plan::{MessagePlan, SignalPlan};
use super::FrameError;

#[derive(Clone, Copy, PartialEq)]
enum State {
    Unknown,
    Absent,
    Present,
}

impl MessagePlan {
    /// The signals a payload carries, in DBC order, for any multiplexing (nested, several
    /// switches, `SG_MUL_VAL_` ranges). Errors: payload shorter than the message, or a present
    /// switch whose value selects nothing.
    pub fn present_signals(&self, data: &[u8]) -> Result<Vec<&SignalPlan>, FrameError> {
        let mut out = Vec::with_capacity(self.signals.len());
        self.for_each_present(data, |_, s| out.push(s))?;
        Ok(out)
    }

    /// [`MessagePlan::present_signals`] without a vector: `f` gets the index and plan of each
    /// signal the payload carries, in DBC order, once the payload is known to be valid (on an
    /// error it is never called).
    pub fn for_each_present<'a>(
        &'a self,
        data: &[u8],
        mut f: impl FnMut(usize, &'a SignalPlan),
    ) -> Result<(), FrameError> {
        if data.len() < self.size {
            return Err(FrameError::ShortFrame {
                message: self.name.clone(),
                len: data.len(),
                need: self.size,
            });
        }
        let n = self.signals.len();
        if self
            .signals
            .iter()
            .all(|s| s.selector.is_none() && s.pages.is_empty())
        {
            // Not multiplexed: every signal, no switch to check.
            self.signals.iter().enumerate().for_each(|(i, s)| f(i, s));
            return Ok(());
        }
        // Most messages have few signals: their states live on the stack.
        let mut small = [State::Unknown; 64];
        let mut large = Vec::new();
        let state: &mut [State] = if n <= small.len() {
            &mut small[..n]
        } else {
            large.resize(n, State::Unknown);
            &mut large
        };
        // Each pass settles at least one more level of the tree; a cycle stays Unknown.
        for _ in 0..=n {
            let mut changed = false;
            for i in 0..n {
                if state[i] != State::Unknown {
                    continue;
                }
                let s = &self.signals[i];
                let new = match &s.selector {
                    None => State::Present,
                    Some(sel) => match state[sel.switch] {
                        State::Unknown => continue,
                        State::Absent => State::Absent,
                        State::Present => {
                            let sw = &self.signals[sel.switch];
                            match sw.mux_key(sw.decode_raw(data)) {
                                Some(k) if sel.contains(k) => State::Present,
                                _ => State::Absent,
                            }
                        }
                    },
                };
                state[i] = new;
                changed = true;
            }
            if !changed {
                break;
            }
        }
        for (i, s) in self.signals.iter().enumerate() {
            if state[i] != State::Present || s.pages.is_empty() {
                continue;
            }
            let raw = s.decode_raw(data);
            let ok = s
                .mux_key(raw)
                .is_some_and(|k| s.pages.iter().any(|&(lo, hi)| lo <= k && k <= hi));
            if !ok {
                return Err(FrameError::UnknownMux {
                    message: self.name.clone(),
                    value: raw,
                });
            }
        }
        for (i, (s, st)) in self.signals.iter().zip(state.iter()).enumerate() {
            if *st == State::Present {
                f(i, s);
            }
        }
        Ok(())
    }
}
