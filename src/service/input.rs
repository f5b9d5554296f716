//! Where laser-head records come from: UDP, TCP, Unix socket, stdin, a recording file, the
//! built-in simulator, or `TLDV_HeadDoppler` frames on a CAN interface.
//!
//! Owns the reading and framing of each source (one record per UDP datagram, length-
//! prefixed records on streams, recordings paced by their receive timestamps) and runs the
//! record [`Pipeline`] next to the read, so what crosses into the service loop is a small
//! `Copy` [`Measurement`] (no per-record allocation). Byte sources run on their own thread
//! with short read timeouts so they notice when the service stops; the CAN source is a tokio
//! task.

use crate::assemble::load_scenario;
use crate::bus::socketcan::SocketCanSource;
use crate::codec::Database;
use crate::config::{InputSource, Pace};
use crate::gateway::pipeline::Pipeline;
use crate::gateway::tracker::Measurement;
use crate::protocol::recording::RecordingReader;
use crate::protocol::stream::split_frame;
use crate::signals::HeadDopplerDecoder;
use crate::sim::Simulator;
use std::io::{ErrorKind, Read};
use std::path::Path;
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
fn pump_stream(mut r: impl Read, pipeline: &mut Pipeline, tx: &Tx, max_len: usize) -> bool {
    let mut buf: Vec<u8> = Vec::with_capacity(256 * 1024);
    let mut chunk = vec![0u8; 64 * 1024];
    loop {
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
async fn run_udp(sock: tokio::net::UdpSocket, mut pipeline: Pipeline, tx: Tx, max_len: usize) {
    let mut buf = vec![0u8; 65_536];
    loop {
        let received = tokio::select! {
            r = sock.recv_from(&mut buf) => r,
            () = tx.closed() => return,
        };
        let ev = match received {
            Ok((len, _)) if len > max_len => InputEvent::Malformed(format!(
                "datagram of {len} bytes exceeds input.max_record_bytes = {max_len}"
            )),
            Ok((len, _)) => record_event(&mut pipeline, &buf[..len]),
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
    /// A new connection, set to blocking reads with the [`POLL`] timeout, if one is waiting.
    fn try_accept(&self) -> std::io::Result<Option<Self::Stream>>;
}

/// `Ok(None)` for would-block, the error otherwise.
fn would_block<T>(e: std::io::Error) -> std::io::Result<Option<T>> {
    if e.kind() == ErrorKind::WouldBlock {
        Ok(None)
    } else {
        Err(e)
    }
}

/// TCP and Unix listeners have the same accept API with different types.
macro_rules! stream_listener {
    ($listener:ty, $stream:ty) => {
        impl StreamListener for $listener {
            type Stream = $stream;
            fn nonblocking(&self) -> std::io::Result<()> {
                self.set_nonblocking(true)
            }
            fn try_accept(&self) -> std::io::Result<Option<Self::Stream>> {
                match self.accept() {
                    Ok((s, _)) => s
                        .set_nonblocking(false)
                        .and(s.set_read_timeout(Some(POLL)))
                        .map(|()| Some(s)),
                    Err(e) => would_block(e),
                }
            }
        }
    };
}

stream_listener!(std::net::TcpListener, std::net::TcpStream);
stream_listener!(
    std::os::unix::net::UnixListener,
    std::os::unix::net::UnixStream
);

/// Serve one laser-head connection at a time until the service stops.
fn run_listener(
    l: impl StreamListener,
    what: &str,
    mut pipeline: Pipeline,
    tx: Tx,
    max_len: usize,
) {
    if let Err(e) = l.nonblocking() {
        deliver(&tx, InputEvent::Failed(format!("{what}: {e}")));
        return;
    }
    tracing::info!("listening for laser-head records on {what}");
    while !tx.is_closed() {
        match l.try_accept() {
            Ok(Some(stream)) => {
                tracing::info!("laser head connected on {what}");
                if !pump_stream(stream, &mut pipeline, &tx, max_len) {
                    return;
                }
                tracing::info!("laser head disconnected from {what}");
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => {
                deliver(&tx, InputEvent::Failed(format!("{what}: accept: {e}")));
                return;
            }
        }
    }
}

fn run_file(path: &Path, pace: Pace, mut pipeline: Pipeline, tx: Tx) {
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
                        std::thread::sleep(wait);
                    }
                }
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

fn run_sim(mut sim: Simulator, pace: Pace, mut pipeline: Pipeline, tx: Tx) {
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
                std::thread::sleep(wait);
            }
        }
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

async fn run_can(iface: String, db: Database, tx: Tx) {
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
            tokio::spawn(run_udp(sock, pipeline, tx, max));
        }
        InputSource::Tcp(addr) => {
            let l = std::net::TcpListener::bind(addr)
                .map_err(|e| format!("cannot listen on TCP {addr}: {e}"))?;
            let what = format!("tcp://{addr}");
            spawn(
                "tcp",
                Box::new(move || run_listener(l, &what, pipeline, tx, max)),
            )?;
        }
        InputSource::Unix(path) => {
            let _ = std::fs::remove_file(&path);
            let l = std::os::unix::net::UnixListener::bind(&path)
                .map_err(|e| format!("cannot listen on {}: {e}", path.display()))?;
            let what = format!("unix:{}", path.display());
            spawn(
                "unix",
                Box::new(move || run_listener(l, &what, pipeline, tx, max)),
            )?;
        }
        InputSource::Stdin => spawn(
            "stdin",
            Box::new(move || {
                if pump_stream(std::io::stdin().lock(), &mut pipeline, &tx, max) {
                    deliver(&tx, InputEvent::End);
                }
            }),
        )?,
        InputSource::File(path) => {
            spawn(
                "file",
                Box::new(move || run_file(&path, setup.pace, pipeline, tx)),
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
                Box::new(move || run_sim(sim, setup.pace, pipeline, tx)),
            )?;
        }
        InputSource::Can(iface) => {
            tokio::spawn(run_can(iface, setup.db, tx));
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
}
