//! The simulated laser head: scenarios, motion profiles, signal synthesis and ground truth.
//!
//! Owns: the scenario TOML form ([`Scenario`], examples in `config/scenarios/`), the
//! piecewise-linear motion profile ([`MotionProfile`]), the synthesis of per-beam samples or
//! Doppler records from the forward model of [`crate::physics::geometry`] ([`Simulator`]), and the
//! ground-truth sidecar CSV ([`truth`]).
//!
//! Per block k (timestamp `t_k = k / block_rate_hz`) and beam i the simulator evaluates the
//! motion profile at `t_k`, computes the true Doppler `f_i` with
//! [`crate::physics::geometry::Geometry::forward_into`], and either
//!
//! - synthesises N samples of a tone at `f_i` (I/Q), `shift_hz + f_i` (real) or `|f_i|`
//!   (real unsigned), frequency held constant within the block, phase continuous across
//!   blocks (the tone runs on between blocks), with white Gaussian noise, speckle (a Wiener
//!   phase walk giving a Lorentzian line of FWHM `line_broadening · |f_i|`, plus a slow
//!   Rayleigh-type amplitude fading) and dropouts (amplitude 0: noise only); or
//! - writes a Doppler record: `f_i` plus Gaussian error at the Cramér–Rao bound for the
//!   block's SNR, invalid during dropouts or when `N·SNR` is below 16 dB.
//!
//! Out of band (`allow_out_of_band = true`) both alias as a real head would: the sampled
//! tone wraps modulo fs (I/Q) or folds at 0 and fs/2 (real), and a Doppler record carries
//! what the head's estimator would report ([`crate::head::sampling::SamplingMode::observe`]), while
//! the truth keeps the true shift.
//!
//! **SNR** is per sample: complex `ρ = A²/σ²` (σ² the total complex noise variance, σ²/2 per
//! component), real `η = A²/(2σ²)` (σ² the noise variance). Samples are generated with σ = 1;
//! f32 output keeps that scale, i16 output is scaled so the per-component RMS of signal plus
//! noise is [`I16_RMS_COUNTS`] counts (about −24 dBFS, so clipping is practically absent).
//!
//! **Vehicle.** `[[motion]]` velocities are those of the vehicle origin in vehicle axes,
//! with `yaw_rate_dps` about +Z (positive turning right). With a `[mounting]` the head sits
//! at `position_m`, turned by `R = Rz(yaw) Ry(pitch) Rx(roll)` (`v_vehicle = R v_head`), and
//! its point moves at `v + ω × r` ([`Scenario::forward_input`]); without one the head is the
//! origin, aligned, and the output is exactly that of earlier versions. [`VehicleBusSim`]
//! sends the yaw rate as `VEH_Dynamics` frames on the head clock.
//!
//! **Several heads** on one body: a scenario's `[[heads]]` ([`HeadSpec`]: `name`,
//! `mounting` (required; no top-level `[mounting]` then), optional `seed` (default: the
//! scenario's + 1000 · (index + 1)), overrides of `snr_db`, `speckle`, `dropouts`, `cuts =
//! [{ from_s, to_s }]` of silence in body time, `clock_offset_s`). [`Scenario::head_names`]
//! lists them and [`Scenario::for_head`] gives the single-head scenario one head runs, its
//! cuts and clock offset in [`Scenario::link`] ([`HeadLink`]): the [`Simulator`] emits no
//! record inside a cut (the blocks are still synthesised, so the records after it are the
//! uncut run's and the sequence jumps across it) and stamps its records with body time +
//! offset, while the truth's `t_s` stays body time. A head's truth adds its point velocity
//! `v + ω × r` ([`Truth::point_v_mps`]); [`truth::write_body`] writes the body's. The
//! [`Simulator`] refuses a scenario that still has `[[heads]]`. Example:
//! `config/scenarios/two_heads.toml`; `tldv simulate` runs all heads on one clock.
//!
//! Ground truth: [`Truth`] per record (t, the origin's vx, vy, vz, pitch, roll, true Doppler
//! per beam, dropout state, yaw rate), written by `tldv simulate` to `REC.truth.csv`:
//!
//! ```text
//! seq,t_s,vx_mps,vy_mps,vz_mps,pitch_deg,roll_deg,f1_hz,f2_hz,f3_hz,signal1,signal2,signal3,yaw_rate_dps
//! 0,0.000000000,5.000000000,0.000000000,0.000000000,0.000000000,0.000000000,-2616643.791,2616643.791,2616643.791,1,1,1,0.000000000
//! ```
//!
//! Deterministic: the same scenario and seed give the same bytes (ChaCha8).
//!
//! Use from code (what the service's `sim:` input does, pacing on [`Simulator::block_period`]):
//!
//! ```
//! use tldv::head::protocol::{decode, RecordKind};
//! use tldv::sim::{Scenario, Simulator};
//!
//! let s = Scenario::from_toml_str(
//!     r#"
//!     duration_s = 0.01
//!     block_rate_hz = 1000.0
//!     fs_hz = 40.0e6
//!     n = 1024
//!     mode = "iq"
//!     snr_db = [0.0, 0.0, 0.0]
//!     [[motion]]
//!     t_s = 0.0
//!     vx_mps = 15.0
//!     "#,
//!     "inline",
//! )?;
//! let mut sim = Simulator::new(&s)?;
//! let mut buf = Vec::new(); // reused: one record at a time
//! let mut records = 0;
//! while let Some(truth) = sim.next_record(&mut buf)? {
//!     let rec = decode(&buf)?;
//!     assert_eq!(rec.header.kind, RecordKind::IqSamples);
//!     assert_eq!(rec.header.sequence, truth.sequence);
//!     assert!(truth.doppler()[1] > 7.0e6); // beam 2 at 15 m/s: ≈ 7.85 MHz
//!     records += 1;
//! }
//! assert_eq!(records, 10);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod motion;
mod scenario;
mod synth;
pub mod truth;
pub mod vehicle_bus;

