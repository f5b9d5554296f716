//! Raw sample streams on the live byte inputs (`input.format = "raw"` over tcp, udp, unix
//! and stdin): the tokio side of [`crate::head::raw`].
//!
//! The reading task only cuts the stream into gapless blocks ([`BlockCutter`]); the DSP runs
//! on a thread of its own behind a bounded queue (at most 32 blocks or 4 MB: one network
//! read's burst). When a block is complete and due ([`Thinning`]), it joins the queue if there
//! is room; otherwise it is skipped and the stride grows. So a stream faster than the DSP
//! never makes a growing queue: the DSP works on an evenly spaced subset (one block every
//! `stride`), every block keeps its own sequence number and head time, and what
//! was skipped shows on the bus as `TLDV_Quality.SequenceGaps` (the tracker counts the missing
//! sequence numbers) and in the log, once a second while it lasts and in a summary when the
//! stream ends:
//!
//! ```text
//! WARN raw tcp://127.0.0.1:7000 from 127.0.0.1:36326: the DSP keeps up with 1 block in 5: 7820 of 9766 blocks skipped (80.1 %) in the last 1.00 s (TLDV_Quality.SequenceGaps counts them)
//! WARN raw tcp://127.0.0.1:7000 from 127.0.0.1:36326: stream ended after 48828 blocks (768 bytes of a partial block left): 224 processed, 48604 skipped (99.5 %)
//! ```
//!
//! The summary is logged once the DSP thread has ended, so "processed" is exact: each of
//! those blocks was made a record, handed to `--record`'s recorder and measured. A stream
//! the service's stop cuts off (every UDP stream ends so) hands its thread and its summary
//! to [`Producers`]: the thread ends after the block in hand, and the service joins it
//! before it closes the recorder. Raw UDP adds what its datagrams showed ([`UdpCount`]).

use crate::gateway::pipeline::Pipeline;
use crate::gateway::tracker::Measurement;
use crate::head::raw::{BlockCutter, BlockEncoder, RawFormat, Thinning};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncReadExt};
use tokio::sync::mpsc;

/// What a raw stream (or a serial port) hands its input task: a measurement, or why a block or
/// a read failed (the input task makes these its events; kept apart so this file does not
/// depend on `input.rs`, which starts it).
#[derive(Clone)]
pub(crate) struct Sink {
    /// Where the results go.
    pub(crate) tx: mpsc::Sender<Result<Measurement, SourceFault>>,
    /// `--record`: every record made from a block (or a line), handed over before it is
    /// processed, as the other inputs hand theirs.
    pub(crate) recorder: Option<super::recorder::Recorder>,
    /// Where a DSP thread goes when its stream is cut off by a stop, to be joined before the
    /// recorder closes.
    pub(crate) producers: Producers,
}

/// The DSP threads that a stop cut loose from their stream (its task was dropped while
/// blocks were queued): the service joins them ([`Producers::join_all`]) after the input
/// tasks have ended and before it closes the recorder, so every record a thread made reaches
/// the recording and the recorder's count is final when it is logged.
#[derive(Clone, Default)]
pub(crate) struct Producers(Arc<Mutex<Vec<Kept>>>);

/// A DSP thread cut loose, with its stream's summary to log once it has ended.
struct Kept {
    handle: JoinHandle<Pipeline>,
    summary: Option<Summary>,
    done: Arc<AtomicU64>,
}

impl std::fmt::Debug for Producers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Producers")
    }
}

impl Producers {
    fn keep(&self, k: Kept) {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).push(k);
    }

    /// Wait (blocking) at most `within` for every thread kept, then log its stream's summary
    /// with the blocks it processed; one still running then is warned about and left (it
    /// ends at its next block).
    pub(crate) fn join_all(&self, within: Duration) {
        let kept = std::mem::take(&mut *self.0.lock().unwrap_or_else(|e| e.into_inner()));
        let deadline = Instant::now() + within;
        for k in kept {
            while !k.handle.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(2));
            }
            if k.handle.is_finished() {
                let _ = k.handle.join();
            } else {
                tracing::warn!("a raw DSP thread did not end within {within:?} of the stop");
            }
            if let Some(s) = k.summary {
                s.log(k.done.load(Ordering::Relaxed));
            }
        }
    }
}

/// Why a block of a raw stream (or a line of a serial port) gave no measurement: where, and
/// the cause, kept.
#[derive(Debug, thiserror::Error)]
#[error("{at}")]
pub struct SourceFault {
    /// Where: the input and the block, line or read.
    pub at: String,
    /// Why (`None`: `at` says it all, e.g. a garbage line).
    #[source]
    pub source: Option<Box<dyn std::error::Error + Send + Sync>>,
}

