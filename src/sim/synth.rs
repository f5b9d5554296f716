//! Signal synthesis: per block and beam, a tone (or a Doppler value) from the forward model.

use super::motion::MotionProfile;
use super::scenario::{Output, SampleType, Scenario};
use super::truth::Truth;
use super::SimError;
use crate::dsp::Sign;
use crate::head::protocol::{
    encode_doppler, encode_samples, DopplerBeam, Meta, SampleData, MAX_BEAMS,
};
use crate::head::sampling::SamplingMode;
use crate::physics::geometry::Geometry;
use crate::vehicle::Mounting;
use nalgebra::Vector3;
use num_complex::Complex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::TAU;
use std::time::Duration;

/// Per-component RMS, in counts, of signal plus noise in i16 output.
pub const I16_RMS_COUNTS: f64 = 2048.0;

/// `N·SNR` (linear) below which a simulated Doppler record marks a beam invalid (16 dB, where
/// peak searches start to fail).
const DOPPLER_MIN_NSNR: f64 = 39.810_717_055_349_73;

/// SNR written for a beam in dropout in Doppler output, dB.
pub(crate) const DROPOUT_SNR_DB: f32 = -60.0;

/// Per-beam synthesis state.
#[derive(Debug, Clone)]
struct BeamState {
    /// Tone amplitude for σ = 1 noise, from the configured SNR.
    amplitude: f64,
    /// i16 scale (counts per unit).
    scale: f64,
    /// Carrier phase, radians in [0, 2π).
    phase: f64,
    /// Complex Gaussian fading process (unit mean power).
    fading: Complex<f64>,
    /// Blocks of dropout left.
    dropout_left: u64,
    /// Sign assumed for real-unsigned mode (+1 / −1).
    assumed_sign: f64,
}

/// The simulated laser head. Build with [`Simulator::new`], then call
/// [`Simulator::next_record`] until it returns `None`.
#[derive(Debug)]
pub struct Simulator {
    scenario: Scenario,
    geometry: Geometry,
    profile: MotionProfile,
    mounting: Option<Mounting>,
    rng: ChaCha8Rng,
    beams: Vec<BeamState>,
    block: u64,
    blocks: u64,
    doppler: Vec<f64>,
    work_c: Vec<Complex<f32>>,
    work_r: Vec<f32>,
    q_c: Vec<Complex<i16>>,
    q_r: Vec<i16>,
    doppler_out: Vec<DopplerBeam>,
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

impl Simulator {
    /// Validate the scenario and prepare the state (seeded RNG, buffers sized once).
    ///
    /// A scenario with `[[heads]]` is refused: run each head's
    /// [`Scenario::for_head`] in a simulator of its own.
    pub fn new(scenario: &Scenario) -> Result<Self, SimError> {
        scenario.validate()?;
        if !scenario.heads.is_empty() {
            return Err(SimError::Invalid {
                file: scenario.origin.clone(),
                key: "heads".into(),
                why: format!(
                    "makes this a scenario of {} heads ({}): one simulator runs one head, \
                     `Scenario::for_head(name)`",
                    scenario.heads.len(),
                    scenario.head_names().join(", ")
                ),
            });
        }
        let geometry = scenario.build_geometry()?;
        let profile = scenario.profile()?;
        let mounting = scenario.build_mounting()?;
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        let nb = geometry.beam_count();
        let mut assumed = vec![0.0; nb];
        geometry
            .forward_into(
                &Vector3::x(),
                &crate::physics::geometry::Attitude::LEVEL,
                &mut assumed,
            )
            .map_err(|source| SimError::Geometry {
                file: scenario.origin.clone(),
                source,
            })?;
        let complex = scenario.is_complex();
        let beams = scenario
            .snr_db
            .iter()
            .zip(&assumed)
            .map(|(&snr_db, &fwd)| {
                let lin = 10f64.powf(snr_db / 10.0);
                // Complex: ρ = A²/σ²; real: η = A²/(2σ²); σ = 1.
                let amplitude = if complex {
                    lin.sqrt()
                } else {
                    (2.0 * lin).sqrt()
                };
                let comp_rms = if complex {
                    ((amplitude * amplitude + 1.0) / 2.0).sqrt()
                } else {
                    (amplitude * amplitude / 2.0 + 1.0).sqrt()
                };
                let fading = Complex::new(normal(&mut rng), normal(&mut rng)) * (0.5f64).sqrt();
                BeamState {
                    amplitude,
                    scale: I16_RMS_COUNTS / comp_rms,
                    phase: rng.random::<f64>() * TAU,
                    fading,
                    dropout_left: 0,
                    assumed_sign: if fwd < 0.0 { -1.0 } else { 1.0 },
                }
            })
            .collect();
        let total = nb * scenario.n as usize;
        let samples = scenario.output == Output::Samples;
        let (c, r) = match (samples, complex) {
            (false, _) => (0, 0),
            (true, true) => (total, 0),
            (true, false) => (0, total),
        };
        let int = scenario.sample_type == SampleType::I16;
        Ok(Simulator {
            scenario: scenario.clone(),
            geometry,
            profile,
            mounting,
            rng,
            beams,
            block: 0,
            blocks: scenario.block_count(),
            doppler: vec![0.0; nb],
            work_c: vec![Complex::new(0.0, 0.0); c],
            work_r: vec![0.0; r],
            q_c: vec![Complex::new(0, 0); if int { c } else { 0 }],
            q_r: vec![0; if int { r } else { 0 }],
            doppler_out: Vec::with_capacity(nb),
        })
    }

