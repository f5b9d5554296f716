//! A candump log written by a thread of its own: the live service never waits for a reader.
//!
//! `log:-` into a pipe nobody drains, or `log:FIFO` whose reader sleeps, used to block the
//! service loop in `write` (no frames, no watchdog, SIGTERM ignored). Here the service loop
//! only appends lines to a buffer ([`DetachedLogSink::send`]) and, at each flush, hands the
//! buffer to the writer thread when that thread has finished the previous one. While the
//! writer is stuck, lines collect up to [`DetachedLogSink::BUFFER_BYTES`]; past that `send`
//! says [`BusError::WouldBlock`], exactly as a full CAN transmit queue does, so
//! [`super::queue::Output`] drops the oldest frames and counts them (`FramesDropped`). A
//! stall is logged once when it starts and once when it ends.
//!
//! The writer opens the file itself, so that opening a FIFO with no reader yet (which
//! blocks) does not block the service either. A write error ends the service at the next
//! `send` or `flush`: a closed reader (EPIPE) as [`BusError::OutputClosed`], anything else
//! (a full disk) as [`BusError::Io`]. At the end of a run, [`FrameSink::close`] waits a
//! bounded time for the last lines, then gives up on a reader that does not read.
//!
//! Offline runs (on the head's clock, as fast as possible) keep the plain blocking
//! [`super::candump::CandumpSink`]: there a slow disk must slow the run down, not drop frames.

use super::candump::append_line;
use super::{BusError, FrameSink, Timestamp};
use crate::codec::CanFrame;
use std::io::Write;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Opens the writer's destination, on the writer thread.
pub type OpenWriter = Box<dyn FnOnce() -> std::io::Result<Box<dyn Write + Send>> + Send>;

/// A `candump -L` log written from a thread of its own (see the module documentation).
pub struct DetachedLogSink {
    iface: String,
    what: String,
    pending: String,
    limit: usize,
    to_writer: Option<SyncSender<String>>,
    spare: Receiver<String>,
    reserve: Option<String>,
    failed: Arc<Mutex<Option<std::io::Error>>>,
    dead: Option<std::io::ErrorKind>,
    finished: Receiver<()>,
    stalled_since: Option<Instant>,
    dropped_in_stall: u64,
}

impl DetachedLogSink {
    /// Lines held while the writer is busy: about 1600 lines, several seconds of the
    /// gateway's output. Beyond it frames are refused (`WouldBlock`).
    pub const BUFFER_BYTES: usize = 64 * 1024;

    /// A sink writing lines naming `iface` to what `open` opens (on the writer thread);
    /// `what` names it in messages.
    pub fn spawn(open: OpenWriter, iface: &str, what: &str) -> Result<Self, BusError> {
        Self::with_limit(open, iface, what, Self::BUFFER_BYTES)
    }

