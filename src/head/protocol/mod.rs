//! The laser-head wire protocol, recordings and the CSV Doppler form.
//!
//! Owns the byte layout of everything the laser head sends and everything we store:
//!
//! - [`record`]: one versioned, little-endian, CRC-protected *record* — Doppler frequencies,
//!   real samples or I/Q samples of every beam for one block. Decoding is a zero-copy
//!   [`RecordView`] over the caller's buffer; encoding appends to a caller's `Vec<u8>`.
//! - [`stream`]: framing — one record per UDP datagram, or a `u32` length prefix per record on
//!   byte streams (TCP, Unix socket, stdin, file).
//! - [`recording`]: a recording file (file header, then records each with a receive timestamp),
//!   read from any [`std::io::Read`] and written to any [`std::io::Write`].
//! - [`csv`]: the text form of Doppler records, `t_s,f1_hz,f2_hz,f3_hz`.
//! - [`asyncio`]: tokio versions of the stream framing, for the service (I/O only).
//!
//! The full specification, with a hex dump produced by this code, is
//! `docs/laser-head-protocol.md`. A Doppler record of three beams (100 bytes):
//!
//! ```text
//! 0000  54 4c 44 56 01 01 03 00 30 00 00 00 30 00 00 00  TLDV....0...0...
//! 0010  2a 00 00 00 00 00 00 00 00 e1 f5 05 00 00 00 00  *...............
//! 0020  00 00 00 00 d0 12 63 41 00 04 00 00 00 00 00 00  ......cA........
//! 0030  00 00 00 10 d0 12 53 c1 00 00 8c 41 01 00 00 00  ......S....A....
//! 0040  00 00 00 20 d0 12 53 41 00 00 90 41 01 00 00 00  ... ..SA...A....
//! 0050  00 00 00 f0 cf 12 53 41 00 00 82 41 03 00 00 00  ......SA...A....
//! 0060  9a 95 ca 68                                      ...h
//! ```
//!
//! Header: magic `TLDV`, version 1, kind 1 (Doppler), 3 beams, format 0, header length 48,
//! payload length 48, sequence 42, timestamp 0.1 s, fs 10 MHz, N 1024. Payload: per beam f64
//! Hz, f32 SNR dB, flags (valid, sign assumed), 3 zero bytes. Trailer: CRC-32.
//!
//! Encoding into a reused buffer and decoding without copying:
//!
//! ```
//! use tldv::head::protocol::{decode, encode_doppler, DopplerBeam, Meta};
//!
//! let meta = Meta { sequence: 1, timestamp_ns: 1_000_000, sample_rate_hz: 10e6, n: 1024 };
//! let beam = |f| DopplerBeam { frequency_hz: f, snr_db: 12.0, valid: true, sign_assumed: false };
//! let mut buf = Vec::new();
//! encode_doppler(&meta, &[beam(-4.1e6), beam(4.2e6), beam(4.0e6)], &mut buf)?;
//! let rec = decode(&buf)?;
//! assert_eq!(rec.doppler(1).map(|b| b.frequency_hz), Some(4.2e6));
//! buf[60] ^= 1; // a flipped bit
//! assert!(decode(&buf).unwrap_err().to_string().starts_with("wrong CRC-32"));
//! # Ok::<(), tldv::head::protocol::ProtocolError>(())
//! ```
//!
//! The codec is pure and synchronous: no sockets, no tokio (only [`asyncio`] touches tokio,
//! and only for reading and writing frames). The service wraps it.

pub mod asyncio;
pub mod csv;
pub mod record;
pub mod recording;
pub mod stream;

pub use record::{
    decode, encode_doppler, encode_samples, BeamSamples, DopplerBeam, Header, Meta, RecordKind,
    RecordView, SampleData, SampleFormat,
};

use thiserror::Error;

/// Record magic, the ASCII bytes `TLDV`.
pub(crate) const MAGIC: [u8; 4] = *b"TLDV";
/// The protocol version this code writes and reads.
pub const VERSION: u8 = 1;
/// Length of a version-1 record header in bytes.
pub const HEADER_LEN: usize = 48;
/// Length of the CRC-32 trailer in bytes.
pub(crate) const CRC_LEN: usize = 4;
/// Most beams a record may carry.
pub const MAX_BEAMS: usize = 8;
/// Most samples per beam a record may carry.
pub const MAX_N: u32 = 1 << 20;
/// Largest record (header + payload + CRC) accepted from a stream or a recording.
pub const MAX_RECORD_LEN: usize = 16 << 20;
/// Largest record that fits one UDP datagram over IPv4.
pub const MAX_DATAGRAM_LEN: usize = 65_507;

