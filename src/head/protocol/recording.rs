//! Recording files: what `tldv simulate --out` writes and the replay tool reads.
//!
//! Layout (little-endian):
//!
//! ```text
//! file header
//!  0  magic         [u8; 8]  "TLDVREC\0"
//!  8  version       u16      2 (1 is read too: no sampling text, offset 22 reserved)
//! 10  header_len    u16      24 + creator_len + sampling_len
//! 12  created_ns    u64      creation time, ns since the Unix epoch
//! 20  creator_len   u16      bytes of the creator text
//! 22  sampling_len  u16      bytes of the sampling text (0: not recorded)
//! 24  creator       UTF-8    e.g. "tldv 0.1.0 simulate config/scenarios/straight.toml"
//!  …  sampling      UTF-8    how the head sampled, a TOML table, e.g.
//!                            `direction = { real-shift = { shift_hz = 2500000.0 } }`
//!                            (interpreted by `crate::head::sampling`, not here)
//! then entries, to the end of the file
//!  0  recv_ns       u64      receive (or simulated arrival) time, ns, any epoch
//!  8  len           u32      record length
//! 12  record        [u8; len] one record (see `record`)
//! ```
//!
//! A file that ends exactly after an entry is complete; one that ends inside an entry is
//! reported as truncated, naming the entry.

use super::stream::read_full;
use super::{decode, ProtocolError, RecordView, MAX_RECORD_LEN};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::Arc;

/// Recording file magic.
pub const FILE_MAGIC: [u8; 8] = *b"TLDVREC\0";
/// Recording file version this code writes (it reads 1 and 2).
pub(crate) const FILE_VERSION: u16 = 2;
/// The first version, without the sampling text.
const FILE_VERSION_1: u16 = 1;
/// Fixed part of the file header.
pub(crate) const FILE_HEADER_FIXED_LEN: usize = 24;
/// Bytes before each record in an entry (receive time + length).
pub(crate) const ENTRY_PREFIX_LEN: usize = 12;

/// What the file header says.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FileInfo {
    /// Creation time, ns since the Unix epoch.
    pub created_ns: u64,
    /// Free text naming the program and input that made the file.
    pub creator: String,
    /// How the head sampled (a TOML table, see `crate::head::sampling`); empty when unknown, e.g.
    /// a capture of a live head or a version-1 file.
    pub sampling: String,
}

/// Writes a recording to any [`Write`] (wrap files in a `BufWriter`).
#[derive(Debug)]
pub struct RecordingWriter<W: Write> {
    w: W,
    entries: u64,
}

impl<W: Write> RecordingWriter<W> {
    /// Write the file header. A header (creator and sampling texts) longer than 65 535
    /// bytes is an error.
    pub fn new(mut w: W, info: &FileInfo) -> Result<Self, ProtocolError> {
        let creator = info.creator.as_bytes();
        let sampling = info.sampling.as_bytes();
        let len = FILE_HEADER_FIXED_LEN + creator.len() + sampling.len();
        let limit = usize::from(u16::MAX);
        if len > limit {
            return Err(ProtocolError::Oversized {
                what: "recording header (creator and sampling texts)",
                len,
                limit,
            });
        }
        let mut h = Vec::with_capacity(len);
        h.extend_from_slice(&FILE_MAGIC);
        h.extend_from_slice(&FILE_VERSION.to_le_bytes());
        h.extend_from_slice(&(len as u16).to_le_bytes());
        h.extend_from_slice(&info.created_ns.to_le_bytes());
        h.extend_from_slice(&(creator.len() as u16).to_le_bytes());
        h.extend_from_slice(&(sampling.len() as u16).to_le_bytes());
        h.extend_from_slice(creator);
        h.extend_from_slice(sampling);
        w.write_all(&h)
            .map_err(|e| ProtocolError::io("writing the recording header", &e))?;
        Ok(RecordingWriter { w, entries: 0 })
    }

    /// Append one record (already encoded) received at `recv_ns`.
    pub fn write(&mut self, recv_ns: u64, record: &[u8]) -> Result<(), ProtocolError> {
        if record.len() > MAX_RECORD_LEN {
            return Err(ProtocolError::Oversized {
                what: "recorded record",
                len: record.len(),
                limit: MAX_RECORD_LEN,
            });
        }
        let mut p = [0u8; ENTRY_PREFIX_LEN];
        p[..8].copy_from_slice(&recv_ns.to_le_bytes());
        p[8..].copy_from_slice(&(record.len() as u32).to_le_bytes());
        self.w
            .write_all(&p)
            .and_then(|()| self.w.write_all(record))
            .map_err(|e| ProtocolError::io("writing a recording entry", &e))?;
        self.entries += 1;
        Ok(())
    }

