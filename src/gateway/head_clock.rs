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

//!
//! Before any of that, [`HeadTimeline`] checks each record's head time against its sequence
//! number and makes the time every later stage sees continuous through the faults of a real
//! head clock: a jump ahead or back, a reboot (the clock restarts at 0), a stall (the same
//! time again and again).

use crate::signals::HeadClockSignals;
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

/// Records in a row that must agree with each other on a new head timeline before the
/// gateway follows it (one glitched record, or two, never moves the timeline).
pub const RESYNC_RECORDS: u32 = 3;

/// A forward step of the head clock longer than its sequence numbers say by more than half
/// the expected step, or by this much if that is more, is a jump; smaller excesses
/// are jitter (a head time-stamping by arrival), and harmless.
pub const JUMP_MIN: Duration = Duration::from_millis(1);

/// Steps whose median is the first block period learnt.
pub const PERIOD_STEPS: usize = 5;

/// A backward step to a head time below this is a reboot (the clock restarted at 0).
pub const REBOOT_BELOW: Duration = Duration::from_secs(10);

/// Longest block period learnt from the records (a slower head is not a head).
const MAX_PERIOD_NS: f64 = 1e9;

/// Largest sequence step a record may be retimed over (about 100 s at 1 kHz).
const MAX_SEQUENCE_STEP: u64 = 100_000;

/// What a record's head time was found to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockFault {
    /// Further ahead than its sequence number says.
    JumpAhead,
    /// Behind the previous record, but not near 0.
    JumpBack,
    /// Back near 0 (below [`REBOOT_BELOW`]): the head restarted.
    Reboot,
    /// The same head time as the previous record, with a later sequence number.
    Stall,
}

impl ClockFault {
    fn name(self) -> &'static str {
        match self {
            ClockFault::JumpAhead => "jumped ahead",
            ClockFault::JumpBack => "jumped back",
            ClockFault::Reboot => "restarted (head reboot)",
            ClockFault::Stall => "stalled",
        }
    }
}

/// The newest record of a timeline: sequence number and raw head time.
#[derive(Debug, Clone, Copy)]
struct Mark {
    seq: u64,
    raw_ns: u64,
}

/// A head timeline the records may have moved to, not yet followed.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    last: Mark,
    agreeing: u32,
}

/// Makes head time continuous through head-clock faults (see the module documentation).
///
/// Each record's step in head time is compared with its step in sequence number times the
/// block period (learnt from the records). A record that agrees is passed on at its own time
/// (plus the offset of the last re-synchronisation). One that does not is a fault of the
/// head clock: it is passed on at the time its sequence number gives (the previous record's
/// plus the steps times the period), so that one glitched record, or a stalled clock, costs
/// nothing; when its sequence number is no help either (a reboot restarts it too), it is
/// held back. Once [`RESYNC_RECORDS`] records in a row agree with each other on a new
/// timeline, that timeline is followed, shifted to continue where the old one ended. Each
/// fault is counted by kind ([`HeadClockSignals`], `TLDV_Quality` page 6) and logged once.
#[derive(Debug, Clone)]
pub struct HeadTimeline {
    /// The last record that agreed with the followed timeline.
    main: Option<Mark>,
    /// Added to a raw head time on the followed timeline.
    offset_ns: i128,
    /// The last record passed on: sequence number, head time given, arrival.
    out: Option<(u64, u64, Instant)>,
    /// Block period (ns per sequence step), once learnt.
    period_ns: Option<f64>,
    /// The first steps (ns per sequence step) while the period is being learnt.
    first_steps: [f64; PERIOD_STEPS],
    /// How many of `first_steps` are filled.
    first_count: usize,
    candidate: Option<Candidate>,
    /// The fault being ridden out, if any (counted when it began).
    fault: Option<ClockFault>,
    held: u64,
    held_total: u64,
    /// Faults seen, by kind.
    pub counts: HeadClockSignals,
    log: crate::logging::LogLimiter,
}

impl Default for HeadTimeline {
    fn default() -> Self {
        HeadTimeline {
            main: None,
            offset_ns: 0,
            out: None,
            period_ns: None,
            first_steps: [0.0; PERIOD_STEPS],
            first_count: 0,
            candidate: None,
            fault: None,
            held: 0,
            held_total: 0,
            counts: HeadClockSignals::default(),
            log: crate::logging::LogLimiter::new(5, Duration::from_secs(10)),
        }
    }
}

