//! The simulated vehicle bus: the scenario's yaw rate as `VEH_Dynamics` frames
//! (`dbc/vehicle-example.dbc`) on the head clock, at `[vehicle_bus] rate_hz` with white
//! Gaussian noise of `yaw_rate_noise_dps`. `tldv simulate --vehicle-log F` writes them as
//! candump lines (interface `can1`), the first at head time 0:
//!
//! ```text
//! (0.000000) can1 130#0000000000000000
//! (0.010000) can1 130#B004000000000000
//! ```
//!
//! The noise has its own RNG stream, so adding a vehicle bus never changes the head's
//! records.

use super::motion::MotionProfile;
use super::scenario::Scenario;
use super::SimError;
use crate::codec::{CanFrame, Database};
use crate::vehicle::{VehicleError, YawRateCodec, YawRateSignalConfig, EXAMPLE_VEHICLE_DBC};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Interface name written in vehicle-bus candump lines.
pub const VEHICLE_LOG_IFACE: &str = "can1";

/// ChaCha stream of the vehicle-bus noise (the head uses stream 0).
const NOISE_STREAM: u64 = 0x5645_4849_434c_4531;

/// One yaw-rate sample of the vehicle bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawSample {
    /// Head time, s.
    pub t_s: f64,
    /// Yaw rate as sent (with noise), deg/s.
    pub yaw_rate_dps: f64,
}

/// Generator of the vehicle bus of a scenario.
#[derive(Debug, Clone)]
pub struct VehicleBusSim {
    profile: MotionProfile,
    rate_hz: f64,
    noise_dps: f64,
    rng: ChaCha8Rng,
    next: u64,
    end_s: f64,
    codec: YawRateCodec,
    origin: String,
}

impl VehicleBusSim {
    /// The vehicle bus of `scenario`, up to its duration.
    pub fn new(scenario: &Scenario) -> Result<Self, SimError> {
        let vehicle = |source: VehicleError| SimError::Vehicle {
            file: scenario.origin.clone(),
            source: Box::new(source),
        };
        let db = Database::from_dbc_str(EXAMPLE_VEHICLE_DBC).map_err(|source| {
            vehicle(VehicleError::Dbc {
                path: "<embedded example>".into(),
                source,
            })
        })?;
        let codec = YawRateCodec::new(&db, &YawRateSignalConfig::default()).map_err(vehicle)?;
        let bus = scenario.vehicle_bus();
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        rng.set_stream(NOISE_STREAM);
        Ok(VehicleBusSim {
            profile: scenario.profile()?,
            rate_hz: bus.rate_hz,
            noise_dps: bus.yaw_rate_noise_dps,
            rng,
            next: 0,
            end_s: scenario.duration_s,
            codec,
            origin: scenario.origin.clone(),
        })
    }

    /// Stop before head time `end_s` (never later than the scenario's duration).
    pub fn limit_to(&mut self, end_s: f64) {
        self.end_s = self.end_s.min(end_s);
    }

    /// The next sample, or `None` at the end.
    pub fn next_sample(&mut self) -> Option<YawSample> {
        let t_s = self.next as f64 / self.rate_hz;
        if t_s >= self.end_s {
            return None;
        }
        self.next += 1;
        let mut w = self.profile.at(t_s).yaw_rate_dps;
        if self.noise_dps > 0.0 {
            let e: f64 = self.rng.sample(StandardNormal);
            w += self.noise_dps * e;
        }
        Some(YawSample {
            t_s,
            yaw_rate_dps: w,
        })
    }

    /// The `VEH_Dynamics` frame of a sample.
    pub fn frame(&self, s: &YawSample) -> Result<CanFrame, SimError> {
        self.codec
            .encode(Some(s.yaw_rate_dps))
            .map_err(|source| SimError::Vehicle {
                file: self.origin.clone(),
                source: Box::new(source),
            })
    }

    /// The codec of the yaw-rate signal (the example DBC's).
    pub fn codec(&self) -> &YawRateCodec {
        &self.codec
    }
}
