//! TLDV gateway: a triple-beam (Janus) laser Doppler velocimeter turned into CAN frames.
//!
//! The modules are declared below in data-path order, and each uses only the modules declared
//! before it (`tests/layering.rs` fails on any import that runs back up, and on any cycle
//! between the files of one folder):
//!
//! ```text
//! limits logging   bounds on untrusted input; rate-limited log lines
//! head/      what the head sends: wire protocol, recordings, CSV; its sampling mode
//! codec/     DBC files → send plans, frame encode/decode, E2E protection
//! bus/       CAN frame I/O: SocketCAN, candump logs, the output queue, bus health
//! dsp/       raw samples of a beam → Doppler frequency, SNR, line width, σ
//! physics/   beam geometry and the solver: Doppler shifts → body velocity, slip, pitch
//! ambiguity/ which alias of each beam is the real one (bands, folds, locks)
//! filter/    the cycle filter: one velocity per bus cycle with an honest σ
//! vehicle/   mounting, reference points, the vehicle bus's yaw rate and speed
//! fusion/    several heads on one rigid body: body velocity, yaw/pitch/roll rates, gating
//! sim/       the simulated head and vehicle bus (scenarios, tones, truth)
//! signals/   named physical values ↔ DBC messages (values, table, encoder, head decoder)
//! gateway/   the pure, synchronous core: record → measurement → signals → due frames
//! app/       the config file, the assembly of the core from it, design metrics
//! service/   tokio I/O around the core: inputs, sender control, watchdog, systemd
//! tools/     replay, calibration, dump, decoded logs, plots, export, monitor
//! ```
//!
//! Beat-frequency input enters at `physics::solve`. Everything up to `gateway` is pure and
//! knows nothing of tokio or sockets. The binaries (`src/main.rs` with `src/cli/`,
//! `tldv-replay`) sit on top.

/// `impl Debug for TYPE` showing only the named fields (the others are buffers, handles or
/// channels); a trailing `..` marks the list as not exhaustive.
macro_rules! debug_fields {
    ($t:ident { $($f:ident),* }) => {
        impl std::fmt::Debug for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct(stringify!($t))$(.field(stringify!($f), &self.$f))*.finish()
            }
        }
    };
    ($t:ident { $($f:ident),* , .. }) => {
        impl std::fmt::Debug for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct(stringify!($t))
                    $(.field(stringify!($f), &self.$f))*
                    .finish_non_exhaustive()
            }
        }
    };
}

// The layers, in data-path order. Each is `pub(crate)`: the crate's API is the facade below.
// The `testkit` feature (on for this package's own tests, benches and fuzz targets, through
// its dev-dependency on itself) makes them `pub`; that is not API. Written out twice rather
// than by a macro so that rustfmt (which does not look into macros) formats every file.
// Without the test kit, items that only the tests, benches and fuzz targets reach are unused
// (the layers were all `pub` before, so no more was checked then).
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod limits;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod limits;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod logging;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod logging;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod head;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod head;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod codec;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod codec;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod bus;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod bus;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod dsp;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod dsp;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod physics;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod physics;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod ambiguity;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod ambiguity;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod filter;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod filter;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod vehicle;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod vehicle;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod fusion;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod fusion;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod sim;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod sim;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod signals;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod signals;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod gateway;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod gateway;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod app;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod app;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod service;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod service;
#[cfg(not(feature = "testkit"))]
#[allow(dead_code, unused_imports)]
pub(crate) mod tools;
#[cfg(feature = "testkit")]
#[doc(hidden)]
pub mod tools;

/// Test support (fuzz entry points, test tones): only with the `testkit` feature.
#[cfg(any(test, feature = "testkit"))]
#[doc(hidden)]
pub mod testkit;

mod cli;

// The facade: what a program using the crate needs.

/// The record pipeline and the offline run: records in, candump lines out.
pub use app::assemble::{run_offline, run_offline_from, AssembleError};
/// The configuration file: [`Config::load`] reads and validates it.
pub use app::config::{Config, ConfigError};
/// DBC files compiled for encoding and decoding, and the frames.
pub use codec::{CanFrame, Database, DbcError, DbcKind, FrameError};
/// One beam's samples → Doppler frequency, SNR, line width and σ.
pub use dsp::{BeamEstimator, DspError, Estimate, EstimatorConfig};
/// The gateway core, for a caller that drives it on its own clock.
pub use gateway::core::{Core, RunSummary};
/// Laser-head recordings.
pub use head::protocol::recording::{
    EntryError, RecordingEntries, RecordingReader, RecordingWriter,
};
/// Errors of the head protocol and recordings.
pub use head::protocol::ProtocolError;
/// The head's sampling mode.
pub use head::sampling::SamplingMode;
/// Doppler shifts → body velocity, slip and pitch.
pub use physics::geometry::{Geometry, GeometryConfig, GeometryError};
/// Doppler shifts → body velocity, slip and pitch.
pub use physics::solve::{Solution, SolveError, Solver};
/// The live service (tokio), as `tldv run` runs it.
pub use service::{run, ServiceError};

/// The `tldv` command line (what the `tldv` binary runs): parses the arguments, runs the
/// subcommand, maps errors to exit status 1 (2 for usage).
pub fn main() -> std::process::ExitCode {
    cli::main()
}

/// The `tldv-replay` command line (what the `tldv-replay` binary runs).
pub fn replay_main() -> std::process::ExitCode {
    cli::tldv_replay::main()
}

/// Error reports: an error and its `source()` chain, each cause printed once.
pub mod report {
    use std::fmt::Write as _;

    /// `error: cause: cause…` — the `Display` of `e` and of every error in its `source()`
    /// chain, joined by `": "` (what `tldv: error: …` prints). Errors do not repeat their
    /// source in their own message, so each cause appears once.
    pub fn chain(e: &(dyn std::error::Error + 'static)) -> String {
        let mut out = e.to_string();
        let mut cause = e.source();
        while let Some(c) = cause {
            let _ = write!(out, ": {c}");
            cause = c.source();
        }
        out
    }
}
