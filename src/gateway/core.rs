//! [`Core`]: everything between a measurement and the sink — tracker, schedule, encoder,
//! output queue — independent of what time is, and [`run_offline`], which drives a pipeline
//! and a core on the head's own clock as fast as possible.

use super::commands::{Command, CommandResult, LiveCalibration};
use super::pipeline::Pipeline;
use super::schedule::{Planned, Schedule};
use super::tracker::{Measurement, Tracker};
use super::vehicle::VehicleCore;
use crate::bus::queue::Output;
use crate::bus::{BusError, Timestamp};
use crate::signals::{FrameBuf, GatewayEncoder, GatewaySignals, MessageKind};
use crate::vehicle::Calibration;
use std::time::{Duration, Instant, SystemTime};

/// What a finished run reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    /// Measurements accepted.
    pub measurements: u64,
    /// Records or frames rejected.
    pub malformed: u64,
    /// Frames handed to the bus.
    pub frames_sent: u64,
    /// Frames dropped by the queue.
    pub frames_dropped: u64,
    /// Sequence gaps seen.
    pub sequence_gaps: u32,
    /// Datagrams and connections rejected by sender control.
    pub rejected: u64,
    /// Records dropped (the oldest) because the input queue was full.
    pub input_overruns: u64,
    /// Records left out while the head clock re-synchronised (a reboot: their head time
    /// could not be known).
    pub held_back: u64,
}

/// The one-line summary `tldv run` logs at the end and `tldv-replay offline` prints:
/// `500 measurements, 1510 frames sent, 0 dropped, 0 malformed, 0 sequence gaps, 0 rejected
/// senders, 0 input overruns, 0 held back (head clock)`.
impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} measurements, {} frames sent, {} dropped, {} malformed, {} sequence gaps, \
             {} rejected senders, {} input overruns, {} held back (head clock)",
            self.measurements,
            self.frames_sent,
            self.frames_dropped,
            self.malformed,
            self.sequence_gaps,
            self.rejected,
            self.input_overruns,
            self.held_back
        )
    }
}

/// Everything between a measurement and the sink, independent of what time is.
pub struct Core {
    /// Measurement state.
    pub tracker: Tracker,
    encoder: GatewayEncoder,
    schedule: Schedule,
    /// Bus output.
    pub output: Output,
    signals: GatewaySignals,
    frames: FrameBuf,
    malformed: u64,
    rejected: u64,
    rejected_log: crate::logging::LogLimiter,
    overruns: u64,
    overrun_log: crate::logging::LogLimiter,
    malformed_logged: u64,
    last_malformed_log: Option<Instant>,
    epoch: (Instant, SystemTime),
    vehicle: Option<VehicleCore>,
    /// The last command acknowledged (`TLDV_CommandAck`).
    ack: crate::signals::AckSignals,
    /// Commands: how to start a calibration, and the one running.
    commands: Option<CommandSetup>,
    /// Ticks that sent scheduled frames (what `tldv run --record` marks as send instants).
    sending_ticks: u64,
    /// Several heads on one body (`[[heads]]`).
    fused: Option<super::fused::FusedStage>,
}

/// What the core needs to run calibrations on command.
#[derive(Debug, Clone)]
pub(crate) struct CommandSetup {
    /// A fresh calibration (cloned at each start).
    pub(crate) template: LiveCalibration,
    /// The one running.
    pub(crate) running: Option<LiveCalibration>,
    /// The last one applied since start.
    pub(crate) applied: Option<Calibration>,
}

/// What a command did.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CommandOutcome {
    /// Its result on the bus.
    pub(crate) result: CommandResult,
    /// A person's account of it (the `tldv ctl` reply, the log line).
    pub(crate) message: String,
    /// A calibration was applied: the new yaw and pitch (to be kept in the state file).
    pub(crate) applied: Option<Calibration>,
}

debug_fields!(Core { output });

impl Core {
    /// A core sending `plan`; `start` is time zero of the schedule and `wall` the wall-clock
    /// time that corresponds to it (for candump timestamps).
    pub fn new(
        tracker: Tracker,
        encoder: GatewayEncoder,
        plan: &[Planned],
        output: Output,
        start: Instant,
        wall: SystemTime,
    ) -> Self {
        Core {
            tracker,
            encoder,
            schedule: Schedule::new(plan, start),
            output,
            signals: GatewaySignals::default(),
            frames: FrameBuf::new(),
            malformed: 0,
            rejected: 0,
            rejected_log: crate::logging::LogLimiter::new(5, Duration::from_secs(10)),
            overruns: 0,
            overrun_log: crate::logging::LogLimiter::new(5, Duration::from_secs(10)),
            malformed_logged: 0,
            last_malformed_log: None,
            epoch: (start, wall),
            vehicle: None,
            ack: crate::signals::AckSignals::default(),
            commands: None,
            sending_ticks: 0,
            fused: None,
        }
    }

