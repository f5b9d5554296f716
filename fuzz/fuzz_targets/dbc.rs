//! cargo-fuzz target `dbc`: see `tldv::fuzzing::dbc`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::fuzzing::dbc(data));
