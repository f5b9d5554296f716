//! SocketCAN sink and source (Linux raw CAN sockets, CAN FD enabled).
//!
//! The sink is a plain non-blocking socket: `send` never waits. When the interface's
//! transmit queue is full Linux answers `ENOBUFS` (CAN sockets do not sleep on a full
//! device queue the way stream sockets do), occasionally `EAGAIN` when the socket's own send
//! buffer is full; both become [`BusError::WouldBlock`]: the frame is dropped and counted,
//! the next cycle sends fresh data. Raising `txqueuelen` (`ip link set can0 txqueuelen
//! 1000`) makes that rarer. `ENETDOWN`, `ENODEV`, `ENXIO` become
//! [`BusError::InterfaceDown`]: the service reopens the socket with back-off.
//!
//! The sink's socket also receives the interface's error frames (error mask
//! [`super::health::ERROR_MASK`], all data frames filtered out): [`FrameSink::poll_health`]
//! reads them without blocking into [`super::health::BusHealth`] (bus-off, error passive,
//! restarts → `TLDV_Quality.State`).
//!
//! The source is async (tokio) for the service's CAN input and `tldv dump IFACE`.
//! Not testable on this project's CI host (its kernel has no CAN); a vcan test runs in a VM.

use super::health::BusHealth;
use super::{BusError, FrameSink, Timestamp};
use crate::codec::CanFrame;
use ::socketcan::{
    id::FdFlags, CanAnyFrame, CanDataFrame, CanFdFrame, CanRemoteFrame, EmbeddedFrame, Socket,
    SocketOptions,
};
use std::io;
use std::time::Instant;

/// Map an OS error of interface `iface` to the bus error the caller acts on.
pub(crate) fn map_io(iface: &str, what: &str, e: io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS) | Some(libc::EAGAIN) => BusError::WouldBlock,
        Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO) => BusError::InterfaceDown {
            iface: iface.to_string(),
            source: e,
        },
        _ if e.kind() == io::ErrorKind::WouldBlock => BusError::WouldBlock,
        _ => BusError::Io {
            context: format!("{what} on CAN interface {iface}"),
            source: e,
        },
    }
}

/// Convert a codec frame to a socketcan frame.
pub(crate) fn to_socketcan(f: &CanFrame) -> Result<CanAnyFrame, BusError> {
    use embedded_can::Frame;
    let bad = || BusError::BadFrame(format!("{f:?}"));
    if f.is_remote_frame() {
        return CanRemoteFrame::new_remote(f.id(), f.dlc())
            .map(CanAnyFrame::Remote)
            .ok_or_else(bad);
    }
    if f.is_fd() {
        let flags = if f.is_brs() {
            FdFlags::BRS
        } else {
            FdFlags::empty()
        };
        return CanFdFrame::with_flags(f.id(), f.data(), flags)
            .map(CanAnyFrame::Fd)
            .ok_or_else(bad);
    }
    CanDataFrame::new(f.id(), f.data())
        .map(CanAnyFrame::Normal)
        .ok_or_else(bad)
}

/// Convert a socketcan frame to a codec frame; error frames become [`BusError::ErrorFrame`].
pub(crate) fn from_socketcan(f: &CanAnyFrame) -> Result<CanFrame, BusError> {
    let bad = || BusError::BadFrame(format!("{f:?}"));
    match f {
        CanAnyFrame::Normal(d) => {
            CanFrame::new_data(EmbeddedFrame::id(d), EmbeddedFrame::data(d)).ok_or_else(bad)
        }
        CanAnyFrame::Remote(r) => <CanFrame as embedded_can::Frame>::new_remote(
            EmbeddedFrame::id(r),
            EmbeddedFrame::dlc(r),
        )
        .ok_or_else(bad),
        CanAnyFrame::Fd(d) => {
            CanFrame::new_fd(EmbeddedFrame::id(d), EmbeddedFrame::data(d), d.is_brs())
                .ok_or_else(bad)
        }
        CanAnyFrame::Error(e) => Err(BusError::ErrorFrame(e.error_bits())),
    }
}

/// Non-blocking SocketCAN transmitter.
pub struct SocketCanSink {
    sock: ::socketcan::CanFdSocket,
    iface: String,
}

impl SocketCanSink {
    /// Open `iface` (e.g. `vcan0`), FD frames enabled, non-blocking. Our own frames are not
    /// looped back to this socket.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let sock =
            ::socketcan::CanFdSocket::open(iface).map_err(|e| map_io(iface, "opening", e))?;
        sock.set_nonblocking(true)
            .map_err(|e| map_io(iface, "setting non-blocking", e))?;
        sock.set_recv_own_msgs(false)
            .map_err(|e| map_io(iface, "configuring", e))?;
        // Receive error frames only: no data frame fills this socket's receive queue.
        sock.set_filter_drop_all()
            .and_then(|()| sock.set_error_filter(super::health::ERROR_MASK))
            .map_err(|e| map_io(iface, "subscribing to error frames", e))?;
        Ok(Self {
            sock,
            iface: iface.to_string(),
        })
    }

    /// Interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }
}

