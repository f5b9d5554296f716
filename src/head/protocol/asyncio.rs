//! Async (tokio) versions of the stream framing in [`super::stream`], for the service.
//!
//! Same wire form (a little-endian `u32` length, then the record) and the same errors; only
//! the I/O is async. Decoding stays in the pure, synchronous [`super::decode`].

use super::stream::{check_body, check_len, parse_prefix, PREFIX_LEN};
use super::ProtocolError;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

async fn read_full<R: AsyncRead + Unpin + ?Sized>(
    r: &mut R,
    buf: &mut [u8],
    what: &'static str,
) -> Result<usize, ProtocolError> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]).await {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(ProtocolError::io(what, &e)),
        }
    }
    Ok(got)
}

/// Read one length-prefixed record into `buf`; `Ok(false)` at a clean end of stream.
/// See [`super::stream::read_framed`].
pub async fn read_framed_async<R: AsyncRead + Unpin + ?Sized>(
    r: &mut R,
    buf: &mut Vec<u8>,
) -> Result<bool, ProtocolError> {
    let mut prefix = [0u8; PREFIX_LEN];
    let got = read_full(r, &mut prefix, "reading a frame length").await?;
    let Some(len) = parse_prefix(&prefix, got)? else {
        return Ok(false);
    };
    buf.clear();
    buf.resize(len, 0);
    let got = read_full(r, buf, "reading a framed record").await?;
    check_body(len, got)
}

/// Write `record` with its length prefix. See [`super::stream::write_framed`].
pub async fn write_framed_async<W: AsyncWrite + Unpin + ?Sized>(
    w: &mut W,
    record: &[u8],
) -> Result<(), ProtocolError> {
    check_len(record.len())?;
    let len = (record.len() as u32).to_le_bytes();
    w.write_all(&len)
        .await
        .map_err(|e| ProtocolError::io("writing a framed record", &e))?;
    w.write_all(record)
        .await
        .map_err(|e| ProtocolError::io("writing a framed record", &e))
}
