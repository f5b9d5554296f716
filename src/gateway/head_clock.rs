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
//! Jitter only ever *adds* delay, so the least delay seen is the best estimate of the clock
//! offset (the "minimum filter" of NTP and PTP). But a head clock need not run at the
//! gateway's rate: a drifting crystal, or a test script that sleeps a fixed time per record,
//! makes the least delay grow or shrink steadily, and a plain minimum over a window would
//! then lag by the drift over the window (a script 20 % slow: 200 ms over 1 s, and every
//! frame would be stale). So [`HeadClock`] keeps the least `arrival − head time` of each
//! [`SLOT`] over the last [`WINDOW`], fits a line through those minima (offset and rate, by
//! least squares) and maps an instant through the line. It never maps to a head time before
//! the newest record's head time plus the time since it arrived (the newest record is
//! proof of the offset), nor more than [`MAX_LEAD`] after it. A head clock that goes
//! backwards (a restarted head) starts the mapping afresh.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// How long an arrival's delay counts towards the fit.
pub const WINDOW: Duration = Duration::from_secs(1);

/// Length of one slot: the least delay of each slot is one point of the fit.
pub const SLOT: Duration = Duration::from_millis(100);

/// The furthest the mapping goes beyond the newest record's head time plus the time since
/// it arrived (the longest transit jitter it removes).
pub const MAX_LEAD: Duration = Duration::from_millis(200);

/// Least delay of one slot: where it starts, and the arrival with the least offset in it.
#[derive(Debug, Clone, Copy)]
struct Slot {
    start: Instant,
    /// Seconds since the epoch of the least-offset arrival.
    at_s: f64,
    /// Its offset `arrival − epoch − head time` in ns.
    offset_ns: i128,
}

