//! Replay of recorded data, the library behind the `tldv-replay` binary.
//!
//! Owns the replays and the pacing they share:
//! - [`replay_head`]: a laser-head recording (`tldv simulate --out`, see
//!   [`crate::head::protocol::recording`]) sent to a running gateway over UDP, one record per
//!   datagram, paced by the recorded receive times; [`replay_heads`]: several recordings
//!   (the heads of one drive, e.g. `tldv simulate --out` of a `[[heads]]` scenario), each to
//!   its own address, merged onto one clock by their receive times so the heads keep their
//!   interleaving;
//! - [`replay_offline`]: the same recording run through the gateway pipeline on the head's own
//!   clock ([`crate::app::assemble::run_offline`]) straight to a candump log;
//! - [`replay_can`]: a `candump -L` log put back onto CAN interfaces with its original timing,
//!   canplayer style (`vcan0=can0` maps frames logged on `can0` to `vcan0`), e.g. the lines
//!
//! ```text
//! (1765605220.000000) can0 300#8510D20400000000
//! (1765605220.010000) can0 300#86A3D20400000001
//! ```
//!
//! are sent 10 ms apart on `vcan0` by `tldv-replay can -I run.log vcan0=can0`.
//!
//! Pacing ([`Pacer`]) is on *absolute* time: entry k is due at `start + (t_k − t_0) / speed`,
//! so time spent sending, or a late wake-up, never accumulates into drift (python-can's player
//! sleeps the gap *after* each send and ran 2.7× slow). How late each send was against that
//! schedule is measured and summarised ([`TimingStats`]). Time comes from a [`Clock`], so the
//! schedule is tested with a fake one.

use crate::app::assemble::AssembleError;
use crate::app::config::{Config, ConfigError, InputSource, OutputTarget, Targets};
use crate::bus::candump::{CandumpReader, CandumpSink, LogRecord};
use crate::bus::socketcan::SocketCanSink;
use crate::bus::{BusError, FrameSink, Timestamp};
use crate::gateway::core::RunSummary;
use crate::head::protocol::recording::{EntryError, RecordingEntries, RecordingReader};
use crate::head::protocol::ProtocolError;
use std::collections::HashMap;
use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Errors of the replay tool.
#[derive(Debug, Error)]
pub enum ReplayError {
    /// An input file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A recording is not a valid laser-head recording (bad header, truncated entry).
    #[error("{path}: {}: {source}", entry_name(*.entry))]
    Recording {
        /// The file.
        path: PathBuf,
        /// 1-based entry number (0: the file header).
        entry: u64,
        /// What is wrong.
        source: ProtocolError,
    },
    /// A recording entry is corrupt (the replay ended there).
    #[error(transparent)]
    Entry(Arc<EntryError>),
    /// A candump log line could not be parsed (or the log could not be read).
    #[error("{path}: {source}")]
    Log {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: BusError,
    },
    /// A bad option value.
    #[error("{0}")]
    Usage(String),
    /// The UDP destination could not be reached.
    #[error("UDP to {addr}: {source}")]
    Udp {
        /// The destination.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// Sending a frame (or writing the dry-run output) failed for good.
    #[error("sending on {iface}: {source}")]
    Send {
        /// Interface (or output) name.
        iface: String,
        /// Why.
        source: BusError,
    },
    /// The gateway pipeline stopped (offline replay).
    #[error(transparent)]
    Service(#[from] AssembleError),
}

fn entry_name(entry: u64) -> String {
    if entry == 0 {
        "file header".to_string()
    } else {
        format!("entry {entry}")
    }
}

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Recorded timing divided by this factor (1.0 = real time, 2.0 = twice as fast).
    Times(f64),
    /// No waiting at all.
    Fast,
}

impl Speed {
    /// Slowest `--speed` factor accepted (a 1 s log then takes about 17 min).
    pub const MIN_FACTOR: f64 = 1e-3;
    /// Fastest `--speed` factor accepted (beyond it, `--fast` is the same).
    pub const MAX_FACTOR: f64 = 1e6;

