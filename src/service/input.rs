//! Where laser-head records come from: UDP, TCP, Unix socket, stdin, a recording file, the
//! built-in simulator, or `TLDV_HeadDoppler` frames on a CAN interface.
//!
//! Owns the reading and framing of each source (one record per UDP datagram, length-
//! prefixed records on streams, recordings paced by their receive timestamps) and runs the
//! record [`Pipeline`] next to the read, so what crosses into the service loop is a small
//! `Copy` [`Measurement`] (no per-record allocation). Byte sources run on their own thread
//! with short read timeouts so they notice when the service stops; the CAN source is a tokio
//! task.
//!
//! Sender control ([`crate::gateway::senders`]): UDP datagrams pass a [`SenderGate`]; a TCP
//! connection from outside `input.allowed_senders` is closed at once, and while one
//! connection is the head (its last valid record within `gating.input_timeout_ms`) every
//! other connection is closed at once; a silent head is replaced by the newcomer. Each such
//! datagram or connection is an [`InputEvent::Rejected`]. The `unix:` socket file is created
//! with `input.unix_socket_mode` and never replaces a file that is not a socket.
//!
//! Every source loop beats [`Stage::Input`] of the watchdog's [`Progress`], also when idle
//! (its poll timeout), so only a source stuck in a call stops the beats.

use super::watchdog::{Progress, Stage};
use crate::assemble::load_scenario;
use crate::bus::socketcan::SocketCanSource;
use crate::codec::Database;
use crate::config::{InputSource, Pace};
use crate::gateway::pipeline::Pipeline;
use crate::gateway::senders::{IpRange, SenderGate};
use crate::gateway::tracker::Measurement;
use crate::protocol::recording::RecordingReader;
use crate::protocol::stream::split_frame;
use crate::signals::HeadDopplerDecoder;
use crate::sim::Simulator;
use std::io::{ErrorKind, Read};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// What an input delivers to the service loop.
///
/// `Measurement` is much larger than the other variants on purpose: it is plain `Copy` data
/// moved through the channel, and boxing it would allocate once per record.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum InputEvent {
    /// A measurement is ready.
    Measurement(Measurement),
    /// A record or frame was rejected (counted, logged at a limited rate).
    Malformed(String),
    /// Sender control turned a datagram or connection away (counted, logged at a limited
    /// rate); the text names the peer and why.
    Rejected(String),
    /// A finite source (file, stdin, simulator) is exhausted.
    End,
    /// The source failed for good (e.g. cannot bind); the service stops with this error.
    Failed(String),
}

/// Read timeout that bounds how long a source thread takes to notice the service stopped.
const POLL: Duration = Duration::from_millis(100);

type Tx = mpsc::Sender<InputEvent>;

/// Send, blocking the source thread; false when the service has stopped.
fn deliver(tx: &Tx, ev: InputEvent) -> bool {
    tx.blocking_send(ev).is_ok()
}

/// The event one record makes: its measurement, or why it was rejected.
fn record_event(pipeline: &mut Pipeline, bytes: &[u8]) -> InputEvent {
    match pipeline.process(bytes) {
        Ok(m) => InputEvent::Measurement(m),
        Err(e) => InputEvent::Malformed(e.to_string()),
    }
}

fn process(pipeline: &mut Pipeline, bytes: &[u8], tx: &Tx) -> bool {
    deliver(tx, record_event(pipeline, bytes))
}

