//! `tldv simulate`: run the simulated laser head from a scenario file.
//!
//! ```text
//! tldv simulate --scenario config/scenarios/straight.toml --out straight.tldvrec
//! tldv simulate --scenario config/scenarios/cornering.toml --udp 127.0.0.1:5700
//! tldv simulate --scenario config/scenarios/bumpy.toml --csv bumpy.csv --duration 2
//! tldv simulate --scenario config/scenarios/slalom.toml --out s.tldvrec --vehicle-log s.log
//! ```
//!
//! `--out` writes a recording as fast as possible, with the ground truth beside it in
//! `REC.truth.csv` (or `--truth`); `--udp` sends one record per datagram, paced on absolute
//! time at the head's block rate; `--csv` writes the Doppler CSV form (the scenario's output
//! is switched to Doppler records for that); `--framed` writes the length-prefixed stream
//! form to a file or stdout; `--vehicle-log` writes the vehicle bus (`VEH_Dynamics` yaw-rate
//! frames, see `crate::sim::vehicle_bus`) as candump lines on the head clock. Outputs combine.
//!
//! A scenario with `[[heads]]` runs every head on one clock (`simulate/heads.rs`):
//! `--out P.tldvrec` writes `P.<head>.tldvrec` with its truth per head and `P.body.csv`,
//! `--udp NAME=ADDR` (once per head) sends each head to its own address; `--framed`, `--csv`
//! and `--truth` are refused there. A `--udp NAME=ADDR` with a single-head scenario is an
//! error.

use crate::bus::candump::format_line;
use crate::bus::Timestamp;
use crate::head::protocol::csv::CsvWriter;
use crate::head::protocol::recording::{FileInfo, RecordingWriter};
use crate::head::protocol::{decode, MAX_DATAGRAM_LEN};
use crate::sim::vehicle_bus::VEHICLE_LOG_IFACE;
use crate::sim::{truth, Output, Scenario, Simulator, VehicleBusSim};
use anyhow::{bail, Context};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

mod heads;

/// Flags of `tldv simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario TOML file (see config/scenarios/).
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Write a recording file (as fast as possible).
    #[arg(long, value_name = "REC")]
    out: Option<PathBuf>,
    /// Ground-truth CSV path (default: REC.truth.csv next to --out).
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Stream records over UDP to ADDR (host:port), live at the block rate. With a
    /// `[[heads]]` scenario: NAME=ADDR, once for each head.
    #[arg(long, value_name = "ADDR|NAME=ADDR")]
    udp: Vec<String>,
    /// Write length-prefixed records (the stream form) to FILE, or to stdout with `-`;
    /// e.g. `tldv simulate --scenario S --framed - | tldv run …`. Fast as possible unless
    /// --udp paces the run.
    #[arg(long, value_name = "FILE")]
    framed: Option<PathBuf>,
    /// Write Doppler CSV (`t_s,f1_hz,…`); switches the scenario to Doppler output.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Write the vehicle bus (yaw rate as `VEH_Dynamics` frames) as candump lines on the
    /// head clock, for `[vehicle] source = "log:FILE"`.
    #[arg(long, value_name = "FILE")]
    vehicle_log: Option<PathBuf>,
    /// Stop after this many records.
    #[arg(long)]
    count: Option<u64>,
    /// Override the scenario's duration, seconds.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Override the scenario's RNG seed.
    #[arg(long)]
    seed: Option<u64>,
}