    /// [`DetachedLogSink::spawn`] with another buffer limit (tests).
    pub fn with_limit(
        open: OpenWriter,
        iface: &str,
        what: &str,
        limit: usize,
    ) -> Result<Self, BusError> {
        let (to_writer, full) = mpsc::sync_channel::<String>(1);
        let (spare_tx, spare) = mpsc::channel::<String>();
        let (done_tx, finished) = mpsc::channel::<()>();
        let failed = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&failed);
        std::thread::Builder::new()
            .name("tldv-log-writer".into())
            .spawn(move || {
                let _done = done_tx; // dropped when the thread ends: `close` sees it
                let fail = |e: std::io::Error| {
                    if let Ok(mut f) = slot.lock() {
                        *f = Some(e);
                    }
                };
                let mut out = match open() {
                    Ok(o) => o,
                    Err(e) => return fail(e),
                };
                for mut buf in full {
                    if let Err(e) = out.write_all(buf.as_bytes()).and_then(|()| out.flush()) {
                        return fail(e);
                    }
                    buf.clear();
                    let _ = spare_tx.send(buf);
                }
            })
            .map_err(|source| BusError::Io {
                context: format!("starting the writer thread of {what}"),
                source,
            })?;
        Ok(DetachedLogSink {
            iface: iface.to_string(),
            what: what.to_string(),
            pending: String::with_capacity(limit.min(Self::BUFFER_BYTES)),
            limit,
            to_writer: Some(to_writer),
            spare,
            reserve: None,
            failed,
            dead: None,
            finished,
            stalled_since: None,
            dropped_in_stall: 0,
        })
    }

    /// The writer's error, once it has one.
    fn check(&mut self) -> Result<(), BusError> {
        if self.dead.is_none() {
            let e = self.failed.lock().ok().and_then(|mut f| f.take());
            if let Some(e) = e {
                self.dead = Some(e.kind());
                return Err(self.error(e));
            }
        }
        match self.dead {
            Some(kind) => Err(self.error(std::io::Error::from(kind))),
            None => Ok(()),
        }
    }

    fn error(&self, e: std::io::Error) -> BusError {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            BusError::OutputClosed {
                what: self.what.clone(),
            }
        } else {
            BusError::Io {
                context: format!("writing candump log {}", self.what),
                source: e,
            }
        }
    }

    /// Hands the pending lines to the writer if it is free; `true` when nothing is left.
    fn hand_over(&mut self) -> bool {
        if self.pending.is_empty() {
            return true;
        }
        let Some(tx) = &self.to_writer else {
            return false;
        };
        let next = self
            .reserve
            .take()
            .or_else(|| self.spare.try_recv().ok())
            .unwrap_or_default();
        let buf = std::mem::replace(&mut self.pending, next);
        match tx.try_send(buf) {
            Ok(()) => {
                if let Some(since) = self.stalled_since.take() {
                    tracing::info!(
                        "{} is read again after {:.1} s; {} frames dropped meanwhile",
                        self.what,
                        since.elapsed().as_secs_f64(),
                        self.dropped_in_stall
                    );
                    self.dropped_in_stall = 0;
                }
                true
            }
            Err(TrySendError::Full(buf) | TrySendError::Disconnected(buf)) => {
                // Keep the lines for the next try, and the empty buffer for the one after.
                self.reserve = Some(std::mem::replace(&mut self.pending, buf));
                false
            }
        }
    }
}

impl FrameSink for DetachedLogSink {
    fn send(&mut self, frame: &CanFrame, at: Timestamp) -> Result<(), BusError> {
        self.check()?;
        if self.pending.len() >= self.limit {
            if self.stalled_since.is_none() {
                self.stalled_since = Some(Instant::now());
                tracing::warn!(
                    "{} is not being read: {} bytes wait; frames are dropped (FramesDropped) \
                     until its reader reads again",
                    self.what,
                    self.pending.len()
                );
            }
            self.dropped_in_stall += 1;
            return Err(BusError::WouldBlock);
        }
        append_line(&mut self.pending, at, &self.iface, frame);
        Ok(())
    }

    fn flush(&mut self) -> Result<(), BusError> {
        self.check()?;
        self.hand_over();
        Ok(())
    }

