//! cargo-fuzz target `recording`: see `tldv::fuzzing::recording`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::fuzzing::recording(data));
