//! `tldv-replay`: replays laser-head recordings and candump logs (logic in [`crate::tools::replay`]).
//!
//! ```text
//! tldv-replay head run.tldvrec --udp 127.0.0.1:5555 [--speed 2 | --fast]
//! tldv-replay heads --rec run.front.tldvrec=127.0.0.1:5700 --rec run.rear.tldvrec=127.0.0.1:5701
//! tldv-replay offline run.tldvrec [--config F] --out run.log      (or --out - for stdout)
//! tldv-replay offline drive.tldvrec --vehicle-log drive.tldvrec.vehicle.log --sends drive.tldvrec.sends --out re.log
//! tldv-replay can -I run.log vcan0=can0 [--speed X] [-l N|i] [-t -g MS] [-s S] [-n COUNT]
//! tldv-replay can run.log --iface vcan0 --dry-run
//! ```
//!
//! `heads` replays several recordings (the heads of one drive) on one clock: their entries
//! are merged by receive time, so the relative timing of the heads is kept, each record going
//! to its own recording's address ([`crate::tools::replay::replay_heads`]).
//!
//! A progress bar is drawn on stderr when it is a terminal; a one-line summary (frames,
//! duration, lateness against the schedule) is printed on stderr at the end.

use crate::app::config::Config;
use crate::tools::replay::{
    progress_for, replay_can, replay_head, replay_heads, replay_offline_timed, CanReplay,
    HeadReplay, IfaceMap, Pacer, Routing, Speed, SystemClock, Timing,
};
use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::time::Duration;

/// Replay laser-head recordings and candump logs.
#[derive(Debug, Parser)]
#[command(name = "tldv-replay", version, about)]
struct Cli {
    /// No progress bar.
    #[arg(long, short = 'q', global = true)]
    quiet: bool,
    /// Log level (error, warn, info, debug, trace) or a tracing filter expression. At the
    /// default, the reasons for rejected records are shown (the first few, then every 10 s).
    #[arg(long, global = true, default_value = "warn")]
    log_level: String,
    #[command(subcommand)]
    cmd: Cmd,
}

/// Pacing flags shared by the live replays.
#[derive(Debug, clap::Args)]
struct PaceArgs {
    /// Replay this many times faster than recorded (0.5 = half speed).
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    speed: f64,
    /// As fast as possible, no pacing.
    #[arg(long, conflicts_with = "speed")]
    fast: bool,
}

impl PaceArgs {
    fn pacer(&self) -> anyhow::Result<Pacer<SystemClock>> {
        let speed = if self.fast {
            Speed::Fast
        } else {
            Speed::times(self.speed)?
        };
        Ok(Pacer::new(SystemClock, speed))
    }
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Send a laser-head recording to a running gateway over UDP, one record per datagram,
    /// paced by the recorded receive times.
    Head {
        /// The recording (`tldv simulate --out`).
        rec: PathBuf,
        /// Destination host:port (the gateway's `input.source = "udp://…"`).
        #[arg(long, value_name = "ADDR")]
        udp: String,
        #[command(flatten)]
        pace: PaceArgs,
    },
    /// Send several laser-head recordings (the heads of one drive, `tldv simulate --out` of a
    /// `[[heads]]` scenario) over UDP on one clock: merged by their receive times, each record
    /// to its own recording's address.
    Heads {
        /// A recording and the address its records go to (repeat for each head).
        #[arg(long = "rec", value_name = "REC=HOST:PORT", required = true)]
        recs: Vec<String>,
        #[command(flatten)]
        pace: PaceArgs,
    },
    /// Run a laser-head recording through the gateway pipeline on the head's clock, as fast
    /// as possible, into a candump log.
    Offline {
        /// The recording.
        rec: PathBuf,
        /// Gateway configuration (default: the embedded config/default.toml).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// candump log to write, `-` for stdout.
        #[arg(long, value_name = "LOG|-")]
        out: String,
        /// The vehicle bus recorded beside it (`tldv run --record` writes
        /// REC.vehicle.log): sets `[vehicle] source = "log:FILE"`.
        #[arg(long, value_name = "FILE")]
        vehicle_log: Option<PathBuf>,
        /// The live run's send instants (`tldv run --record` writes REC.sends): records
        /// at their receive times and frames at the live instants, so the log holds the
        /// live frames again, value for value.
        #[arg(long, value_name = "FILE")]
        sends: Option<PathBuf>,
    },
    /// Replay a candump log onto CAN interfaces with its original timing (canplayer-like).
    Can {
        /// The log (if not given with -I) and/or SEND_IFACE=LOG_IFACE assignments, e.g.
        /// `vcan0=can0` sends frames logged on can0 to vcan0. Without assignments frames go
        /// to the interface named in the log; with them, unassigned interfaces are skipped.
        #[arg(value_name = "LOG|ASSIGNMENT")]
        args: Vec<String>,
        /// Input log (canplayer's -I); `-` for stdin.
        #[arg(short = 'I', value_name = "LOG")]
        infile: Option<PathBuf>,
        /// Send every frame on IFACE, whatever interface the log names.
        #[arg(long, value_name = "IFACE")]
        iface: Option<String>,
        #[command(flatten)]
        pace: PaceArgs,
        /// Passes over the log: a number, or `i` for forever (canplayer's -l).
        #[arg(short = 'l', value_name = "N|i", default_value = "1")]
        loops: String,
        /// Ignore the timestamps: send one frame every GAP ms (canplayer's -t).
        #[arg(short = 't')]
        ignore_timestamps: bool,
        /// Gap in ms with -t, between loops and after a skipped gap (canplayer's -g).
        #[arg(short = 'g', value_name = "MS", default_value_t = 1.0)]
        gap_ms: f64,
        /// Skip gaps in the log longer than S seconds (canplayer's -s).
        #[arg(short = 's', value_name = "S")]
        skip_s: Option<f64>,
        /// Stop after COUNT frames (canplayer's -n).
        #[arg(short = 'n', value_name = "COUNT")]
        count: Option<u64>,
        /// Print candump lines to stdout instead of sending (same as `--out -`).
        #[arg(long)]
        dry_run: bool,
        /// Write candump lines (send-time stamps) to FILE or `-` instead of sending.
        #[arg(long, value_name = "FILE|-", conflicts_with = "dry_run")]
        out: Option<String>,
    },
}

