//! Velocity solution (placeholder, being written).

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
