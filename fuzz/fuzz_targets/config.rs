//! cargo-fuzz target `config`: see `tldv::testkit::fuzzing::config`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::testkit::fuzzing::config(data));
