//! Per-head bookkeeping for the bus: whether a head's measurements are being accepted
//! ([`HeadStatus`]) and its counters ([`HeadCounters`]); the same record for the vehicle's
//! yaw-rate sensor ([`YawSensor`]).

/// The state of one head at an instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadStatus {
    /// A measurement was accepted within `stale_ms` and the head is not disagreeing.
    Ok,
    /// No measurement accepted within `stale_ms` (or none ever), and not disagreeing.
    Stale,
    /// The last `disagree_after` (or more) measurements were all rejected by the gate: the
    /// head contradicts the rigid-body solution of the others.
    Disagreeing,
}

/// Counters of one head since the filter was built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HeadCounters {
    /// Measurements folded into the state.
    pub accepted: u64,
    /// Measurements rejected by the innovation gate.
    pub rejected: u64,
    /// Rejections since the last accepted measurement.
    pub consecutive_rejected: u32,
    /// Times the head became disagreeing (a head let back in once the others' prediction
    /// has widened is `Ok` again; this keeps the record).
    pub flagged: u32,
    /// Measurements refused as input errors (non-finite value, covariance not symmetric
    /// positive definite).
    pub invalid: u64,
    /// Measurements refused as older than the state.
    pub out_of_order: u64,
}

/// What the bus needs of one head at an instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeadReport {
    /// Its state.
    pub status: HeadStatus,
    /// Its counters.
    pub counters: HeadCounters,
    /// Time (ns) of its last accepted measurement.
    pub last_accepted_ns: Option<u64>,
}

/// One head's lever arm and record.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct HeadTrack {
    pub(crate) counters: HeadCounters,
    pub(crate) last_accepted_ns: Option<u64>,
}

impl HeadTrack {
    /// The head's state at `t_ns`.
    pub(crate) fn status(&self, t_ns: u64, stale_ns: u64, disagree_after: u32) -> HeadStatus {
        if self.counters.consecutive_rejected >= disagree_after {
            HeadStatus::Disagreeing
        } else if self
            .last_accepted_ns
            .is_some_and(|t| t_ns.saturating_sub(t) <= stale_ns)
        {
            HeadStatus::Ok
        } else {
            HeadStatus::Stale
        }
    }

    pub(crate) fn accept(&mut self, t_ns: u64) {
        self.counters.accepted += 1;
        self.counters.consecutive_rejected = 0;
        self.last_accepted_ns = Some(t_ns);
    }

    pub(crate) fn reject(&mut self, disagree_after: u32) {
        self.counters.rejected += 1;
        self.counters.consecutive_rejected = self.counters.consecutive_rejected.saturating_add(1);
        if self.counters.consecutive_rejected == disagree_after {
            self.counters.flagged = self.counters.flagged.saturating_add(1);
        }
    }

    pub(crate) fn report(&self, t_ns: u64, stale_ns: u64, disagree_after: u32) -> HeadReport {
        HeadReport {
            status: self.status(t_ns, stale_ns, disagree_after),
            counters: self.counters,
            last_accepted_ns: self.last_accepted_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_outlier_is_rejected_k_in_a_row_disagree_and_an_acceptance_clears_it() {
        let mut h = HeadTrack::default();
        assert_eq!(h.status(0, 50, 3), HeadStatus::Stale);
        h.accept(10);
        assert_eq!(h.status(60, 50, 3), HeadStatus::Ok);
        assert_eq!(h.status(61, 50, 3), HeadStatus::Stale);
        h.reject(3);
        assert_eq!(h.status(20, 50, 3), HeadStatus::Ok);
        h.reject(3);
        h.reject(3);
        assert_eq!(h.status(20, 50, 3), HeadStatus::Disagreeing);
        h.accept(30);
        assert_eq!(h.status(30, 50, 3), HeadStatus::Ok);
        assert_eq!(h.counters.rejected, 3);
        assert_eq!(h.counters.accepted, 2);
        assert_eq!(h.counters.flagged, 1);
    }
}

/// The vehicle's yaw-rate sensor's record in the filter (see [`super::yaw_sensor`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct YawSensor {
    pub(crate) track: HeadTrack,
}
