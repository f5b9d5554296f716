//! Helpers for the real-vcan integration tests (`tests/vcan.rs`).
//!
//! Everything here talks to real kernel interfaces and real processes — no mocks:
//!
//! * [`serial`] — one test at a time touches the shared `vcan0`/`vcan1` (also run with
//!   `--test-threads=1`, this is the belt to those braces).
//! * [`require_vcan`] — fail loudly (never skip) when the interface is missing.
//! * [`open`], [`recv_matching`], [`frame`] — socketcan-crate sockets and frames.
//! * [`run`] — run a command to completion with a timeout, non-zero exit is a failure;
//!   [`cansend`], [`canplayer`], [`ip`], [`tc`] on top of it; [`wait_until`] polls.
//! * [`Spawned`] — a long-running child (the gateway, `candump`, `canplayer`) whose stdout and
//!   stderr are collected in the background, stopped with SIGTERM then SIGKILL.
//! * [`Candump`] — `candump -L` started and *proven listening* (a sync frame round trip)
//!   before the test sends anything; [`Candump::stop`] returns the parsed records, e.g. from
//!   the line `(1765605220.123456) vcan0 123#DEADBEEF`.
//! * [`LinkDownGuard`], [`TxQueuePlug`] — fault injection (`ip link set ... down`, a `plug`
//!   qdisc that holds every frame so the TX queue really fills) that always undoes itself,
//!   even when the test fails half way.
//! * [`Gateway`] — `tldv run` with its config in a temporary directory, started and proven
//!   sending (its first `TLDV_Velocity` frame seen on the bus); [`Spawned::terminate`] stops
//!   it with SIGTERM and measures how long it took to exit.
//! * [`Candump::stop_log`], [`tldv_dump_json`], [`cantools_decode`] — a capture as a candump
//!   log, decoded by `tldv dump --json` and by cantools (`tests/dbc_cantools.py` with the
//!   `.venv` of `tools/ensure-venv`, when present).
//!
//! Adding an end-to-end test is then a few lines, e.g.:
//!
//! ```ignore
//! let _s = serial();
//! let dump = Candump::start(VCAN0, &[]);
//! let gw = Spawned::start(Command::new(tldv_bin()).args(["run", "--output", VCAN0]));
//! std::thread::sleep(Duration::from_secs(2));
//! let (gw_out, recs) = (gw.stop(), dump.stop());
//! ```

// Not every helper is used by every test; they are kept for tests to come.
#![allow(dead_code)]

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use socketcan::dump::CanDumpRecord;
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Id, Socket, SocketOptions, StandardId};

/// The gateway's output bus.
pub const VCAN0: &str = "vcan0";
/// The sensor-side bus (CAN input from the laser head).
pub const VCAN1: &str = "vcan1";

/// CAN ID of the frames [`Candump::start`] uses to prove candump is listening; tests must not
/// use it for anything else.
pub const SYNC_ID: u16 = 0x7FF;

static SERIAL: Mutex<()> = Mutex::new(());

/// Serialises the tests of this binary; hold the guard for the whole test. A test that failed
/// (poisoned the lock) does not take the others down with it.
pub fn serial() -> MutexGuard<'static, ()> {
    lock(&SERIAL)
}

/// Path of the `tldv` binary cargo built for these tests.
pub fn tldv_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_tldv"))
}

/// Panics with an actionable message unless `iface` exists and is a CAN interface
/// (`/sys/class/net/<iface>/type` is 280, `ARPHRD_CAN`).
pub fn require_vcan(iface: &str) {
    let ty = std::fs::read_to_string(format!("/sys/class/net/{iface}/type")).unwrap_or_else(|e| {
        panic!(
            "{iface} is not there ({e}). These tests need real vcan: run them with `tools/test` \
             (which uses the host's vcan or boots tools/vcan-vm), or create it: \
             `modprobe vcan && ip link add dev {iface} type vcan && ip link set {iface} up`"
        )
    });
    assert_eq!(
        ty.trim(),
        "280",
        "{iface} exists but is not a CAN interface (type {ty})"
    );
}

/// Opens a raw CAN socket on `iface` (checked with [`require_vcan`] first).
pub fn open(iface: &str) -> CanSocket {
    require_vcan(iface);
    CanSocket::open(iface).unwrap_or_else(|e| panic!("cannot open a CAN socket on {iface}: {e}"))
}

