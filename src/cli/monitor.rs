//! `tldv monitor [IFACE | -] [--dbc F]` and `tldv monitor --head SRC`: live terminal views
//! (see `crate::tools::monitor`).
//!
//! Threads: a reader thread decodes every frame (or keeps the newest head record) into shared
//! state as fast as it arrives; the main thread redraws from that state at most 20 times a
//! second and reads keys. Keys come from the terminal, not from stdin: with `-` stdin is the
//! log, so crossterm reads `/dev/tty`.
//!
//! Without a terminal (stdout not a terminal, or no `/dev/tty`, e.g. `tldv monitor - < log` in
//! CI) the view is printed as plain text instead: for `-` and `--head file:`/`sim:` once, when
//! the input ends (read as fast as it comes, no pacing), exit status 0; for a live interface
//! or `--head udp://` every second until interrupted.
//!
//! With a terminal, `-` and the finite head sources quit at the end of the input (the final
//! table is printed after the terminal is restored), or on `q` / Ctrl-C before that.

use super::see_input::load_db;
use crate::bus::candump::{CandumpReader, IfaceName, LogRecord};
use crate::bus::Timestamp;
use crate::head::protocol::recording::RecordingReader;
use crate::tools::monitor::head::{HeadAnalyser, HeadSource, HeadView};
use crate::tools::monitor::{view, MonitorState};
use anyhow::Context;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Flags of this subcommand.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// CAN interface (e.g. vcan0), or `-` for `candump -L` lines on stdin.
    #[arg(value_name = "IFACE|-", required_unless_present = "head")]
    source: Option<String>,
    /// DBC file (default: the DBC built into tldv, `dbc/tldv.dbc`).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// Show the laser head instead: sim:NAME, file:REC, udp://HOST:PORT, wav:PATH,
    /// sigmf:PATH, serial:DEVICE?baud=N, or (with a raw --config) tcp://HOST:PORT.
    #[arg(long, value_name = "SRC", conflicts_with = "source")]
    head: Option<String>,
    /// With --head: the config whose [geometry], [dsp] n and [input.raw] shape the source
    /// (default: the embedded one).
    #[arg(long, value_name = "FILE", requires = "head")]
    config: Option<PathBuf>,
    /// Width of the plain-text output when there is no terminal.
    #[arg(long, value_name = "COLUMNS", default_value_t = 160)]
    width: u16,
}

/// Minimum time between two redraws (20 Hz).
const FRAME: Duration = Duration::from_millis(50);

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic in the reader leaves plain data behind: still fine to show.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn interactive() -> bool {
    std::io::stdout().is_terminal() && std::fs::File::open("/dev/tty").is_ok()
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(h) = &args.head {
        let mut src = HeadSource::parse(h)?;
        let mut config = match &args.config {
            Some(p) => crate::app::config::Config::load(p)?,
            None => crate::app::config::Config::embedded_default()?,
        };
        if config.input.format == crate::app::config::InputFormat::Raw {
            // A raw config reads file: and udp:// as raw samples too.
            src = HeadSource::Input(
                crate::app::config::InputSource::parse(h).map_err(anyhow::Error::msg)?,
            );
        }
        if let HeadSource::Input(i) = &src {
            config.input.source = i.clone();
            config.validate()?;
            // Opened here so a bad header is an error before the screen starts.
            crate::service::input::open_blocks(&config)?;
        }
        return run_head(src, h, args.width, config);
    }
    let source = args.source.clone().unwrap_or_else(|| "-".into());
    let state = Arc::new(Mutex::new(MonitorState::new(load_db(args.dbc.as_deref())?)));
    let from_stdin = source == "-";
    let shared = Arc::clone(&state);
    if from_stdin {
        std::thread::spawn(move || read_stdin(&shared));
    } else {
        let name =
            IfaceName::new(&source).with_context(|| format!("bad interface name {source:?}"))?;
        std::thread::spawn(move || read_iface(name, &shared));
    }
    let label = if from_stdin {
        "stdin".to_string()
    } else {
        source.clone()
    };
    let now = |st: &MonitorState| {
        if from_stdin {
            st.newest
        } else {
            Timestamp::now()
        }
    };
    if !interactive() {
        return headless(&state, from_stdin, |st| {
            view::snapshot_text(st, now(st), &label, args.width)
        });
    }
    let ended = tui(|f| {
        let st = lock(&state);
        view::render(f, f.area(), &st, now(&st), &label);
        st.eof
    })?;
    if ended {
        let st = lock(&state);
        out!("{}", view::snapshot_text(&st, now(&st), &label, args.width));
    }
    Ok(())
}