impl SourceFault {
    /// A fault at `at` caused by `e`.
    pub(crate) fn new(at: String, e: impl std::error::Error + Send + Sync + 'static) -> Self {
        SourceFault {
            at,
            source: Some(Box::new(e)),
        }
    }
}

/// The DSP thread of one raw stream: takes numbered blocks, makes them records, runs the
/// pipeline, sends the measurements.
pub(crate) struct Dsp {
    to: Option<SyncSender<(u64, Vec<u8>)>>,
    back: Receiver<Vec<u8>>,
    spare: Vec<Vec<u8>>,
    /// Blocks handed over and not yet given back (queued or being encoded).
    in_flight: usize,
    handle: Option<JoinHandle<Pipeline>>,
    /// Set when the stream's task is dropped (a stop): the thread ends after the block in
    /// hand instead of working through the queue.
    cancel: Arc<AtomicBool>,
    producers: Producers,
    /// Blocks the thread has processed (made a record of and run through the pipeline).
    done: Arc<AtomicU64>,
    /// The stream's summary, logged by [`Producers::join_all`] after a stop.
    on_stop: Option<Summary>,
}

impl Drop for Dsp {
    /// A stop dropped the stream's task before [`Dsp::finish`]: the thread is told to end and
    /// handed to [`Producers`], which the service joins before it closes the recorder.
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
        self.to = None;
        if let Some(handle) = self.handle.take() {
            self.producers.keep(Kept {
                handle,
                summary: self.on_stop.take(),
                done: Arc::clone(&self.done),
            });
        }
    }
}

impl Dsp {
    /// Start the thread with `pipeline`; measurements go to `tx`.
    pub(crate) fn start(
        format: RawFormat,
        mut pipeline: Pipeline,
        tx: Sink,
        what: String,
    ) -> std::io::Result<Self> {
        // A bounded queue, deep enough to take the blocks of one network read (a burst) and
        // at most QUEUE_BYTES: never a growing queue.
        let depth = (QUEUE_BYTES / format.block_bytes().max(1)).clamp(1, MAX_QUEUE);
        let (to, rx) = sync_channel::<(u64, Vec<u8>)>(depth);
        let (give_back, back) = sync_channel::<Vec<u8>>(depth + 2);
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = Arc::clone(&cancel);
        let producers = tx.producers.clone();
        let done = Arc::new(AtomicU64::new(0));
        let counted = Arc::clone(&done);
        let handle = std::thread::Builder::new()
            .name("tldv-raw-dsp".into())
            .spawn(move || {
                let mut enc = BlockEncoder::new(format);
                let mut rec = Vec::new();
                while let Ok((k, block)) = rx.recv() {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let made = enc.encode(&block, k, &mut rec);
                    let _ = give_back.try_send(block);
                    if let (Ok(()), Some(r)) = (&made, &tx.recorder) {
                        r.record(&rec);
                    }
                    let ev = match made {
                        Ok(()) => pipeline
                            .process(&rec)
                            .map_err(|e| SourceFault::new(format!("{what} block {k}"), e)),
                        Err(e) => Err(SourceFault::new(what.clone(), e)),
                    };
                    counted.fetch_add(1, Ordering::Relaxed);
                    if tx.tx.blocking_send(ev).is_err() {
                        break;
                    }
                }
                pipeline
            })?;
        Ok(Dsp {
            to: Some(to),
            back,
            spare: Vec::new(),
            in_flight: 0,
            handle: Some(handle),
            cancel,
            producers,
            done,
            on_stop: None,
        })
    }

    /// Hand block `k` to the DSP's queue if it has room: how many blocks were queued before
    /// it, or `None` when the queue is full.
    fn offer(&mut self, k: u64, block: &[u8]) -> Option<usize> {
        while let Ok(b) = self.back.try_recv() {
            self.spare.push(b);
            self.in_flight = self.in_flight.saturating_sub(1);
        }
        let mut buf = self.spare.pop().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(block);
        let Some(to) = &self.to else {
            self.spare.push(buf);
            return None;
        };
        match to.try_send((k, buf)) {
            Ok(()) => {
                self.in_flight += 1;
                Some(self.in_flight - 1)
            }
            Err(TrySendError::Full((_, b)) | TrySendError::Disconnected((_, b))) => {
                self.spare.push(b);
                None
            }
        }
    }