/// Opens a raw CAN socket on `iface` that only receives the standard ID `id`.
pub fn open_filtered(iface: &str, id: u16) -> CanSocket {
    let s = open(iface);
    s.set_filters(&[(u32::from(id), 0x7FF | libc::CAN_EFF_FLAG)])
        .unwrap_or_else(|e| panic!("cannot set a filter for {id:#x} on {iface}: {e}"));
    s
}

/// A classic data frame with a standard ID.
pub fn frame(id: u16, data: &[u8]) -> CanFrame {
    let sid = StandardId::new(id).unwrap_or_else(|| panic!("{id:#x} is not an 11-bit CAN ID"));
    CanFrame::new(sid, data)
        .unwrap_or_else(|| panic!("{} data bytes do not fit a frame", data.len()))
}

/// The raw numeric value of a frame's ID (standard or extended).
pub fn raw_id(f: &impl EmbeddedFrame) -> u32 {
    match f.id() {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    }
}

/// Reads frames from `sock` until one satisfies `pred`; `None` when `timeout` passes first.
/// Read errors other than the timeout fail the test.
pub fn recv_matching(
    sock: &CanSocket,
    timeout: Duration,
    pred: impl Fn(&CanFrame) -> bool,
) -> Option<CanFrame> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.checked_duration_since(Instant::now())?;
        match sock.read_frame_timeout(left) {
            Ok(f) if pred(&f) => return Some(f),
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return None,
            Err(e) => panic!("reading a CAN frame failed: {e}"),
        }
    }
}

/// Polls `cond` every 5 ms until it holds (`true`) or `timeout` passes (`false`). The caller
/// asserts on what it waited for, so a timeout fails with the caller's own message.
pub fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if cond() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Runs `cmd` to completion within `timeout`; panics (naming the command) if it can't start,
/// times out, or exits non-zero. Returns its stdout.
pub fn run(cmd: &mut Command, timeout: Duration) -> String {
    let what = format!("{cmd:?}");
    let out = Spawned::start(cmd).wait(timeout);
    assert!(
        out.status.success(),
        "{what} failed with {}:\nstdout: {}\nstderr: {}",
        out.status,
        out.stdout,
        out.stderr
    );
    out.stdout
}

/// Runs `ip ARGS...` (iproute2) with a 10 s timeout.
pub fn ip(args: &[&str]) -> String {
    run(Command::new("ip").args(args), Duration::from_secs(10))
}

/// Runs `tc ARGS...` (iproute2) with a 10 s timeout.
pub fn tc(args: &[&str]) -> String {
    run(Command::new("tc").args(args), Duration::from_secs(10))
}

/// Runs can-utils' `canplayer -I LOG MAP...` (e.g. map `vcan0=vcan1`: frames logged on vcan1
/// are sent on vcan0) to completion, with a timeout. `extra` takes options such as `-t`
/// (ignore timestamps) before the map.
pub fn canplayer(log: &Path, extra: &[&str], maps: &[&str], timeout: Duration) {
    run(
        Command::new("canplayer")
            .arg("-I")
            .arg(log)
            .args(extra)
            .args(maps),
        timeout,
    );
}

/// Runs can-utils' `cansend IFACE FRAME` (e.g. `123#DEADBEEF`) with a 10 s timeout.
pub fn cansend(iface: &str, frame: &str) {
    run(
        Command::new("cansend").args([iface, frame]),
        Duration::from_secs(10),
    );
}

/// What a finished [`Spawned`] process left behind.
#[derive(Debug)]
pub struct Finished {
    /// How it ended (a signal when [`Spawned::stop`] had to stop it).
    pub status: ExitStatus,
    /// Everything it wrote to stdout.
    pub stdout: String,
    /// Everything it wrote to stderr.
    pub stderr: String,
}

/// A child process with stdin closed and stdout/stderr drained by background threads into
/// shared buffers (so it never blocks on a full pipe, and a test can watch its output live).
#[derive(Debug)]
pub struct Spawned {
    child: Child,
    what: String,
    stdout: Captured,
    stderr: Captured,
}

/// Output captured from one pipe of a [`Spawned`] process, growing while it runs.
#[derive(Debug)]
struct Captured {
    text: Arc<Mutex<String>>,
    thread: Option<JoinHandle<()>>,
}

