//! One laser-head record: layout, zero-copy decoding and encoding into a caller's buffer.
//!
//! Layout (all little-endian; offsets in bytes):
//!
//! ```text
//!  0  magic        [u8; 4]  "TLDV"
//!  4  version      u8       1
//!  5  kind         u8       1 Doppler | 2 real samples | 3 I/Q samples
//!  6  beam_count   u8       1..=8
//!  7  format       u8       0 none (Doppler) | 1 i16 | 2 f32 | 3 ci16 | 4 cf32
//!  8  header_len   u16      48
//! 10  reserved     u16      0
//! 12  payload_len  u32
//! 16  sequence     u64      per-head counter, +1 per record
//! 24  timestamp_ns u64      head clock at the first sample of the block
//! 32  sample_rate  f64      Hz
//! 40  n            u32      samples per beam (Doppler: block length used, informative)
//! 44  reserved     u32      0
//! 48  payload
//!  …  crc32        u32      CRC-32/ISO-HDLC of bytes 0 .. 48 + payload_len
//! ```
//!
//! Doppler payload: per beam 16 bytes — `f64` frequency (Hz, signed), `f32` SNR (dB),
//! `u8` flags (bit 0 valid, bit 1 sign assumed, bit 2 no SNR: the source measured none, the
//! SNR field is 0 and reads as NaN), 3 zero bytes. Sample payload: beam-major,
//! beam 1's N samples, then beam 2's, …; complex samples are I then Q.

use super::{ProtocolError, CRC_LEN, HEADER_LEN, MAGIC, MAX_BEAMS, MAX_N, MAX_RECORD_LEN, VERSION};
use num_complex::Complex;

/// The trailer's CRC: CRC-32/ISO-HDLC (the zlib/Ethernet CRC), computed by `crc32fast`
/// (carry-less multiply where the CPU has it). The table-driven `crc` crate used before took
/// about 48 µs of every 12 KB sample record, more than the DSP (docs/performance.md).
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// Bytes per beam in a Doppler payload.
pub const DOPPLER_BEAM_LEN: usize = 16;

/// Flag bit: the beam's frequency is valid.
pub(crate) const FLAG_VALID: u8 = 0x01;
/// Flag bit: the frequency's sign was assumed (real unsigned sampling), not measured.
pub(crate) const FLAG_SIGN_ASSUMED: u8 = 0x02;
/// Flag bit: the source gives no SNR (e.g. an LDV processor's serial lines); the SNR field
/// is 0 on the wire and [`DopplerBeam::snr_db`] is NaN ("not available" on the bus).
pub(crate) const FLAG_NO_SNR: u8 = 0x04;

/// What a record carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordKind {
    /// Per-beam Doppler frequencies with SNR and flags.
    Doppler = 1,
    /// Real samples (format i16 or f32).
    RealSamples = 2,
    /// Complex I/Q samples (format ci16 or cf32).
    IqSamples = 3,
}

impl RecordKind {
    /// Kind from its wire code.
    pub(crate) fn from_code(code: u8) -> Result<Self, ProtocolError> {
        match code {
            1 => Ok(RecordKind::Doppler),
            2 => Ok(RecordKind::RealSamples),
            3 => Ok(RecordKind::IqSamples),
            c => Err(ProtocolError::UnknownKind(c)),
        }
    }

    /// Human name, as used in error messages.
    pub fn name(self) -> &'static str {
        match self {
            RecordKind::Doppler => "Doppler",
            RecordKind::RealSamples => "real-samples",
            RecordKind::IqSamples => "I/Q-samples",
        }
    }
}

/// How samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleFormat {
    /// No samples (Doppler records).
    None = 0,
    /// Real, signed 16-bit integer.
    I16 = 1,
    /// Real, IEEE-754 single.
    F32 = 2,
    /// Complex, I then Q, each signed 16-bit.
    Ci16 = 3,
    /// Complex, I then Q, each IEEE-754 single.
    Cf32 = 4,
}