    /// Wait until every block handed over is processed; returns the pipeline.
    pub(crate) async fn finish(mut self) -> Option<Pipeline> {
        self.to = None;
        let h = self.handle.take()?;
        tokio::task::spawn_blocking(move || h.join().ok())
            .await
            .ok()
            .flatten()
    }
}

/// One stream's block accounting and its log lines.
pub(crate) struct StreamCut {
    what: String,
    cutter: BlockCutter,
    thin: Thinning,
    last_log: Instant,
    logged: (u64, u64),
    warned: bool,
}

/// Most bytes of blocks queued in front of the DSP (the queue is this deep in blocks, at
/// most [`MAX_QUEUE`], at least 1).
const QUEUE_BYTES: usize = 4 << 20;
/// Most blocks queued in front of the DSP (3.3 ms of 3 × 1024 samples at 10 MS/s).
const MAX_QUEUE: usize = 32;

/// Bytes asked for per read of a stream: at most this many arrive at once (a burst of 42
/// blocks of 3 × 1024 i16), which the queue takes without refusing.
const READ_BYTES: usize = 256 << 10;

/// How often the skipped share is logged while blocks are being skipped.
const LOG_EVERY: Duration = Duration::from_secs(1);

impl StreamCut {
    /// Accounting for a stream `what` of `format`.
    pub(crate) fn new(what: String, format: &RawFormat) -> Self {
        StreamCut {
            what,
            cutter: BlockCutter::new(format.block_bytes()),
            thin: Thinning::default(),
            last_log: Instant::now(),
            logged: (0, 0),
            warned: false,
        }
    }

    /// Bytes as they arrived: every block they complete is offered to `dsp`.
    pub(crate) fn push(&mut self, bytes: &[u8], dsp: &mut Dsp) {
        let thin = &mut self.thin;
        let _ = self.cutter.push::<()>(bytes, |k, block| {
            thin.offer(k, || dsp.offer(k, block));
            Ok(())
        });
        let (o, sk) = (
            self.thin.offered - self.logged.0,
            self.thin.skipped - self.logged.1,
        );
        // The first skip is said at once (a burst may be over within a second), then at
        // most once a second while skipping goes on.
        let due = !self.warned || self.last_log.elapsed() >= LOG_EVERY;
        if sk > 0 && due {
            tracing::warn!(
                "{}: the DSP keeps up with 1 block in {}: {sk} of {o} blocks skipped ({:.1} %) \
                 in the last {:.2} s (TLDV_Quality.SequenceGaps counts them)",
                self.what,
                self.thin.stride(),
                100.0 * sk as f64 / o.max(1) as f64,
                self.last_log.elapsed().as_secs_f64()
            );
            self.warned = true;
        }
        if (sk > 0 && due) || (sk == 0 && self.last_log.elapsed() >= LOG_EVERY) {
            self.logged = (self.thin.offered, self.thin.skipped);
            self.last_log = Instant::now();
        }
    }

    /// What the end-of-stream line says, `more` appended (after `; `), a warning when `warn`
    /// (or when blocks were skipped).
    fn summary(&self, more: String, warn: bool) -> Summary {
        Summary {
            what: self.what.clone(),
            blocks: self.cutter.blocks,
            partial: self.cutter.partial(),
            offered: self.thin.offered,
            skipped: self.thin.skipped,
            more,
            warn,
        }
    }
}

/// A stream's end-of-run line, logged once the DSP thread has ended (so "processed" is what
/// it processed: made records of, handed to `--record`, and measured).
#[derive(Debug, Clone)]
struct Summary {
    what: String,
    blocks: u64,
    partial: usize,
    offered: u64,
    skipped: u64,
    more: String,
    warn: bool,
}

impl Summary {
    fn log(&self, processed: u64) {
        // Handed to the DSP but not processed: still queued when a stop cut the stream off.
        let queued = (self.offered - self.skipped).saturating_sub(processed);
        let queued = if queued > 0 {
            format!(", {queued} queued at the stop (not processed)")
        } else {
            String::new()
        };
        let mut line = format!(
            "{}: stream ended after {} blocks ({} bytes of a partial block left): {processed} \
             processed, {} skipped ({:.1} %){queued}",
            self.what,
            self.blocks,
            self.partial,
            self.skipped,
            100.0 * self.skipped as f64 / self.offered.max(1) as f64
        );
        if !self.more.is_empty() {
            line.push_str("; ");
            line.push_str(&self.more);
        }
        if self.skipped > 0 || self.warn {
            tracing::warn!("{line}");
        } else {
            tracing::info!("{line}");
        }
    }
}

