//! Reading (and, for the simulator and tests, writing) the yaw-rate signal of a vehicle DBC.
//!
//! [`YawRateCodec`] resolves `[vehicle] yaw_rate = { message, signal, unit }` once in a
//! compiled [`Database`], checking that the message and signal exist and that the DBC's unit
//! (when it names one of `deg/s`, `rad/s`) agrees with the configured one. A frame of the
//! example `VEH_Dynamics` with 12.00 deg/s (candump form):
//!
//! ```text
//! (0.010000) can1 130#B004000000000000
//! ```

use super::config::YawRateSignalConfig;
use super::yaw_rate::{YawRateReading, YawRateUnit};
use super::VehicleError;
use crate::codec::{CanFrame, Database, MessagePlan, MuxRole};
use embedded_can::{Frame, Id};

/// The yaw-rate signal of a vehicle DBC, resolved.
#[derive(Debug, Clone)]
pub struct YawRateCodec {
    message: MessagePlan,
    signal: usize,
}

impl YawRateCodec {
    /// Resolve `cfg` in `db`; errors name the message, the signal and what is wrong.
    pub fn new(db: &Database, cfg: &YawRateSignalConfig) -> Result<Self, VehicleError> {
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
            return Err(bad("multiplexed yaw-rate signals are not supported".into()));
        }
        let dbc_unit = match s.unit.trim() {
            "deg/s" | "°/s" | "degree/s" => Some(YawRateUnit::DegPerS),
            "rad/s" => Some(YawRateUnit::RadPerS),
            _ => None,
        };
        if let Some(u) = dbc_unit.filter(|u| *u != cfg.unit) {
            return Err(bad(format!(
                "the DBC gives unit {:?}, the config says unit = {:?}",
                u.as_str(),
                cfg.unit.as_str()
            )));
        }
        Ok(YawRateCodec { message, signal })
    }

    /// CAN ID of the yaw-rate message.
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
    pub fn decode(&self, frame: &impl Frame) -> Result<Option<YawRateReading>, VehicleError> {
        if frame.id() != self.message.id || frame.is_remote_frame() {
            return Ok(None);
        }
        self.message
            .check_payload(frame.data())
            .map_err(|source| VehicleError::Frame { source })?;
        Ok(Some(
            match self.message.signals[self.signal].decode(frame.data()) {
                Some(v) => YawRateReading::Value(v),
                None => YawRateReading::NotAvailable,
            },
        ))
    }

    /// A frame carrying `value` (signal unit; saturating at the DBC range), or the NA raw
    /// value for `None`.
    pub fn encode(&self, value: Option<f64>) -> Result<CanFrame, VehicleError> {
        let mut f = self.message.new_frame();
        let s = &self.message.signals[self.signal];
        s.encode(f.data_mut(), value.unwrap_or(f64::NAN))
            .map_err(|source| VehicleError::Frame { source })?;
        self.message.protect(f.data_mut(), 0);
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::config::EXAMPLE_VEHICLE_DBC;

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
        assert_eq!(c.decode(&f).unwrap(), Some(YawRateReading::Value(12.0)));
        let na = c.encode(None).unwrap();
        assert_eq!(c.decode(&na).unwrap(), Some(YawRateReading::NotAvailable));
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
            e.starts_with("yaw-rate frame: ") && e.contains("VEH_Dynamics"),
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
    }
}