    /// Checks a `--speed` factor: within [`Speed::MIN_FACTOR`] ..= [`Speed::MAX_FACTOR`].
    pub fn times(factor: f64) -> Result<Speed, ReplayError> {
        if (Self::MIN_FACTOR..=Self::MAX_FACTOR).contains(&factor) {
            Ok(Speed::Times(factor))
        } else {
            Err(ReplayError::Usage(format!(
                "--speed {factor:?}: must be a number from {} to {} (1 = real time, 2 = twice \
                 as fast); use --fast for no pacing",
                Self::MIN_FACTOR,
                Self::MAX_FACTOR
            )))
        }
    }
}

/// Where the time comes from (the system clock, or a fake one in tests).
pub trait Clock {
    /// The current time.
    fn now(&self) -> Instant;
    /// Blocks until `deadline` (returns at once if it has passed).
    fn sleep_until(&mut self, deadline: Instant);
}

/// The monotonic system clock, sleeping with `std::thread::sleep`.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> Instant {
        Instant::now()
    }

    fn sleep_until(&mut self, deadline: Instant) {
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
    }
}

/// How well a replay kept to its schedule.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimingStats {
    /// Entries paced (all entries sent, unless the replay was `Fast`).
    pub paced: u64,
    /// Largest lateness of a send against its due time.
    pub max_late: Duration,
    /// Sum of the lateness over all paced entries.
    pub total_late: Duration,
}

impl TimingStats {
    /// Mean lateness (zero when nothing was paced).
    pub fn mean_late(&self) -> Duration {
        match u32::try_from(self.paced) {
            Ok(0) => Duration::ZERO,
            Ok(n) => self.total_late / n,
            Err(_) => Duration::from_secs_f64(self.total_late.as_secs_f64() / self.paced as f64),
        }
    }
}

/// Maps an entry's schedule time to a wall-clock due time and waits for it; absolute, so
/// lateness never accumulates.
#[derive(Debug)]
pub struct Pacer<C: Clock> {
    clock: C,
    speed: Speed,
    start: Option<Instant>,
    stats: TimingStats,
}

impl<C: Clock> Pacer<C> {
    /// A pacer; time zero of the schedule is the first call to [`Pacer::wait`].
    pub fn new(clock: C, speed: Speed) -> Self {
        Pacer {
            clock,
            speed,
            start: None,
            stats: TimingStats::default(),
        }
    }

    /// The wall-clock time the entry at schedule time `at` (since the schedule's start) is due.
    /// `None` when not pacing (`Fast`). A due time beyond what an `Instant` can hold (a
    /// factor not checked by [`Speed::times`], a log spanning centuries) is the farthest
    /// representable one, about a century ahead: never a panic.
    pub fn due(&mut self, at: Duration) -> Option<Instant> {
        let Speed::Times(k) = self.speed else {
            return None;
        };
        const FAR: Duration = Duration::from_secs(100 * 365 * 86_400);
        let start = *self.start.get_or_insert_with(|| self.clock.now());
        let after = Duration::try_from_secs_f64(at.as_secs_f64() / k)
            .unwrap_or(FAR)
            .min(FAR);
        Some(start.checked_add(after).unwrap_or(start))
    }

    /// Waits until the entry at schedule time `at` is due, then returns how late it is
    /// (zero when on time, or when not pacing).
    pub fn wait(&mut self, at: Duration) -> Duration {
        let Some(due) = self.due(at) else {
            return Duration::ZERO;
        };
        self.clock.sleep_until(due);
        let late = self.clock.now().saturating_duration_since(due);
        self.stats.paced += 1;
        self.stats.total_late += late;
        self.stats.max_late = self.stats.max_late.max(late);
        late
    }

    /// The lateness so far.
    pub fn stats(&self) -> TimingStats {
        self.stats
    }

    /// The clock (e.g. to read the time a replay ended).
    pub fn clock(&self) -> &C {
        &self.clock
    }
}

/// How recorded timestamps become schedule times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    /// Keep the recorded gaps.
    Recorded,
    /// Ignore the timestamps: one entry every `gap` (canplayer `-t -g MS`).
    Fixed(Duration),
}

/// Turns the recorded timestamps of one or more passes (loops) over a file into one
/// monotonic schedule: the gaps of the file are kept, timestamps that go backwards count as
/// no gap, gaps longer than `skip_over` shrink to `loop_gap` (canplayer `-s`), and each new
/// loop starts `loop_gap` after the last entry of the previous one.
#[derive(Debug, Clone)]
pub struct Timeline {
    timing: Timing,
    skip_over: Option<Duration>,
    loop_gap: Duration,
    prev: Option<Duration>,
    at: Duration,
    started: bool,
}

