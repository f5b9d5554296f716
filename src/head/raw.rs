//! Headerless sample streams of digitizers, SDR front ends and DAQ files: the sample types,
//! layouts and block cutting that `input.format = "raw"`, `wav:` and `sigmf:` share.
//!
//! A raw stream has no header: the rate, the block length, the sample type, the number of
//! beams and the layout all come from `[input.raw]` ([`RawFormat`]). The stream is cut into
//! blocks of `block` samples per beam with no gap (block k starts at sample k·block of every
//! beam), and each block becomes one ordinary sample record of the wire protocol
//! ([`crate::head::protocol::record`]) with sequence k and head time k·block/fs, so everything
//! behind the input (DSP, monitor, recordings) reads it as it reads the head's own records.
//!
//! Layouts, for 3 beams of `ci16` (I then Q of each sample):
//!
//! ```text
//! interleaved  I1[0] Q1[0] I2[0] Q2[0] I3[0] Q3[0] I1[1] Q1[1] …   (one frame per sample instant)
//! planar       I1[0] Q1[0] … I1[block-1] Q1[block-1] I2[0] … I3[block-1] Q3[block-1]  (per block)
//! ```
//!
//! Sample types: `i16`, `i32`, `f32` (real) and `ci16`, `ci32`, `cf32` (complex), each with an
//! optional `_le` / `_be` suffix (little-endian when absent), as SigMF spells them without
//! the `r`/`c` letter for the real ones (`ri16_le` is accepted too). `i16`/`ci16` become
//! `i16`/`ci16` records unchanged; `i32` and `f32` become `f32` records (an `i32` sample keeps
//! its value; values beyond 2²⁴ lose their lowest bits, far below any digitizer's noise).

use crate::head::protocol::record::{encode_samples, Meta, SampleData};
use crate::head::protocol::{ProtocolError, HEADER_LEN, MAX_BEAMS, MAX_N, MAX_RECORD_LEN};
use num_complex::Complex;
use serde::{Deserialize, Serialize};
use std::fmt;
use thiserror::Error;

/// Errors of raw sample data: a bad setting (naming the key) or a bad sample (naming where).
#[derive(Debug, Error)]
pub enum RawError {
    /// A setting is out of range; names the key and what is accepted.
    #[error("`{key}`: {message}")]
    Setting {
        /// The key (e.g. `input.raw.block`).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A floating-point sample is NaN or infinite.
    #[error("block {block}, beam {beam}, sample {index}: not a finite number")]
    NonFinite {
        /// 0-based block number.
        block: u64,
        /// 1-based beam.
        beam: usize,
        /// 0-based sample within the block.
        index: usize,
    },
    /// The block does not make a record.
    #[error("block {block}")]
    Record {
        /// 0-based block number.
        block: u64,
        /// Why.
        #[source]
        source: ProtocolError,
    },
}

/// The scalar type of one sample component.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// Signed 8-bit integer (SigMF `i8`).
    I8,
    /// Unsigned 8-bit integer, offset binary (SigMF `u8`, RTL-SDR).
    U8,
    /// Signed 16-bit integer.
    I16,
    /// Signed 32-bit integer.
    I32,
    /// IEEE-754 single.
    F32,
    /// IEEE-754 double.
    F64,
}

impl Scalar {
    /// Bytes of one component.
    pub fn byte_len(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 => 2,
            Scalar::I32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Scalar::I8 => "i8",
            Scalar::U8 => "u8",
            Scalar::I16 => "i16",
            Scalar::I32 => "i32",
            Scalar::F32 => "f32",
            Scalar::F64 => "f64",
        }
    }
}

/// A sample type: scalar, real or complex (I then Q), byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleType {
    /// The component type.
    pub scalar: Scalar,
    /// Complex I/Q (two components per sample).
    pub complex: bool,
    /// Big-endian components.
    pub big_endian: bool,
}

/// The accepted spellings, for messages.
pub(crate) const SAMPLE_TYPES: &str =
    "i16, i32, f32, ci16, ci32, cf32 (also i8, u8, f64 and their c… forms), each optionally \
     with _le or _be";

