//! cargo-fuzz target `dbc`: see `tldv::testkit::fuzzing::dbc`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| tldv::testkit::fuzzing::dbc(data));
