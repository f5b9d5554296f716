//! TLDV gateway: a triple-beam (Janus) laser Doppler velocimeter turned into CAN frames.
//!
//! Data flows one way, pure logic in the middle and I/O at the edges:
//!
//! ```text
//! laser head ─▶ protocol (wire decode) ─▶ dsp (samples → Doppler, SNR) ─▶ solve (→ v, slip,
//! pitch, validity) ─▶ signals (named physical values) ─▶ codec (DBC bytes, counter, CRC) ─▶
//! bus (SocketCAN | candump log)
//! ```
//!
//! Beat-frequency input enters at [`solve`]. The pure modules ([`geometry`], [`solve`],
//! [`design`], [`dsp`], [`codec`]) know nothing of tokio or sockets.

pub mod bus;
pub mod calibration;
pub mod codec;
pub mod config;
pub mod design;
pub mod dsp;
pub mod dump;
pub mod error;
pub mod geometry;
pub mod logging;
pub mod plots;
pub mod protocol;
pub mod replay;
pub mod service;
pub mod signals;
pub mod sim;
pub mod solve;
pub mod vehicle;
pub mod vehicle_feed;

pub use error::{Error, Result};
