//! Integration tests from a measurement to the CAN bus: the DBC and its requirements, cantools
//! interop, `tldv dump`, the service (in process and `tldv run`/`tldv check`) and `tldv-replay`.
//!
//! One test binary (linked once); each file is a module named for what it covers. Add a test
//! to the module of its topic, or add a module here. Shared helpers: `tests/common/mod.rs`.
//! The counting-allocator tests are separate binaries (`tests/*_alloc.rs`, each needs its own
//! global allocator and no other test running), and so is `tests/vcan.rs` (real vcan,
//! `test = false` in Cargo.toml; tools/test builds and runs it).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::field_reassign_with_default
)] // test code: a panic is the failure report

#[path = "../common/mod.rs"]
mod common;

mod band_e2e;
mod bus_health;
mod dbc_cantools;
mod dbc_decode_kind;
mod dbc_fuzz;
mod dbc_interop;
mod dbc_loader_fuzz;
mod dbc_requirements;
mod dump_golden;
mod fused_heads;
mod hardening;
mod head_clock_faults;
mod heads;
mod replay_files;
mod replay_pacing;
mod scenario_bus_lines;
mod see_export;
mod see_monitor;
mod see_plot;
mod service_cli;
mod service_inprocess;
mod service_sim_truth;
mod speed_e2e;
mod test_day;
mod vehicle_e2e;
