//! CAN controller health of the output interface, from SocketCAN error frames.
//!
//! The output socket subscribes to error frames ([`ERROR_MASK`]: bus-off, controller state
//! changes, restarts, protocol/ACK/bus errors, error counters). Each one is fed to
//! [`BusHealth::on_error`], which keeps the controller state and counts the errors;
//! [`BusHealth::condition`] says what that state allows, and
//! `signals::SensorState::on_bus` folds it into `TLDV_Quality.State`:
//!
//! | controller                               | `TLDV_Quality.State`               |
//! |------------------------------------------|------------------------------------|
//! | bus-off                                  | `fault` (whatever the sensor says) |
//! | error passive                            | `degraded` where it would be `ok`  |
//! | restarted / back to error active, < 1 s  | `degraded` where it would be `ok`  |
//! | error active, error warning              | the sensor's state                 |
//!
//! While the controller is bus-off nothing reaches the ECU; the `fault` is what the first
//! frames after the restart carry, and the second after a restart (or a return from error
//! passive) stays `degraded` ([`RECOVERY_HOLD`]) so the ECU sees that something happened.
//! Every state change is logged (warning; back to active: info), protocol-level errors at
//! most every 10 s with the number left out ([`crate::logging::LogLimiter`]).
//!
//! A sample error frame as `candump -L` writes it (controller: TX error passive, counters):
//!
//! ```text
//! (1700000000.000000) can0 20000204#0020000000008000
//! ```

use crate::logging::LogLimiter;
use ::socketcan::errors::ControllerProblems;
use ::socketcan::{CanError, ErrorCause};
use std::time::{Duration, Instant};

/// Error classes the output socket subscribes to (`CAN_RAW_ERR_FILTER`).
pub const ERROR_MASK: u32 = libc::CAN_ERR_TX_TIMEOUT
    | libc::CAN_ERR_CRTL
    | libc::CAN_ERR_PROT
    | libc::CAN_ERR_TRX
    | libc::CAN_ERR_ACK
    | libc::CAN_ERR_BUSOFF
    | libc::CAN_ERR_BUSERROR
    | libc::CAN_ERR_RESTARTED
    | libc::CAN_ERR_CNT;

/// How long the state stays `degraded` after the controller restarted or returned to error
/// active: long enough for an ECU sampling `TLDV_Quality` at its cycle to see it.
pub const RECOVERY_HOLD: Duration = Duration::from_secs(1);

/// The fault-confinement state of the CAN controller (ISO 11898-1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ControllerState {
    /// Normal operation (both error counters below 96).
    #[default]
    ErrorActive,
    /// An error counter reached 96: still active, worth a log line.
    Warning,
    /// An error counter reached 128: the controller may not signal errors actively.
    ErrorPassive,
    /// The transmit error counter passed 255: the controller left the bus.
    BusOff,
}

impl ControllerState {
    /// Lower-case name for logs.
    pub fn name(self) -> &'static str {
        match self {
            ControllerState::ErrorActive => "error active",
            ControllerState::Warning => "error warning",
            ControllerState::ErrorPassive => "error passive",
            ControllerState::BusOff => "bus-off",
        }
    }
}

/// Counts of what the error frames reported.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusErrorCounts {
    /// Error frames received.
    pub error_frames: u64,
    /// Times the controller went bus-off.
    pub bus_off: u64,
    /// Times it went error passive.
    pub error_passive: u64,
    /// Controller restarts.
    pub restarts: u64,
}

/// Controller state and error counts of the output interface.
#[derive(Debug, Clone)]
pub struct BusHealth {
    state: ControllerState,
    recovered_at: Option<Instant>,
    /// What the error frames reported so far.
    pub counts: BusErrorCounts,
    changes: LogLimiter,
    errors: LogLimiter,
}

impl Default for BusHealth {
    fn default() -> Self {
        BusHealth {
            state: ControllerState::ErrorActive,
            recovered_at: None,
            counts: BusErrorCounts::default(),
            changes: LogLimiter::new(10, Duration::from_secs(10)),
            errors: LogLimiter::new(3, Duration::from_secs(10)),
        }
    }
}

impl BusHealth {
    /// A healthy (error active) controller.
    pub fn new() -> Self {
        Self::default()
    }

    /// The controller state as of the last error frame.
    pub fn state(&self) -> ControllerState {
        self.state
    }

