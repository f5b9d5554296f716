//! Frame sinks and sources: SocketCAN, candump logs, in-memory.
//!
//! [`FrameSink`] is what the service writes to. `send` never blocks the pipeline: a full
//! queue returns [`BusError::WouldBlock`] at once, which the caller counts (the
//! `FramesDropped` signal) and moves on. Sinks:
//! - [`socketcan::SocketCanSink`]: a non-blocking raw CAN (FD-capable) socket. Linux returns
//!   `ENOBUFS` (not `EAGAIN`) when the interface's transmit queue (`txqueuelen`) is full,
//!   because CAN sockets do not block on a full device queue; both map to `WouldBlock`.
//!   `ENETDOWN`/`ENODEV`/`ENXIO` map to [`BusError::InterfaceDown`], which the service retries.
//! - [`candump::CandumpSink`]: `candump -L` log lines, as `canplayer` replays them:
//!   ```text
//!   (1700000000.123456) vcan0 123#DEADBEEF
//!   (1700000000.123789) vcan0 12345678#0102
//!   (1700000000.124000) vcan0 123##1DEADBEEF00112233
//!   ```
//!   (`##` marks CAN FD, followed by one hex digit of flags: 1 = BRS, 2 = ESI.)
//! - [`detached::DetachedLogSink`]: the same lines written by a thread of its own, so a
//!   stalled reader (a pipe or FIFO nobody drains) never blocks the service: it fills a
//!   bounded buffer, then `send` says `WouldBlock` and the frames are dropped and counted.
//! - [`memory::MemorySink`]: in-memory, optionally bounded, for tests.
//!
//! [`queue::Output`] is the bounded drop-oldest queue in front of a sink, with the retry of a
//! CAN interface that is down.
//!
//! [`health::BusHealth`] holds the output controller's state (bus-off, error passive) from
//! the error frames a sink reads ([`FrameSink::poll_health`]).
//!
//! Sources: [`candump::CandumpReader`] (any `BufRead`; errors name the line) and
//! [`socketcan::SocketCanSource`] (tokio).

pub mod candump;
pub mod detached;
pub mod health;
pub mod memory;
pub mod queue;
pub mod socketcan;

use crate::codec::CanFrame;
use std::fmt;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Wall-clock time of a frame: seconds and microseconds since the Unix epoch (the candump
/// log resolution).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp {
    /// Whole seconds since 1970-01-01 UTC.
    pub secs: u64,
    /// Microseconds, 0..=999_999.
    pub micros: u32,
}

impl Timestamp {
    /// From a duration since the epoch (truncated to µs).
    pub fn from_duration(d: Duration) -> Self {
        Self {
            secs: d.as_secs(),
            micros: d.subsec_micros(),
        }
    }

    /// The current system time (the epoch if the clock is before 1970).
    pub fn now() -> Self {
        Self::from_system_time(SystemTime::now())
    }

    /// From a system time (the epoch if before 1970).
    pub(crate) fn from_system_time(t: SystemTime) -> Self {
        Self::from_duration(t.duration_since(UNIX_EPOCH).unwrap_or_default())
    }

    /// As a duration since the epoch.
    pub(crate) fn as_duration(&self) -> Duration {
        Duration::new(self.secs, self.micros * 1000)
    }

    /// As fractional seconds.
    pub fn as_secs_f64(&self) -> f64 {
        self.secs as f64 + f64::from(self.micros) * 1e-6
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:010}.{:06}", self.secs, self.micros)
    }
}

/// Where frames go. Implementations must not block: a full queue is
/// [`BusError::WouldBlock`], returned at once.
pub trait FrameSink {
    /// Queue one frame; `at` is its send time (used by logs, ignored by a live bus).
    fn send(&mut self, frame: &CanFrame, at: Timestamp) -> Result<(), BusError>;

    /// Push buffered output out (files); a no-op for a live bus.
    fn flush(&mut self) -> Result<(), BusError> {
        Ok(())
    }

    /// Feed what the bus reported about itself since the last call (error frames) into
    /// `health`, at `now`; never blocks. A no-op for sinks without a CAN controller.
    fn poll_health(&mut self, _health: &mut health::BusHealth, _now: std::time::Instant) {}

    /// The last flush at the end of a run: like [`FrameSink::flush`], and a sink that writes
    /// from a thread of its own waits at most `within` for it to finish.
    fn close(&mut self, _within: Duration) -> Result<(), BusError> {
        self.flush()
    }
}

impl<S: FrameSink + ?Sized> FrameSink for Box<S> {
    fn send(&mut self, frame: &CanFrame, at: Timestamp) -> Result<(), BusError> {
        (**self).send(frame, at)
    }

    fn flush(&mut self) -> Result<(), BusError> {
        (**self).flush()
    }

    fn poll_health(&mut self, health: &mut health::BusHealth, now: std::time::Instant) {
        (**self).poll_health(health, now)
    }

    fn close(&mut self, within: Duration) -> Result<(), BusError> {
        (**self).close(within)
    }
}

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The transmit queue is full (ENOBUFS/EAGAIN, or a bounded in-memory sink): the frame
    /// was not sent. Count it and go on.
    #[error("transmit queue full, frame dropped")]
    WouldBlock,
    /// The interface is down or gone; retry later.
    #[error("CAN interface {iface} is down or missing")]
    InterfaceDown {
        /// Interface name.
        iface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Any other I/O error, with what was being done.
    #[error("{context}")]
    Io {
        /// What failed, e.g. "writing candump log out.log".
        context: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The reader of an output (a pipe, a FIFO) went away (EPIPE): nothing more can be
    /// written. Not a broken pipe to shrug off: the service ends with an error, so that
    /// systemd's `Restart=on-failure` restarts it.
    #[error("{what} closed: its reader went away (broken pipe)")]
    OutputClosed {
        /// The output, e.g. "stdout" or the FIFO's path.
        what: String,
    },
    /// A line of a candump log could not be parsed.
    #[error("candump log line {line}: {reason}: {text:?}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
        /// The offending line (truncated to 80 characters).
        text: String,
    },
    /// The bus delivered an error frame (reported, not decoded).
    #[error("CAN error frame received (error class bits {0:#X})")]
    ErrorFrame(u32),
    /// A frame that does not fit the codec's frame type.
    #[error("unusable frame from the bus: {0}")]
    BadFrame(String),
}