    /// The scenario being simulated.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Time between blocks.
    pub fn block_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.scenario.block_rate_hz)
    }

    /// Total blocks (records) this simulator produces.
    pub fn block_count(&self) -> u64 {
        self.blocks
    }

    /// Limit the total number of blocks (never raises it above the scenario's).
    pub fn limit_blocks(&mut self, count: u64) {
        self.blocks = self.blocks.min(count);
    }

    /// Produce exactly `count` blocks, fewer or more than the scenario's `duration_s` gives
    /// (a soak run): past the last keyframe the motion is held, as everywhere after it.
    pub(crate) fn set_block_count(&mut self, count: u64) {
        self.blocks = count;
    }

    /// Number of beams.
    pub fn beam_count(&self) -> usize {
        self.geometry.beam_count()
    }

    /// Clear `buf` and write the next record into it; returns its ground truth, or `None`
    /// when the scenario is over.
    ///
    /// A head with cuts ([`crate::sim::HeadLink`]) returns no record inside a cut: the blocks
    /// there are synthesised (so what follows is the uncut run's) and dropped, and the next
    /// record's sequence number jumps across them. Its records' timestamps read body time +
    /// `clock_offset_s`; the truth's `t_s` is body time.
    pub fn next_record(&mut self, buf: &mut Vec<u8>) -> Result<Option<Truth>, SimError> {
        loop {
            match self.next_block(buf)? {
                Some(t) if self.scenario.link.in_cut(t.t_s) => {}
                other => return Ok(other),
            }
        }
    }

    /// The next block, whether or not it falls in a cut.
    fn next_block(&mut self, buf: &mut Vec<u8>) -> Result<Option<Truth>, SimError> {
        if self.block >= self.blocks {
            return Ok(None);
        }
        let k = self.block;
        self.block += 1;
        let sc = &self.scenario;
        let t_s = k as f64 / sc.block_rate_hz;
        let state = self.profile.at(t_s);
        let (v, attitude) = sc.forward_input(self.mounting.as_ref(), &state);
        self.geometry
            .forward_into(&v, &attitude, &mut self.doppler)
            .map_err(|source| SimError::Geometry {
                file: sc.origin.clone(),
                source,
            })?;
        let period = 1.0 / sc.block_rate_hz;
        let fade_r = (-period / sc.speckle.fading_time_s).exp();
        let depth = sc.speckle.amplitude_fading;
        let drop_p = sc.dropouts.rate_hz * period;
        let mean_drop_blocks = sc.dropouts.mean_duration_s / period;
        let mut truth = Truth {
            sequence: k,
            t_s,
            v_mps: [state.v.x, state.v.y, state.v.z],
            pitch_deg: state.pitch_deg,
            roll_deg: state.roll_deg,
            yaw_rate_dps: state.yaw_rate_dps,
            // A head of `[[heads]]` (which always has a mounting); a single-head scenario's
            // truth stays as it was before heads existed.
            point_v_mps: self
                .mounting
                .as_ref()
                .filter(|_| sc.link.name.is_some())
                .map(|m| {
                    let p = Scenario::point_velocity(m, &state);
                    [p.x, p.y, p.z]
                }),
            beams: self.doppler.len(),
            doppler_hz: [0.0; MAX_BEAMS],
            signal: [false; MAX_BEAMS],
        };
        // Envelope per beam for this block: fading and dropouts (drawn in a fixed order).
        let mut envelope = [0.0f64; MAX_BEAMS];
        for (i, b) in self.beams.iter_mut().enumerate() {
            let w = Complex::new(normal(&mut self.rng), normal(&mut self.rng)) * (0.5f64).sqrt();
            b.fading = b.fading * fade_r + w * (1.0 - fade_r * fade_r).sqrt();
            if b.dropout_left == 0 && drop_p > 0.0 && self.rng.random::<f64>() < drop_p {
                let u: f64 = self.rng.random::<f64>();
                b.dropout_left = ((-(1.0 - u).ln()) * mean_drop_blocks).ceil().max(1.0) as u64;
            }
            let on = if b.dropout_left > 0 {
                b.dropout_left -= 1;
                false
            } else {
                true
            };
            let e = (1.0 - depth + depth * b.fading.norm_sqr()).sqrt();
            envelope[i] = if on { e } else { 0.0 };
            truth.doppler_hz[i] = self.doppler[i];
            truth.signal[i] = on;
        }
        let meta = Meta {
            sequence: k,
            timestamp_ns: sc.link.timestamp_ns(t_s),
            sample_rate_hz: sc.fs_hz,
            n: sc.n,
        };
        buf.clear();
        match sc.output {
            Output::Doppler => self.doppler_record(&meta, &envelope, buf)?,
            Output::Samples => self.sample_record(&meta, &envelope, buf)?,
        }
        Ok(Some(truth))
    }

    fn doppler_record(
        &mut self,
        meta: &Meta,
        envelope: &[f64; MAX_BEAMS],
        buf: &mut Vec<u8>,
    ) -> Result<(), SimError> {
        let sc = &self.scenario;
        let n = f64::from(sc.n);
        let complex = sc.is_complex();
        self.doppler_out.clear();
        for (i, b) in self.beams.iter().enumerate() {
            let a = b.amplitude * envelope[i];
            // Per-sample SNR of this block (same definitions as the samples).
            let snr = if complex { a * a } else { a * a / 2.0 };
            let sign_assumed = sc.sampling == SamplingMode::RealUnsigned;
            if envelope[i] == 0.0 || snr * n < DOPPLER_MIN_NSNR {
                self.doppler_out.push(DopplerBeam {
                    frequency_hz: 0.0,
                    snr_db: if envelope[i] == 0.0 {
                        DROPOUT_SNR_DB
                    } else {
                        (10.0 * snr.log10()) as f32
                    },
                    valid: false,
                    sign_assumed,
                });
                continue;
            }
            // CRLB (Rife & Boorstyn): complex 6 fs²/((2π)² ρ N(N²−1)), real 12 fs²/(… η …).
            let c = if complex { 6.0 } else { 12.0 };
            let var = c * sc.fs_hz * sc.fs_hz / (TAU * TAU * snr * n * (n * n - 1.0));
            let measured = self.doppler[i] + var.sqrt() * normal(&mut self.rng);
            // What the head's own estimator reports: aliased into its band like the samples.
            let sign = if b.assumed_sign < 0.0 {
                Sign::Negative
            } else {
                Sign::Positive
            };
            let frequency_hz = sc.sampling.observe(measured, sc.fs_hz, sign);
            self.doppler_out.push(DopplerBeam {
                frequency_hz,
                snr_db: (10.0 * snr.log10()) as f32,
                valid: true,
                sign_assumed,
            });
        }
        encode_doppler(meta, &self.doppler_out, buf)?;
        Ok(())
    }

    fn sample_record(
        &mut self,
        meta: &Meta,
        envelope: &[f64; MAX_BEAMS],
        buf: &mut Vec<u8>,
    ) -> Result<(), SimError> {
        let sc = &self.scenario;
        let n = sc.n as usize;
        let fs = sc.fs_hz;
        let complex = sc.is_complex();
        // Samples the tone runs on between the end of this block and the next one.
        let gap = (fs / sc.block_rate_hz - n as f64).max(0.0);
        for (i, b) in self.beams.iter_mut().enumerate() {
            let f = self.doppler[i];
            let omega = TAU * sc.tone_hz(f) / fs;
            // Wiener phase noise: per-sample increment variance 2π Δf / fs gives a Lorentzian
            // line of FWHM Δf.
            let sigma_phi = (TAU * sc.speckle.line_broadening * f.abs() / fs).sqrt();
            let a = b.amplitude * envelope[i];
            let mut phase = b.phase;
            let rng = &mut self.rng;
            if complex {
                let out = &mut self.work_c[i * n..(i + 1) * n];
                for s in out.iter_mut() {
                    let (sn, cs) = phase.sin_cos();
                    let nr = normal(rng) * std::f64::consts::FRAC_1_SQRT_2;
                    let ni = normal(rng) * std::f64::consts::FRAC_1_SQRT_2;
                    *s = Complex::new((a * cs + nr) as f32, (a * sn + ni) as f32);
                    phase += omega;
                    if sigma_phi > 0.0 {
                        phase += sigma_phi * normal(rng);
                    }
                }
            } else {
                let out = &mut self.work_r[i * n..(i + 1) * n];
                for s in out.iter_mut() {
                    *s = (a * phase.cos() + normal(rng)) as f32;
                    phase += omega;
                    if sigma_phi > 0.0 {
                        phase += sigma_phi * normal(rng);
                    }
                }
            }
            phase += omega * gap;
            if sigma_phi > 0.0 {
                phase += sigma_phi * gap.sqrt() * normal(rng);
            }
            b.phase = phase.rem_euclid(TAU);
        }
        let nb = self.beams.len();
        match (complex, sc.sample_type) {
            (true, SampleType::F32) => {
                encode_samples(meta, nb, SampleData::Cf32(&self.work_c), buf)?;
            }
            (false, SampleType::F32) => {
                encode_samples(meta, nb, SampleData::F32(&self.work_r), buf)?;
            }
            (true, SampleType::I16) => {
                for (i, b) in self.beams.iter().enumerate() {
                    let range = i * n..(i + 1) * n;
                    for (q, s) in self.q_c[range.clone()].iter_mut().zip(&self.work_c[range]) {
                        *q = Complex::new(quantise(s.re, b.scale), quantise(s.im, b.scale));
                    }
                }
                encode_samples(meta, nb, SampleData::Ci16(&self.q_c), buf)?;
            }
            (false, SampleType::I16) => {
                for (i, b) in self.beams.iter().enumerate() {
                    let range = i * n..(i + 1) * n;
                    for (q, s) in self.q_r[range.clone()].iter_mut().zip(&self.work_r[range]) {
                        *q = quantise(*s, b.scale);
                    }
                }
                encode_samples(meta, nb, SampleData::I16(&self.q_r), buf)?;
            }
        }
        Ok(())
    }
}

/// Round to the nearest count, saturating at the i16 range.
fn quantise(x: f32, scale: f64) -> i16 {
    (f64::from(x) * scale)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}