/// Errors of this module; each names what was wrong and where.
#[derive(Debug, Error, PartialEq)]
pub enum ProtocolError {
    /// The input ends before the structure does.
    #[error("truncated {what}: need {need} bytes, have {have}")]
    Truncated {
        /// What was being read (e.g. "record header").
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// A length exceeds its limit.
    #[error("oversized {what}: {len} bytes exceeds the limit of {limit}")]
    Oversized {
        /// What is too long.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The limit.
        limit: usize,
    },
    /// The first bytes are not the expected magic.
    #[error("bad magic {found:02x?}: expected {expected:02x?} ({what})")]
    BadMagic {
        /// Which magic ("record" or "recording file").
        what: &'static str,
        /// The bytes found.
        found: Vec<u8>,
        /// The bytes expected.
        expected: Vec<u8>,
    },
    /// The version is not one this code reads.
    #[error("unsupported {what} version {found} (this build reads version {supported})")]
    UnsupportedVersion {
        /// "record" or "recording file".
        what: &'static str,
        /// Version found.
        found: u32,
        /// Version supported.
        supported: u32,
    },
    /// The CRC-32 trailer does not match the bytes.
    #[error("wrong CRC-32: trailer says {expected:#010x}, bytes give {got:#010x}")]
    BadCrc {
        /// CRC in the trailer.
        expected: u32,
        /// CRC computed over header and payload.
        got: u32,
    },
    /// The header's length field is not the length of a version-1 header.
    #[error("header length field is {found}, version 1 headers are {HEADER_LEN} bytes")]
    BadHeaderLength {
        /// Value of the field.
        found: u16,
    },
    /// The beam count is 0 or more than `MAX_BEAMS`.
    #[error("beam count {0} is out of range 1..={MAX_BEAMS}")]
    BadBeamCount(usize),
    /// The samples per beam are 0 or more than `MAX_N` in a sample record.
    #[error("samples per beam N = {0} is out of range 1..={MAX_N}")]
    BadSampleCount(u64),
    /// The payload length does not match what the header implies.
    #[error("payload length {found} does not match {expected} implied by {why}")]
    PayloadLength {
        /// Payload length field or actual length.
        found: usize,
        /// Length implied by the header.
        expected: usize,
        /// How `expected` was computed, e.g. "3 beams × 1024 samples × 4 bytes (ci16)".
        why: String,
    },
    /// Unknown record kind code.
    #[error("unknown record kind {0} (1 = Doppler, 2 = real samples, 3 = I/Q samples)")]
    UnknownKind(u8),
    /// Unknown sample format code.
    #[error("unknown sample format {0} (0 = none, 1 = i16, 2 = f32, 3 = ci16, 4 = cf32)")]
    UnknownFormat(u8),
    /// The sample format does not fit the record kind.
    #[error("sample format {format} is not valid for a {kind} record")]
    FormatMismatch {
        /// Record kind name.
        kind: &'static str,
        /// Sample format name.
        format: &'static str,
    },
    /// A Doppler frequency is NaN or infinite.
    #[error("beam {beam}: Doppler frequency is {value}, not a finite number")]
    NonFiniteDoppler {
        /// 1-based beam number.
        beam: usize,
        /// The value.
        value: f64,
    },
    /// An SNR is NaN or infinite.
    #[error("beam {beam}: SNR is {value} dB, not a finite number")]
    NonFiniteSnr {
        /// 1-based beam number.
        beam: usize,
        /// The value.
        value: f32,
    },
    /// A floating-point sample is NaN or infinite.
    #[error("beam {beam} sample {index}: value is not a finite number")]
    NonFiniteSample {
        /// 1-based beam number.
        beam: usize,
        /// 0-based sample index within the beam.
        index: usize,
    },
    /// The sample rate is NaN, infinite or negative (or zero in a sample record).
    #[error("sample rate {0} Hz is invalid: must be finite and > 0 (≥ 0 for Doppler records)")]
    BadSampleRate(f64),
    /// A reserved field or bit is not zero.
    #[error("reserved {what} is {value:#x}, must be 0")]
    Reserved {
        /// Which field.
        what: &'static str,
        /// Its value.
        value: u64,
    },
    /// A CSV line could not be read.
    #[error("CSV line {line}, column {column}: {problem}")]
    Csv {
        /// 1-based line number.
        line: usize,
        /// Column name (from the header when known) or number.
        column: String,
        /// What is wrong.
        problem: String,
    },
    /// An I/O error of the underlying reader or writer.
    #[error("I/O error while {what}: {message}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The error message.
        message: String,
    },
}

impl ProtocolError {
    pub(crate) fn io(what: &'static str, e: &std::io::Error) -> Self {
        ProtocolError::Io {
            what,
            message: e.to_string(),
        }
    }
}

/// Classic hex dump: offset, 16 bytes in hex, ASCII (`.` for non-printable), one line per 16
/// bytes, each line ending in `\n`. Used by the protocol document and by tools.
pub fn hex_dump(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    for (i, chunk) in bytes.chunks(16).enumerate() {
        // Writing into a String cannot fail.
        let _ = write!(s, "{:04x} ", i * 16);
        for j in 0..16 {
            match chunk.get(j) {
                Some(b) => {
                    let _ = write!(s, " {b:02x}");
                }
                None => s.push_str("   "),
            }
        }
        s.push_str("  ");
        s.extend(chunk.iter().map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '.'
            }
        }));
        s.push('\n');
    }
    s
}
