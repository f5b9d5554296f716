//! cargo-fuzz target `recording`: see `tldv::testkit::fuzzing::recording`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::testkit::fuzzing::recording(data));
