//! WAV files (RIFF/WAVE, `wav:PATH`) of DAQ and recorder software as sample blocks.
//!
//! The header gives the sample rate (any `nSamplesPerSec`), the channel count and the sample
//! format (PCM 8/16/24/32-bit or IEEE float 32-bit, plain or `WAVE_FORMAT_EXTENSIBLE`; read
//! by the `hound` crate). Channels map to beams: as many channels as the geometry has beams
//! are real samples, one beam per channel; twice as many are I/Q, two channels per beam in
//! the order I1 Q1 I2 Q2 I3 Q3. The block length is the config's `dsp.n`. Each block of
//! `dsp.n` frames becomes one sample record (`i16`/`ci16` for 16-bit PCM, `f32`/`cf32`
//! otherwise), block k at head time k·n/fs. A file that ends inside a block leaves that
//! partial block out, with an error naming the file and the sample frame.
//!
//! ```text
//! $ tldv check --input wav:bench.wav   →  input  wav:bench.wav: 3 channels of 16-bit PCM at 10000000 Hz → 3 real beams …
//! ```

use crate::head::raw::{
    BlockEncoder, BlockSource, Layout, RawError, RawFormat, ReadError, SampleType, Scalar,
};
use std::io::BufReader;
use std::path::Path;
use thiserror::Error;

/// Why a WAV file cannot be read as beams.
#[derive(Debug, Error)]
pub enum WavError {
    /// The header does not read (not RIFF/WAVE, unsupported format, cannot open).
    #[error("WAV {file}")]
    Header {
        /// The file.
        file: String,
        /// Why (hound's message).
        #[source]
        source: hound::Error,
    },
    /// The channel count fits neither real nor I/Q beams.
    #[error(
        "WAV {file}: {channels} channel(s), but the geometry has {beams} beams: expected \
         {beams} (real) or {} (I/Q, two per beam: I1 Q1 I2 Q2 …)",
        2 * beams
    )]
    Channels {
        /// The file.
        file: String,
        /// Channels in the header.
        channels: u16,
        /// Beams of the geometry.
        beams: usize,
    },
    /// The block shape is not usable (rate, block length).
    #[error("WAV {file}")]
    Shape {
        /// The file.
        file: String,
        /// Why (names the setting).
        #[source]
        source: RawError,
    },
}

/// What the header of a WAV file says, as beams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WavInfo {
    /// Its header.
    pub spec: hound::WavSpec,
    /// Frames (samples per channel).
    pub frames: u32,
    /// Channels are I/Q pairs.
    pub iq: bool,
    /// The block shape for `n` samples per block.
    pub format: RawFormat,
}

impl WavInfo {
    /// Read the header of `path` for `beams` beams and blocks of `n` samples.
    pub fn open(path: &Path, beams: usize, n: usize) -> Result<(Self, WavSource), WavError> {
        let file = path.display().to_string();
        let r = hound::WavReader::open(path).map_err(|source| WavError::Header {
            file: file.clone(),
            source,
        })?;
        let spec = r.spec();
        let channels = usize::from(spec.channels);
        let iq = if channels == beams {
            false
        } else if channels == 2 * beams {
            true
        } else {
            return Err(WavError::Channels {
                file,
                channels: spec.channels,
                beams,
            });
        };
        let scalar = match (spec.sample_format, spec.bits_per_sample) {
            (hound::SampleFormat::Int, 16) => Scalar::I16,
            (hound::SampleFormat::Int, _) => Scalar::I32,
            (hound::SampleFormat::Float, _) => Scalar::F32,
        };
        let format = RawFormat {
            fs_hz: f64::from(spec.sample_rate),
            block: u32::try_from(n).unwrap_or(u32::MAX),
            sample: SampleType {
                scalar,
                complex: iq,
                big_endian: false,
            },
            beams,
            layout: Layout::Interleaved,
        };
        format
            .validate("dsp.n / the WAV header")
            .map_err(|source| WavError::Shape {
                file: file.clone(),
                source,
            })?;
        let info = WavInfo {
            spec,
            frames: r.duration(),
            iq,
            format,
        };
        let what = info.describe(&file);
        Ok((
            info,
            WavSource {
                r,
                file,
                enc: BlockEncoder::new(format),
                buf: Vec::with_capacity(format.block_bytes()),
                block: 0,
                what,
            },
        ))
    }

    /// `wav:x.wav: 6 channels of 16-bit PCM at 10000000 Hz → 3 I/Q beams, 1.0 s, blocks of 1024`.
    pub fn describe(&self, file: &str) -> String {
        let kind = match self.spec.sample_format {
            hound::SampleFormat::Int => "PCM",
            hound::SampleFormat::Float => "float",
        };
        format!(
            "WAV {file}: {} channels of {}-bit {kind} at {} Hz → {} {} beams, {:.3} s, blocks \
             of {} ({:.1} blocks/s)",
            self.spec.channels,
            self.spec.bits_per_sample,
            self.spec.sample_rate,
            self.format.beams,
            if self.iq { "I/Q" } else { "real" },
            f64::from(self.frames) / f64::from(self.spec.sample_rate.max(1)),
            self.format.block,
            self.format.block_rate_hz(),
        )
    }
}

/// The blocks of a WAV file.
pub struct WavSource {
    r: hound::WavReader<BufReader<std::fs::File>>,
    file: String,
    enc: BlockEncoder,
    buf: Vec<u8>,
    block: u64,
    what: String,
}

impl WavSource {
    fn frame(&self) -> u64 {
        self.block * u64::from(self.enc.format().block)
    }

    fn failed(&self, at: String, e: hound::Error) -> ReadError {
        ReadError::Other {
            file: self.file.clone(),
            at,
            source: Box::new(e),
        }
    }
}

impl BlockSource for WavSource {
    fn format(&self) -> &RawFormat {
        self.enc.format()
    }

    fn next_record(&mut self, out: &mut Vec<u8>) -> Result<bool, ReadError> {
        let f = *self.enc.format();
        let per_block = f.block as usize * f.beams * if f.sample.complex { 2 } else { 1 };
        self.buf.clear();
        let mut got = 0usize;
        let start = self.frame();
        let channels = usize::from(self.r.spec().channels).max(1);
        let frame_of = |got: usize| start + (got / channels) as u64;
        macro_rules! read {
            ($t:ty) => {
                for s in self.r.samples::<$t>().take(per_block) {
                    match s {
                        Ok(v) => self.buf.extend_from_slice(&v.to_le_bytes()),
                        Err(e) => {
                            let at = format!("sample frame {}", frame_of(got));
                            return Err(self.failed(at, e));
                        }
                    }
                    got += 1;
                }
            };
        }
        match f.sample.scalar {
            Scalar::I16 => read!(i16),
            Scalar::I32 => read!(i32),
            _ => read!(f32),
        }
        if got == 0 {
            return Ok(false);
        }
        if got < per_block {
            return Err(ReadError::Partial {
                file: self.file.clone(),
                block: self.block,
                at: format!("sample frame {start}"),
                have: format!("{} of its {} sample frames", got / channels, f.block),
            });
        }
        self.enc
            .encode(&self.buf, self.block, out)
            .map_err(|source| ReadError::Data {
                file: self.file.clone(),
                at: format!("sample frame {start}"),
                source,
            })?;
        self.block += 1;
        Ok(true)
    }

    fn next_time_ns(&self) -> u64 {
        self.enc.format().block_time_ns(self.block)
    }

    fn describe(&self) -> String {
        self.what.clone()
    }
}
