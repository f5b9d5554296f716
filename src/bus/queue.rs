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
//! - a queue that overflows while its sink is up (ENOBUFS from a full CAN transmit queue, a
//!   log nobody reads) is logged once when the burst starts and once when it ends, with the
//!   count; every drop is in `TLDV_Quality.FramesDropped`.
//!
//! Several targets (`output.target = ["can0", "log:drive.log"]`) each get a queue, a sink and
//! a retry of their own ([`Output::add_named`]): one that is down, full or slow never holds
//! up another. Other sink errors (a log file that cannot be written, a closed stdout) are
//! returned and end the service when the target is the only one; with several, the failed
//! target is logged and left, and the others go on.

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
    /// Frames handed to the sink (of the primary target, with several).
    pub sent: u64,
    /// Frames dropped (queue full, or too old after an outage), over all targets.
    pub dropped: u64,
    /// Times the interface went down, over all targets.
    pub outages: u64,
}

/// One target: its queue, sink, retry and counters.
struct Lane {
    what: String,
    sink: Option<BoxSink>,
    reopen: Option<Reopen>,
    queue: VecDeque<(Instant, Timestamp, CanFrame)>,
    next_retry: Option<Instant>,
    stats: OutputStats,
    /// Failed for good (with other targets still running): no more frames.
    failed: bool,
    /// A burst of drops on a full queue: its start and the drops in it, logged once.
    burst: Option<(Instant, u64)>,
}

/// Queue + sink + retry, for one target or several (each with its own queue: one that is
/// down, full or failed never holds up another).
pub struct Output {
    lanes: Vec<Lane>,
    capacity: usize,
    retry: Duration,
    max_age: Duration,
    /// Counters (sent: the primary target's; dropped and outages: all targets').
    pub stats: OutputStats,
    /// The CAN controller's state, from the sinks' error frames.
    pub health: BusHealth,
}

impl std::fmt::Debug for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Output")
            .field("targets", &self.lanes.len())
            .field("queued", &self.queued())
            .field("down", &self.is_down())
            .field("stats", &self.stats)
            .finish()
    }
}

impl Output {
    /// An output over `sink` holding at most `capacity` frames; `reopen` (for CAN) is called
    /// every `retry` while the interface is down.
    pub fn new(sink: BoxSink, reopen: Option<Reopen>, capacity: usize, retry: Duration) -> Self {
        let mut o = Output {
            lanes: Vec::new(),
            capacity: capacity.max(1),
            retry,
            max_age: Duration::from_millis(100),
            stats: OutputStats::default(),
            health: BusHealth::new(),
        };
        o.add_named("output", sink, reopen);
        o
    }

    /// Another target beside the first ones, named `what` in messages, with a queue of its
    /// own of the same capacity: every frame pushed goes to every target.
    pub fn add_named(&mut self, what: &str, sink: BoxSink, reopen: Option<Reopen>) {
        self.lanes.push(Lane {
            what: what.to_string(),
            sink: Some(sink),
            reopen,
            queue: VecDeque::with_capacity(self.capacity),
            next_retry: None,
            stats: OutputStats::default(),
            failed: false,
            burst: None,
        });
    }

    /// Names the first target in messages (it is `"output"` from [`Output::new`]).
    pub fn named(mut self, what: &str) -> Self {
        if let Some(l) = self.lanes.first_mut() {
            l.what = what.to_string();
        }
        self
    }

    /// Read the sinks' pending error frames into [`Output::health`] (never blocks).
    pub fn poll_health(&mut self, now: Instant) {
        for l in &mut self.lanes {
            if let Some(sink) = l.sink.as_mut() {
                sink.poll_health(&mut self.health, now);
            }
        }
    }

    /// Whether an interface is currently down.
    pub(crate) fn is_down(&self) -> bool {
        self.lanes.iter().any(|l| l.next_retry.is_some())
    }

    /// Frames waiting (the longest queue of all targets).
    pub fn queued(&self) -> usize {
        self.lanes.iter().map(|l| l.queue.len()).max().unwrap_or(0)
    }

    /// Each target's name and counters, primary first.
    pub fn target_stats(&self) -> Vec<(String, OutputStats, bool)> {
        self.lanes
            .iter()
            .map(|l| (l.what.clone(), l.stats, l.failed))
            .collect()
    }

    /// Queue one frame created at `now` with bus time `at` on every target; a full queue
    /// drops its oldest.
    pub fn push(&mut self, frame: CanFrame, now: Instant, at: Timestamp) {
        for l in self.lanes.iter_mut().filter(|l| !l.failed) {
            if l.queue.len() == self.capacity {
                l.queue.pop_front();
                l.stats.dropped += 1;
                if l.next_retry.is_none() {
                    l.note_drop(now);
                }
            }
            l.queue.push_back((now, at, frame));
        }
        self.sum();
    }

    /// Send what the sinks take. Returns only errors that should end the service: with one
    /// target its failure, with several the failure of the last one still running (a
    /// target that fails while another runs is logged and left).
    pub fn flush(&mut self, now: Instant) -> Result<(), BusError> {
        let several = self.lanes.len() > 1;
        let mut result = Ok(());
        for i in 0..self.lanes.len() {
            if self.lanes[i].failed {
                continue;
            }
            let (retry, max_age) = (self.retry, self.max_age);
            if let Err(e) = self.lanes[i].flush(now, retry, max_age, &mut self.health) {
                let running = self.lanes.iter().filter(|l| !l.failed).count();
                if !several || running <= 1 {
                    result = Err(e);
                    break;
                }
                let l = &mut self.lanes[i];
                tracing::error!(
                    "output {} failed, the other outputs go on: {}",
                    l.what,
                    crate::report::chain(&e)
                );
                l.failed = true;
                l.stats.dropped += l.queue.len() as u64;
                l.queue.clear();
            }
        }
        self.sum();
        result
    }

