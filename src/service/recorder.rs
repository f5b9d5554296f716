//! The drive recorder of `tldv run --record PATH` (`[record] path`): every record that
//! arrived from the head, as received, in the recording format of
//! [`crate::head::protocol::recording`] (what `tldv-replay offline` and `tldv calibrate`
//! read), and beside it the vehicle-bus frames the gateway used, as a `candump -L` log on the
//! head clock (`PATH.vehicle.log`, what `[vehicle] source = "log:PATH"` replays), and the
//! live run's send instants (`PATH.sends`, [`crate::gateway::live_timing`]: what lets
//! `tldv-replay offline` give the live frames again, value for value):
//!
//! ```text
//! drive-20261218-101500.tldvrec              TLDVREC\0 v2 header, then (recv_ns, len, record)…
//! drive-20261218-101500.tldvrec.vehicle.log  (0000000012.345678) can1 130#B004000000000000
//! drive-20261218-101500.tldvrec.sends        start 1766052900000000000, then wall_ns seq head_ns…
//! ```
//!
//! The recorder runs beside the CAN path, on a thread of its own behind a bounded queue
//! ([`QUEUE_ITEMS`] records and frames): the input task and the service loop only
//! `try_send` a copy, never wait. When the disk is slow and the queue is full, the item is
//! dropped and counted; when a write fails (`/dev/full`: ENOSPC), the failure is counted and
//! logged once, and the recorder stops writing that file (the gateway goes on). Neither
//! ever delays or drops a CAN frame.
//!
//! A `can:` head (`TLDV_HeadDoppler` frames) has no records of its own: each measurement its
//! frames assemble is recorded as the Doppler record a laser head would have sent for it
//! ([`crate::gateway::head_frames::doppler_record`]), so it replays offline like any head.
//!
//! `path` may hold a UTC time pattern (`%Y %m %d %H %M %S`, `%%`), expanded when a file is
//! started. With `max_mb`, a file that has reached that size is closed and the next one
//! started (the pattern expanded again; `-1`, `-2`… appended when the name is taken); with
//! `keep`, only the newest `keep` recordings of this run are kept (older ones, with their
//! vehicle logs, are deleted).

use crate::app::config::{expand_pattern, RecordConfig};
use crate::bus::candump::append_line;
use crate::bus::Timestamp;
use crate::codec::CanFrame;
use crate::gateway::live_timing::{SendMark, TakenIn, HEADER as SENDS_HEADER};
use crate::head::protocol::recording::{FileInfo, RecordingWriter};
use crate::head::sampling::SamplingHeader;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// What the creator text of a recording made by the recorder holds (`tldv-replay offline`
/// then stamps its frames on the recorded receive times).
pub(crate) const CREATOR_MARK: &str = "run --record";

/// Items (records, vehicle frames and timeline lines) waiting for the writer thread;
/// beyond it the newest is dropped and counted. Each record comes with its `in` line, so
/// 1024 items are at most 512 records of 12 KB (6 MB), half a second at 1 kHz.
pub(crate) const QUEUE_ITEMS: usize = 1024;

/// Why the recorder cannot start.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The first file cannot be created.
    #[error("cannot create recording {}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The writer thread cannot be started.
    #[error("cannot start the recorder thread")]
    Thread(#[source] std::io::Error),
}

/// The vehicle log beside a recording.
pub fn vehicle_log_path(recording: &Path) -> PathBuf {
    let mut s = recording.as_os_str().to_owned();
    s.push(".vehicle.log");
    PathBuf::from(s)
}

/// The send-instant file beside a recording.
pub fn sends_path(recording: &Path) -> PathBuf {
    let mut s = recording.as_os_str().to_owned();
    s.push(".sends");
    PathBuf::from(s)
}

/// What goes to the writer thread.
enum Item {
    /// A head record as received, with its receive time (ns since the Unix epoch).
    Record(u64, Vec<u8>),
    /// A vehicle-bus frame, stamped on the head clock, and its interface.
    Frame(Timestamp, CanFrame),
    /// The live schedule's start (ns since the Unix epoch): the first line of every sends
    /// file.
    Start(u64),
    /// A tick of the live run that sent frames.
    Send(SendMark),
    /// A record the live run took in.
    Taken(TakenIn),
}

/// The recorder's counters, shared with the writer thread.
#[derive(Debug, Default)]
pub struct RecorderStats {
    /// Head records written.
    pub records: AtomicU64,
    /// Vehicle frames written.
    pub frames: AtomicU64,
    /// Items dropped: the queue was full (the disk slower than the head).
    pub dropped: AtomicU64,
    /// Items lost to write errors (a full disk).
    pub failed: AtomicU64,
    /// Send instants written.
    pub sends: AtomicU64,
    /// Files started.
    pub files: AtomicU64,
}

