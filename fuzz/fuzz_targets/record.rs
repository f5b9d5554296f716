//! cargo-fuzz target `record`: see `tldv::testkit::fuzzing::record`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::testkit::fuzzing::record(data));
