//! SigMF recordings (sigmf.org, `sigmf:PATH`): a JSON `.sigmf-meta` beside a headerless
//! `.sigmf-data`, read as sample blocks and written by `tldv export REC --format sigmf`.
//!
//! Read: `global` gives `core:datatype` (`ci16_le`, `rf32_le`, `ri16_be`, … every type of the
//! spec except `u16`/`u32`), `core:sample_rate` (required here: the DSP needs it),
//! `core:num_channels` (interleaved channels, default 1: one channel per beam, complex types
//! I/Q beams, real types real beams), a non-conforming dataset's `core:dataset` and
//! `core:trailing_bytes`; the first capture's `core:header_bytes` (skipped) and
//! `core:datetime` (the start time, shown by `tldv check` and in the log). Blocks are the
//! config's `dsp.n` samples per channel, block k at head time (k·n)/fs. `core:metadata_only`
//! recordings and captures after the first with their own `core:header_bytes` are refused
//! with a message naming the key.
//!
//! Written (`tldv export`): a conforming pair `BASE.sigmf-data` / `BASE.sigmf-meta` with the
//! record's samples interleaved per channel (one channel per beam), one capture with the
//! recording's creation time, and one annotation per block:
//!
//! ```json
//! { "core:sample_start": 1024, "core:sample_count": 1024, "core:label": "block 1",
//!   "tldv:doppler_hz": [-5622014.5, 5622014.5, 5622014.5], "tldv:valid": [true, true, true],
//!   "tldv:snr_db": [31.2, 30.8, 31.0] }
//! ```
//!
//! (`tldv` is declared in `core:extensions` as an optional extension.)

