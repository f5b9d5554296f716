//! One laser-head record (bytes) → one [`Measurement`]: wire decode, then either the Doppler
//! values as they are, or per-beam DSP of the samples.
//!
//! Owns the per-beam estimators: they are built once for the record geometry (fs, N, real or
//! complex) and rebuilt only when a record announces a different one, so steady-state
//! processing plans no FFT and allocates nothing (samples are decoded straight into each
//! estimator's own buffer).
//! Pure: no sockets, no tokio.

use super::tracker::Measurement;
use crate::dsp::{BeamEstimator, Estimate, EstimatorConfig, FftPlans, Sample, Sign};
use crate::head::protocol::record::SampleFormat;
use crate::head::protocol::{self, ProtocolError, RecordKind, RecordView};
use crate::head::sampling::SamplingMode;
use thiserror::Error;

/// Why a record produced no measurement.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The bytes are not a valid record.
    #[error("malformed record")]
    Malformed(#[from] ProtocolError),
    /// The record's beam count does not match the configured geometry.
    #[error("record has {got} beams, the geometry has {expected}")]
    BeamCount {
        /// Beams in the geometry.
        expected: usize,
        /// Beams in the record.
        got: usize,
    },
    /// The record's N does not split into `dsp.averaging_blocks` blocks.
    #[error("record N = {n} is not a multiple of dsp.averaging_blocks = {blocks}")]
    Averaging {
        /// Record block length.
        n: u32,
        /// `dsp.averaging_blocks`.
        blocks: usize,
    },
    /// Real samples while the config says the head samples I/Q.
    #[error(
        "real samples need dsp.direction = \"real-unsigned\" or \
         {{ real-shift = {{ shift_hz = … }} }}, not \"iq\""
    )]
    RealWithIq,
    /// The estimator cannot be built for this record's sampling.
    #[error("cannot process sample record (fs {fs_hz} Hz, N {n})")]
    Dsp {
        /// Record sample rate.
        fs_hz: f64,
        /// Record block length.
        n: u32,
        /// The estimator's complaint.
        #[source]
        source: crate::dsp::DspError,
    },
}

/// Turns records into measurements.
#[derive(Debug)]
pub struct Pipeline {
    beams: usize,
    dsp: EstimatorConfig,
    sign_pattern: Vec<Sign>,
    /// Estimators for the current (fs, N, complex) and the key they were built for.
    estimators: Vec<BeamEstimator>,
    /// FFT plans shared by the beams' estimators (and kept across re-configurations).
    plans: FftPlans,
    key: Option<(u64, u32, bool)>,
    /// The head's place in `[[heads]]`, stamped on every measurement.
    head: u8,
}

impl Pipeline {
    /// A pipeline for `beams` beams with estimator settings `dsp` (fs and N are replaced by
    /// each record's) and the assumed sign per beam for real unsigned sampling.
    pub fn new(beams: usize, dsp: EstimatorConfig, sign_pattern: Vec<Sign>) -> Self {
        Pipeline {
            beams,
            dsp,
            sign_pattern,
            estimators: Vec::new(),
            plans: FftPlans::default(),
            key: None,
            head: 0,
        }
    }

    /// The same pipeline for head `head` of `[[heads]]` (its measurements carry the index).
    pub fn for_head(mut self, head: u8) -> Self {
        self.head = head;
        self
    }

    /// The estimator settings records are processed with (fs and N come from each record).
    pub fn dsp(&self) -> &EstimatorConfig {
        &self.dsp
    }

    /// The sign per beam used for real unsigned samples.
    pub fn sign_pattern(&self) -> &[Sign] {
        &self.sign_pattern
    }

    /// Process one record.
    pub fn process(&mut self, bytes: &[u8]) -> Result<Measurement, PipelineError> {
        let rec = protocol::decode(bytes)?;
        let got = rec.beam_count();
        if got != self.beams {
            return Err(PipelineError::BeamCount {
                expected: self.beams,
                got,
            });
        }
        let h = rec.header;
        let mut m = Measurement::empty(self.beams, h.timestamp_ns, h.sequence);
        m.head = self.head;
        m.fs_hz = h.sample_rate_hz;
        m.sampling = match h.kind {
            RecordKind::IqSamples => SamplingMode::Iq,
            // Real samples and frequencies the head estimated: the configured sampling.
            RecordKind::RealSamples | RecordKind::Doppler => self.dsp.direction,
        };
        match h.kind {
            RecordKind::Doppler => {
                for (b, d) in rec.doppler_beams().enumerate().take(self.beams) {
                    m.valid[b] = d.valid && d.frequency_hz.is_finite();
                    m.doppler_hz[b] = d.frequency_hz;
                    m.snr_db[b] = d.snr_db.is_finite().then_some(f64::from(d.snr_db));
                    m.sign_assumed |= d.sign_assumed;
                }
            }
            RecordKind::RealSamples | RecordKind::IqSamples => {
                self.process_samples(&rec, &mut m)?
            }
        }
        Ok(m)
    }

