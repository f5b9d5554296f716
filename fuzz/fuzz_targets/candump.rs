//! cargo-fuzz target `candump`: see `tldv::fuzzing::candump`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::fuzzing::candump(data));
