//! Frame sinks and sources: SocketCAN, candump logs, in-memory.
//!
//! (Placeholder: filled in by the issue that owns this module.)

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// Not implemented yet.
    #[error("not implemented yet")]
    NotImplemented,
}
