//! The output queue: a bounded frame queue with a drop-oldest policy in front of
//! a [`FrameSink`], and the retry of a CAN interface that is down or gone.
//!
//! Owns the rules that keep the pipeline from ever blocking on the bus:
//! - every frame is queued; when the queue is full the *oldest* frame is dropped and counted;
//! - `flush` sends until the sink says would-block (ENOBUFS/EAGAIN), then leaves the rest
//!   queued for the next flush;
//! - an interface that is down (ENETDOWN, ENODEV, ENXIO) is logged once, then retried every
//!   `retry` by reopening the sink; frames older than `max_age` are dropped rather than
//!   sent late when it comes back (an ECU wants fresh values, not a burst of stale ones).
//!
//! - the sink's error frames (bus-off, error passive, restarts) keep [`Output::health`]
//!   current ([`Output::poll_health`]); a sink reopened after an outage starts error active.
//!
//! Other sink errors (a log file that cannot be written, a closed stdout) are returned: they
//! end the service.

use super::health::BusHealth;
use super::{BusError, FrameSink, Timestamp};
use crate::codec::CanFrame;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Boxed sink as the service holds it.
pub type BoxSink = Box<dyn FrameSink + Send>;

/// Reopens a sink (a CAN interface after it came back).
pub type Reopen = Box<dyn FnMut() -> Result<BoxSink, BusError> + Send>;

/// Output counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OutputStats {
    /// Frames handed to the sink.
    pub sent: u64,
    /// Frames dropped (queue full, or too old after an outage).
    pub dropped: u64,
    /// Times the interface went down.
    pub outages: u64,
}

/// Queue + sink + retry.
pub struct Output {
    sink: Option<BoxSink>,
    reopen: Option<Reopen>,
    queue: VecDeque<(Instant, Timestamp, CanFrame)>,
    capacity: usize,
    retry: Duration,
    max_age: Duration,
    next_retry: Option<Instant>,
    /// Counters.
    pub stats: OutputStats,
    /// The CAN controller's state, from the sink's error frames.
    pub health: BusHealth,
}

impl std::fmt::Debug for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Output")
            .field("queued", &self.queue.len())
            .field("down", &self.is_down())
            .field("stats", &self.stats)
            .finish()
    }
}

impl Output {
    /// An output over `sink` holding at most `capacity` frames; `reopen` (for CAN) is called
    /// every `retry` while the interface is down.
    pub fn new(sink: BoxSink, reopen: Option<Reopen>, capacity: usize, retry: Duration) -> Self {
        Output {
            sink: Some(sink),
            reopen,
            queue: VecDeque::with_capacity(capacity.max(1)),
            capacity: capacity.max(1),
            retry,
            max_age: Duration::from_millis(100),
            next_retry: None,
            stats: OutputStats::default(),
            health: BusHealth::new(),
        }
    }

    /// Read the sink's pending error frames into [`Output::health`] (never blocks).
    pub fn poll_health(&mut self, now: Instant) {
        if let Some(sink) = self.sink.as_mut() {
            sink.poll_health(&mut self.health, now);
        }
    }

    /// Whether the interface is currently down.
    pub(crate) fn is_down(&self) -> bool {
        self.next_retry.is_some()
    }

    /// Frames waiting.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// Queue one frame created at `now` with bus time `at`; drops the oldest when full.
    pub fn push(&mut self, frame: CanFrame, now: Instant, at: Timestamp) {
        if self.queue.len() == self.capacity {
            self.queue.pop_front();
            self.stats.dropped += 1;
        }
        self.queue.push_back((now, at, frame));
    }

    /// Send what the sink takes. Returns only errors that should end the service.
    pub fn flush(&mut self, now: Instant) -> Result<(), BusError> {
        if let Some(at) = self.next_retry {
            if now < at {
                return Ok(());
            }
            if let Some(reopen) = self.reopen.as_mut() {
                match reopen() {
                    Ok(s) => {
                        self.sink = Some(s);
                        self.health.on_reopened(now);
                    }
                    Err(e) => {
                        tracing::debug!("reopen failed: {}", crate::report::chain(&e));
                        self.next_retry = Some(now + self.retry);
                        self.drop_stale(now);
                        return Ok(());
                    }
                }
            }
        }
        let was_down = self.is_down();
        if was_down {
            self.drop_stale(now);
        }
        let Some(sink) = self.sink.as_mut() else {
            return Ok(());
        };
        while let Some((_, at, frame)) = self.queue.front() {
            match sink.send(frame, *at) {
                Ok(()) => {
                    self.queue.pop_front();
                    self.stats.sent += 1;
                    if self.next_retry.take().is_some() {
                        tracing::info!("CAN output resumed");
                    }
                }
                Err(BusError::WouldBlock) => break,
                Err(e @ BusError::InterfaceDown { .. }) => {
                    if !was_down {
                        self.stats.outages += 1;
                        tracing::warn!(
                            "{}; retrying every {} ms",
                            crate::report::chain(&e),
                            self.retry.as_millis()
                        );
                    }
                    self.next_retry = Some(now + self.retry);
                    break;
                }
                Err(BusError::BadFrame(m)) => {
                    tracing::error!("frame not sendable, dropped: {m}");
                    self.queue.pop_front();
                    self.stats.dropped += 1;
                }
                Err(e) => return Err(e),
            }
        }
        sink.flush()
    }

