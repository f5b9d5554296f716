//! Test support shared by the unit tests, the integration tests, the benches and the fuzz
//! targets: the fuzz entry points ([`fuzzing`]). Not part of the gateway's API.

pub mod fuzzing;