impl Captured {
    fn new(pipe: Option<impl Read + Send + 'static>) -> Captured {
        let text = Arc::new(Mutex::new(String::new()));
        let sink = Arc::clone(&text);
        let thread = pipe.map(|mut r| {
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                // A read error just ends the capture; what was read so far is kept.
                while let Ok(n @ 1..) = r.read(&mut buf) {
                    lock(&sink).push_str(&String::from_utf8_lossy(&buf[..n]));
                }
            })
        });
        Captured { text, thread }
    }

    fn so_far(&self) -> String {
        lock(&self.text).clone()
    }

    fn finish(&mut self) -> String {
        if let Some(t) = self.thread.take() {
            let _joined = t.join();
        }
        self.so_far()
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Spawned {
    /// Starts `cmd`; panics naming the program if it can't be started.
    pub fn start(cmd: &mut Command) -> Spawned {
        let what = format!("{cmd:?}");
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {what}: {e} (is it installed and on PATH?)"));
        let stdout = Captured::new(child.stdout.take());
        let stderr = Captured::new(child.stderr.take());
        Spawned {
            child,
            what,
            stdout,
            stderr,
        }
    }

    /// Process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// `true` while the process has not exited.
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// What the process has written to stdout so far.
    pub fn stdout_so_far(&self) -> String {
        self.stdout.so_far()
    }

    /// What the process has written to stderr so far.
    pub fn stderr_so_far(&self) -> String {
        self.stderr.so_far()
    }

    /// Waits for the process to exit on its own; after `timeout` it is stopped (see
    /// [`Spawned::stop`]) and the test fails.
    pub fn wait(mut self, timeout: Duration) -> Finished {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            match self.child.try_wait() {
                Ok(Some(_)) => return self.collect(),
                Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) => panic!("waiting for {} failed: {e}", self.what),
            }
        }
        let what = self.what.clone();
        let f = self.stop();
        panic!(
            "{what} did not finish within {timeout:?}; it wrote:\n{}\n{}",
            f.stdout, f.stderr
        );
    }

    /// Sends SIGTERM and waits for the process to exit on its own; returns what it left and
    /// how long it took. Fails the test (after SIGKILL) if it has not exited after `limit`
    /// × 5, so a slow exit is measured rather than hidden.
    pub fn terminate(mut self, limit: Duration) -> (Finished, Duration) {
        let t0 = Instant::now();
        let _sent = Command::new("kill")
            .args(["-TERM", &self.id().to_string()])
            .status();
        while self.is_running() && t0.elapsed() < limit * 5 {
            std::thread::sleep(Duration::from_millis(2));
        }
        let took = t0.elapsed();
        if self.is_running() {
            let what = self.what.clone();
            let f = self.stop();
            panic!("{what} ignored SIGTERM for {took:?}: {f:?}");
        }
        (self.collect(), took)
    }

    /// Stops the process: SIGTERM (so it can flush its output), then SIGKILL if it is still
    /// running after 2 s. Returns what it wrote.
    pub fn stop(mut self) -> Finished {
        if self.is_running() {
            // `kill(1)` rather than libc::kill: the crate forbids unsafe code.
            let _sent = Command::new("kill")
                .args(["-TERM", &self.id().to_string()])
                .status();
            let deadline = Instant::now() + Duration::from_secs(2);
            while self.is_running() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
            if self.is_running() {
                let _killed = self.child.kill();
            }
        }
        self.collect()
    }

    fn collect(&mut self) -> Finished {
        let status = self
            .child
            .wait()
            .unwrap_or_else(|e| panic!("waiting for {} failed: {e}", self.what));
        Finished {
            status,
            stdout: self.stdout.finish(),
            stderr: self.stderr.finish(),
        }
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        // A test that panicked while holding a Spawned must not leave the process behind.
        if matches!(self.child.try_wait(), Ok(None)) {
            let _killed = self.child.kill();
            let _reaped = self.child.wait();
        }
    }
}

/// `candump -L IFACE[,filters]` running in the background, known to be listening.
#[derive(Debug)]
pub struct Candump {
    proc: Spawned,
}

impl Candump {
    /// Starts `candump -L <iface> EXTRA...` and sends [`SYNC_ID`] frames on `iface` until one
    /// shows up in its output, so no frame the test sends afterwards can be missed. Panics if
    /// that takes more than 5 s.
    pub fn start(iface: &str, extra: &[&str]) -> Candump {
        let tx = open(iface);
        // stdbuf: candump's stdout is a pipe here; make sure lines arrive as they are printed.
        let mut proc = Spawned::start(
            Command::new("stdbuf")
                .args(["-oL", "candump", "-L", iface])
                .args(extra),
        );
        let sync = frame(SYNC_ID, b"SYNC");
        let marker = format!(" {iface} {SYNC_ID:03X}#");
        let deadline = Instant::now() + Duration::from_secs(5);
        while !proc.stdout_so_far().contains(&marker) {
            assert!(proc.is_running(), "candump exited early: {:?}", proc.stop());
            assert!(
                Instant::now() < deadline,
                "candump on {iface} did not start listening in 5 s"
            );
            tx.write_frame(&sync)
                .unwrap_or_else(|e| panic!("sending the sync frame failed: {e}"));
            std::thread::sleep(Duration::from_millis(20));
        }
        Candump { proc }
    }

