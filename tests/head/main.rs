//! Integration tests from the laser head up to a measurement: geometry and solver, DSP
//! estimators, the head protocol and its files, the simulator — in process and through the
//! `tldv design/solve/error-model/estimate/simulate` commands.
//!
//! One test binary (linked once); each file is a module named for what it covers. Add a test
//! to the module of its topic, or add a module here. Shared helpers: `tests/common/mod.rs`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a panic is the failure report

#[path = "../common/mod.rs"]
mod common;

mod core_physics;
mod dsp_cli;
mod dsp_estimator;
mod fuzz_corpus;
mod protocol_codec;
mod protocol_doc;
mod protocol_files;
mod readers_proptest;
mod sim_cli;
mod sim_heads;
mod sim_scenario;
mod sim_synthesis;
mod sim_vehicle;
