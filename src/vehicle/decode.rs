//! Reading (and, for the simulator and tests, writing) a signal of a vehicle DBC: the yaw
//! rate and the coarse speed.
//!
//! [`SignalCodec`] resolves `[vehicle] yaw_rate` (or `speed`) `= { message, signal, unit }`
//! once in a compiled [`Database`], checking that the message and signal exist and that the
//! DBC's unit (when it names one of the kind's units, e.g. `deg/s`, `km/h`) agrees with the
//! configured one. A frame of the
//! example `VEH_Dynamics` with 12.00 deg/s (candump form):
//!
//! ```text
//! (0.010000) can1 130#B004000000000000
//! ```

use super::config::SignalConfig;
use super::signal::{SignalReading, SignalUnit};
use super::VehicleError;
use crate::codec::{CanFrame, Database, MessagePlan, MuxRole};
use embedded_can::{Frame, Id};

/// A signal of a vehicle DBC (the yaw rate, the speed), resolved.
#[derive(Debug, Clone)]
pub struct SignalCodec {
    message: MessagePlan,
    signal: usize,
}

/// The yaw-rate signal of a vehicle DBC, resolved.
pub type YawRateCodec = SignalCodec;

impl SignalCodec {
    /// Resolve `cfg` in `db`; errors name the message, the signal and what is wrong.
    pub fn new<U: SignalUnit>(db: &Database, cfg: &SignalConfig<U>) -> Result<Self, VehicleError> {
        let bad = |why: String| VehicleError::Signal {
            message: cfg.message.clone(),
            signal: cfg.signal.clone(),
            why,
        };
        let message = db
            .message_by_name(&cfg.message)
            .ok_or_else(|| bad("the vehicle DBC has no such message".into()))?
            .clone();
        let signal = message
            .signal_index(&cfg.signal)
            .ok_or_else(|| bad("the message has no such signal".into()))?;
        let s = &message.signals[signal];
        if s.mux != MuxRole::Plain {
            return Err(bad("multiplexed vehicle signals are not supported".into()));
        }
        if let Some(u) = U::from_dbc(&s.unit).filter(|u| *u != cfg.unit) {
            return Err(bad(format!(
                "the DBC gives unit {:?}, the config says unit = {:?}",
                u.as_str(),
                cfg.unit.as_str()
            )));
        }
        Ok(SignalCodec { message, signal })
    }

    /// CAN ID of the signal's message.
    pub fn id(&self) -> Id {
        self.message.id
    }

    /// The signal's physical DBC range (in its unit).
    pub fn range(&self) -> (f64, f64) {
        let s = &self.message.signals[self.signal];
        (s.phys_lo, s.phys_hi)
    }

    /// Decode a frame: `Ok(None)` when it is another message, an error when it is this one
    /// but too short.
    pub fn decode(&self, frame: &impl Frame) -> Result<Option<SignalReading>, VehicleError> {
        if frame.id() != self.message.id || frame.is_remote_frame() {
            return Ok(None);
        }
        self.message
            .check_payload(frame.data())
            .map_err(|source| VehicleError::Frame { source })?;
        Ok(Some(
            match self.message.signals[self.signal].decode(frame.data()) {
                Some(v) => SignalReading::Value(v),
                None => SignalReading::NotAvailable,
            },
        ))
    }

    /// A frame carrying `value` (signal unit; saturating at the DBC range), or the NA raw
    /// value for `None`.
    pub fn encode(&self, value: Option<f64>) -> Result<CanFrame, VehicleError> {
        let mut f = self.message.new_frame();
        self.write(&mut f, value)?;
        Ok(f)
    }

