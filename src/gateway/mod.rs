//! The gateway core: pure, synchronous stages between a laser-head record and the frames on
//! the bus. No tokio, no sockets, no configuration file: each stage takes its own settings
//! and time as `Instant` arguments, so tests and the offline replay drive it with any clock.
//!
//! ```text
//! record bytes ─▶ pipeline ─▶ Measurement ─▶ tracker ─▶ GatewaySignals ─▶ encoder ─▶ frames
//!                 (decode, DSP)              (solve, state,   (signals)      ▲
//!                                             gating)                        │
//!                                  time ─▶ schedule (what is due) ───────────┘
//! ```
//!
//! - [`pipeline`]: one record's bytes → [`tracker::Measurement`];
//! - [`tracker`]: measurements → bus signal values, with state, staleness and gating
//!   ([`tracker::GatingConfig`] is its `[gating]` table);
//! - [`head_frames`]: `TLDV_HeadDoppler` frames from a CAN head → measurements;
//! - [`head_clock`]: send instants → head time, by the least transit delay seen;
//! - [`schedule`]: when each message leaves (cyclic / on measurement);
//! - [`vehicle_feed`]: the yaw rate and coarse speed from the vehicle bus (log, sim, frames);
//! - [`vehicle`]: mounting rotation, reference points and the yaw rate, applied to the
//!   tracker's signals (after its filter) at send time;
//! - [`commands`]: `TLDV_Command` frames and `tldv ctl` commands (distance reset, live
//!   mounting calibration) and their `TLDV_CommandAck` results;
//! - [`fused`]: several heads (`[[heads]]`): per-head trackers into one rigid-body filter,
//!   whose state the body-level messages carry;
//! - [`live_timing`]: a recorded drive re-processed on the live run's send instants;
//! - [`core`]: [`core::Core`] ties tracker, schedule, encoder and the output queue together,
//!   the same whether time is the wall clock (the live service) or the head's own timestamps
//!   ([`core::run_offline`]).
//!
//! Built from a [`crate::app::config::Config`] by [`crate::app::assemble`]; run live by
//! [`crate::service`].

pub(crate) mod commands;
pub mod core;
pub(crate) mod fused;
pub(crate) mod head_clock;
pub(crate) mod head_frames;
pub mod live_timing;
pub mod pipeline;
pub mod schedule;
pub mod tracker;
pub mod vehicle;
pub(crate) mod vehicle_feed;
