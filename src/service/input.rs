//! Where laser-head records come from: UDP, TCP, Unix socket, stdin, a recording file, the
//! built-in simulator, or `TLDV_HeadDoppler` frames on a CAN interface.
//!
//! Every input is one tokio task of its kind (`run_udp`, `run_listener`, `run_stdin`,
//! `run_file`, `run_sim`, `run_can`) in the [`Inputs`] `JoinSet`. Each task races its body
//! against the shared stop signal in a `select!`, so [`Inputs::shutdown`] ends all of them at
//! their next await point, with no thread to wait for and no poll interval. Stream sockets are
//! tokio listeners read with [`read_framed_async`]; file and simulator records are paced with
//! `sleep_until` on absolute deadlines (start + offset), so pacing does not drift.
//!
//! Records enter the gateway in exactly one place, [`Feed::record`]: it runs the record
//! [`Pipeline`] next to the read (the UDP latency path: no cross-thread wake-up per record)
//! and sends the small `Copy` [`Measurement`] to the service loop. The per-record DSP
//! (≈ 0.1 ms for 3 × 1024 samples) runs inline on the input task: it is short and bounded,
//! the service loop runs on the other worker, and handing it to `spawn_blocking` would add a
//! thread hop to every record (benches/service_latency.rs).

use crate::assemble::load_scenario;
use crate::bus::socketcan::SocketCanSource;
use crate::codec::{CodecError, Database};
use crate::config::{InputSource, Pace};
use crate::gateway::pipeline::Pipeline;
use crate::gateway::tracker::Measurement;
use crate::protocol::asyncio::read_framed_async;
use crate::protocol::recording::RecordingReader;
use crate::protocol::ProtocolError;
use crate::signals::HeadDopplerDecoder;
use crate::sim::{SimError, Simulator};
use std::future::Future;
use std::path::{Path, PathBuf};
use std::time::Duration;
use thiserror::Error;
use tokio::io::{AsyncRead, BufReader};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::{sleep_until, Instant};

/// What an input delivers to the service loop.
///
/// `Measurement` is much larger than the other variants on purpose: it is plain `Copy` data
/// moved through the channel, and boxing it would allocate once per record.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum InputEvent {
    /// A measurement is ready.
    Measurement(Measurement),
    /// A record or frame was rejected (counted, logged at a limited rate).
    Malformed(String),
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
        source: CodecError,
    },
    /// `pace = "fast"` with an input that has no clock of its own.
    #[error("pace = \"fast\" applies to file: and sim: inputs only")]
    FastPace,
}

type Tx = mpsc::Sender<InputEvent>;

/// Capacity of the input → service channel (records).
const CHANNEL: usize = 1024;

/// How often a `can:` input retries opening an interface that is missing or down (there is
/// no event for an interface appearing without netlink).
const CAN_RETRY: Duration = Duration::from_millis(200);

/// Buffer of stream inputs (TCP, Unix, stdin): a few 12 KB sample records per read.
const STREAM_BUFFER: usize = 64 * 1024;

/// The running input tasks and the signal that stops them.
#[derive(Debug)]
pub struct Inputs {
    tasks: JoinSet<()>,
    stop: watch::Sender<bool>,
}

impl Inputs {
    fn new() -> Self {
        Inputs {
            tasks: JoinSet::new(),
            stop: watch::Sender::new(false),
        }
    }

    /// Spawn one input task: `body` runs until it returns or the stop signal is raised.
    fn spawn(&mut self, body: impl Future<Output = ()> + Send + 'static) {
        let mut stop = self.stop.subscribe();
        self.tasks.spawn(async move {
            tokio::select! {
                biased;
                _ = stop.wait_for(|stopped| *stopped) => {}
                () = body => {}
            }
        });
    }

    /// Raise the stop signal and wait until every input task has ended (each ends at its
    /// next await point, so this takes microseconds).
    pub async fn shutdown(mut self) {
        self.stop.send_replace(true);
        while let Some(r) = self.tasks.join_next().await {
            if let Err(e) = r {
                if e.is_panic() {
                    tracing::error!("input task panicked: {e}");
                }
            }
        }
    }
}

/// Where records enter the gateway: the record [`Pipeline`] and the channel to the service
/// loop. Every byte input hands each record to [`Feed::record`] (via [`Feed::bounded`] for network and stdin records) and nothing else.
struct Feed {
    pipeline: Pipeline,
    tx: Tx,
    max_len: usize,
}