/// Plain-text output: once at the end of a finite input, else every second.
fn headless<T: HasEof>(
    state: &Mutex<T>,
    finite: bool,
    mut text: impl FnMut(&mut T) -> String,
) -> anyhow::Result<()> {
    let mut out = std::io::stdout();
    loop {
        std::thread::sleep(if finite {
            FRAME
        } else {
            Duration::from_secs(1)
        });
        let mut st = lock(state);
        if finite && !st.eof() {
            continue;
        }
        out.write_all(text(&mut st).as_bytes())?;
        out.flush()?;
        if finite {
            return Ok(());
        }
    }
}

/// Things whose input can end.
trait HasEof {
    fn eof(&self) -> bool;
}
impl HasEof for MonitorState {
    fn eof(&self) -> bool {
        self.eof
    }
}
impl HasEof for HeadView {
    fn eof(&self) -> bool {
        self.eof
    }
}

/// The interactive loop: draw (≤ 20 Hz) until `q`, Ctrl-C or `draw` says the input ended.
/// Returns whether the input ended. The terminal is restored on every way out.
fn tui(mut draw: impl FnMut(&mut ratatui::Frame<'_>) -> bool) -> anyhow::Result<bool> {
    let mut term = ratatui::try_init().context("cannot set up the terminal")?;
    let result = (|| -> anyhow::Result<bool> {
        loop {
            let started = Instant::now();
            let mut ended = false;
            term.draw(|f| ended = draw(f))?;
            if ended {
                return Ok(true);
            }
            while let Some(left) = FRAME.checked_sub(started.elapsed()) {
                if !event::poll(left)? {
                    break;
                }
                if let Event::Key(k) = event::read()? {
                    let ctrl_c =
                        k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                    if k.kind == KeyEventKind::Press && (k.code == KeyCode::Char('q') || ctrl_c) {
                        return Ok(false);
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result
}

fn read_stdin(state: &Mutex<MonitorState>) {
    let stdin = std::io::stdin();
    for item in CandumpReader::new(stdin.lock()) {
        let mut st = lock(state);
        match item {
            Ok(rec) => st.process(&rec),
            Err(e @ crate::bus::BusError::Parse { .. }) => st.bad_line(e.to_string()),
            Err(e) => {
                st.bad_line(e.to_string());
                break;
            }
        }
    }
    lock(state).eof = true;
}

fn read_iface(name: IfaceName, state: &Mutex<MonitorState>) {
    let run = || -> anyhow::Result<()> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        rt.block_on(async {
            let mut src = crate::bus::socketcan::SocketCanSource::open(name.as_str())?;
            loop {
                match src.recv().await {
                    Ok((frame, t)) => lock(state).process(&LogRecord {
                        t,
                        iface: name,
                        frame,
                    }),
                    Err(e @ crate::bus::BusError::ErrorFrame(_)) => {
                        lock(state).bad_line(e.to_string())
                    }
                    Err(e) => return Err(anyhow::Error::from(e)),
                }
            }
        })
    };
    if let Err(e) = run() {
        let mut st = lock(state);
        st.bad_line(format!("{e:#}"));
        st.eof = true;
    }
}

/// Newest head record and the view made from it.
struct HeadShared {
    latest: Option<Vec<u8>>,
    view: HeadView,
}

impl HasEof for HeadShared {
    fn eof(&self) -> bool {
        self.view.eof
    }
}

fn run_head(
    src: HeadSource,
    label: &str,
    width: u16,
    config: crate::app::config::Config,
) -> anyhow::Result<()> {
    let shared = Arc::new(Mutex::new(HeadShared {
        latest: None,
        view: HeadView::default(),
    }));
    let paced = interactive();
    let finite = match &src {
        HeadSource::Udp(_) => false,
        // A raw TCP stream is one connection: it ends when the sender closes it.
        HeadSource::Input(i) => matches!(
            i,
            crate::app::config::InputSource::Wav(_)
                | crate::app::config::InputSource::Sigmf(_)
                | crate::app::config::InputSource::File(_)
                | crate::app::config::InputSource::Tcp(_)
        ),
        _ => true,
    };
    let reader = Arc::clone(&shared);
    std::thread::spawn(move || {
        let r = read_head(&src, paced, &reader, &config);
        let mut st = lock(&reader);
        if let Err(e) = r {
            st.view.bad += 1;
            eprintln!("tldv monitor: {e:#}");
        }
        st.view.eof = true;
    });
    let mut analyser = HeadAnalyser::new();
    let mut refresh = move |st: &mut HeadShared| {
        if let Some(bytes) = st.latest.take() {
            let records = st.view.records;
            analyser.update(&mut st.view, &bytes);
            st.view.records = records;
        }
    };
    let height = 3 * 10 + 1;
    if !paced {
        return headless(&shared, finite, |st| {
            refresh(st);
            head_text(&st.view, label, width, height)
        });
    }
    let ended = tui(|f| {
        let mut st = lock(&shared);
        refresh(&mut st);
        crate::tools::monitor::head::render(f, f.area(), &st.view, label);
        st.view.eof
    })?;
    if ended {
        let st = lock(&shared);
        out!("{}", head_text(&st.view, label, width, height));
    }
    Ok(())
}

fn head_text(v: &HeadView, label: &str, width: u16, height: u16) -> String {
    // TestBackend cannot fail (its error type is `Infallible`).
    let Ok(mut term) = ratatui::Terminal::new(ratatui::backend::TestBackend::new(width, height));
    if term
        .draw(|f| crate::tools::monitor::head::render(f, f.area(), v, label))
        .is_err()
    {
        return String::new();
    }
    let mut s = view::buffer_text(term.backend().buffer()).join("\n");
    s.push('\n');
    s
}

/// Counts one record and keeps it for the next screen. Every record is checked here (the
/// screen analyses only the newest one, so a bad record between two screens would otherwise
/// go uncounted): one that does not decode (CRC, lengths, values) counts as bad and is not
/// shown.
fn put(shared: &Mutex<HeadShared>, bytes: &[u8]) {
    let ok = crate::head::protocol::decode(bytes).is_ok();
    let mut st = lock(shared);
    st.view.records += 1;
    if ok {
        st.latest = Some(bytes.to_vec());
    } else {
        st.view.bad += 1;
    }
}

/// Feed head records into `shared` until the source ends; `paced`: at the head's rate.
fn read_head(
    src: &HeadSource,
    paced: bool,
    shared: &Mutex<HeadShared>,
    config: &crate::app::config::Config,
) -> anyhow::Result<()> {
    match src {
        HeadSource::Input(input) => read_other_head(input, paced, shared, config)?,
        HeadSource::Sim(name) => {
            let scenario = crate::app::assemble::load_scenario(name)
                .with_context(|| format!("scenario {name}"))?;
            let mut sim = crate::sim::Simulator::new(&scenario)?;
            let period = sim.block_period();
            let start = Instant::now();
            let mut buf = Vec::new();
            let mut k = 0u32;
            while sim.next_record(&mut buf)?.is_some() {
                put(shared, &buf);
                k += 1;
                if paced {
                    if let Some(wait) = (period * k).checked_sub(start.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
            }
        }
        HeadSource::File(path) => {
            let f = std::fs::File::open(path).with_context(|| format!("cannot open {path}"))?;
            let mut rec = RecordingReader::new(std::io::BufReader::new(f))?;
            let start = Instant::now();
            let mut first: Option<u64> = None;
            while let Some((t, bytes)) = rec.next_raw()? {
                let t0 = *first.get_or_insert(t);
                if paced {
                    let due = Duration::from_nanos(t.saturating_sub(t0));
                    if let Some(wait) = due.checked_sub(start.elapsed()) {
                        std::thread::sleep(wait);
                    }
                }
                put(shared, bytes);
            }
        }
        HeadSource::Udp(addr) => {
            let sock =
                std::net::UdpSocket::bind(addr).with_context(|| format!("binding {addr}"))?;
            let mut buf = vec![0u8; 65536];
            loop {
                let n = sock.recv(&mut buf)?;
                put(shared, &buf[..n]);
            }
        }
    }
    Ok(())
}

/// The heads of other makers: WAV, SigMF and raw files at their own rate, serial Doppler
/// lines, raw TCP streams (one connection; every block is shown, the stream waits for the
/// screen).
fn read_other_head(
    input: &crate::app::config::InputSource,
    paced: bool,
    shared: &Mutex<HeadShared>,
    config: &crate::app::config::Config,
) -> anyhow::Result<()> {
    use crate::app::config::InputSource;
    let beams = config.geometry.build()?.beam_count();
    if let Some(mut b) = crate::service::input::open_blocks(config)? {
        let start = Instant::now();
        let t0 = b.next_time_ns();
        let mut rec = Vec::new();
        loop {
            let due = Duration::from_nanos(b.next_time_ns().saturating_sub(t0));
            if !b.next_record(&mut rec)? {
                break;
            }
            if paced {
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            put(shared, &rec);
        }
        return Ok(());
    }
    match input {
        InputSource::Serial { path, baud } => {
            let mut parser = crate::head::serial::LineParser::new(beams);
            let mut rec = Vec::new();
            crate::service::serial::read_port(path, *baud, |ev| {
                match ev {
                    crate::service::serial::PortEvent::Line(l) => match parser.parse(&l) {
                        Ok(crate::head::serial::Line::Row { t_s, freqs_hz }) => {
                            if parser.record(t_s, &freqs_hz, &mut rec).is_ok() {
                                put(shared, &rec);
                            }
                        }
                        Ok(crate::head::serial::Line::Skip) => {}
                        Err(_) => {
                            let mut st = lock(shared);
                            st.view.records += 1;
                            st.view.bad += 1;
                        }
                    },
                    crate::service::serial::PortEvent::Note(n) => {
                        eprintln!("tldv monitor: {}: {n}", path.display())
                    }
                    crate::service::serial::PortEvent::Idle => {}
                }
                true
            });
        }
        InputSource::Tcp(addr) => {
            let raw = config
                .input
                .raw
                .filter(|_| config.input.format == crate::app::config::InputFormat::Raw)
                .ok_or_else(|| {
                    anyhow::anyhow!("--head tcp:// needs a --config with input.format = \"raw\"")
                })?;
            let l = std::net::TcpListener::bind(addr).with_context(|| format!("binding {addr}"))?;
            let (mut s, _) = l.accept()?;
            let mut cut = crate::head::raw::BlockCutter::new(raw.block_bytes());
            let mut enc = crate::head::raw::BlockEncoder::new(raw);
            let mut buf = vec![0u8; 1 << 20];
            let mut rec = Vec::new();
            loop {
                use std::io::Read;
                let n = s.read(&mut buf)?;
                if n == 0 {
                    break;
                }
                cut.push(&buf[..n], |k, block| {
                    enc.encode(block, k, &mut rec)?;
                    put(shared, &rec);
                    anyhow::Ok(())
                })?;
            }
        }
        other => anyhow::bail!("tldv monitor --head does not read {other}"),
    }
    Ok(())
}
