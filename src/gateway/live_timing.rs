//! Re-processing a recorded drive on the live run's own timeline.
//!
//! Live, each frame carries the cycle filter's prediction to its send instant, and the
//! filter has taken in the measurements that had arrived by then. Re-processed on the head
//! clock ([`super::core::run_offline`]) the same recording gives frames at other instants
//! from a filter that has seen other measurements by then: within a bus step or two, but not
//! the same values. To give *the same* frames, `tldv run --record` writes beside the
//! recording the live run's timeline: when the gateway took each record in ([`TakenIn`]),
//! and when a tick sent frames and which record was then the newest taken in
//! ([`SendMark`]). [`run_offline_live`] takes records in and ticks at those instants, in
//! the live order, so the head-clock fit, the filter and the schedule see what they saw
//! live.
//!
//! The sidecar (`PATH.sends`, next to `PATH.vehicle.log`) is text, one line each:
//!
//! ```text
//! # tldv send instants v1: start, then `wall_ns sequence head_ns` per tick that sent frames
//! start 1766052900000000000
//! 1766052900010000213 - -
//! in 1766052900011000410 17 16000000
//! 1766052900020000874 17 16000000
//! ```
//!
//! `start` is the system time (ns since the Unix epoch) at which the live cycle schedule
//! started (its cyclic deadlines are start + k × period); `-` marks a tick before any
//! record; an `in` line is a record taken in (its sequence number and head time). All times
//! are on the gateway's own clock (the candump stamps'). A record without an `in` line (one
//! the recorder's queue dropped) is taken in at its receive time.
//! Commands (`tldv ctl`, `TLDV_Command`) are not replayed: the distance after a
//! reset differs, the velocities do not.

use super::core::{Core, RunSummary};
use super::pipeline::Pipeline;
use crate::bus::BusError;
use std::time::{Duration, Instant};

/// The first line of a send-instant file.
pub const HEADER: &str =
    "# tldv send instants v1: start, then `wall_ns sequence head_ns` per tick that sent frames";

/// The key of a head record: its sequence number and head time, as the record carries them
/// (before any head-clock repair).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordKey {
    /// Sequence number.
    pub sequence: u64,
    /// Head time (ns).
    pub head_time_ns: u64,
}

/// One tick of the live run that sent frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SendMark {
    /// System time of the tick (ns since the Unix epoch).
    pub wall_ns: u64,
    /// The newest record the gateway had taken in at the tick; `None` before the first.
    pub after: Option<RecordKey>,
}

impl SendMark {
    /// The mark's line (without the newline).
    pub fn to_line(&self, line: &mut String) {
        use std::fmt::Write;
        let _ = match self.after {
            Some(k) => write!(line, "{} {} {}", self.wall_ns, k.sequence, k.head_time_ns),
            None => write!(line, "{} - -", self.wall_ns),
        };
    }
}

/// When the live gateway took a record in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TakenIn {
    /// System time (ns since the Unix epoch) on the gateway's clock.
    pub wall_ns: u64,
    /// The record.
    pub key: RecordKey,
}

impl TakenIn {
    /// The line (without the newline).
    pub fn to_line(&self, line: &mut String) {
        use std::fmt::Write;
        let _ = write!(
            line,
            "in {} {} {}",
            self.wall_ns, self.key.sequence, self.key.head_time_ns
        );
    }
}

/// A send-instant file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TimelineError {
    /// The file cannot be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A line is not what the format says.
    #[error("{path}:{line}: {message}")]
    Line {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// The send instants of a live run: its schedule's start and its sending ticks, in order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Timeline {
    /// System time the live schedule started (ns since the Unix epoch).
    pub start_ns: u64,
    /// The ticks that sent frames.
    pub marks: Vec<SendMark>,
    /// The records taken in, in order.
    pub taken: Vec<TakenIn>,
}

impl Timeline {
    /// Parse the text of a send-instant file (`path` names it in errors).
    pub fn parse(text: &str, path: &str) -> Result<Timeline, TimelineError> {
        let bad = |line: usize, message: String| TimelineError::Line {
            path: path.to_string(),
            line,
            message,
        };
        let mut start = None;
        let (mut marks, mut taken) = (Vec::new(), Vec::new());
        for (i, l) in text.lines().enumerate() {
            let n = i + 1;
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = l.split_ascii_whitespace().collect();
            let num = |s: &str, what: &str| {
                s.parse::<u64>()
                    .map_err(|_| bad(n, format!("{what} `{s}` is not a whole number")))
            };
            match f.as_slice() {
                ["start", ns] => {
                    if start.replace(num(ns, "start")?).is_some() {
                        return Err(bad(n, "a second `start` line".into()));
                    }
                }
                ["in", wall, seq, head] => taken.push(TakenIn {
                    wall_ns: num(wall, "wall_ns")?,
                    key: RecordKey {
                        sequence: num(seq, "sequence")?,
                        head_time_ns: num(head, "head_ns")?,
                    },
                }),
                [wall, "-", "-"] => marks.push(SendMark {
                    wall_ns: num(wall, "wall_ns")?,
                    after: None,
                }),
                [wall, seq, head] => marks.push(SendMark {
                    wall_ns: num(wall, "wall_ns")?,
                    after: Some(RecordKey {
                        sequence: num(seq, "sequence")?,
                        head_time_ns: num(head, "head_ns")?,
                    }),
                }),
                _ => {
                    return Err(bad(
                        n,
                        format!(
                            "expected `wall_ns sequence head_ns`, `in wall_ns sequence head_ns` \
                             or `start NS`, found `{l}`"
                        ),
                    ))
                }
            }
            if start.is_none() {
                return Err(bad(n, "a send instant before the `start` line".into()));
            }
        }
        let start_ns = start.ok_or_else(|| bad(1, "no `start` line".into()))?;
        Ok(Timeline {
            start_ns,
            marks,
            taken,
        })
    }