use crate::head::raw::{BlockSource, Layout, RawFormat, RawReader, SampleType};
use serde_json::{json, Value};
use std::io::{BufReader, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Largest `.sigmf-meta` read (annotations of a long recording make it large).
pub const MAX_META_BYTES: u64 = 256 << 20;

/// Why a SigMF recording cannot be read (or written); each names the file and the key.
#[derive(Debug, Error)]
pub enum SigmfError {
    /// A file cannot be read or written.
    #[error("{file}")]
    Io {
        /// The file.
        file: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The metadata is not JSON.
    #[error("{file}: not JSON")]
    Json {
        /// The file.
        file: String,
        /// serde_json's message (line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A key is missing, of the wrong type or not supported.
    #[error("{file}: `{key}`: {message}")]
    Key {
        /// The file.
        file: String,
        /// The key (`global.core:datatype`, `captures[1].core:header_bytes`).
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// What a `.sigmf-meta` says, as beams.
#[derive(Debug, Clone)]
pub struct SigmfInfo {
    /// The metadata file.
    pub meta: PathBuf,
    /// The dataset file.
    pub data: PathBuf,
    /// `core:datatype`.
    pub datatype: String,
    /// `core:num_channels`.
    pub channels: usize,
    /// `core:datetime` of the first capture, as written.
    pub datetime: Option<String>,
    /// Bytes of header skipped before the samples.
    pub header_bytes: u64,
    /// Bytes of sample data.
    pub data_bytes: u64,
    /// `core:hw` or `core:recorder`, when given.
    pub hardware: Option<String>,
    /// The block shape.
    pub format: RawFormat,
}

/// The `.sigmf-meta` and `.sigmf-data` of `path` (either file or their base name).
pub fn paths(path: &Path) -> (PathBuf, PathBuf) {
    let s = path.display().to_string();
    let base = s
        .strip_suffix(".sigmf-meta")
        .or_else(|| s.strip_suffix(".sigmf-data"))
        .or_else(|| s.strip_suffix("."))
        .unwrap_or(&s)
        .to_string();
    (
        PathBuf::from(format!("{base}.sigmf-meta")),
        PathBuf::from(format!("{base}.sigmf-data")),
    )
}

impl SigmfInfo {
    /// Read the metadata of the recording at `path` for `beams` beams and blocks of `n`.
    pub fn open(
        path: &Path,
        beams: usize,
        n: usize,
    ) -> Result<(Self, Box<dyn BlockSource>), SigmfError> {
        let (meta, mut data) = paths(path);
        let file = meta.display().to_string();
        let text = crate::limits::read_text_file(&meta, MAX_META_BYTES).map_err(|source| {
            SigmfError::Io {
                file: file.clone(),
                source,
            }
        })?;
        let v: Value = serde_json::from_str(&text).map_err(|source| SigmfError::Json {
            file: file.clone(),
            source,
        })?;
        let key = |key: &str, message: String| SigmfError::Key {
            file: file.clone(),
            key: key.to_string(),
            message,
        };
        let global = v.get("global").and_then(Value::as_object).ok_or_else(|| {
            key(
                "global",
                "missing: a SigMF metadata file has a global object".into(),
            )
        })?;
        let datatype = global
            .get("core:datatype")
            .and_then(Value::as_str)
            .ok_or_else(|| key("global.core:datatype", "missing or not a string".into()))?
            .to_string();
        let sample = SampleType::parse(&datatype)
            .ok()
            .filter(|_| datatype.starts_with(['c', 'r']))
            .ok_or_else(|| {
                key(
                    "global.core:datatype",
                    format!(
                        "{datatype:?} is not a datatype this reader takes (c|r)(f32|f64|i32|i16|i8|u8)(_le|_be)"
                    ),
                )
            })?;
        let fs_hz = global
            .get("core:sample_rate")
            .and_then(Value::as_f64)
            .ok_or_else(|| {
                key(
                    "global.core:sample_rate",
                    "missing: the DSP needs the sample rate".into(),
                )
            })?;
        let channels = match global.get("core:num_channels") {
            None => 1,
            Some(c) => c
                .as_u64()
                .and_then(|c| usize::try_from(c).ok())
                .filter(|&c| c >= 1)
                .ok_or_else(|| {
                    key(
                        "global.core:num_channels",
                        format!("{c} is not a count ≥ 1"),
                    )
                })?,
        };
        if channels != beams {
            return Err(key(
                "global.core:num_channels",
                format!(
                    "{channels} channel(s), but the geometry has {beams} beams: one channel per \
                     beam ({} beams)",
                    if sample.complex { "I/Q" } else { "real" }
                ),
            ));
        }
        if global.get("core:metadata_only").and_then(Value::as_bool) == Some(true) {
            return Err(key(
                "global.core:metadata_only",
                "true: this recording has no samples".into(),
            ));
        }
        if let Some(ds) = global.get("core:dataset") {
            let name = ds
                .as_str()
                .filter(|n| !n.contains('/') && !n.is_empty())
                .ok_or_else(|| key("global.core:dataset", "not a file name".into()))?;
            data = meta.with_file_name(name);
        }
        let trailing = global
            .get("core:trailing_bytes")
            .map(|t| {
                t.as_u64()
                    .ok_or_else(|| key("global.core:trailing_bytes", format!("{t} is not a count")))
            })
            .transpose()?
            .unwrap_or(0);
        let captures = match v.get("captures") {
            None => Vec::new(),
            Some(c) => c
                .as_array()
                .cloned()
                .ok_or_else(|| key("captures", "not an array".into()))?,
        };
        let mut header_bytes = 0;
        let mut datetime = None;
        for (i, c) in captures.iter().enumerate() {
            if let Some(h) = c.get("core:header_bytes") {
                let h = h.as_u64().ok_or_else(|| {
                    key(
                        &format!("captures[{i}].core:header_bytes"),
                        format!("{h} is not a count"),
                    )
                })?;
                if i > 0 && h > 0 {
                    return Err(key(
                        &format!("captures[{i}].core:header_bytes"),
                        "headers inside the dataset (after the first capture) are not supported"
                            .into(),
                    ));
                }
                header_bytes = h;
            }
            if i == 0 {
                datetime = c
                    .get("core:datetime")
                    .and_then(Value::as_str)
                    .map(str::to_string);
            }
        }
        let hardware = global
            .get("core:hw")
            .or_else(|| global.get("core:recorder"))
            .and_then(Value::as_str)
            .map(str::to_string);
        let format = RawFormat {
            fs_hz,
            block: u32::try_from(n).unwrap_or(u32::MAX),
            sample,
            beams,
            layout: Layout::Interleaved,
        };
        format
            .validate("dsp.n / the SigMF global")
            .map_err(|e| key("global.core:sample_rate", e.to_string()))?;
        let dfile = data.display().to_string();
        let len = std::fs::metadata(&data)
            .map_err(|source| SigmfError::Io {
                file: dfile.clone(),
                source,
            })?
            .len();
        let data_bytes = len.saturating_sub(header_bytes).saturating_sub(trailing);
        let info = SigmfInfo {
            meta: meta.clone(),
            data: data.clone(),
            datatype,
            channels,
            datetime,
            header_bytes,
            data_bytes,
            hardware,
            format,
        };
        let mut f = std::fs::File::open(&data).map_err(|source| SigmfError::Io {
            file: dfile.clone(),
            source,
        })?;
        if header_bytes > 0 {
            use std::io::Seek;
            f.seek(std::io::SeekFrom::Start(header_bytes))
                .map_err(|source| SigmfError::Io {
                    file: dfile.clone(),
                    source,
                })?;
        }
        let mut r = RawReader::new(
            BufReader::with_capacity(1 << 20, f),
            &dfile,
            format,
            header_bytes,
            Some(data_bytes),
        );
        r.set_description(info.describe());
        Ok((info, Box::new(r)))
    }

    /// `SigMF x.sigmf-meta: ci16_le, 3 channel(s) at 10000000 Hz → 3 I/Q beams, 0.5 s from
    /// 2026-12-18T10:00:00Z, blocks of 1024`.
    pub fn describe(&self) -> String {
        let per = (self.format.sample.byte_len() * self.channels) as f64;
        format!(
            "SigMF {}: {}, {} channel(s) at {} Hz → {} {} beams, {:.3} s from {}{}, blocks of \
             {} ({:.1} blocks/s)",
            self.meta.display(),
            self.datatype,
            self.channels,
            self.format.fs_hz,
            self.format.beams,
            if self.format.sample.complex {
                "I/Q"
            } else {
                "real"
            },
            self.data_bytes as f64 / per / self.format.fs_hz,
            self.datetime.as_deref().unwrap_or("an unknown time"),
            self.hardware
                .as_deref()
                .map(|h| format!(" ({h})"))
                .unwrap_or_default(),
            self.format.block,
            self.format.block_rate_hz(),
        )
    }
}

/// One block's annotation: where it is and what the DSP made of it.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockNote {
    /// First sample (per channel) of the block.
    pub sample_start: u64,
    /// Samples per channel.
    pub sample_count: u64,
    /// Estimated Doppler per beam, Hz (`None`: no valid estimate).
    pub doppler_hz: Vec<Option<f64>>,
    /// SNR per beam, dB.
    pub snr_db: Vec<Option<f64>>,
}

/// Writes a SigMF recording: samples appended block by block to the dataset, the metadata
/// (with one annotation per block) at [`SigmfWriter::finish`].
pub struct SigmfWriter<W: Write> {
    data: W,
    sample: SampleType,
    channels: usize,
    fs_hz: f64,
    notes: Vec<Value>,
    samples: u64,
    bytes: Vec<u8>,
}

impl<W: Write> SigmfWriter<W> {
    /// A writer of `channels` interleaved channels of `sample` at `fs_hz` into `data`.
    pub fn new(data: W, sample: SampleType, channels: usize, fs_hz: f64) -> Self {
        SigmfWriter {
            data,
            sample,
            channels,
            fs_hz,
            notes: Vec::new(),
            samples: 0,
            bytes: Vec::new(),
        }
    }

    /// Samples per channel written so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Append one block: `planes[b]` holds beam b's samples as little-endian bytes of the
    /// writer's sample type (all planes the same length), interleaved here per sample.
    pub fn write_block(
        &mut self,
        planes: &[&[u8]],
        note: Option<BlockNote>,
    ) -> std::io::Result<()> {
        let w = self.sample.byte_len();
        let n = planes.first().map_or(0, |p| p.len() / w);
        self.bytes.clear();
        for k in 0..n {
            for p in planes {
                self.bytes.extend_from_slice(&p[k * w..(k + 1) * w]);
            }
        }
        self.data.write_all(&self.bytes)?;
        if let Some(note) = note {
            let opt = |v: &[Option<f64>]| -> Vec<Value> {
                v.iter()
                    .map(|x| x.map_or(Value::Null, |x| json!(x)))
                    .collect()
            };
            self.notes.push(json!({
                "core:sample_start": note.sample_start,
                "core:sample_count": note.sample_count,
                "core:label": format!("block {}", self.notes.len()),
                "tldv:doppler_hz": opt(&note.doppler_hz),
                "tldv:valid": note.doppler_hz.iter().map(Option::is_some).collect::<Vec<_>>(),
                "tldv:snr_db": opt(&note.snr_db),
            }));
        }
        self.samples += n as u64;
        Ok(())
    }

    /// Flush the dataset and return the metadata JSON (`datetime`: the capture's ISO 8601
    /// start, `description`: free text).
    pub fn finish(mut self, datetime: Option<&str>, description: &str) -> std::io::Result<String> {
        self.data.flush()?;
        let mut capture = json!({ "core:sample_start": 0 });
        if let Some(d) = datetime {
            capture["core:datetime"] = json!(d);
        }
        let meta = json!({
            "global": {
                "core:datatype": self.sample.sigmf_name(),
                "core:sample_rate": self.fs_hz,
                "core:num_channels": self.channels,
                "core:version": "1.0.0",
                "core:recorder": concat!("tldv ", env!("CARGO_PKG_VERSION")),
                "core:description": description,
                "core:extensions": [
                    { "name": "tldv", "version": "1.0.0", "optional": true }
                ],
            },
            "captures": [capture],
            "annotations": self.notes,
        });
        Ok(serde_json::to_string_pretty(&meta).unwrap_or_default())
    }
}

/// ISO 8601 UTC (`2026-12-18T10:00:00.123456789Z`) of `ns` since the Unix epoch.
pub fn iso8601(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let frac = ns % 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{frac:09}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn iso8601_of_known_instants() {
        assert_eq!(iso8601(0), "1970-01-01T00:00:00.000000000Z");
        assert_eq!(
            iso8601(1_798_106_400_500_000_000),
            "2026-12-24T10:00:00.500000000Z"
        );
    }

    #[test]
    fn paths_from_either_file_or_the_base() {
        for p in ["a/x", "a/x.sigmf-meta", "a/x.sigmf-data"] {
            let (m, d) = paths(Path::new(p));
            assert_eq!(m, Path::new("a/x.sigmf-meta"));
            assert_eq!(d, Path::new("a/x.sigmf-data"));
        }
    }

    #[test]
    fn a_written_recording_reads_back_and_bad_keys_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("r");
        let (meta, data) = paths(&base);
        let st = SampleType::parse("ci16").unwrap();
        let mut w = SigmfWriter::new(std::fs::File::create(&data).unwrap(), st, 3, 1e6);
        // Two blocks of 8 samples: beam b sample k = (100 b + k, −k).
        for blk in 0..2i16 {
            let planes: Vec<Vec<u8>> = (0..3i16)
                .map(|b| {
                    (0..8i16)
                        .flat_map(|k| {
                            let k = k + 8 * blk;
                            [(100 * b + k).to_le_bytes(), (-k).to_le_bytes()].concat()
                        })
                        .collect()
                })
                .collect();
            let refs: Vec<&[u8]> = planes.iter().map(Vec::as_slice).collect();
            w.write_block(&refs, None).unwrap();
        }
        std::fs::write(&meta, w.finish(Some("2026-12-18T10:00:00Z"), "t").unwrap()).unwrap();
        let (info, mut src) = SigmfInfo::open(&base, 3, 8).unwrap();
        assert_eq!(info.datetime.as_deref(), Some("2026-12-18T10:00:00Z"));
        let mut rec = Vec::new();
        assert!(src.next_record(&mut rec).unwrap());
        assert!(src.next_record(&mut rec).unwrap());
        let v = crate::head::protocol::decode(&rec).unwrap();
        let b2: Vec<_> = v.samples(1).unwrap().complex().unwrap().collect();
        assert_eq!(b2[3], num_complex::Complex::new(111.0, -11.0));
        assert!(!src.next_record(&mut rec).unwrap());
        // Wrong channel count, missing rate: errors name the file and the key.
        let e = SigmfInfo::open(&base, 4, 8).err().unwrap().to_string();
        assert!(
            e.contains("r.sigmf-meta") && e.contains("core:num_channels"),
            "{e}"
        );
        let text = std::fs::read_to_string(&meta)
            .unwrap()
            .replace("core:sample_rate", "x:y");
        std::fs::write(&meta, text).unwrap();
        let e = SigmfInfo::open(&base, 3, 8).err().unwrap().to_string();
        assert!(e.contains("core:sample_rate"), "{e}");
    }
}
