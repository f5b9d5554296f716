//! The replay tool's schedule, with a fake clock: absolute pacing (no drift), speed factors,
//! lateness statistics, and the timeline rules (loops, skipped gaps, fixed gaps).

// Test code: a failed step is a failed test.
use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::time::{Duration, Instant};
use tldv::tools::replay::{Clock, Pacer, Speed, Timeline, Timing};

/// A clock that only moves when told to: `sleep_until` jumps to the deadline plus a fixed
/// oversleep (a late wake-up), and the test advances it to model work between sends.
#[derive(Clone)]
struct FakeClock {
    now: Rc<Cell<Instant>>,
    oversleep: Duration,
    deadlines: Rc<RefCell<Vec<Instant>>>,
}

impl FakeClock {
    fn new(oversleep: Duration) -> Self {
        FakeClock {
            now: Rc::new(Cell::new(Instant::now())),
            oversleep,
            deadlines: Rc::default(),
        }
    }

    fn advance(&self, d: Duration) {
        self.now.set(self.now.get() + d);
    }
}

impl Clock for FakeClock {
    fn now(&self) -> Instant {
        self.now.get()
    }

    fn sleep_until(&mut self, deadline: Instant) {
        self.deadlines.borrow_mut().push(deadline);
        if deadline > self.now.get() {
            self.now.set(deadline + self.oversleep);
        }
    }
}

const MS: Duration = Duration::from_millis(1);

/// 100 entries 10 ms apart, each send costing 3 ms and each wake-up 0.5 ms late: entry k is
/// still due at exactly start + k·10 ms (a relative sleep would drift by 3.5 ms per entry,
/// 346 ms in all), and every send after the first (due at once, no sleep) is exactly 0.5 ms
/// late. Exact comparisons: the fake clock
/// does integer Duration arithmetic, so there is nothing to round.
#[test]
fn schedule_is_absolute_and_does_not_drift() {
    let clock = FakeClock::new(MS / 2);
    let start = clock.now();
    let mut pacer = Pacer::new(clock.clone(), Speed::Times(1.0));
    for k in 0..100u32 {
        let late = pacer.wait(10 * MS * k);
        let expected = if k == 0 { Duration::ZERO } else { MS / 2 };
        assert_eq!(late, expected, "entry {k}");
        clock.advance(3 * MS); // the send itself
    }
    let deadlines = clock.deadlines.borrow();
    let expected: Vec<Instant> = (0..100u32).map(|k| start + 10 * MS * k).collect();
    assert_eq!(*deadlines, expected);
    // The whole replay took the schedule (990 ms) + one oversleep + one send, not 100 × 13.5.
    assert_eq!(clock.now() - start, 990 * MS + MS / 2 + 3 * MS);
    let s = pacer.stats();
    assert_eq!(s.paced, 100);
    assert_eq!(s.max_late, MS / 2);
    assert_eq!(s.mean_late(), 99 * MS / 2 / 100);
}

/// `--speed 2` halves every gap; `--speed 0.5` doubles it (exact, as above).
#[test]
fn speed_factor_scales_the_schedule() {
    for (k, gap) in [(2.0, 5 * MS), (0.5, 20 * MS)] {
        let clock = FakeClock::new(Duration::ZERO);
        let start = clock.now();
        let mut pacer = Pacer::new(clock.clone(), Speed::Times(k));
        for i in 0..10u32 {
            pacer.wait(10 * MS * i);
        }
        let expected: Vec<Instant> = (0..10u32).map(|i| start + gap * i).collect();
        assert_eq!(*clock.deadlines.borrow(), expected, "speed {k}");
        assert_eq!(pacer.stats().max_late, Duration::ZERO, "speed {k}");
    }
}

/// A sender slower than the schedule (15 ms per entry, 10 ms gaps) falls behind by 5 ms per
/// entry; the pacer does not re-base on the late entry, it reports the growing lateness and
/// catches up as soon as the log has a long enough gap.
#[test]
fn a_slow_sender_shows_as_lateness_and_catches_up() {
    let clock = FakeClock::new(Duration::ZERO);
    let start = clock.now();
    let mut pacer = Pacer::new(clock.clone(), Speed::Times(1.0));
    let lates: Vec<Duration> = (0..10u32)
        .map(|k| {
            let late = pacer.wait(10 * MS * k);
            clock.advance(15 * MS);
            late
        })
        .collect();
    let expected: Vec<Duration> = (0..10u32).map(|k| 5 * MS * k).collect();
    assert_eq!(lates, expected);
    // A 1 s pause in the log: the next entry is due at start + 1.09 s and is on time again.
    assert_eq!(pacer.wait(1090 * MS), Duration::ZERO);
    assert_eq!(clock.now(), start + 1090 * MS);
    let s = pacer.stats();
    assert_eq!(s.max_late, 45 * MS);
    // Mean over 11 entries of 0, 5, …, 45 ms and a final 0: 225 / 11 ms.
    assert_eq!(s.mean_late(), 225 * MS / 11);
}

