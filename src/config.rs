//! The service configuration file (TOML).
//!
//! (Placeholder: filled in by the issue that owns this module.)

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
