//! When each output message leaves: cyclic at its DBC cycle time, or on measurement with a
//! rate limit.
//!
//! Owns the send plan and its timing rule. Cyclic messages are scheduled on absolute
//! deadlines (`next = previous deadline + period`), so they do not drift with processing
//! time; after a stall longer than one period the schedule restarts from now rather than
//! bursting. On-measurement messages become pending when a measurement arrives and leave
//! as soon as their minimum interval since the last send has passed.
//!
//! Pure: time comes in as `Instant` arguments.

use crate::signals::MessageKind;
use std::time::{Duration, Instant};

/// How one message is sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Every `period`.
    Cyclic(Duration),
    /// When a new measurement is ready, at most once per `min_interval`.
    OnMeasurement(Duration),
}

/// One planned message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Planned {
    /// Which message.
    pub kind: MessageKind,
    /// How it is sent.
    pub mode: Mode,
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    planned: Planned,
    next_due: Option<Instant>,
    last_sent: Option<Instant>,
}

/// The send schedule of all enabled messages.
#[derive(Debug, Clone)]
pub struct Schedule {
    entries: Vec<Entry>,
}

impl Schedule {
    /// A schedule starting at `start`: cyclic messages are first due at `start`.
    pub fn new(plan: &[Planned], start: Instant) -> Self {
        let entries = plan
            .iter()
            .map(|&planned| Entry {
                planned,
                next_due: matches!(planned.mode, Mode::Cyclic(_)).then_some(start),
                last_sent: None,
            })
            .collect();
        Schedule { entries }
    }

    /// A new measurement is ready at `now`: on-measurement messages become due, at the
    /// earliest when their rate limit allows.
    pub fn on_measurement(&mut self, now: Instant) {
        for e in &mut self.entries {
            if let Mode::OnMeasurement(min) = e.planned.mode {
                let earliest = e.last_sent.map_or(now, |t| (t + min).max(now));
                e.next_due = Some(e.next_due.map_or(earliest, |d| d.min(earliest)));
            }
        }
    }

    /// The earliest pending deadline.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.entries.iter().filter_map(|e| e.next_due).min()
    }

    /// Take every message due at `now` (calls `emit` for each, in plan order) and advance
    /// the schedule.
    pub(crate) fn take_due(&mut self, now: Instant, mut emit: impl FnMut(MessageKind)) {
        for e in &mut self.entries {
            let Some(due) = e.next_due else { continue };
            if due > now {
                continue;
            }
            emit(e.planned.kind);
            e.last_sent = Some(now);
            e.next_due = match e.planned.mode {
                Mode::Cyclic(period) => {
                    let next = due + period;
                    Some(if next <= now { now + period } else { next })
                }
                Mode::OnMeasurement(_) => None,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    fn plan() -> Vec<Planned> {
        vec![
            Planned {
                kind: MessageKind::Velocity,
                mode: Mode::Cyclic(10 * MS),
            },
            Planned {
                kind: MessageKind::Quality,
                mode: Mode::Cyclic(100 * MS),
            },
            Planned {
                kind: MessageKind::Angles,
                mode: Mode::OnMeasurement(5 * MS),
            },
        ]
    }

    fn run(s: &mut Schedule, now: Instant) -> Vec<MessageKind> {
        let mut v = vec![];
        s.take_due(now, |k| v.push(k));
        v
    }

    #[test]
    fn cyclic_messages_keep_absolute_time() {
        let t0 = Instant::now();
        let mut s = Schedule::new(&plan(), t0);
        let mut velocity = 0;
        let mut quality = 0;
        // Wake up 3 ms late every time: the schedule must not drift.
        for i in 0..100u32 {
            let now = t0 + i * 10 * MS + 3 * MS;
            for k in run(&mut s, now) {
                match k {
                    MessageKind::Velocity => velocity += 1,
                    MessageKind::Quality => quality += 1,
                    _ => {}
                }
            }
        }
        assert_eq!(velocity, 100);
        assert_eq!(quality, 10);
        assert_eq!(s.next_deadline(), Some(t0 + 1000 * MS));
    }

    #[test]
    fn a_stall_restarts_rather_than_bursts() {
        let t0 = Instant::now();
        let mut s = Schedule::new(&plan(), t0);
        run(&mut s, t0);
        let late = t0 + 55 * MS;
        let sent = run(&mut s, late);
        assert_eq!(
            sent.iter().filter(|k| **k == MessageKind::Velocity).count(),
            1
        );
        assert_eq!(s.next_deadline(), Some(late + 10 * MS));
    }

    #[test]
    fn on_measurement_is_rate_limited() {
        let t0 = Instant::now();
        let mut s = Schedule::new(&plan(), t0);
        run(&mut s, t0);
        s.on_measurement(t0 + MS);
        assert_eq!(run(&mut s, t0 + MS), vec![MessageKind::Angles]);
        // Second measurement 1 ms later: held until 5 ms after the last send.
        s.on_measurement(t0 + 2 * MS);
        assert!(run(&mut s, t0 + 2 * MS).is_empty());
        assert_eq!(s.next_deadline(), Some(t0 + 6 * MS));
        assert_eq!(run(&mut s, t0 + 6 * MS), vec![MessageKind::Angles]);
        // Without a new measurement nothing more is sent.
        assert!(!run(&mut s, t0 + 9 * MS).contains(&MessageKind::Angles));
    }
}