impl Timeline {
    /// A timeline; `loop_gap` also separates loops.
    pub fn new(timing: Timing, skip_over: Option<Duration>, loop_gap: Duration) -> Self {
        Timeline {
            timing,
            skip_over,
            loop_gap,
            prev: None,
            at: Duration::ZERO,
            started: false,
        }
    }

    /// The schedule time of the next entry, recorded at `t` (any epoch).
    pub fn next(&mut self, t: Duration) -> Duration {
        let step = match (self.timing, self.prev) {
            _ if !self.started => Duration::ZERO,
            (Timing::Fixed(gap), _) => gap,
            (Timing::Recorded, None) => self.loop_gap,
            (Timing::Recorded, Some(p)) => {
                let d = t.saturating_sub(p);
                match self.skip_over {
                    Some(s) if d > s => self.loop_gap,
                    _ => d,
                }
            }
        };
        self.started = true;
        self.prev = Some(t);
        self.at += step;
        self.at
    }

    /// The next entry starts a new pass over the file.
    pub fn new_loop(&mut self) {
        self.prev = None;
    }
}

/// What a replay did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplaySummary {
    /// Entries (records or frames) sent or written.
    pub sent: u64,
    /// Entries not sent: log interfaces not in the map, frames refused by a full TX queue
    /// for too long, datagrams refused because nothing listened.
    pub skipped: u64,
    /// Schedule length (time of the last entry on the schedule, before the speed factor).
    pub schedule: Duration,
    /// Wall-clock time the replay took.
    pub elapsed: Duration,
    /// Timing error against the schedule.
    pub timing: TimingStats,
}

impl fmt::Display for ReplaySummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} sent, {} skipped, schedule {:.3} s, took {:.3} s",
            self.sent,
            self.skipped,
            self.schedule.as_secs_f64(),
            self.elapsed.as_secs_f64()
        )?;
        if self.timing.paced > 0 {
            write!(
                f,
                ", lateness vs schedule: max {:.3} ms, mean {:.3} ms",
                self.timing.max_late.as_secs_f64() * 1e3,
                self.timing.mean_late().as_secs_f64() * 1e3
            )?;
        }
        Ok(())
    }
}

/// A progress bar over the bytes of an input file: drawn on stderr only when it is a
/// terminal, hidden otherwise (logs, pipes, tests).
pub fn progress_for(path: &Path, enabled: bool) -> indicatif::ProgressBar {
    if !enabled {
        return indicatif::ProgressBar::hidden();
    }
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {bytes}/{total_bytes} ({eta} left)",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

fn open(path: &Path, bar: &indicatif::ProgressBar) -> Result<BufReader<impl Read>, ReplayError> {
    let f = File::open(path).map_err(|source| ReplayError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(BufReader::new(bar.wrap_read(f)))
}

fn open_recording(
    path: &Path,
    bar: &indicatif::ProgressBar,
) -> Result<RecordingReader<impl Read>, ReplayError> {
    RecordingReader::new(open(path, bar)?).map_err(|source| ReplayError::Recording {
        path: path.to_path_buf(),
        entry: 0,
        source,
    })
}

/// Reads every entry of a recording, calling `each(recv_time, record_bytes)`; stops at the
/// first error `each` returns or at a corrupt entry (named in the error).
fn for_each_entry(
    path: &Path,
    bar: &indicatif::ProgressBar,
    mut each: impl FnMut(Duration, &[u8]) -> Result<(), ReplayError>,
) -> Result<(), ReplayError> {
    let mut entries = RecordingEntries::new(open_recording(path, bar)?, path);
    while let Some(entry) = entries.next_entry() {
        let (t_ns, bytes) = entry.map_err(ReplayError::Entry)?;
        each(Duration::from_nanos(t_ns), bytes)?;
    }
    Ok(())
}

/// Sends every record of the recording at `path` as one UDP datagram to `addr`, paced by the
/// recorded receive times (`speed`). Datagrams refused because nothing listens on `addr`
/// (ICMP port unreachable) are counted in `skipped`, not fatal: the gateway may start late.
pub fn replay_head<C: Clock>(
    path: &Path,
    addr: &str,
    pacer: &mut Pacer<C>,
    bar: &indicatif::ProgressBar,
) -> Result<ReplaySummary, ReplayError> {
    let udp_err = |source| ReplayError::Udp {
        addr: addr.to_string(),
        source,
    };
    let sock = udp_to(addr)?;
    let began = pacer.clock().now();
    let mut s = ReplaySummary::default();
    let mut timeline = Timeline::new(Timing::Recorded, None, Duration::ZERO);
    for_each_entry(path, bar, |t, bytes| {
        let at = timeline.next(t);
        pacer.wait(at);
        s.schedule = at;
        match sock.send(bytes) {
            Ok(_) => s.sent += 1,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => s.skipped += 1,
            Err(e) => return Err(udp_err(e)),
        }
        Ok(())
    })?;
    s.elapsed = pacer.clock().now().saturating_duration_since(began);
    s.timing = pacer.stats();
    bar.finish_and_clear();
    if s.skipped > 0 {
        tracing::warn!(
            "{} of {} datagrams refused: nothing listens on {addr} (ICMP port unreachable)",
            s.skipped,
            s.sent + s.skipped
        );
    }
    Ok(s)
}

/// A UDP socket connected to `addr` (host:port).
fn udp_to(addr: &str) -> Result<std::net::UdpSocket, ReplayError> {
    let udp_err = |source| ReplayError::Udp {
        addr: addr.to_string(),
        source,
    };
    let dest = std::net::ToSocketAddrs::to_socket_addrs(addr)
        .map_err(udp_err)?
        .next()
        .ok_or_else(|| {
            udp_err(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "the name resolves to no address",
            ))
        })?;
    let any = if dest.is_ipv6() {
        "[::]:0"
    } else {
        "0.0.0.0:0"
    };
    let sock = std::net::UdpSocket::bind(any).map_err(udp_err)?;
    sock.connect(dest).map_err(udp_err)?;
    Ok(sock)
}

/// One recording of [`replay_heads`]: the file and the address its records go to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeadReplay {
    /// The recording.
    pub rec: PathBuf,
    /// Destination host:port.
    pub addr: String,
}

