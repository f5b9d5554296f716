//! `tldv estimate`: raw little-endian samples of one beam on stdin (or a file) → one line per
//! block of K·N samples with the estimated Doppler frequency, SNR and validity.
//!
//! ```text
//! $ tldv estimate --fs-hz 10e6 --n 1024 --format cf32 --json < beam1.cf32
//! {"block":0,"frequency_hz":1234567.8,"snr_db":0.1,"block_snr_db":30.2,"peak_hz":1234567.8,"sigma_hz":15.7,"line_width_hz":0.0,"line_snr_db":30.1,"sign_assumed":false,"valid":true}
//! {"block":1,"frequency_hz":null,...,"valid":false,"reason":"low-snr","message":"low SNR: 9.8 dB < 18.0 dB"}
//! ```

use crate::dsp::{BeamEstimator, Estimate, EstimatorConfig, EstimatorKind, Sign, Window};
use crate::head::sampling::SamplingMode;
use anyhow::{bail, Context};
use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;

/// Sample format on the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Real, signed 16-bit little-endian.
    I16,
    /// Real, 32-bit float little-endian.
    F32,
    /// Complex I/Q, interleaved signed 16-bit little-endian.
    Ci16,
    /// Complex I/Q, interleaved 32-bit float little-endian.
    Cf32,
}

/// Window choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WindowArg {
    /// No window (required by all but the parabolic estimator).
    Rectangular,
    /// Hann.
    Hann,
    /// 4-term Blackman–Harris.
    BlackmanHarris,
}

/// Sign assumed for real samples without an optical shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SignArg {
    /// Report +|f|.
    Positive,
    /// Report −|f|.
    Negative,
}

/// Flags of `tldv estimate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample rate in Hz.
    #[arg(long)]
    fs_hz: f64,
    /// Block length N (samples, or I/Q pairs).
    #[arg(long)]
    n: usize,
    /// Sample format of the input.
    #[arg(long, value_enum)]
    format: Format,
    /// Interpolator: aboutanios-mulgrew (default), quinn2, macleod, jacobsen, parabolic.
    #[arg(long, default_value = "aboutanios-mulgrew")]
    estimator: String,
    /// FFT window.
    #[arg(long, value_enum, default_value = "rectangular")]
    window: WindowArg,
    /// Search band of the spectral peak, "MIN,MAX" in Hz (signed for I/Q).
    #[arg(long, value_name = "MIN,MAX", allow_hyphen_values = true)]
    band_hz: Option<String>,
    /// Known optical frequency shift in Hz (real input): Doppler = f_peak − shift.
    #[arg(long)]
    shift_hz: Option<f64>,
    /// Sign given to real unshifted input (the output flags it as assumed).
    #[arg(long, value_enum, default_value = "positive")]
    assume_sign: SignArg,
    /// K: blocks whose spectra are averaged per estimate (each line then covers K·N samples).
    #[arg(long, default_value_t = 1)]
    average: usize,
    /// Minimum detection SNR (N·K·SNR) in dB.
    #[arg(long, allow_hyphen_values = true)]
    min_block_snr_db: Option<f64>,
    /// Read samples from this file instead of stdin.
    #[arg(long)]
    input: Option<PathBuf>,
    /// One JSON object per line instead of human-readable lines.
    #[arg(long)]
    json: bool,
}

fn parse_band(s: &str) -> anyhow::Result<(f64, f64)> {
    let (a, b) = s
        .split_once(',')
        .with_context(|| format!("--band-hz {s:?}: expected MIN,MAX in Hz, e.g. 1e5,4.9e6"))?;
    let lo: f64 = a
        .trim()
        .parse()
        .with_context(|| format!("--band-hz: bad MIN {a:?}"))?;
    let hi: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("--band-hz: bad MAX {b:?}"))?;
    if lo >= hi {
        bail!("--band-hz {s:?}: MIN must be below MAX");
    }
    Ok((lo, hi))
}