impl SampleType {
    /// Parse `i16`, `ci16_be`, `rf32_le`, `cf32`, … (see the module doc).
    pub fn parse(s: &str) -> Result<Self, String> {
        let (body, big_endian) = match s.rsplit_once('_') {
            Some((b, "le")) => (b, false),
            Some((b, "be")) => (b, true),
            Some(_) => return Err(format!("`{s}` is not a sample type ({SAMPLE_TYPES})")),
            None => (s, false),
        };
        let (body, complex) = if let Some(b) = body.strip_prefix('c') {
            (b, true)
        } else {
            (body.strip_prefix('r').unwrap_or(body), false)
        };
        let scalar = match body {
            "i8" => Scalar::I8,
            "u8" => Scalar::U8,
            "i16" => Scalar::I16,
            "i32" => Scalar::I32,
            "f32" => Scalar::F32,
            "f64" => Scalar::F64,
            _ => return Err(format!("`{s}` is not a sample type ({SAMPLE_TYPES})")),
        };
        Ok(SampleType {
            scalar,
            complex,
            big_endian,
        })
    }

    /// Bytes of one sample (both components of a complex one).
    pub fn byte_len(self) -> usize {
        self.scalar.byte_len() * if self.complex { 2 } else { 1 }
    }

    /// The SigMF `core:datatype` of this type (`ci16_le`, `rf32_be`, …).
    pub fn sigmf_name(self) -> String {
        let order = if self.scalar.byte_len() == 1 {
            ""
        } else if self.big_endian {
            "_be"
        } else {
            "_le"
        };
        format!(
            "{}{}{order}",
            if self.complex { "c" } else { "r" },
            self.scalar.name()
        )
    }

    /// Component `i` (0-based, counting I and Q separately) of `bytes` as f64.
    #[inline]
    fn component(self, bytes: &[u8], i: usize) -> f64 {
        let w = self.scalar.byte_len();
        let b = &bytes[i * w..(i + 1) * w];
        macro_rules! num {
            ($t:ty, $n:literal) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(b);
                if self.big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }
            }};
        }
        match self.scalar {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]) - 127.5,
            Scalar::I16 => f64::from(num!(i16, 2)),
            Scalar::I32 => f64::from(num!(i32, 4)),
            Scalar::F32 => f64::from(num!(f32, 4)),
            Scalar::F64 => num!(f64, 8),
        }
    }

    /// Component `i` of `bytes` as i16 (only for [`Scalar::I16`]).
    #[inline]
    fn component_i16(self, bytes: &[u8], i: usize) -> i16 {
        let a = [bytes[2 * i], bytes[2 * i + 1]];
        if self.big_endian {
            i16::from_be_bytes(a)
        } else {
            i16::from_le_bytes(a)
        }
    }
}

impl fmt::Display for SampleType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let order = if self.big_endian { "_be" } else { "_le" };
        let c = if self.complex { "c" } else { "" };
        write!(f, "{c}{}{order}", self.scalar.name())
    }
}

impl TryFrom<String> for SampleType {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        Self::parse(&s)
    }
}

impl From<SampleType> for String {
    fn from(v: SampleType) -> String {
        v.to_string()
    }
}

impl Serialize for SampleType {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for SampleType {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        SampleType::parse(&s).map_err(serde::de::Error::custom)
    }
}

/// How the beams' samples are arranged in the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// One sample of every beam per sample instant (a frame), frame after frame.
    #[default]
    Interleaved,
    /// Per block: all of beam 1's samples, then all of beam 2's, …
    Planar,
}

impl fmt::Display for Layout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Layout::Interleaved => "interleaved",
            Layout::Planar => "planar",
        })
    }
}

/// `[input.raw]`: everything a headerless stream does not say about itself.
///
/// ```toml
/// [input.raw]
/// fs_hz = 10e6          # samples per second and beam
/// block = 1024          # samples per beam and block (one record, one DSP estimate)
/// sample = "i16"        # i16, i32, f32, ci16, ci32, cf32; _le (default) or _be
/// beams = 3
/// layout = "interleaved" # or "planar" (per block)
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFormat {
    /// Sample rate per beam, Hz.
    pub fs_hz: f64,
    /// Samples per beam and block.
    pub block: u32,
    /// Sample type and byte order.
    pub sample: SampleType,
    /// Number of beams (channels, or I/Q channel pairs).
    pub beams: usize,
    /// Arrangement of the beams' samples.
    #[serde(default)]
    pub layout: Layout,
}