    /// The end of a run: send what the sink takes, then close it, waiting at most `within`
    /// for a sink that writes from a thread of its own ([`FrameSink::close`]).
    pub fn close(&mut self, now: Instant, within: Duration) -> Result<(), BusError> {
        self.flush(now)?;
        match self.sink.as_mut() {
            Some(sink) => sink.close(within),
            None => Ok(()),
        }
    }

    fn drop_stale(&mut self, now: Instant) {
        while self
            .queue
            .front()
            .is_some_and(|(t, _, _)| now.saturating_duration_since(*t) > self.max_age)
        {
            self.queue.pop_front();
            self.stats.dropped += 1;
        }
    }

    /// When the next retry is due, if the interface is down.
    pub(crate) fn next_retry(&self) -> Option<Instant> {
        self.next_retry
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::make_id;
    use embedded_can::Frame;
    use std::sync::{Arc, Mutex};

    /// A sink whose behaviour the test scripts: accept up to `room` frames per flush, or be down.
    #[derive(Clone, Default)]
    struct Scripted {
        state: Arc<Mutex<(usize, bool, Vec<CanFrame>)>>,
    }

    impl Scripted {
        /// First data byte of every frame accepted so far.
        fn sent_ids(&self) -> Vec<u8> {
            self.state
                .lock()
                .unwrap()
                .2
                .iter()
                .map(|f| f.data()[0])
                .collect()
        }
    }

    impl FrameSink for Scripted {
        fn send(&mut self, frame: &CanFrame, _at: Timestamp) -> Result<(), BusError> {
            let mut s = self.state.lock().unwrap();
            if s.1 {
                return Err(BusError::InterfaceDown {
                    iface: "vcan0".into(),
                    source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
                });
            }
            if s.0 == 0 {
                return Err(BusError::WouldBlock);
            }
            s.0 -= 1;
            s.2.push(*frame);
            Ok(())
        }
    }

    fn frame(i: u8) -> CanFrame {
        CanFrame::new_data(make_id(0x300, false).unwrap(), &[i]).unwrap()
    }

    #[test]
    fn full_tx_queue_drops_oldest_and_never_blocks() {
        let s = Scripted::default();
        let mut out = Output::new(Box::new(s.clone()), None, 4, Duration::from_millis(200));
        let now = Instant::now();
        for i in 0..10 {
            out.push(frame(i), now, Timestamp::default());
            out.flush(now).unwrap();
        }
        assert_eq!(out.queued(), 4);
        assert_eq!(out.stats.dropped, 6);
        s.state.lock().unwrap().0 = 100;
        out.flush(now).unwrap();
        let sent = s.sent_ids();
        assert_eq!(sent, vec![6, 7, 8, 9], "the newest frames survive");
    }

    #[test]
    fn interface_down_is_retried_and_resumes() {
        let s = Scripted::default();
        s.state.lock().unwrap().0 = 1000;
        s.state.lock().unwrap().1 = true;
        let reopened = Arc::new(Mutex::new(0));
        let (s2, r2) = (s.clone(), reopened.clone());
        let reopen: Reopen = Box::new(move || {
            *r2.lock().unwrap() += 1;
            Ok(Box::new(s2.clone()) as BoxSink)
        });
        let mut out = Output::new(
            Box::new(s.clone()),
            Some(reopen),
            16,
            Duration::from_millis(200),
        );
        let t0 = Instant::now();
        out.push(frame(1), t0, Timestamp::default());
        out.flush(t0).unwrap();
        assert!(out.is_down());
        assert_eq!(out.stats.outages, 1);
        // Before the retry time nothing is tried.
        out.flush(t0 + Duration::from_millis(100)).unwrap();
        assert_eq!(*reopened.lock().unwrap(), 0);
        // Still down at the retry: one outage, not two.
        out.flush(t0 + Duration::from_millis(200)).unwrap();
        assert_eq!(out.stats.outages, 1);
        s.state.lock().unwrap().1 = false;
        let t1 = t0 + Duration::from_millis(400);
        out.push(frame(2), t1, Timestamp::default());
        out.flush(t1).unwrap();
        assert!(!out.is_down());
        let sent = s.sent_ids();
        assert_eq!(
            sent,
            vec![2],
            "the 400 ms old frame was dropped, not sent late"
        );
        assert_eq!(out.stats.dropped, 1);
    }
}
