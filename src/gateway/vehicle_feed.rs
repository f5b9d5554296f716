//! The yaw rate (and the optional coarse speed) the gateway uses, built from `[vehicle]`: the
//! vehicle DBC and signals, their monitors (timeout, range, unit, factor), and where samples
//! come from.
//!
//! [`VehicleInput`] is the one object every entry point holds (`tldv run`, `tldv-replay
//! offline`, `tldv calibrate`): live inputs hand it CAN frames ([`VehicleInput::on_frame`]);
//! offline ones let it read its own feed up to each record's head time
//! ([`VehicleInput::advance_to`]): a candump log (`log:PATH`) or the simulated head's vehicle
//! bus (`sim`, through the same DBC encode/decode as on a real bus). Times are ns on the
//! clock the caller uses for "now" (the head clock offline, the service's clock live).

use crate::codec::Database;
use crate::sim::{Scenario, VehicleBusSim, YawSample};
use crate::vehicle::{
    SignalCodec, SignalConfig, SignalFault, SignalMonitor, SignalStatus, SignalUnit, VehicleConfig,
    VehicleError, VehicleLog, VehicleLogError, VehicleSource, EXAMPLE_VEHICLE_DBC,
};
use embedded_can::Frame;
use std::fs::File;
use std::io::BufReader;