impl SampleFormat {
    /// Format from its wire code.
    pub(crate) fn from_code(code: u8) -> Result<Self, ProtocolError> {
        match code {
            0 => Ok(SampleFormat::None),
            1 => Ok(SampleFormat::I16),
            2 => Ok(SampleFormat::F32),
            3 => Ok(SampleFormat::Ci16),
            4 => Ok(SampleFormat::Cf32),
            c => Err(ProtocolError::UnknownFormat(c)),
        }
    }

    /// Bytes per sample.
    pub(crate) fn sample_len(self) -> usize {
        match self {
            SampleFormat::None => 0,
            SampleFormat::I16 => 2,
            SampleFormat::F32 | SampleFormat::Ci16 => 4,
            SampleFormat::Cf32 => 8,
        }
    }

    /// Lower-case name (`i16`, `f32`, `ci16`, `cf32`, `none`).
    pub fn name(self) -> &'static str {
        match self {
            SampleFormat::None => "none",
            SampleFormat::I16 => "i16",
            SampleFormat::F32 => "f32",
            SampleFormat::Ci16 => "ci16",
            SampleFormat::Cf32 => "cf32",
        }
    }

    /// Whether samples are complex.
    pub fn is_complex(self) -> bool {
        matches!(self, SampleFormat::Ci16 | SampleFormat::Cf32)
    }

    fn fits(self, kind: RecordKind) -> bool {
        matches!(
            (kind, self),
            (RecordKind::Doppler, SampleFormat::None)
                | (
                    RecordKind::RealSamples,
                    SampleFormat::I16 | SampleFormat::F32
                )
                | (
                    RecordKind::IqSamples,
                    SampleFormat::Ci16 | SampleFormat::Cf32
                )
        )
    }
}

/// The decoded header of a record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    /// What the record carries.
    pub kind: RecordKind,
    /// Number of beams (1..=8).
    pub beam_count: u8,
    /// Sample format (`None` for Doppler records).
    pub format: SampleFormat,
    /// Per-head sequence number.
    pub sequence: u64,
    /// Head clock at the first sample of the block, ns.
    pub timestamp_ns: u64,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Samples per beam (for Doppler records: the block length used, informative).
    pub n: u32,
    /// Payload length in bytes.
    pub payload_len: u32,
}

/// The fields of a header the encoder cannot derive from the payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Meta {
    /// Per-head sequence number.
    pub sequence: u64,
    /// Head clock at the first sample of the block, ns.
    pub timestamp_ns: u64,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Samples per beam (for Doppler records: informative).
    pub n: u32,
}

/// One beam of a Doppler record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DopplerBeam {
    /// Signed Doppler frequency, Hz (finite; 0 by convention when invalid).
    pub frequency_hz: f64,
    /// Signal-to-noise ratio, dB: finite, or NaN when the source gives none (flag bit 2 on
    /// the wire, "not available" on the bus).
    pub snr_db: f32,
    /// Whether the frequency is a measurement to trust.
    pub valid: bool,
    /// Whether the sign was assumed (real unsigned sampling) rather than measured.
    pub sign_assumed: bool,
}

/// Samples of all beams, beam-major, for the encoder.
#[derive(Debug, Clone, Copy)]
pub enum SampleData<'a> {
    /// Real i16.
    I16(&'a [i16]),
    /// Real f32.
    F32(&'a [f32]),
    /// Complex i16.
    Ci16(&'a [Complex<i16>]),
    /// Complex f32.
    Cf32(&'a [Complex<f32>]),
}

impl SampleData<'_> {
    fn format(&self) -> SampleFormat {
        match self {
            SampleData::I16(_) => SampleFormat::I16,
            SampleData::F32(_) => SampleFormat::F32,
            SampleData::Ci16(_) => SampleFormat::Ci16,
            SampleData::Cf32(_) => SampleFormat::Cf32,
        }
    }

    fn len(&self) -> usize {
        match self {
            SampleData::I16(s) => s.len(),
            SampleData::F32(s) => s.len(),
            SampleData::Ci16(s) => s.len(),
            SampleData::Cf32(s) => s.len(),
        }
    }
}

/// A decoded record borrowing its payload from the input buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordView<'a> {
    /// The header.
    pub header: Header,
    payload: &'a [u8],
}

fn rd_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn rd_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn rd_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}
fn rd_f32(b: &[u8], at: usize) -> f32 {
    f32::from_bits(rd_u32(b, at))
}
fn rd_f64(b: &[u8], at: usize) -> f64 {
    f64::from_bits(rd_u64(b, at))
}