/// A stream being read: its accounting and its DSP thread (and, for UDP, the datagram
/// counts). At its end ([`Stream::finish`]) the DSP is joined and the summary logged; when a
/// stop drops it first, the thread and the summary go to [`Producers`], which logs the
/// summary once the thread has ended.
struct Stream {
    cut: StreamCut,
    dsp: Option<Dsp>,
    udp: Option<UdpCount>,
}

impl Stream {
    fn push(&mut self, bytes: &[u8]) {
        if let Some(d) = self.dsp.as_mut() {
            self.cut.push(bytes, d);
        }
    }

    fn summary(&self) -> Summary {
        match &self.udp {
            Some(u) => self.cut.summary(u.describe(), u.troubled()),
            None => self.cut.summary(String::new(), false),
        }
    }

    /// The stream ended: wait until the DSP has worked through its queue, log the summary;
    /// the pipeline for the next stream.
    async fn finish(mut self) -> Option<Pipeline> {
        let dsp = self.dsp.take()?;
        let done = Arc::clone(&dsp.done);
        let pipeline = dsp.finish().await;
        self.summary().log(done.load(Ordering::Relaxed));
        pipeline
    }
}

impl Drop for Stream {
    fn drop(&mut self) {
        if let Some(mut d) = self.dsp.take() {
            d.on_stop = Some(self.summary());
        }
    }
}

/// Read a raw byte stream to its end (or an error, logged), DSP on its own thread. Returns
/// the pipeline for the next stream.
pub(crate) async fn read_stream<R: AsyncRead + Unpin>(
    mut r: R,
    what: String,
    format: RawFormat,
    pipeline: Pipeline,
    tx: &Sink,
) -> Option<Pipeline> {
    let dsp = match Dsp::start(format, pipeline, tx.clone(), what.clone()) {
        Ok(d) => d,
        Err(e) => {
            tracing::error!("{what}: cannot start the DSP thread: {e}");
            return None;
        }
    };
    let mut stream = Stream {
        cut: StreamCut::new(what.clone(), &format),
        dsp: Some(dsp),
        udp: None,
    };
    let mut buf = vec![0u8; READ_BYTES];
    loop {
        match r.read(&mut buf).await {
            Ok(0) => break,
            Ok(n) => stream.push(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                let _ = tx
                    .tx
                    .send(Err(SourceFault::new(format!("{what}: read"), e)))
                    .await;
                break;
            }
        }
    }
    stream.finish().await
}

/// Raw samples in UDP datagrams, concatenated in arrival order. Raw datagrams carry no
/// sequence numbers, so a datagram lost on the network cannot be seen: it shifts the blocks
/// (send whole blocks per datagram, or use TCP, where it matters). What can be seen is
/// counted and said in the end-of-run summary ([`UdpCount`]): datagrams the kernel dropped
/// because this socket's buffer was full (`SO_RXQ_OVFL`, Linux), and datagrams whose length
/// is not a whole number of sample frames (a lost one of those also misplaces the beams).
pub(crate) async fn read_udp(
    sock: tokio::net::UdpSocket,
    what: String,
    format: RawFormat,
    pipeline: Pipeline,
    tx: Sink,
) {
    let Ok(dsp) = Dsp::start(format, pipeline, tx.clone(), what.clone()) else {
        tracing::error!("{what}: cannot start the DSP thread");
        return;
    };
    let overflow = count_kernel_drops(&sock);
    if let Err(e) = &overflow {
        tracing::warn!(
            "{what}: the kernel's count of dropped datagrams (SO_RXQ_OVFL) is not available \
             ({e}): datagrams dropped for a full socket buffer go unseen"
        );
    }
    // Logged when the task ends (the stream has no end of its own: a stop drops it).
    let mut stream = Stream {
        cut: StreamCut::new(what.clone(), &format),
        dsp: Some(dsp),
        udp: Some(UdpCount::new(frame_bytes(&format), overflow.is_ok())),
    };
    let mut buf = vec![0u8; 65_536];
    let mut cmsg = nix::cmsg_space!(u32);
    loop {
        let got = sock
            .async_io(tokio::io::Interest::READABLE, || {
                recv_counted(&sock, &mut buf, &mut cmsg)
            })
            .await;
        match got {
            Ok((n, dropped)) => {
                let count = stream
                    .udp
                    .as_mut()
                    .map(|u| (u.datagram(n, dropped), u.frame));
                if let Some((true, frame)) = count {
                    tracing::warn!(
                        "{what}: a datagram of {n} bytes is not a whole number of {}-byte \
                         sample frames: a lost datagram would misplace the beams, and raw \
                         datagrams carry no sequence numbers to see it by (send whole blocks \
                         per datagram, or use TCP); counted in the end summary",
                        frame
                    );
                }
                stream.push(&buf[..n]);
            }
            Err(e) => {
                if tx
                    .tx
                    .send(Err(SourceFault::new("udp receive".into(), e)))
                    .await
                    .is_err()
                {
                    return;
                }
            }
        }
    }
}