/// The handle the input task and the service loop hold: cheap to clone, never blocks.
#[derive(Clone)]
pub struct Recorder {
    tx: SyncSender<Item>,
    spare: Arc<std::sync::Mutex<Receiver<Vec<u8>>>>,
    stats: Arc<RecorderStats>,
    warned_full: Arc<std::sync::atomic::AtomicBool>,
}

debug_fields!(Recorder { stats });

impl Recorder {
    /// Start recording as `config` says; `sampling` goes into each file's header,
    /// `creator` names the program. The first file is created here (an unwritable path is
    /// an error at start-up); later ones by the writer thread.
    pub fn start(
        config: &RecordConfig,
        sampling: &SamplingHeader,
        creator: &str,
        vehicle_iface: &str,
    ) -> Result<(Recorder, RecorderJoin), RecorderError> {
        let info = FileInfo {
            created_ns: now_ns(),
            creator: creator.to_string(),
            sampling: sampling.to_header_text(),
        };
        let mut files = Files {
            pattern: config.path.clone(),
            max_bytes: config.max_mb.map(|mb| mb * 1_000_000),
            keep: config.keep,
            info,
            iface: vehicle_iface.to_string(),
            done: Vec::new(),
            used: Vec::new(),
            current: None,
            line: String::new(),
            start_ns: None,
        };
        let first = files.next_path();
        files.open(&first).map_err(|source| RecorderError::Create {
            path: first.clone(),
            source,
        })?;
        tracing::info!(
            "recording the head to {} (vehicle bus: {})",
            first.display(),
            vehicle_log_path(&first).display()
        );
        let (tx, rx) = mpsc::sync_channel::<Item>(QUEUE_ITEMS);
        let (spare_tx, spare_rx) = mpsc::channel::<Vec<u8>>();
        let stats = Arc::new(RecorderStats::default());
        stats.files.store(1, Ordering::Relaxed);
        let s = Arc::clone(&stats);
        let kept = Arc::clone(&stats);
        let handle = std::thread::Builder::new()
            .name("tldv-recorder".into())
            .spawn(move || writer(files, rx, spare_tx, &s))
            .map_err(RecorderError::Thread)?;
        Ok((
            Recorder {
                tx,
                spare: Arc::new(std::sync::Mutex::new(spare_rx)),
                stats,
                warned_full: Arc::default(),
            },
            RecorderJoin(Some(handle), kept),
        ))
    }

    /// The counters.
    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    /// A head record as it arrived: copied into a reused buffer and queued; dropped and
    /// counted when the queue is full.
    pub fn record(&self, bytes: &[u8]) {
        let mut buf = self
            .spare
            .try_lock()
            .ok()
            .and_then(|r| r.try_recv().ok())
            .unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(bytes);
        self.offer(Item::Record(now_ns(), buf));
    }

    /// The live cycle schedule started at system time `wall_ns` (ns since the Unix epoch);
    /// given once, before any [`Recorder::send_mark`].
    pub fn schedule_start(&self, wall_ns: u64) {
        self.offer(Item::Start(wall_ns));
    }

    /// A tick of the live run sent frames.
    pub fn send_mark(&self, mark: SendMark) {
        self.offer(Item::Send(mark));
    }

    /// The live run took a record in.
    pub fn taken_in(&self, t: TakenIn) {
        self.offer(Item::Taken(t));
    }

    /// A vehicle-bus frame the gateway used, at head time `head_ns`.
    pub fn vehicle_frame(&self, frame: &CanFrame, head_ns: u64) {
        let at = Timestamp::from_duration(Duration::from_nanos(head_ns));
        self.offer(Item::Frame(at, *frame));
    }