/// Check the header fields and return the payload length they imply. Allocates nothing: the
/// explanation for an error message is built only when needed ([`payload_derivation`]).
fn expected_payload(
    kind: RecordKind,
    beams: usize,
    format: SampleFormat,
    n: u32,
) -> Result<usize, ProtocolError> {
    if beams == 0 || beams > MAX_BEAMS {
        return Err(ProtocolError::BadBeamCount(beams));
    }
    if !format.fits(kind) {
        return Err(ProtocolError::FormatMismatch {
            kind: kind.name(),
            format: format.name(),
        });
    }
    // For Doppler records too (the block length they came from): the protocol says
    // 1 ..= 2²⁰ for every kind; n = 0 and n = 2³¹ were accepted in Doppler records.
    check_sample_count(n)?;
    if kind == RecordKind::Doppler {
        return Ok(beams * DOPPLER_BEAM_LEN);
    }
    Ok(beams * n as usize * format.sample_len())
}

fn check_sample_count(n: u32) -> Result<(), ProtocolError> {
    if n == 0 || n > MAX_N {
        return Err(ProtocolError::BadSampleCount(u64::from(n)));
    }
    Ok(())
}

/// How [`expected_payload`] derived its length, for error messages.
fn payload_derivation(kind: RecordKind, beams: usize, format: SampleFormat, n: u32) -> String {
    if kind == RecordKind::Doppler {
        format!("{beams} beams × {DOPPLER_BEAM_LEN} bytes (Doppler)")
    } else {
        format!(
            "{beams} beams × {n} samples × {} bytes ({})",
            format.sample_len(),
            format.name()
        )
    }
}

fn check_sample_rate(kind: RecordKind, fs: f64) -> Result<(), ProtocolError> {
    let ok = fs.is_finite()
        && if kind == RecordKind::Doppler {
            fs >= 0.0
        } else {
            fs > 0.0
        };
    if ok {
        Ok(())
    } else {
        Err(ProtocolError::BadSampleRate(fs))
    }
}