/// Whether a step of `ds` sequence numbers and `dt` ns agrees with the period `p`.
fn agrees(ds: u64, dt: i128, p: Option<f64>) -> bool {
    if ds == 0 || ds > MAX_SEQUENCE_STEP || dt <= 0 {
        return false;
    }
    match p {
        Some(p) => {
            let e = ds as f64 * p;
            (dt as f64) < e + (0.5 * e).max(JUMP_MIN.as_nanos() as f64)
        }
        None => (dt as f64) / (ds as f64) <= MAX_PERIOD_NS,
    }
}

impl HeadTimeline {
    /// A timeline that has seen no record.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records held back since start (their time could not be known).
    pub fn held_back(&self) -> u64 {
        self.held_total
    }

    /// The head time to use for a record stamped `raw_ns` with sequence number `seq`,
    /// arrived at `now`; `None` when it is held back (its time cannot be known yet).
    pub fn rebase(&mut self, seq: u64, raw_ns: u64, now: Instant) -> Option<u64> {
        let this = Mark { seq, raw_ns };
        let Some(main) = self.main else {
            self.main = Some(this);
            return Some(self.emit(seq, i128::from(raw_ns), now));
        };
        let ds = seq.wrapping_sub(main.seq);
        let dt = i128::from(raw_ns) - i128::from(main.raw_ns);
        // After a fault, the followed timeline must also continue past what was passed on
        // meanwhile (a clock that stalled and then resumed where it stopped is behind).
        let past_out = self
            .out
            .is_none_or(|(_, t0, _)| i128::from(raw_ns) + self.offset_ns > i128::from(t0));
        if agrees(ds, dt, self.period_ns) && past_out {
            self.learn_period(ds, dt);
            if let Some((f, held)) = self.follow(this) {
                tracing::info!(
                    "head clock back on its timeline after it {} ({held} records held back)",
                    f.name()
                );
            }
            return Some(self.emit(seq, i128::from(raw_ns) + self.offset_ns, now));
        }
        if self.fault.is_none() {
            let kind = if dt > 0 {
                ClockFault::JumpAhead
            } else if dt == 0 {
                ClockFault::Stall
            } else if u128::from(raw_ns) < REBOOT_BELOW.as_nanos() {
                ClockFault::Reboot
            } else {
                ClockFault::JumpBack
            };
            self.count(kind, seq, dt, now);
        }
        // A new timeline? The records since the fault must agree with each other.
        let agreeing = match self.candidate {
            Some(c) => {
                let cds = seq.wrapping_sub(c.last.seq);
                let cdt = i128::from(raw_ns) - i128::from(c.last.raw_ns);
                if agrees(cds, cdt, self.period_ns) {
                    c.agreeing + 1
                } else {
                    1
                }
            }
            None => 1,
        };
        self.candidate = Some(Candidate {
            last: this,
            agreeing,
        });
        let retimed = self.retimed(seq);
        if agreeing >= RESYNC_RECORDS {
            let t = retimed.unwrap_or_else(|| self.after_hold(now));
            self.offset_ns = t - i128::from(raw_ns);
            if let Some((f, held)) = self.follow(this) {
                tracing::warn!(
                    "head clock re-synchronised after it {}: {RESYNC_RECORDS} records agree on                      the new timeline ({held} records held back)",
                    f.name()
                );
            }
            return Some(self.emit(seq, t, now));
        }
        match retimed {
            Some(t) => Some(self.emit(seq, t, now)),
            None => {
                self.held += 1;
                self.held_total += 1;
                None
            }
        }
    }

    /// The time the sequence number gives: the last record passed on plus the steps since
    /// it times the period (`None` without a period or a plausible step).
    fn retimed(&self, seq: u64) -> Option<i128> {
        let (s0, t0, _) = self.out?;
        let p = self.period_ns?;
        let ds = seq.wrapping_sub(s0);
        (1..=MAX_SEQUENCE_STEP)
            .contains(&ds)
            .then(|| i128::from(t0) + (ds as f64 * p).round() as i128)
    }

    /// The time for the first record of a new timeline after records were held back: one
    /// period per record since the last one passed on, or the wall-clock time since it
    /// arrived if that is longer (a live head that was off).
    fn after_hold(&self, now: Instant) -> i128 {
        let Some((_, t0, at)) = self.out else {
            return 0;
        };
        let p = self.period_ns.unwrap_or(0.0);
        let by_count = ((self.held + 1) as f64 * p).round() as i128;
        let by_wall = now.saturating_duration_since(at).as_nanos() as i128;
        i128::from(t0) + by_count.max(by_wall).max(1)
    }