/// Bytes of one sample frame of `format` on the wire: one sample of every beam (interleaved),
/// or one sample (planar, where a block's beams follow each other).
fn frame_bytes(format: &RawFormat) -> usize {
    match format.layout {
        crate::head::raw::Layout::Interleaved => format.beams * format.sample.byte_len(),
        crate::head::raw::Layout::Planar => format.sample.byte_len(),
    }
    .max(1)
}

/// Ask the kernel to attach its count of datagrams dropped on `sock` to every datagram.
fn count_kernel_drops(sock: &tokio::net::UdpSocket) -> nix::Result<()> {
    nix::sys::socket::setsockopt(sock, nix::sys::socket::sockopt::RxqOvfl, &1)
}

/// One datagram into `buf`: its length, and the kernel's drop count if it came with one.
fn recv_counted(
    sock: &tokio::net::UdpSocket,
    buf: &mut [u8],
    cmsg: &mut [u8],
) -> std::io::Result<(usize, Option<u32>)> {
    use nix::sys::socket::{recvmsg, ControlMessageOwned, MsgFlags};
    use std::os::fd::AsRawFd;
    let mut iov = [std::io::IoSliceMut::new(buf)];
    let msg = recvmsg::<()>(sock.as_raw_fd(), &mut iov, Some(cmsg), MsgFlags::empty())
        .map_err(std::io::Error::from)?;
    let mut dropped = None;
    if let Ok(cs) = msg.cmsgs() {
        for c in cs {
            if let ControlMessageOwned::RxqOvfl(d) = c {
                dropped = Some(d);
            }
        }
    }
    Ok((msg.bytes, dropped))
}

/// What a raw UDP stream's datagrams showed, for the end-of-run summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct UdpCount {
    /// Bytes of a sample frame.
    pub(crate) frame: usize,
    /// Datagrams received.
    pub(crate) datagrams: u64,
    /// Bytes received.
    pub(crate) bytes: u64,
    /// Datagrams whose length is not a whole number of frames.
    pub(crate) unaligned: u64,
    /// Datagrams the kernel dropped for a full socket buffer (its count since the socket was
    /// made, the newest seen); `None` when the kernel does not say.
    pub(crate) kernel_dropped: Option<u32>,
}

impl UdpCount {
    /// Counts for frames of `frame` bytes; `kernel`: the kernel's drop count was asked for.
    pub(crate) fn new(frame: usize, kernel: bool) -> Self {
        UdpCount {
            frame,
            datagrams: 0,
            bytes: 0,
            unaligned: 0,
            kernel_dropped: kernel.then_some(0),
        }
    }

    /// A datagram of `n` bytes, with the kernel's drop count if attached; true the first
    /// time a datagram is not a whole number of frames (to be said at once).
    pub(crate) fn datagram(&mut self, n: usize, dropped: Option<u32>) -> bool {
        self.datagrams += 1;
        self.bytes += n as u64;
        if let (Some(d), Some(k)) = (dropped, self.kernel_dropped.as_mut()) {
            *k = (*k).max(d);
        }
        if !n.is_multiple_of(self.frame) {
            self.unaligned += 1;
            return self.unaligned == 1;
        }
        false
    }

    /// The summary's datagram part.
    pub(crate) fn describe(&self) -> String {
        let kernel = match self.kernel_dropped {
            Some(k) => format!("{k} dropped by the kernel (socket buffer full)"),
            None => "drops by the kernel not known".into(),
        };
        format!(
            "{} datagrams ({} bytes) received, {kernel}, {} not a whole number of {}-byte \
             sample frames; datagrams lost on the network cannot be seen (no sequence numbers)",
            self.datagrams, self.bytes, self.unaligned, self.frame
        )
    }

    /// Whether anything was seen lost or misaligned.
    fn troubled(&self) -> bool {
        self.unaligned > 0 || self.kernel_dropped.is_some_and(|k| k > 0)
    }
}
