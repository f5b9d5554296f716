//! Liveness for the systemd watchdog: `WATCHDOG=1` only while every stage makes progress.
//!
//! Three stages beat a shared [`Progress`]:
//! - [`Stage::Input`]: the head input task is being polled: its heartbeat
//!   ([`super::input::Heartbeat`], every [`beat_period`]) runs in the same `select!` as its
//!   body, so an input that is quiet because the head is quiet is alive; one blocked inside
//!   a call is not;
//! - [`Stage::Schedule`]: the service loop ran a schedule tick (cyclic messages are due every
//!   few ms, so a live loop ticks all the time);
//! - [`Stage::Output`]: a flush of the bus output returned (a sink that blocks stops it).
//!
//! [`run`] checks them every half watchdog interval and sends `WATCHDOG=1` only when all
//! three advanced since the previous check; otherwise it logs the stuck stage (once per
//! stall) and stays silent, so systemd kills and restarts the gateway after `WatchdogSec`.
//! The check runs on its own thread, so a runtime whose workers are all blocked (a
//! deadlock) stops the beats too rather than the watchdog.

use crate::service::sdnotify::Notifier;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A stage of the gateway whose progress the watchdog requires.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The input task's loop.
    Input = 0,
    /// The service loop's schedule ticks.
    Schedule = 1,
    /// Flushes of the bus output.
    Output = 2,
}

impl Stage {
    const ALL: [Stage; 3] = [Stage::Input, Stage::Schedule, Stage::Output];

    /// Name for logs.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Input => "input task",
            Stage::Schedule => "schedule",
            Stage::Output => "bus output",
        }
    }
}

/// Progress counters, one per [`Stage`]; cheap to beat from any thread.
#[derive(Debug, Default)]
pub struct Progress {
    beats: [AtomicU64; 3],
    checks: AtomicU64,
    stopped: AtomicBool,
}

impl Progress {
    /// A shared set of counters.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// `stage` made progress.
    pub fn beat(&self, stage: Stage) {
        self.beats[stage as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// Beats of `stage` so far.
    pub fn beats(&self, stage: Stage) -> u64 {
        self.beats[stage as usize].load(Ordering::Relaxed)
    }

    /// Checks the watchdog thread has made so far.
    pub fn checks(&self) -> u64 {
        self.checks.load(Ordering::Relaxed)
    }

    /// The service is shutting down: the watchdog thread ends.
    pub fn stop(&self) {
        self.stopped.store(true, Ordering::Relaxed);
    }

    fn is_stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }
}

/// Compares successive snapshots of a [`Progress`].
#[derive(Debug, Default)]
pub struct Monitor {
    last: [u64; 3],
}

impl Monitor {
    /// A monitor whose first check needs one beat of every stage.
    pub fn new() -> Self {
        Self::default()
    }

    /// `Ok` when every stage advanced since the previous check; otherwise the first that
    /// did not.
    pub fn check(&mut self, p: &Progress) -> Result<(), Stage> {
        let now = Stage::ALL.map(|s| p.beats(s));
        let stuck = Stage::ALL
            .into_iter()
            .find(|s| now[*s as usize] == self.last[*s as usize]);
        self.last = now;
        stuck.map_or(Ok(()), Err)
    }
}

/// How often the head input beats [`Stage::Input`] for a watchdog `timeout`: four beats per
/// check (checks are every `timeout / 2`), so one late beat never looks like a stall.
pub fn beat_period(timeout: Duration) -> Duration {
    (timeout / 8).max(Duration::from_millis(1))
}

/// Send `WATCHDOG=1` every `timeout / 2` while all stages progress, until
/// [`Progress::stop`]. Runs on a thread of its own; returns its handle.
pub fn spawn(
    notifier: Arc<Notifier>,
    progress: Arc<Progress>,
    timeout: Duration,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("tldv-watchdog".into())
        .spawn(move || run(&notifier, &progress, timeout / 2))
}

/// The watchdog loop (see [`spawn`]), checking every `period`.
pub fn run(notifier: &Notifier, progress: &Progress, period: Duration) {
    let mut monitor = Monitor::new();
    let mut stalled: Option<Stage> = None;
    let step = period
        .min(Duration::from_millis(50))
        .max(Duration::from_millis(1));
    loop {
        // Sleep in small steps so a stop is noticed promptly.
        let mut slept = Duration::ZERO;
        while slept < period {
            if progress.is_stopped() {
                return;
            }
            std::thread::sleep(step);
            slept += step;
        }
        let verdict = monitor.check(progress);
        progress.checks.fetch_add(1, Ordering::Relaxed);
        match verdict {
            Ok(()) => {
                if let Some(s) = stalled.take() {
                    tracing::info!("watchdog: the {} is making progress again", s.name());
                }
                if let Err(e) = notifier.watchdog() {
                    tracing::warn!("watchdog: {}", crate::report::chain(&e));
                }
            }
            Err(s) => {
                if stalled != Some(s) {
                    tracing::error!(
                        "watchdog: the {} made no progress for {period:?}; not notifying systemd",
                        s.name()
                    );
                    stalled = Some(s);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stage_must_beat_between_checks() {
        let p = Progress::new();
        let mut m = Monitor::new();
        assert_eq!(m.check(&p), Err(Stage::Input));
        p.beat(Stage::Input);
        p.beat(Stage::Schedule);
        assert_eq!(m.check(&p), Err(Stage::Output));
        for s in Stage::ALL {
            p.beat(s);
        }
        assert_eq!(m.check(&p), Ok(()));
        p.beat(Stage::Input);
        p.beat(Stage::Output);
        assert_eq!(m.check(&p), Err(Stage::Schedule));
    }

    /// The watchdog thread against a fake NOTIFY_SOCKET: datagrams while all stages beat,
    /// none once the input stops, none after `stop`.
    #[test]
    fn watchdog_notifies_only_while_all_stages_progress() {
        use std::os::unix::net::UnixDatagram;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify.sock");
        let listener = UnixDatagram::bind(&path).unwrap();
        listener.set_nonblocking(true).unwrap();
        let notifier = Arc::new(Notifier::new(path.as_os_str()).unwrap());
        let p = Progress::new();
        // 20 ms timeout → checks every 10 ms.
        let h = spawn(notifier, p.clone(), Duration::from_millis(20)).unwrap();
        let count = |l: &UnixDatagram| {
            let mut buf = [0u8; 64];
            let mut n = 0;
            while let Ok(k) = l.recv(&mut buf) {
                assert_eq!(&buf[..k], b"WATCHDOG=1");
                n += 1;
            }
            n
        };
        let beat_for = |stages: &[Stage], ms: u64| {
            for _ in 0..ms {
                for s in stages {
                    p.beat(*s);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        };
        // Beat every stage until 5 checks have passed: each of them notifies.
        let wait_checks = |n: u64, stages: &[Stage]| {
            let until = p.checks() + n;
            while p.checks() < until {
                beat_for(stages, 1);
            }
        };
        wait_checks(5, &Stage::ALL);
        let alive = count(&listener);
        assert!(alive >= 4, "{alive} notifications in 5 checks while alive");
        // The input stops. The first check after may still see its last beat; from the
        // second on none may notify.
        let others = [Stage::Schedule, Stage::Output];
        wait_checks(2, &others);
        count(&listener);
        wait_checks(5, &others);
        assert_eq!(count(&listener), 0, "notified while the input was stuck");
        // It resumes.
        wait_checks(3, &Stage::ALL);
        assert!(
            count(&listener) >= 1,
            "no notification after the input resumed"
        );
        p.stop();
        h.join().unwrap();
    }
}