    /// One error frame from interface `iface`, received at `now`.
    pub fn on_error(&mut self, iface: &str, err: &CanError, now: Instant) {
        self.counts.error_frames += 1;
        let before = self.state;
        let mut other = false;
        for cause in err.causes() {
            match *cause {
                ErrorCause::BusOff => {
                    self.state = ControllerState::BusOff;
                }
                ErrorCause::Restarted => {
                    self.counts.restarts += 1;
                    self.state = ControllerState::ErrorActive;
                    self.recovered_at = Some(now);
                }
                ErrorCause::Controller(p) => {
                    if let Some(s) = controller_state(p) {
                        // Only a restart takes the controller out of bus-off.
                        if self.state != ControllerState::BusOff {
                            self.state = s;
                        }
                    }
                    if p.intersects(
                        ControllerProblems::RX_OVERFLOW | ControllerProblems::TX_OVERFLOW,
                    ) {
                        other = true;
                    }
                }
                ErrorCause::Counters { .. } => {}
                _ => other = true,
            }
        }
        if self.state != before {
            self.on_change(iface, before, err, now);
        }
        if other {
            if let Some(left_out) = self.errors.allow(now) {
                tracing::warn!(
                    "CAN {iface}: {} ({} error frames so far, {left_out} not logged)",
                    describe(err),
                    self.counts.error_frames
                );
            }
        }
    }

    fn on_change(&mut self, iface: &str, before: ControllerState, err: &CanError, now: Instant) {
        let bad = |s| matches!(s, ControllerState::ErrorPassive | ControllerState::BusOff);
        match self.state {
            ControllerState::BusOff => self.counts.bus_off += 1,
            ControllerState::ErrorPassive => self.counts.error_passive += 1,
            _ if bad(before) => self.recovered_at = Some(now),
            _ => {}
        }
        let Some(left_out) = self.changes.allow(now) else {
            return;
        };
        let (from, to, why) = (before.name(), self.state.name(), describe(err));
        if self.state == ControllerState::ErrorActive {
            tracing::info!("CAN {iface}: {from} → {to} ({why}; {left_out} changes not logged)");
        } else {
            tracing::warn!("CAN {iface}: {from} → {to} ({why}; {left_out} changes not logged)");
        }
    }

    /// The interface was reopened after it had gone down: bringing a CAN interface up
    /// restarts its controller, so it is error active again (recovering, see
    /// [`RECOVERY_HOLD`]) even if the restart's error frame went to the closed socket.
    pub(crate) fn on_reopened(&mut self, now: Instant) {
        if self.state != ControllerState::ErrorActive {
            tracing::info!("CAN controller back after the interface was reopened");
            self.state = ControllerState::ErrorActive;
        }
        self.recovered_at = Some(now);
    }

    /// What the controller's state at `now` allows `TLDV_Quality.State` to be (see the
    /// module table).
    pub fn condition(&self, now: Instant) -> BusCondition {
        let recovering = self
            .recovered_at
            .is_some_and(|t| now.saturating_duration_since(t) < RECOVERY_HOLD);
        match self.state {
            ControllerState::BusOff => BusCondition::Off,
            ControllerState::ErrorPassive => BusCondition::Impaired,
            _ if recovering => BusCondition::Impaired,
            _ => BusCondition::Healthy,
        }
    }
}

/// What the output bus allows the sensor state to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusCondition {
    /// Error active or warning, not recovering: the sensor's own state.
    Healthy,
    /// Error passive, or within [`RECOVERY_HOLD`] of a restart: at best `degraded`.
    Impaired,
    /// Bus-off: `fault`, whatever the sensor says.
    Off,
}

/// The state a controller-problem report announces, if any.
fn controller_state(p: ControllerProblems) -> Option<ControllerState> {
    if p.intersects(ControllerProblems::TX_PASSIVE | ControllerProblems::RX_PASSIVE) {
        Some(ControllerState::ErrorPassive)
    } else if p.intersects(ControllerProblems::TX_WARNING | ControllerProblems::RX_WARNING) {
        Some(ControllerState::Warning)
    } else if p.contains(ControllerProblems::ACTIVE) {
        Some(ControllerState::ErrorActive)
    } else {
        None
    }
}