    /// Fuse several heads (`[[heads]]`): head 0 is this core's tracker.
    pub(crate) fn with_fused(mut self, fused: super::fused::FusedStage) -> Self {
        self.fused = Some(fused);
        self
    }

    /// The `[[heads]]` stage, if configured.
    pub(crate) fn fused(&self) -> Option<&super::fused::FusedStage> {
        self.fused.as_ref()
    }

    /// How many ticks have sent scheduled frames so far: a tick that changed it sent frames.
    pub fn sending_ticks(&self) -> u64 {
        self.sending_ticks
    }

    /// The system time of `now` on the core's clock (the candump stamps' and `TLDV_Time`'s).
    pub fn wall_at(&self, now: Instant) -> SystemTime {
        self.epoch.1 + now.saturating_duration_since(self.epoch.0)
    }

    /// Add the vehicle stage (mounting, reference points, yaw rate).
    pub(crate) fn with_vehicle(mut self, vehicle: VehicleCore) -> Self {
        self.vehicle = Some(vehicle);
        self
    }

    /// Accept calibration commands, starting each calibration from `template`.
    pub(crate) fn with_commands(mut self, template: LiveCalibration) -> Self {
        self.commands = Some(CommandSetup {
            template,
            running: None,
            applied: None,
        });
        self
    }

    /// The command state (`None`: commands not set up).
    pub(crate) fn command_setup(&self) -> Option<&CommandSetup> {
        self.commands.as_ref()
    }

    /// The head's yaw and pitch on the vehicle in use, degrees.
    pub(crate) fn mounting_angles_deg(&self) -> Option<(f64, f64)> {
        self.vehicle.as_ref().map(VehicleCore::angles_deg)
    }

    /// Calibration state code: 0 idle, 1 running, 2 applied (since start).
    pub(crate) fn calibration_state(&self) -> u8 {
        match &self.commands {
            Some(c) if c.running.is_some() => 1,
            Some(c) if c.applied.is_some() => 2,
            _ => 0,
        }
    }

    /// Execute `command` (`None`: an unknown code) at `now`.
    pub(crate) fn command(&mut self, command: Option<Command>) -> CommandOutcome {
        let outcome = |result, message: String| CommandOutcome {
            result,
            message,
            applied: None,
        };
        let Some(command) = command else {
            return outcome(CommandResult::Refused, "unknown command".into());
        };
        match command {
            Command::ResetDistance => {
                self.tracker.reset_distance();
                outcome(CommandResult::Done, "distance reset to 0".into())
            }
            _ if self.commands.is_none() || self.vehicle.is_none() => outcome(
                CommandResult::Refused,
                "calibration commands need the vehicle stage ([control] or [mounting])".into(),
            ),
            Command::CalibrationStart => {
                let Some(c) = self.commands.as_mut() else {
                    return outcome(CommandResult::Refused, "no commands".into());
                };
                if c.running.is_some() {
                    return outcome(
                        CommandResult::Busy,
                        "a calibration is already running".into(),
                    );
                }
                c.running = Some(c.template.clone());
                outcome(
                    CommandResult::Done,
                    "calibration started: drive straight at a steady speed".into(),
                )
            }
            Command::CalibrationCancel => {
                match self.commands.as_mut().and_then(|c| c.running.take()) {
                    Some(_) => outcome(CommandResult::Done, "calibration cancelled".into()),
                    None => outcome(CommandResult::Refused, "no calibration is running".into()),
                }
            }
            Command::CalibrationStop => {
                let Some(run) = self.commands.as_mut().and_then(|c| c.running.take()) else {
                    return outcome(CommandResult::Refused, "no calibration is running".into());
                };
                match run.finish() {
                    Ok(cal) => {
                        if let Some(v) = self.vehicle.as_mut() {
                            v.set_angles(cal.yaw_deg.to_radians(), cal.pitch_deg.to_radians());
                        }
                        if let Some(c) = self.commands.as_mut() {
                            c.applied = Some(cal);
                        }
                        CommandOutcome {
                            result: CommandResult::Done,
                            message: format!(
                                "calibration applied: yaw {:.3}° ± {:.3}°, pitch {:.3}° ± {:.3}° \
                                 from {:.1} s of straight driving",
                                cal.yaw_deg,
                                cal.sigma_yaw_deg,
                                cal.pitch_deg,
                                cal.sigma_pitch_deg,
                                cal.straight_s
                            ),
                            applied: Some(cal),
                        }
                    }
                    Err(e) => outcome(
                        CommandResult::Refused,
                        format!("calibration not applied: {e}"),
                    ),
                }
            }
        }
    }