/// `--fast` never sleeps and paces nothing.
#[test]
fn fast_never_sleeps() {
    let clock = FakeClock::new(MS);
    let mut pacer = Pacer::new(clock.clone(), Speed::Fast);
    for k in 0..50u32 {
        assert_eq!(pacer.wait(10 * MS * k), Duration::ZERO);
    }
    assert!(clock.deadlines.borrow().is_empty());
    assert_eq!(pacer.stats().paced, 0);
}

/// A speed of 0, a negative one, NaN, or one outside 1e-3 ..= 1e6 (`--speed 1e-300` made
/// the due time overflow an `Instant` and panic) is refused with the option's name.
#[test]
fn bad_speed_is_an_error() {
    for bad in [
        0.0,
        -1.0,
        f64::NAN,
        f64::INFINITY,
        1e-300,
        1e-4,
        1e7,
        f64::MAX,
    ] {
        let e = Speed::times(bad).unwrap_err().to_string();
        assert!(e.contains("--speed"), "{e}");
    }
    assert_eq!(Speed::times(2.0).unwrap(), Speed::Times(2.0));
    assert_eq!(Speed::times(1e-3).unwrap(), Speed::Times(1e-3));
    assert_eq!(Speed::times(1e6).unwrap(), Speed::Times(1e6));
}

/// A due time past what an `Instant` holds (a factor that skipped `Speed::times`, or a log
/// spanning 10¹⁵ s) is clamped to about a century ahead instead of panicking.
#[test]
fn an_unrepresentable_due_time_does_not_panic() {
    let clock = FakeClock::new(Duration::ZERO);
    let start = clock.now();
    let mut pacer = Pacer::new(clock.clone(), Speed::Times(1e-300));
    pacer.due(Duration::ZERO);
    let due = pacer.due(Duration::from_secs(1)).unwrap();
    let century = Duration::from_secs(100 * 365 * 86_400);
    assert!(due >= start && due - start <= century);
    let mut pacer = Pacer::new(clock, Speed::Times(1.0));
    pacer.due(Duration::ZERO);
    assert!(pacer.due(Duration::MAX).is_some());
}

fn at(ms: u64) -> Duration {
    Duration::from_millis(ms)
}

/// Recorded gaps are kept relative to the first entry (any epoch); a timestamp that goes
/// backwards counts as no gap; a new loop starts one loop gap after the last entry.
#[test]
fn timeline_keeps_gaps_and_chains_loops() {
    let mut tl = Timeline::new(Timing::Recorded, None, at(1));
    let epoch = Duration::from_secs(1_765_605_220);
    let pass = |tl: &mut Timeline| -> Vec<Duration> {
        [0, 10, 30, 25, 40]
            .iter()
            .map(|ms| tl.next(epoch + at(*ms)))
            .collect()
    };
    assert_eq!(pass(&mut tl), [at(0), at(10), at(30), at(30), at(45)]);
    tl.new_loop();
    assert_eq!(pass(&mut tl), [at(46), at(56), at(76), at(76), at(91)]);
}

/// canplayer `-s`: gaps over the limit shrink to the loop gap; `-t -g`: fixed gaps.
#[test]
fn timeline_skips_long_gaps_and_fixed_gaps() {
    let mut tl = Timeline::new(Timing::Recorded, Some(at(100)), at(2));
    let got: Vec<Duration> = [0, 50, 5_050, 5_060]
        .iter()
        .map(|ms| tl.next(at(*ms)))
        .collect();
    assert_eq!(got, [at(0), at(50), at(52), at(62)]);

    let mut tl = Timeline::new(Timing::Fixed(at(3)), None, at(3));
    let got: Vec<Duration> = [7, 7, 1_000, 2].iter().map(|ms| tl.next(at(*ms))).collect();
    assert_eq!(got, [at(0), at(3), at(6), at(9)]);
}