    fn ensure_estimators(
        &mut self,
        fs_hz: f64,
        n: u32,
        complex: bool,
    ) -> Result<(), PipelineError> {
        let key = (fs_hz.to_bits(), n, complex);
        if self.key == Some(key) {
            return Ok(());
        }
        let mut cfg = self.dsp.clone();
        cfg.fs_hz = fs_hz;
        // A record carries K·N samples per beam when the spectra of K blocks are averaged.
        let k = cfg.averaging_blocks.max(1);
        if !(n as usize).is_multiple_of(k) {
            return Err(PipelineError::Averaging { n, blocks: k });
        }
        cfg.n = n as usize / k;
        if complex {
            cfg.direction = SamplingMode::Iq;
        } else if cfg.direction == SamplingMode::Iq {
            return Err(PipelineError::RealWithIq);
        }
        let mut estimators = Vec::with_capacity(self.beams);
        for b in 0..self.beams {
            let mut c = cfg.clone();
            if c.direction == SamplingMode::RealUnsigned {
                c.assumed_sign = self.sign_pattern.get(b).copied().unwrap_or(Sign::Positive);
            }
            let est = BeamEstimator::with_plans(&c, &mut self.plans);
            estimators.push(est.map_err(|source| PipelineError::Dsp { fs_hz, n, source })?);
        }
        self.estimators = estimators;
        self.key = Some(key);
        Ok(())
    }

    fn process_samples(
        &mut self,
        rec: &RecordView<'_>,
        m: &mut Measurement,
    ) -> Result<(), PipelineError> {
        let h = rec.header;
        let complex = h.kind == RecordKind::IqSamples;
        self.ensure_estimators(h.sample_rate_hz, h.n, complex)?;
        if h.n > 0 {
            m.bin_hz = h.sample_rate_hz / f64::from(h.n);
        }
        for b in 0..self.beams {
            let Some(samples) = rec.samples(b) else {
                m.valid[b] = false;
                continue;
            };
            // Samples go straight from the record bytes into the estimator's own buffer, as
            // little-endian words (one monomorphic loop per format, no decode pass).
            let e = &mut self.estimators[b];
            let est = match samples.format {
                SampleFormat::I16 | SampleFormat::Ci16 => {
                    estimate(e, complex, samples.bytes.as_chunks::<2>().0)
                }
                SampleFormat::F32 | SampleFormat::Cf32 => {
                    estimate(e, complex, samples.bytes.as_chunks::<4>().0)
                }
                SampleFormat::None => {
                    // Not reachable through `protocol::decode` (sample kinds need a sample
                    // format); treat as a missing beam rather than trust it.
                    m.valid[b] = false;
                    continue;
                }
            };
            m.snr_db[b] = est.snr_db;
            m.sigma_hz[b] = est.sigma_hz;
            m.line_width_hz[b] = Some(self.estimators[b].line_width_hz());
            m.sign_assumed |= est.sign_assumed;
            match est.result {
                Ok(f) => {
                    m.doppler_hz[b] = f;
                    m.valid[b] = true;
                }
                Err(_) => m.valid[b] = false,
            }
        }
        Ok(())
    }
}

/// One beam's estimate from samples of type `T`, real or interleaved I/Q.
fn estimate<T: Sample>(e: &mut BeamEstimator, complex: bool, x: &[T]) -> Estimate {
    if complex {
        e.estimate_iq(x)
    } else {
        e.estimate_real(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_beams_share_one_fft_plan() {
        let config = crate::app::config::Config::embedded_default().unwrap();
        let mut p = crate::app::assemble::build_pipeline(&config, 3).unwrap();
        let scenario = crate::sim::Scenario::from_toml_str(
            include_str!("../../config/scenarios/straight.toml"),
            "straight",
        )
        .unwrap();
        let mut sim = crate::sim::Simulator::new(&scenario).unwrap();
        let mut rec = Vec::new();
        sim.next_record(&mut rec).unwrap().unwrap();
        p.process(&rec).unwrap();
        let e = &p.estimators;
        assert_eq!(e.len(), 3);
        assert!(e[0].shares_plan_with(&e[1]) && e[1].shares_plan_with(&e[2]));
        // One made on its own plans its own FFT.
        let own = BeamEstimator::new(e[0].config()).unwrap();
        assert!(!own.shares_plan_with(&e[0]));
    }
}
