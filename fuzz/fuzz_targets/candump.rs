//! cargo-fuzz target `candump`: see `tldv::testkit::fuzzing::candump`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::testkit::fuzzing::candump(data));