/// Errors building or feeding the vehicle input.
#[derive(Debug, thiserror::Error)]
pub enum VehicleInputError {
    /// The vehicle DBC or signal is unusable.
    #[error("[vehicle] in {file}")]
    Setup {
        /// The config file.
        file: String,
        /// What is wrong.
        #[source]
        source: Box<VehicleError>,
    },
    /// The vehicle log could not be opened.
    #[error("[vehicle] source = \"log:{path}\"")]
    Open {
        /// The log path.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The vehicle log is malformed.
    #[error(transparent)]
    Log(#[from] VehicleLogError),
    /// The simulated vehicle bus failed.
    #[error("simulated vehicle bus")]
    Sim(#[source] Box<crate::sim::SimError>),
    /// `source = "sim"` without a `sim:` input to take it from.
    #[error("[vehicle] source = \"sim\" needs a sim: input (the scenario carries the yaw rate)")]
    SimWithoutScenario,
}

enum Feed {
    Quiet,
    Log(Box<VehicleLog<BufReader<File>>>),
    Sim(Box<VehicleBusSim>, Option<YawSample>),
}

/// One configured vehicle-bus signal: its codec and the monitor of its newest sample.
#[derive(Debug)]
struct Watched {
    codec: SignalCodec,
    monitor: SignalMonitor,
}

impl Watched {
    fn new<U: SignalUnit>(
        db: &Database,
        cfg: &SignalConfig<U>,
        key: &str,
        timeout_ns: u64,
    ) -> Result<Self, VehicleError> {
        let codec = SignalCodec::new(db, cfg)?;
        let monitor = SignalMonitor::new(cfg.scale(key)?, timeout_ns, Some(codec.range()));
        Ok(Watched { codec, monitor })
    }

    /// Push the frame's sample if it is this signal's message.
    fn take(&mut self, t_ns: u64, frame: &impl Frame) -> Result<bool, VehicleError> {
        match self.codec.decode(frame)? {
            Some(r) => {
                self.monitor.push(t_ns, r);
                Ok(true)
            }
            None => Ok(false),
        }
    }
}

/// The yaw rate and the optional speed.
#[derive(Debug)]
struct Watch {
    yaw_rate: Watched,
    speed: Option<Watched>,
}

impl Watch {
    /// Push a frame to every signal it carries; whether any took it.
    fn take(&mut self, t_ns: u64, frame: &impl Frame) -> Result<bool, VehicleError> {
        let yaw = self.yaw_rate.take(t_ns, frame)?;
        let speed = match self.speed.as_mut() {
            Some(s) => s.take(t_ns, frame)?,
            None => false,
        };
        Ok(yaw || speed)
    }
}

/// The yaw rate (and the optional coarse speed) in use: codecs, monitors and feed.
pub struct VehicleInput {
    watch: Watch,
    feed: Feed,
    source: VehicleSource,
}

debug_fields!(VehicleInput { source, .. });

impl VehicleInput {
    /// Build from the `[vehicle]` table `vc` of the config file `origin` (named in errors);
    /// `scenario` is the `sim:` input's scenario, if any (needed by `source = "sim"`). A
    /// `can:` source gets no feed: the caller delivers its frames.
    pub fn new(
        vc: VehicleConfig,
        origin: &str,
        scenario: Option<&Scenario>,
    ) -> Result<Self, VehicleInputError> {
        let setup = |source: VehicleError| VehicleInputError::Setup {
            file: origin.to_owned(),
            source: Box::new(source),
        };
        let (db, dbc_name) = match &vc.dbc {
            Some(p) => (Database::from_file(p), p.display().to_string()),
            None => (
                Database::from_dbc_str(EXAMPLE_VEHICLE_DBC),
                "<embedded dbc/vehicle-example.dbc>".to_string(),
            ),
        };
        let db = db.map_err(|source| {
            setup(VehicleError::Dbc {
                path: dbc_name,
                source,
            })
        })?;
        let timeout_ns = vc.timeout_ms * 1_000_000;
        let watch = Watch {
            yaw_rate: Watched::new(&db, &vc.yaw_rate, "vehicle.yaw_rate", timeout_ns)
                .map_err(setup)?,
            speed: match &vc.speed {
                Some(c) => Some(Watched::new(&db, c, "vehicle.speed", timeout_ns).map_err(setup)?),
                None => None,
            },
        };
        let feed = match &vc.source {
            VehicleSource::None | VehicleSource::Can(_) => Feed::Quiet,
            VehicleSource::Log(p) => {
                let f = File::open(p).map_err(|source| VehicleInputError::Open {
                    path: p.display().to_string(),
                    source,
                })?;
                let name = p.display().to_string();
                Feed::Log(Box::new(VehicleLog::new(BufReader::new(f), &name)))
            }
            VehicleSource::Sim => {
                let sc = scenario.ok_or(VehicleInputError::SimWithoutScenario)?;
                let bus =
                    VehicleBusSim::new(sc).map_err(|e| VehicleInputError::Sim(Box::new(e)))?;
                Feed::Sim(Box::new(bus), None)
            }
        };
        Ok(VehicleInput {
            watch,
            feed,
            source: vc.source,
        })
    }

    /// Where the yaw rate comes from.
    pub fn source(&self) -> &VehicleSource {
        &self.source
    }

    /// Whether a yaw rate is configured at all.
    pub(crate) fn is_configured(&self) -> bool {
        self.source != VehicleSource::None
    }

    /// The live interface to read, for `can:IFACE`.
    pub(crate) fn can_interface(&self) -> Option<&str> {
        match &self.source {
            VehicleSource::Can(i) => Some(i),
            _ => None,
        }
    }

    /// A frame from the vehicle bus at `t_ns`: pushed if it is the yaw-rate (or speed)
    /// message; `Err` if it is but cannot be decoded (too short).
    pub fn on_frame(&mut self, t_ns: u64, frame: &impl Frame) -> Result<bool, VehicleError> {
        self.watch.take(t_ns, frame)
    }

    /// Read the offline feed (log or sim) up to and including `now_ns`.
    pub fn advance_to(&mut self, now_ns: u64) -> Result<(), VehicleInputError> {
        match &mut self.feed {
            Feed::Quiet => Ok(()),
            Feed::Log(l) => Ok(l.advance_to(now_ns, |t, f| self.watch.take(t, f))?),
            Feed::Sim(bus, pending) => loop {
                if pending.is_none() {
                    *pending = bus.next_sample();
                }
                let Some(s) = pending.filter(|s| (s.t_s * 1e9).round() as u64 <= now_ns) else {
                    return Ok(());
                };
                *pending = None;
                let frame = bus
                    .frame(&s)
                    .map_err(|e| VehicleInputError::Sim(Box::new(e)))?;
                self.watch
                    .take((s.t_s * 1e9).round() as u64, &frame)
                    .map_err(|e| {
                        VehicleInputError::Sim(Box::new(crate::sim::SimError::Vehicle {
                            file: String::new(),
                            source: Box::new(e),
                        }))
                    })?;
            },
        }
    }

    /// The yaw rate in use at `now_ns` (rad/s).
    pub fn status(&self, now_ns: u64) -> SignalStatus {
        if self.is_configured() {
            self.watch.yaw_rate.monitor.status(now_ns)
        } else {
            SignalStatus::Invalid(SignalFault::NotConfigured)
        }
    }

    /// The coarse speed in use at `now_ns` (m/s): invalid when `[vehicle] speed` is absent,
    /// or its newest sample is missing, stale, not available or out of range.
    pub(crate) fn speed_status(&self, now_ns: u64) -> SignalStatus {
        match &self.watch.speed {
            Some(w) if self.is_configured() => w.monitor.status(now_ns),
            _ => SignalStatus::Invalid(SignalFault::NotConfigured),
        }
    }

    /// Frames of a live bus (`can:`) stamped before the head clock was known: move them by
    /// `delta_ns` onto it. Offline feeds are read on head time and are left as they are.
    pub(crate) fn shift_live(&mut self, delta_ns: i128) {
        if matches!(self.source, VehicleSource::Can(_)) {
            self.watch.yaw_rate.monitor.shift(delta_ns);
            if let Some(w) = &mut self.watch.speed {
                w.monitor.shift(delta_ns);
            }
        }
    }

    /// Time of the newest yaw-rate sample, ns.
    pub(crate) fn newest_time_ns(&self) -> Option<u64> {
        self.watch.yaw_rate.monitor.newest_time_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::config::Config;

    fn from_config(c: &Config, sc: Option<&Scenario>) -> Result<VehicleInput, VehicleInputError> {
        VehicleInput::new(c.vehicle_config(), &c.origin, sc)
    }

    const MS: u64 = 1_000_000;

    fn config(vehicle: &str) -> Config {
        Config::from_toml(&format!("[vehicle]\n{vehicle}"), "gw.toml").unwrap()
    }

    fn straight() -> Scenario {
        Scenario::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("config/scenarios/straight.toml"),
        )
        .unwrap()
    }

    const SPEED: &str =
        "speed = { message = \"VEH_Dynamics\", signal = \"VehicleSpeed\", unit = \"km/h\" }\n";

    #[test]
    fn sim_source_gives_the_scenario_speed_until_it_goes_stale() {
        let sc = straight();
        let mut v = from_config(&config(&format!("source = \"sim\"\n{SPEED}")), Some(&sc)).unwrap();
        assert_eq!(
            v.speed_status(0),
            SignalStatus::Invalid(SignalFault::NoData)
        );
        v.advance_to(4_000 * MS).unwrap();
        // straight.toml: 25 m/s at 4 s; 0.5 km/h (0.14 m/s) noise by default and 0.01 km/h
        // steps: within 5 σ = 0.7 m/s.
        let s = v.speed_status(4_000 * MS).value().unwrap();
        assert!((s - 25.0).abs() < 0.7, "{s}");
        assert!(
            v.status(4_000 * MS).value().is_some(),
            "the yaw rate still works"
        );
        // No sample after 4 s is read: 100 ms later it is stale, so no coarse speed.
        assert!(matches!(
            v.speed_status(4_101 * MS),
            SignalStatus::Invalid(SignalFault::Stale { .. })
        ));
    }

    #[test]
    fn no_speed_key_is_no_coarse_speed() {
        let sc = straight();
        let mut v = from_config(&config("source = \"sim\""), Some(&sc)).unwrap();
        v.advance_to(1_000 * MS).unwrap();
        assert_eq!(
            v.speed_status(1_000 * MS),
            SignalStatus::Invalid(SignalFault::NotConfigured)
        );
        assert!(v.status(1_000 * MS).value().is_some());
        let none = from_config(&config(&format!("source = \"none\"\n{SPEED}")), None).unwrap();
        assert_eq!(
            none.speed_status(0).code(),
            1,
            "source none: not configured"
        );
    }

    #[test]
    fn speed_na_on_a_live_frame_is_no_speed() {
        let mut v =
            from_config(&config(&format!("source = \"can:vcan1\"\n{SPEED}")), None).unwrap();
        let id = crate::codec::make_id(0x130, false).unwrap();
        let frame = |b: [u8; 4]| {
            crate::codec::CanFrame::new_data(id, &[b[0], b[1], b[2], b[3], 0, 0, 0, 0]).unwrap()
        };
        // 162.00 km/h = raw 0x3F48.
        assert!(v.on_frame(0, &frame([0, 0, 0x48, 0x3F])).unwrap());
        // 45 m/s up to one rounding of the km/h conversion.
        assert!((v.speed_status(0).value().unwrap() - 45.0).abs() < 1e-12);
        v.on_frame(10 * MS, &frame([0, 0, 0xFF, 0xFF])).unwrap();
        assert_eq!(
            v.speed_status(10 * MS),
            SignalStatus::Invalid(SignalFault::NotAvailable)
        );
        // Raw 65534 = 655.34 km/h: beyond the DBC range [0|655].
        v.on_frame(20 * MS, &frame([0, 0, 0xFE, 0xFF])).unwrap();
        assert_eq!(v.speed_status(20 * MS).code(), 5, "out of range");
    }

    #[test]
    fn a_speed_signal_missing_from_the_dbc_is_a_start_up_error() {
        let c = config(
            "source = \"can:can1\"\n\
             speed = { message = \"VEH_Dynamics\", signal = \"WheelSpeed\", unit = \"km/h\" }",
        );
        let e = crate::report::chain(&from_config(&c, None).unwrap_err());
        assert!(
            e.contains("gw.toml") && e.contains("VEH_Dynamics") && e.contains("WheelSpeed"),
            "{e}"
        );
        let e = Config::from_toml(
            "[vehicle]\nspeed = { message = \"M\", signal = \"S\", unit = \"knots\" }",
            "gw.toml",
        )
        .unwrap_err();
        let e = crate::report::chain(&e);
        assert!(
            e.contains("gw.toml") && e.contains("vehicle.speed.unit"),
            "{e}"
        );
    }
}