pub use motion::{Keyframe, MotionProfile, MotionState};
pub use scenario::heads::{Cut, HeadLink, HeadSpec, MAX_CLOCK_OFFSET_S, MAX_HEADS};
pub use scenario::{Dropouts, Output, SampleType, Scenario, Speckle, VehicleBus};
pub use synth::{Simulator, I16_RMS_COUNTS};
pub use truth::Truth;
pub use vehicle_bus::{VehicleBusSim, YawSample};

use thiserror::Error;

/// Errors of this module.
#[derive(Debug, Error)]
pub enum SimError {
    /// The scenario file could not be read.
    #[error("cannot read scenario {file}: {message}")]
    Read {
        /// The file.
        file: String,
        /// The I/O error.
        message: String,
    },
    /// The scenario is not valid TOML or has unknown/mistyped keys.
    #[error("scenario {file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The TOML error, naming the key and line.
        message: String,
    },
    /// A scenario value is out of range or inconsistent.
    #[error("scenario {file}: `{key}` {why}")]
    Invalid {
        /// The file (or `<scenario>` when not loaded from a file).
        file: String,
        /// The key, e.g. `motion[2].t_s`.
        key: String,
        /// What is wrong and what is accepted.
        why: String,
    },
    /// The geometry section is invalid.
    #[error("scenario {file}: [geometry]")]
    Geometry {
        /// The file.
        file: String,
        /// The geometry error.
        source: crate::physics::geometry::GeometryError,
    },
    /// The `[mounting]` section is invalid.
    #[error("scenario {file}")]
    Vehicle {
        /// The file.
        file: String,
        /// The mounting error, naming the key.
        #[source]
        source: Box<crate::vehicle::VehicleError>,
    },
    /// Encoding a record failed (a scenario the checks let through).
    #[error("encoding a simulated record")]
    Protocol(#[from] crate::head::protocol::ProtocolError),
    /// [`Scenario::for_head`] was asked for a head the scenario does not have.
    #[error("scenario {file}: no head named {name:?} in [[heads]]; the heads are: {heads}")]
    UnknownHead {
        /// The file.
        file: String,
        /// The name asked for.
        name: String,
        /// The heads it has, comma-separated.
        heads: String,
    },
    /// A ground-truth CSV line is malformed.
    #[error("truth CSV line {line}: {why}")]
    TruthCsv {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        why: String,
    },
}
