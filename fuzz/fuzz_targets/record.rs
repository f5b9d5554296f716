//! cargo-fuzz target `record`: see `tldv::fuzzing::record`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::fuzzing::record(data));
