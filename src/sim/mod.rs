//! The simulated laser head: scenarios and synthesis.
//!
//! (Placeholder: filled in by the issue that owns this module.)

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
