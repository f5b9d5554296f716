//! The laser-head wire protocol, recordings and the CSV Doppler form.
//!
//! (Placeholder: filled in by the issue that owns this module.)

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