impl std::str::FromStr for HeadReplay {
    type Err = ReplayError;

    /// `REC=HOST:PORT` (split at the last `=`, so a file name may hold one).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.rsplit_once('=') {
            Some((rec, addr)) if !rec.is_empty() && !addr.is_empty() => Ok(HeadReplay {
                rec: PathBuf::from(rec),
                addr: addr.to_string(),
            }),
            _ => Err(ReplayError::Usage(format!(
                "--rec {s:?}: expected REC=HOST:PORT, e.g. run.front.tldvrec=127.0.0.1:5700"
            ))),
        }
    }
}

/// Sends several recordings (the heads of one drive) over UDP on ONE clock: every entry of
/// every recording is merged onto one timeline by its recorded receive time (the earliest
/// first entry is time zero; a tie goes to the recording given first), so the heads keep
/// their relative timing and interleaving. Each record goes to its recording's address;
/// refused datagrams are counted in `skipped`, as in [`replay_head`]. `bar` counts the
/// bytes of all the files.
pub fn replay_heads<C: Clock>(
    heads: &[HeadReplay],
    pacer: &mut Pacer<C>,
    bar: &indicatif::ProgressBar,
) -> Result<ReplaySummary, ReplayError> {
    if heads.is_empty() {
        return Err(ReplayError::Usage(
            "no recording to replay: give --rec REC=HOST:PORT".into(),
        ));
    }
    struct Source<R: Read> {
        entries: RecordingEntries<R>,
        sock: std::net::UdpSocket,
        addr: String,
        next: Option<(u64, Vec<u8>)>,
    }
    fn pull<R: Read>(s: &mut Source<R>) -> Result<(), ReplayError> {
        let mut buf = s.next.take().map(|(_, b)| b).unwrap_or_default();
        s.next = match s.entries.next_entry() {
            None => None,
            Some(Err(e)) => return Err(ReplayError::Entry(e)),
            Some(Ok((t, bytes))) => {
                buf.clear();
                buf.extend_from_slice(bytes);
                Some((t, buf))
            }
        };
        Ok(())
    }
    let mut sources = Vec::with_capacity(heads.len());
    for h in heads {
        let mut src = Source {
            entries: RecordingEntries::new(open_recording(&h.rec, bar)?, &h.rec),
            sock: udp_to(&h.addr)?,
            addr: h.addr.clone(),
            next: None,
        };
        pull(&mut src)?;
        sources.push(src);
    }
    let began = pacer.clock().now();
    let mut s = ReplaySummary::default();
    let mut timeline = Timeline::new(Timing::Recorded, None, Duration::ZERO);
    while let Some(i) = sources
        .iter()
        .enumerate()
        .filter_map(|(i, src)| src.next.as_ref().map(|(t, _)| (i, *t)))
        .min_by_key(|&(i, t)| (t, i))
        .map(|(i, _)| i)
    {
        let src = &mut sources[i];
        if let Some((t, bytes)) = &src.next {
            let at = timeline.next(Duration::from_nanos(*t));
            pacer.wait(at);
            s.schedule = at;
            match src.sock.send(bytes) {
                Ok(_) => s.sent += 1,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => s.skipped += 1,
                Err(source) => {
                    return Err(ReplayError::Udp {
                        addr: src.addr.clone(),
                        source,
                    })
                }
            }
        }
        pull(src)?;
    }
    s.elapsed = pacer.clock().now().saturating_duration_since(began);
    s.timing = pacer.stats();
    bar.finish_and_clear();
    if s.skipped > 0 {
        tracing::warn!(
            "{} of {} datagrams refused: nothing listens on one of the addresses (ICMP port \
             unreachable)",
            s.skipped,
            s.sent + s.skipped
        );
    }
    Ok(s)
}

