//! Test support shared by the integration tests, the benches and the fuzz targets (only with
//! the `testkit` feature; not part of the gateway's API):
//!
//! - [`fuzzing`]: one entry point per untrusted-input parser, for `fuzz/` and the corpus
//!   replay test;
//! - [`tones`]: synthetic tones of known frequency and SNR in white Gaussian noise;
//! - [`offline`]: the gateway run offline into memory, for comparing its frames with a truth.

pub mod fuzzing;
pub mod offline;
pub mod tones;