/// Framed records from any byte stream until EOF or the service stops. Returns false when
/// the service stopped. Read timeouts only wake the loop to check for that; partial frames
/// are kept across them.
fn pump_stream(
    mut r: impl Read,
    pipeline: &mut Pipeline,
    tx: &Tx,
    max_len: usize,
    ctl: &mut dyn StreamCtl,
) -> bool {
    let mut buf: Vec<u8> = Vec::with_capacity(256 * 1024);
    let mut chunk = vec![0u8; 64 * 1024];
    loop {
        if ctl.abandon(tx) {
            return !tx.is_closed();
        }
        loop {
            let (ev, used) = match split_frame(&buf) {
                Ok(Some((rec, used))) if rec.len() > max_len => (
                    InputEvent::Malformed(format!(
                        "record of {} bytes exceeds input.max_record_bytes = {max_len}",
                        rec.len()
                    )),
                    used,
                ),
                Ok(Some((rec, used))) => (record_event(pipeline, rec), used),
                Ok(None) => break,
                Err(e) => {
                    // An absurd length prefix: the stream cannot be re-synchronised.
                    return deliver(tx, InputEvent::Malformed(format!("stream dropped: {e}")));
                }
            };
            buf.drain(..used);
            ctl.on_event(&ev);
            if !deliver(tx, ev) {
                return false;
            }
        }
        match r.read(&mut chunk) {
            Ok(0) => {
                if !buf.is_empty() {
                    let msg = format!(
                        "stream ended inside a record ({} bytes left over)",
                        buf.len()
                    );
                    return deliver(tx, InputEvent::Malformed(msg));
                }
                return true;
            }
            Ok(k) => buf.extend_from_slice(&chunk[..k]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if tx.is_closed() {
                    return false;
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return deliver(tx, InputEvent::Malformed(format!("stream read: {e}"))),
        }
    }
}

/// What a stream's reader is told and asked between reads.
trait StreamCtl {
    /// An event the stream produced.
    fn on_event(&mut self, _ev: &InputEvent) {}
    /// Called after every read (at least every [`POLL`]): `true` to drop this stream.
    fn abandon(&mut self, _tx: &Tx) -> bool {
        false
    }
}

/// Standard input: nothing to control, beats the watchdog.
struct Plain(Arc<Progress>);

impl StreamCtl for Plain {
    fn abandon(&mut self, _tx: &Tx) -> bool {
        self.0.beat(Stage::Input);
        false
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

/// The UDP input is a tokio task, not a thread: a datagram wakes the runtime's own I/O
/// driver, the record is decoded and processed right there, and the measurement is handed
/// to the service task on the same worker. That saves one cross-thread wake-up per record,
/// which on an idle VM is most of the arrival-to-frame latency (docs/performance.md).
async fn run_udp(
    sock: tokio::net::UdpSocket,
    mut pipeline: Pipeline,
    tx: Tx,
    max_len: usize,
    mut gate: SenderGate,
    progress: Arc<Progress>,
) {
    let mut buf = vec![0u8; 65_536];
    loop {
        progress.beat(Stage::Input);
        let received = tokio::select! {
            r = sock.recv_from(&mut buf) => r,
            () = tx.closed() => return,
            () = tokio::time::sleep(POLL) => continue,
        };
        let now = Instant::now();
        let ev = match received {
            Ok((len, peer)) => match gate.check(peer, now) {
                Err(why) => InputEvent::Rejected(format!("UDP datagram from {peer}: {why}")),
                Ok(()) if len > max_len => InputEvent::Malformed(format!(
                    "datagram of {len} bytes exceeds input.max_record_bytes = {max_len}"
                )),
                Ok(()) => {
                    let ev = record_event(&mut pipeline, &buf[..len]);
                    if matches!(ev, InputEvent::Measurement(_)) && gate.on_valid(peer, now) {
                        tracing::info!("laser head on UDP: {peer}");
                    }
                    ev
                }
            },
            Err(e) => InputEvent::Malformed(format!("UDP receive: {e}")),
        };
        if tx.send(ev).await.is_err() {
            return;
        }
    }
}

/// A listening stream socket (TCP or Unix), accepted from without blocking.
trait StreamListener {
    /// The connection type.
    type Stream: Read;
    /// Make `accept` non-blocking.
    fn nonblocking(&self) -> std::io::Result<()>;
    /// A new connection, set to blocking reads with the [`POLL`] timeout, and its peer's
    /// address (TCP), if one is waiting.
    fn try_accept(&self) -> std::io::Result<Option<(Self::Stream, Option<SocketAddr>)>>;
}

/// `Ok(None)` for would-block, the error otherwise.
fn would_block<T>(e: std::io::Error) -> std::io::Result<Option<T>> {
    if e.kind() == ErrorKind::WouldBlock {
        Ok(None)
    } else {
        Err(e)
    }
}

impl StreamListener for std::net::TcpListener {
    type Stream = std::net::TcpStream;
    fn nonblocking(&self) -> std::io::Result<()> {
        self.set_nonblocking(true)
    }
    fn try_accept(&self) -> std::io::Result<Option<(Self::Stream, Option<SocketAddr>)>> {
        match self.accept() {
            Ok((s, peer)) => s
                .set_nonblocking(false)
                .and(s.set_read_timeout(Some(POLL)))
                .map(|()| Some((s, Some(peer)))),
            Err(e) => would_block(e),
        }
    }
}

impl StreamListener for std::os::unix::net::UnixListener {
    type Stream = std::os::unix::net::UnixStream;
    fn nonblocking(&self) -> std::io::Result<()> {
        self.set_nonblocking(true)
    }
    fn try_accept(&self) -> std::io::Result<Option<(Self::Stream, Option<SocketAddr>)>> {
        match self.accept() {
            Ok((s, _)) => s
                .set_nonblocking(false)
                .and(s.set_read_timeout(Some(POLL)))
                .map(|()| Some((s, None))),
            Err(e) => would_block(e),
        }
    }
}

/// Sender control of a listener: the allowed ranges, how long a silent head keeps its
/// place, the watchdog's progress.
struct ListenCtl {
    allowed: Vec<IpRange>,
    head_timeout: Duration,
    progress: Arc<Progress>,
}

impl ListenCtl {
    fn allows(&self, peer: Option<SocketAddr>) -> bool {
        peer.is_none_or(|p| {
            self.allowed.is_empty() || self.allowed.iter().any(|r| r.contains(p.ip()))
        })
    }
}

fn peer_name(peer: Option<SocketAddr>) -> String {
    peer.map_or_else(|| "a local client".to_string(), |p| p.to_string())
}

/// The connection being served and the newcomers knocking meanwhile.
struct Connection<'a, L: StreamListener> {
    listener: &'a L,
    ctl: &'a ListenCtl,
    what: &'a str,
    peer: Option<SocketAddr>,
    last_valid: Option<Instant>,
    takeover: Option<(L::Stream, Option<SocketAddr>)>,
}

impl<L: StreamListener> StreamCtl for Connection<'_, L> {
    fn on_event(&mut self, ev: &InputEvent) {
        if matches!(ev, InputEvent::Measurement(_)) {
            self.last_valid = Some(Instant::now());
        }
    }

    fn abandon(&mut self, tx: &Tx) -> bool {
        self.ctl.progress.beat(Stage::Input);
        while let Ok(Some((stream, peer))) = self.listener.try_accept() {
            let is_head = self
                .last_valid
                .is_some_and(|t| t.elapsed() <= self.ctl.head_timeout);
            let why = if !self.ctl.allows(peer) {
                "not in input.allowed_senders".to_string()
            } else if is_head {
                format!("{} is the head", peer_name(self.peer))
            } else {
                tracing::info!(
                    "{}: {} takes over from the silent {}",
                    self.what,
                    peer_name(peer),
                    peer_name(self.peer)
                );
                self.takeover = Some((stream, peer));
                return true;
            };
            drop(stream);
            let msg = format!("{}: connection from {}: {why}", self.what, peer_name(peer));
            if !deliver(tx, InputEvent::Rejected(msg)) {
                return true;
            }
        }
        false
    }
}

/// Serve one laser-head connection at a time until the service stops (see the module doc
/// for who is turned away).
fn run_listener<L: StreamListener>(
    l: L,
    what: &str,
    mut pipeline: Pipeline,
    tx: Tx,
    max_len: usize,
    ctl: ListenCtl,
) {
    if let Err(e) = l.nonblocking() {
        deliver(&tx, InputEvent::Failed(format!("{what}: {e}")));
        return;
    }
    tracing::info!("listening for laser-head records on {what}");
    let mut next: Option<(L::Stream, Option<SocketAddr>)> = None;
    while !tx.is_closed() {
        ctl.progress.beat(Stage::Input);
        let accepted = match next.take() {
            Some(c) => Ok(Some(c)),
            None => l.try_accept(),
        };
        match accepted {
            Ok(Some((_, peer))) if !ctl.allows(peer) => {
                let msg = format!(
                    "{what}: connection from {}: not in input.allowed_senders",
                    peer_name(peer)
                );
                if !deliver(&tx, InputEvent::Rejected(msg)) {
                    return;
                }
            }
            Ok(Some((stream, peer))) => {
                tracing::info!("laser head connected on {what} from {}", peer_name(peer));
                let mut conn = Connection {
                    listener: &l,
                    ctl: &ctl,
                    what,
                    peer,
                    last_valid: None,
                    takeover: None,
                };
                if !pump_stream(stream, &mut pipeline, &tx, max_len, &mut conn) {
                    return;
                }
                next = conn.takeover.take();
                if next.is_none() {
                    tracing::info!("laser head disconnected from {what}");
                }
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => {
                deliver(&tx, InputEvent::Failed(format!("{what}: accept: {e}")));
                return;
            }
        }
    }
}

/// Bind the `unix:` input's socket at `path` with permission bits `mode`: a stale socket
/// there is replaced, any other file is an error (never deleted).
fn bind_unix(path: &Path, mode: u32) -> Result<std::os::unix::net::UnixListener, String> {
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => std::fs::remove_file(path)
            .map_err(|e| format!("cannot remove the stale socket {}: {e}", path.display()))?,
        Ok(_) => {
            return Err(format!(
                "{} exists and is not a socket; not replacing it (remove it or choose another \
                 unix: path)",
                path.display()
            ))
        }
        Err(_) => {}
    }
    let l = std::os::unix::net::UnixListener::bind(path)
        .map_err(|e| format!("cannot listen on {}: {e}", path.display()))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
        .map_err(|e| format!("cannot set mode {mode:#o} on {}: {e}", path.display()))?;
    Ok(l)
}

/// Sleep `wait`, beating the watchdog every [`POLL`].
fn sleep_beating(wait: Duration, progress: &Progress) {
    let until = Instant::now() + wait;
    while let Some(left) = until.checked_duration_since(Instant::now()) {
        progress.beat(Stage::Input);
        std::thread::sleep(left.min(POLL));
    }
}

fn run_file(path: &Path, pace: Pace, mut pipeline: Pipeline, tx: Tx, progress: Arc<Progress>) {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) => {
            deliver(
                &tx,
                InputEvent::Failed(format!("cannot open recording {}: {e}", path.display())),
            );
            return;
        }
    };
    let mut reader = match RecordingReader::new(std::io::BufReader::new(file)) {
        Ok(r) => r,
        Err(e) => {
            deliver(&tx, InputEvent::Failed(format!("{}: {e}", path.display())));
            return;
        }
    };
    let start = Instant::now();
    let mut first: Option<u64> = None;
    loop {
        match reader.next_raw() {
            Ok(Some((recv_ns, bytes))) => {
                if pace == Pace::Realtime {
                    let t0 = *first.get_or_insert(recv_ns);
                    let due = start + Duration::from_nanos(recv_ns.saturating_sub(t0));
                    if let Some(wait) = due.checked_duration_since(Instant::now()) {
                        sleep_beating(wait, &progress);
                    }
                }
                progress.beat(Stage::Input);
                if !process(&mut pipeline, bytes, &tx) {
                    return;
                }
            }
            Ok(None) => break,
            Err(e) => {
                let msg = format!("{} entry {}: {e}", path.display(), reader.entry_number());
                if !deliver(&tx, InputEvent::Malformed(msg)) {
                    return;
                }
                break;
            }
        }
    }
    deliver(&tx, InputEvent::End);
}

