//! Named physical values of the gateway output, and their mapping onto the DBC messages.
//!
//! [`GatewaySignals`] is what the solver side hands over, in SI-ish units and independent of
//! bytes; `None` means "not available on the bus" (validity bit cleared or `NA` raw value).
//! Every bus signal is declared once, in the table [`SIGNALS`]: its message and page, its
//! name, the range and resolution the DBC must give it, its validity bit and how it is
//! filled from [`GatewaySignals`]. [`GatewayEncoder`] is built once from the loaded
//! [`Database`]: it checks the [`requirements`] derived from the table (refusing a DBC that
//! lacks a signal, range or resolution, naming message and signal), resolves every entry
//! to signal indices, checks each is on its page, and then encodes a [`MessageKind`] into a
//! [`FrameBuf`] with no allocation, running the E2E alive counters itself.
//!
//! Adding a signal to an existing message: one [`SIGNALS`] entry plus the field it carries
//! in [`GatewaySignals`] (and the signal in `dbc/tldv.dbc`), e.g.
//!
//! ```text
//! spec(Angles, None, "YawRate", (-180.0, 180.0), 0.01, Some("YawRateValid"),
//!      Fill::Opt(|s| s.angles.yaw_rate_dps)),
//! ```
//!
//! Adding a message: a [`MessageKind`] variant (with its name in `message_name` and in
//! `ALL`), its entries in [`SIGNALS`] (with `page: Some(k)` for a multiplexed message, one
//! frame per page in page order), and its struct in [`GatewaySignals`]. The send plan and
//! `tldv check` pick it up from the DBC's cycle time.
//!
//! Frames per kind: Velocity, Angles, Distance, VelocityRaw, YawRate one each; Quality six
//! (pages 0 SNR/age, 1 σ, 2 output counters, 3 input counters, 4 line widths, 5 ambiguity); Doppler three
//! (one per beam); Info two (version, geometry); RefPoint one per reference point (the same
//! signals, its index in `RefPointIndex`: entries with a `…At` fill get the repetition number).
//!
//! [`HeadDopplerDecoder`] (in `head`) is the input side: `TLDV_HeadDoppler` frames from a laser head on
//! a sensor bus, e.g. beam 2 at +7.25 MHz, SNR 30 dB, valid, counter 5 (candump form):
//!
//! ```text
//! (1700000000.000100) can1 306#5150A06E00A00100
//! ```
//!
//! Files: `values` (the named values and [`MessageKind`]), `table` (the signal table and
//! the DBC requirements derived from it), `encoder` ([`GatewayEncoder`], [`FrameBuf`]),
//! `head` (the laser-head input message). Measurements are assembled from head frames by
//! `gateway::head_frames`, since they are a gateway type.

mod encoder;
mod head;
mod table;
mod values;

pub use encoder::{FrameBuf, GatewayEncoder};
pub use head::{head_requirements, HeadDoppler, HeadDopplerDecoder, HeadFrameError, HEAD_DOPPLER};
pub(crate) use table::{check_requirements, names};
pub use table::{requirements, requirements_of, Fill, SignalSpec, FUSED_SIGNALS, SIGNALS};
pub use values::*;

use crate::codec::{Database, DbcError, MessagePlan, MuxRole};

/// The DBC shipped with the gateway, embedded so the binary works from anywhere.
pub const DEFAULT_DBC: &str = include_str!("../../dbc/tldv.dbc");

fn msg_index(db: &Database, name: &str) -> Result<usize, DbcError> {
    db.messages()
        .iter()
        .position(|m| m.name == name)
        .ok_or_else(|| {
            DbcError::Requirements(vec![crate::codec::RequirementFailure::MissingMessage {
                message: name.into(),
            }])
        })
}

fn sig(m: &MessagePlan, name: &str) -> Result<usize, DbcError> {
    m.signal_index(name).ok_or_else(|| {
        DbcError::Requirements(vec![crate::codec::RequirementFailure::MissingSignal {
            message: m.name.clone(),
            signal: name.into(),
        }])
    })
}

/// The multiplexer switch (signal index, value) of the page on which signal `name` lives.
fn page_of(m: &MessagePlan, name: &str) -> Result<(usize, u64), DbcError> {
    let s = &m.signals[sig(m, name)?];
    match (s.mux, m.multiplexor) {
        (MuxRole::Multiplexed(value), Some(mux_signal)) => Ok((mux_signal, value)),
        _ => Err(DbcError::Layout {
            message: m.name.clone(),
            signal: name.into(),
            reason: "must be a multiplexed signal (mN) of this message".into(),
        }),
    }
}