/// Build the estimator configuration from the flags.
fn config(a: &Args) -> anyhow::Result<EstimatorConfig> {
    let iq = matches!(a.format, Format::Ci16 | Format::Cf32);
    let direction = match (iq, a.shift_hz) {
        (true, Some(_)) => bail!("--shift-hz applies to real input only (format i16 or f32)"),
        (true, None) => SamplingMode::Iq,
        (false, Some(shift_hz)) => SamplingMode::RealShift { shift_hz },
        (false, None) => SamplingMode::RealUnsigned,
    };
    let mut cfg = EstimatorConfig {
        fs_hz: a.fs_hz,
        n: a.n,
        window: match a.window {
            WindowArg::Rectangular => Window::Rectangular,
            WindowArg::Hann => Window::Hann,
            WindowArg::BlackmanHarris => Window::BlackmanHarris,
        },
        estimator: EstimatorKind::from_name(&a.estimator)?,
        band_hz: a.band_hz.as_deref().map(parse_band).transpose()?,
        direction,
        assumed_sign: match a.assume_sign {
            SignArg::Positive => Sign::Positive,
            SignArg::Negative => Sign::Negative,
        },
        averaging_blocks: a.average,
        ..Default::default()
    };
    if let Some(m) = a.min_block_snr_db {
        cfg.min_block_snr_db = m;
    }
    if matches!(a.format, Format::F32 | Format::Cf32) {
        // Float input has no natural full scale: only flag absurd magnitudes as clipped.
        cfg.clip_level = f32::MAX as f64;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// One output line.
fn line(block: u64, e: &Estimate, json: bool) -> String {
    if json {
        let mut v = serde_json::json!({
            "block": block,
            "frequency_hz": e.result.ok(),
            "snr_db": e.snr_db,
            "block_snr_db": e.block_snr_db,
            "peak_hz": e.peak_hz,
            "sigma_hz": e.sigma_hz,
            "line_width_hz": e.line_width_hz,
            "line_snr_db": e.line_snr_db,
            "sign_assumed": e.sign_assumed,
            "valid": e.result.is_ok(),
        });
        if let (Err(why), Some(obj)) = (e.result, v.as_object_mut()) {
            obj.insert("reason".into(), why.code().into());
            obj.insert("message".into(), why.to_string().into());
        }
        v.to_string()
    } else {
        let snr = match (e.snr_db, e.block_snr_db) {
            (Some(s), Some(b)) => format!("SNR {s:.1} dB (detection {b:.1} dB)"),
            _ => "SNR n/a".to_string(),
        };
        match e.result {
            Ok(f) => format!(
                "block {block}: {f:.2} Hz ± {:.2} Hz{}  {snr}",
                e.sigma_hz.unwrap_or(f64::NAN),
                if e.sign_assumed {
                    " (sign assumed)"
                } else {
                    ""
                }
            ),
            Err(why) => format!("block {block}: invalid ({}): {why}  {snr}", why.code()),
        }
    }
}

/// Read until `buf` is full or the input ends; returns the bytes read.
fn read_block(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Run `tldv estimate`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let cfg = config(&a)?;
    let mut est = BeamEstimator::new(&cfg)?;
    let values = est.block_values();
    let width = match a.format {
        Format::I16 | Format::Ci16 => 2,
        Format::F32 | Format::Cf32 => 4,
    };
    let mut input: Box<dyn Read> = match &a.input {
        Some(p) => Box::new(std::io::BufReader::new(
            std::fs::File::open(p).with_context(|| format!("opening {}", p.display()))?,
        )),
        None => Box::new(std::io::stdin().lock()),
    };
    let mut out = BufWriter::new(std::io::stdout().lock());
    let mut bytes = vec![0u8; values * width];
    let mut i16s = vec![0i16; values];
    let mut f32s = vec![0f32; values];
    for block in 0u64.. {
        let got = read_block(&mut input, &mut bytes).context("reading samples")?;
        if got == 0 {
            break;
        }
        if got < bytes.len() {
            out.flush()?;
            bail!(
                "input ended inside block {block}: {got} of {} bytes ({} values of {width} \
                 bytes = K·N{}); no estimate for the partial block",
                bytes.len(),
                values,
                if values == 2 * cfg.n * cfg.averaging_blocks {
                    "·2 for I/Q"
                } else {
                    ""
                }
            );
        }
        let e = match a.format {
            Format::I16 | Format::Ci16 => {
                for (d, c) in i16s.iter_mut().zip(bytes.chunks_exact(2)) {
                    *d = i16::from_le_bytes([c[0], c[1]]);
                }
                if a.format == Format::I16 {
                    est.estimate_real_i16(&i16s)
                } else {
                    est.estimate_iq_i16(&i16s)
                }
            }
            Format::F32 | Format::Cf32 => {
                for (d, c) in f32s.iter_mut().zip(bytes.chunks_exact(4)) {
                    *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                }
                if a.format == Format::F32 {
                    est.estimate_real_f32(&f32s)
                } else {
                    est.estimate_iq_f32(&f32s)
                }
            }
        };
        writeln!(out, "{}", line(block, &e, a.json))?;
    }
    out.flush()?;
    Ok(())
}
