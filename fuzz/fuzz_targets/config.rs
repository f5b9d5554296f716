//! cargo-fuzz target `config`: see `tldv::fuzzing::config`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::fuzzing::config(data));