/// Decode one record occupying exactly `bytes` (e.g. a UDP datagram).
///
/// Checks, in order: length (at most [`MAX_RECORD_LEN`]), magic, version, header length, kind, format, beam count, N,
/// payload length, CRC, reserved fields, then the payload values (finite Doppler and SNR,
/// known flags, finite float samples). The payload is borrowed, not copied.
pub fn decode(bytes: &[u8]) -> Result<RecordView<'_>, ProtocolError> {
    if bytes.len() > MAX_RECORD_LEN {
        return Err(ProtocolError::Oversized {
            what: "record",
            len: bytes.len(),
            limit: MAX_RECORD_LEN,
        });
    }
    if bytes.len() < HEADER_LEN + CRC_LEN {
        return Err(ProtocolError::Truncated {
            what: "record header",
            need: HEADER_LEN + CRC_LEN,
            have: bytes.len(),
        });
    }
    if bytes[0..4] != MAGIC {
        return Err(ProtocolError::BadMagic {
            what: "record",
            found: bytes[0..4].to_vec(),
            expected: MAGIC.to_vec(),
        });
    }
    if bytes[4] != VERSION {
        return Err(ProtocolError::UnsupportedVersion {
            what: "record",
            found: u32::from(bytes[4]),
            supported: u32::from(VERSION),
        });
    }
    let header_len = rd_u16(bytes, 8);
    if usize::from(header_len) != HEADER_LEN {
        return Err(ProtocolError::BadHeaderLength { found: header_len });
    }
    let kind = RecordKind::from_code(bytes[5])?;
    let format = SampleFormat::from_code(bytes[7])?;
    let beams = usize::from(bytes[6]);
    let n = rd_u32(bytes, 40);
    let payload_len = rd_u32(bytes, 12) as usize;
    let expected = expected_payload(kind, beams, format, n)?;
    let why = || payload_derivation(kind, beams, format, n);
    if payload_len != expected {
        return Err(ProtocolError::PayloadLength {
            found: payload_len,
            expected,
            why: why(),
        });
    }
    let total = HEADER_LEN + payload_len + CRC_LEN;
    if bytes.len() < total {
        return Err(ProtocolError::Truncated {
            what: "record",
            need: total,
            have: bytes.len(),
        });
    }
    if bytes.len() > total {
        return Err(ProtocolError::PayloadLength {
            found: bytes.len() - HEADER_LEN - CRC_LEN,
            expected,
            why: format!("{}; the input has trailing bytes", why()),
        });
    }
    let body = &bytes[..HEADER_LEN + payload_len];
    let expected_crc = rd_u32(bytes, HEADER_LEN + payload_len);
    let got = crc32(body);
    if got != expected_crc {
        return Err(ProtocolError::BadCrc {
            expected: expected_crc,
            got,
        });
    }
    let reserved = [
        ("header bytes 10..12", u64::from(rd_u16(bytes, 10))),
        ("header bytes 44..48", u64::from(rd_u32(bytes, 44))),
    ];
    for (what, value) in reserved {
        if value != 0 {
            return Err(ProtocolError::Reserved { what, value });
        }
    }
    let sample_rate_hz = rd_f64(bytes, 32);
    check_sample_rate(kind, sample_rate_hz)?;
    let header = Header {
        kind,
        beam_count: bytes[6],
        format,
        sequence: rd_u64(bytes, 16),
        timestamp_ns: rd_u64(bytes, 24),
        sample_rate_hz,
        n,
        payload_len: payload_len as u32,
    };
    let view = RecordView {
        header,
        payload: &bytes[HEADER_LEN..HEADER_LEN + payload_len],
    };
    view.check_payload()?;
    Ok(view)
}

fn check_doppler_beam(beam: usize, d: &DopplerBeam) -> Result<(), ProtocolError> {
    if !d.frequency_hz.is_finite() {
        return Err(ProtocolError::NonFiniteDoppler {
            beam,
            value: d.frequency_hz,
        });
    }
    // NaN: no SNR (flag bit 2); an infinite one is an error.
    if d.snr_db.is_infinite() {
        return Err(ProtocolError::NonFiniteSnr {
            beam,
            value: d.snr_db,
        });
    }
    Ok(())
}