    /// Push buffered entries to the inner writer (a recorder that runs for hours flushes
    /// while idle, so a crash loses little).
    pub fn flush(&mut self) -> Result<(), ProtocolError> {
        self.w
            .flush()
            .map_err(|e| ProtocolError::io("flushing the recording", &e))
    }

    /// Entries written so far.
    pub fn entries(&self) -> u64 {
        self.entries
    }

    /// Flush and return the inner writer.
    pub fn finish(mut self) -> Result<W, ProtocolError> {
        self.w
            .flush()
            .map_err(|e| ProtocolError::io("flushing the recording", &e))?;
        Ok(self.w)
    }
}

/// Reads a recording from any [`Read`] (wrap files in a `BufReader`).
#[derive(Debug)]
pub struct RecordingReader<R: Read> {
    r: R,
    info: FileInfo,
    buf: Vec<u8>,
    entry: u64,
}

impl<R: Read> RecordingReader<R> {
    /// Read and check the file header.
    pub fn new(mut r: R) -> Result<Self, ProtocolError> {
        let mut fixed = [0u8; FILE_HEADER_FIXED_LEN];
        let got = read_full(&mut r, &mut fixed, "reading the recording header")?;
        if got >= 8 && fixed[..8] != FILE_MAGIC {
            return Err(ProtocolError::BadMagic {
                what: "recording file",
                found: fixed[..8].to_vec(),
                expected: FILE_MAGIC.to_vec(),
            });
        }
        if got < FILE_HEADER_FIXED_LEN {
            return Err(ProtocolError::Truncated {
                what: "recording file header",
                need: FILE_HEADER_FIXED_LEN,
                have: got,
            });
        }
        let version = u16::from_le_bytes([fixed[8], fixed[9]]);
        if version != FILE_VERSION && version != FILE_VERSION_1 {
            return Err(ProtocolError::UnsupportedVersion {
                what: "recording file",
                found: u32::from(version),
                supported: u32::from(FILE_VERSION),
            });
        }
        let header_len = usize::from(u16::from_le_bytes([fixed[10], fixed[11]]));
        let creator_len = usize::from(u16::from_le_bytes([fixed[20], fixed[21]]));
        let sampling_len = if version == FILE_VERSION_1 {
            0
        } else {
            usize::from(u16::from_le_bytes([fixed[22], fixed[23]]))
        };
        let texts = creator_len + sampling_len;
        if header_len != FILE_HEADER_FIXED_LEN + texts {
            return Err(ProtocolError::PayloadLength {
                found: header_len,
                expected: FILE_HEADER_FIXED_LEN + texts,
                why: format!(
                    "the recording header's {FILE_HEADER_FIXED_LEN} fixed bytes + \
                     {creator_len} creator bytes + {sampling_len} sampling bytes"
                ),
            });
        }
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&fixed[12..20]);
        let mut text = vec![0u8; texts];
        let got = read_full(&mut r, &mut text, "reading the recording header")?;
        if got < texts {
            return Err(ProtocolError::Truncated {
                what: "recording file header",
                need: header_len,
                have: FILE_HEADER_FIXED_LEN + got,
            });
        }
        let (creator, sampling) = text.split_at(creator_len);
        Ok(RecordingReader {
            r,
            info: FileInfo {
                created_ns: u64::from_le_bytes(ts),
                creator: String::from_utf8_lossy(creator).into_owned(),
                sampling: String::from_utf8_lossy(sampling).into_owned(),
            },
            buf: Vec::new(),
            entry: 0,
        })
    }

    /// The file header.
    pub fn info(&self) -> &FileInfo {
        &self.info
    }

    /// Read the next entry's raw record bytes: `Ok(None)` at the end of the file.
    pub fn next_raw(&mut self) -> Result<Option<(u64, &[u8])>, ProtocolError> {
        Ok(self.read_entry()?.map(|t| (t, self.buf.as_slice())))
    }

    /// Read the next entry into `self.buf`; its receive time, `None` at the end of the file.
    fn read_entry(&mut self) -> Result<Option<u64>, ProtocolError> {
        let mut p = [0u8; ENTRY_PREFIX_LEN];
        let got = read_full(&mut self.r, &mut p, "reading a recording entry")?;
        if got == 0 {
            return Ok(None);
        }
        self.entry += 1;
        if got < ENTRY_PREFIX_LEN {
            return Err(ProtocolError::Truncated {
                what: "recording entry prefix",
                need: ENTRY_PREFIX_LEN,
                have: got,
            });
        }
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&p[..8]);
        let len = u32::from_le_bytes([p[8], p[9], p[10], p[11]]) as usize;
        if len > MAX_RECORD_LEN {
            return Err(ProtocolError::Oversized {
                what: "recorded record",
                len,
                limit: MAX_RECORD_LEN,
            });
        }
        self.buf.clear();
        self.buf.resize(len, 0);
        let got = read_full(&mut self.r, &mut self.buf, "reading a recording entry")?;
        if got < len {
            return Err(ProtocolError::Truncated {
                what: "recorded record",
                need: len,
                have: got,
            });
        }
        Ok(Some(u64::from_le_bytes(ts)))
    }

    /// Read and decode the next entry: `Ok(None)` at the end of the file.
    pub fn next_record(&mut self) -> Result<Option<(u64, RecordView<'_>)>, ProtocolError> {
        match self.next_raw()? {
            None => Ok(None),
            Some((t, bytes)) => Ok(Some((t, decode(bytes)?))),
        }
    }

    /// 1-based number of the entry last read (for error messages).
    pub fn entry_number(&self) -> u64 {
        self.entry
    }
}