/// Runs the recording at `path` through the gateway pipeline on the head's clock, as fast as
/// possible, writing a candump log to `out` (`-` for stdout). `config` decides geometry, DSP
/// and the send plan; its `output.target` is replaced. The recording is streamed; a corrupt
/// or truncated entry ends the replay with an error naming it (the log keeps the frames of
/// the entries before it).
pub fn replay_offline(
    path: &Path,
    config: Config,
    out: &str,
    bar: &indicatif::ProgressBar,
) -> Result<RunSummary, ReplayError> {
    replay_offline_timed(path, config, out, bar, None)
}

/// [`replay_offline`], on the live run's send instants when `sends` names the file
/// `tldv run --record` wrote beside the recording (`REC.sends`): each record at its
/// receive time and each tick at its recorded instant, so the log holds the live frames
/// again, value for value ([`crate::gateway::live_timing`]).
pub fn replay_offline_timed(
    path: &Path,
    mut config: Config,
    out: &str,
    bar: &indicatif::ProgressBar,
    sends: Option<&Path>,
) -> Result<RunSummary, ReplayError> {
    config.output.target = Targets::one(OutputTarget::parse(&format!("log:{out}")).map_err(
        |message| {
            AssembleError::from(ConfigError::Invalid {
                file: "tldv-replay".into(),
                key: "--out".into(),
                message,
            })
        },
    )?);
    // The recording is the input: without this the default `sim:` source would make the
    // pipeline take the simulated scenario's sampling mode instead of the recording's (its
    // header's, see `crate::head::sampling`) or `dsp.direction`.
    config.input.source = InputSource::File(path.to_path_buf());
    config.validate().map_err(AssembleError::from)?;
    let timeline = sends
        .map(crate::gateway::live_timing::Timeline::read)
        .transpose()
        .map_err(|e| ReplayError::Usage(crate::report::chain(&e)))?;
    let mut entries = RecordingEntries::new(open_recording(path, bar)?, path);
    let recorded_live = entries
        .info()
        .creator
        .contains(crate::service::recorder::CREATOR_MARK);
    let output =
        crate::app::assemble::open_output(&config, crate::app::assemble::LogWrites::Blocking)?;
    // Streamed: one record in memory at a time. A corrupt entry ends the stream (counted as
    // malformed, as `tldv run` counts it); the log then holds what came before it, and the
    // entry is reported as the error.
    let summary = match &timeline {
        Some(tl) => {
            let next = |buf: &mut Vec<u8>| {
                Some(entries.next_entry()?.map(|(t, bytes)| {
                    buf.clear();
                    buf.extend_from_slice(bytes);
                    t
                }))
            };
            crate::app::assemble::run_offline_live(&config, next, output, tl)?
        }
        None => {
            if recorded_live {
                let s = crate::service::recorder::sends_path(path);
                if s.exists() {
                    tracing::info!(
                        "{} is beside the recording: `--sends {}` re-processes on the live \
                         run's send instants and gives its frames again",
                        s.display(),
                        s.display()
                    );
                }
            }
            // A drive recorded by `tldv run --record` has system-clock receive times: its
            // frames are stamped on them again (the first record's arrival is time zero), so
            // the re-processed log lines up with the live one and `TLDV_Time` reads the
            // drive's time.
            let wall = recorded_live.then(|| first_receive_time(path)).flatten();
            let next = |buf: &mut Vec<u8>| entries.next_into(buf);
            crate::app::assemble::run_offline_at(&config, next, output, wall)?
        }
    };
    bar.finish_and_clear();
    if let Some(e) = entries.corrupt() {
        return Err(ReplayError::Entry(Arc::clone(e)));
    }
    Ok(summary)
}