impl FrameSink for SocketCanSink {
    fn send(&mut self, frame: &CanFrame, _at: Timestamp) -> Result<(), BusError> {
        let f = to_socketcan(frame)?;
        self.sock
            .write_frame(&f)
            .map_err(|e| map_io(&self.iface, "sending", e))
    }

    fn poll_health(&mut self, health: &mut BusHealth, now: Instant) {
        // Bounded, so a babbling controller cannot hold up the send path.
        for _ in 0..MAX_ERROR_FRAMES_PER_POLL {
            match self.sock.read_frame() {
                Ok(f) => feed_error_frame(&self.iface, &f, health, now),
                // WouldBlock: nothing pending. Any other error (interface down) shows on
                // the next send, which handles it.
                Err(_) => return,
            }
        }
    }
}

/// Most error frames read per [`FrameSink::poll_health`] call.
pub(crate) const MAX_ERROR_FRAMES_PER_POLL: usize = 64;

/// Feed one frame read from the output socket to `health` (data frames are ignored: the
/// socket's filter drops them anyway).
pub fn feed_error_frame(iface: &str, f: &CanAnyFrame, health: &mut BusHealth, now: Instant) {
    if let CanAnyFrame::Error(e) = f {
        health.on_error(iface, &e.into_error(), now);
    }
}

/// Async SocketCAN receiver (tokio), classic and FD frames.
pub struct SocketCanSource {
    sock: ::socketcan::tokio::CanFdSocket,
    iface: String,
}

impl SocketCanSource {
    /// Open `iface`; must be called inside a tokio runtime.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let sock = ::socketcan::tokio::CanFdSocket::open(iface)
            .map_err(|e| map_io(iface, "opening", e))?;
        Ok(Self {
            sock,
            iface: iface.to_string(),
        })
    }

    /// Interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Have the kernel deliver only data frames with identifier `id` (standard or
    /// extended, as `id` is): the rest of a shared bus's traffic then never wakes the
    /// reader.
    pub fn accept_only(&self, id: embedded_can::Id) -> Result<(), BusError> {
        let (raw, extended) = crate::codec::raw_id(id);
        let (flag, mask) = if extended {
            (libc::CAN_EFF_FLAG, libc::CAN_EFF_MASK)
        } else {
            (0, libc::CAN_SFF_MASK)
        };
        // The frame format and RTR bits are compared too: data frames of this format only.
        let filter =
            ::socketcan::CanFilter::new(raw | flag, mask | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG);
        self.sock
            .set_filters(&[filter])
            .map_err(|e| map_io(&self.iface, "setting the receive filter", e))
    }

    /// Next frame and its arrival time (system clock at wake-up).
    pub async fn recv(&mut self) -> Result<(CanFrame, Timestamp), BusError> {
        let f = self
            .sock
            .read_frame()
            .await
            .map_err(|e| map_io(&self.iface, "receiving", e))?;
        Ok((from_socketcan(&f)?, Timestamp::now()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::make_id;

    #[test]
    fn errno_mapping() {
        let e = |n| io::Error::from_raw_os_error(n);
        assert!(matches!(
            map_io("can0", "x", e(libc::ENOBUFS)),
            BusError::WouldBlock
        ));
        assert!(matches!(
            map_io("can0", "x", e(libc::EAGAIN)),
            BusError::WouldBlock
        ));
        assert!(matches!(
            map_io("can0", "x", e(libc::ENETDOWN)),
            BusError::InterfaceDown { .. }
        ));
        assert!(matches!(
            map_io("can0", "x", e(libc::ENODEV)),
            BusError::InterfaceDown { .. }
        ));
        let other = map_io("can0", "sending", e(libc::EINVAL)).to_string();
        assert!(other.contains("sending on CAN interface can0"), "{other}");
    }

    #[test]
    fn frame_conversion_roundtrip() {
        let id = make_id(0x1234_5678, true).unwrap();
        for f in [
            CanFrame::new_data(id, &[1, 2, 3]).unwrap(),
            CanFrame::new_fd(id, &[7; 12], true).unwrap(),
            <CanFrame as embedded_can::Frame>::new_remote(id, 3).unwrap(),
        ] {
            assert_eq!(from_socketcan(&to_socketcan(&f).unwrap()).unwrap(), f);
        }
    }
}
