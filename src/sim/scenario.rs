//! The scenario TOML form and its validation. Every field is documented in the example files
//! under `config/scenarios/`.

use super::motion::{Keyframe, MotionProfile, MotionState};
use super::SimError;
use crate::head::protocol::{CRC_LEN, HEADER_LEN, MAX_BEAMS, MAX_N, MAX_RECORD_LEN};
use crate::head::sampling::SamplingMode;
use crate::physics::geometry::{Attitude, Geometry, GeometryConfig};
use crate::vehicle::{yaw_lever, Mounting, MountingConfig};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub mod heads;
use heads::{HeadLink, HeadSpec};

/// The scenario's spelling of the sampling mode: `mode = "iq" | "real" | "real_unsigned"`,
/// the shift of `"real"` in the `shift_hz` key beside it (folded in by
/// [`Scenario::from_toml_str`]).
mod mode_key {
    use crate::head::sampling::SamplingMode;
    use serde::{Deserialize, Deserializer, Serializer};

    /// The key's value for `mode`.
    pub(super) fn name(mode: SamplingMode) -> &'static str {
        match mode {
            SamplingMode::Iq => "iq",
            SamplingMode::RealShift { .. } => "real",
            SamplingMode::RealUnsigned => "real_unsigned",
        }
    }

    pub(super) fn serialize<S: Serializer>(mode: &SamplingMode, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(name(*mode))
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<SamplingMode, D::Error> {
        let v = String::deserialize(d)?;
        match v.as_str() {
            "iq" => Ok(SamplingMode::Iq),
            "real" => Ok(SamplingMode::RealShift { shift_hz: 0.0 }),
            "real_unsigned" => Ok(SamplingMode::RealUnsigned),
            other => Err(serde::de::Error::unknown_variant(
                other,
                &["iq", "real", "real_unsigned"],
            )),
        }
    }
}

/// What the simulated head sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Output {
    /// Raw sample records (real or I/Q per `mode`).
    #[default]
    Samples,
    /// Doppler-frequency records (the head estimates internally).
    Doppler,
}

/// Numeric type of samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SampleType {
    /// 16-bit integers (ci16 for I/Q).
    #[default]
    I16,
    /// 32-bit floats (cf32 for I/Q).
    F32,
}

/// Speckle fading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Speckle {
    /// Lorentzian line width (FWHM) as a fraction of |f| (e.g. 0.007 for 0.7 %); 0 = pure tone.
    pub line_broadening: f64,
    /// Depth of amplitude fading in [0, 1]: 0 none, 1 full Rayleigh fading of the amplitude.
    pub amplitude_fading: f64,
    /// Correlation time of the amplitude fading, seconds (> 0).
    pub fading_time_s: f64,
}

impl Default for Speckle {
    fn default() -> Self {
        Speckle {
            line_broadening: 0.0,
            amplitude_fading: 0.0,
            fading_time_s: 0.01,
        }
    }
}

/// Signal dropouts, independent per beam.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Dropouts {
    /// Mean number of dropouts per second per beam (0 = none).
    pub rate_hz: f64,
    /// Mean dropout duration, seconds (exponentially distributed, at least one block).
    pub mean_duration_s: f64,
}

impl Default for Dropouts {
    fn default() -> Self {
        Dropouts {
            rate_hz: 0.0,
            mean_duration_s: 0.005,
        }
    }
}

/// The simulated vehicle bus (`[vehicle_bus]`): the yaw rate and speed as `VEH_Dynamics` frames of
/// `dbc/vehicle-example.dbc`, written by `tldv simulate --vehicle-log`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleBus {
    /// Frames per second, on the head clock (the first at t = 0).
    pub rate_hz: f64,
    /// Standard deviation of white Gaussian noise on the yaw rate, deg/s.
    pub yaw_rate_noise_dps: f64,
    /// Standard deviation of white Gaussian noise on the speed (`VehicleSpeed`), km/h.
    pub speed_noise_kph: f64,
}

impl Default for VehicleBus {
    fn default() -> Self {
        VehicleBus {
            rate_hz: 100.0,
            yaw_rate_noise_dps: 0.0,
            speed_noise_kph: 0.5,
        }
    }
}

