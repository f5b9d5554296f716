//! The application layer: the configuration file and what is built from it.
//!
//! - [`config`]: the TOML file → typed, validated settings;
//! - [`assemble`]: a validated config → the gateway's components and the offline run;
//! - [`heads`]: `[[heads]]` and `[fusion]`, several heads on one body;
//! - [`merge`]: several heads' records in head-time order (fast pace);
//! - [`ip_range`]: the address ranges of `input.allowed_senders`;
//! - [`design`]: design metrics of a geometry and a sampling plan (`tldv design`, `tldv check`).

pub mod assemble;
pub mod config;
pub use config::heads;
pub mod design;
pub mod ip_range;
pub mod merge;
