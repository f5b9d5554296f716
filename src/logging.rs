//! Log set-up shared by the `tldv` and `tldv-replay` binaries: `tracing` to stderr (colour
//! only on a terminal, so journald and log files get plain text), with a level or filter
//! expression given on the command line (`--log-level`).

/// Install the global `tracing` subscriber writing to stderr, filtered by `level`: a level
/// (`error`, `warn`, `info`, `debug`, `trace`) or an `EnvFilter` expression such as
/// `tldv::service=debug,info`. A filter that does not parse is an error naming it, not a
/// silent fallback.
pub fn init(level: &str) -> Result<(), String> {
    let filter = tracing_subscriber::EnvFilter::try_new(level).map_err(|e| {
        format!(
            "--log-level '{level}' is not a level (error, warn, info, debug, trace) \
             or a tracing filter expression: {e}"
        )
    })?;
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .try_init()
        .map_err(|e| format!("cannot install the log subscriber: {e}"))
}

/// Rate limit for a warning that a misbehaving peer can trigger at any rate: the first
/// `burst` events are logged, then at most one per `interval`, each saying how many were
/// left out since the previous line.
#[derive(Debug, Clone)]
pub struct LogLimiter {
    burst: u32,
    interval: std::time::Duration,
    logged: u32,
    last: Option<std::time::Instant>,
    suppressed: u64,
}

impl LogLimiter {
    /// Log `burst` events, then one per `interval`.
    pub fn new(burst: u32, interval: std::time::Duration) -> Self {
        LogLimiter {
            burst,
            interval,
            logged: 0,
            last: None,
            suppressed: 0,
        }
    }

    /// Whether to log the event happening at `now`: `Some(n)` with `n` events left out
    /// since the last logged one, `None` to stay quiet (the event is counted as left out).
    pub fn allow(&mut self, now: std::time::Instant) -> Option<u64> {
        let quiet = self
            .last
            .is_some_and(|t| now.saturating_duration_since(t) < self.interval);
        if self.logged < self.burst || !quiet {
            self.logged = self.logged.saturating_add(1);
            self.last = Some(now);
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::LogLimiter;
    use std::time::{Duration, Instant};

    #[test]
    fn limiter_logs_a_burst_then_one_per_interval_and_counts_the_rest() {
        let t0 = Instant::now();
        let mut l = LogLimiter::new(2, Duration::from_secs(10));
        assert_eq!(l.allow(t0), Some(0));
        assert_eq!(l.allow(t0), Some(0));
        for _ in 0..5 {
            assert_eq!(l.allow(t0 + Duration::from_secs(1)), None);
        }
        // 10 s after the last logged line the next one goes out, naming the 5 left out.
        assert_eq!(l.allow(t0 + Duration::from_secs(10)), Some(5));
        assert_eq!(l.allow(t0 + Duration::from_secs(11)), None);
    }

    #[test]
    fn a_bad_filter_is_an_error_that_names_it() {
        let e = super::init("tldv=loud").expect_err("not a level");
        assert!(e.contains("tldv=loud"), "{e}");
    }
}