impl<'a> RecordView<'a> {
    fn check_payload(&self) -> Result<(), ProtocolError> {
        match self.header.kind {
            RecordKind::Doppler => {
                for (i, chunk) in self.payload.chunks_exact(DOPPLER_BEAM_LEN).enumerate() {
                    let flags = chunk[12];
                    if flags & !(FLAG_VALID | FLAG_SIGN_ASSUMED | FLAG_NO_SNR) != 0 {
                        return Err(ProtocolError::Reserved {
                            what: "Doppler flag bits 3..8",
                            value: u64::from(flags),
                        });
                    }
                    let stored = rd_f32(chunk, 8);
                    if flags & FLAG_NO_SNR != 0 {
                        if stored.to_bits() != 0 {
                            return Err(ProtocolError::Reserved {
                                what: "Doppler SNR field with flag bit 2 (no SNR): must be 0",
                                value: u64::from(stored.to_bits()),
                            });
                        }
                    } else if !stored.is_finite() {
                        return Err(ProtocolError::NonFiniteSnr {
                            beam: i + 1,
                            value: stored,
                        });
                    }
                    if chunk[13..16] != [0, 0, 0] {
                        return Err(ProtocolError::Reserved {
                            what: "Doppler beam padding bytes 13..16",
                            value: u64::from(rd_u32(chunk, 12) >> 8),
                        });
                    }
                    check_doppler_beam(i + 1, &doppler_from(chunk))?;
                }
            }
            RecordKind::RealSamples | RecordKind::IqSamples => {
                if matches!(self.header.format, SampleFormat::F32 | SampleFormat::Cf32) {
                    for b in 0..self.beam_count() {
                        let raw = self.beam_bytes(b);
                        let per = self.header.format.sample_len();
                        if let Some(pos) =
                            raw.chunks_exact(4).position(|c| !rd_f32(c, 0).is_finite())
                        {
                            return Err(ProtocolError::NonFiniteSample {
                                beam: b + 1,
                                index: pos * 4 / per,
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Number of beams.
    pub fn beam_count(&self) -> usize {
        usize::from(self.header.beam_count)
    }

    /// The raw payload bytes.
    pub fn payload(&self) -> &'a [u8] {
        self.payload
    }

    /// Doppler beam `beam` (0-based), or `None` if this is not a Doppler record or out of range.
    pub fn doppler(&self, beam: usize) -> Option<DopplerBeam> {
        if self.header.kind != RecordKind::Doppler || beam >= self.beam_count() {
            return None;
        }
        let at = beam * DOPPLER_BEAM_LEN;
        Some(doppler_from(&self.payload[at..at + DOPPLER_BEAM_LEN]))
    }

    /// All Doppler beams (empty for sample records).
    pub fn doppler_beams(&self) -> impl Iterator<Item = DopplerBeam> + 'a {
        let chunks = if self.header.kind == RecordKind::Doppler {
            self.payload
        } else {
            &[]
        };
        chunks.chunks_exact(DOPPLER_BEAM_LEN).map(doppler_from)
    }

    fn beam_bytes(&self, beam: usize) -> &'a [u8] {
        let len = self.header.n as usize * self.header.format.sample_len();
        &self.payload[beam * len..(beam + 1) * len]
    }

    /// Samples of beam `beam` (0-based), or `None` for a Doppler record or out of range.
    pub fn samples(&self, beam: usize) -> Option<BeamSamples<'a>> {
        if self.header.kind == RecordKind::Doppler || beam >= self.beam_count() {
            return None;
        }
        Some(BeamSamples {
            format: self.header.format,
            bytes: self.beam_bytes(beam),
        })
    }

    /// Re-encode this record into `out` (appending), recomputing the CRC.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let meta = Meta {
            sequence: self.header.sequence,
            timestamp_ns: self.header.timestamp_ns,
            sample_rate_hz: self.header.sample_rate_hz,
            n: self.header.n,
        };
        let start = out.len();
        write_header(
            out,
            self.header.kind,
            self.header.beam_count,
            self.header.format,
            &meta,
            self.payload.len(),
        );
        out.extend_from_slice(self.payload);
        finish_crc(out, start);
    }
}

fn doppler_from(chunk: &[u8]) -> DopplerBeam {
    DopplerBeam {
        frequency_hz: rd_f64(chunk, 0),
        snr_db: if chunk[12] & FLAG_NO_SNR != 0 {
            f32::NAN
        } else {
            rd_f32(chunk, 8)
        },
        valid: chunk[12] & FLAG_VALID != 0,
        sign_assumed: chunk[12] & FLAG_SIGN_ASSUMED != 0,
    }
}

/// The samples of one beam, borrowed from a record's payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamSamples<'a> {
    /// Storage format.
    pub format: SampleFormat,
    /// Raw little-endian bytes.
    pub bytes: &'a [u8],
}

impl<'a> BeamSamples<'a> {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.bytes.len() / self.format.sample_len().max(1)
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Real samples as f32 (i16 is converted to f32 counts). `None` for complex formats.
    pub fn real(&self) -> Option<impl Iterator<Item = f32> + 'a> {
        let f = self.format;
        match f {
            SampleFormat::I16 | SampleFormat::F32 => {}
            _ => return None,
        }
        let bytes: &'a [u8] = self.bytes;
        Some(bytes.chunks_exact(f.sample_len()).map(move |c| match f {
            SampleFormat::I16 => f32::from(i16::from_le_bytes([c[0], c[1]])),
            _ => rd_f32(c, 0),
        }))
    }

