//! Start-up requirement check: every signal the gateway needs exists in the DBC with enough
//! range and fine enough resolution.

use super::plan::Database;
use std::fmt;

/// What the gateway needs of one signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalRequirement {
    /// Message name.
    pub message: &'static str,
    /// Signal name.
    pub signal: &'static str,
    /// The signal must reach down to at least this physical value.
    pub min: f64,
    /// The signal must reach up to at least this physical value.
    pub max: f64,
    /// The step (|factor|) must be at most this.
    pub resolution: f64,
}

/// One unmet requirement.
#[derive(Debug, Clone, PartialEq)]
pub enum RequirementFailure {
    /// The message is not in the DBC.
    MissingMessage {
        /// Message name.
        message: String,
    },
    /// The message lacks the signal.
    MissingSignal {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
    },
    /// The signal's encodable range does not cover what is needed.
    Range {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// Needed `[min, max]`.
        need: (f64, f64),
        /// Encodable `[min, max]` in the DBC.
        have: (f64, f64),
    },
    /// The signal's step is coarser than needed.
    Resolution {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// Needed step (at most).
        need: f64,
        /// Step in the DBC.
        have: f64,
    },
}

impl fmt::Display for RequirementFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::MissingMessage { message } => write!(f, "message {message} is missing"),
            Self::MissingSignal { message, signal } => {
                write!(f, "message {message} has no signal {signal}")
            }
            Self::Range {
                message,
                signal,
                need,
                have,
            } => write!(
                f,
                "{message}.{signal}: range [{}, {}] needed, DBC encodes only [{}, {}]",
                need.0, need.1, have.0, have.1
            ),
            Self::Resolution {
                message,
                signal,
                need,
                have,
            } => write!(
                f,
                "{message}.{signal}: resolution {need} or finer needed, DBC has {have}"
            ),
        }
    }
}

/// Check all requirements; every failure is listed, not only the first.
pub fn check(db: &Database, reqs: &[SignalRequirement]) -> Vec<RequirementFailure> {
    let mut out = Vec::new();
    for r in reqs {
        let Some(m) = db.message_by_name(r.message) else {
            let f = RequirementFailure::MissingMessage {
                message: r.message.into(),
            };
            if !out.contains(&f) {
                out.push(f);
            }
            continue;
        };
        let Some(s) = m.signals.iter().find(|s| s.name == r.signal) else {
            out.push(RequirementFailure::MissingSignal {
                message: r.message.into(),
                signal: r.signal.into(),
            });
            continue;
        };
        // Half a step of slack: a limit within rounding of the need is met.
        let slack = s.factor.abs() / 2.0;
        if s.phys_lo > r.min + slack || s.phys_hi < r.max - slack {
            out.push(RequirementFailure::Range {
                message: r.message.into(),
                signal: r.signal.into(),
                need: (r.min, r.max),
                have: (s.phys_lo, s.phys_hi),
            });
        }
        if s.factor.abs() > r.resolution * (1.0 + 1e-9) {
            out.push(RequirementFailure::Resolution {
                message: r.message.into(),
                signal: r.signal.into(),
                need: r.resolution,
                have: s.factor.abs(),
            });
        }
    }
    out
}