    /// The end of a run: send what the sinks take, then close them, waiting at most
    /// `within` for a sink that writes from a thread of its own ([`FrameSink::close`]).
    pub fn close(&mut self, now: Instant, within: Duration) -> Result<(), BusError> {
        self.flush(now)?;
        let several = self.lanes.len() > 1;
        let mut result = Ok(());
        for l in self.lanes.iter_mut().filter(|l| !l.failed) {
            if let Some(sink) = l.sink.as_mut() {
                if let Err(e) = sink.close(within) {
                    if several {
                        tracing::error!("closing output {}: {}", l.what, crate::report::chain(&e));
                    }
                    if result.is_ok() {
                        result = Err(e);
                    }
                }
            }
        }
        // With several outputs, one that could not be closed is logged; the run still ends
        // well if another took every frame.
        if several && self.lanes.iter().any(|l| !l.failed) {
            return Ok(());
        }
        result
    }

    fn sum(&mut self) {
        self.stats = OutputStats {
            sent: self.lanes.first().map_or(0, |l| l.stats.sent),
            dropped: self.lanes.iter().map(|l| l.stats.dropped).sum(),
            outages: self.lanes.iter().map(|l| l.stats.outages).sum(),
        };
    }

    /// When the next retry is due, if an interface is down.
    pub(crate) fn next_retry(&self) -> Option<Instant> {
        self.lanes.iter().filter_map(|l| l.next_retry).min()
    }
}

impl Lane {
    /// A frame dropped on a full queue: the first of a burst is logged (ENOBUFS on a CAN
    /// interface whose transmit queue is full, or a log nobody reads).
    fn note_drop(&mut self, now: Instant) {
        match &mut self.burst {
            Some((_, n)) => *n += 1,
            None => {
                tracing::warn!(
                    "output {}: transmit queue full (ENOBUFS or a stalled reader): the oldest \
                     frames are dropped and counted in TLDV_Quality.FramesDropped",
                    self.what
                );
                self.burst = Some((now, 1));
            }
        }
    }

    fn flush(
        &mut self,
        now: Instant,
        retry: Duration,
        max_age: Duration,
        health: &mut BusHealth,
    ) -> Result<(), BusError> {
        if let Some(at) = self.next_retry {
            if now < at {
                return Ok(());
            }
            if let Some(reopen) = self.reopen.as_mut() {
                match reopen() {
                    Ok(s) => {
                        self.sink = Some(s);
                        health.on_reopened(now);
                    }
                    Err(e) => {
                        tracing::debug!("reopen failed: {}", crate::report::chain(&e));
                        self.next_retry = Some(now + retry);
                        self.drop_stale(now, max_age);
                        return Ok(());
                    }
                }
            }
        }
        let was_down = self.next_retry.is_some();
        if was_down {
            self.drop_stale(now, max_age);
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
                        tracing::info!("CAN output {} resumed", self.what);
                    }
                }
                Err(BusError::WouldBlock) => break,
                Err(e @ BusError::InterfaceDown { .. }) => {
                    if !was_down {
                        self.stats.outages += 1;
                        tracing::warn!(
                            "{}; retrying every {} ms",
                            crate::report::chain(&e),
                            retry.as_millis()
                        );
                    }
                    self.next_retry = Some(now + retry);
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
        if self.queue.is_empty() {
            if let Some((since, n)) = self.burst.take() {
                tracing::info!(
                    "output {} takes frames again: {n} dropped in {:.1} s",
                    self.what,
                    now.saturating_duration_since(since).as_secs_f64()
                );
            }
        }
        sink.flush()
    }

    fn drop_stale(&mut self, now: Instant, max_age: Duration) {
        while self
            .queue
            .front()
            .is_some_and(|(t, _, _)| now.saturating_duration_since(*t) > max_age)
        {
            self.queue.pop_front();
            self.stats.dropped += 1;
        }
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

    /// A sink failing for good (a full disk) or down never stops a second target.
    #[test]
    fn one_failing_target_never_stops_another() {
        struct Broken;
        impl FrameSink for Broken {
            fn send(&mut self, _: &CanFrame, _: Timestamp) -> Result<(), BusError> {
                Err(BusError::Io {
                    context: "writing candump log /dev/full".into(),
                    source: std::io::Error::from_raw_os_error(libc::ENOSPC),
                })
            }
        }
        let good = Scripted::default();
        good.state.lock().unwrap().0 = 1000;
        let down = Scripted::default();
        down.state.lock().unwrap().1 = true;
        let mut out = Output::new(Box::new(Broken), None, 8, Duration::from_millis(200))
            .named("log:/dev/full");
        out.add_named("vcan1", Box::new(down.clone()), None);
        out.add_named("vcan0", Box::new(good.clone()), None);
        let t0 = Instant::now();
        for i in 0..20 {
            out.push(frame(i), t0, Timestamp::default());
            out.flush(t0).unwrap();
        }
        assert_eq!(good.sent_ids(), (0..20).collect::<Vec<_>>());
        let stats = out.target_stats();
        assert!(stats[0].2, "the broken target is marked failed");
        assert!(!stats[2].2);
        assert_eq!(stats[2].1.sent, 20);
        // The lone survivor failing ends the output as a single target does.
        let mut lone = Output::new(Box::new(Broken), None, 8, Duration::from_millis(200));
        lone.push(frame(0), t0, Timestamp::default());
        assert!(lone.flush(t0).is_err());
    }
}