/// A simulator scenario (TOML, unknown keys rejected).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Length of the scenario, seconds.
    pub duration_s: f64,
    /// Blocks (records) per second the head sends.
    pub block_rate_hz: f64,
    /// Beam geometry.
    #[serde(default)]
    pub geometry: GeometryConfig,
    /// Sample rate, Hz.
    pub fs_hz: f64,
    /// Samples per beam per block.
    pub n: u32,
    /// How the head samples: the `mode` key, with the `shift_hz` key's shift for
    /// `mode = "real"`.
    #[serde(rename = "mode", with = "mode_key")]
    pub sampling: SamplingMode,
    /// The `shift_hz` key as written (Hz; only for `mode = "real"`, where it is the shift of
    /// `sampling`).
    #[serde(default, rename = "shift_hz")]
    shift_key_hz: f64,
    /// Samples or Doppler records.
    #[serde(default)]
    pub output: Output,
    /// i16 or f32 samples.
    #[serde(default)]
    pub sample_type: SampleType,
    /// Per-sample SNR per beam, dB (see the module docs for the definition).
    pub snr_db: Vec<f64>,
    /// Speckle fading.
    #[serde(default)]
    pub speckle: Speckle,
    /// Dropouts.
    #[serde(default)]
    pub dropouts: Dropouts,
    /// RNG seed.
    #[serde(default)]
    pub seed: u64,
    /// Let tones leave the measurable band (they alias) instead of rejecting the scenario.
    #[serde(default)]
    pub allow_out_of_band: bool,
    /// The head's true mounting on the vehicle (`[mounting]`); absent: at the vehicle origin,
    /// aligned with the vehicle axes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mounting: Option<MountingConfig>,
    /// The simulated vehicle bus (`[vehicle_bus]`); absent: the defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle_bus: Option<VehicleBus>,
    /// Motion keyframes (`[[motion]]`) of the vehicle origin, piecewise linear in time.
    pub motion: Vec<Keyframe>,
    /// Several heads on this body (`[[heads]]`, see [`crate::sim::HeadSpec`]); empty: the
    /// scenario is one head (at `[mounting]`, or at the origin). With heads, run each
    /// through [`Scenario::for_head`]; [`crate::sim::Simulator::new`] refuses the whole.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub heads: Vec<HeadSpec>,
    /// The link of the head this scenario runs: its cuts and clock offset, set by
    /// [`Scenario::for_head`] (not a TOML key; default: none).
    #[serde(skip)]
    pub link: HeadLink,
    /// Where the scenario came from, for error messages (not a TOML key).
    #[serde(skip)]
    pub origin: String,
}

/// Longest accepted scenario, seconds (about 116 days).
pub(crate) const MAX_DURATION_S: f64 = 1e7;

/// Points checked per motion segment by the band check.
const BAND_CHECK_POINTS: usize = 64;