/// Write the scenario's vehicle bus up to head time `end_s` as candump lines.
fn write_vehicle_log(scenario: &Scenario, end_s: f64, path: &Path) -> anyhow::Result<()> {
    let mut bus = VehicleBusSim::new(scenario)?;
    bus.limit_to(end_s);
    let mut w = create(path)?;
    while let Some(s) = bus.next_sample() {
        let frame = bus.frame(&s)?;
        let t = Timestamp::from_duration(Duration::from_nanos((s.t_s * 1e9).round() as u64));
        writeln!(w, "{}", format_line(t, VEHICLE_LOG_IFACE, &frame))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    w.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn create(path: &Path) -> anyhow::Result<BufWriter<File>> {
    Ok(BufWriter::new(File::create(path).with_context(|| {
        format!("cannot create {}", path.display())
    })?))
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.out.is_none()
        && args.udp.is_empty()
        && args.csv.is_none()
        && args.framed.is_none()
        && args.vehicle_log.is_none()
    {
        bail!(
            "nothing to do: give --out REC, --udp ADDR, --framed FILE, --csv FILE and/or \
             --vehicle-log FILE"
        );
    }
    let scenario = scenario_with_overrides(&args)?;
    if !scenario.heads.is_empty() {
        return heads::run(&args, &scenario);
    }
    if let Some(a) = args.udp.iter().find(|a| a.contains('=')) {
        bail!(
            "--udp {a}: NAME=ADDR is for a scenario with [[heads]]; {} has none, give --udp \
             ADDR",
            args.scenario.display()
        );
    }
    if args.udp.len() > 1 {
        bail!(
            "--udp is given {} times; a single-head scenario sends to one ADDR",
            args.udp.len()
        );
    }
    let mut sim = Simulator::new(&scenario).with_context(|| {
        format!(
            "with the command-line overrides applied to {}",
            args.scenario.display()
        )
    })?;
    if let Some(c) = args.count {
        sim.limit_blocks(c);
    }
    if let Some(p) = &args.vehicle_log {
        let end_s = sim.block_count() as f64 / scenario.block_rate_hz;
        write_vehicle_log(&scenario, end_s, p)?;
    }
    let mut sinks = Sinks::open(&args, &scenario, sim.beam_count())?;
    let period = sim.block_period();
    let block_ns = f64::from(scenario.n) / scenario.fs_hz * 1e9;
    let start = Instant::now();
    let mut pace = Pace {
        start,
        period,
        late: 0,
    };
    let mut buf = Vec::new();
    let mut k: u64 = 0;
    while let Some(t) = sim.next_record(&mut buf)? {
        sinks.write(&t, &buf, block_ns)?;
        if let Some(s) = &sinks.udp {
            pace.send(s, period.mul_f64(k as f64), &buf)?;
        }
        k += 1;
    }
    let truth_path = sinks.finish()?;
    let elapsed = start.elapsed();
    let late = pace.late;
    if late > 0 {
        eprintln!(
            "warning: {late} of {k} datagrams left more than one block period late: the \
             simulator cannot keep up with the block rate (try a release build, or lower \
             n or block_rate_hz)"
        );
    }
    eprintln!(
        "simulated {k} records ({:.3} s of head time) in {:.3} s{}",
        k as f64 * period.as_secs_f64(),
        elapsed.as_secs_f64(),
        truth_path
            .map(|p| format!("; truth in {}", p.display()))
            .unwrap_or_default()
    );
    Ok(())
}

/// The scenario file with `--duration`, `--seed` and `--csv` (Doppler output) applied.
fn scenario_with_overrides(args: &Args) -> anyhow::Result<Scenario> {
    let mut scenario = crate::app::assemble::read_scenario(&args.scenario)?;
    if let Some(d) = args.duration {
        scenario.duration_s = d;
    }
    if let Some(s) = args.seed {
        scenario.seed = s;
    }
    if args.csv.is_some() {
        scenario.output = Output::Doppler;
    }
    Ok(scenario)
}

/// Where the records go: each output the flags asked for.
struct Sinks {
    rec: Option<RecordingWriter<BufWriter<File>>>,
    truth_path: Option<PathBuf>,
    truth: Option<BufWriter<File>>,
    csv: Option<CsvWriter<BufWriter<File>>>,
    framed: Option<Box<dyn Write>>,
    udp: Option<std::net::UdpSocket>,
    /// The CSV row's frequencies, reused.
    freqs: Vec<Option<f64>>,
}

impl Sinks {
    /// Creates the outputs, in flag order: recording, truth, CSV, framed, UDP.
    fn open(args: &Args, scenario: &Scenario, beams: usize) -> anyhow::Result<Self> {
        let rec = match &args.out {
            Some(p) => Some(recording_writer(
                p,
                &args.scenario.display().to_string(),
                scenario,
            )?),
            None => None,
        };
        let truth_path = args.truth.clone().or_else(|| {
            args.out.as_ref().map(|p| {
                let mut s = p.clone().into_os_string();
                s.push(".truth.csv");
                PathBuf::from(s)
            })
        });
        let truth = match &truth_path {
            Some(p) => {
                let mut w = create(p)?;
                truth::write_header(&mut w, beams)?;
                Some(w)
            }
            None => None,
        };
        let csv = match &args.csv {
            Some(p) => Some(CsvWriter::new(create(p)?, beams)?),
            None => None,
        };
        let framed: Option<Box<dyn Write>> = match &args.framed {
            Some(p) if p.as_os_str() == "-" => {
                Some(Box::new(BufWriter::new(std::io::stdout().lock())))
            }
            Some(p) => Some(Box::new(create(p)?)),
            None => None,
        };
        let udp = match args.udp.first() {
            Some(addr) => Some(udp_socket(addr)?),
            None => None,
        };
        Ok(Sinks {
            rec,
            truth_path,
            truth,
            csv,
            framed,
            udp,
            freqs: vec![None; beams],
        })
    }

    /// Writes record `buf` (truth `t`) to every file output (UDP is sent by [`Pace`]).
    fn write(&mut self, t: &truth::Truth, buf: &[u8], block_ns: f64) -> anyhow::Result<()> {
        if let Some(w) = self.rec.as_mut() {
            // Simulated arrival: when the block's last sample has been taken.
            w.write((t.t_s * 1e9 + block_ns).round() as u64, buf)?;
        }
        if let Some(w) = self.truth.as_mut() {
            truth::write_row(w, t)?;
        }
        if let Some(w) = self.framed.as_mut() {
            // The stream form (see protocol::stream), written here with plain io so that a
            // closed pipe surfaces as an io::Error (a normal end for `| head`).
            w.write_all(&(buf.len() as u32).to_le_bytes())?;
            w.write_all(buf)?;
        }
        if let Some(w) = self.csv.as_mut() {
            let view = decode(buf)?;
            for (slot, d) in self.freqs.iter_mut().zip(view.doppler_beams()) {
                *slot = d.valid.then_some(d.frequency_hz);
            }
            w.write_row(t.t_s, &self.freqs)?;
        }
        Ok(())
    }

    /// Finishes and flushes the files; returns the truth CSV's path, if one was written.
    fn finish(self) -> anyhow::Result<Option<PathBuf>> {
        if let Some(w) = self.rec {
            w.finish()?;
        }
        if let Some(mut w) = self.truth {
            w.flush()?;
        }
        if let Some(w) = self.csv {
            w.finish()?;
        }
        if let Some(mut w) = self.framed {
            w.flush()?;
        }
        Ok(self.truth_path)
    }
}

/// A recording at `path`, its header naming the scenario `source` (its file, and the head).
fn recording_writer(
    path: &Path,
    source: &str,
    scenario: &Scenario,
) -> anyhow::Result<RecordingWriter<BufWriter<File>>> {
    let created_ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let info = FileInfo {
        created_ns,
        creator: format!("tldv {} simulate {source}", env!("CARGO_PKG_VERSION")),
        sampling: scenario.sampling_header().to_header_text(),
    };
    Ok(RecordingWriter::new(create(path)?, &info)?)
}

/// A UDP socket connected to `addr` (host:port).
fn udp_socket(addr: &str) -> anyhow::Result<std::net::UdpSocket> {
    use std::net::ToSocketAddrs;
    let dest = addr
        .to_socket_addrs()
        .with_context(|| format!("cannot resolve UDP destination {addr:?} (host:port)"))?
        .next()
        .with_context(|| format!("UDP destination {addr:?} resolves to no address"))?;
    let local = if dest.is_ipv6() {
        "[::]:0"
    } else {
        "0.0.0.0:0"
    };
    let sock = std::net::UdpSocket::bind(local).context("cannot open a UDP socket")?;
    sock.connect(dest)
        .with_context(|| format!("cannot reach UDP destination {addr}"))?;
    Ok(sock)
}

/// Live pacing of the UDP datagrams on absolute time at the block rate.
struct Pace {
    start: Instant,
    period: Duration,
    /// Datagrams sent more than one block period after their due time.
    late: u64,
}

impl Pace {
    /// Sends record `buf` on `sock` at its due time, `at` after the start.
    fn send(&mut self, sock: &std::net::UdpSocket, at: Duration, buf: &[u8]) -> anyhow::Result<()> {
        if buf.len() > MAX_DATAGRAM_LEN {
            bail!(
                "records are {} bytes, more than one UDP datagram carries ({MAX_DATAGRAM_LEN}); \
                 lower n or use sample_type = \"i16\"",
                buf.len()
            );
        }
        // Pace on absolute time so jitter does not accumulate.
        let due = self.start + at;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else if now - due > self.period {
            self.late += 1;
        }
        sock.send(buf).context("sending a UDP datagram")?;
        Ok(())
    }
}