    /// The records printed so far (sync frames left out).
    pub fn records_so_far(&self) -> Vec<CanDumpRecord> {
        without_sync(parse_candump(&self.proc.stdout_so_far()))
    }

    /// Stops candump and returns the records it printed, without the sync frames, in order.
    pub fn stop(self) -> Vec<CanDumpRecord> {
        without_sync(parse_candump(&self.proc.stop().stdout))
    }

    /// Stops candump and returns its output as a `candump -L` log text (complete lines, sync
    /// frames left out), ready for `tldv dump --log`, cantools or canplayer.
    pub fn stop_log(self) -> String {
        let out = self.proc.stop().stdout;
        let complete = &out[..out.rfind('\n').map_or(0, |i| i + 1)];
        let sync = format!("{SYNC_ID:03X}#");
        complete
            .lines()
            .filter(|l| {
                l.split_whitespace()
                    .nth(2)
                    .is_none_or(|f| !f.starts_with(&sync))
            })
            .flat_map(|l| [l, "\n"])
            .collect()
    }
}

/// Path of the `tldv-replay` binary cargo built for these tests.
pub fn replay_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_tldv-replay"))
}

/// A UDP port on 127.0.0.1 that was free a moment ago (bound, then released).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("cannot find a free UDP port: {e}"))
}

/// `tldv dump --json --log LOG`: one JSON object per frame.
pub fn tldv_dump_json(log: &Path) -> Vec<serde_json::Value> {
    let out = run(
        Command::new(tldv_bin())
            .args(["dump", "--json", "--log"])
            .arg(log),
        Duration::from_secs(60),
    );
    out.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("tldv dump line {l:?}: {e}")))
        .collect()
}

/// The Python with cantools made by `tools/ensure-venv` (`.venv/bin/python`), if present.
pub fn cantools_python() -> Option<std::path::PathBuf> {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    py.exists().then_some(py)
}

/// cantools' decode of a candump log (`tests/dbc_cantools.py decode`), one JSON object per
/// frame (`{"id", "extended", "signals"}`); `None` when there is no venv with cantools.
pub fn cantools_decode(log: &Path) -> Option<Vec<serde_json::Value>> {
    let py = cantools_python()?;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = run(
        Command::new(py)
            .arg("-B") // the tree is read-only in the VM: no __pycache__
            .arg(root.join("tests/dbc_cantools.py"))
            .arg("decode")
            .arg(root.join("dbc/tldv.dbc"))
            .arg(log),
        Duration::from_secs(120),
    );
    Some(
        out.lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("cantools line {l:?}: {e}")))
            .collect(),
    )
}

fn without_sync(recs: Vec<CanDumpRecord>) -> Vec<CanDumpRecord> {
    recs.into_iter()
        .filter(|r| raw_id(&r.frame) != u32::from(SYNC_ID))
        .collect()
}

/// Parses `candump -L` output (one `(secs.micros) iface ID#DATA` per line) with the socketcan
/// crate's reader, an implementation independent of ours. Unparsable output fails the test.
/// Only complete lines are read (a line still being written is left for the next call).
pub fn parse_candump(text: &str) -> Vec<CanDumpRecord> {
    let complete = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    socketcan::dump::Reader::from_reader(complete.as_bytes())
        .map(|r| r.unwrap_or_else(|e| panic!("unparsable candump output ({e}):\n{text}")))
        .collect()
}

/// Runs a closure when dropped — to undo a change to the shared interfaces even when the test
/// fails half way.
pub struct OnDrop<F: FnMut()>(F);

impl<F: FnMut()> OnDrop<F> {
    /// Arms the guard.
    pub fn new(undo: F) -> OnDrop<F> {
        OnDrop(undo)
    }
}

impl<F: FnMut()> Drop for OnDrop<F> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            // Already failing: a second panic escaping a destructor would abort the whole
            // test binary, so report an undo failure instead of raising it.
            let undo = std::panic::AssertUnwindSafe(|| (self.0)());
            if std::panic::catch_unwind(undo).is_err() {
                eprintln!("(undoing a test's change to the interfaces failed as well)");
            }
        } else {
            (self.0)();
        }
    }
}

