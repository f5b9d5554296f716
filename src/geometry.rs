//! Beam geometry (placeholder, being written).

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
