//! DBC loading and the compiled encode/decode plans, with AUTOSAR E2E Profile 11.
//!
//! A DBC is read once with `can-dbc` 10 (the newest release; its pest grammar parses every
//! file of cantools' test set and of opendbc that cantools loads strictly) from text decoded by
//! [`load`] (UTF-8 with or without BOM, else Windows-1252 via `encoding_rs`; CRLF), and
//! compiled into a [`Database`] of [`MessagePlan`]s: bit positions (Intel and Motorola, 1..64
//! bits, signed), factor/offset, IEEE float and double signals (`SIG_VALTYPE_`), limits,
//! multiplexing of any shape ([`mux`]: one `M` switch with `mN` pages, nested `mNM`
//! switches, several switches, `SG_MUL_VAL_` ranges), standard and extended IDs (J1939 PGN
//! IDs are extended IDs), CAN FD payloads up to 64 bytes, cantools' long names
//! (`SystemMessageLongSymbol`, `SystemSignalLongSymbol`); attributes it does not use stay in
//! the parsed DBC and are never an error. Vector's placeholder message
//! `VECTOR__INDEPENDENT_SIG_MSG` is skipped (debug log). Two kinds of database
//! ([`DbcKind`]): one the gateway sends with, held to its rules below, and one it only
//! decodes, which the gateway's rules never make fail. Encoding writes straight into a
//! [`CanFrame`]'s inline buffer: no allocation.
//!
//! Out-of-range rule (never wrap into a neighbour): a finite physical value outside the
//! signal's `[min, max]` (narrowed to what the raw field can hold; in a send database also
//! to exclude the NA raw value) **saturates** at the limit; NaN is **not available**: it writes the signal's `NA` raw value (a `VAL_` entry
//! described `NA`), and a signal without one cannot take NaN (an error). Validity bits are
//! the gateway's business (see `crate::signals`).
//!
//! E2E ([`e2e`]): messages with the `TLDV_E2EDataID` attribute ≥ 0 have an 8-bit `*_CRC`
//! signal on a byte boundary and a 4-bit `*_Counter`; [`MessagePlan::protect`] fills both.
//! A sample frame (`TLDV_Velocity`, vx = 12.34 m/s, counter 0), candump form:
//!
//! ```text
//! (1700000000.000000) vcan0 300#8510D20400000000
//! ```

pub(crate) mod bits;
pub(crate) mod demux;
pub mod e2e;
pub(crate) mod frame;
pub(crate) mod load;
pub(crate) mod mux;
pub(crate) mod plan;
pub(crate) mod require;

pub use bits::ByteOrder;
pub use frame::{make_id, raw_id, CanFrame};
pub use load::decode_text;
pub use mux::Selector;
pub use plan::{Database, E2eLayout, MessagePlan, MuxRole, SignalPlan, ValueKind};
pub use require::{RequirementFailure, SignalRequirement};

/// Which rules a DBC is held to (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DbcKind {
    /// The gateway sends with it: its requirements, NA/range rules and E2E apply.
    Send,
    /// Only decoded (a vehicle's DBC): loading never fails on the gateway's rules.
    Decode,
}

/// Errors loading a DBC: reading, parsing, compiling it and checking it against the
/// gateway's needs. A loaded [`Database`] never fails for these reasons again.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The DBC text could not be parsed (the parser's message: line, column and the line).
    #[error("DBC parse error: {0}")]
    Parse(can_dbc::DbcError),
    /// The DBC file could not be read.
    #[error("cannot read DBC {path}")]
    Read {
        /// File path.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A DBC feature this codec does not implement.
    #[error("DBC message {message} signal {signal}: {what} is not supported")]
    Unsupported {
        /// Message name.
        message: String,
        /// Signal name (empty for message-level features).
        signal: String,
        /// The feature.
        what: String,
    },
    /// A message or signal layout that cannot be encoded (does not fit, overlaps, ...).
    #[error("DBC message {message} {signal}: {reason}")]
    Layout {
        /// Message name.
        message: String,
        /// Signal name (empty for message-level problems).
        signal: String,
        /// What is wrong.
        reason: String,
    },
    /// The DBC lacks what the gateway needs (all failures listed).
    #[error("the DBC does not meet the gateway's needs:\n  {}", .0.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n  "))]
    Requirements(Vec<RequirementFailure>),
}

/// Errors encoding or decoding one frame with a loaded [`Database`].
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// NaN given for a signal with no not-available raw value.
    #[error("signal {signal} has no NA raw value, so a missing (NaN) value cannot be encoded")]
    NoNotAvailable {
        /// Signal name.
        signal: String,
    },
    /// A received frame is shorter than its message.
    #[error("{message}: frame has {len} bytes, message needs {need}")]
    ShortFrame {
        /// Message name.
        message: String,
        /// Bytes received.
        len: usize,
        /// Bytes the message has.
        need: usize,
    },
    /// A received frame's multiplexer value selects no page.
    #[error("{message}: multiplexer value {value} is not defined in the DBC")]
    UnknownMux {
        /// Message name.
        message: String,
        /// The value read.
        value: u64,
    },
    /// A value was given for a signal the message does not have.
    #[error("message {message} has no signal {signal}")]
    UnknownSignal {
        /// Message name.
        message: String,
        /// Signal name asked for.
        signal: String,
    },
    /// A frame for a different message was given to a decoder.
    #[error("frame ID {id:#X} is not {message}")]
    WrongId {
        /// Message expected.
        message: String,
        /// ID received.
        id: u32,
    },
}