impl Feed {
    /// Process one record and deliver its measurement (or why it was rejected); false when
    /// the service has stopped.
    async fn record(&mut self, bytes: &[u8]) -> bool {
        let ev = match self.pipeline.process(bytes) {
            Ok(m) => InputEvent::Measurement(m),
            Err(e) => InputEvent::Malformed(crate::report::chain(&e)),
        };
        self.send(ev).await
    }

    /// [`Feed::record`] for records from the network and stdin, which are first held to
    /// `input.max_record_bytes` (`what`: "record" or "datagram", for the message).
    async fn bounded(&mut self, bytes: &[u8], what: &str) -> bool {
        if bytes.len() > self.max_len {
            let why = format!(
                "{what} of {} bytes exceeds input.max_record_bytes = {}",
                bytes.len(),
                self.max_len
            );
            return self.send(InputEvent::Malformed(why)).await;
        }
        self.record(bytes).await
    }

    /// Deliver any other event; false when the service has stopped.
    async fn send(&self, ev: InputEvent) -> bool {
        self.tx.send(ev).await.is_ok()
    }
}

/// Framed records from a byte stream until EOF. Returns false when the service stopped.
/// A bad length prefix, a stream cut inside a record or a read error is one malformed
/// event and ends the stream (framing cannot be re-synchronised).
async fn pump_stream(r: impl AsyncRead + Unpin, feed: &mut Feed) -> bool {
    let mut r = BufReader::with_capacity(STREAM_BUFFER, r);
    let mut buf = Vec::with_capacity(STREAM_BUFFER);
    loop {
        match read_framed_async(&mut r, &mut buf).await {
            Ok(true) => {
                if !feed.bounded(&buf, "record").await {
                    return false;
                }
            }
            Ok(false) => return true,
            Err(e) => {
                let why = match e {
                    ProtocolError::Truncated { .. } => format!("stream ended inside a record: {e}"),
                    ProtocolError::Io { .. } => format!("stream read: {e}"),
                    _ => format!("stream dropped: {e}"),
                };
                return feed.send(InputEvent::Malformed(why)).await;
            }
        }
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

/// One record per datagram. A datagram wakes the runtime's own I/O driver, the record is
/// decoded and processed right there, and the measurement is handed to the service task:
/// no cross-thread wake-up per record, which on an idle VM is most of the arrival-to-frame
/// latency (docs/performance.md).
async fn run_udp(sock: tokio::net::UdpSocket, mut feed: Feed) {
    let mut buf = vec![0u8; 65_536];
    loop {
        let alive = match sock.recv_from(&mut buf).await {
            Ok((len, _)) => feed.bounded(&buf[..len], "datagram").await,
            Err(e) => {
                feed.send(InputEvent::Malformed(format!("UDP receive: {e}")))
                    .await
            }
        };
        if !alive {
            return;
        }
    }
}

/// A bound stream listener (TCP or Unix).
enum Listener {
    Tcp(tokio::net::TcpListener),
    Unix(tokio::net::UnixListener),
}

/// Serve one laser-head connection at a time, for as long as the service runs.
async fn run_listener(l: Listener, what: String, mut feed: Feed) {
    tracing::info!("listening for laser-head records on {what}");
    loop {
        let alive = match &l {
            Listener::Tcp(l) => match l.accept().await {
                Ok((s, _)) => connection(s, &what, &mut feed).await,
                Err(e) => return accept_failed(&feed, &what, e).await,
            },
            Listener::Unix(l) => match l.accept().await {
                Ok((s, _)) => connection(s, &what, &mut feed).await,
                Err(e) => return accept_failed(&feed, &what, e).await,
            },
        };
        if !alive {
            return;
        }
    }
}

async fn connection(s: impl AsyncRead + Unpin, what: &str, feed: &mut Feed) -> bool {
    tracing::info!("laser head connected on {what}");
    let alive = pump_stream(s, feed).await;
    tracing::info!("laser head disconnected from {what}");
    alive
}

async fn accept_failed(feed: &Feed, what: &str, source: std::io::Error) {
    let what = what.to_owned();
    feed.send(InputEvent::Failed(InputError::Accept { what, source }))
        .await;
}

/// Framed records on stdin until EOF.
async fn run_stdin(mut feed: Feed) {
    if pump_stream(tokio::io::stdin(), &mut feed).await {
        feed.send(InputEvent::End).await;
    }
}

/// A recording, paced by its receive timestamps (realtime) or as fast as the service takes
/// it. Reads are from a local file through a `BufReader` (page cache, ≤ 64 KiB at a time).
async fn run_file(path: PathBuf, pace: Pace, mut feed: Feed) {
    let mut reader = match open_recording(&path) {
        Ok(r) => r,
        Err(why) => {
            feed.send(InputEvent::Failed(why)).await;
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
                    sleep_until(start + Duration::from_nanos(recv_ns.saturating_sub(t0))).await;
                }
                if !feed.record(bytes).await {
                    return;
                }
            }
            Ok(None) => break,
            Err(e) => {
                let msg = format!("{} entry {}: {e}", path.display(), reader.entry_number());
                if !feed.send(InputEvent::Malformed(msg)).await {
                    return;
                }
                break;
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
        if !feed.record(&buf).await {
            return;
        }
    }
    feed.send(InputEvent::End).await;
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

/// `TLDV_HeadDoppler` frames from a CAN interface, reopened when it goes down.
async fn run_can(iface: String, db: Database, tx: Tx) {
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
    let mut warned = false;
    loop {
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
                    tokio::time::sleep(CAN_RETRY).await;
                }
            }
            continue;
        };
        let ev = match s.recv().await {
            Ok((frame, at)) => {
                let t_ns = u64::try_from(at.as_duration().as_nanos()).unwrap_or(u64::MAX);
                match asm.push(&frame, t_ns) {
                    Ok(Some(m)) => InputEvent::Measurement(m),
                    Ok(None) => continue,
                    Err(e) => {
                        InputEvent::Malformed(format!("can:{iface}: {}", crate::report::chain(&e)))
                    }
                }
            }
            Err(crate::bus::BusError::InterfaceDown { .. }) => {
                src = None;
                continue;
            }
            Err(e) => InputEvent::Malformed(format!("can:{iface}: {}", crate::report::chain(&e))),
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
}

/// Start `source` as a task; its events arrive on the returned receiver until
/// [`Inputs::shutdown`]. Must be called inside a tokio runtime. Errors that prevent starting
/// (bind, open, scenario) are returned at once.
pub fn start(
    source: &InputSource,
    pipeline: Pipeline,
    setup: InputSetup,
) -> Result<(Inputs, mpsc::Receiver<InputEvent>), InputError> {
    let (tx, rx) = mpsc::channel(CHANNEL);
    let mut inputs = Inputs::new();
    let feed = Feed {
        pipeline,
        tx: tx.clone(),
        max_len: setup.max_record_bytes,
    };
    match source.clone() {
        InputSource::Udp(addr) => {
            let sock = bind_udp(addr).map_err(|source| InputError::Listen {
                what: format!("udp://{addr}"),
                source,
            })?;
            tracing::info!("listening for laser-head records on udp://{addr}");
            inputs.spawn(run_udp(sock, feed));
        }
        InputSource::Tcp(addr) => {
            let l = std::net::TcpListener::bind(addr)
                .and_then(|l| l.set_nonblocking(true).map(|()| l))
                .and_then(tokio::net::TcpListener::from_std)
                .map_err(|source| InputError::Listen {
                    what: format!("tcp://{addr}"),
                    source,
                })?;
            inputs.spawn(run_listener(
                Listener::Tcp(l),
                format!("tcp://{addr}"),
                feed,
            ));
        }
        InputSource::Unix(path) => {
            let _ = std::fs::remove_file(&path);
            let what = format!("unix:{}", path.display());
            let l = tokio::net::UnixListener::bind(&path).map_err(|source| InputError::Listen {
                what: what.clone(),
                source,
            })?;
            inputs.spawn(run_listener(Listener::Unix(l), what, feed));
        }
        InputSource::Stdin => inputs.spawn(run_stdin(feed)),
        InputSource::File(path) => inputs.spawn(run_file(path, setup.pace, feed)),
        InputSource::Sim(name) => {
            let (sim, rate_hz) = open_simulator(&name, setup.sim_duration_s)?;
            tracing::info!(
                "simulated head: scenario {name}, {} blocks at {rate_hz} Hz",
                sim.block_count(),
            );
            inputs.spawn(run_sim(sim, setup.pace, feed));
        }
        InputSource::Can(iface) => inputs.spawn(run_can(iface, setup.db, tx)),
    }
    Ok((inputs, rx))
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
}
