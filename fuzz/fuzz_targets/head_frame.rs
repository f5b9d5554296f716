//! cargo-fuzz target `head_frame`: see `tldv::testkit::fuzzing::head_frame`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::testkit::fuzzing::head_frame(data));