impl Scenario {
    /// Parse a scenario from TOML text; `origin` names it in errors (e.g. the file path).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, SimError> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| SimError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        s.origin = origin.to_string();
        if let SamplingMode::RealShift { shift_hz } = &mut s.sampling {
            *shift_hz = s.shift_key_hz;
        }
        s.validate()?;
        Ok(s)
    }

    /// Read (at most [`crate::limits::MAX_CONFIG_BYTES`]), parse and validate a scenario
    /// file.
    pub fn load(path: &Path) -> Result<Self, SimError> {
        let file = path.display().to_string();
        let text =
            crate::limits::read_text_file(path, crate::limits::MAX_CONFIG_BYTES).map_err(|e| {
                SimError::Read {
                    file: file.clone(),
                    message: e.to_string(),
                }
            })?;
        Self::from_toml_str(&text, &file)
    }

    fn origin(&self) -> String {
        if self.origin.is_empty() {
            "<scenario>".to_string()
        } else {
            self.origin.clone()
        }
    }

    fn invalid(&self, key: impl Into<String>, why: impl Into<String>) -> SimError {
        SimError::Invalid {
            file: self.origin(),
            key: key.into(),
            why: why.into(),
        }
    }

    /// Number of blocks in the scenario: `floor(duration_s · block_rate_hz)`.
    pub fn block_count(&self) -> u64 {
        // The small epsilon keeps 10 s × 1000 Hz at 10000 despite round-off.
        (self.duration_s * self.block_rate_hz + 1e-9).floor() as u64
    }

    /// Whether samples are complex.
    pub fn is_complex(&self) -> bool {
        self.sampling == SamplingMode::Iq
    }

    /// The built geometry.
    pub fn build_geometry(&self) -> Result<Geometry, SimError> {
        self.geometry.build().map_err(|source| SimError::Geometry {
            file: self.origin(),
            source,
        })
    }

    /// The motion profile.
    pub fn profile(&self) -> Result<MotionProfile, SimError> {
        MotionProfile::new(self.motion.clone())
            .map_err(|(i, why)| self.invalid(format!("motion[{i}]"), why))
    }

    /// The head's mounting (`None` when the scenario has no `[mounting]`).
    pub(crate) fn build_mounting(&self) -> Result<Option<Mounting>, SimError> {
        self.mounting
            .map(|m| m.build("mounting"))
            .transpose()
            .map_err(|source| SimError::Vehicle {
                file: self.origin(),
                source: Box::new(source),
            })
    }

    /// The vehicle bus settings (defaults when `[vehicle_bus]` is absent).
    pub fn vehicle_bus(&self) -> VehicleBus {
        self.vehicle_bus.unwrap_or_default()
    }

    /// What the forward model sees at motion state `s`: the velocity and the attitude to
    /// give [`Geometry::forward_into`]. Without a mounting this is the origin's velocity
    /// and the attitude, untouched (the scenario's head sits at the origin). With one, the
    /// head's point moves at `v_H = v + ω × r_H`; its beams are `R_att · R · A_i`, so the
    /// Doppler is `(2/λ) A_i · (Rᵀ R_attᵀ v_H)`: that head-axis velocity with a level attitude.
    pub fn forward_input(
        &self,
        mounting: Option<&Mounting>,
        s: &MotionState,
    ) -> (Vector3<f64>, Attitude) {
        match mounting {
            None => (s.v, s.attitude()),
            Some(m) => {
                let v_h = Self::point_velocity(m, s);
                let level = s.attitude().rotation().transpose() * v_h;
                (m.to_head(&level), Attitude::LEVEL)
            }
        }
    }

    /// The velocity of the point where `mounting` puts the head, in vehicle axes, at
    /// motion state `s`: `v + ω × r` (ω the yaw rate about +Z, r the position).
    pub fn point_velocity(mounting: &Mounting, s: &MotionState) -> Vector3<f64> {
        s.v + yaw_lever(s.yaw_rate_dps.to_radians(), &mounting.position())
    }

    /// The frequency at which beam tone `f` (Doppler, Hz) appears in the samples.
    pub fn tone_hz(&self, f: f64) -> f64 {
        match self.sampling {
            SamplingMode::Iq => f,
            SamplingMode::RealShift { shift_hz } => shift_hz + f,
            SamplingMode::RealUnsigned => f.abs(),
        }
    }

    /// The measurable tone band `(low, high)` in Hz (open interval) of this mode.
    pub fn band_hz(&self) -> (f64, f64) {
        let nyq = self.fs_hz / 2.0;
        match self.sampling {
            SamplingMode::Iq => (-nyq, nyq),
            SamplingMode::RealShift { .. } | SamplingMode::RealUnsigned => (0.0, nyq),
        }
    }

    /// Check every value and the consistency of the whole; errors name the key.
    pub fn validate(&self) -> Result<(), SimError> {
        self.validate_timing()?;
        let geometry = self.validate_beams()?;
        self.validate_noise()?;
        self.validate_record_len(geometry.beam_count())?;
        let profile = self.profile()?;
        let mounting = self.build_mounting()?;
        let bus = self.vehicle_bus();
        self.within("vehicle_bus.rate_hz", bus.rate_hz, 1e-3, 1e5)?;
        self.within(
            "vehicle_bus.yaw_rate_noise_dps",
            bus.yaw_rate_noise_dps,
            0.0,
            100.0,
        )?;
        self.within(
            "vehicle_bus.speed_noise_kph",
            bus.speed_noise_kph,
            0.0,
            100.0,
        )?;
        self.link.check(self, self.duration_s)?;
        if !self.heads.is_empty() {
            // No head sits at the origin: each head's own scenario checks its band.
            return self.check_heads();
        }
        if !self.allow_out_of_band {
            self.check_band(&geometry, &profile, mounting.as_ref())?;
        }
        Ok(())
    }

    /// `key = v` must be a finite number > 0.
    fn positive(&self, key: &str, v: f64) -> Result<(), SimError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.invalid(key, format!("= {v} must be a finite number > 0")))
        }
    }

    /// `key = v` must lie in `[lo, hi]`.
    fn within(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<(), SimError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.invalid(key, format!("= {v} must lie in [{lo:e}, {hi:e}]")))
        }
    }

    /// The duration, block rate, sample rate and block length, and the frequency shift.
    fn validate_timing(&self) -> Result<(), SimError> {
        self.positive("duration_s", self.duration_s)?;
        self.within("duration_s", self.duration_s, 0.0, MAX_DURATION_S)?;
        self.within("block_rate_hz", self.block_rate_hz, 1e-3, 1e6)?;
        self.within("fs_hz", self.fs_hz, 1.0, 1e11)?;
        if self.n < 2 || self.n > MAX_N {
            return Err(self.invalid(
                "n",
                format!(
                    "= {} must lie in 2..={MAX_N} (one sample has no frequency)",
                    self.n
                ),
            ));
        }
        let block_s = f64::from(self.n) / self.fs_hz;
        if block_s > 1.0 / self.block_rate_hz {
            return Err(self.invalid(
                "block_rate_hz",
                format!(
                    "= {} leaves {:.3e} s per block, less than the {:.3e} s that n / fs_hz \
                     samples take",
                    self.block_rate_hz,
                    1.0 / self.block_rate_hz,
                    block_s
                ),
            ));
        }
        if self.block_count() == 0 {
            return Err(self.invalid("duration_s", "is shorter than one block period"));
        }
        if !self.shift_key_hz.is_finite() {
            return Err(self.invalid("shift_hz", "must be a finite number"));
        }
        if !matches!(self.sampling, SamplingMode::RealShift { .. }) && self.shift_key_hz != 0.0 {
            return Err(self.invalid("shift_hz", "applies only to mode = \"real\""));
        }
        Ok(())
    }

    /// The geometry (at most [`MAX_BEAMS`] beams) and one SNR per beam; returns the geometry.
    fn validate_beams(&self) -> Result<Geometry, SimError> {
        let geometry = self.build_geometry()?;
        let beams = geometry.beam_count();
        if beams > MAX_BEAMS {
            return Err(self.invalid(
                "geometry",
                format!("has {beams} beams; records carry at most {MAX_BEAMS}"),
            ));
        }
        if self.snr_db.len() != beams {
            return Err(self.invalid(
                "snr_db",
                format!(
                    "has {} entries, the geometry has {beams} beams",
                    self.snr_db.len()
                ),
            ));
        }
        if let Some((i, v)) = self
            .snr_db
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite() || v.abs() > 200.0)
        {
            return Err(self.invalid(
                format!("snr_db[{i}]"),
                format!("= {v} must be within ±200 dB"),
            ));
        }
        Ok(geometry)
    }

    /// `[speckle]` and `[dropouts]`.
    fn validate_noise(&self) -> Result<(), SimError> {
        let sp = &self.speckle;
        if !(0.0..=0.5).contains(&sp.line_broadening) {
            return Err(self.invalid(
                "speckle.line_broadening",
                format!("= {} must lie in [0, 0.5]", sp.line_broadening),
            ));
        }
        if !(0.0..=1.0).contains(&sp.amplitude_fading) {
            return Err(self.invalid(
                "speckle.amplitude_fading",
                format!("= {} must lie in [0, 1]", sp.amplitude_fading),
            ));
        }
        self.positive("speckle.fading_time_s", sp.fading_time_s)?;
        if !(self.dropouts.rate_hz.is_finite() && self.dropouts.rate_hz >= 0.0) {
            return Err(self.invalid(
                "dropouts.rate_hz",
                format!("= {} must be a finite number ≥ 0", self.dropouts.rate_hz),
            ));
        }
        self.positive("dropouts.mean_duration_s", self.dropouts.mean_duration_s)
    }

    /// A sample record of `beams` beams must fit in [`MAX_RECORD_LEN`].
    fn validate_record_len(&self, beams: usize) -> Result<(), SimError> {
        let sample_len = match (self.is_complex(), self.sample_type) {
            (false, SampleType::I16) => 2,
            (false, SampleType::F32) | (true, SampleType::I16) => 4,
            (true, SampleType::F32) => 8,
        };
        let record = HEADER_LEN + CRC_LEN + beams * self.n as usize * sample_len;
        if self.output == Output::Samples && record > MAX_RECORD_LEN {
            return Err(self.invalid(
                "n",
                format!("makes {record}-byte records, above the {MAX_RECORD_LEN}-byte limit"),
            ));
        }
        Ok(())
    }

    /// Every tone over the scenario (keyframes and [`BAND_CHECK_POINTS`] points per segment)
    /// must lie strictly inside the mode's band.
    fn check_band(
        &self,
        g: &Geometry,
        p: &MotionProfile,
        mounting: Option<&Mounting>,
    ) -> Result<(), SimError> {
        let (lo, hi) = self.band_hz();
        let keys = p.keyframes();
        let end = self.duration_s;
        let mut times: Vec<f64> = vec![0.0, end];
        for w in keys.windows(2) {
            for j in 0..=BAND_CHECK_POINTS {
                times.push(w[0].t_s + (w[1].t_s - w[0].t_s) * j as f64 / BAND_CHECK_POINTS as f64);
            }
        }
        times.extend(keys.iter().map(|k| k.t_s));
        let mut f = vec![0.0; g.beam_count()];
        for &t in times.iter().filter(|&&t| (0.0..=end).contains(&t)) {
            let (v, att) = self.forward_input(mounting, &p.at(t));
            g.forward_into(&v, &att, &mut f)
                .map_err(|source| SimError::Geometry {
                    file: self.origin(),
                    source,
                })?;
            for (i, &fi) in f.iter().enumerate() {
                let tone = self.tone_hz(fi);
                if !(tone > lo && tone < hi) {
                    return Err(self.invalid(
                        "motion",
                        format!(
                            "puts beam {} at a tone of {:.0} Hz at t = {t:.4} s (Doppler {fi:.0} \
                             Hz), outside the measurable band ({lo:.0}, {hi:.0}) Hz of mode = {:?} \
                             at fs_hz = {}; lower the speed, raise fs_hz, use mode = \"iq\", or \
                             set allow_out_of_band = true",
                            i + 1,
                            tone,
                            mode_key::name(self.sampling),
                            self.fs_hz
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Scenario {
    /// The sampling header of this scenario's simulated head (what a recording of it carries); the signs are those of each beam's Doppler
    /// when its geometry drives forward.
    pub fn sampling_header(&self) -> crate::head::sampling::SamplingHeader {
        let sc = self;
        let direction = sc.sampling;
        let sign_pattern = match (direction, sc.geometry.build()) {
            (crate::head::sampling::SamplingMode::RealUnsigned, Ok(g)) => Some(
                g.forward(
                    &nalgebra::Vector3::new(1.0, 0.0, 0.0),
                    &crate::physics::geometry::Attitude::default(),
                )
                .iter()
                .map(|&f| {
                    if f < 0.0 {
                        crate::head::sampling::Sign::Negative
                    } else {
                        crate::head::sampling::Sign::Positive
                    }
                })
                .collect(),
            ),
            _ => None,
        };
        crate::head::sampling::SamplingHeader {
            direction,
            sign_pattern,
        }
    }
}