/// Maps instants to head time by a line through the least transit delays of recent slots.
#[derive(Debug, Clone, Default)]
pub struct HeadClock {
    /// Instant that offsets are measured from: the first arrival.
    epoch: Option<Instant>,
    slots: VecDeque<Slot>,
    /// The newest arrival: its head time (ns) and its offset.
    newest: Option<(u64, i128)>,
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
        if self.newest.is_some_and(|(n, _)| head_ns < n) {
            self.reset();
        }
        let epoch = *self.epoch.get_or_insert(received);
        let offset_ns = since_ns(epoch, received) - i128::from(head_ns);
        self.newest = Some((head_ns, offset_ns));
        let at_s = since_ns(epoch, received) as f64 * 1e-9;
        match self.slots.back_mut() {
            Some(s) if received.saturating_duration_since(s.start) < SLOT => {
                if offset_ns < s.offset_ns {
                    (s.at_s, s.offset_ns) = (at_s, offset_ns);
                }
            }
            _ => self.slots.push_back(Slot {
                start: received,
                at_s,
                offset_ns,
            }),
        }
        while self
            .slots
            .front()
            .is_some_and(|s| received.saturating_duration_since(s.start) > WINDOW)
        {
            self.slots.pop_front();
        }
    }

    /// Head time (ns) at `now`, through the fitted line; between the newest record's head
    /// time plus the time since it arrived and [`MAX_LEAD`] beyond that.
    pub fn head_time_at(&self, now: Instant) -> Option<u64> {
        let epoch = self.epoch?;
        let (_, newest) = self.newest?;
        let now_ns = since_ns(epoch, now);
        let fitted = self
            .fitted_offset_ns(now_ns as f64 * 1e-9)
            .unwrap_or(newest);
        let lead = (newest - fitted).clamp(0, MAX_LEAD.as_nanos() as i128);
        let t = now_ns - newest + lead;
        Some(u64::try_from(t.max(0)).unwrap_or(u64::MAX))
    }

    /// The offset at `t_s` (s since the epoch) on the line through the slots' least
    /// offsets; with one slot, its least offset.
    fn fitted_offset_ns(&self, t_s: f64) -> Option<i128> {
        let first = self.slots.front()?;
        let n = self.slots.len() as f64;
        // Relative to the first slot's point, for conditioning.
        let (x0, y0) = (first.at_s, first.offset_ns);
        let pts = self
            .slots
            .iter()
            .map(|s| (s.at_s - x0, (s.offset_ns - y0) as f64));
        let (sx, sy) = pts
            .clone()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        let (mx, my) = (sx / n, sy / n);
        let (sxx, sxy) = pts.fold((0.0, 0.0), |(a, b), (x, y)| {
            (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
        });
        // Too short a span for a rate (one slot, or all minima at once): the mean offset.
        let slope = if sxx > 1e-4 { sxy / sxx } else { 0.0 };
        let y = my + slope * (t_s - x0 - mx);
        Some(y0 + y.round() as i128)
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

    /// Records every `period_ms` of head time for `secs`, the head clock running at `rate`
    /// times the wall clock, with `delay_ms(k)` of transit delay: the clock after the last.
    fn feed(
        rate: f64,
        period_ms: u64,
        secs: f64,
        delay_ms: impl Fn(u64) -> u64,
    ) -> (HeadClock, Instant, u64) {
        let t0 = Instant::now();
        let mut c = HeadClock::new();
        let count = (secs * 1000.0 / period_ms as f64) as u64;
        let mut last = t0;
        for k in 0..count {
            let head = k * period_ms * MS;
            let wall = Duration::from_nanos((head as f64 / rate) as u64 + delay_ms(k) * MS);
            last = t0 + wall;
            c.arrived(head, last);
        }
        (c, last, (count - 1) * period_ms * MS)
    }

    #[test]
    fn jitter_does_not_move_the_mapping() {
        // 1 kHz records for 2 s, 2 ms delay, every 7th 30 ms late and every 13th 60 ms: the
        // mapping keeps the 2 ms, within 0.1 ms (the fit's round-off).
        let (c, last, head) = feed(1.0, 1, 2.0, |k| match (k % 7, k % 13) {
            (_, 0) => 60,
            (0, _) => 30,
            _ => 2,
        });
        let now = last + Duration::from_millis(5);
        // The last record (2 ms late) was made 7 ms before `now`.
        let want = head + 7 * MS - 2 * MS;
        let got = c.head_time_at(now).unwrap();
        assert!(got.abs_diff(want) < MS / 10, "{got} vs {want}");
    }

    #[test]
    fn a_head_clock_at_another_rate_is_followed() {
        // A head clock 20 % slow (a script sleeping 2 ms that takes 2.5) and one 0.1 % fast,
        // with 1 ms delay: 5 ms after the last arrival the head time is the last record's
        // plus 5 ms × rate (at least 5 ms: never before the newest record's head time plus
        // the time since it arrived), within 0.1 ms — not the 200 ms a plain minimum over
        // the window would lag.
        for rate in [0.8, 1.001] {
            let (c, last, head) = feed(rate, 2, 3.0, |_| 1);
            let got = c.head_time_at(last + Duration::from_millis(5)).unwrap();
            let want = head + (5.0 * rate.max(1.0) * MS as f64) as u64;
            assert!(got.abs_diff(want) < MS / 10, "rate {rate}: {got} vs {want}");
        }
    }

    #[test]
    fn the_mapping_is_never_behind_the_newest_record_nor_far_ahead_of_it() {
        // One record on time, then one 500 ms late: the line through two slots would put
        // head time before the late record (its arrival proves the head got that far).
        let t0 = Instant::now();
        let mut c = HeadClock::new();
        c.arrived(0, t0);
        c.arrived(150 * MS, t0 + Duration::from_millis(650));
        let now = t0 + Duration::from_millis(660);
        let got = c.head_time_at(now).unwrap();
        assert!(got >= 160 * MS, "{got}");
        assert!(got <= 160 * MS + MAX_LEAD.as_nanos() as u64, "{got}");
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
