//! Command-line front end: one file per subcommand, each with its clap `Args` and a `run`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// `println!` that returns a failed write as an error (`?`) instead of panicking, so a closed
/// stdout (`tldv check | head -0`) ends the command cleanly through [`is_broken_pipe`].
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `print!` counterpart of [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut o = std::io::stdout().lock();
        write!(o, $($arg)*)?;
        o.flush()?
    }};
}

mod calibrate;
mod check;
mod ctl;
mod design;
mod dump;
mod error_model;
mod estimate;
mod export;
mod geometry_args;
mod monitor;
mod plot;
mod run;
mod see_input;
mod simulate;
mod solve;
pub(crate) mod tldv_replay;

/// Triple-beam laser Doppler velocimeter → CAN gateway.
#[derive(Debug, Parser)]
#[command(name = "tldv", version, about, propagate_version = true)]
struct Cli {
    /// Log level (error, warn, info, debug, trace) or a tracing filter expression.
    #[arg(long, global = true, default_value = "info")]
    log_level: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Design metrics of a beam geometry (paper §4): angles, sensitivity, resolution, speed range.
    Design(design::Args),
    /// Doppler shifts of the three beams → body-frame velocity, slip and pitch angles.
    Solve(solve::Args),
    /// Velocity error caused by bump (pitch) and heave (paper eq. 19) vs full simulation.
    ErrorModel(error_model::Args),
    /// Estimate the beat frequency of raw samples of one beam read on stdin.
    Estimate(estimate::Args),
    /// Run the simulated laser head: write a recording or stream it over UDP.
    Simulate(simulate::Args),
    /// Decode CAN frames with the DBC (live interface, candump log, or stdin).
    Dump(dump::Args),
    /// Run the gateway service: laser head in, CAN frames out.
    Run(run::Args),
    /// Validate a configuration together with its DBC and print the effective plan.
    Check(check::Args),
    /// Export a candump log as MDF4 (decoded signals or CAN bus logging) or CSV.
    Export(export::Args),
    /// Plot a drive from a candump log (or a recording): speed, slip, pitch, SNR, distance.
    Plot(plot::Args),
    /// Live view of a bus (one row per message) or, with --head, of the laser head's spectra.
    Monitor(monitor::Args),
    /// Estimate the head's yaw and pitch on the vehicle from straight driving (a recording,
    /// the simulator, or live from the config's input).
    Calibrate(calibrate::Args),
    /// Command a running gateway: reset-distance, calibrate start|stop|cancel, status.
    Ctl(ctl::Args),
}

/// Parse the command line, run the subcommand, map errors to exit status 1 (2 for usage).
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = crate::logging::init(&cli.log_level) {
        eprintln!("tldv: error: {e}");
        return ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Design(a) => design::run(a),
        Command::Solve(a) => solve::run(a),
        Command::ErrorModel(a) => error_model::run(a),
        Command::Estimate(a) => estimate::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Dump(a) => dump::run(a),
        Command::Run(a) => run::run(a),
        Command::Check(a) => check::run(a),
        Command::Export(a) => export::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Monitor(a) => monitor::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Ctl(a) => ctl::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("tldv: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A closed stdout (`tldv dump | head`) is a normal end, not an error.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