/// The receive time of the first entry of the recording at `path`, as a system time.
fn first_receive_time(path: &Path) -> Option<std::time::SystemTime> {
    let f = File::open(path).ok()?;
    let mut r = RecordingReader::new(BufReader::new(f)).ok()?;
    let (t_ns, _) = r.next_raw().ok()??;
    Some(std::time::UNIX_EPOCH + Duration::from_nanos(t_ns))
}

/// One `NEW=OLD` interface assignment of canplayer: frames logged on `OLD` go to `NEW`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IfaceMap {
    /// Interface to send on.
    pub to: String,
    /// Interface name in the log.
    pub from: String,
}

impl std::str::FromStr for IfaceMap {
    type Err = ReplayError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.split_once('=') {
            Some((to, from)) if !to.is_empty() && !from.is_empty() && !from.contains('=') => {
                Ok(IfaceMap {
                    to: to.to_string(),
                    from: from.to_string(),
                })
            }
            _ => Err(ReplayError::Usage(format!(
                "interface assignment {s:?}: expected SEND_IFACE=LOG_IFACE, e.g. vcan0=can0"
            ))),
        }
    }
}

/// Which interface each logged frame goes to.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Routing {
    /// canplayer-style assignments; empty: every frame goes to the interface it was logged
    /// on; otherwise frames of unassigned interfaces are skipped.
    pub maps: Vec<IfaceMap>,
    /// Send every frame on this interface regardless of the logged name (wins over `maps`).
    pub all_to: Option<String>,
}

impl Routing {
    /// The interface a frame logged on `logged` is sent on, `None` to skip it.
    pub(crate) fn route<'a>(&'a self, logged: &'a str) -> Option<&'a str> {
        if let Some(i) = &self.all_to {
            return Some(i);
        }
        if self.maps.is_empty() {
            return Some(logged);
        }
        self.maps
            .iter()
            .find(|m| m.from == logged)
            .map(|m| m.to.as_str())
    }
}

/// Options of a CAN log replay.
#[derive(Debug, Clone)]
pub struct CanReplay {
    /// Which interface each frame goes to.
    pub routing: Routing,
    /// `None`: send on the CAN interfaces; `Some(path)`: print candump lines (send-time
    /// stamps, routed interface names) to `path` or `-` (stdout) instead (dry run).
    pub print: Option<String>,
    /// Recorded timing or a fixed gap.
    pub timing: Timing,
    /// Gaps in the log longer than this are skipped (canplayer `-s`).
    pub skip_over: Option<Duration>,
    /// Gap between loops (and after a skipped gap).
    pub loop_gap: Duration,
    /// Passes over the log; `None` = forever. A pass that sends no frame (an empty log, or
    /// no frame routed to an interface) ends the replay.
    pub loops: Option<u64>,
    /// Stop after this many frames.
    pub count: Option<u64>,
    /// How long to keep retrying a frame the TX queue refuses (ENOBUFS) before skipping it.
    pub busy_timeout: Duration,
}

/// Sinks per interface name, opened on first use.
struct Sinks {
    print: Option<String>,
    open: HashMap<String, Box<dyn FrameSink>>,
}

impl Sinks {
    fn sink(&mut self, iface: &str) -> Result<&mut Box<dyn FrameSink>, ReplayError> {
        if !self.open.contains_key(iface) {
            let sink: Box<dyn FrameSink> =
                match &self.print {
                    None => Box::new(SocketCanSink::open(iface).map_err(|source| {
                        ReplayError::Send {
                            iface: iface.to_string(),
                            source,
                        }
                    })?),
                    Some(p) => print_sink(p, iface)?,
                };
            self.open.insert(iface.to_string(), sink);
        }
        self.open.get_mut(iface).ok_or_else(|| {
            ReplayError::Usage(format!("internal: no sink for {iface} after opening it"))
        })
    }