impl RawFormat {
    /// Check every value; errors name `prefix.key` (e.g. `input.raw.block`).
    pub fn validate(&self, prefix: &str) -> Result<(), RawError> {
        let bad = |key: &str, message: String| RawError::Setting {
            key: format!("{prefix}.{key}"),
            message,
        };
        if !(self.fs_hz.is_finite() && self.fs_hz > 0.0 && self.fs_hz <= 1e11) {
            return Err(bad(
                "fs_hz",
                format!(
                    "= {} must be a sample rate in Hz, > 0 and ≤ 1e11",
                    self.fs_hz
                ),
            ));
        }
        if self.beams == 0 || self.beams > MAX_BEAMS {
            return Err(bad(
                "beams",
                format!("= {} must be within 1..={MAX_BEAMS}", self.beams),
            ));
        }
        if self.block < 8 || self.block > MAX_N {
            return Err(bad(
                "block",
                format!(
                    "= {} must be within 8..={MAX_N} samples per beam",
                    self.block
                ),
            ));
        }
        let record = HEADER_LEN + 4 + self.record_payload_len();
        if record > MAX_RECORD_LEN {
            return Err(bad(
                "block",
                format!(
                    "= {}: a block of {} beams × {} samples makes a {record}-byte record, over \
                     the limit of {MAX_RECORD_LEN}",
                    self.block, self.beams, self.block
                ),
            ));
        }
        Ok(())
    }

    /// Bytes of one block in the stream.
    pub fn block_bytes(&self) -> usize {
        self.block as usize * self.beams * self.sample.byte_len()
    }

    /// Blocks per second.
    pub fn block_rate_hz(&self) -> f64 {
        self.fs_hz / f64::from(self.block)
    }

    fn record_payload_len(&self) -> usize {
        let per = match (self.sample.scalar, self.sample.complex) {
            (Scalar::I16, false) => 2,
            (Scalar::I16, true) | (_, false) => 4,
            (_, true) => 8,
        };
        self.block as usize * self.beams * per
    }

    /// Head time of the start of block `k`, ns (k·block/fs).
    pub fn block_time_ns(&self, k: u64) -> u64 {
        let t = k as f64 * f64::from(self.block) / self.fs_hz * 1e9;
        if t.is_finite() && t < u64::MAX as f64 {
            t as u64
        } else {
            u64::MAX
        }
    }

    /// One line for `tldv check`: `i16_le, 3 beams interleaved, fs 10 MHz, block 1024 (9765.6
    /// blocks/s, 61.4 MB/s)`.
    pub fn describe(&self) -> String {
        format!(
            "{}, {} beam(s) {}, fs {} Hz, block {} ({:.1} blocks/s, {:.1} MB/s)",
            self.sample,
            self.beams,
            self.layout,
            self.fs_hz,
            self.block,
            self.block_rate_hz(),
            self.fs_hz * (self.beams * self.sample.byte_len()) as f64 / 1e6
        )
    }
}

/// Turns blocks of raw bytes into sample records, reusing its buffers (no allocation per
/// block once warm).
#[derive(Debug)]
pub struct BlockEncoder {
    format: RawFormat,
    /// Head time of block 0, ns (a recording's start; 0 for a live stream).
    pub t0_ns: u64,
    i16s: Vec<i16>,
    f32s: Vec<f32>,
    ci16s: Vec<Complex<i16>>,
    cf32s: Vec<Complex<f32>>,
}

impl BlockEncoder {
    /// An encoder for `format` (validated by the caller).
    pub fn new(format: RawFormat) -> Self {
        BlockEncoder {
            format,
            t0_ns: 0,
            i16s: Vec::new(),
            f32s: Vec::new(),
            ci16s: Vec::new(),
            cf32s: Vec::new(),
        }
    }

    /// The format.
    pub fn format(&self) -> &RawFormat {
        &self.format
    }

