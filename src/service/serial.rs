//! The `serial:DEVICE?baud=N` input: Doppler lines from an LDV signal processor's serial
//! port (the line format is [`crate::head::serial`]'s).
//!
//! A thread of its own opens the device, sets it raw (8N1, no flow control, no echo) at the
//! line speed, and reads it with a 200 ms read timeout, so it sees a stop, and a cable pulled
//! out, within that time. A device that is missing, or that disappears (its node removed, a
//! read error such as `EIO` on a hang-up), is reopened every 200 ms, warned once per outage;
//! reading resumes with the next whole line once it is back. Lines go to the input task, which
//! makes each a Doppler record for the pipeline; garbage lines are malformed inputs
//! (`TLDV_Quality.MalformedInputs`), never a stop.

use super::raw::Sink;
use crate::gateway::pipeline::Pipeline;
use crate::head::serial::{Line, LineParser};
use std::io::Read;
use std::path::PathBuf;
use std::time::Duration;
use tokio::sync::mpsc;

/// How often a missing device is retried.
const RETRY: Duration = Duration::from_millis(200);
/// Longest line kept (longer ones are garbage).
const MAX_LINE: usize = 4096;

/// A serial port input.
pub(crate) struct SerialInput {
    path: PathBuf,
    baud: u32,
    beams: usize,
}

/// What [`read_port`] passes on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortEvent {
    /// One line, without its `\n`.
    Line(Vec<u8>),
    /// An outage or its end, for the log.
    Note(String),
    /// A read timed out (every 200 ms without data): a chance to stop.
    Idle,
}

impl SerialInput {
    /// The port at `path`, `baud` bits per second, lines of `beams` frequencies.
    pub(crate) fn new(path: PathBuf, baud: u32, beams: usize) -> Self {
        SerialInput { path, baud, beams }
    }

    fn what(&self) -> String {
        format!("serial:{}", self.path.display())
    }

    /// Run until the service stops; `Err` when the reading thread cannot be started.
    pub(crate) async fn run(self, mut pipeline: Pipeline, tx: Sink) -> std::io::Result<()> {
        let what = self.what();
        let (ltx, mut lines) = mpsc::channel::<PortEvent>(256);
        let (path, baud) = (self.path.clone(), self.baud);
        let spawned = std::thread::Builder::new()
            .name("tldv-serial".into())
            .spawn(move || {
                read_port(&path, baud, |ev| match ev {
                    PortEvent::Idle => !ltx.is_closed(),
                    ev => ltx.blocking_send(ev).is_ok(),
                })
            });
        spawned?;
        tracing::info!("reading Doppler lines from {what} at {} baud", self.baud);
        let mut parser = LineParser::new(self.beams);
        let mut rec = Vec::new();
        while let Some(got) = lines.recv().await {
            let line = match got {
                PortEvent::Line(l) => l,
                PortEvent::Note(n) => {
                    tracing::warn!("{what}: {n}");
                    continue;
                }
                PortEvent::Idle => continue,
            };
            let ev = match parser.parse(&line) {
                Ok(Line::Skip) => continue,
                Ok(Line::Row { t_s, freqs_hz }) => {
                    let made = parser.record(t_s, &freqs_hz, &mut rec);
                    if let (Ok(()), Some(r)) = (&made, &tx.recorder) {
                        r.record(&rec);
                    }
                    made.map_err(crate::gateway::pipeline::PipelineError::from)
                        .and_then(|()| pipeline.process(&rec))
                        .map_err(|e| {
                            super::raw::SourceFault::new(
                                format!("{what}: line {}", parser.lines),
                                e,
                            )
                        })
                }
                Err(why) => Err(super::raw::SourceFault {
                    at: format!("{what}: garbage {why}"),
                    source: None,
                }),
            };
            if tx.tx.send(ev).await.is_err() {
                return Ok(());
            }
        }
        Ok(())
    }
}

