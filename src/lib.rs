//! TLDV gateway: a triple-beam (Janus) laser Doppler velocimeter turned into CAN frames.
//!
//! Data flows one way, pure logic in the middle and I/O at the edges. Each layer uses only
//! the layers below it:
//!
//! ```text
//! service/   tokio I/O and wiring: inputs (UDP, TCP, Unix, stdin, file, sim, CAN) → core → bus
//! replay calibration dump decoded_log drive_plot export/ monitor/   the tools around it
//! assemble   validated Config → the components below
//! config     the TOML file → typed, validated settings
//! sampling   the head's sampling mode carried by a scenario or a recording's header
//! gateway/   pure, synchronous core: pipeline (record → Measurement), head_frames (CAN head
//!            → Measurement), tracker (→ signal values), schedule (time → what to send),
//!            vehicle (mounting, reference points), core (tracker + schedule + encoder +
//!            output queue)
//! vehicle_feed  the yaw rate and coarse speed from the vehicle bus (log, sim, frames)
//! ambiguity/ filter/ vehicle/   pure: alias tracking, the cycle filter, mounting and points
//! signals/   named physical values ↔ DBC messages (values, table, encoder, head decoder)
//! codec/ bus/ protocol/ dsp/ solve geometry design sim/   building blocks
//! ```
//!
//! Beat-frequency input enters at [`solve`]. The pure modules ([`geometry`], [`solve`],
//! [`design`], [`dsp`], [`filter`], [`codec`], [`gateway`]) know nothing of tokio or sockets. The
//! binaries (`src/main.rs` with `src/cli/`, `tldv-replay`) sit on top.

pub mod ambiguity;
pub mod assemble;
pub mod bus;
pub mod calibration;
pub mod codec;
pub mod config;
pub mod decoded_log;
pub mod design;
pub mod drive_plot;
pub mod dsp;
pub mod dump;
pub mod export;
pub mod filter;
#[doc(hidden)]
pub mod fuzzing;
pub mod gateway;
pub mod geometry;
pub mod limits;
pub mod logging;
pub mod monitor;
pub mod plots;
pub mod protocol;
pub mod replay;
pub mod sampling;
pub mod sdnotify;
pub mod service;
pub mod signals;
pub mod sim;
pub mod solve;
pub mod vehicle;
pub(crate) mod vehicle_feed;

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