    /// Follows the timeline of `this` from now on; returns the fault that ends there, if
    /// any, with the number of records held back during it.
    fn follow(&mut self, this: Mark) -> Option<(ClockFault, u64)> {
        self.main = Some(this);
        self.candidate = None;
        let f = self.fault.take()?;
        Some((f, std::mem::take(&mut self.held)))
    }

    /// Learn the block period from a step that agreed: first the median of the first
    /// [`PERIOD_STEPS`] steps (a head stamped by arrival jitters: one short first step taken
    /// as the period made every later step a "jump", and the time given ran slow), then a
    /// slow average of the steps near it.
    fn learn_period(&mut self, ds: u64, dt: i128) {
        let x = dt as f64 / ds as f64;
        match self.period_ns {
            None if x <= MAX_PERIOD_NS => {
                self.first_steps[self.first_count] = x;
                self.first_count += 1;
                if self.first_count == PERIOD_STEPS {
                    let mut s = self.first_steps;
                    s.sort_by(f64::total_cmp);
                    self.period_ns = Some(s[PERIOD_STEPS / 2]);
                }
            }
            Some(p) if (0.5 * p..=2.0 * p).contains(&x) => {
                self.period_ns = Some(p + 0.05 * (x - p))
            }
            _ => {}
        }
    }

    /// Pass a record on at head time `t` (kept after the previous one: never backwards).
    fn emit(&mut self, seq: u64, t: i128, now: Instant) -> u64 {
        let floor = self.out.map_or(0, |(_, t0, _)| i128::from(t0) + 1);
        let t = u64::try_from(t.max(floor).max(0)).unwrap_or(u64::MAX);
        self.out = Some((seq, t, now));
        t
    }

