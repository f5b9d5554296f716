//! The crate-wide error: one variant per module, each wrapping that module's own error enum.

use thiserror::Error;

/// Any error the library can return. Binaries add context with `anyhow`.
#[derive(Debug, Error)]
pub enum Error {
    /// Bad beam geometry or attitude.
    #[error(transparent)]
    Geometry(#[from] crate::geometry::GeometryError),
    /// A design computation got bad parameters.
    #[error(transparent)]
    Design(#[from] crate::design::DesignError),
    /// Velocity solution failed.
    #[error(transparent)]
    Solve(#[from] crate::solve::SolveError),
    /// Frequency estimation failed.
    #[error(transparent)]
    Dsp(#[from] crate::dsp::DspError),
    /// A laser-head record or recording could not be decoded.
    #[error(transparent)]
    Protocol(#[from] crate::protocol::ProtocolError),
    /// A simulator scenario is invalid.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// The DBC file or a frame could not be encoded/decoded.
    #[error(transparent)]
    Codec(#[from] crate::codec::CodecError),
    /// The CAN bus or a candump log failed.
    #[error(transparent)]
    Bus(#[from] crate::bus::BusError),
    /// The configuration file is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::plots::PlotError),
    /// The service stopped on an error.
    #[error(transparent)]
    Service(#[from] crate::service::ServiceError),
    /// An I/O error outside any module's own handling.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// Result with the crate error.
pub type Result<T, E = Error> = std::result::Result<T, E>;
