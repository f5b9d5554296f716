//! The owned, heap-free CAN frame passed between codec and bus.

use embedded_can::{ExtendedId, Id, StandardId};
use std::fmt;

/// Largest payload of any frame: CAN FD carries up to 64 bytes.
pub(crate) const MAX_DATA: usize = 64;

/// Payload lengths a CAN FD frame can have (the DLC 9..15 steps are 12, 16, 20, 24, 32, 48, 64).
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A CAN 2.0 or CAN FD frame: identifier, up to 64 data bytes inline, no heap.
///
/// Implements [`embedded_can::Frame`]. For FD frames [`embedded_can::Frame::dlc`] returns the
/// payload length in bytes (12, 16, ... 64), not the 4-bit DLC code.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: Id,
    len: u8,
    fd: bool,
    brs: bool,
    remote: bool,
    data: [u8; MAX_DATA],
}

impl CanFrame {
    /// A classic (≤ 8 bytes) or FD (any of `FD_LENGTHS`) data frame; `None` for a length no
    /// frame can have. Lengths ≤ 8 make a classic frame; use [`CanFrame::new_fd`] to force FD.
    pub fn new_data(id: Id, data: &[u8]) -> Option<Self> {
        Self::build(id, data, data.len() > 8)
    }

    /// A CAN FD data frame (FDF set), `brs` = bit-rate switch; `None` for an invalid FD length.
    pub fn new_fd(id: Id, data: &[u8], brs: bool) -> Option<Self> {
        let mut f = Self::build(id, data, true)?;
        f.brs = brs;
        Some(f)
    }

    fn build(id: Id, data: &[u8], fd: bool) -> Option<Self> {
        let ok = if fd {
            FD_LENGTHS.contains(&data.len())
        } else {
            data.len() <= 8
        };
        if !ok {
            return None;
        }
        let mut buf = [0u8; MAX_DATA];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            len: data.len() as u8,
            fd,
            brs: false,
            remote: false,
            data: buf,
        })
    }

    /// A zero-filled data frame of `len` bytes (FD if `len > 8` or `fd`).
    pub fn zeroed(id: Id, len: usize, fd: bool) -> Option<Self> {
        if len > MAX_DATA {
            return None;
        }
        Self::build(id, &[0u8; MAX_DATA][..len], fd || len > 8)
    }

    /// Whether this is a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        self.fd
    }

    /// Whether the FD bit-rate-switch flag is set.
    pub(crate) fn is_brs(&self) -> bool {
        self.brs
    }

    /// Payload length in bytes.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Mutable payload (exactly [`CanFrame::len`] bytes).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..usize::from(self.len)]
    }

    /// The identifier as a plain number (11 or 29 bits) and whether it is extended.
    pub fn raw_id(&self) -> (u32, bool) {
        raw_id(self.id)
    }
}

/// An [`Id`] as `(number, is_extended)`.
pub fn raw_id(id: Id) -> (u32, bool) {
    match id {
        Id::Standard(s) => (u32::from(s.as_raw()), false),
        Id::Extended(e) => (e.as_raw(), true),
    }
}

/// Build an [`Id`] from a number: `extended` selects 29-bit; `None` if out of range.
pub fn make_id(raw: u32, extended: bool) -> Option<Id> {
    if extended {
        ExtendedId::new(raw).map(Id::Extended)
    } else {
        u16::try_from(raw)
            .ok()
            .and_then(StandardId::new)
            .map(Id::Standard)
    }
}

impl embedded_can::Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Self::new_data(id.into(), data)
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        let mut f = Self::build(id.into(), &[], false)?;
        f.remote = true;
        f.len = dlc as u8;
        Some(f)
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use embedded_can::Frame;
        let (id, ext) = self.raw_id();
        write!(f, "CanFrame({}", if ext { "ext " } else { "" })?;
        write!(f, "{id:#X}")?;
        if self.remote {
            return write!(f, " remote dlc={})", self.len);
        }
        write!(f, "{} ", if self.fd { " fd" } else { "" })?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        write!(f, ")")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::Frame;

    #[test]
    fn classic_and_fd_lengths() {
        let id = make_id(0x123, false).unwrap();
        assert!(CanFrame::new_data(id, &[0; 8]).is_some_and(|f| !f.is_fd()));
        assert!(CanFrame::new_data(id, &[0; 12]).is_some_and(|f| f.is_fd()));
        assert!(CanFrame::new_data(id, &[0; 9]).is_none());
        assert!(CanFrame::new_data(id, &[0; 65]).is_none());
        assert!(CanFrame::zeroed(id, 64, false).is_some_and(|f| f.len() == 64));
        assert!(CanFrame::zeroed(id, 65, false).is_none());
        let r = CanFrame::new_remote(id, 4).unwrap();
        assert!(r.is_remote_frame() && r.dlc() == 4 && r.data().is_empty());
    }

    #[test]
    fn ids() {
        assert_eq!(make_id(0x800, false), None);
        assert_eq!(
            make_id(0x1FFF_FFFF, true).map(raw_id),
            Some((0x1FFF_FFFF, true))
        );
        assert_eq!(make_id(0x2000_0000, true), None);
    }
}