    fn close(&mut self, within: Duration) -> Result<(), BusError> {
        let deadline = Instant::now() + within;
        self.check()?;
        while !self.hand_over() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
            self.check()?;
        }
        let left = self.pending.len();
        // No more lines: the writer ends once it has written what it holds.
        self.to_writer = None;
        let left_in_writer = match self
            .finished
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
        {
            Err(RecvTimeoutError::Disconnected) | Ok(()) => false,
            Err(RecvTimeoutError::Timeout) => true,
        };
        self.check()?;
        if left > 0 || left_in_writer {
            tracing::warn!(
                "{} was not read to the end: the last {} bytes (and what the writer holds) \
                 are not written",
                self.what,
                left
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::make_id;

    fn frame() -> CanFrame {
        CanFrame::new_data(make_id(0x123, false).unwrap(), &[0xDE, 0xAD]).unwrap()
    }

    const AT: Timestamp = Timestamp {
        secs: 1_700_000_000,
        micros: 5,
    };

    /// A writer that blocks until the test lets it go, then records what it got.
    struct Gate {
        go: Arc<(Mutex<bool>, std::sync::Condvar)>,
        got: Arc<Mutex<Vec<u8>>>,
        fail: Option<std::io::ErrorKind>,
    }

    impl Write for Gate {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            let (m, cv) = &*self.go;
            let mut open = m.lock().unwrap();
            while !*open {
                open = cv.wait(open).unwrap();
            }
            if let Some(k) = self.fail {
                return Err(k.into());
            }
            self.got.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    type Shared = (Arc<(Mutex<bool>, std::sync::Condvar)>, Arc<Mutex<Vec<u8>>>);

    fn gated(fail: Option<std::io::ErrorKind>, limit: usize) -> (DetachedLogSink, Shared) {
        let go = Arc::new((Mutex::new(false), std::sync::Condvar::new()));
        let got = Arc::new(Mutex::new(Vec::new()));
        let w = Gate {
            go: Arc::clone(&go),
            got: Arc::clone(&got),
            fail,
        };
        let sink = DetachedLogSink::with_limit(
            Box::new(move || Ok(Box::new(w) as _)),
            "vcan0",
            "test",
            limit,
        )
        .unwrap();
        (sink, (go, got))
    }

    fn open_gate(go: &Arc<(Mutex<bool>, std::sync::Condvar)>) {
        *go.0.lock().unwrap() = true;
        go.1.notify_all();
    }

    const LINE: &str = "(1700000000.000005) vcan0 123#DEAD\n";

    /// A writer that never returns: sends and flushes stay immediate, lines collect up to
    /// the limit, then `WouldBlock`; once the writer moves, every line taken is written.
    #[test]
    fn a_stalled_writer_never_blocks_and_refuses_past_the_limit() {
        let (mut s, (go, got)) = gated(None, 10 * LINE.len());
        let t0 = Instant::now();
        let mut taken = 0;
        let mut refused = 0;
        for _ in 0..100 {
            match s.send(&frame(), AT) {
                Ok(()) => taken += 1,
                Err(BusError::WouldBlock) => refused += 1,
                Err(e) => panic!("{e}"),
            }
            s.flush().unwrap();
        }
        // The first flush hands one line to the writer (stuck in write), the second one
        // more into the channel's one slot unless the writer has not taken the first yet
        // (scheduling); then ten lines fill the buffer and every later frame is refused.
        assert!((11..=12).contains(&taken), "{taken} taken");
        assert_eq!(taken + refused, 100);
        // Generous: nothing here waits, it is microseconds; a blocking write would hang.
        assert!(t0.elapsed() < Duration::from_secs(2));
        open_gate(&go);
        s.close(Duration::from_secs(5)).unwrap();
        assert_eq!(
            got.lock().unwrap().as_slice(),
            LINE.repeat(taken).as_bytes()
        );
    }

    /// EPIPE from the writer ends the sink with `OutputClosed`, not a broken pipe to ignore.
    #[test]
    fn a_closed_reader_is_output_closed() {
        let (mut s, (go, _)) = gated(Some(std::io::ErrorKind::BrokenPipe), 1 << 16);
        s.send(&frame(), AT).unwrap();
        s.flush().unwrap();
        open_gate(&go);
        let t0 = Instant::now();
        let e = loop {
            match s.send(&frame(), AT).and_then(|()| s.flush()) {
                Err(e) => break e,
                Ok(()) => std::thread::sleep(Duration::from_millis(1)),
            }
            assert!(t0.elapsed() < Duration::from_secs(5), "no error");
        };
        assert!(matches!(e, BusError::OutputClosed { .. }), "{e}");
        assert!(matches!(s.flush(), Err(BusError::OutputClosed { .. })));
    }

    /// `close` gives up on a writer that does not move, within the time given.
    #[test]
    fn close_is_bounded() {
        let (mut s, _gate) = gated(None, 1 << 16);
        s.send(&frame(), AT).unwrap();
        s.flush().unwrap();
        s.send(&frame(), AT).unwrap();
        let t0 = Instant::now();
        s.close(Duration::from_millis(100)).unwrap();
        // 100 ms asked; up to 2 s allowed for a loaded machine's scheduling.
        assert!(t0.elapsed() < Duration::from_secs(2));
    }

    /// A destination that cannot be opened is an error at the first send or flush.
    #[test]
    fn an_open_failure_is_reported() {
        let mut s = DetachedLogSink::spawn(
            Box::new(|| Err(std::io::Error::from(std::io::ErrorKind::PermissionDenied))),
            "vcan0",
            "nowhere",
        )
        .unwrap();
        let t0 = Instant::now();
        loop {
            if let Err(e) = s.send(&frame(), AT).and_then(|()| s.flush()) {
                assert!(matches!(e, BusError::Io { .. }), "{e}");
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(5), "no error");
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}