/// The causes of an error frame, `; `-separated.
fn describe(err: &CanError) -> String {
    let mut s = String::new();
    for (i, c) in err.causes().enumerate() {
        if i > 0 {
            s.push_str("; ");
        }
        s.push_str(&c.to_string());
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::socketcan::CanErrorFrame;

    /// Impaired at `t`, healthy again one [`RECOVERY_HOLD`] later.
    fn assert_recovers_from(h: &BusHealth, t: Instant) {
        assert_eq!(h.condition(t), BusCondition::Impaired);
        assert_eq!(h.condition(t + RECOVERY_HOLD), BusCondition::Healthy);
    }

    /// A bus that went off at the returned instant.
    fn bus_off() -> (Instant, BusHealth) {
        let t0 = Instant::now();
        let mut h = BusHealth::new();
        h.on_error("can0", &frame(libc::CAN_ERR_BUSOFF, &[]), t0);
        (t0, h)
    }

    /// An error frame as the kernel builds it: class bits in the ID, details in the data.
    fn frame(class: u32, data: &[u8]) -> CanError {
        CanErrorFrame::new_error(class, data).unwrap().into_error()
    }

    fn passive_tx() -> CanError {
        // CAN_ERR_CRTL | CAN_ERR_CNT, data[1] = CAN_ERR_CRTL_TX_PASSIVE, tx counter 128.
        frame(
            libc::CAN_ERR_CRTL | libc::CAN_ERR_CNT,
            &[0, libc::CAN_ERR_CRTL_TX_PASSIVE as u8, 0, 0, 0, 0, 128, 0],
        )
    }

    #[test]
    fn error_passive_degrades_an_ok_sensor_and_recovers_after_the_hold() {
        let t0 = Instant::now();
        let mut h = BusHealth::new();
        assert_eq!(h.condition(t0), BusCondition::Healthy);
        h.on_error("can0", &passive_tx(), t0);
        assert_eq!(h.state(), ControllerState::ErrorPassive);
        assert_eq!(h.counts.error_passive, 1);
        assert_eq!(h.condition(t0), BusCondition::Impaired);
        let t1 = t0 + Duration::from_secs(5);
        let active = frame(libc::CAN_ERR_CRTL, &[0, libc::CAN_ERR_CRTL_ACTIVE as u8]);
        h.on_error("can0", &active, t1);
        assert_eq!(h.state(), ControllerState::ErrorActive);
        assert_recovers_from(&h, t1);
    }

    #[test]
    fn bus_off_is_a_fault_until_the_controller_restarts() {
        let (t0, mut h) = bus_off();
        assert_eq!(h.state(), ControllerState::BusOff);
        assert_eq!(h.condition(t0), BusCondition::Off);
        // A controller report while bus-off does not end it; only the restart does.
        h.on_error("can0", &passive_tx(), t0);
        assert_eq!(h.state(), ControllerState::BusOff);
        let t1 = t0 + Duration::from_millis(100);
        h.on_error("can0", &frame(libc::CAN_ERR_RESTARTED, &[]), t1);
        assert_eq!(h.state(), ControllerState::ErrorActive);
        assert_eq!(h.counts.bus_off, 1);
        assert_eq!(h.counts.restarts, 1);
        assert_eq!(h.counts.error_frames, 3);
        assert_recovers_from(&h, t1);
    }

    #[test]
    fn a_reopened_interface_ends_bus_off_even_without_the_restart_frame() {
        let (t0, mut h) = bus_off();
        h.on_reopened(t0 + Duration::from_secs(2));
        assert_eq!(h.state(), ControllerState::ErrorActive);
        let t = t0 + Duration::from_secs(2);
        assert_recovers_from(&h, t);
    }

    #[test]
    fn warnings_and_protocol_errors_are_counted_but_keep_the_state() {
        let t0 = Instant::now();
        let mut h = BusHealth::new();
        let warn = frame(
            libc::CAN_ERR_CRTL,
            &[0, libc::CAN_ERR_CRTL_RX_WARNING as u8],
        );
        h.on_error("can0", &warn, t0);
        assert_eq!(h.state(), ControllerState::Warning);
        assert_eq!(h.condition(t0), BusCondition::Healthy);
        for _ in 0..100 {
            h.on_error("can0", &frame(libc::CAN_ERR_ACK, &[]), t0);
        }
        assert_eq!(h.counts.error_frames, 101);
        assert_eq!(h.state(), ControllerState::Warning);
        assert_eq!(h.condition(t0), BusCondition::Healthy);
    }

    #[test]
    fn the_mask_subscribes_to_the_three_required_classes() {
        for class in [
            libc::CAN_ERR_BUSOFF,
            libc::CAN_ERR_CRTL,
            libc::CAN_ERR_RESTARTED,
        ] {
            assert_ne!(ERROR_MASK & class, 0, "{class:#x}");
        }
    }
}
