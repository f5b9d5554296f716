//! The simulated vehicle bus: the scenario's yaw rate and speed as `VEH_Dynamics` frames
//! (`dbc/vehicle-example.dbc`: `YawRate`, `VehicleSpeed`) on the head clock, at
//! `[vehicle_bus] rate_hz` with white Gaussian noise of `yaw_rate_noise_dps` and
//! `speed_noise_kph`. The speed is the true |v| of the vehicle origin (a wheel speed of a
//! perfect tyre), never below 0. `tldv simulate --vehicle-log F` writes them as
//! candump lines (interface `can1`), the first at head time 0:
//!
//! ```text
//! (0.000000) can1 130#0000000000000000
//! (0.010000) can1 130#B004000000000000
//! ```
//!
//! The noise has its own RNG streams (one for the yaw rate, one for the speed), so adding a
//! vehicle bus never changes the head's records, and the speed noise never changes the
//! yaw-rate noise.

use super::motion::MotionProfile;
use super::scenario::Scenario;
use super::SimError;
use crate::codec::{CanFrame, Database};
use crate::vehicle::{
    SignalCodec, SpeedSignalConfig, VehicleError, YawRateCodec, YawRateSignalConfig,
    EXAMPLE_VEHICLE_DBC,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Interface name written in vehicle-bus candump lines.
pub const VEHICLE_LOG_IFACE: &str = "can1";

/// ChaCha stream of the vehicle-bus noise (the head uses stream 0).
const NOISE_STREAM: u64 = 0x5645_4849_434c_4531;

/// ChaCha stream of the speed noise.
const SPEED_NOISE_STREAM: u64 = 0x5645_4849_434c_4532;

/// One sample of the vehicle bus (one `VEH_Dynamics` frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawSample {
    /// Head time, s.
    pub t_s: f64,
    /// Yaw rate as sent (with noise), deg/s.
    pub yaw_rate_dps: f64,
    /// Speed of the vehicle origin as sent (with noise, not below 0), km/h.
    pub speed_kph: f64,
}

/// Generator of the vehicle bus of a scenario.
#[derive(Debug, Clone)]
pub struct VehicleBusSim {
    profile: MotionProfile,
    rate_hz: f64,
    noise_dps: f64,
    speed_noise_kph: f64,
    rng: ChaCha8Rng,
    speed_rng: ChaCha8Rng,
    next: u64,
    end_s: f64,
    codec: YawRateCodec,
    speed_codec: SignalCodec,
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
        let speed_codec = SignalCodec::new(&db, &SpeedSignalConfig::default()).map_err(vehicle)?;
        let bus = scenario.vehicle_bus();
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        rng.set_stream(NOISE_STREAM);
        let mut speed_rng = ChaCha8Rng::seed_from_u64(scenario.seed);
        speed_rng.set_stream(SPEED_NOISE_STREAM);
        Ok(VehicleBusSim {
            profile: scenario.profile()?,
            rate_hz: bus.rate_hz,
            noise_dps: bus.yaw_rate_noise_dps,
            speed_noise_kph: bus.speed_noise_kph,
            rng,
            speed_rng,
            next: 0,
            end_s: scenario.duration_s,
            codec,
            speed_codec,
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
        let state = self.profile.at(t_s);
        let mut w = state.yaw_rate_dps;
        if self.noise_dps > 0.0 {
            let e: f64 = self.rng.sample(StandardNormal);
            w += self.noise_dps * e;
        }
        let mut speed_kph = state.v.norm() * 3.6;
        if self.speed_noise_kph > 0.0 {
            let e: f64 = self.speed_rng.sample(StandardNormal);
            speed_kph = (speed_kph + self.speed_noise_kph * e).max(0.0);
        }
        Some(YawSample {
            t_s,
            yaw_rate_dps: w,
            speed_kph,
        })
    }

    /// The `VEH_Dynamics` frame of a sample (yaw rate and speed).
    pub fn frame(&self, s: &YawSample) -> Result<CanFrame, SimError> {
        let mut f = self
            .codec
            .encode(Some(s.yaw_rate_dps))
            .map_err(|source| self.error(source))?;
        self.speed_codec
            .write(&mut f, Some(s.speed_kph))
            .map_err(|source| self.error(source))?;
        Ok(f)
    }

    fn error(&self, source: VehicleError) -> SimError {
        SimError::Vehicle {
            file: self.origin.clone(),
            source: Box::new(source),
        }
    }

    /// The codec of the speed signal (the example DBC's, km/h).
    pub fn speed_codec(&self) -> &SignalCodec {
        &self.speed_codec
    }

    /// The codec of the yaw-rate signal (the example DBC's).
    pub fn codec(&self) -> &YawRateCodec {
        &self.codec
    }
}