fn run_sim(
    mut sim: Simulator,
    pace: Pace,
    mut pipeline: Pipeline,
    tx: Tx,
    progress: Arc<Progress>,
) {
    let period = sim.block_period();
    let start = Instant::now();
    let mut buf = Vec::new();
    let mut k: u32 = 0;
    loop {
        match sim.next_record(&mut buf) {
            Ok(Some(_truth)) => {}
            Ok(None) => break,
            Err(e) => {
                deliver(&tx, InputEvent::Failed(format!("simulator: {e}")));
                return;
            }
        }
        if pace == Pace::Realtime {
            let due = start + period * k;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                sleep_beating(wait, &progress);
            }
        }
        progress.beat(Stage::Input);
        k = k.saturating_add(1);
        if !process(&mut pipeline, &buf, &tx) {
            return;
        }
    }
    deliver(&tx, InputEvent::End);
}

/// Assembles `TLDV_HeadDoppler` frames (one per beam) into measurements.
#[derive(Debug)]
pub struct HeadAssembler {
    decoder: HeadDopplerDecoder,
    current: Measurement,
    seen: [bool; 3],
    sequence: u64,
}

impl HeadAssembler {
    /// An assembler for the DBC's `TLDV_HeadDoppler` (3 beams).
    pub fn new(db: &Database) -> Result<Self, crate::codec::CodecError> {
        Ok(HeadAssembler {
            decoder: HeadDopplerDecoder::new(db)?,
            current: Measurement::empty(3, 0, 0),
            seen: [false; 3],
            sequence: 0,
        })
    }

