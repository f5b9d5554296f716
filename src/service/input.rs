//! Where laser-head records come from: UDP, TCP, Unix socket, stdin, a recording file, the
//! built-in simulator, or `TLDV_HeadDoppler` frames on a CAN interface; and the vehicle bus
//! (`[vehicle] source = "can:IFACE"`) next to them.
//!
//! Every input is one tokio task of its kind (`run_udp`, `run_listener`, `run_stdin`,
//! `run_file`, `run_sim`, `run_can`, `run_vehicle_bus`) in the [`Inputs`] `JoinSet`. Each task
//! races its body against the shared stop signal in a `select!`, so [`Inputs::shutdown`] ends
//! all of them at their next await point, with no thread to wait for and no poll interval.
//! Stream sockets are tokio listeners read with [`read_framed_async`]; file and simulator
//! records are paced with `sleep_until` on absolute deadlines (start + offset), so pacing
//! does not drift.
//!
//! Records enter the gateway in exactly one place, [`Feed::record`]: it runs the record
//! [`Pipeline`] next to the read (the UDP latency path: no cross-thread wake-up per record)
//! and sends the small `Copy` [`Measurement`] to the service loop. The per-record DSP
//! (≈ 0.1 ms for 3 × 1024 samples) runs inline on the input task: it is short and bounded,
//! the service loop runs on the other worker, and handing it to `spawn_blocking` would add a
//! thread hop to every record (benches/service_latency.rs).
//!
//! Sender control ([`crate::service::senders`]): UDP datagrams pass a [`SenderGate`]; a TCP
//! connection from outside `input.allowed_senders` is closed at once, and while one
//! connection is the head (its last valid record within `gating.input_timeout_ms`) every
//! other connection is closed at once; a silent head is replaced by the newcomer. Each such
//! datagram or connection is an [`InputEvent::Rejected`]. The `unix:` socket file is created
//! with `input.unix_socket_mode` and never replaces a file that is not a socket.
//!
//! With a systemd watchdog, the head input's task also runs a [`Heartbeat`] in its
//! `select!`: it beats [`Stage::Input`] while the task is polled, idle or not, so only an
//! input blocked inside a call (not awaiting) stops the beats.

use super::record_queue::RecordQueue;
use super::watchdog::{Progress, Stage};
use crate::app::assemble::load_scenario;
use crate::app::config::{Config, ConfigError, InputFormat, InputSource, Pace};
use crate::app::ip_range::IpRange;
use crate::bus::socketcan::SocketCanSource;
use crate::codec::{CanFrame, Database, DbcError};
use crate::gateway::head_frames::HeadAssembler;
use crate::gateway::pipeline::{Pipeline, PipelineError};
use crate::gateway::tracker::Measurement;
use crate::head::protocol::asyncio::read_framed_async;
use crate::head::protocol::recording::{EntryError, RecordingEntries, RecordingReader};
use crate::head::protocol::ProtocolError;
use crate::head::raw::{BlockSource, RawFormat, RawReader};
use crate::service::senders::{Rejection, SenderGate};
use crate::signals::HeadFrameError;
use crate::sim::{SimError, Simulator};
use crate::vehicle::VehicleSource;
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use thiserror::Error;
use tokio::io::{AsyncRead, BufReader};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::{sleep_until, Instant};

