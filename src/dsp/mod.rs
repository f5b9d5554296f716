//! Per-beam Doppler frequency estimation from raw samples.
//!
//! (Placeholder: filled in by the issue that owns this module.)

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum DspError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
