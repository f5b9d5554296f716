//! Framing of records on byte streams (TCP, Unix socket, stdin, file).
//!
//! On a datagram transport (UDP) a datagram is exactly one record: pass it to
//! [`super::decode`]. On a byte stream each record is preceded by its length as a
//! little-endian `u32`:
//!
//! ```text
//! 64 00 00 00  54 4c 44 56 01 01 03 00 …   (100-byte Doppler record follows)
//! ```
//!
//! [`read_framed`] reads one frame from any [`Read`]; [`split_frame`] finds one frame at the
//! start of a buffer, for callers that fill their own buffer asynchronously.

use super::{ProtocolError, MAX_RECORD_LEN};
use std::io::{ErrorKind, Read, Write};

/// Length of the frame prefix.
pub(crate) const PREFIX_LEN: usize = 4;

pub(crate) fn check_len(len: usize) -> Result<usize, ProtocolError> {
    if len > MAX_RECORD_LEN {
        return Err(ProtocolError::Oversized {
            what: "framed record",
            len,
            limit: MAX_RECORD_LEN,
        });
    }
    Ok(len)
}

/// Write `record` with its length prefix.
pub fn write_framed<W: Write + ?Sized>(w: &mut W, record: &[u8]) -> Result<(), ProtocolError> {
    check_len(record.len())?;
    let len = (record.len() as u32).to_le_bytes();
    w.write_all(&len)
        .and_then(|()| w.write_all(record))
        .map_err(|e| ProtocolError::io("writing a framed record", &e))
}

/// Read exactly `buf.len()` bytes; returns how many were read before EOF (== len on success).
pub(crate) fn read_full<R: Read + ?Sized>(
    r: &mut R,
    buf: &mut [u8],
    what: &'static str,
) -> Result<usize, ProtocolError> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(ProtocolError::io(what, &e)),
        }
    }
    Ok(got)
}

/// Read one length-prefixed record into `buf` (replacing its contents).
///
/// Returns `Ok(false)` at a clean end of stream (EOF before the first prefix byte), `Ok(true)`
/// when `buf` holds a record (not yet decoded: call [`super::decode`]). EOF inside a frame is
/// [`ProtocolError::Truncated`]; an announced length above [`MAX_RECORD_LEN`] is
/// [`ProtocolError::Oversized`] and nothing is allocated for it.
pub fn read_framed<R: Read + ?Sized>(r: &mut R, buf: &mut Vec<u8>) -> Result<bool, ProtocolError> {
    let mut prefix = [0u8; PREFIX_LEN];
    let got = read_full(r, &mut prefix, "reading a frame length")?;
    let Some(len) = parse_prefix(&prefix, got)? else {
        return Ok(false);
    };
    buf.clear();
    buf.resize(len, 0);
    let got = read_full(r, buf, "reading a framed record")?;
    check_body(len, got)
}

/// The record length a prefix announces: `Ok(None)` when no prefix byte was read (clean end
/// of stream), an error when the prefix is cut short or the length is oversized.
pub(crate) fn parse_prefix(
    prefix: &[u8; PREFIX_LEN],
    got: usize,
) -> Result<Option<usize>, ProtocolError> {
    if got == 0 {
        return Ok(None);
    }
    if got < PREFIX_LEN {
        return Err(ProtocolError::Truncated {
            what: "frame length prefix",
            need: PREFIX_LEN,
            have: got,
        });
    }
    check_len(u32::from_le_bytes(*prefix) as usize).map(Some)
}

/// `Ok(true)` when the whole announced record was read.
pub(crate) fn check_body(len: usize, got: usize) -> Result<bool, ProtocolError> {
    if got < len {
        return Err(ProtocolError::Truncated {
            what: "framed record",
            need: len,
            have: got,
        });
    }
    Ok(true)
}

/// Find one frame at the start of `buf`: `Ok(Some((record, consumed)))` when complete,
/// `Ok(None)` when more bytes are needed, an error when the announced length is oversized.
pub fn split_frame(buf: &[u8]) -> Result<Option<(&[u8], usize)>, ProtocolError> {
    if buf.len() < PREFIX_LEN {
        return Ok(None);
    }
    let len = check_len(u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as usize)?;
    let end = PREFIX_LEN + len;
    if buf.len() < end {
        return Ok(None);
    }
    Ok(Some((&buf[PREFIX_LEN..end], end)))
}