    /// Read and parse the file at `path`.
    pub fn read(path: &std::path::Path) -> Result<Timeline, TimelineError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TimelineError::Io {
            path: p.clone(),
            source,
        })?;
        Timeline::parse(&text, &p)
    }
}

/// Run recorded records through `pipeline` and `core` on the live run's timeline: each
/// record when the live gateway took it in ([`TakenIn`]; else at its receive time), each
/// tick at its [`SendMark`] in the order the live gateway took them (a tick that came after
/// record k and before record k + 1 was taken in is replayed between them). `next(buf)` fills `buf` with the next record and returns its
/// receive time (ns since the Unix epoch), `Some(Err(e))` for an entry that could not be read
/// (counted as malformed), or `None` at the end. `core` must have been started at `base`,
/// which stands for `timeline.start_ns`.
pub fn run_offline_live<E: std::error::Error + 'static>(
    pipeline: &mut Pipeline,
    mut core: Core,
    base: Instant,
    timeline: &Timeline,
    mut next: impl FnMut(&mut Vec<u8>) -> Option<Result<u64, E>>,
) -> Result<RunSummary, BusError> {
    let at = |ns: u64| base + Duration::from_nanos(ns.saturating_sub(timeline.start_ns));
    let mut marks = timeline.marks.iter().peekable();
    let mut taken = timeline.taken.iter().peekable();
    let mut last: Option<RecordKey> = None;
    let mut t = base;
    let mut buf = Vec::new();
    while let Some(r) = next(&mut buf) {
        let recv = match r {
            Ok(ns) => ns,
            Err(e) => {
                core.on_malformed(&e, t);
                continue;
            }
        };
        let m = pipeline.process(&buf);
        // When live took it in: its `in` line (those of records the recording lacks are
        // passed over: sequence numbers grow), else its arrival.
        let when = match &m {
            Ok(m) => {
                let key = RecordKey {
                    sequence: m.sequence,
                    head_time_ns: m.head_time_ns,
                };
                while taken
                    .next_if(|x| x.key != key && x.key.sequence < key.sequence)
                    .is_some()
                {}
                taken.next_if(|x| x.key == key).map_or(recv, |x| x.wall_ns)
            }
            Err(_) => recv,
        };
        // Ticks taken before this record: those after the newest record taken in so far,
        // and any from before it was taken in (a mark whose record was not recorded: the
        // recorder's queue was full, or it is in the previous file of a rotation).
        while let Some(mk) = marks.next_if(|mk| mk.after == last || mk.wall_ns < when) {
            t = t.max(at(mk.wall_ns));
            core.tick(t)?;
        }
        t = t.max(at(when));
        match m {
            Ok(m) => {
                last = Some(RecordKey {
                    sequence: m.sequence,
                    head_time_ns: m.head_time_ns,
                });
                core.on_measurement(&m, t);
            }
            Err(e) => core.on_malformed(&e, t),
        }
    }
    for m in marks {
        t = t.max(at(m.wall_ns));
        core.tick(t)?;
    }
    core.output.flush(t)?;
    Ok(core.summary())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timeline_reads_back_what_the_marks_write() {
        let marks = [
            SendMark {
                wall_ns: 1_000_000_010,
                after: None,
            },
            SendMark {
                wall_ns: 1_000_000_020,
                after: Some(RecordKey {
                    sequence: 17,
                    head_time_ns: 16_000_000,
                }),
            },
        ];
        let taken = TakenIn {
            wall_ns: 1_000_000_015,
            key: RecordKey {
                sequence: 17,
                head_time_ns: 16_000_000,
            },
        };
        let mut text = format!("{HEADER}\nstart 1000000000\n");
        marks[0].to_line(&mut text);
        text.push('\n');
        taken.to_line(&mut text);
        text.push('\n');
        marks[1].to_line(&mut text);
        text.push('\n');
        let t = Timeline::parse(&text, "x.sends").unwrap();
        assert_eq!(t.start_ns, 1_000_000_000);
        assert_eq!(t.marks, marks);
        assert_eq!(t.taken, [taken]);
    }

    #[test]
    fn bad_lines_are_named_by_file_and_line() {
        let cases = [
            ("start 5\n12 x 3\n", "x.sends:2: sequence `x`"),
            (
                "12 - -\n",
                "x.sends:1: a send instant before the `start` line",
            ),
            ("# only a comment\n", "x.sends:1: no `start` line"),
            ("start 5\nstart 6\n", "x.sends:2: a second `start` line"),
            ("start 5\n1 2\n", "x.sends:2: expected"),
        ];
        for (text, want) in cases {
            let e = Timeline::parse(text, "x.sends").unwrap_err().to_string();
            assert!(e.starts_with(want), "{text:?}: {e}");
        }
    }
}
