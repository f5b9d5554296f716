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
    /// The input cannot be calibrated from here (a live source goes to [`calibrate_live`]).
    #[error("calibrate reads input.source = \"file:REC\" or \"sim:…\" offline, not {0:?}; live inputs are calibrated live (tldv calibrate without --input file:)")]
    UnsupportedInput(String),
    /// The live input cannot be started or failed.
    #[error("live input")]
    Live(#[source] Box<crate::service::input::InputError>),
    /// Interrupted before there was an estimate.
    #[error("stopped before an estimate: {0}")]
    Interrupted(String),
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

/// Whether `config`'s input is live (a head that sends, not a file or the simulator at
/// the fast pace): [`calibrate_live`] then reads it.
pub fn is_live(config: &Config) -> bool {
    use crate::app::config::Pace;
    match &config.input.source {
        InputSource::Udp(_) | InputSource::Tcp(_) | InputSource::Unix(_) | InputSource::Can(_) => {
            true
        }
        InputSource::Stdin => config.input.pace == Pace::Realtime,
        _ => false,
    }
}

/// Live calibration on `config`'s input (UDP, TCP, unix or CAN head; the yaw rate live from
/// `[vehicle] source = "can:…"`): measurements through the estimator as they arrive, with
/// `progress` called about once a second, until both σ are at most `sigma_target_deg`,
/// `max_s` seconds have passed, or `stop` resolves (Ctrl-C). Must run inside tokio.
pub async fn calibrate_live(
    config: &Config,
    sigma_target_deg: f64,
    max_s: Option<f64>,
    stop: impl std::future::Future<Output = ()>,
    mut progress: impl FnMut(&crate::gateway::commands::CalibrationProgress),
) -> Result<CalibrationRun, CalibrationRunError> {
    use crate::gateway::commands::LiveCalibration;
    use crate::service::input::{self, InputEvent, InputSetup};
    let setup_err = |e: &dyn std::fmt::Display| CalibrationRunError::Setup(e.to_string());
    let (_, db) = crate::app::assemble::build_encoder(config)
        .map_err(|e| setup_err(&crate::report::chain(&e)))?;
    let geometry = config.geometry.build().map_err(|e| setup_err(&e))?;
    let solver = Solver::new(&geometry).map_err(|e| setup_err(&e))?;
    let pipeline = build_pipeline(config, geometry.beam_count()).map_err(|e| setup_err(&e))?;
    let mut vehicle =
        VehicleInput::new(config.vehicle_config(), &config.origin, None).map_err(Box::new)?;
    let mut cal = LiveCalibration::new(solver, settings_for(config), vehicle.is_configured())?;
    let setup = InputSetup::from_config(config, db).map_err(|e| setup_err(&e))?;
    let (inputs, mut events) = input::start(&config.input.source, pipeline, setup)
        .map_err(|e| CalibrationRunError::Live(Box::new(e)))?;
    let start = std::time::Instant::now();
    // Head time at `start` (from the first measurement): the vehicle frames' clock.
    let mut offset: Option<i128> = None;
    let (mut records, mut rejected) = (0u64, 0u64);
    let mut next_report = start + std::time::Duration::from_secs(1);
    let mut end = None;
    tokio::pin!(stop);
    loop {
        let tick = tokio::time::sleep_until((next_report).into());
        tokio::select! {
            () = &mut stop => { end = Some("interrupted"); break; }
            () = tick => {}
            ev = events.recv() => match ev {
                Some(InputEvent::Measurement(m)) => {
                    records += 1;
                    if offset.is_none() {
                        offset = Some(i128::from(m.head_time_ns) - start.elapsed().as_nanos() as i128);
                    }
                    let yaw = yaw_at(&mut vehicle, m.head_time_ns)?;
                    cal.push(&m, yaw);
                }
                Some(InputEvent::VehicleFrame(f, at)) => {
                    if let Some(off) = offset {
                        let t = at.saturating_duration_since(start).as_nanos() as i128 + off;
                        let _ = vehicle.on_frame(u64::try_from(t.max(0)).unwrap_or(0), &f);
                    }
                }
                Some(InputEvent::Malformed(_)) => rejected += 1,
                Some(InputEvent::Failed(e)) => {
                    inputs.shutdown().await;
                    return Err(CalibrationRunError::Live(Box::new(e)));
                }
                Some(InputEvent::End) | None => { end = Some("the input ended"); break; }
                Some(_) => {}
            },
        }
        let now = std::time::Instant::now();
        if now >= next_report {
            next_report = now + std::time::Duration::from_secs(1);
            let p = cal.progress();
            progress(&p);
            let done = p
                .sigma_yaw_deg
                .zip(p.sigma_pitch_deg)
                .is_some_and(|(y, q)| y <= sigma_target_deg && q <= sigma_target_deg);
            if done {
                break;
            }
            if max_s.is_some_and(|m| start.elapsed().as_secs_f64() >= m) {
                end = Some("--max-s reached");
                break;
            }
        }
    }
    inputs.shutdown().await;
    let calibration = cal.finish().map_err(|e| match end {
        Some(why) => CalibrationRunError::Interrupted(format!("{why}: {e}")),
        None => CalibrationRunError::Estimate(e),
    })?;
    Ok(CalibrationRun {
        calibration,
        records,
        rejected,
    })
}

/// Advances the vehicle input to `now_ns` and returns the yaw rate the estimator gets then.
fn yaw_at(vehicle: &mut VehicleInput, now_ns: u64) -> Result<CalibrationYaw, CalibrationRunError> {
    vehicle.advance_to(now_ns).map_err(Box::new)?;
    Ok(if vehicle.is_configured() {
        vehicle
            .status(now_ns)
            .rad_s()
            .map_or(CalibrationYaw::Missing, CalibrationYaw::Valid)
    } else {
        CalibrationYaw::NotConfigured
    })
}

/// Write `cal`'s yaw and pitch into the `[mounting]` table of the config file `text`,
/// keeping every comment and the layout (`toml_edit`); a missing table is appended.
pub fn write_mounting(text: &str, cal: &Calibration) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    if !doc.contains_key("mounting") {
        doc["mounting"] = toml_edit::table();
    }
    let t = doc["mounting"]
        .as_table_mut()
        .ok_or("`mounting` is not a table")?;
    let round = |v: f64| (v * 1000.0).round() / 1000.0;
    for (key, v, sigma) in [
        ("yaw_deg", cal.yaw_deg, cal.sigma_yaw_deg),
        ("pitch_deg", cal.pitch_deg, cal.sigma_pitch_deg),
    ] {
        let note = format!(
            " # calibrated: σ {:.3}°, {:.1} s straight",
            sigma, cal.straight_s
        );
        match t.get_mut(key).and_then(|i| i.as_value_mut()) {
            Some(old) => {
                // Keep the comment above the key; replace the value and its trailing note.
                let prefix = old.decor().prefix().cloned();
                let mut v = toml_edit::Value::from(round(v));
                if let Some(p) = prefix {
                    v.decor_mut().set_prefix(p);
                }
                v.decor_mut().set_suffix(note);
                *old = v;
            }
            None => {
                let mut v = toml_edit::Value::from(round(v));
                v.decor_mut().set_suffix(note);
                t.insert(key, toml_edit::Item::Value(v));
            }
        }
    }
    Ok(doc.to_string())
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
        let yaw = yaw_at(&mut vehicle, m.head_time_ns)?;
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

/// One head's calibration in a `[[heads]]` config.
#[derive(Debug, Clone)]
pub struct HeadCalibration {
    /// The head's name.
    pub name: String,
    /// Its estimate.
    pub run: CalibrationRun,
}

/// How one head fared against the others' rigid-body solution, with the calibrated
/// mountings (the agreement check).
#[derive(Debug, Clone, PartialEq)]
pub struct HeadAgreement {
    /// The head's name.
    pub name: String,
    /// Measurements the rigid-body filter took in.
    pub accepted: u64,
    /// Measurements its gate rejected (contradicting the others).
    pub rejected: u64,
    /// Times the head was flagged disagreeing (rejected `fusion.disagree_after` in a row).
    pub flagged: u32,
    /// No flag and at most [`MAX_REJECTED_SHARE`] of its measurements rejected.
    pub agrees: bool,
}

/// A head whose measurements the rigid-body gate rejects more often than this (with the
/// calibrated mountings) does not agree with the others. At `gate_sigma` 5 a consistent
/// head is rejected about once in 10⁵.
pub const MAX_REJECTED_SHARE: f64 = 0.01;

/// `tldv calibrate` of a `[[heads]]` config: every head's mounting from the same drive,
/// then the drive fused again with the calibrated mountings to check that the heads agree.
#[derive(Debug, Clone)]
pub struct HeadsCalibration {
    /// Per head, in `[[heads]]` order.
    pub heads: Vec<HeadCalibration>,
    /// Per head, in `[[heads]]` order.
    pub agreement: Vec<HeadAgreement>,
}

/// Calibrate every head of a `[[heads]]` config offline (each a `file:` or `sim:` input),
/// then check their agreement (see [`HeadsCalibration`]).
pub fn calibrate_heads(config: &Config) -> Result<HeadsCalibration, CalibrationRunError> {
    let mut heads = Vec::new();
    let mut calibrated = config.clone();
    for ((name, c), h) in config.head_configs().into_iter().zip(&mut calibrated.heads) {
        let run = calibrate(&c)?;
        h.mounting.yaw_deg = run.calibration.yaw_deg;
        h.mounting.pitch_deg = run.calibration.pitch_deg;
        heads.push(HeadCalibration { name, run });
    }
    let setup = |e: &dyn std::fmt::Display| CalibrationRunError::Setup(e.to_string());
    let pulls =
        crate::service::head_pulls(&calibrated).map_err(|e| setup(&crate::report::chain(&e)))?;
    let mut merge = crate::app::merge::TimeMerge::new(pulls);
    // The frames are not looked at: only the heads' reports at the end.
    let sink = crate::bus::memory::MemorySink::new();
    let output = crate::bus::queue::Output::new(
        Box::new(sink),
        None,
        crate::app::config::MAX_QUEUE_LEN,
        std::time::Duration::from_millis(200),
    );
    let reports = crate::app::assemble::run_offline_heads_reports(
        &calibrated,
        |buf| merge.next_into(buf),
        output,
    )
    .map_err(|e| setup(&crate::report::chain(&e)))?;
    let agreement = reports
        .into_iter()
        .map(|(name, r)| {
            let c = r.counters;
            let total = (c.accepted + c.rejected).max(1) as f64;
            HeadAgreement {
                name,
                accepted: c.accepted,
                rejected: c.rejected,
                flagged: c.flagged,
                agrees: c.flagged == 0 && c.rejected as f64 / total <= MAX_REJECTED_SHARE,
            }
        })
        .collect();
    Ok(HeadsCalibration { heads, agreement })
}
