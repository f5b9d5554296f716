//! The application layer: the configuration file and what is built from it.
//!
//! - [`config`]: the TOML file → typed, validated settings;
//! - [`assemble`]: a validated config → the gateway's components and the offline run;
//! - [`design`]: design metrics of a geometry and a sampling plan (`tldv design`, `tldv check`).

pub mod assemble;
pub mod config;
pub mod design;