    /// Complex samples as `Complex<f32>` (ci16 is converted to counts). `None` for real formats.
    pub fn complex(&self) -> Option<impl Iterator<Item = Complex<f32>> + 'a> {
        let f = self.format;
        match f {
            SampleFormat::Ci16 | SampleFormat::Cf32 => {}
            _ => return None,
        }
        let bytes: &'a [u8] = self.bytes;
        Some(bytes.chunks_exact(f.sample_len()).map(move |c| match f {
            SampleFormat::Ci16 => Complex::new(
                f32::from(i16::from_le_bytes([c[0], c[1]])),
                f32::from(i16::from_le_bytes([c[2], c[3]])),
            ),
            _ => Complex::new(rd_f32(c, 0), rd_f32(c, 4)),
        }))
    }

    /// Copy real samples into `out` (as f32), returning how many were written; `None` when the
    /// samples are complex. Writes `min(len, out.len())` samples.
    pub fn copy_real_into(&self, out: &mut [f32]) -> Option<usize> {
        let it = self.real()?;
        Some(out.iter_mut().zip(it).map(|(o, v)| *o = v).count())
    }

    /// Copy complex samples into `out`, returning how many were written; `None` when real.
    pub fn copy_complex_into(&self, out: &mut [Complex<f32>]) -> Option<usize> {
        let it = self.complex()?;
        Some(out.iter_mut().zip(it).map(|(o, v)| *o = v).count())
    }
}

