//! cargo-fuzz target `head_frame`: see `tldv::fuzzing::head_frame`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::fuzzing::head_frame(data));
