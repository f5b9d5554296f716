//! `tldv calibrate` as a library call: records (a recording or the simulated head) through
//! the record pipeline and the solver, with the configured yaw rate merged on the head clock,
//! into the straight-driving estimator of [`crate::vehicle::calibrate`].
//!
//! Per record: DSP → Doppler → head velocity (all three components determined by the valid
//! beams; degraded records are skipped as dropouts), the yaw rate in use at the record's
//! head time, then [`Calibrator::push`]. The estimator's settings take the roll and the lever
//! arm from `[mounting]` (roll cannot be calibrated from straight driving).

use crate::app::assemble::{build_pipeline, load_scenario};
use crate::app::config::{Config, InputSource};
use crate::gateway::vehicle_feed::{VehicleInput, VehicleInputError};
use crate::head::protocol::recording::RecordingReader;
use crate::physics::solve::{ComponentStatus, Solver};
use crate::sim::Simulator;
use crate::vehicle::{
    Calibration, CalibrationError, CalibrationSettings, CalibrationYaw, Calibrator,
};
use nalgebra::Vector3;
use std::io::BufReader;

/// Errors of a calibration run.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationRunError {
    /// The input cannot be calibrated from (live sources are not supported offline).
    #[error("calibrate reads input.source = \"file:REC\" or \"sim:…\", not {0:?}; record the drive first")]
    UnsupportedInput(String),
    /// A yaw rate from a live CAN interface cannot be merged with an offline input.
    #[error("[vehicle] source = \"can:{0}\" cannot be merged with a recording: record the vehicle bus (candump -L) and use source = \"log:PATH\"")]
    LiveYawRate(String),
    /// The recording could not be read.
    #[error("reading {file}: {message}")]
    Input {
        /// The file or scenario.
        file: String,
        /// What failed.
        message: String,
    },
    /// The config (geometry, DSP, scenario) could not be built.
    #[error("{0}")]
    Setup(String),
    /// The yaw-rate input failed.
    #[error(transparent)]
    Vehicle(#[from] Box<VehicleInputError>),
    /// The estimator found no answer.
    #[error(transparent)]
    Estimate(#[from] CalibrationError),
}

/// What the run saw besides the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationRun {
    /// The estimate.
    pub calibration: Calibration,
    /// Records processed.
    pub records: u64,
    /// Records rejected by the pipeline (malformed).
    pub rejected: u64,
}

/// Estimator settings for `config`: roll and lever arm from `[mounting]`.
pub fn settings_for(config: &Config) -> CalibrationSettings {
    let m = config.mounting.unwrap_or_default();
    CalibrationSettings {
        roll_deg: m.roll_deg,
        head_position_m: m.position_m,
        ..CalibrationSettings::default()
    }
}

/// Run the calibration over `config`'s input (`file:` or `sim:`).
pub fn calibrate(config: &Config) -> Result<CalibrationRun, CalibrationRunError> {
    let input = config.input.source.clone();
    let setup = |e: &dyn std::fmt::Display| CalibrationRunError::Setup(e.to_string());
    let geometry = config.geometry.build().map_err(|e| setup(&e))?;
    let solver = Solver::new(&geometry).map_err(|e| setup(&e))?;
    let mut pipeline = build_pipeline(config, geometry.beam_count()).map_err(|e| setup(&e))?;
    let scenario = match &input {
        InputSource::Sim(name) => {
            let mut sc = load_scenario(name).map_err(|e| setup(&e))?;
            if let Some(d) = config.input.sim_duration_s {
                sc.duration_s = d;
            }
            Some(sc)
        }
        _ => None,
    };
    let mut vehicle = VehicleInput::new(config.vehicle_config(), &config.origin, scenario.as_ref())
        .map_err(Box::new)?;
    if let Some(i) = vehicle.can_interface() {
        return Err(CalibrationRunError::LiveYawRate(i.to_string()));
    }
    let mut cal = Calibrator::new(settings_for(config), vehicle.is_configured())?;
    let (mut records, mut rejected) = (0u64, 0u64);
    let mut step = |bytes: &[u8], cal: &mut Calibrator| -> Result<(), CalibrationRunError> {
        records += 1;
        let Ok(m) = pipeline.process(bytes) else {
            rejected += 1;
            return Ok(());
        };
        let beams = m.beams;
        let v = solver
            .solve_masked(&m.doppler_hz[..beams], &m.valid[..beams], None)
            .ok()
            .filter(|s| s.status.iter().all(|c| *c == ComponentStatus::Exact))
            .map(|s| Vector3::new(s.velocity.x, s.velocity.y, s.velocity.z));
        vehicle.advance_to(m.head_time_ns).map_err(Box::new)?;
        let yaw = if vehicle.is_configured() {
            vehicle
                .status(m.head_time_ns)
                .rad_s()
                .map_or(CalibrationYaw::Missing, CalibrationYaw::Valid)
        } else {
            CalibrationYaw::NotConfigured
        };
        cal.push(m.head_time_ns as f64 * 1e-9, v, yaw);
        Ok(())
    };
    match (&input, scenario) {
        (InputSource::File(path), _) => {
            let file = path.display().to_string();
            let err = |message: String| CalibrationRunError::Input {
                file: file.clone(),
                message,
            };
            let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
            let mut r = RecordingReader::new(BufReader::new(f)).map_err(|e| err(e.to_string()))?;
            while let Some((_, bytes)) = r.next_raw().map_err(|e| err(e.to_string()))? {
                step(bytes, &mut cal)?;
            }
        }
        (InputSource::Sim(_), Some(sc)) => {
            let mut sim = Simulator::new(&sc).map_err(|e| setup(&e))?;
            let mut buf = Vec::new();
            while sim.next_record(&mut buf).map_err(|e| setup(&e))?.is_some() {
                step(&buf, &mut cal)?;
            }
        }
        (other, _) => return Err(CalibrationRunError::UnsupportedInput(format!("{other:?}"))),
    }
    Ok(CalibrationRun {
        calibration: cal.finish()?,
        records,
        rejected,
    })
}