    fn flush(&mut self) -> Result<(), ReplayError> {
        for (iface, s) in &mut self.open {
            s.flush().map_err(|source| ReplayError::Send {
                iface: iface.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

/// A dry-run sink for one interface: candump lines to `path` (appended, a line at a time,
/// so several interfaces can share one file) or stdout.
fn print_sink(path: &str, iface: &str) -> Result<Box<dyn FrameSink>, ReplayError> {
    let w: Box<dyn Write> = if path == "-" {
        Box::new(std::io::stdout())
    } else {
        Box::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|source| ReplayError::Open {
                    path: PathBuf::from(path),
                    source,
                })?,
        )
    };
    Ok(Box::new(CandumpSink::new(
        std::io::LineWriter::new(w),
        iface,
        path,
    )))
}

/// Replays the candump log at `path` (`-` reads stdin once; loops need a file).
pub fn replay_can<C: Clock>(
    path: &Path,
    opts: &CanReplay,
    pacer: &mut Pacer<C>,
    bar: &indicatif::ProgressBar,
) -> Result<ReplaySummary, ReplayError> {
    if let Some(p) = &opts.print {
        if p != "-" {
            // Start the output afresh (print sinks append, one per interface).
            File::create(p).map_err(|source| ReplayError::Open {
                path: PathBuf::from(p),
                source,
            })?;
        }
    }
    let mut sinks = Sinks {
        print: opts.print.clone(),
        open: HashMap::new(),
    };
    let began = pacer.clock().now();
    let mut s = ReplaySummary::default();
    let mut timeline = Timeline::new(opts.timing, opts.skip_over, opts.loop_gap);
    let mut pass = 0u64;
    let stdin = path.as_os_str() == "-";
    'passes: while opts.loops.is_none_or(|n| pass < n) {
        if pass > 0 {
            timeline.new_loop();
            bar.set_position(0);
        }
        let input: Box<dyn BufRead> = if stdin {
            Box::new(std::io::stdin().lock())
        } else {
            Box::new(open(path, bar)?)
        };
        let before = s.sent;
        for item in CandumpReader::new(input) {
            if opts.count.is_some_and(|c| s.sent + s.skipped >= c) {
                break 'passes;
            }
            let rec = item.map_err(|source| ReplayError::Log {
                path: path.to_path_buf(),
                source,
            })?;
            let at = timeline.next(rec.t.as_duration());
            s.schedule = at;
            let Some(iface) = opts.routing.route(rec.iface.as_str()) else {
                s.skipped += 1;
                continue;
            };
            pacer.wait(at);
            if send_patiently(sinks.sink(iface)?, &rec, opts.busy_timeout, pacer.clock()).map_err(
                |source| ReplayError::Send {
                    iface: iface.to_string(),
                    source,
                },
            )? {
                s.sent += 1;
            } else {
                s.skipped += 1;
            }
        }
        pass += 1;
        // A pass that sent nothing (an empty log, or every frame routed away) would do the
        // same again: with `-l i` that is a spin at full CPU with no output. It ends the replay.
        if stdin || s.sent == before {
            break;
        }
    }
    sinks.flush()?;
    s.elapsed = pacer.clock().now().saturating_duration_since(began);
    s.timing = pacer.stats();
    bar.finish_and_clear();
    Ok(s)
}

/// Sends one frame, retrying while the TX queue is full (as canplayer does) for at most
/// `busy`; `Ok(false)` when it gave up.
fn send_patiently(
    sink: &mut Box<dyn FrameSink>,
    rec: &LogRecord,
    busy: Duration,
    clock: &impl Clock,
) -> Result<bool, BusError> {
    let t0 = clock.now();
    loop {
        match sink.send(&rec.frame, Timestamp::now()) {
            Ok(()) => return Ok(true),
            Err(BusError::WouldBlock) if clock.now().saturating_duration_since(t0) < busy => {
                std::thread::sleep(Duration::from_micros(200));
            }
            Err(BusError::WouldBlock) => return Ok(false),
            Err(e) => return Err(e),
        }
    }
}
