//! Wall clock → head clock: which head time an instant of the gateway corresponds to.
//!
//! Each frame carries the cycle filter's prediction to its send instant, and the filter
//! runs on the head's timestamps, so the send instant has to be mapped to head time. A
//! record's arrival is its head time plus its transit delay (the head's processing, the
//! network, the gateway's own queue), and that delay jitters: records that wait in a queue
//! and then arrive in a burst. Mapping through the newest record alone would make the
//! mapping jump by the jitter at every record (tens of ms on a loaded host, i.e. a step of
//! 5 m/s² × 30 ms = 0.15 m/s in the value sent).
//!
//! Jitter only ever *adds* delay, so the least delay seen recently is the best estimate of
//! the clock offset (the "minimum filter" of NTP and PTP). [`HeadClock`] keeps the least
//! `arrival − head time` over the last [`WINDOW`] of arrivals; the window lets the offset
//! grow again when the delay grows for good (a head that falls behind, clock drift). A head
//! clock that goes backwards (a restarted head) starts the mapping afresh.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// How long an arrival's delay counts towards the minimum.
pub const WINDOW: Duration = Duration::from_secs(1);

/// Maps instants to head time by the least transit delay of the last [`WINDOW`].
#[derive(Debug, Clone, Default)]
pub struct HeadClock {
    /// Instant that `offset_ns` values are measured from: the first arrival.
    epoch: Option<Instant>,
    /// Arrivals of the window as (arrival, `arrival − epoch − head time` in ns), with the
    /// offsets increasing from front to back (a monotonic queue: an arrival with a smaller
    /// offset makes all earlier, larger ones irrelevant).
    window: VecDeque<(Instant, i128)>,
    /// Newest head time seen (ns), to notice a clock that goes backwards.
    newest_head_ns: Option<u64>,
}

impl HeadClock {
    /// An empty mapping: [`HeadClock::head_time_at`] is `None` until the first arrival.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forget every arrival (after staleness or a head restart).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// A record stamped `head_ns` on the head clock arrived at `received`.
    pub fn arrived(&mut self, head_ns: u64, received: Instant) {
        if self.newest_head_ns.is_some_and(|n| head_ns < n) {
            self.reset();
        }
        self.newest_head_ns = Some(head_ns);
        let epoch = *self.epoch.get_or_insert(received);
        let offset = since_ns(epoch, received) - i128::from(head_ns);
        while self.window.back().is_some_and(|&(_, o)| o >= offset) {
            self.window.pop_back();
        }
        self.window.push_back((received, offset));
        while self
            .window
            .front()
            .is_some_and(|&(t, _)| received.saturating_duration_since(t) > WINDOW)
        {
            self.window.pop_front();
        }
    }

    /// Head time (ns) at `now`, from the least delay of the window; never earlier than the
    /// newest record's head time plus the time since it arrived.
    pub fn head_time_at(&self, now: Instant) -> Option<u64> {
        let epoch = self.epoch?;
        let &(_, offset) = self.window.front()?;
        let t = since_ns(epoch, now) - offset;
        Some(u64::try_from(t.max(0)).unwrap_or(u64::MAX))
    }
}

/// `to − from` in ns, negative when `to` is earlier.
fn since_ns(from: Instant, to: Instant) -> i128 {
    match to.checked_duration_since(from) {
        Some(d) => d.as_nanos() as i128,
        None => -(from.duration_since(to).as_nanos() as i128),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn jitter_does_not_move_the_mapping_but_the_least_delay_does() {
        let t0 = Instant::now();
        let mut c = HeadClock::new();
        // Records every 10 ms of head time, delays 5, 40, 5, 25 ms: the mapping keeps the
        // 5 ms delay, so 100 ms after the head time 0 record was made, head time is 100 ms.
        for (k, delay) in [5u64, 40, 5, 25].into_iter().enumerate() {
            let head = k as u64 * 10 * MS;
            c.arrived(head, t0 + Duration::from_nanos(head + delay * MS));
        }
        let now = t0 + Duration::from_millis(105);
        assert_eq!(c.head_time_at(now), Some(100 * MS));
        // A record with less delay (1 ms) lowers the offset at once.
        c.arrived(40 * MS, t0 + Duration::from_millis(41));
        assert_eq!(c.head_time_at(now), Some(104 * MS));
    }

    #[test]
    fn a_delay_that_grows_for_good_is_followed_after_the_window() {
        let t0 = Instant::now();
        let mut c = HeadClock::new();
        c.arrived(0, t0);
        // From then on every record is 200 ms late, for 1.5 s.
        for k in 1..=150u64 {
            let head = k * 10 * MS;
            c.arrived(head, t0 + Duration::from_nanos(head + 200 * MS));
        }
        let last = t0 + Duration::from_nanos(1500 * MS + 200 * MS);
        assert_eq!(c.head_time_at(last), Some(1500 * MS));
    }

    #[test]
    fn a_head_clock_going_backwards_restarts_the_mapping() {
        let t0 = Instant::now();
        let mut c = HeadClock::new();
        c.arrived(5_000 * MS, t0);
        c.arrived(0, t0 + Duration::from_millis(10));
        assert_eq!(
            c.head_time_at(t0 + Duration::from_millis(30)),
            Some(20 * MS)
        );
    }

    #[test]
    fn no_arrival_no_mapping() {
        assert_eq!(HeadClock::new().head_time_at(Instant::now()), None);
    }
}
