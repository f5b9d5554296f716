//! The bounded record queue between a network input and the record pipeline (DSP).
//!
//! When the head sends faster than one core can process, records must not pile up without
//! bound (memory) nor be processed ever later (latency), and the kernel's own receive
//! buffer would drop the *newest*. The receiver therefore reads every datagram at once into
//! this queue; when it holds `capacity` records the **oldest** is dropped and counted (the
//! records carry sequence numbers, so the ECU sees each drop in `TLDV_Quality.SequenceGaps`
//! too), so what the pipeline works on is always the freshest data and the delay through
//! the queue is at most `capacity` records.
//!
//! Buffers are recycled: a record's buffer goes back to a free list after processing, so
//! steady state allocates nothing and memory is bounded by `capacity + 1` buffers of at most
//! `input.max_record_bytes`. One owner: the UDP input task fills it and processes from it,
//! so there is no lock and no cross-thread wake-up.

use std::collections::VecDeque;
use std::time::Instant;

/// One queued record: its bytes, when it arrived, and the sender's tag (e.g. its address).
#[derive(Debug)]
pub struct Queued<T> {
    /// The record bytes (a recycled buffer).
    pub bytes: Vec<u8>,
    /// Arrival time.
    pub arrived: Instant,
    /// Caller data travelling with the record.
    pub tag: T,
}

/// Queue counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueStats {
    /// Records dropped because the queue was full (oldest first).
    pub dropped: u64,
    /// Records waiting now.
    pub queued: usize,
}

/// A bounded, drop-oldest queue of records with buffer recycling.
#[derive(Debug)]
pub struct RecordQueue<T> {
    queue: VecDeque<Queued<T>>,
    free: Vec<Vec<u8>>,
    dropped: u64,
    capacity: usize,
}

impl<T> RecordQueue<T> {
    /// A queue holding at most `capacity` (≥ 1) records.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        RecordQueue {
            queue: VecDeque::with_capacity(capacity),
            free: Vec::with_capacity(capacity + 1),
            dropped: 0,
            capacity,
        }
    }

    /// An empty buffer to receive into (recycled when one is free).
    pub fn buffer(&mut self) -> Vec<u8> {
        let mut b = self.free.pop().unwrap_or_default();
        b.clear();
        b
    }

    /// Queue a record; when full, the oldest is dropped (counted) and its buffer recycled.
    /// Returns `true` if one was dropped.
    pub fn push(&mut self, bytes: Vec<u8>, arrived: Instant, tag: T) -> bool {
        let mut dropped = false;
        if self.queue.len() >= self.capacity {
            if let Some(old) = self.queue.pop_front() {
                self.dropped += 1;
                self.free.push(old.bytes);
                dropped = true;
            }
        }
        self.queue.push_back(Queued {
            bytes,
            arrived,
            tag,
        });
        dropped
    }

    /// The oldest record, if any.
    pub(crate) fn pop(&mut self) -> Option<Queued<T>> {
        self.queue.pop_front()
    }

    /// Give a processed record's buffer back for reuse.
    pub(crate) fn recycle(&mut self, bytes: Vec<u8>) {
        if self.free.len() <= self.capacity {
            self.free.push(bytes);
        }
    }

    /// Counters now.
    pub fn stats(&self) -> QueueStats {
        QueueStats {
            dropped: self.dropped,
            queued: self.queue.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_queue_drops_the_oldest_and_counts() {
        let mut q = RecordQueue::new(3);
        let t = Instant::now();
        for i in 0..5u8 {
            let mut b = q.buffer();
            b.push(i);
            q.push(b, t, i);
        }
        assert_eq!(
            q.stats(),
            QueueStats {
                dropped: 2,
                queued: 3
            }
        );
        // The freshest three remain, in order.
        for want in 2..5u8 {
            let r = q.pop().unwrap();
            assert_eq!((r.bytes[0], r.tag), (want, want));
            q.recycle(r.bytes);
        }
        assert!(q.pop().is_none());
    }

    #[test]
    fn buffers_are_recycled_so_memory_is_bounded() {
        let mut q = RecordQueue::new(2);
        let t = Instant::now();
        let mut ptrs = std::collections::HashSet::new();
        for i in 0..1000u32 {
            let mut b = q.buffer();
            b.resize(4096, 0);
            ptrs.insert(b.as_ptr() as usize);
            q.push(b, t, i);
            if i % 3 == 0 {
                let r = q.pop().unwrap();
                q.recycle(r.bytes);
            }
        }
        // At most capacity queued + capacity + 1 free buffers ever existed.
        assert!(ptrs.len() <= 5, "{} distinct buffers", ptrs.len());
    }
}