    /// Write `value` (as [`SignalCodec::encode`]) into `frame`, a frame of this signal's
    /// message that may carry other signals already (the simulator's `VEH_Dynamics` with
    /// yaw rate and speed).
    pub fn write(&self, frame: &mut CanFrame, value: Option<f64>) -> Result<(), VehicleError> {
        let s = &self.message.signals[self.signal];
        s.encode(frame.data_mut(), value.unwrap_or(f64::NAN))
            .map_err(|source| VehicleError::Frame { source })?;
        self.message.protect(frame.data_mut(), 0);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::config::{SpeedSignalConfig, YawRateSignalConfig, EXAMPLE_VEHICLE_DBC};
    use crate::vehicle::{SpeedUnit, YawRateUnit};

    fn codec() -> YawRateCodec {
        let db = Database::from_dbc_str(EXAMPLE_VEHICLE_DBC).unwrap();
        YawRateCodec::new(&db, &YawRateSignalConfig::default()).unwrap()
    }

    #[test]
    fn round_trips_through_the_example_dbc() {
        let c = codec();
        let f = c.encode(Some(12.0)).unwrap();
        // The module doc's sample: 1200 = 0x04B0, Intel.
        assert_eq!(&f.data()[..2], &[0xB0, 0x04]);
        assert_eq!(c.decode(&f).unwrap(), Some(SignalReading::Value(12.0)));
        let na = c.encode(None).unwrap();
        assert_eq!(c.decode(&na).unwrap(), Some(SignalReading::NotAvailable));
        assert_eq!(c.range(), (-300.0, 300.0));
    }

    #[test]
    fn other_ids_are_ignored_and_short_frames_are_errors() {
        let c = codec();
        let other =
            CanFrame::new_data(crate::codec::make_id(0x131, false).unwrap(), &[0; 8]).unwrap();
        assert_eq!(c.decode(&other).unwrap(), None);
        let short = CanFrame::new_data(c.id(), &[0; 1]).unwrap();
        let e = crate::report::chain(&c.decode(&short).unwrap_err());
        assert!(
            e.starts_with("vehicle-bus frame: ") && e.contains("VEH_Dynamics"),
            "{e}"
        );
    }

    #[test]
    fn config_errors_name_message_and_signal() {
        let db = Database::from_dbc_str(EXAMPLE_VEHICLE_DBC).unwrap();
        let mut cfg = YawRateSignalConfig {
            message: "Nope".into(),
            ..Default::default()
        };
        let e = YawRateCodec::new(&db, &cfg).unwrap_err().to_string();
        assert!(e.contains("Nope") && e.contains("no such message"), "{e}");
        cfg.message = "VEH_Dynamics".into();
        cfg.signal = "Yaw".into();
        let e = YawRateCodec::new(&db, &cfg).unwrap_err().to_string();
        assert!(e.contains("Yaw") && e.contains("no such signal"), "{e}");
        cfg.signal = "YawRate".into();
        cfg.unit = YawRateUnit::RadPerS;
        let e = YawRateCodec::new(&db, &cfg).unwrap_err().to_string();
        assert!(e.contains("deg/s") && e.contains("rad/s"), "{e}");
        // The speed: the same checks through the same codec, with its own units.
        let speed = |signal: &str, unit| SpeedSignalConfig {
            signal: signal.into(),
            unit,
            ..Default::default()
        };
        for (cfg, want) in [
            (
                speed("WheelSpeed", SpeedUnit::KmPerH),
                ["WheelSpeed", "no such signal"],
            ),
            (speed("VehicleSpeed", SpeedUnit::Mph), ["km/h", "mph"]),
        ] {
            let e = SignalCodec::new(&db, &cfg).unwrap_err().to_string();
            assert!(want.iter().all(|w| e.contains(w)), "{e}");
        }
    }

    #[test]
    fn speed_shares_the_frame_with_the_yaw_rate() {
        let db = Database::from_dbc_str(EXAMPLE_VEHICLE_DBC).unwrap();
        let yaw = codec();
        let speed = SignalCodec::new(&db, &SpeedSignalConfig::default()).unwrap();
        let mut f = yaw.encode(Some(12.0)).unwrap();
        speed.write(&mut f, Some(162.0)).unwrap();
        // 162.00 km/h = raw 16200 = 0x3F48 at bits 16..31 (as cantools encodes it).
        assert_eq!(&f.data()[..4], &[0xB0, 0x04, 0x48, 0x3F]);
        assert_eq!(yaw.decode(&f).unwrap(), Some(SignalReading::Value(12.0)));
        assert_eq!(speed.decode(&f).unwrap(), Some(SignalReading::Value(162.0)));
        speed.write(&mut f, None).unwrap();
        assert_eq!(speed.decode(&f).unwrap(), Some(SignalReading::NotAvailable));
        assert_eq!(&f.data()[2..4], &[0xFF, 0xFF], "raw 65535 is NA");
        assert_eq!(speed.range(), (0.0, 655.0));
    }
}