    /// Encode `bytes` (exactly [`RawFormat::block_bytes`] of them) as block `k`: a sample
    /// record appended to `out` (cleared first).
    pub fn encode(&mut self, bytes: &[u8], k: u64, out: &mut Vec<u8>) -> Result<(), RawError> {
        let f = self.format;
        let n = f.block as usize;
        let st = f.sample;
        out.clear();
        let meta = Meta {
            sequence: k,
            timestamp_ns: self.t0_ns.saturating_add(f.block_time_ns(k)),
            sample_rate_hz: f.fs_hz,
            n: f.block,
        };
        if bytes.len() != f.block_bytes() {
            return Err(RawError::Record {
                block: k,
                source: ProtocolError::Truncated {
                    what: "raw block",
                    need: f.block_bytes(),
                    have: bytes.len(),
                },
            });
        }
        let nonfinite = |b: usize, i: usize| RawError::NonFinite {
            block: k,
            beam: b + 1,
            index: i,
        };
        let at = |b: usize, i: usize, c: usize| component_index(&f, b, i, c);
        let data = match (st.scalar, st.complex) {
            (Scalar::I16, false) => {
                fill(&mut self.i16s, f.beams, n, |b, i| {
                    Ok(st.component_i16(bytes, at(b, i, 0)))
                })?;
                SampleData::I16(&self.i16s)
            }
            (Scalar::I16, true) => {
                fill(&mut self.ci16s, f.beams, n, |b, i| {
                    let re = st.component_i16(bytes, at(b, i, 0));
                    let im = st.component_i16(bytes, at(b, i, 1));
                    Ok(Complex::new(re, im))
                })?;
                SampleData::Ci16(&self.ci16s)
            }
            (_, false) => {
                fill(&mut self.f32s, f.beams, n, |b, i| {
                    let v = st.component(bytes, at(b, i, 0)) as f32;
                    if !v.is_finite() {
                        return Err(nonfinite(b, i));
                    }
                    Ok(v)
                })?;
                SampleData::F32(&self.f32s)
            }
            (_, true) => {
                fill(&mut self.cf32s, f.beams, n, |b, i| {
                    let re = st.component(bytes, at(b, i, 0)) as f32;
                    let im = st.component(bytes, at(b, i, 1)) as f32;
                    if !re.is_finite() || !im.is_finite() {
                        return Err(nonfinite(b, i));
                    }
                    Ok(Complex::new(re, im))
                })?;
                SampleData::Cf32(&self.cf32s)
            }
        };
        encode_samples(&meta, f.beams, data, out)
            .map(|_| ())
            .map_err(|source| RawError::Record { block: k, source })
    }
}

/// Cuts a byte stream into whole blocks with no gap: bytes go in as they arrive (any
/// split), each completed block comes out once, numbered from 0.
#[derive(Debug)]
pub struct BlockCutter {
    block_bytes: usize,
    buf: Vec<u8>,
    /// Blocks completed so far.
    pub blocks: u64,
}

impl BlockCutter {
    /// A cutter for blocks of `block_bytes` bytes.
    pub fn new(block_bytes: usize) -> Self {
        BlockCutter {
            block_bytes,
            buf: Vec::with_capacity(block_bytes),
            blocks: 0,
        }
    }

    /// Bytes held of the block in progress.
    pub fn partial(&self) -> usize {
        self.buf.len()
    }

