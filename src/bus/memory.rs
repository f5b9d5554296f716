//! An in-memory [`FrameSink`] for tests: clones share one store, so a test keeps a handle
//! while the service owns the sink. Optionally bounded to exercise the would-block path.

use super::{BusError, FrameSink, Timestamp};
use crate::codec::CanFrame;
use std::sync::{Arc, Mutex, MutexGuard};

#[derive(Debug, Default)]
struct Inner {
    frames: Vec<(Timestamp, CanFrame)>,
    capacity: Option<usize>,
    rejected: u64,
}

/// Shared in-memory frame store.
#[derive(Debug, Clone, Default)]
pub struct MemorySink {
    inner: Arc<Mutex<Inner>>,
}

impl MemorySink {
    /// Unbounded.
    pub fn new() -> Self {
        Self::default()
    }

    /// Holds at most `capacity` frames until [`MemorySink::take`]; beyond that `send`
    /// returns [`BusError::WouldBlock`].
    pub fn bounded(capacity: usize) -> Self {
        let s = Self::default();
        s.lock().capacity = Some(capacity);
        s
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves plain data behind: still usable.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A copy of the frames held.
    pub fn frames(&self) -> Vec<(Timestamp, CanFrame)> {
        self.lock().frames.clone()
    }

    /// Remove and return the frames held.
    pub fn take(&self) -> Vec<(Timestamp, CanFrame)> {
        std::mem::take(&mut self.lock().frames)
    }

    /// How many sends were refused as would-block.
    pub fn rejected(&self) -> u64 {
        self.lock().rejected
    }
}

impl FrameSink for MemorySink {
    fn send(&mut self, frame: &CanFrame, at: Timestamp) -> Result<(), BusError> {
        let mut g = self.lock();
        if g.capacity.is_some_and(|c| g.frames.len() >= c) {
            g.rejected += 1;
            return Err(BusError::WouldBlock);
        }
        g.frames.push((at, *frame));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::make_id;

    #[test]
    fn bounded_sink_would_block_then_recovers() {
        let f = CanFrame::new_data(make_id(1, false).unwrap(), &[1]).unwrap();
        let mut s = MemorySink::bounded(1);
        let handle = s.clone();
        s.send(&f, Timestamp::default()).unwrap();
        assert!(matches!(
            s.send(&f, Timestamp::default()),
            Err(BusError::WouldBlock)
        ));
        assert_eq!(handle.rejected(), 1);
        assert_eq!(handle.take().len(), 1);
        s.send(&f, Timestamp::default()).unwrap();
        assert_eq!(handle.frames().len(), 1);
    }
}