/// A corrupt entry of a recording file (a truncated entry, a bad record length, a read
/// error), named by file and entry.
#[derive(Debug, thiserror::Error)]
#[error("{}: entry {entry}", path.display())]
pub struct EntryError {
    /// The recording.
    pub path: PathBuf,
    /// 1-based entry number.
    pub entry: u64,
    /// What is wrong with it.
    #[source]
    pub source: ProtocolError,
}

/// One entry of a recording: its receive time (ns) and its record's bytes.
pub type Entry<'a> = (u64, &'a [u8]);

/// A recording as a record source, the one reader of `tldv run`'s `file:` input (live and
/// at `pace = "fast"`) and of `tldv-replay offline`: one record in memory at a time. A
/// corrupt entry ends it (the framing after it is lost): it is handed on once, to be counted
/// as malformed input, and stays available as [`RecordingEntries::corrupt`].
#[derive(Debug)]
pub struct RecordingEntries<R: Read> {
    reader: RecordingReader<R>,
    path: PathBuf,
    corrupt: Option<Arc<EntryError>>,
}

impl<R: Read> RecordingEntries<R> {
    /// The entries of `reader`, a recording read from `path` (for the errors).
    pub fn new(reader: RecordingReader<R>, path: impl Into<PathBuf>) -> Self {
        RecordingEntries {
            reader,
            path: path.into(),
            corrupt: None,
        }
    }

    /// The next entry: its receive time (ns) and record. `None` at the end of the file and
    /// after a corrupt entry.
    pub fn next_entry(&mut self) -> Option<Result<Entry<'_>, Arc<EntryError>>> {
        if self.corrupt.is_some() {
            return None;
        }
        match self.reader.read_entry() {
            Ok(Some(t)) => Some(Ok((t, self.reader.buf.as_slice()))),
            Ok(None) => None,
            Err(source) => {
                let e = Arc::new(EntryError {
                    path: self.path.clone(),
                    entry: self.reader.entry_number(),
                    source,
                });
                self.corrupt = Some(Arc::clone(&e));
                Some(Err(e))
            }
        }
    }

    /// [`RecordingEntries::next_entry`] as the offline run pulls it: the record into `buf`.
    pub fn next_into(&mut self, buf: &mut Vec<u8>) -> Option<Result<(), Arc<EntryError>>> {
        Some(self.next_entry()?.map(|(_, bytes)| {
            buf.clear();
            buf.extend_from_slice(bytes);
        }))
    }

    /// The corrupt entry that ended the recording, if one did.
    pub fn corrupt(&self) -> Option<&Arc<EntryError>> {
        self.corrupt.as_ref()
    }

    /// The file header.
    pub fn info(&self) -> &FileInfo {
        self.reader.info()
    }
}