    /// Feed `bytes`; `each(k, block)` is called for every block completed by them, in order.
    /// A block wholly inside `bytes` is passed without a copy.
    pub fn push<E>(
        &mut self,
        mut bytes: &[u8],
        mut each: impl FnMut(u64, &[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        if !self.buf.is_empty() {
            let take = (self.block_bytes - self.buf.len()).min(bytes.len());
            self.buf.extend_from_slice(&bytes[..take]);
            bytes = &bytes[take..];
            if self.buf.len() < self.block_bytes {
                return Ok(());
            }
            let k = self.blocks;
            self.blocks += 1;
            let r = each(k, &self.buf);
            self.buf.clear();
            r?;
        }
        let mut chunks = bytes.chunks_exact(self.block_bytes);
        for c in &mut chunks {
            let k = self.blocks;
            self.blocks += 1;
            each(k, c)?;
        }
        self.buf.extend_from_slice(chunks.remainder());
        Ok(())
    }
}

/// Which blocks of a stream faster than the DSP are processed: an evenly spaced subset, one
/// every `stride` blocks, handed to a bounded queue in front of the DSP. The stride is raised
/// by one whenever a due block finds the queue full, and lowered by one when a due block finds
/// it empty (at most once per [`EASE_AFTER`] blocks taken). The queue absorbs the bursts a
/// network delivers (a read brings tens of blocks at once); the stride settles where the DSP
/// keeps up with what is due. Counts what it skipped.
#[derive(Debug, Clone)]
pub struct Thinning {
    stride: u64,
    next: u64,
    easy: u32,
    /// Blocks offered.
    pub offered: u64,
    /// Blocks skipped (not processed).
    pub skipped: u64,
}

/// Blocks taken between two lowerings of the stride.
pub const EASE_AFTER: u32 = 8;
/// Largest stride (one block in 4096).
const MAX_STRIDE: u64 = 4096;

impl Default for Thinning {
    fn default() -> Self {
        Thinning {
            stride: 1,
            next: 0,
            easy: 0,
            offered: 0,
            skipped: 0,
        }
    }
}

impl Thinning {
    /// Offer block `k`: when it is due, `take()` hands it to the queue and says how deep the
    /// queue was before it (`None`: full, the block is not taken). Returns whether the block
    /// was taken.
    pub fn offer(&mut self, k: u64, take: impl FnOnce() -> Option<usize>) -> bool {
        self.offered += 1;
        if k < self.next {
            self.skipped += 1;
            return false;
        }
        match take() {
            Some(depth) => {
                // The queue was empty: the DSP had caught up, so it can take more; lowered
                // at most once per EASE_AFTER blocks taken, so a burst's first block (the
                // queue drained since the last burst) does not undo the refusals.
                self.next = k + self.stride;
                self.easy = self.easy.saturating_add(1);
                if depth == 0 && self.easy >= EASE_AFTER && self.stride > 1 {
                    self.stride -= 1;
                    self.easy = 0;
                }
                true
            }
            None => {
                // Full: the stride grows by one per refusal, and the next try is a stride on
                // (trying again at the very next block would grow it once per block of a
                // burst, far past the rate the DSP keeps up with).
                self.skipped += 1;
                self.stride = (self.stride + 1).min(MAX_STRIDE);
                self.easy = 0;
                self.next = k + self.stride;
                false
            }
        }
    }

    /// Every `stride`-th block is processed now.
    pub fn stride(&self) -> u64 {
        self.stride
    }
}

/// Why a block of a file (raw, WAV, SigMF) cannot be read; each names the file and where.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The file cannot be opened or read.
    #[error("{file}: read error at byte {offset}")]
    Io {
        /// The file.
        file: String,
        /// Byte offset of the read.
        offset: u64,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A block's samples are not valid.
    #[error("{file}: {at}")]
    Data {
        /// The file.
        file: String,
        /// Where the block starts (`byte 4096`, `sample frame 1024`).
        at: String,
        /// What is wrong (names the block, beam and sample).
        #[source]
        source: RawError,
    },
    /// The file ends inside a block (the partial block is not processed).
    #[error(
        "{file} ends inside block {block} at {at}: {have} (the partial block is not processed)"
    )]
    Partial {
        /// The file.
        file: String,
        /// 0-based block number.
        block: u64,
        /// Where the block starts (`byte 4096`, `sample frame 1024`).
        at: String,
        /// How much of it is there (`100 of its 6144 bytes`).
        have: String,
    },
    /// Any other cause, named by the reader (WAV, SigMF).
    #[error("{file}: {at}")]
    Other {
        /// The file.
        file: String,
        /// Where (e.g. `sample frame 4096`).
        at: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// A finite source of sample blocks (a raw file, a WAV or a SigMF recording), each made into
/// a sample record; what `file:` (raw), `wav:` and `sigmf:` inputs, `--pace fast` and `tldv
/// monitor --head` pull from.
pub trait BlockSource: Send {
    /// The shape of its blocks (rate, block, sample type, beams).
    fn format(&self) -> &RawFormat;
    /// The next block as a sample record in `out` (cleared); `Ok(false)` at the end.
    fn next_record(&mut self, out: &mut Vec<u8>) -> Result<bool, ReadError>;
    /// Head time of the next block's start, ns.
    fn next_time_ns(&self) -> u64;
    /// What the source is, for the log and `tldv check` (e.g. `WAV x.wav: 3 channels …`).
    fn describe(&self) -> String;
}

/// Raw samples from any byte reader (a `file:` input with `input.format = "raw"`, a SigMF
/// dataset): whole blocks, the last partial one reported.
pub struct RawReader<R> {
    r: R,
    file: String,
    enc: BlockEncoder,
    buf: Vec<u8>,
    block: u64,
    /// Byte offset in the file of the next block.
    offset: u64,
    /// Bytes left to read (a SigMF dataset's samples end before its trailing bytes).
    left: Option<u64>,
    what: String,
}

impl<R: std::io::Read + Send> RawReader<R> {
    /// Read blocks of `format` from `r` (`file` names it in errors), starting at byte
    /// `offset` of the file, at most `limit` bytes (`None`: to the end).
    pub fn new(r: R, file: &str, format: RawFormat, offset: u64, limit: Option<u64>) -> Self {
        RawReader {
            r,
            file: file.to_string(),
            enc: BlockEncoder::new(format),
            buf: vec![0; format.block_bytes()],
            block: 0,
            offset,
            left: limit,
            what: format!("raw {file}: {}", format.describe()),
        }
    }

    /// Head time of block 0, ns (a recording's start time).
    pub fn set_start_ns(&mut self, t0_ns: u64) {
        self.enc.t0_ns = t0_ns;
    }

    /// Replace what [`BlockSource::describe`] says.
    pub fn set_description(&mut self, what: String) {
        self.what = what;
    }
}

impl<R: std::io::Read + Send> BlockSource for RawReader<R> {
    fn format(&self) -> &RawFormat {
        self.enc.format()
    }

    fn next_record(&mut self, out: &mut Vec<u8>) -> Result<bool, ReadError> {
        let need = self.buf.len();
        let want = match self.left {
            Some(l) => need.min(usize::try_from(l).unwrap_or(usize::MAX)),
            None => need,
        };
        let mut have = 0;
        while have < want {
            match self.r.read(&mut self.buf[have..want]) {
                Ok(0) => break,
                Ok(n) => have += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(ReadError::Io {
                        file: self.file.clone(),
                        offset: self.offset + have as u64,
                        source,
                    })
                }
            }
        }
        if have == 0 {
            return Ok(false);
        }
        if have < need {
            self.left = Some(0);
            return Err(ReadError::Partial {
                file: self.file.clone(),
                block: self.block,
                at: format!("byte {}", self.offset),
                have: format!("{have} of its {need} bytes"),
            });
        }
        self.enc
            .encode(&self.buf, self.block, out)
            .map_err(|source| ReadError::Data {
                file: self.file.clone(),
                at: format!("byte {}", self.offset),
                source,
            })?;
        self.block += 1;
        self.offset += need as u64;
        if let Some(l) = &mut self.left {
            *l -= need as u64;
        }
        Ok(true)
    }

    fn next_time_ns(&self) -> u64 {
        self.enc
            .t0_ns
            .saturating_add(self.enc.format().block_time_ns(self.block))
    }

    fn describe(&self) -> String {
        self.what.clone()
    }
}

/// Offset of component `c` of sample `k` of beam `b` within a block of format `f`, in
/// components.
#[inline]
fn component_index(f: &RawFormat, b: usize, k: usize, c: usize) -> usize {
    let comps = if f.sample.complex { 2 } else { 1 };
    match f.layout {
        Layout::Interleaved => (k * f.beams + b) * comps + c,
        Layout::Planar => (b * f.block as usize + k) * comps + c,
    }
}

/// Refill `out` with `sample(b, i)` for sample `i` of beam `b`, beam by beam; the first
/// error ends it.
fn fill<T>(
    out: &mut Vec<T>,
    beams: usize,
    n: usize,
    mut sample: impl FnMut(usize, usize) -> Result<T, RawError>,
) -> Result<(), RawError> {
    out.clear();
    for b in 0..beams {
        for i in 0..n {
            out.push(sample(b, i)?);
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::head::protocol::decode;

    fn fmt(sample: &str, layout: Layout) -> RawFormat {
        RawFormat {
            fs_hz: 1e6,
            block: 8,
            sample: SampleType::parse(sample).unwrap(),
            beams: 3,
            layout,
        }
    }

    #[test]
    fn sample_types_parse_and_print() {
        for (s, want) in [
            ("i16", "i16_le"),
            ("ci16_be", "ci16_be"),
            ("rf32_le", "f32_le"),
            ("cf32", "cf32_le"),
            ("i32_be", "i32_be"),
        ] {
            assert_eq!(SampleType::parse(s).unwrap().to_string(), want);
        }
        assert_eq!(SampleType::parse("ci16").unwrap().sigmf_name(), "ci16_le");
        assert_eq!(SampleType::parse("f32").unwrap().sigmf_name(), "rf32_le");
        assert_eq!(SampleType::parse("u8").unwrap().sigmf_name(), "ru8");
        for bad in ["i12", "ci16_xx", "", "c"] {
            let e = SampleType::parse(bad).unwrap_err();
            assert!(e.contains("i16, i32, f32"), "{e}");
        }
    }

    #[test]
    fn interleaved_and_planar_give_the_same_record() {
        // Beam b sample k = 100·b + k, as i16 big-endian and f32 little-endian.
        let f = fmt("i16_be", Layout::Interleaved);
        let mut inter = Vec::new();
        for k in 0..8 {
            for b in 0..3i16 {
                inter.extend_from_slice(&(100 * b + k).to_be_bytes());
            }
        }
        let mut planar = Vec::new();
        for b in 0..3i16 {
            for k in 0..8 {
                planar.extend_from_slice(&(100 * b + k).to_be_bytes());
            }
        }
        let (mut r1, mut r2) = (Vec::new(), Vec::new());
        BlockEncoder::new(f).encode(&inter, 5, &mut r1).unwrap();
        let p = RawFormat {
            layout: Layout::Planar,
            ..f
        };
        BlockEncoder::new(p).encode(&planar, 5, &mut r2).unwrap();
        assert_eq!(r1, r2);
        let v = decode(&r1).unwrap();
        assert_eq!(v.header.sequence, 5);
        assert_eq!(v.header.timestamp_ns, 40_000); // 5 blocks × 8 samples at 1 MS/s
        let beam2: Vec<f32> = v.samples(2).unwrap().real().unwrap().collect();
        assert_eq!(beam2, (0..8).map(|k| 200.0 + k as f32).collect::<Vec<_>>());
    }

    #[test]
    fn complex_i32_becomes_cf32_and_nan_is_named() {
        let f = fmt("ci32", Layout::Interleaved);
        let mut bytes = Vec::new();
        for k in 0..8i32 {
            for b in 0..3i32 {
                bytes.extend_from_slice(&(b * 10 + k).to_le_bytes());
                bytes.extend_from_slice(&(-k).to_le_bytes());
            }
        }
        let mut r = Vec::new();
        BlockEncoder::new(f).encode(&bytes, 0, &mut r).unwrap();
        let v = decode(&r).unwrap();
        let b3: Vec<Complex<f32>> = v.samples(2).unwrap().complex().unwrap().collect();
        assert_eq!(b3[7], Complex::new(27.0, -7.0));
        let f = fmt("f32", Layout::Interleaved);
        let mut bytes = vec![0u8; f.block_bytes()];
        bytes[4 * 7..4 * 8].copy_from_slice(&f32::NAN.to_le_bytes()); // frame 2, beam 2
        let e = BlockEncoder::new(f).encode(&bytes, 3, &mut r).unwrap_err();
        assert_eq!(
            e.to_string(),
            "block 3, beam 2, sample 2: not a finite number"
        );
    }

    #[test]
    fn the_cutter_loses_no_byte_at_any_split() {
        let mut c = BlockCutter::new(10);
        let data: Vec<u8> = (0..95u8).collect();
        let mut got = Vec::new();
        for piece in data.chunks(7) {
            c.push::<()>(piece, |k, b| {
                got.push((k, b.to_vec()));
                Ok(())
            })
            .unwrap();
        }
        assert_eq!(got.len(), 9);
        assert_eq!(c.partial(), 5);
        for (k, b) in &got {
            assert_eq!(b[0] as u64, k * 10);
            assert_eq!(b.len(), 10);
        }
    }

    #[test]
    fn thinning_settles_on_an_even_stride_and_counts_every_skip() {
        // A DSP that takes 4 block times per block behind a queue of 32 (the service's for
        // 3 × 1024 i16), blocks arriving one at a time or in bursts of 42 (a 256 KiB read).
        for burst in [1u64, 42] {
            let mut t = Thinning::default();
            let (mut queue, mut taken) = (std::collections::VecDeque::new(), Vec::new());
            let mut dsp_free_at = 0u64;
            for k in 0..40_000u64 {
                // The DSP works on in block time; a burst arrives all at its last block's time.
                let now = (k / burst + 1) * burst;
                while let Some(&q) = queue.front() {
                    let start = dsp_free_at.max(q);
                    if start + 4 > now {
                        break;
                    }
                    dsp_free_at = start + 4;
                    queue.pop_front();
                }
                if t.offer(k, || {
                    (queue.len() < 32).then(|| {
                        queue.push_back(now);
                        queue.len() - 1
                    })
                }) {
                    taken.push(k);
                }
            }
            assert_eq!(t.skipped + taken.len() as u64, 40_000);
            // About a quarter processed (the DSP's rate); one at a time, evenly spaced at its
            // stride of 4; in bursts, spread over each burst (every gap under a third of it).
            let share = taken.len() as f64 / 40_000.0;
            assert!(
                (0.22..=0.26).contains(&share),
                "burst {burst}: share {share}"
            );
            let gaps: Vec<u64> = taken[taken.len() / 2..]
                .windows(2)
                .map(|w| w[1] - w[0])
                .collect();
            let most = if burst == 1 { 4..=4 } else { 2..=burst / 3 };
            assert!(
                gaps.iter().all(|g| most.contains(g)),
                "burst {burst}: {gaps:?}"
            );
        }
    }

    #[test]
    fn settings_out_of_range_name_the_key() {
        let err = |f: &RawFormat| f.validate("input.raw").unwrap_err().to_string();
        let mut f = fmt("i16", Layout::Interleaved);
        f.block = 4;
        assert!(err(&f).contains("input.raw.block"));
        f.block = 1 << 20;
        f.sample = SampleType::parse("cf32").unwrap();
        let e = err(&f);
        assert!(e.contains("input.raw.block") && e.contains("limit"), "{e}");
        f.block = 1024;
        f.beams = 9;
        assert!(err(&f).contains("input.raw.beams"));
        f.beams = 3;
        f.fs_hz = f64::NAN;
        assert!(err(&f).contains("input.raw.fs_hz"));
    }

    #[test]
    fn random_bytes_never_panic_the_readers() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        let types = [
            "i16", "ci16_be", "f32", "cf32", "i32_be", "ci32", "u8", "ci8", "rf64_le", "cf64_be",
        ];
        let dir = tempfile::tempdir().unwrap();
        for round in 0..400 {
            let len = rng.random_range(0..2048);
            let mut bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
            let f = RawFormat {
                fs_hz: 1e6,
                block: rng.random_range(8..40),
                sample: SampleType::parse(types[rng.random_range(0..types.len())]).unwrap(),
                beams: rng.random_range(1..4),
                layout: if rng.random() {
                    Layout::Planar
                } else {
                    Layout::Interleaved
                },
            };
            let limit = rng.random_range(0..4096u64);
            let mut r = RawReader::new(&bytes[..], "x", f, 0, Some(limit));
            let mut out = Vec::new();
            for _ in 0..200 {
                if !matches!(r.next_record(&mut out), Ok(true)) {
                    break;
                }
            }
            let mut p = crate::head::serial::LineParser::new(3);
            for line in bytes.split(|&b| b == b'\n') {
                if let Ok(crate::head::serial::Line::Row { t_s, freqs_hz }) = p.parse(line) {
                    p.record(t_s, &freqs_hz, &mut out).unwrap();
                }
            }
            let _ = SampleType::parse(&String::from_utf8_lossy(&bytes[..bytes.len().min(12)]));
            // A WAV: random bytes, or a valid header over random bytes with random sizes.
            if round % 2 == 0 && bytes.len() > 44 {
                bytes[..4].copy_from_slice(b"RIFF");
                bytes[8..16].copy_from_slice(b"WAVEfmt ");
                bytes[16..20].copy_from_slice(&16u32.to_le_bytes());
                bytes[20..22].copy_from_slice(&[1, 0]);
                bytes[22..24].copy_from_slice(&[rng.random_range(1..7), 0]);
                bytes[36..40].copy_from_slice(b"data");
            }
            let wav = dir.path().join("x.wav");
            std::fs::write(&wav, &bytes).unwrap();
            if let Ok((_, mut src)) = crate::head::wav::WavInfo::open(&wav, 3, 8) {
                for _ in 0..200 {
                    if !matches!(src.next_record(&mut out), Ok(true)) {
                        break;
                    }
                }
            }
            // A SigMF metadata file with random values in its keys.
            let meta = format!(
                r#"{{"global":{{"core:datatype":"{}","core:sample_rate":{},"core:num_channels":{},"core:trailing_bytes":{}}},"captures":[{{"core:sample_start":0,"core:header_bytes":{}}}]}}"#,
                types[rng.random_range(0..types.len())],
                [1e6, 0.0, -1.0, 1e300][rng.random_range(0..4)],
                rng.random_range(0..5),
                rng.random_range(0..3000),
                rng.random_range(0..3000),
            );
            std::fs::write(dir.path().join("x.sigmf-meta"), meta).unwrap();
            std::fs::write(dir.path().join("x.sigmf-data"), &bytes).unwrap();
            if let Ok((_, mut src)) =
                crate::head::sigmf::SigmfInfo::open(&dir.path().join("x"), 3, 8)
            {
                for _ in 0..200 {
                    if !matches!(src.next_record(&mut out), Ok(true)) {
                        break;
                    }
                }
            }
        }
    }
}