/// Why an input turned a record or frame away ([`InputEvent::Malformed`]), causes kept.
#[derive(Debug, Error)]
pub enum MalformedInput {
    /// The record pipeline refused the record (decoding, DSP, sampling).
    #[error(transparent)]
    Record(#[from] PipelineError),
    /// A record or datagram longer than `input.max_record_bytes`.
    #[error("{what} of {len} bytes exceeds input.max_record_bytes = {max}")]
    TooLong {
        /// "record" or "datagram".
        what: &'static str,
        /// Its length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A byte stream's framing broke (cut inside a record, a bad length prefix, a read
    /// error): the stream ends.
    #[error("{}", stream_fault(.0))]
    Framing(#[source] ProtocolError),
    /// A corrupt recording entry: the recording ends there.
    #[error(transparent)]
    Entry(Arc<EntryError>),
    /// A frame from a CAN head that does not assemble into a measurement.
    #[error("can:{iface}")]
    HeadFrame {
        /// The interface.
        iface: String,
        /// Why.
        #[source]
        source: HeadFrameError,
    },
    /// Receiving from a CAN head failed.
    #[error("can:{iface}")]
    CanHead {
        /// The interface.
        iface: String,
        /// Why.
        #[source]
        source: crate::bus::BusError,
    },
    /// A vehicle-bus frame that does not decode.
    #[error("vehicle bus")]
    VehicleFrame(#[source] crate::vehicle::VehicleError),
    /// A `TLDV_Command` whose E2E CRC does not match: refused (and acknowledged as such).
    #[error("TLDV_Command (counter {counter}): E2E CRC mismatch, refused")]
    CommandE2e {
        /// Its alive counter.
        counter: u8,
    },
    /// A `TLDV_Command` whose alive counter repeats the last one's: the same frame again,
    /// refused (acknowledged as a bad E2E check) and not done twice.
    #[error("TLDV_Command (counter {counter}): the counter repeats the last command's, refused")]
    CommandRepeated {
        /// Its alive counter.
        counter: u8,
    },
    /// A raw stream's block or a serial port's line that gave no measurement.
    #[error(transparent)]
    Source(super::raw::SourceFault),
    /// A block of a raw, WAV or SigMF file that cannot be read (the file ends there).
    #[error(transparent)]
    Block(crate::head::raw::ReadError),
    /// Receiving a datagram failed (the socket stays open).
    #[error("UDP receive")]
    UdpReceive(#[source] std::io::Error),
    /// The simulated head failed to make a record.
    #[error("simulator")]
    Simulator(#[source] SimError),
}

/// What a broken stream's framing is called in the log.
fn stream_fault(e: &ProtocolError) -> &'static str {
    match e {
        ProtocolError::Truncated { .. } => "stream ended inside a record",
        ProtocolError::Io { .. } => "stream read",
        _ => "stream dropped",
    }
}

/// A datagram or connection that sender control turned away ([`InputEvent::Rejected`]).
#[derive(Debug)]
pub struct RejectedInput {
    /// What arrived where: `UDP datagram` or `tcp://…: connection`.
    pub what: String,
    /// The peer (`None`: a local client of a `unix:` socket).
    pub peer: Option<SocketAddr>,
    /// Why it was turned away.
    pub why: RejectReason,
}

/// Why sender control turned a peer away.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// The sender gate's rule (allowed ranges, one head at a time).
    Sender(Rejection),
    /// Another connection is the head and has not gone silent.
    HeadConnected {
        /// The head's peer (`None`: a local client).
        head: Option<SocketAddr>,
    },
}

impl std::fmt::Display for RejectedInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let peer = peer_name(self.peer);
        match (&self.why, self.what.as_str()) {
            (RejectReason::Sender(r), "UDP datagram") => write!(f, "UDP datagram from {peer}: {r}"),
            (RejectReason::Sender(r), what) => write!(f, "{what}: connection from {peer}: {r}"),
            (RejectReason::HeadConnected { head }, what) => write!(
                f,
                "{what}: connection from {peer}: {} is the head",
                peer_name(*head)
            ),
        }
    }
}

/// What an input delivers to the service loop.
///
/// `Measurement` is much larger than the other variants on purpose: it is plain `Copy` data
/// moved through the channel, and boxing it would allocate once per record.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum InputEvent {
    /// A measurement is ready.
    Measurement(Measurement),
    /// A record or frame was rejected (counted, logged at a limited rate with its causes).
    Malformed(MalformedInput),
    /// Sender control turned a datagram or connection away (counted, logged at a limited
    /// rate).
    Rejected(RejectedInput),
    /// This many records were dropped (the oldest) because the input queue was full: the
    /// head sends faster than the pipeline processes.
    Overrun(u64),
    /// A frame from the vehicle bus and when it arrived.
    VehicleFrame(CanFrame, std::time::Instant),
    /// A `TLDV_Command` frame from a CAN output interface (E2E checked by the loop).
    CanCommand(CanFrame),
    /// A request on the control socket (`tldv ctl`), with where its reply goes.
    Control(super::command::Pending),
    /// A finite source (file, stdin, simulator) is exhausted.
    End,
    /// The source failed for good (e.g. accept fails); the service stops with this error.
    Failed(InputError),
}

/// Why an input cannot start or failed for good. Each variant's message names the input;
/// the cause is its `source`.
#[derive(Debug, Error)]
pub enum InputError {
    /// The socket cannot be bound or listened on.
    #[error("cannot listen on {what}")]
    Listen {
        /// The input (`udp://…`, `tcp://…`, `unix:…`).
        what: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The `unix:` path holds a file that is not a socket (it is never replaced).
    #[error(
        "{} exists and is not a socket; not replacing it (remove it or choose another unix: \
         path)",
        path.display()
    )]
    NotASocket {
        /// The path.
        path: PathBuf,
    },
    /// A stale socket at the `unix:` path cannot be removed.
    #[error("cannot remove the stale socket {}", path.display())]
    StaleSocket {
        /// The path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The `unix:` socket's permission bits cannot be set.
    #[error("cannot set mode {mode:#o} on {}", path.display())]
    SocketMode {
        /// The path.
        path: PathBuf,
        /// `input.unix_socket_mode`.
        mode: u32,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Accepting a connection failed.
    #[error("{what}: accept")]
    Accept {
        /// The input.
        what: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The recording cannot be opened.
    #[error("cannot open recording {}", path.display())]
    OpenRecording {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The recording's header is not valid.
    #[error("recording {}", path.display())]
    RecordingHeader {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: ProtocolError,
    },
    /// The `sim:` scenario cannot be loaded.
    #[error("scenario {name}")]
    Scenario {
        /// Name or path.
        name: String,
        /// Why.
        #[source]
        source: SimError,
    },
    /// The simulator cannot run the scenario.
    #[error("simulator")]
    Simulator(#[source] SimError),
    /// The DBC has no usable `TLDV_HeadDoppler` for a `can:` input.
    #[error("can:{iface}")]
    HeadDecoder {
        /// The interface.
        iface: String,
        /// Why.
        #[source]
        source: DbcError,
    },
    /// `pace = "fast"` with an input that has no clock of its own.
    #[error("pace = \"fast\" applies to file:, sim:, wav:, sigmf: and stdin inputs only")]
    FastPace,
    /// The `wav:` file cannot be read as beams.
    #[error("input")]
    Wav(#[source] crate::head::wav::WavError),
    /// The `sigmf:` recording cannot be read as beams.
    #[error("input")]
    Sigmf(#[source] crate::head::sigmf::SigmfError),
    /// A raw `file:` cannot be opened.
    #[error("cannot open raw samples {}", path.display())]
    OpenRaw {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A thread of the input cannot be started.
    #[error("{what}: cannot start a thread")]
    Thread {
        /// The input.
        what: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

type Tx = mpsc::Sender<InputEvent>;

/// Capacity of the input → service channel (records).
const CHANNEL: usize = 1024;

/// How often a `can:` input retries opening an interface that is missing or down (there is
/// no event for an interface appearing without netlink).
const CAN_RETRY: Duration = Duration::from_millis(200);

/// Buffer of stream inputs (TCP, Unix, stdin): a few 12 KB sample records per read.
pub(crate) const STREAM_BUFFER: usize = 64 * 1024;

/// How the head input shows the watchdog it is alive: beat `progress` every `every`.
#[derive(Debug, Clone)]
pub struct Heartbeat {
    /// The watchdog's progress counters.
    pub progress: Arc<Progress>,
    /// Beat period (a fraction of the watchdog's check period,
    /// [`super::watchdog::beat_period`]).
    pub every: Duration,
}

impl Heartbeat {
    /// Beat [`Stage::Input`] forever (or never, without a heartbeat). Raced in the input
    /// task's `select!`, so it runs only while the task is polled.
    async fn run(beat: Option<Heartbeat>) {
        let Some(b) = beat else {
            return std::future::pending().await;
        };
        let mut t = tokio::time::interval(b.every);
        t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            t.tick().await;
            b.progress.beat(Stage::Input);
        }
    }
}

/// The running input tasks and the signal that stops them.
#[derive(Debug)]
pub struct Inputs {
    tasks: JoinSet<()>,
    stop: watch::Sender<bool>,
    /// Raw DSP threads cut loose by the stop (joined by [`Inputs::shutdown`]).
    producers: super::raw::Producers,
}

impl Inputs {
    fn new() -> Self {
        Inputs {
            tasks: JoinSet::new(),
            stop: watch::Sender::new(false),
            producers: super::raw::Producers::default(),
        }
    }

    /// Spawn one input task: `body` runs until it returns or the stop signal is raised;
    /// `beat` (the head input's) runs next to it.
    fn spawn(&mut self, body: impl Future<Output = ()> + Send + 'static, beat: Option<Heartbeat>) {
        let mut stop = self.stop.subscribe();
        self.tasks.spawn(async move {
            tokio::select! {
                biased;
                _ = stop.wait_for(|stopped| *stopped) => {}
                () = body => {}
                () = Heartbeat::run(beat) => {}
            }
        });
    }

    /// Raise the stop signal and wait until every input task has ended (each ends at its
    /// next await point, so this takes microseconds), then until the raw DSP threads the stop
    /// cut loose have ended (each after the block in hand: at most 2 s are waited). Every
    /// record made is with the recorder (`--record`) when this returns.
    pub async fn shutdown(mut self) {
        self.stop.send_replace(true);
        while let Some(r) = self.tasks.join_next().await {
            if let Err(e) = r {
                if e.is_panic() {
                    tracing::error!("input task panicked: {e}");
                }
            }
        }
        let p = self.producers.clone();
        let _ = tokio::task::spawn_blocking(move || p.join_all(Duration::from_secs(2))).await;
    }
}

/// What [`Feed::record`] made of a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fed {
    /// A measurement went to the service loop.
    Measurement,
    /// The record was rejected (a malformed event went to the service loop).
    Malformed,
    /// The service has stopped.
    Stopped,
}

/// Where records enter the gateway: the record [`Pipeline`] and the channel to the service
/// loop. Every byte input hands each record to [`Feed::record`] (via [`Feed::bounded`] for
/// network and stdin records) and nothing else.
struct Feed {
    pipeline: Pipeline,
    tx: Tx,
    max_len: usize,
    /// `--record`: every record goes to the recorder first, as received (never blocks).
    recorder: Option<super::recorder::Recorder>,
    /// Where raw DSP threads go when a stop cuts them loose (see [`Inputs::shutdown`]).
    producers: super::raw::Producers,
}

impl Feed {
    /// The feed of a raw or serial source, whose records are made on a thread of their
    /// own: its pipeline, its event sender, and the sink that thread writes to with the
    /// task that forwards what arrives there ([`forward`]).
    fn into_sink(
        self,
    ) -> (
        Pipeline,
        Tx,
        super::raw::Sink,
        impl Future<Output = ()> + Send,
    ) {
        let (sink, fwd) = forward(self.tx.clone(), self.recorder, self.producers);
        (self.pipeline, self.tx, sink, fwd)
    }

    /// Process one record and deliver its measurement (or why it was rejected).
    async fn record(&mut self, bytes: &[u8]) -> Fed {
        if let Some(r) = &self.recorder {
            r.record(bytes);
        }
        let (ev, fed) = match self.pipeline.process(bytes) {
            Ok(m) => (InputEvent::Measurement(m), Fed::Measurement),
            Err(e) => (InputEvent::Malformed(e.into()), Fed::Malformed),
        };
        if self.send(ev).await {
            fed
        } else {
            Fed::Stopped
        }
    }

    /// [`Feed::record`] for records from the network and stdin, which are first held to
    /// `input.max_record_bytes` (`what`: "record" or "datagram", for the message).
    async fn bounded(&mut self, bytes: &[u8], what: &'static str) -> Fed {
        if bytes.len() > self.max_len {
            let why = MalformedInput::TooLong {
                what,
                len: bytes.len(),
                max: self.max_len,
            };
            return self.malformed(why).await;
        }
        self.record(bytes).await
    }

    /// One result of [`read_framed_async`] on a stream, delivered: `Some` for a record,
    /// `None` when the stream is over. A bad length prefix, a stream cut inside a record or a
    /// read error is one malformed event and ends the stream (framing cannot be
    /// re-synchronised).
    async fn framed(&mut self, got: Result<bool, ProtocolError>, buf: &[u8]) -> Option<Fed> {
        match got {
            Ok(true) => Some(self.bounded(buf, "record").await),
            Ok(false) => None,
            Err(e) => {
                self.malformed(MalformedInput::Framing(e)).await;
                None
            }
        }
    }

    async fn malformed(&self, why: MalformedInput) -> Fed {
        if self.send(InputEvent::Malformed(why)).await {
            Fed::Malformed
        } else {
            Fed::Stopped
        }
    }

    /// Deliver any other event; false when the service has stopped.
    async fn send(&self, ev: InputEvent) -> bool {
        self.tx.send(ev).await.is_ok()
    }
}

/// Receive buffer asked for on the UDP input: at 1 kHz with 3 × 1024 ci16 samples (12 KB per
/// record) the default (~208 KB) rides out only ~17 ms of a stalled gateway thread. The
/// kernel caps the request at `net.core.rmem_max`.
const UDP_RECV_BUFFER: usize = 4 << 20;

fn bind_udp(addr: std::net::SocketAddr) -> std::io::Result<tokio::net::UdpSocket> {
    use socket2::{Domain, Socket, Type};
    let s = Socket::new(Domain::for_address(addr), Type::DGRAM, None)?;
    if let Err(e) = s.set_recv_buffer_size(UDP_RECV_BUFFER) {
        tracing::warn!("cannot enlarge the UDP receive buffer: {e}");
    }
    s.bind(&addr.into())?;
    s.set_nonblocking(true)?;
    tracing::debug!("UDP receive buffer: {:?} bytes", s.recv_buffer_size());
    tokio::net::UdpSocket::from_std(s.into())
}

/// One record per datagram, from the sender the [`SenderGate`] admits. A datagram wakes the
/// runtime's own I/O driver and the record is processed right there, in this task: no
/// cross-thread wake-up per record, which on an idle VM is most of the arrival-to-frame
/// latency (docs/performance.md).
///
/// Overload: before each record is processed, every datagram already waiting in the socket
/// is moved into `queue` (bounded, drop-oldest, [`RecordQueue`]), and the oldest queued
/// record is processed next. When the head sends faster than the pipeline processes, the
/// oldest records are dropped and counted ([`InputEvent::Overrun`]) instead of the kernel
/// dropping the newest from a full buffer: what is processed stays fresh, the delay through
/// the queue stays below `input.queue_records` records, memory is bounded by that many
/// buffers, and the service loop keeps sending frames on their cycle.
async fn run_udp(
    sock: tokio::net::UdpSocket,
    mut gate: SenderGate,
    mut feed: Feed,
    mut queue: RecordQueue<SocketAddr>,
) {
    let mut buf = vec![0u8; 65_536];
    let mut reported = 0;
    loop {
        if queue.stats().queued == 0 {
            // Nothing to do: wait for a datagram.
            let got = sock.recv_from(&mut buf).await;
            if !admit(got, &buf, &mut gate, &feed, &mut queue).await {
                return;
            }
        }
        // Whatever else has arrived meanwhile joins the queue (the oldest beyond it drop).
        loop {
            let got = match sock.try_recv_from(&mut buf) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                got => got,
            };
            if !admit(got, &buf, &mut gate, &feed, &mut queue).await {
                return;
            }
        }
        let dropped = queue.stats().dropped;
        if dropped > reported {
            if !feed.send(InputEvent::Overrun(dropped - reported)).await {
                return;
            }
            reported = dropped;
        }
        let Some(q) = queue.pop() else {
            continue;
        };
        let fed = feed.bounded(&q.bytes, "datagram").await;
        if fed == Fed::Measurement && gate.on_valid(q.tag, q.arrived) {
            tracing::info!("laser head on UDP: {}", q.tag);
        }
        queue.recycle(q.bytes);
        if fed == Fed::Stopped {
            return;
        }
    }
}

/// One UDP receive result: a datagram the [`SenderGate`] admits joins `queue`; one it turns
/// away is an [`InputEvent::Rejected`], a receive error a malformed input. `false` when the
/// service has stopped.
async fn admit(
    got: std::io::Result<(usize, SocketAddr)>,
    buf: &[u8],
    gate: &mut SenderGate,
    feed: &Feed,
    queue: &mut RecordQueue<SocketAddr>,
) -> bool {
    match got {
        Ok((len, peer)) => {
            let now = Instant::now().into_std();
            match gate.check(peer, now) {
                Err(why) => {
                    let why = RejectedInput {
                        what: "UDP datagram".into(),
                        peer: Some(peer),
                        why: RejectReason::Sender(why),
                    };
                    feed.send(InputEvent::Rejected(why)).await
                }
                Ok(()) => {
                    let mut b = queue.buffer();
                    b.extend_from_slice(&buf[..len]);
                    queue.push(b, now, peer);
                    true
                }
            }
        }
        Err(e) => feed.malformed(MalformedInput::UdpReceive(e)).await != Fed::Stopped,
    }
}

/// A bound stream listener (TCP or Unix): its connections and their peers' addresses.
trait Accept {
    /// The connection type.
    type Stream: AsyncRead + Unpin + Send + 'static;
    /// The next connection and its peer's address (TCP; `None` for a local client).
    fn incoming(
        &self,
    ) -> impl Future<Output = std::io::Result<(Self::Stream, Option<SocketAddr>)>> + Send;
}

impl Accept for tokio::net::TcpListener {
    type Stream = tokio::net::TcpStream;
    async fn incoming(&self) -> std::io::Result<(Self::Stream, Option<SocketAddr>)> {
        self.accept().await.map(|(s, peer)| (s, Some(peer)))
    }
}

impl Accept for tokio::net::UnixListener {
    type Stream = tokio::net::UnixStream;
    async fn incoming(&self) -> std::io::Result<(Self::Stream, Option<SocketAddr>)> {
        self.accept().await.map(|(s, _)| (s, None))
    }
}

/// Sender control of a listener: the allowed ranges and how long a silent head keeps its
/// place.
struct ListenCtl {
    what: String,
    allowed: Vec<IpRange>,
    head_timeout: Duration,
}

impl ListenCtl {
    /// Whether `peer` passes `input.allowed_senders` (a local client always does).
    fn allows(&self, peer: Option<SocketAddr>) -> bool {
        peer.is_none_or(|p| {
            self.allowed.is_empty() || self.allowed.iter().any(|r| r.contains(p.ip()))
        })
    }

    /// The rejection of a connection from `peer` closed at once.
    fn rejected(&self, peer: Option<SocketAddr>, why: RejectReason) -> InputEvent {
        InputEvent::Rejected(RejectedInput {
            what: self.what.clone(),
            peer,
            why,
        })
    }
}

fn peer_name(peer: Option<SocketAddr>) -> String {
    peer.map_or_else(|| "a local client".to_string(), |p| p.to_string())
}

/// How serving one connection ended.
enum Served<S> {
    /// The peer closed it (or its framing broke).
    Closed,
    /// The service has stopped.
    Stopped,
    /// A newcomer took over from the silent head.
    TakenOver(S, Option<SocketAddr>),
    /// Accepting failed for good.
    Failed(std::io::Error),
}

/// Serve one laser-head connection at a time, for as long as the service runs (see the
/// module doc for who is turned away).
async fn run_listener<L: Accept>(l: L, ctl: ListenCtl, mut feed: Feed) {
    tracing::info!("listening for laser-head records on {}", ctl.what);
    let mut next = None;
    loop {
        let (stream, peer) = match next.take() {
            Some(c) => c,
            None => match l.incoming().await {
                Ok(c) => c,
                Err(e) => return accept_failed(&feed, &ctl, e).await,
            },
        };
        if !ctl.allows(peer) {
            if feed
                .send(ctl.rejected(peer, RejectReason::Sender(Rejection::NotAllowed)))
                .await
            {
                continue;
            }
            return;
        }
        tracing::info!(
            "laser head connected on {} from {}",
            ctl.what,
            peer_name(peer)
        );
        match serve(&l, &ctl, stream, peer, &mut feed).await {
            Served::Closed => tracing::info!("laser head disconnected from {}", ctl.what),
            Served::Stopped => return,
            Served::TakenOver(s, p) => next = Some((s, p)),
            Served::Failed(e) => return accept_failed(&feed, &ctl, e).await,
        }
    }
}

/// Read framed records from `stream` (from `peer`) while turning newcomers away: one outside
/// `input.allowed_senders`, or any while this connection is the head (a valid record within
/// the head timeout). A newcomer while the head is silent takes over.
async fn serve<L: Accept>(
    l: &L,
    ctl: &ListenCtl,
    stream: L::Stream,
    peer: Option<SocketAddr>,
    feed: &mut Feed,
) -> Served<L::Stream> {
    let reader = BufReader::with_capacity(STREAM_BUFFER, stream);
    // The pending read lives across the select! rounds, so a newcomer never cuts a record.
    let mut read = std::pin::pin!(next_frame(reader, Vec::with_capacity(STREAM_BUFFER)));
    let mut last_valid: Option<Instant> = None;
    loop {
        tokio::select! {
            (reader, buf, got) = &mut read => {
                match feed.framed(got, &buf).await {
                    None => return Served::Closed,
                    Some(Fed::Stopped) => return Served::Stopped,
                    Some(Fed::Measurement) => last_valid = Some(Instant::now()),
                    Some(Fed::Malformed) => {}
                }
                read.set(next_frame(reader, buf));
            }
            got = l.incoming() => {
                let (newcomer, from) = match got {
                    Ok(c) => c,
                    Err(e) => return Served::Failed(e),
                };
                let is_head = last_valid.is_some_and(|t| t.elapsed() <= ctl.head_timeout);
                let ev = if !ctl.allows(from) {
                    ctl.rejected(from, RejectReason::Sender(Rejection::NotAllowed))
                } else if is_head {
                    ctl.rejected(from, RejectReason::HeadConnected { head: peer })
                } else {
                    tracing::info!(
                        "{}: {} takes over from the silent {}",
                        ctl.what,
                        peer_name(from),
                        peer_name(peer)
                    );
                    return Served::TakenOver(newcomer, from);
                };
                drop(newcomer);
                if !feed.send(ev).await {
                    return Served::Stopped;
                }
            }
        }
    }
}

/// Read one framed record from `r` into `buf`; both come back with the result, so the read
/// can be raced against other events and picked up again without losing a partial record.
async fn next_frame<R: AsyncRead + Unpin>(
    mut r: BufReader<R>,
    mut buf: Vec<u8>,
) -> (BufReader<R>, Vec<u8>, Result<bool, ProtocolError>) {
    let got = read_framed_async(&mut r, &mut buf).await;
    (r, buf, got)
}

async fn accept_failed(feed: &Feed, ctl: &ListenCtl, source: std::io::Error) {
    let what = ctl.what.clone();
    feed.send(InputEvent::Failed(InputError::Accept { what, source }))
        .await;
}

/// Binds a non-blocking TCP listener on `addr`; also returns its `tcp://` name for the log.
fn bind_tcp(addr: std::net::SocketAddr) -> Result<(tokio::net::TcpListener, String), InputError> {
    let what = format!("tcp://{addr}");
    let l = std::net::TcpListener::bind(addr)
        .and_then(|l| l.set_nonblocking(true).map(|()| l))
        .and_then(tokio::net::TcpListener::from_std)
        .map_err(|source| InputError::Listen {
            what: what.clone(),
            source,
        })?;
    Ok((l, what))
}

/// Bind the `unix:` input's socket at `path` with permission bits `mode`: a stale socket
/// there is replaced, any other file is an error (never deleted).
pub(crate) fn bind_unix(path: &Path, mode: u32) -> Result<tokio::net::UnixListener, InputError> {
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => {
            std::fs::remove_file(path).map_err(|source| InputError::StaleSocket {
                path: path.to_owned(),
                source,
            })?;
        }
        Ok(_) => {
            return Err(InputError::NotASocket {
                path: path.to_owned(),
            })
        }
        Err(_) => {}
    }
    let l = tokio::net::UnixListener::bind(path).map_err(|source| InputError::Listen {
        what: format!("unix:{}", path.display()),
        source,
    })?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).map_err(|source| {
        InputError::SocketMode {
            path: path.to_owned(),
            mode,
            source,
        }
    })?;
    Ok(l)
}

/// Framed records on stdin until EOF.
async fn run_stdin(mut feed: Feed) {
    let mut r = BufReader::with_capacity(STREAM_BUFFER, tokio::io::stdin());
    let mut buf = Vec::with_capacity(STREAM_BUFFER);
    loop {
        let got = read_framed_async(&mut r, &mut buf).await;
        match feed.framed(got, &buf).await {
            Some(Fed::Stopped) => return,
            Some(_) => {}
            None => break,
        }
    }
    feed.send(InputEvent::End).await;
}

/// A recording, paced by its receive timestamps (realtime) or as fast as the service takes
/// it. Reads are from a local file through a `BufReader` (page cache, ≤ 64 KiB at a time).
async fn run_file(path: PathBuf, pace: Pace, mut feed: Feed) {
    let mut entries = match open_recording(&path) {
        Ok(r) => RecordingEntries::new(r, &path),
        Err(why) => {
            feed.send(InputEvent::Failed(why)).await;
            return;
        }
    };
    let start = Instant::now();
    let mut first: Option<u64> = None;
    while let Some(entry) = entries.next_entry() {
        match entry {
            Ok((recv_ns, bytes)) => {
                if pace == Pace::Realtime {
                    let t0 = *first.get_or_insert(recv_ns);
                    sleep_until(start + Duration::from_nanos(recv_ns.saturating_sub(t0))).await;
                }
                if feed.record(bytes).await == Fed::Stopped {
                    return;
                }
            }
            Err(e) => {
                if !feed
                    .send(InputEvent::Malformed(MalformedInput::Entry(e)))
                    .await
                {
                    return;
                }
            }
        }
    }
    feed.send(InputEvent::End).await;
}

/// Open a recording and read its header.
pub(crate) fn open_recording(
    path: &Path,
) -> Result<RecordingReader<std::io::BufReader<std::fs::File>>, InputError> {
    let file = std::fs::File::open(path).map_err(|source| InputError::OpenRecording {
        path: path.to_owned(),
        source,
    })?;
    RecordingReader::new(std::io::BufReader::new(file)).map_err(|source| {
        InputError::RecordingHeader {
            path: path.to_owned(),
            source,
        }
    })
}

/// Load the `sim:` scenario `name` into a simulator, limited to `duration_s` of head time
/// when given.
pub(crate) fn open_simulator(
    name: &str,
    duration_s: Option<f64>,
) -> Result<(Simulator, f64), InputError> {
    let scenario = load_scenario(name).map_err(|source| InputError::Scenario {
        name: name.to_owned(),
        source,
    })?;
    let mut sim = Simulator::new(&scenario).map_err(InputError::Simulator)?;
    if let Some(d) = duration_s {
        sim.set_block_count((d * scenario.block_rate_hz).ceil() as u64);
    }
    Ok((sim, scenario.block_rate_hz))
}

/// The simulator, one block every block period (realtime) or as fast as the service takes
/// them.
async fn run_sim(mut sim: Simulator, pace: Pace, mut feed: Feed) {
    let period = sim.block_period();
    let start = Instant::now();
    let mut buf = Vec::new();
    let mut k: u32 = 0;
    loop {
        match sim.next_record(&mut buf) {
            Ok(Some(_truth)) => {}
            Ok(None) => break,
            Err(e) => {
                feed.send(InputEvent::Failed(InputError::Simulator(e)))
                    .await;
                return;
            }
        }
        if pace == Pace::Realtime {
            sleep_until(start + period * k).await;
        }
        k = k.saturating_add(1);
        if feed.record(&buf).await == Fed::Stopped {
            return;
        }
    }
    feed.send(InputEvent::End).await;
}

/// Open `iface`, retrying every [`CAN_RETRY`] while it is missing or down (warned once per
/// outage); `what` names the input in the log ("input", "[vehicle]").
async fn open_can(iface: &str, what: &str) -> SocketCanSource {
    let mut warned = false;
    loop {
        match SocketCanSource::open(iface) {
            Ok(s) => return s,
            Err(e) => {
                if !warned {
                    tracing::warn!("{what} can:{iface}: {}; retrying", crate::report::chain(&e));
                    warned = true;
                }
                tokio::time::sleep(CAN_RETRY).await;
            }
        }
    }
}

/// A raw listener that cannot accept any more: the input fails with it.
async fn raw_accept_failed(tx: &Tx, what: &str, source: std::io::Error) {
    let what = what.to_string();
    let _ = tx
        .send(InputEvent::Failed(InputError::Accept { what, source }))
        .await;
}

/// `TLDV_HeadDoppler` frames from a CAN interface, reopened when it goes down. Other traffic
/// on the same bus (a vehicle bus the head shares) is not the head's and is ignored, not
/// counted as malformed.
async fn run_can(iface: String, db: Database, tx: Tx, recorder: Option<super::recorder::Recorder>) {
    let mut asm = match HeadAssembler::new(&db) {
        Ok(a) => a,
        Err(source) => {
            let _ = tx
                .send(InputEvent::Failed(InputError::HeadDecoder {
                    iface,
                    source,
                }))
                .await;
            return;
        }
    };
    let mut src: Option<SocketCanSource> = None;
    let mut rec = Vec::new();
    loop {
        let s = match src.as_mut() {
            Some(s) => s,
            None => {
                let s = open_can(&iface, "input").await;
                // A head shares its bus with other traffic; without the kernel filter every
                // other frame still wakes this task and is skipped below.
                if let Err(e) = s.accept_only(asm.id()) {
                    tracing::warn!("input can:{iface}: {}", crate::report::chain(&e));
                }
                src.insert(s)
            }
        };
        let ev = match s.recv().await {
            Ok((frame, _)) if frame.raw_id() != crate::codec::raw_id(asm.id()) => {
                continue;
            }
            Ok((frame, at)) => {
                let t_ns = u64::try_from(at.as_duration().as_nanos()).unwrap_or(u64::MAX);
                match asm.push(&frame, t_ns) {
                    Ok(Some(m)) => {
                        // Recorded as the Doppler record the frames stand for.
                        if let Some(r) = &recorder {
                            rec.clear();
                            match crate::gateway::head_frames::doppler_record(&m, &mut rec) {
                                Ok(_) => r.record(&rec),
                                Err(e) => tracing::debug!("CAN head measurement not recorded: {e}"),
                            }
                        }
                        InputEvent::Measurement(m)
                    }
                    Ok(None) => continue,
                    Err(source) => InputEvent::Malformed(MalformedInput::HeadFrame {
                        iface: iface.clone(),
                        source,
                    }),
                }
            }
            Err(crate::bus::BusError::InterfaceDown { .. }) => {
                src = None;
                continue;
            }
            Err(source) => InputEvent::Malformed(MalformedInput::CanHead {
                iface: iface.clone(),
                source,
            }),
        };
        if tx.send(ev).await.is_err() {
            return;
        }
    }
}

/// The vehicle bus (`[vehicle] source = "can:IFACE"`): every frame with its arrival time. An
/// interface that is missing or fails is reopened every [`CAN_RETRY`] (the yaw rate goes
/// stale meanwhile, which invalidates the reference points).
async fn run_vehicle_bus(iface: String, tx: Tx) {
    loop {
        let mut src = open_can(&iface, "[vehicle]").await;
        loop {
            match src.recv().await {
                Ok((f, _)) => {
                    let at = Instant::now().into_std();
                    if tx.send(InputEvent::VehicleFrame(f, at)).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::warn!(
                        "[vehicle] can:{iface}: {}; reopening",
                        crate::report::chain(&e)
                    );
                    break;
                }
            }
        }
    }
}

/// Settings an input needs besides its source.
pub struct InputSetup {
    /// Pacing of file and sim sources.
    pub pace: Pace,
    /// Largest record accepted.
    pub max_record_bytes: usize,
    /// For `sim:` sources: run at most this long (head time).
    pub sim_duration_s: Option<f64>,
    /// DBC, for `can:` sources.
    pub db: Database,
    /// `input.allowed_senders`, parsed (empty: any address).
    pub allowed_senders: Vec<IpRange>,
    /// How long a silent head keeps its place (`gating.input_timeout_ms`).
    pub head_timeout: Duration,
    /// Permission bits of a `unix:` socket.
    pub unix_socket_mode: u32,
    /// Records the UDP input holds before the oldest are dropped (`input.queue_records`).
    pub queue_records: usize,
    /// The vehicle bus interface (`[vehicle] source = "can:IFACE"`), read next to the input.
    pub vehicle_bus: Option<String>,
    /// The head input's watchdog heartbeat; `None` without a watchdog.
    pub heartbeat: Option<Heartbeat>,
    /// The drive recorder (`--record`), handed every head record as received.
    pub recorder: Option<super::recorder::Recorder>,
    /// Tasks run next to the input until shutdown, each given the event channel (the
    /// command channels: the control socket, `TLDV_Command` on the CAN outputs).
    pub tasks: Vec<InputTask>,
    /// `[input.raw]` when `input.format = "raw"`.
    pub raw: Option<RawFormat>,
    /// Beams of the geometry (`wav:`, `sigmf:` and `serial:` inputs map channels to them).
    pub beams: usize,
    /// Samples per block of `wav:` and `sigmf:` inputs (`dsp.n`).
    pub block_n: usize,
}

/// A task run next to the input (see [`InputSetup::tasks`]): given the event channel, the
/// future to run.
pub type InputTask = Box<
    dyn FnOnce(mpsc::Sender<InputEvent>) -> std::pin::Pin<Box<dyn Future<Output = ()> + Send>>
        + Send,
>;

impl InputSetup {
    /// The settings of `config`'s `[input]` (with `gating.input_timeout_ms` and `[vehicle]
    /// source`), with `db` for `can:` sources; no heartbeat.
    pub fn from_config(config: &Config, db: Database) -> Result<Self, ConfigError> {
        let vehicle_bus = match config.vehicle_config().source {
            VehicleSource::Can(iface) => Some(iface),
            _ => None,
        };
        Ok(InputSetup {
            pace: config.input.pace,
            max_record_bytes: config.input.max_record_bytes,
            sim_duration_s: config.input.sim_duration_s,
            db,
            allowed_senders: config.allowed_senders()?,
            head_timeout: Duration::from_millis(config.gating.input_timeout_ms),
            unix_socket_mode: config.input.unix_socket_mode,
            queue_records: config.input.queue_records,
            vehicle_bus,
            heartbeat: None,
            recorder: None,
            tasks: Vec::new(),
            raw: raw_format(config),
            beams: config.geometry.build().map_or(3, |g| g.beam_count()),
            block_n: config.dsp.n,
        })
    }
}

/// A [`super::raw::Sink`] whose results become events on `tx` (measurements, malformed
/// inputs), and the future that forwards them; it ends when every sender is gone.
fn forward(
    tx: Tx,
    recorder: Option<super::recorder::Recorder>,
    producers: super::raw::Producers,
) -> (super::raw::Sink, impl Future<Output = ()> + Send) {
    let (to, mut from) = mpsc::channel(CHANNEL);
    let sink = super::raw::Sink {
        tx: to,
        recorder,
        producers,
    };
    let fwd = async move {
        while let Some(r) = from.recv().await {
            let ev = match r {
                Ok(m) => InputEvent::Measurement(m),
                Err(why) => InputEvent::Malformed(MalformedInput::Source(why)),
            };
            if tx.send(ev).await.is_err() {
                return;
            }
        }
    };
    (sink, fwd)
}

/// `[input.raw]` when `input.format = "raw"`.
fn raw_format(config: &Config) -> Option<RawFormat> {
    (config.input.format == InputFormat::Raw)
        .then_some(config.input.raw)
        .flatten()
}

/// The block source of a `wav:`, `sigmf:` or raw `file:` input (`None` for other inputs),
/// opened: its header read, its shape checked against the geometry and `dsp.n`.
pub fn open_blocks(config: &Config) -> Result<Option<Box<dyn BlockSource>>, InputError> {
    let beams = config.geometry.build().map_or(3, |g| g.beam_count());
    open_source_blocks(
        &config.input.source,
        raw_format(config),
        beams,
        config.dsp.n,
    )
}

fn open_source_blocks(
    source: &InputSource,
    raw: Option<RawFormat>,
    beams: usize,
    n: usize,
) -> Result<Option<Box<dyn BlockSource>>, InputError> {
    Ok(match source {
        InputSource::Wav(p) => {
            let (_, src) = crate::head::wav::WavInfo::open(p, beams, n).map_err(InputError::Wav)?;
            Some(Box::new(src))
        }
        InputSource::Sigmf(p) => {
            let (_, src) =
                crate::head::sigmf::SigmfInfo::open(p, beams, n).map_err(InputError::Sigmf)?;
            Some(src)
        }
        InputSource::File(p) => match raw {
            Some(f) => {
                let file = std::fs::File::open(p).map_err(|source| InputError::OpenRaw {
                    path: p.clone(),
                    source,
                })?;
                let r = std::io::BufReader::with_capacity(1 << 20, file);
                Some(Box::new(RawReader::new(
                    r,
                    &p.display().to_string(),
                    f,
                    0,
                    None,
                )))
            }
            None => None,
        },
        _ => None,
    })
}

/// A block source (WAV, SigMF, raw file) at its own rate: block k is handed over when its
/// last sample would have arrived (start + its end time on the source's clock), so the
/// pipeline sees the rate the recording was made at.
async fn run_blocks(mut src: Box<dyn BlockSource>, mut feed: Feed) {
    tracing::info!("replaying {}", src.describe());
    let start = Instant::now();
    let t0 = src.next_time_ns();
    let block_ns = (f64::from(src.format().block) / src.format().fs_hz * 1e9) as u64;
    let mut rec = Vec::new();
    loop {
        let due = src
            .next_time_ns()
            .saturating_sub(t0)
            .saturating_add(block_ns);
        match src.next_record(&mut rec) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                if !feed
                    .send(InputEvent::Malformed(MalformedInput::Block(e)))
                    .await
                {
                    return;
                }
                break;
            }
        }
        sleep_until(start + Duration::from_nanos(due)).await;
        if feed.record(&rec).await == Fed::Stopped {
            return;
        }
    }
    feed.send(InputEvent::End).await;
}

/// A raw stream listener (TCP or Unix): one connection at a time (another one while it is
/// read is closed at once and counted as a rejected sender: "… is the head"), each read to
/// its end as a stream of its own (block numbers from 0).
async fn run_raw_listener<L: Accept>(l: L, ctl: ListenCtl, format: RawFormat, feed: Feed) {
    tracing::info!(
        "listening for raw samples ({}) on {}",
        format.describe(),
        ctl.what
    );
    let (pipeline, tx, sink, fwd) = feed.into_sink();
    let serve = async move {
        let mut pipeline = Some(pipeline);
        loop {
            let (stream, peer) = match l.incoming().await {
                Ok(c) => c,
                Err(source) => return raw_accept_failed(&tx, &ctl.what, source).await,
            };
            if !ctl.allows(peer) {
                if tx
                    .send(ctl.rejected(peer, RejectReason::Sender(Rejection::NotAllowed)))
                    .await
                    .is_err()
                {
                    return;
                }
                continue;
            }
            let Some(p) = pipeline.take() else {
                return;
            };
            let what = format!("raw {} from {}", ctl.what, peer_name(peer));
            tracing::info!("{what}: connected");
            let read = super::raw::read_stream(stream, what, format, p, &sink);
            tokio::pin!(read);
            // One stream at a time: a connection while one is read is turned away at once
            // (closed, logged and counted as a rejected sender), never queued behind it.
            pipeline = loop {
                tokio::select! {
                    p = &mut read => break p,
                    got = l.incoming() => {
                        let (newcomer, from) = match got {
                            Ok(c) => c,
                            Err(source) => return raw_accept_failed(&tx, &ctl.what, source).await,
                        };
                        drop(newcomer);
                        let why = if ctl.allows(from) {
                            RejectReason::HeadConnected { head: peer }
                        } else {
                            RejectReason::Sender(Rejection::NotAllowed)
                        };
                        if tx.send(ctl.rejected(from, why)).await.is_err() {
                            return;
                        }
                    }
                }
            };
            if tx.is_closed() {
                return;
            }
        }
    };
    tokio::join!(serve, fwd);
}

/// Start `source` as a task (and the vehicle bus, if any, as another); their events arrive
/// on the returned receiver until [`Inputs::shutdown`]. Must be called inside a tokio
/// runtime. Errors that prevent starting (bind, open, scenario) are returned at once.
pub fn start(
    source: &InputSource,
    pipeline: Pipeline,
    setup: InputSetup,
) -> Result<(Inputs, mpsc::Receiver<InputEvent>), InputError> {
    start_heads(vec![(source.clone(), pipeline)], setup)
}

/// [`start`] for several heads (`[[heads]]`): each source with its own pipeline (which
/// stamps its head's index on every measurement), all events on one receiver.
pub fn start_heads(
    heads: Vec<(InputSource, Pipeline)>,
    setup: InputSetup,
) -> Result<(Inputs, mpsc::Receiver<InputEvent>), InputError> {
    let (tx, rx) = mpsc::channel(CHANNEL);
    let mut inputs = Inputs::new();
    for (source, pipeline) in heads {
        start_one(&source, pipeline, &setup, &tx, &mut inputs)?;
    }
    for task in setup.tasks {
        inputs.spawn(task(tx.clone()), None);
    }
    if let Some(iface) = setup.vehicle_bus {
        inputs.spawn(run_vehicle_bus(iface, tx), None);
    }
    Ok((inputs, rx))
}

/// Start one head's `source` as a task of `inputs`, its events on `tx`.
fn start_one(
    source: &InputSource,
    pipeline: Pipeline,
    setup: &InputSetup,
    tx: &Tx,
    inputs: &mut Inputs,
) -> Result<(), InputError> {
    let feed = Feed {
        pipeline,
        tx: tx.clone(),
        max_len: setup.max_record_bytes,
        recorder: setup.recorder.clone(),
        producers: inputs.producers.clone(),
    };
    let listen = |what: String| ListenCtl {
        what,
        allowed: setup.allowed_senders.clone(),
        head_timeout: setup.head_timeout,
    };
    let beat = setup.heartbeat.clone();
    match (source.clone(), setup.raw) {
        (InputSource::File(_), Some(_)) | (InputSource::Wav(_) | InputSource::Sigmf(_), _) => {
            if let Some(src) = open_source_blocks(source, setup.raw, setup.beams, setup.block_n)? {
                inputs.spawn(run_blocks(src, feed), beat);
            }
        }
        (InputSource::Udp(addr), Some(format)) => {
            let what = format!("raw udp://{addr}");
            let sock = bind_udp(addr).map_err(|source| InputError::Listen {
                what: what.clone(),
                source,
            })?;
            tracing::info!(
                "listening for raw samples ({}) on udp://{addr}",
                format.describe()
            );
            let (pipeline, _, sink, fwd) = feed.into_sink();
            let read = super::raw::read_udp(sock, what, format, pipeline, sink);
            inputs.spawn(
                async move {
                    tokio::join!(read, fwd);
                },
                beat,
            );
        }
        (InputSource::Tcp(addr), Some(format)) => {
            let (l, what) = bind_tcp(addr)?;
            inputs.spawn(run_raw_listener(l, listen(what), format, feed), beat);
        }
        (InputSource::Unix(path), Some(format)) => {
            let l = bind_unix(&path, setup.unix_socket_mode)?;
            let ctl = listen(format!("unix:{}", path.display()));
            inputs.spawn(run_raw_listener(l, ctl, format, feed), beat);
        }
        (InputSource::Stdin, Some(format)) => {
            let (pipeline, tx, sink, fwd) = feed.into_sink();
            inputs.spawn(
                async move {
                    let read = async move {
                        let what = "raw stdin".to_string();
                        super::raw::read_stream(tokio::io::stdin(), what, format, pipeline, &sink)
                            .await;
                    };
                    // The end comes after the last measurement is forwarded.
                    tokio::join!(read, fwd);
                    let _ = tx.send(InputEvent::End).await;
                },
                beat,
            );
        }
        (InputSource::Serial { path, baud }, _) => {
            let (pipeline, tx, sink, fwd) = feed.into_sink();
            let port = super::serial::SerialInput::new(path.clone(), baud, setup.beams);
            inputs.spawn(
                async move {
                    let (ran, ()) = tokio::join!(port.run(pipeline, sink), fwd);
                    if let Err(source) = ran {
                        let what = format!("serial:{}", path.display());
                        let e = InputError::Thread { what, source };
                        let _ = tx.send(InputEvent::Failed(e)).await;
                    }
                },
                beat,
            );
        }
        (InputSource::Udp(addr), None) => {
            let sock = bind_udp(addr).map_err(|source| InputError::Listen {
                what: format!("udp://{addr}"),
                source,
            })?;
            tracing::info!("listening for laser-head records on udp://{addr}");
            let gate = SenderGate::new(setup.allowed_senders.clone(), setup.head_timeout);
            let queue = RecordQueue::new(setup.queue_records);
            inputs.spawn(run_udp(sock, gate, feed, queue), beat);
        }
        (InputSource::Tcp(addr), None) => {
            let (l, what) = bind_tcp(addr)?;
            inputs.spawn(run_listener(l, listen(what), feed), beat);
        }
        (InputSource::Unix(path), None) => {
            let l = bind_unix(&path, setup.unix_socket_mode)?;
            let ctl = listen(format!("unix:{}", path.display()));
            inputs.spawn(run_listener(l, ctl, feed), beat);
        }
        (InputSource::Stdin, None) => inputs.spawn(run_stdin(feed), beat),
        (InputSource::File(path), None) => inputs.spawn(run_file(path, setup.pace, feed), beat),
        (InputSource::Sim(name), _) => {
            let (sim, rate_hz) = open_simulator(&name, setup.sim_duration_s)?;
            tracing::info!(
                "simulated head: scenario {name}, {} blocks at {rate_hz} Hz",
                sim.block_count(),
            );
            inputs.spawn(run_sim(sim, setup.pace, feed), beat);
        }
        (InputSource::Can(iface), _) => inputs.spawn(
            run_can(iface, setup.db.clone(), tx.clone(), setup.recorder.clone()),
            beat,
        ),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::DEFAULT_DBC;

    #[tokio::test]
    async fn unix_socket_never_replaces_a_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("head.sock");
        std::fs::write(&path, b"precious").unwrap();
        let e = bind_unix(&path, 0o660).unwrap_err();
        assert!(matches!(e, InputError::NotASocket { .. }), "{e:?}");
        let e = e.to_string();
        assert!(e.contains("not a socket") && e.contains("head.sock"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"precious");
        // A stale socket is replaced, and the new one gets the configured mode.
        let stale = dir.path().join("stale.sock");
        drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
        let _l = bind_unix(&stale, 0o640).unwrap();
        let mode = std::fs::metadata(&stale).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o640);
    }

    /// A Doppler record (any valid one makes a measurement).
    fn doppler_record(seq: u64) -> Vec<u8> {
        use crate::head::protocol::record::{encode_doppler, DopplerBeam, Meta};
        let beam = |hz| DopplerBeam {
            frequency_hz: hz,
            snr_db: 25.0,
            valid: true,
            sign_assumed: false,
        };
        let meta = Meta {
            sequence: seq,
            timestamp_ns: seq * 1_000_000,
            sample_rate_hz: 10e6,
            n: 1024,
        };
        let mut out = Vec::new();
        encode_doppler(&meta, &[beam(-7.0e6), beam(7.2e6), beam(7.1e6)], &mut out).unwrap();
        out
    }

    /// An I/Q sample record of a tone on each of 3 beams, 1024 samples (12 KB), whose DSP
    /// takes far longer than sending it.
    fn sample_record(seq: u64) -> Vec<u8> {
        use crate::head::protocol::record::{encode_samples, Meta, SampleData};
        use num_complex::Complex;
        let n = 1024;
        let samples: Vec<Complex<i16>> = (0..3 * n)
            .map(|i| {
                let ph = 2.0 * std::f64::consts::PI * 100.3 * (i % n) as f64 / n as f64;
                Complex::new((8000.0 * ph.cos()) as i16, (8000.0 * ph.sin()) as i16)
            })
            .collect();
        let meta = Meta {
            sequence: seq,
            timestamp_ns: seq * 1_000_000,
            sample_rate_hz: 40e6,
            n: n as u32,
        };
        let mut out = Vec::new();
        encode_samples(&meta, 3, SampleData::Ci16(&samples), &mut out).unwrap();
        out
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn udp_overload_drops_the_oldest_counts_them_and_processes_the_newest() {
        let addr = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        let config = Config::embedded_default().unwrap();
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut setup = InputSetup::from_config(&config, db).unwrap();
        setup.queue_records = 4;
        let pipeline = crate::app::assemble::build_pipeline(&config, 3).unwrap();
        let (inputs, mut rx) = start(&InputSource::Udp(addr), pipeline, setup).unwrap();
        // 300 records as fast as the socket takes them: many times what the DSP keeps up
        // with (each record is a 3 × 1024-point FFT, a send is a copy).
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let records: Vec<Vec<u8>> = (0..300).map(sample_record).collect();
        for r in &records {
            tx.send_to(r, addr).unwrap();
        }
        let (mut seqs, mut overruns) = (Vec::new(), 0u64);
        // Until the newest record has been processed (it must be: what is processed is the
        // freshest data), within 5 s per event.
        while seqs.last() != Some(&299) {
            match next(&mut rx).await {
                InputEvent::Measurement(m) => seqs.push(m.sequence),
                InputEvent::Overrun(n) => overruns += n,
                ev => panic!("unexpected {ev:?}"),
            }
        }
        inputs.shutdown().await;
        // Records were dropped by the queue and counted, in order: what was processed is
        // increasing (oldest dropped, never reordered).
        assert!(overruns > 0, "no overrun in {} measurements", seqs.len());
        assert!(seqs.len() < 300, "all {} processed", seqs.len());
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
        // Every record is accounted for: processed, dropped by the queue, or (the socket
        // buffer full before the task drained it) dropped by the kernel.
        assert!(seqs.len() as u64 + overruns <= 300);
    }

    /// The next event, within 5 s (generous: a loaded test host).
    async fn next(rx: &mut mpsc::Receiver<InputEvent>) -> InputEvent {
        tokio::time::timeout(Duration::from_secs(5), rx.recv())
            .await
            .expect("an input event within 5 s")
            .expect("the input is running")
    }

    /// A TCP input on a free loopback port with `allowed` senders and a 150 ms head timeout.
    fn tcp_input(allowed: &[&str]) -> (SocketAddr, Inputs, mpsc::Receiver<InputEvent>) {
        let addr = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        let mut config = Config::embedded_default().unwrap();
        config.input.allowed_senders = allowed.iter().map(|s| s.to_string()).collect();
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut setup = InputSetup::from_config(&config, db).unwrap();
        setup.head_timeout = Duration::from_millis(150);
        let pipeline = crate::app::assemble::build_pipeline(&config, 3).unwrap();
        let (inputs, rx) = start(&InputSource::Tcp(addr), pipeline, setup).unwrap();
        (addr, inputs, rx)
    }

    async fn send_record(s: &mut tokio::net::TcpStream, seq: u64) {
        crate::head::protocol::asyncio::write_framed_async(s, &doppler_record(seq))
            .await
            .unwrap();
    }

    /// Whether the gateway closed `s` (EOF or reset within 5 s).
    async fn closed_by_gateway(s: &mut tokio::net::TcpStream) -> bool {
        use tokio::io::AsyncReadExt;
        let mut b = [0u8; 1];
        let r = tokio::time::timeout(Duration::from_secs(5), s.read(&mut b)).await;
        matches!(r, Ok(Ok(0) | Err(_)))
    }

    #[tokio::test]
    async fn tcp_newcomer_is_rejected_while_the_head_flows_and_takes_over_when_it_is_silent() {
        let (addr, inputs, mut rx) = tcp_input(&[]);
        let mut head = tokio::net::TcpStream::connect(addr).await.unwrap();
        send_record(&mut head, 1).await;
        assert!(matches!(next(&mut rx).await, InputEvent::Measurement(_)));
        // A second connection while the head is fresh: closed and counted, the head's
        // records keep flowing.
        let mut other = tokio::net::TcpStream::connect(addr).await.unwrap();
        match next(&mut rx).await {
            InputEvent::Rejected(why) => assert!(why.to_string().contains("is the head"), "{why}"),
            ev => panic!("expected a rejection, got {ev:?}"),
        }
        assert!(closed_by_gateway(&mut other).await);
        send_record(&mut head, 2).await;
        match next(&mut rx).await {
            InputEvent::Measurement(m) => assert_eq!(m.sequence, 2),
            ev => panic!("expected the head's record, got {ev:?}"),
        }
        // The head falls silent for longer than the 150 ms head timeout: a newcomer takes
        // over and the old head's connection is closed.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let mut new_head = tokio::net::TcpStream::connect(addr).await.unwrap();
        assert!(closed_by_gateway(&mut head).await);
        send_record(&mut new_head, 7).await;
        match next(&mut rx).await {
            InputEvent::Measurement(m) => assert_eq!(m.sequence, 7),
            ev => panic!("expected the new head's record, got {ev:?}"),
        }
        inputs.shutdown().await;
    }

    #[tokio::test]
    async fn tcp_sender_outside_allowed_senders_is_rejected() {
        let (addr, inputs, mut rx) = tcp_input(&["127.0.0.2"]);
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        match next(&mut rx).await {
            InputEvent::Rejected(why) => {
                assert!(
                    why.to_string().contains("not in input.allowed_senders"),
                    "{why}"
                );
            }
            ev => panic!("expected a rejection, got {ev:?}"),
        }
        assert!(closed_by_gateway(&mut s).await);
        inputs.shutdown().await;
    }
}