    /// Feed one frame received at `t_ns`. A measurement is complete when every beam has
    /// reported; a beam reporting twice before that closes the set early, with the missing
    /// beams invalid. Lost frames (counter jumps) advance the sequence number, so the tracker
    /// counts them as gaps.
    pub fn push(
        &mut self,
        frame: &crate::codec::CanFrame,
        t_ns: u64,
    ) -> Result<Option<Measurement>, crate::codec::CodecError> {
        let hd = self.decoder.decode(frame)?;
        let mut done = None;
        if self.seen[hd.beam] {
            done = Some(self.current);
            self.seen = [false; 3];
        }
        if !self.seen.iter().any(|s| *s) {
            self.sequence += 1 + u64::from(hd.missed);
            self.current = Measurement::empty(3, t_ns, self.sequence);
        }
        let b = hd.beam;
        self.current.doppler_hz[b] = hd.doppler_hz;
        self.current.valid[b] = hd.valid && hd.doppler_hz.is_finite();
        self.current.snr_db[b] = hd.snr_db;
        self.seen[b] = true;
        if self.seen.iter().all(|s| *s) {
            self.seen = [false; 3];
            return Ok(Some(self.current));
        }
        Ok(done)
    }
}

async fn run_can(iface: String, db: Database, tx: Tx, progress: Arc<Progress>) {
    let mut asm = match HeadAssembler::new(&db) {
        Ok(a) => a,
        Err(e) => {
            let _ = tx
                .send(InputEvent::Failed(format!("can:{iface}: {e}")))
                .await;
            return;
        }
    };
    let mut src: Option<SocketCanSource> = None;
    let mut warned = false;
    loop {
        progress.beat(Stage::Input);
        let Some(s) = src.as_mut() else {
            match SocketCanSource::open(&iface) {
                Ok(s) => {
                    src = Some(s);
                    warned = false;
                }
                Err(e) => {
                    if !warned {
                        tracing::warn!("input can:{iface}: {e}; retrying");
                        warned = true;
                    }
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    if tx.is_closed() {
                        return;
                    }
                }
            }
            continue;
        };
        let got = tokio::select! {
            r = s.recv() => r,
            _ = tx.closed() => return,
            () = tokio::time::sleep(POLL) => continue,
        };
        let ev = match got {
            Ok((frame, at)) => {
                let t_ns = u64::try_from(at.as_duration().as_nanos()).unwrap_or(u64::MAX);
                match asm.push(&frame, t_ns) {
                    Ok(Some(m)) => InputEvent::Measurement(m),
                    Ok(None) => continue,
                    Err(e) => InputEvent::Malformed(format!("can:{iface}: {e}")),
                }
            }
            Err(crate::bus::BusError::InterfaceDown { .. }) => {
                src = None;
                continue;
            }
            Err(e) => InputEvent::Malformed(format!("can:{iface}: {e}")),
        };
        if tx.send(ev).await.is_err() {
            return;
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
    /// The watchdog's progress counters; every source beats [`Stage::Input`].
    pub progress: Arc<Progress>,
}

impl InputSetup {
    /// The settings of `config`'s `[input]` (and `gating.input_timeout_ms`), with `db` for
    /// `can:` sources and the watchdog's `progress`.
    pub fn from_config(
        config: &crate::config::Config,
        db: Database,
        progress: Arc<Progress>,
    ) -> Result<Self, String> {
        Ok(InputSetup {
            pace: config.input.pace,
            max_record_bytes: config.input.max_record_bytes,
            sim_duration_s: config.input.sim_duration_s,
            db,
            allowed_senders: crate::gateway::senders::parse_allowed(&config.input.allowed_senders)?,
            head_timeout: Duration::from_millis(config.gating.input_timeout_ms),
            unix_socket_mode: config.input.unix_socket_mode,
            progress,
        })
    }
}

/// Start `source`; events arrive on the returned receiver. Must be called inside a tokio
/// runtime. Errors that prevent starting (bind, open) are returned at once.
pub fn start(
    source: &InputSource,
    mut pipeline: Pipeline,
    setup: InputSetup,
) -> Result<mpsc::Receiver<InputEvent>, String> {
    let (tx, rx) = mpsc::channel(1024);
    let max = setup.max_record_bytes;
    let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
        std::thread::Builder::new()
            .name(format!("tldv-input-{name}"))
            .spawn(f)
            .map(|_| ())
            .map_err(|e| format!("cannot start input thread: {e}"))
    };
    match source.clone() {
        InputSource::Udp(addr) => {
            let sock = bind_udp(addr).map_err(|e| format!("cannot bind UDP {addr}: {e}"))?;
            tracing::info!("listening for laser-head records on udp://{addr}");
            let gate = SenderGate::new(setup.allowed_senders, setup.head_timeout);
            tokio::spawn(run_udp(sock, pipeline, tx, max, gate, setup.progress));
        }
        InputSource::Tcp(addr) => {
            let l = std::net::TcpListener::bind(addr)
                .map_err(|e| format!("cannot listen on TCP {addr}: {e}"))?;
            let what = format!("tcp://{addr}");
            let ctl = ListenCtl {
                allowed: setup.allowed_senders,
                head_timeout: setup.head_timeout,
                progress: setup.progress,
            };
            spawn(
                "tcp",
                Box::new(move || run_listener(l, &what, pipeline, tx, max, ctl)),
            )?;
        }
        InputSource::Unix(path) => {
            let l = bind_unix(&path, setup.unix_socket_mode)?;
            let what = format!("unix:{}", path.display());
            let ctl = ListenCtl {
                allowed: Vec::new(),
                head_timeout: setup.head_timeout,
                progress: setup.progress,
            };
            spawn(
                "unix",
                Box::new(move || run_listener(l, &what, pipeline, tx, max, ctl)),
            )?;
        }
        InputSource::Stdin => spawn(
            "stdin",
            Box::new(move || {
                let mut ctl = Plain(setup.progress);
                if pump_stream(std::io::stdin().lock(), &mut pipeline, &tx, max, &mut ctl) {
                    deliver(&tx, InputEvent::End);
                }
            }),
        )?,
        InputSource::File(path) => {
            spawn(
                "file",
                Box::new(move || run_file(&path, setup.pace, pipeline, tx, setup.progress)),
            )?;
        }
        InputSource::Sim(name) => {
            let scenario = load_scenario(&name).map_err(|e| e.to_string())?;
            let mut sim = Simulator::new(&scenario).map_err(|e| e.to_string())?;
            if let Some(d) = setup.sim_duration_s {
                sim.set_block_count((d * scenario.block_rate_hz).ceil() as u64);
            }
            tracing::info!(
                "simulated head: scenario {name}, {} blocks at {} Hz",
                sim.block_count(),
                scenario.block_rate_hz
            );
            spawn(
                "sim",
                Box::new(move || run_sim(sim, setup.pace, pipeline, tx, setup.progress)),
            )?;
        }
        InputSource::Can(iface) => {
            tokio::spawn(run_can(iface, setup.db, tx, setup.progress));
        }
    }
    Ok(rx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::CanFrame;
    use crate::signals::DEFAULT_DBC;

    fn head_frame(db: &Database, beam: usize, counter: u8, hz: f64, valid: bool) -> CanFrame {
        let plan = db.message_by_name("TLDV_HeadDoppler").unwrap();
        let mut data = [0u8; 8];
        let n = beam + 1;
        let set = |data: &mut [u8; 8], name: &str, v: f64| {
            let s = &plan.signals[plan.signal_index(name).unwrap()];
            s.encode(data, v).unwrap();
        };
        set(&mut data, "HeadBeam", beam as f64);
        set(&mut data, "HeadCounter", f64::from(counter));
        set(&mut data, &format!("Head{n}_Freq"), hz);
        set(&mut data, &format!("Head{n}_Snr"), 30.0);
        set(
            &mut data,
            &format!("Head{n}_Valid"),
            if valid { 1.0 } else { 0.0 },
        );
        CanFrame::new_data(plan.id, &data).unwrap()
    }

    #[test]
    fn head_frames_assemble_into_measurements() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut asm = HeadAssembler::new(&db).unwrap();
        let f = [-7.0e6, 7.2e6, 7.1e6];
        // A complete set of three beams → one measurement, exact to the 1 Hz DBC step.
        assert!(asm
            .push(&head_frame(&db, 0, 1, f[0], true), 10)
            .unwrap()
            .is_none());
        assert!(asm
            .push(&head_frame(&db, 1, 1, f[1], true), 11)
            .unwrap()
            .is_none());
        let m = asm
            .push(&head_frame(&db, 2, 1, f[2], true), 12)
            .unwrap()
            .unwrap();
        assert_eq!(m.head_time_ns, 10);
        assert_eq!(&m.valid[..3], &[true; 3]);
        for (got, want) in m.doppler_hz.iter().zip(f) {
            assert!((got - want).abs() <= 0.5);
        }
        // Beam 3 lost: beam 1 reporting again closes the set early with beam 3 invalid.
        assert!(asm
            .push(&head_frame(&db, 0, 2, f[0], true), 20)
            .unwrap()
            .is_none());
        assert!(asm
            .push(&head_frame(&db, 1, 2, f[1], false), 21)
            .unwrap()
            .is_none());
        let early = asm
            .push(&head_frame(&db, 0, 3, f[0], true), 30)
            .unwrap()
            .unwrap();
        assert_eq!(&early.valid[..3], &[true, false, false]);
        assert_eq!(early.sequence, m.sequence + 1);
        // A counter jump of beam 1 (3 → 6: two frames lost) advances the sequence by 3, so
        // the tracker counts the gap.
        asm.push(&head_frame(&db, 1, 3, f[1], true), 31).unwrap();
        asm.push(&head_frame(&db, 2, 3, f[2], true), 32).unwrap();
        asm.push(&head_frame(&db, 0, 6, f[0], true), 40).unwrap();
        asm.push(&head_frame(&db, 1, 6, f[1], true), 41).unwrap();
        let after_gap = asm
            .push(&head_frame(&db, 2, 6, f[2], true), 42)
            .unwrap()
            .unwrap();
        assert_eq!(after_gap.sequence, early.sequence + 1 + 3);
    }

    #[test]
    fn bad_head_frames_are_errors_not_panics() {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut asm = HeadAssembler::new(&db).unwrap();
        let other =
            CanFrame::new_data(crate::codec::make_id(0x123, false).unwrap(), &[0; 8]).unwrap();
        assert!(asm.push(&other, 0).is_err(), "unknown ID");
        let short = CanFrame::new_data(db.message_by_name("TLDV_HeadDoppler").unwrap().id, &[0; 3])
            .unwrap();
        assert!(asm.push(&short, 0).is_err(), "short frame");
        let ok = head_frame(&db, 0, 4, 1.0e6, true);
        asm.push(&ok, 0).unwrap();
        assert!(asm.push(&ok, 1).is_err(), "repeated counter");
    }

    #[test]
    fn unix_socket_never_replaces_a_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("head.sock");
        std::fs::write(&path, b"precious").unwrap();
        let e = bind_unix(&path, 0o660).unwrap_err();
        assert!(e.contains("not a socket") && e.contains("head.sock"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"precious");
        // A stale socket is replaced, and the new one gets the configured mode.
        let stale = dir.path().join("stale.sock");
        drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
        let _l = bind_unix(&stale, 0o640).unwrap();
        let mode = std::fs::metadata(&stale).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o640);
    }
}