fn duration_ms(ms: f64, what: &str) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(ms / 1e3)
        .with_context(|| format!("{what} {ms}: must be a number of milliseconds ≥ 0"))
}

/// A closed stdout (`tldv-replay can LOG --dry-run | head`) is a normal end, not an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The error and each cause in its chain, joined by `": "`; a cause whose text the message
/// already holds (some library errors embed their source) is not repeated.
fn report(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for c in e.chain() {
        let text = c.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Parse `tldv-replay`'s command line, run it, map errors to exit status 1.
pub fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tldv-replay: {}", report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    crate::logging::init(&cli.log_level).map_err(anyhow::Error::msg)?;
    let show = !cli.quiet;
    match cli.cmd {
        Cmd::Head { rec, udp, pace } => {
            let mut pacer = pace.pacer()?;
            let bar = progress_for(&rec, show);
            let s = replay_head(&rec, &udp, &mut pacer, &bar)?;
            eprintln!("tldv-replay head: {s}");
        }
        Cmd::Heads { recs, pace } => {
            let heads = recs
                .iter()
                .map(|r| r.parse::<HeadReplay>())
                .collect::<Result<Vec<_>, _>>()?;
            let mut pacer = pace.pacer()?;
            let bar = progress_for(&heads[0].rec, show);
            let total: u64 = heads
                .iter()
                .filter_map(|h| std::fs::metadata(&h.rec).ok())
                .map(|m| m.len())
                .sum();
            bar.set_length(total);
            let s = replay_heads(&heads, &mut pacer, &bar)?;
            eprintln!("tldv-replay heads: {s}");
        }
        Cmd::Offline {
            rec,
            config,
            out,
            vehicle_log,
            sends,
        } => {
            let mut config = match &config {
                Some(p) => Config::load(p)?,
                None => Config::embedded_default()?,
            };
            if let Some(v) = vehicle_log {
                let mut vc = config.vehicle.clone().unwrap_or_default();
                vc.source = crate::vehicle::VehicleSource::Log(v);
                config.vehicle = Some(vc);
            }
            let bar = progress_for(&rec, show && out != "-");
            let s = replay_offline_timed(&rec, config, &out, &bar, sends.as_deref())?;
            eprintln!("tldv-replay offline: {s}");
        }
        Cmd::Can {
            args,
            infile,
            iface,
            pace,
            loops,
            ignore_timestamps,
            gap_ms,
            skip_s,
            count,
            dry_run,
            out,
        } => {
            let (maps, logs): (Vec<String>, Vec<String>) =
                args.into_iter().partition(|a| a.contains('='));
            let log = match (infile, logs.as_slice()) {
                (Some(p), []) => p,
                (None, [p]) => PathBuf::from(p),
                (None, []) => bail!("no log to replay: give it as -I LOG or as an argument"),
                _ => bail!("give exactly one log (-I LOG or one argument), got more"),
            };
            let maps = maps
                .iter()
                .map(|m| m.parse::<IfaceMap>())
                .collect::<Result<Vec<_>, _>>()?;
            let loops = match loops.as_str() {
                "i" => None,
                n => Some(
                    n.parse::<u64>()
                        .ok()
                        .filter(|n| *n > 0)
                        .with_context(|| format!("-l {n}: expected a number ≥ 1 or i"))?,
                ),
            };
            let gap = duration_ms(gap_ms, "-g")?;
            let skip_over = skip_s.map(|s| duration_ms(s * 1e3, "-s")).transpose()?;
            let opts = CanReplay {
                routing: Routing {
                    maps,
                    all_to: iface,
                },
                print: if dry_run { Some("-".to_string()) } else { out },
                timing: if ignore_timestamps {
                    Timing::Fixed(gap)
                } else {
                    Timing::Recorded
                },
                skip_over,
                loop_gap: gap,
                loops,
                count,
                busy_timeout: Duration::from_millis(100),
            };
            let mut pacer = pace.pacer()?;
            let bar = progress_for(&log, show && opts.print.as_deref() != Some("-"));
            let s = replay_can(&log, &opts, &mut pacer, &bar)?;
            eprintln!("tldv-replay can: {s}");
        }
    }
    Ok(())
}
