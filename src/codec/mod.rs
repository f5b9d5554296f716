//! DBC loading and the compiled encode/decode plans, with AUTOSAR E2E.
//!
//! (Placeholder: filled in by the issue that owns this module.)

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