/// Sets an interface down; dropping the guard sets it up again (also when the test fails).
#[derive(Debug)]
pub struct LinkDownGuard {
    iface: String,
}

impl LinkDownGuard {
    /// `ip link set IFACE down`.
    pub fn down(iface: &str) -> LinkDownGuard {
        ip(&["link", "set", iface, "down"]);
        LinkDownGuard {
            iface: iface.to_owned(),
        }
    }

    /// `ip link set IFACE up` now, consuming the guard.
    pub fn up(self) {
        // Drop does it.
    }
}

impl Drop for LinkDownGuard {
    fn drop(&mut self) {
        let ok = Command::new("ip")
            .args(["link", "set", &self.iface, "up"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if !ok && !std::thread::panicking() {
            panic!("could not set {} up again", self.iface);
        }
    }
}

/// A `plug` qdisc on an interface's root: frames written to the interface are held in a queue
/// of `limit` frames instead of being sent; once it is full, writes fail with `ENOBUFS` — the
/// "TX queue full" of a real CAN controller, which plain vcan never shows (it has no queue).
/// Dropping the guard releases the held frames and removes the qdisc.
#[derive(Debug)]
pub struct TxQueuePlug {
    iface: String,
}

/// Bytes one classic CAN frame takes in a qdisc's backlog (`sizeof(struct can_frame)`).
pub const CAN_FRAME_BYTES: usize = 16;

impl TxQueuePlug {
    /// `tc qdisc add dev IFACE root plug limit <limit_frames × 16 bytes>` (the qdisc starts
    /// plugged, i.e. holding).
    pub fn hold(iface: &str, limit_frames: usize) -> TxQueuePlug {
        let limit = (limit_frames * CAN_FRAME_BYTES).to_string();
        tc(&[
            "qdisc", "add", "dev", iface, "root", "plug", "limit", &limit,
        ]);
        TxQueuePlug {
            iface: iface.to_owned(),
        }
    }

    /// Lets the held frames (and every later one) through.
    pub fn release(&self) {
        tc(&[
            "qdisc",
            "change",
            "dev",
            &self.iface,
            "root",
            "plug",
            "release_indefinite",
        ]);
    }
}

impl Drop for TxQueuePlug {
    fn drop(&mut self) {
        let ok = Command::new("tc")
            .args(["qdisc", "del", "dev", &self.iface, "root"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if !ok && !std::thread::panicking() {
            panic!("could not remove the plug qdisc from {}", self.iface);
        }
    }
}

/// A `tldv run` process with its config in a temporary directory (also the place for the
/// test's other files).
#[derive(Debug)]
pub struct Gateway {
    /// The running gateway.
    pub proc: Spawned,
    /// Holds `gateway.toml`; tests put their scenario, logs and truth here too.
    pub dir: tempfile::TempDir,
}

/// The gateway's first `TLDV_Velocity` frame (0x300) shows it is up and sending.
pub const VELOCITY_ID: u16 = 0x300;

impl Gateway {
    /// Writes `config` to `<dir>/gateway.toml` and starts `tldv run --config it ARGS...`
    /// (ARGS may name files in `dir` with `{dir}`). With `ready_on`, waits (10 s at most)
    /// until a velocity frame appears on that interface.
    pub fn start(
        dir: tempfile::TempDir,
        config: &str,
        args: &[&str],
        ready_on: Option<&str>,
    ) -> Gateway {
        let cfg = dir.path().join("gateway.toml");
        std::fs::write(&cfg, config).unwrap_or_else(|e| panic!("writing {}: {e}", cfg.display()));
        let d = dir.path().display().to_string();
        let args: Vec<String> = args.iter().map(|a| a.replace("{dir}", &d)).collect();
        let ready = ready_on.map(|i| open_filtered(i, VELOCITY_ID));
        let mut proc = Spawned::start(
            Command::new(tldv_bin())
                .arg("run")
                .arg("--config")
                .arg(&cfg)
                .args(&args),
        );
        if let Some(sock) = ready {
            let seen = recv_matching(&sock, Duration::from_secs(10), |_| true).is_some();
            assert!(
                seen && proc.is_running(),
                "the gateway sent nothing in 10 s: {:?}",
                proc.stop()
            );
        }
        Gateway { proc, dir }
    }

    /// A path inside the gateway's temporary directory.
    pub fn path(&self, name: &str) -> std::path::PathBuf {
        self.dir.path().join(name)
    }
}
