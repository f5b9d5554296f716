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
//! sim/       the simulated head and vehicle bus (scenarios, tones, truth)
//! signals/   named physical values ↔ DBC messages (values, table, encoder, head decoder)
//! gateway/   the pure, synchronous core: record → measurement → signals → due frames
//! app/       the config file, the assembly of the core from it, design metrics
//! service/   tokio I/O around the core: inputs, sender control, watchdog, systemd
//! tools/     replay, calibration, dump, decoded logs, plots, export, monitor
//! ```
//!
//! Beat-frequency input enters at [`physics::solve`]. Everything up to [`gateway`] is pure and
//! knows nothing of tokio or sockets. The binaries (`src/main.rs` with `src/cli/`,
//! `tldv-replay`) sit on top.

// In data-path order: each module uses only the modules above it (checked by
// tests/layering.rs).
pub mod limits;
pub mod logging;
pub mod head;
pub mod codec;
pub mod bus;
pub mod dsp;
pub mod physics;
pub mod ambiguity;
pub mod filter;
pub mod vehicle;
pub mod sim;
pub mod signals;
pub mod gateway;
pub mod app;
pub mod service;
pub mod tools;
#[doc(hidden)]
pub mod testkit;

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