    /// The vehicle stage, if configured.
    pub(crate) fn vehicle_mut(&mut self) -> Option<&mut VehicleCore> {
        self.vehicle.as_mut()
    }

    fn timestamp(&self, now: Instant) -> Timestamp {
        Timestamp::from_system_time(self.wall_at(now))
    }

    /// A measurement arrived at `now`: its head time is checked and made continuous first
    /// (`Tracker::rebase`); one whose time cannot be known yet is left out.
    pub fn on_measurement(&mut self, m: &Measurement, now: Instant) {
        if let Some(m) = self.rebase(m, now) {
            self.on_rebased(&m, now);
        }
    }

    /// `m` with its head time made continuous by its head's tracker ([`Tracker::rebase`]:
    /// head 0's is this core's, the others' are in the `[[heads]]` stage).
    fn rebase(&mut self, m: &Measurement, now: Instant) -> Option<Measurement> {
        if m.head == 0 {
            self.tracker.rebase(m, now)
        } else {
            self.fused.as_mut()?.rebase(m, now)
        }
    }

    /// A measurement whose head time [`Core::rebase`] has made continuous.
    fn on_rebased(&mut self, m: &Measurement, now: Instant) {
        if m.head > 0 {
            let result = self.fused.as_mut().map_or(Ok(()), |f| f.on_rebased(m, now));
            if let Err(e) = result {
                self.on_malformed(&MeasurementRejected(e), now);
            }
            return;
        }
        if let Some(v) = self.vehicle.as_mut() {
            v.on_measurement(m.head_time_ns, now);
            // The coarse speed at the measurement's head time (stale or invalid: none).
            let speed = v.coarse_speed(m.head_time_ns).unwrap_or_else(|e| {
                tracing::error!("{}; the vehicle signals go stale", crate::report::chain(&e));
                None
            });
            self.tracker.set_coarse_speed(speed);
        }
        if let (Some(c), Some(v)) = (
            self.commands.as_mut().and_then(|c| c.running.as_mut()),
            self.vehicle.as_ref(),
        ) {
            c.push(m, v.calibration_yaw(m.head_time_ns));
        }
        match self.tracker.update(m, now) {
            Ok(_) => {
                if let Some(f) = self.fused.as_mut() {
                    let at = self.tracker.measured_at(m.head_time_ns, now);
                    f.fuse(0, self.tracker.fusion_input(), at, now);
                }
                self.schedule.on_measurement(now)
            }
            Err(e) => self.on_malformed(&MeasurementRejected(e), now),
        }
    }