    fn offer(&self, item: Item) {
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                if !self.warned_full.swap(true, Ordering::Relaxed) {
                    tracing::warn!(
                        "recorder: the disk is slower than the head; records are dropped from \
                         the recording (counted; the CAN output is not affected)"
                    );
                }
            }
            // The writer has ended (it only ends when the handle is dropped).
            Err(TrySendError::Disconnected(_)) => {
                self.stats.failed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The writer thread, joined (bounded) by [`RecorderJoin::finish`], and its counters.
pub struct RecorderJoin(Option<std::thread::JoinHandle<()>>, Arc<RecorderStats>);

impl RecorderJoin {
    /// Wait at most `within` for the writer to write what is queued and close its files
    /// (it ends when the last [`Recorder`] handle is dropped: every producer must have ended
    /// first), then log the final counts:
    ///
    /// ```text
    /// INFO recorder: 1507 records and 0 vehicle frames in 1 file(s); 0 dropped (disk too slow), 0 lost to write errors
    /// ```
    pub fn finish(mut self, within: Duration) {
        let Some(h) = self.0.take() else { return };
        let deadline = std::time::Instant::now() + within;
        while !h.is_finished() && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        if h.is_finished() {
            let _ = h.join();
        } else {
            tracing::warn!(
                "recorder: the disk did not take the last records in time (or a record \
                 producer is still running): the counts below are not final"
            );
        }
        let st = &self.1;
        tracing::info!(
            "recorder: {} records and {} vehicle frames in {} file(s); {} dropped (disk too \
             slow), {} lost to write errors",
            st.records.load(Ordering::Relaxed),
            st.frames.load(Ordering::Relaxed),
            st.files.load(Ordering::Relaxed),
            st.dropped.load(Ordering::Relaxed),
            st.failed.load(Ordering::Relaxed)
        );
    }
}

fn now_ns() -> u64 {
    wall_ns(SystemTime::now())
}

/// `t` in ns since the Unix epoch (0 before it, `u64::MAX` beyond 2554).
pub fn wall_ns(t: SystemTime) -> u64 {
    u64::try_from(t.duration_since(UNIX_EPOCH).unwrap_or_default().as_nanos()).unwrap_or(u64::MAX)
}

/// The open pair of files and the rotation state (on the writer thread).
struct Files {
    pattern: String,
    max_bytes: Option<u64>,
    keep: Option<usize>,
    info: FileInfo,
    iface: String,
    done: Vec<PathBuf>,
    /// Every name this run has written (a name is never reused, even once deleted).
    used: Vec<PathBuf>,
    current: Option<Current>,
    line: String,
    /// The live schedule's start, once known: repeated at the top of each sends file.
    start_ns: Option<u64>,
}

struct Current {
    path: PathBuf,
    rec: RecordingWriter<BufWriter<File>>,
    vehicle: Option<BufWriter<File>>,
    sends: Option<BufWriter<File>>,
    bytes: u64,
    failed: bool,
}

impl Current {
    /// A write to this file failed with `e`: the recording stops here, counted and logged.
    fn fail(&mut self, stats: &RecorderStats, e: &str) {
        self.failed = true;
        stats.failed.fetch_add(1, Ordering::Relaxed);
        tracing::error!(
            "recorder: writing {}: {e}; the recording stops here (the gateway and \
             its CAN output go on; lost records are counted)",
            self.path.display()
        );
    }
}

impl Files {
    /// The next file name: the pattern expanded now, made unique among the run's files.
    fn next_path(&self) -> PathBuf {
        let base = expand_pattern(&self.pattern, SystemTime::now()).unwrap_or_default();
        let taken = |p: &Path| self.used.iter().any(|d| d == p);
        let mut p = PathBuf::from(&base);
        let mut n = 1;
        while taken(&p) {
            p = PathBuf::from(format!("{base}-{n}"));
            n += 1;
        }
        p
    }

    fn open(&mut self, path: &Path) -> std::io::Result<()> {
        let f = File::create(path)?;
        // The vehicle log and the sends file are conveniences beside the recording: one
        // that cannot be created (a recording to /dev/full, whose directory is not
        // writable) is logged, and its lines are counted as lost.
        let vehicle = create_beside(&vehicle_log_path(path), "the vehicle log", "vehicle frames");
        let mut sends = create_beside(&sends_path(path), "the send instants", "send instants");
        if let (Some(w), Some(start)) = (sends.as_mut(), self.start_ns) {
            if let Err(e) = writeln!(w, "{SENDS_HEADER}\nstart {start}") {
                tracing::error!("recorder: writing the send instants: {e}");
                sends = None;
            }
        }
        let mut info = self.info.clone();
        info.created_ns = now_ns();
        let rec = RecordingWriter::new(BufWriter::with_capacity(256 << 10, f), &info)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        self.used.push(path.to_path_buf());
        self.current = Some(Current {
            path: path.to_path_buf(),
            rec,
            vehicle,
            sends,
            bytes: 0,
            failed: false,
        });
        Ok(())
    }

    /// Close the current file; with `keep`, delete the oldest beyond it.
    fn close(&mut self, stats: &RecorderStats) {
        if let Some(c) = self.current.take() {
            let mut ok = !c.failed;
            ok &= c.rec.finish().is_ok();
            for mut v in [c.vehicle, c.sends].into_iter().flatten() {
                ok &= v.flush().is_ok();
            }
            if !ok && !c.failed {
                stats.failed.fetch_add(1, Ordering::Relaxed);
                tracing::error!(
                    "recorder: {} could not be written to the end",
                    c.path.display()
                );
            }
            self.done.push(c.path);
        }
        if let Some(k) = self.keep {
            while self.done.len() > k {
                let old = self.done.remove(0);
                let _ = std::fs::remove_file(vehicle_log_path(&old));
                let _ = std::fs::remove_file(sends_path(&old));
                match std::fs::remove_file(&old) {
                    Ok(()) => {
                        tracing::info!("recorder: removed {} (record.keep = {k})", old.display())
                    }
                    Err(e) => tracing::warn!("recorder: cannot remove {}: {e}", old.display()),
                }
            }
        }
    }

    fn write(&mut self, item: &Item, stats: &RecorderStats) {
        if let (Some(max), Some(c)) = (self.max_bytes, self.current.as_ref()) {
            if c.bytes >= max && !c.failed {
                self.close(stats);
                let next = self.next_path();
                match self.open(&next) {
                    Ok(()) => {
                        stats.files.fetch_add(1, Ordering::Relaxed);
                        tracing::info!("recorder: now writing {}", next.display());
                    }
                    Err(e) => {
                        tracing::error!(
                            "recorder: cannot create {}: {e}; recording stops",
                            next.display()
                        );
                    }
                }
            }
        }
        let Some(c) = self.current.as_mut() else {
            stats.failed.fetch_add(1, Ordering::Relaxed);
            return;
        };
        if c.failed {
            stats.failed.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let r = match item {
            Item::Record(t, bytes) => {
                c.bytes += 12 + bytes.len() as u64;
                c.rec.write(*t, bytes).map_err(|e| e.to_string())
            }
            Item::Frame(at, frame) => {
                let Some(v) = c.vehicle.as_mut() else {
                    stats.failed.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                self.line.clear();
                append_line(&mut self.line, *at, &self.iface, frame);
                c.bytes += self.line.len() as u64;
                v.write_all(self.line.as_bytes()).map_err(|e| e.to_string())
            }
            Item::Start(ns) => {
                // Known from now on; the first file was opened before it came.
                let first = self.start_ns.replace(*ns).is_none();
                match c.sends.as_mut() {
                    Some(w) if first => {
                        writeln!(w, "{SENDS_HEADER}\nstart {ns}").map_err(|e| e.to_string())
                    }
                    _ => Ok(()),
                }
            }
            Item::Send(_) | Item::Taken(_) => {
                let Some(w) = c.sends.as_mut().filter(|_| self.start_ns.is_some()) else {
                    stats.failed.fetch_add(1, Ordering::Relaxed);
                    return;
                };
                self.line.clear();
                match item {
                    Item::Send(mark) => mark.to_line(&mut self.line),
                    Item::Taken(t) => t.to_line(&mut self.line),
                    _ => {}
                }
                self.line.push('\n');
                c.bytes += self.line.len() as u64;
                w.write_all(self.line.as_bytes()).map_err(|e| e.to_string())
            }
        };
        match r {
            Ok(()) => match item {
                Item::Record(..) => stats.records.fetch_add(1, Ordering::Relaxed),
                Item::Frame(..) => stats.frames.fetch_add(1, Ordering::Relaxed),
                Item::Send(..) => stats.sends.fetch_add(1, Ordering::Relaxed),
                Item::Start(..) | Item::Taken(..) => 0,
            },
            Err(e) => {
                c.fail(stats, &e);
                0
            }
        };
    }

    /// Push buffered bytes to the files when the queue is idle; a failure is as a write's.
    fn flush(&mut self, stats: &RecorderStats) {
        if let Some(c) = self.current.as_mut().filter(|c| !c.failed) {
            let r = [c.vehicle.as_mut(), c.sends.as_mut()]
                .into_iter()
                .flatten()
                .try_for_each(|v| v.flush())
                .map_err(|e| e.to_string())
                .and_then(|()| c.rec.flush().map_err(|e| e.to_string()));
            if let Err(e) = r {
                c.fail(stats, &e);
            }
        }
    }
}

/// A text file beside a recording, or `None` (logged: its `what` are not recorded).
fn create_beside(path: &Path, name: &str, what: &str) -> Option<BufWriter<File>> {
    match File::create(path) {
        Ok(v) => Some(BufWriter::new(v)),
        Err(e) => {
            tracing::error!(
                "recorder: cannot create {name} {}: {e}; {what} are not recorded",
                path.display()
            );
            None
        }
    }
}

fn writer(
    mut files: Files,
    rx: Receiver<Item>,
    spare: mpsc::Sender<Vec<u8>>,
    stats: &RecorderStats,
) {
    loop {
        let item = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(i) => i,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                files.flush(stats);
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        files.write(&item, stats);
        if let Item::Record(_, buf) = item {
            let _ = spare.send(buf);
        }
    }
    files.close(stats);
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn sampling() -> SamplingHeader {
        SamplingHeader {
            direction: crate::head::sampling::SamplingMode::Iq,
            sign_pattern: None,
        }
    }

    /// Records and frames arrive in their files; rotation keeps the newest `keep`.
    #[test]
    fn records_and_vehicle_frames_are_written_and_rotated() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.rec");
        let cfg = RecordConfig {
            path: path.display().to_string(),
            max_mb: Some(1),
            keep: Some(2),
        };
        let (r, join) = Recorder::start(&cfg, &sampling(), "test", "can1").unwrap();
        let rec = vec![7u8; 100_000];
        let frame =
            CanFrame::new_data(crate::codec::make_id(0x130, false).unwrap(), &[1, 2]).unwrap();
        r.schedule_start(1_000);
        for i in 0..35 {
            r.record(&rec);
            r.vehicle_frame(&frame, 1_500_000_000);
            r.send_mark(SendMark {
                wall_ns: 2_000 + i,
                after: Some(crate::gateway::live_timing::RecordKey {
                    sequence: i,
                    head_time_ns: 5,
                }),
            });
            // Never more than the queue holds at once: no drops in this test.
            std::thread::sleep(Duration::from_millis(2));
        }
        let stats = Arc::clone(&r.stats);
        drop(r);
        join.finish(Duration::from_secs(10));
        assert_eq!(stats.records.load(Ordering::Relaxed), 35);
        assert_eq!(stats.dropped.load(Ordering::Relaxed), 0);
        // 35 records of 100 kB at 1 MB per file: 4 files; the newest 2 are kept.
        assert_eq!(stats.files.load(Ordering::Relaxed), 4);
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "d.rec-2",
                "d.rec-2.sends",
                "d.rec-2.vehicle.log",
                "d.rec-3",
                "d.rec-3.sends",
                "d.rec-3.vehicle.log"
            ]
        );
        // Each sends file starts with the run's schedule start, and reads back.
        let p = dir.path().join("d.rec-3.sends");
        let t = crate::gateway::live_timing::Timeline::read(&p).unwrap();
        assert_eq!(t.start_ns, 1_000);
        assert!(!t.marks.is_empty());
        assert_eq!(t.marks.last().unwrap().wall_ns, 2_034);
        let log = std::fs::read_to_string(dir.path().join("d.rec-3.vehicle.log")).unwrap();
        assert!(
            log.starts_with("(0000000001.500000) can1 130#0102\n"),
            "{log}"
        );
        let mut rd = crate::head::protocol::recording::RecordingReader::new(
            File::open(dir.path().join("d.rec-3")).unwrap(),
        )
        .unwrap();
        assert_eq!(rd.info().creator, "test");
        let (_, b) = rd.next_raw().unwrap().unwrap();
        assert_eq!(b, rec.as_slice());
    }

    /// `/dev/full`: every write fails; the failure is counted, `record` never blocks.
    #[test]
    fn a_full_disk_is_counted_and_never_blocks() {
        let cfg = RecordConfig {
            path: "/dev/full".into(),
            max_mb: None,
            keep: None,
        };
        // The vehicle log beside /dev/full cannot be created in /dev as a user: use a
        // symlink in a temporary directory instead.
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("full.rec");
        std::os::unix::fs::symlink("/dev/full", &link).unwrap();
        let cfg = RecordConfig {
            path: link.display().to_string(),
            ..cfg
        };
        let (r, join) = Recorder::start(&cfg, &sampling(), "test", "can1").unwrap();
        let t0 = std::time::Instant::now();
        let rec = vec![1u8; 12_340];
        for _ in 0..2000 {
            r.record(&rec);
        }
        // 2000 try_sends: microseconds each; 2 s allowed for a loaded machine.
        assert!(t0.elapsed() < Duration::from_secs(2));
        let stats = Arc::clone(&r.stats);
        drop(r);
        join.finish(Duration::from_secs(10));
        let lost = stats.failed.load(Ordering::Relaxed) + stats.dropped.load(Ordering::Relaxed);
        assert!(stats.failed.load(Ordering::Relaxed) >= 1);
        // Every record is either written (into the 256 KB buffer before the first flush
        // failed) or counted as lost.
        assert_eq!(stats.records.load(Ordering::Relaxed) + lost, 2000);
    }
}