/// Open `path` raw at `baud` with a 200 ms read timeout.
fn open(path: &std::path::Path, baud: u32) -> std::io::Result<std::fs::File> {
    use nix::sys::termios::{self, SetArg, SpecialCharacterIndices as Cc};
    let f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    let mut t = termios::tcgetattr(&f).map_err(std::io::Error::from)?;
    termios::cfmakeraw(&mut t);
    t.control_flags |= termios::ControlFlags::CLOCAL | termios::ControlFlags::CREAD;
    t.control_chars[Cc::VMIN as usize] = 0;
    t.control_chars[Cc::VTIME as usize] = 2;
    termios::cfsetspeed(&mut t, baud_rate(baud)).map_err(std::io::Error::from)?;
    termios::tcsetattr(&f, SetArg::TCSANOW, &t).map_err(std::io::Error::from)?;
    Ok(f)
}

/// The termios speed of one of [`crate::app::config::BAUD_RATES`].
fn baud_rate(baud: u32) -> nix::sys::termios::BaudRate {
    use nix::sys::termios::BaudRate as B;
    match baud {
        1200 => B::B1200,
        2400 => B::B2400,
        4800 => B::B4800,
        9600 => B::B9600,
        19_200 => B::B19200,
        38_400 => B::B38400,
        57_600 => B::B57600,
        230_400 => B::B230400,
        460_800 => B::B460800,
        500_000 => B::B500000,
        576_000 => B::B576000,
        921_600 => B::B921600,
        1_000_000 => B::B1000000,
        1_152_000 => B::B1152000,
        1_500_000 => B::B1500000,
        2_000_000 => B::B2000000,
        2_500_000 => B::B2500000,
        3_000_000 => B::B3000000,
        3_500_000 => B::B3500000,
        4_000_000 => B::B4000000,
        _ => B::B115200,
    }
}

/// Read the port at `path` (`baud` bits per second) line by line until `sink` returns false:
/// open it (retrying every 200 ms while it is missing), hand each line to `sink`, and reopen
/// it after an unplug (its node gone, a read error). Blocking: run it on a thread of its own.
pub fn read_port(path: &std::path::Path, baud: u32, mut sink: impl FnMut(PortEvent) -> bool) {
    let mut outage = false;
    let mut buf = [0u8; 4096];
    let mut line = Vec::with_capacity(256);
    loop {
        let mut f = match open(path, baud) {
            Ok(f) => f,
            Err(e) => {
                if !outage {
                    outage = true;
                    let n = format!("cannot open ({e}); retrying every 200 ms");
                    if !sink(PortEvent::Note(n)) {
                        return;
                    }
                }
                if !sink(PortEvent::Idle) {
                    return;
                }
                std::thread::sleep(RETRY);
                continue;
            }
        };
        if outage && !sink(PortEvent::Note("open again; reading resumes".into())) {
            return;
        }
        outage = false;
        // A line cut by the unplug is not completed by the next connection's bytes.
        line.clear();
        let mut discard = false;
        loop {
            match f.read(&mut buf) {
                Ok(0) => {
                    // The read timed out (VMIN = 0): see whether the device is still there.
                    if !sink(PortEvent::Idle) {
                        return;
                    }
                    if !path.exists() {
                        break;
                    }
                }
                Ok(n) => {
                    for &b in &buf[..n] {
                        if b == b'\n' {
                            if !discard && !sink(PortEvent::Line(std::mem::take(&mut line))) {
                                return;
                            }
                            line.clear();
                            discard = false;
                        } else if line.len() < MAX_LINE {
                            line.push(b);
                        } else if !discard {
                            discard = true;
                            let n = format!("a line longer than {MAX_LINE} bytes: dropped");
                            if !sink(PortEvent::Line(n.into_bytes())) {
                                return;
                            }
                        }
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    let n = format!("read failed ({e}): unplugged? reopening");
                    if !sink(PortEvent::Note(n)) {
                        return;
                    }
                    outage = true;
                    break;
                }
            }
        }
        if !outage {
            outage = true;
            if !sink(PortEvent::Note("device gone: unplugged? reopening".into())) {
                return;
            }
        }
        std::thread::sleep(RETRY);
    }
}