    /// A record was rejected: count it; log the first few, then at most every 10 s.
    pub(crate) fn on_malformed(&mut self, why: &(dyn std::error::Error + 'static), now: Instant) {
        self.malformed += 1;
        self.tracker.counters.malformed = u32::try_from(self.malformed).unwrap_or(u32::MAX);
        let quiet = self
            .last_malformed_log
            .is_some_and(|t| now.saturating_duration_since(t) < Duration::from_secs(10));
        if self.malformed_logged < 5 || !quiet {
            tracing::warn!(
                "malformed input ({} so far): {}",
                self.malformed,
                crate::report::chain(why)
            );
            self.malformed_logged += 1;
            self.last_malformed_log = Some(now);
        }
    }

    /// Sender control rejected a datagram or connection (`why` names the peer): count it
    /// (`TLDV_Quality.RejectedSenders`); log the first few, then at most every 10 s.
    pub(crate) fn on_rejected(&mut self, why: &dyn std::fmt::Display, now: Instant) {
        self.rejected += 1;
        self.tracker.counters.rejected = u32::try_from(self.rejected).unwrap_or(u32::MAX);
        if let Some(left_out) = self.rejected_log.allow(now) {
            tracing::warn!(
                "rejected input ({} so far, {left_out} not logged): {why}",
                self.rejected
            );
        }
    }

    /// The input dropped `n` records (the oldest) because its queue was full: count them
    /// (the ECU sees them in `TLDV_Quality.SequenceGaps`); log the first few reports, then at
    /// most every 10 s.
    pub(crate) fn on_overrun(&mut self, n: u64, now: Instant) {
        self.overruns += n;
        if let Some(left_out) = self.overrun_log.allow(now) {
            tracing::warn!(
                "input overrun: {n} oldest records dropped ({} so far, {left_out} reports not \
                 logged): the head sends faster than the pipeline processes",
                self.overruns
            );
        }
    }

    /// Send whatever is due at `now` and flush the output.
    pub fn tick(&mut self, now: Instant) -> Result<(), BusError> {
        self.tracker.counters.frames_dropped =
            u32::try_from(self.output.stats.dropped).unwrap_or(u32::MAX);
        self.tracker.signals(now, &mut self.signals);
        // Head 0's own velocity, before the vehicle stage turns it into vehicle axes.
        let head0 = self.signals.velocity;
        if let Some(f) = &self.fused {
            self.signals.quality.sequence_gaps = self
                .signals
                .quality
                .sequence_gaps
                .saturating_add(f.other_gaps());
        }
        // The output controller's health (bus-off, error passive) on top of the sensor's.
        self.output.poll_health(now);
        self.signals.quality.state = self
            .signals
            .quality
            .state
            .on_bus(self.output.health.condition(now));
        if let Some(v) = self.vehicle.as_mut() {
            if let Err(e) = v.apply(now, &mut self.signals) {
                tracing::error!("{}; the yaw rate goes stale", crate::report::chain(&e));
            }
        }
        if let Some(f) = self.fused.as_mut() {
            f.apply(now, head0, &mut self.signals);
        }
        let wall_now = self.wall_at(now);
        self.signals.time = self
            .tracker
            .time_signals(now, wall_now, &self.signals.velocity);
        self.signals.ack = self.ack;
        let at = self.timestamp(now);
        let (encoder, output, signals, frames) = (
            &mut self.encoder,
            &mut self.output,
            &self.signals,
            &mut self.frames,
        );
        let mut sent = false;
        self.schedule.take_due(now, |kind| {
            sent = true;
            match encoder.encode(kind, signals, frames) {
                Ok(()) => {
                    for f in frames.frames() {
                        output.push(*f, now, at);
                    }
                }
                Err(e) => tracing::error!("encoding {}: {e}", kind.message_name()),
            }
        });
        self.sending_ticks += u64::from(sent);
        self.output.flush(now)
    }

    /// Send `TLDV_CommandAck` for one command at once (not on the schedule); `ack`
    /// stays the last acknowledgement the bus has seen.
    pub(crate) fn send_ack(&mut self, ack: crate::signals::AckSignals, now: Instant) {
        self.ack = ack;
        self.signals.ack = ack;
        // A distance reset shows at once, not at the next 100 ms cycle (at 20 m/s that is
        // 2 m later).
        let reset = ack.command == Command::ResetDistance.code()
            && ack.result == CommandResult::Done.code();
        if reset {
            self.signals.distance_m = self.tracker.distance_m();
            self.signals.path_length_m = self.tracker.path_length_m();
        }
        let at = self.timestamp(now);
        let kinds: &[MessageKind] = if reset {
            &[
                MessageKind::CommandAck,
                MessageKind::Distance,
                MessageKind::Path,
            ]
        } else {
            &[MessageKind::CommandAck]
        };
        for kind in kinds {
            match self.encoder.encode(*kind, &self.signals, &mut self.frames) {
                Ok(()) => {
                    for f in self.frames.frames() {
                        self.output.push(*f, now, at);
                    }
                }
                Err(e) => tracing::error!("encoding {}: {e}", kind.message_name()),
            }
        }
        if let Err(e) = self.output.flush(now) {
            tracing::error!("sending TLDV_CommandAck: {}", crate::report::chain(&e));
        }
    }

    /// The next time `tick` has work.
    pub fn next_deadline(&self) -> Option<Instant> {
        match (self.schedule.next_deadline(), self.output.next_retry()) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Counters so far.
    pub fn summary(&self) -> RunSummary {
        let (more, gaps) = self
            .fused
            .as_ref()
            .map_or((0, 0), |f| (f.other_measurements(), f.other_gaps()));
        RunSummary {
            measurements: self.tracker.counters.measurements + more,
            malformed: self.malformed,
            frames_sent: self.output.stats.sent,
            frames_dropped: self.output.stats.dropped,
            sequence_gaps: self.tracker.counters.sequence_gaps.saturating_add(gaps),
            rejected: self.rejected,
            input_overruns: self.overruns,
            held_back: self.tracker.held_back(),
        }
    }
}

/// A measurement the solver refused (counted as malformed input).
#[derive(Debug, thiserror::Error)]
#[error("measurement rejected")]
struct MeasurementRejected(#[source] crate::physics::solve::SolveError);

/// Offline, how much of a gap in head time between two records is filled with the frames
/// the cycle would have sent (time enough for staleness to show on the bus).
pub(crate) const MAX_GAP_FILL: Duration = Duration::from_secs(10);

/// Run records through `pipeline` and `core` on the head's own clock, as fast as possible:
/// cyclic messages fall at head-time deadlines, so the candump log looks as if recorded live.
/// `next(buf)` fills `buf` with the next record and returns `Some(Ok(()))`, `Some(Err(e))`
/// for an entry the source could not read (counted as malformed input, and logged with its
/// causes), or `None` at the end. The buffer is reused, so a long
/// recording allocates nothing per record. `core` must have been started at `base`.
pub fn run_offline<E: std::error::Error + 'static>(
    pipeline: &mut Pipeline,
    core: Core,
    base: Instant,
    mut next: impl FnMut(&mut Vec<u8>) -> Option<Result<(), E>>,
) -> Result<RunSummary, BusError> {
    run_offline_heads(std::slice::from_mut(pipeline), core, base, |buf| {
        next(buf).map(|r| r.map(|()| 0))
    })
}

/// [`run_offline`] for several heads (`[[heads]]`): `next(buf)` also says which head the
/// record is of (its index into `pipelines`), and the records come in the order of one
/// clock (the heads' times are taken as one timeline: heads on a common clock, or merged
/// by it).
pub fn run_offline_heads<E: std::error::Error + 'static>(
    pipelines: &mut [Pipeline],
    core: Core,
    base: Instant,
    next: impl FnMut(&mut Vec<u8>) -> Option<Result<usize, E>>,
) -> Result<RunSummary, BusError> {
    run_offline_heads_core(pipelines, core, base, next).map(|(s, _, _)| s)
}

/// [`run_offline_heads`], giving back the core too and the time the drive ended (its heads'
/// reports then, for the agreement check of `tldv calibrate`).
pub(crate) fn run_offline_heads_core<E: std::error::Error + 'static>(
    pipelines: &mut [Pipeline],
    mut core: Core,
    base: Instant,
    mut next: impl FnMut(&mut Vec<u8>) -> Option<Result<usize, E>>,
) -> Result<(RunSummary, Core, Instant), BusError> {
    let mut first: Option<u64> = None;
    let mut t = base;
    let mut buf = Vec::new();
    while let Some(r) = next(&mut buf) {
        let head = match r {
            Ok(h) => h,
            Err(e) => {
                core.on_malformed(&e, t);
                continue;
            }
        };
        let Some(pipeline) = pipelines.get_mut(head) else {
            continue;
        };
        match pipeline.process(&buf) {
            Ok(m) => {
                // Head time through the head-clock fault check first: the schedule below
                // runs on it (a clock that jumped a minute ahead gave 10 s of gap fill and
                // then no frame for the rest of the recording), each head's by its own
                // tracker.
                let Some(m) = core.rebase(&m, t) else {
                    continue;
                };
                let t0 = *first.get_or_insert(m.head_time_ns);
                let prev = t;
                t = t.max(base + Duration::from_nanos(m.head_time_ns.saturating_sub(t0)));
                // The frames of a gap in head time, for at most MAX_GAP_FILL of it (a corrupt
                // timestamp or a jumped head clock would otherwise mean ticking through days
                // of 10 ms cycles); beyond it the schedule restarts at `t`, as live after a
                // stall.
                let fill_until = t.min(prev + MAX_GAP_FILL);
                while let Some(d) = core.next_deadline().filter(|d| *d < fill_until) {
                    core.tick(d)?;
                }
                core.on_rebased(&m, t);
                core.tick(t)?;
            }
            Err(e) => core.on_malformed(&e, t),
        }
    }
    core.output.flush(t)?;
    Ok((core.summary(), core, t))
}

#[cfg(test)]
mod tests {
    use super::RunSummary;

    /// Every counter is in the summary line, the rejected senders included (`tldv run`'s
    /// "done:" line had no rejected count although the bus showed 421).
    #[test]
    fn the_summary_line_has_every_counter() {
        let s = RunSummary {
            measurements: 1,
            malformed: 2,
            frames_sent: 3,
            frames_dropped: 4,
            sequence_gaps: 5,
            rejected: 421,
            input_overruns: 7,
            held_back: 2,
        };
        assert_eq!(
            s.to_string(),
            "1 measurements, 3 frames sent, 4 dropped, 2 malformed, 5 sequence gaps, \
             421 rejected senders, 7 input overruns, 2 held back (head clock)"
        );
    }
}