    fn count(&mut self, kind: ClockFault, seq: u64, dt: i128, now: Instant) {
        self.fault = Some(kind);
        let c = &mut self.counts;
        let n = match kind {
            ClockFault::JumpAhead => &mut c.jumps_ahead,
            ClockFault::JumpBack => &mut c.jumps_back,
            ClockFault::Reboot => &mut c.reboots,
            ClockFault::Stall => &mut c.stalls,
        };
        *n = n.saturating_add(1);
        if let Some(left_out) = self.log.allow(now) {
            tracing::warn!(
                "head clock {} by {:.3} s at sequence {seq}; the gateway keeps its own time \
                 and follows a new timeline once {RESYNC_RECORDS} records agree on it \
                 ({left_out} faults not logged)",
                kind.name(),
                dt as f64 * 1e-9
            );
        }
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

    /// Feeds (sequence, raw head time) pairs 1 ms apart on the wall clock; the times given
    /// (`None`: held back).
    fn timeline(records: &[(u64, u64)]) -> (HeadTimeline, Vec<Option<u64>>) {
        let t0 = Instant::now();
        let mut tl = HeadTimeline::new();
        let out = records
            .iter()
            .enumerate()
            .map(|(k, &(seq, raw))| tl.rebase(seq, raw, t0 + Duration::from_millis(k as u64)))
            .collect();
        (tl, out)
    }

    /// Head time of the first record of [`clean`] (beyond [`REBOOT_BELOW`]).
    const BASE: u64 = 50_000 * MS;

    /// 1 kHz records: sequence k at k ms, with the head's clock offset 50 s.
    fn clean(n: u64) -> Vec<(u64, u64)> {
        (0..n).map(|k| (k, BASE + k * MS)).collect()
    }

    #[test]
    fn a_clean_clock_passes_unchanged() {
        let r = clean(500);
        let (tl, out) = timeline(&r);
        let want: Vec<Option<u64>> = r.iter().map(|&(_, t)| Some(t)).collect();
        assert_eq!(out, want);
        assert_eq!(tl.counts, HeadClockSignals::default());
    }

    /// A 100 Hz head stamped by its arrival (a CAN head): the first step only 4 ms (the
    /// second record's frames came early), then 10 ms ± 3 ms of jitter. Learnt from one
    /// step, the period was 4 ms and every later step a "jump" retimed 4 ms apart (the
    /// velocity went stale in a TCG guest); from the median of the first steps, nothing
    /// is a fault and every time passes unchanged.
    #[test]
    fn a_jittered_first_step_is_not_the_period() {
        let jitter = [0i64, 3, -2, 1, -3, 2, 0, -1, 3, -2];
        let r: Vec<(u64, u64)> = (0..200u64)
            .map(|k| {
                let t = match k {
                    0 => 0,
                    1 => 4 * MS,
                    _ => {
                        let j = jitter[(k % 10) as usize] * i64::try_from(MS).unwrap();
                        (i64::try_from(k * 10 * MS).unwrap() + j) as u64
                    }
                };
                (k, BASE + t)
            })
            .collect();
        let (tl, out) = timeline(&r);
        let want: Vec<Option<u64>> = r.iter().map(|&(_, t)| Some(t)).collect();
        assert_eq!(out, want);
        assert_eq!(tl.counts, HeadClockSignals::default());
        // Exact: the median of the first five steps (4, 14, 13, 6, 15 ms).
        assert_eq!(timeline(&r[..6]).0.period_ns, Some(13e6));
    }

    /// One record a minute ahead (the drive that died: every frame after it invalid): it is
    /// passed on at the time its sequence number gives, the others as they are; one jump.
    #[test]
    fn one_glitched_record_moves_nothing() {
        for glitch in [60_000 * MS, 1_000 * MS, 86_400_000 * MS] {
            let mut r = clean(200);
            r[100].1 += glitch;
            let (tl, out) = timeline(&r);
            let want: Vec<Option<u64>> = clean(200).iter().map(|&(_, t)| Some(t)).collect();
            assert_eq!(out, want, "glitch {glitch}");
            assert_eq!(tl.counts.jumps_ahead, 1);
        }
        // Two glitched records in a row (< RESYNC_RECORDS) are still a glitch; one back.
        let mut r = clean(200);
        r[100].1 += 60_000 * MS;
        r[101].1 += 60_000 * MS;
        r[150].1 -= 4_000 * MS;
        let (tl, out) = timeline(&r);
        let want: Vec<Option<u64>> = clean(200).iter().map(|&(_, t)| Some(t)).collect();
        assert_eq!(out, want);
        assert_eq!((tl.counts.jumps_ahead, tl.counts.jumps_back), (1, 1));
    }

    /// Steps of the times given: after a jump that stays, a reboot or a stall, every step is
    /// one period again, so the time every later stage sees never jumps.
    fn steps(out: &[Option<u64>]) -> Vec<u64> {
        let given: Vec<u64> = out.iter().flatten().copied().collect();
        given.windows(2).map(|w| w[1] - w[0]).collect()
    }

    #[test]
    fn a_jump_that_stays_is_followed_after_three_records_seamlessly() {
        for jump in [60_000 * MS, 20 * MS] {
            let r: Vec<(u64, u64)> = clean(300)
                .into_iter()
                .map(|(k, t)| (k, if k >= 100 { t + jump } else { t }))
                .collect();
            let (tl, out) = timeline(&r);
            assert!(out.iter().all(Option::is_some));
            assert!(steps(&out).iter().all(|&d| d == MS), "jump {jump}");
            assert_eq!(tl.counts.jumps_ahead, 1);
        }
        // A 1 ms jump at 1 kHz is seen (and counted), but three records on, the old
        // timeline's tolerance (half of three periods) covers it: the time then follows
        // the head's clock, one step of 2 ms. Harmless: 1 ms is what the head said.
        let r: Vec<(u64, u64)> = clean(300)
            .into_iter()
            .map(|(k, t)| (k, if k >= 100 { t + MS } else { t }))
            .collect();
        let (tl, out) = timeline(&r);
        let st = steps(&out);
        assert_eq!(st.iter().filter(|&&d| d == 2 * MS).count(), 1);
        assert!(st.iter().all(|&d| d == MS || d == 2 * MS));
        assert_eq!(tl.counts.jumps_ahead, 1);
        let r: Vec<(u64, u64)> = clean(300)
            .into_iter()
            .map(|(k, t)| (k, if k >= 100 { t - 3_000 * MS } else { t }))
            .collect();
        let (tl, out) = timeline(&r);
        assert!(steps(&out).iter().all(|&d| d == MS));
        assert_eq!(tl.counts.jumps_back, 1);
    }

    /// A head reboot: clock and sequence restart at 0. Two records are held back (no time
    /// can be known for them); the third agreeing one continues one period per record.
    #[test]
    fn a_reboot_is_followed_after_three_records() {
        let mut r = clean(100);
        r.extend((0..100).map(|k| (k, k * MS)));
        let (tl, out) = timeline(&r);
        assert_eq!(out.iter().filter(|o| o.is_none()).count(), 2);
        let st = steps(&out);
        // From the last record before the reboot to the first after it: 3 periods (the two
        // held back and itself); every other step one period.
        assert_eq!(st[99], 3 * MS);
        assert!(st.iter().enumerate().all(|(i, &d)| i == 99 || d == MS));
        assert_eq!(tl.counts.reboots, 1);
        assert_eq!(tl.counts.jumps_back + tl.counts.jumps_ahead, 0);
    }

    /// A stalled clock (the same time for 50 records), resuming where it stopped or where
    /// it should be: every record is passed on, one period apart.
    #[test]
    fn a_stalled_clock_is_ridden_out() {
        for resume_where_stopped in [true, false] {
            let r: Vec<(u64, u64)> = clean(300)
                .into_iter()
                .map(|(k, t)| {
                    let stall = (100..150).contains(&k);
                    let t = match (stall, k >= 150, resume_where_stopped) {
                        (true, _, _) => BASE + 100 * MS,
                        (false, true, true) => t - 49 * MS,
                        _ => t,
                    };
                    (k, t)
                })
                .collect();
            let (tl, out) = timeline(&r);
            assert!(out.iter().all(Option::is_some));
            assert!(
                steps(&out).iter().all(|&d| d == MS),
                "{resume_where_stopped}"
            );
            assert_eq!(tl.counts.stalls, 1);
        }
    }

    proptest::proptest! {
        /// Random fault drives (jumps of ±1 ms … ±days, reboots, stalls, one or several
        /// glitched records, at random times, with lost records): the time given never goes
        /// back, and from RESYNC_RECORDS records after the last fault on it advances exactly
        /// as the raw clock does.
        #[test]
        fn any_fault_drive_gives_a_monotonic_time_that_settles(
            faults in proptest::collection::vec(
                (0u64..400, 0u8..5, 1u64..4, -172_800_000i64..172_800_000),
                0..6,
            ),
        ) {
            // (at record, kind, length in records, jump in ms); every 37th record lost.
            let mut r: Vec<(u64, u64)> = clean(500).into_iter().filter(|(k, _)| k % 37 != 5).collect();
            let mut last_bad = 0;
            let mut faults = faults;
            faults.sort_by_key(|f| f.0);
            let mut glitches: Vec<(u64, u64, i128)> = Vec::new();
            for &(at, kind, len, jump_ms) in &faults {
                match kind {
                    // A clock jump that stays.
                    0 => {
                        let j = i128::from(jump_ms) * i128::from(MS);
                        if j != 0 {
                            glitches.push((at, u64::MAX, j));
                        }
                    }
                    // Glitched records that do not stay.
                    1 => glitches.push((at, at + len, i128::from(jump_ms) * i128::from(MS))),
                    // A stall of len × 10 records.
                    2 => glitches.push((at, at + 10 * len, 0)),
                    // A reboot (clock and sequence from 0).
                    _ => glitches.push((at, u64::MAX, i128::MIN)),
                }
            }
            let mut out_r = Vec::new();
            for (k, (seq, t)) in r.drain(..).enumerate() {
                let k = k as u64;
                let (mut s, mut tt) = (i128::from(seq), i128::from(t));
                for &(from, to, j) in &glitches {
                    if k >= from && k < to {
                        if j == i128::MIN {
                            // Reboot: both restart at the fault.
                            s = i128::from(k - from);
                            tt = i128::from((k - from) * MS);
                        } else if j == 0 {
                            tt = i128::from(BASE + from * MS);
                        } else {
                            tt += j;
                        }
                        last_bad = last_bad.max(k);
                    }
                }
                out_r.push((u64::try_from(s.max(0)).unwrap_or(0), u64::try_from(tt.max(0)).unwrap_or(0)));
            }
            let (_, out) = timeline(&out_r);
            let given: Vec<(usize, u64)> = out
                .iter()
                .enumerate()
                .filter_map(|(i, o)| o.map(|t| (i, t)))
                .collect();
            for w in given.windows(2) {
                proptest::prop_assert!(w[1].1 > w[0].1, "time went back: {:?}", w);
            }
            // A fault that lasts to the end (a jump or a reboot) is settled once
            // RESYNC_RECORDS records agree: from then on the raw steps are followed.
            let settled = if glitches.iter().any(|g| g.1 == u64::MAX) {
                glitches.iter().map(|g| g.0).max().unwrap_or(0) + u64::from(RESYNC_RECORDS)
            } else {
                last_bad + 2
            }
            .max(last_bad + 2);
            for w in given.windows(2) {
                if w[0].0 as u64 >= settled {
                    let raw = out_r[w[1].0].1 - out_r[w[0].0].1;
                    proptest::prop_assert_eq!(w[1].1 - w[0].1, raw);
                }
            }
        }
    }
}
