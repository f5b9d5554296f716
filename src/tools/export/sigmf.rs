//! `tldv export REC --format sigmf --out BASE`: a recording of sample records as a SigMF
//! recording (`BASE.sigmf-data`, `BASE.sigmf-meta`), one channel per beam, with an annotation
//! per block carrying the Doppler frequencies the gateway's DSP estimates from it (the file
//! layout is [`crate::head::sigmf`]'s).
//!
//! The samples are copied bit for bit (an `i16` record becomes `ri16_le`, `ci16` `ci16_le`,
//! `f32` `rf32_le`, `cf32` `cf32_le`): what the `sigmf` package reads back is exactly what
//! the head sent. Every record must have the first one's shape (beams, N, fs, format);
//! blocks follow one another with no gap in the dataset (a sequence gap in the recording is
//! noted in `core:description`).

use crate::app::assemble::build_pipeline;
use crate::app::config::{Config, InputSource};
use crate::head::protocol::recording::RecordingReader;
use crate::head::protocol::{ProtocolError, RecordKind, SampleFormat};
use crate::head::raw::SampleType;
use crate::head::sigmf::{iso8601, paths, BlockNote, SigmfWriter};
use std::io::Write;
use std::path::Path;
use thiserror::Error;

/// Why a recording cannot be exported to SigMF; each names the file (and the entry).
#[derive(Debug, Error)]
pub enum SigmfExportError {
    /// The recording cannot be read.
    #[error("recording {file}, entry {entry}")]
    Read {
        /// The recording.
        file: String,
        /// 1-based entry.
        entry: u64,
        /// Why.
        #[source]
        source: ProtocolError,
    },
    /// A record does not fit the SigMF dataset (Doppler record, another shape).
    #[error("recording {file}, entry {entry}: {message}")]
    Shape {
        /// The recording.
        file: String,
        /// 1-based entry.
        entry: u64,
        /// What is wrong.
        message: String,
    },
    /// The gateway cannot be assembled for the DSP.
    #[error("assembling the DSP")]
    Assemble(#[source] crate::app::assemble::AssembleError),
    /// Writing the output failed.
    #[error("cannot write {file}")]
    Write {
        /// The file.
        file: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// What was exported.
#[derive(Debug, Clone, PartialEq)]
pub struct SigmfSummary {
    /// Blocks (records) written.
    pub blocks: u64,
    /// Samples per channel written.
    pub samples: u64,
    /// `core:datatype`.
    pub datatype: String,
}

/// Export the recording `rec` to `BASE.sigmf-data` and `BASE.sigmf-meta`, estimating each
/// block's Doppler with `config`'s DSP (the recording's sampling mode applies, as in `tldv run
/// --input file:REC`). Both files are written beside their final names and renamed into
/// place when complete.
pub fn export_sigmf(
    config: &Config,
    rec: &Path,
    base: &Path,
) -> Result<SigmfSummary, SigmfExportError> {
    let file = rec.display().to_string();
    let mut config = config.clone();
    config.input.source = InputSource::File(rec.to_path_buf());
    let beams = crate::app::assemble::beam_count(&config).map_err(SigmfExportError::Assemble)?;
    let mut pipeline = build_pipeline(&config, beams).map_err(SigmfExportError::Assemble)?;
    let read_err = |entry: u64, source: ProtocolError| SigmfExportError::Read {
        file: file.clone(),
        entry,
        source,
    };
    let f = std::fs::File::open(rec).map_err(|e| read_err(0, ProtocolError::io("opening", &e)))?;
    let mut reader =
        RecordingReader::new(std::io::BufReader::new(f)).map_err(|e| read_err(0, e))?;
    let created = reader.info().created_ns;
    let (meta_path, data_path) = paths(base);
    let dir = match data_path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let write_err = |p: &Path| {
        let file = p.display().to_string();
        move |source| SigmfExportError::Write { file, source }
    };
    let tmp = tempfile::NamedTempFile::new_in(&dir).map_err(write_err(&data_path))?;
    let out =
        std::io::BufWriter::with_capacity(1 << 20, tmp.reopen().map_err(write_err(&data_path))?);
    let mut writer: Option<SigmfWriter<std::io::BufWriter<std::fs::File>>> = None;
    let mut out = Some(out);
    let mut shape = None;
    let mut blocks = 0u64;
    let mut last_seq: Option<u64> = None;
    let mut gaps = 0u64;
    let mut datatype = String::new();
    loop {
        let entry = reader.entry_number() + 1;
        let Some((_, bytes)) = reader.next_raw().map_err(|e| read_err(entry, e))? else {
            break;
        };
        let bytes = bytes.to_vec();
        let v = crate::head::protocol::decode(&bytes).map_err(|e| read_err(entry, e))?;
        let h = v.header;
        let shape_err = |message: String| SigmfExportError::Shape {
            file: file.clone(),
            entry,
            message,
        };
        if h.kind == RecordKind::Doppler {
            return Err(shape_err(
                "a Doppler record: only sample records (real or I/Q) export to SigMF".into(),
            ));
        }
        let this = (v.beam_count(), h.n, h.sample_rate_hz.to_bits(), h.format);
        match shape {
            None => {
                shape = Some(this);
                let scalar = match h.format {
                    SampleFormat::I16 | SampleFormat::Ci16 => "i16",
                    _ => "f32",
                };
                let c = if h.format.is_complex() { "c" } else { "" };
                let st = SampleType::parse(&format!("{c}{scalar}_le")).map_err(shape_err)?;
                datatype = st.sigmf_name();
                if let Some(o) = out.take() {
                    writer = Some(SigmfWriter::new(o, st, v.beam_count(), h.sample_rate_hz));
                }
            }
            Some(s) if s != this => {
                return Err(shape_err(format!(
                    "{} beams × {} samples of {} at {} Hz, but the first record has {} beams × \
                     {} samples of {} at {} Hz: a SigMF dataset has one shape",
                    this.0,
                    this.1,
                    h.format.name(),
                    h.sample_rate_hz,
                    s.0,
                    s.1,
                    s.3.name(),
                    f64::from_bits(s.2)
                )))
            }
            Some(_) => {}
        }
        if let Some(p) = last_seq {
            gaps += h.sequence.saturating_sub(p).saturating_sub(1);
        }
        last_seq = Some(h.sequence);
        let n = h.n as usize;
        let w = h.format.sample_len();
        let payload = v.payload();
        let planes: Vec<&[u8]> = (0..v.beam_count())
            .map(|b| &payload[b * n * w..(b + 1) * n * w])
            .collect();
        let note = match pipeline.process(&bytes) {
            Ok(m) => BlockNote {
                sample_start: 0,
                sample_count: n as u64,
                doppler_hz: (0..m.beams)
                    .map(|b| m.valid[b].then_some(m.doppler_hz[b]))
                    .collect(),
                snr_db: (0..m.beams).map(|b| m.snr_db[b]).collect(),
            },
            Err(_) => BlockNote {
                sample_start: 0,
                sample_count: n as u64,
                doppler_hz: vec![None; v.beam_count()],
                snr_db: vec![None; v.beam_count()],
            },
        };
        if let Some(w) = writer.as_mut() {
            let note = BlockNote {
                sample_start: w.samples(),
                ..note
            };
            w.write_block(&planes, Some(note))
                .map_err(write_err(&data_path))?;
        }
        blocks += 1;
    }
    let Some(w) = writer else {
        return Err(SigmfExportError::Shape {
            file,
            entry: 1,
            message: "the recording has no records".into(),
        });
    };
    let samples = w.samples();
    let mut description = format!(
        "tldv export of {}: {blocks} blocks, one channel per beam; tldv:doppler_hz per block \
         from the gateway's DSP",
        rec.file_name()
            .map_or(file.clone(), |n| n.to_string_lossy().into_owned())
    );
    if gaps > 0 {
        description.push_str(&format!(
            "; {gaps} records missing in the recording's sequence (blocks are contiguous here)"
        ));
    }
    let meta = w
        .finish(Some(&iso8601(created)), &description)
        .map_err(write_err(&data_path))?;
    let mut mtmp = tempfile::NamedTempFile::new_in(&dir).map_err(write_err(&meta_path))?;
    mtmp.write_all(meta.as_bytes())
        .map_err(write_err(&meta_path))?;
    use std::os::unix::fs::PermissionsExt;
    for t in [tmp.as_file(), mtmp.as_file()] {
        t.set_permissions(std::fs::Permissions::from_mode(0o644))
            .map_err(write_err(&data_path))?;
    }
    tmp.persist(&data_path)
        .map_err(|e| SigmfExportError::Write {
            file: data_path.display().to_string(),
            source: e.error,
        })?;
    mtmp.persist(&meta_path)
        .map_err(|e| SigmfExportError::Write {
            file: meta_path.display().to_string(),
            source: e.error,
        })?;
    Ok(SigmfSummary {
        blocks,
        samples,
        datatype,
    })
}