fn write_header(
    out: &mut Vec<u8>,
    kind: RecordKind,
    beams: u8,
    format: SampleFormat,
    meta: &Meta,
    payload_len: usize,
) {
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&[VERSION, kind as u8, beams, format as u8]);
    out.extend_from_slice(&(HEADER_LEN as u16).to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out.extend_from_slice(&(payload_len as u32).to_le_bytes());
    out.extend_from_slice(&meta.sequence.to_le_bytes());
    out.extend_from_slice(&meta.timestamp_ns.to_le_bytes());
    out.extend_from_slice(&meta.sample_rate_hz.to_le_bytes());
    out.extend_from_slice(&meta.n.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
}

fn finish_crc(out: &mut Vec<u8>, start: usize) {
    let crc = crc32(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

fn beam_count_u8(beams: usize) -> Result<u8, ProtocolError> {
    if beams == 0 || beams > MAX_BEAMS {
        return Err(ProtocolError::BadBeamCount(beams));
    }
    Ok(beams as u8)
}

/// Append a Doppler record of `beams` to `out`; returns the record's length.
///
/// A NaN SNR is written as "no SNR" (flag bit 2, the field 0).
///
/// Errors (nothing is appended then): beam count out of range, non-finite frequency, infinite
/// SNR,
/// bad sample rate, `meta.n` (the block length) outside 1 ..= 2²⁰.
pub fn encode_doppler(
    meta: &Meta,
    beams: &[DopplerBeam],
    out: &mut Vec<u8>,
) -> Result<usize, ProtocolError> {
    let count = beam_count_u8(beams.len())?;
    check_sample_rate(RecordKind::Doppler, meta.sample_rate_hz)?;
    for (i, d) in beams.iter().enumerate() {
        check_doppler_beam(i + 1, d)?;
    }
    check_sample_count(meta.n)?;
    let start = out.len();
    let payload = beams.len() * DOPPLER_BEAM_LEN;
    out.reserve(HEADER_LEN + payload + CRC_LEN);
    write_header(
        out,
        RecordKind::Doppler,
        count,
        SampleFormat::None,
        meta,
        payload,
    );
    for d in beams {
        out.extend_from_slice(&d.frequency_hz.to_le_bytes());
        let no_snr = d.snr_db.is_nan();
        let snr = if no_snr { 0.0f32 } else { d.snr_db };
        out.extend_from_slice(&snr.to_le_bytes());
        let flags = (if d.valid { FLAG_VALID } else { 0 })
            | (if d.sign_assumed { FLAG_SIGN_ASSUMED } else { 0 })
            | (if no_snr { FLAG_NO_SNR } else { 0 });
        out.extend_from_slice(&[flags, 0, 0, 0]);
    }
    finish_crc(out, start);
    Ok(out.len() - start)
}

/// Append a sample record to `out`: `beam_count` beams of `meta.n` samples each, beam-major
/// in `samples`. Real data makes a real-samples record, complex data an I/Q record. Returns
/// the record's length; on error nothing is appended.
pub fn encode_samples(
    meta: &Meta,
    beam_count: usize,
    samples: SampleData<'_>,
    out: &mut Vec<u8>,
) -> Result<usize, ProtocolError> {
    let count = beam_count_u8(beam_count)?;
    let format = samples.format();
    let kind = if format.is_complex() {
        RecordKind::IqSamples
    } else {
        RecordKind::RealSamples
    };
    check_sample_rate(kind, meta.sample_rate_hz)?;
    let expected = expected_payload(kind, beam_count, format, meta.n)?;
    let payload = samples.len() * format.sample_len();
    if payload != expected {
        return Err(ProtocolError::PayloadLength {
            found: payload,
            expected,
            why: payload_derivation(kind, beam_count, format, meta.n),
        });
    }
    if HEADER_LEN + payload + CRC_LEN > MAX_RECORD_LEN {
        return Err(ProtocolError::Oversized {
            what: "record",
            len: HEADER_LEN + payload + CRC_LEN,
            limit: MAX_RECORD_LEN,
        });
    }
    let n = meta.n as usize;
    let nonfinite = |i: usize| ProtocolError::NonFiniteSample {
        beam: i / n + 1,
        index: i % n,
    };
    match samples {
        SampleData::F32(s) => {
            if let Some(i) = s.iter().position(|v| !v.is_finite()) {
                return Err(nonfinite(i));
            }
        }
        SampleData::Cf32(s) => {
            if let Some(i) = s
                .iter()
                .position(|v| !v.re.is_finite() || !v.im.is_finite())
            {
                return Err(nonfinite(i));
            }
        }
        SampleData::I16(_) | SampleData::Ci16(_) => {}
    }
    let start = out.len();
    out.reserve(HEADER_LEN + payload + CRC_LEN);
    write_header(out, kind, count, format, meta, payload);
    match samples {
        SampleData::I16(s) => s
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
        SampleData::F32(s) => s
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
        SampleData::Ci16(s) => s.iter().for_each(|v| {
            out.extend_from_slice(&v.re.to_le_bytes());
            out.extend_from_slice(&v.im.to_le_bytes());
        }),
        SampleData::Cf32(s) => s.iter().for_each(|v| {
            out.extend_from_slice(&v.re.to_le_bytes());
            out.extend_from_slice(&v.im.to_le_bytes());
        }),
    }
    finish_crc(out, start);
    Ok(out.len() - start)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_iso_hdlc() {
        // The catalogue's check value for "123456789".
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
    }

    #[test]
    fn crc_matches_the_reference_table_implementation_at_record_sizes() {
        // crc32fast takes a SIMD path for long inputs: check it against the plain table CRC
        // of the `crc` crate's catalogue on lengths up to a large sample record.
        let reference = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
        let data: Vec<u8> = (0..70_000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for len in [0, 1, 15, 16, 63, 64, 65, 1000, 12_340, 70_000] {
            assert_eq!(
                crc32(&data[..len]),
                reference.checksum(&data[..len]),
                "length {len}"
            );
        }
    }

    #[test]
    fn header_is_48_bytes() {
        let mut out = Vec::new();
        let meta = Meta {
            sequence: 1,
            timestamp_ns: 2,
            sample_rate_hz: 3.0,
            n: 4,
        };
        write_header(
            &mut out,
            RecordKind::Doppler,
            3,
            SampleFormat::None,
            &meta,
            0,
        );
        assert_eq!(out.len(), HEADER_LEN);
    }
}
