//! The bounded record queue between a network input and the record pipeline (DSP).
//!
//! When the head sends faster than one core can process, records must not pile up without
//! bound (memory) nor be processed ever later (latency), and the kernel's own receive
//! buffer would drop the *newest*. The receiver therefore reads every datagram at once into
//! this queue; when it holds `capacity` records the **oldest** is dropped and counted (the
//! records carry sequence numbers, so the ECU sees each drop in `TLDV_Quality.SequenceGaps`
//! too), so what the pipeline works on is always
//! the freshest data and the delay through the queue is at most `capacity` records.
//!
//! Buffers are recycled: a record's buffer goes back to a free list after processing, so
//! steady state allocates nothing and memory is bounded by `capacity + 1` buffers of at most
//! `input.max_record_bytes`. Thread-safe (mutex + condvar): the receiver is a tokio task,
//! the consumer the pipeline's thread.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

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

#[derive(Debug)]
struct Inner<T> {
    queue: VecDeque<Queued<T>>,
    free: Vec<Vec<u8>>,
    dropped: u64,
    closed: bool,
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
    inner: Mutex<Inner<T>>,
    ready: Condvar,
    capacity: usize,
}

impl<T> RecordQueue<T> {
    /// A queue holding at most `capacity` (≥ 1) records.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        RecordQueue {
            inner: Mutex::new(Inner {
                queue: VecDeque::with_capacity(capacity),
                free: Vec::with_capacity(capacity + 1),
                dropped: 0,
                closed: false,
            }),
            ready: Condvar::new(),
            capacity,
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        // Plain data: still consistent if a holder panicked.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// An empty buffer to receive into (recycled when one is free).
    pub fn buffer(&self) -> Vec<u8> {
        let mut b = self.lock().free.pop().unwrap_or_default();
        b.clear();
        b
    }

    /// Queue a record; when full, the oldest is dropped (counted) and its buffer recycled.
    /// Returns `true` if one was dropped.
    pub fn push(&self, bytes: Vec<u8>, arrived: Instant, tag: T) -> bool {
        let mut g = self.lock();
        let mut dropped = false;
        if g.queue.len() >= self.capacity {
            if let Some(old) = g.queue.pop_front() {
                g.dropped += 1;
                g.free.push(old.bytes);
                dropped = true;
            }
        }
        g.queue.push_back(Queued {
            bytes,
            arrived,
            tag,
        });
        drop(g);
        self.ready.notify_one();
        dropped
    }

    /// The oldest record, waiting at most `timeout`; `None` on timeout or when closed and
    /// empty.
    pub fn pop(&self, timeout: Duration) -> Option<Queued<T>> {
        let g = self.lock();
        let (mut g, _) = self
            .ready
            .wait_timeout_while(g, timeout, |i| i.queue.is_empty() && !i.closed)
            .unwrap_or_else(|e| e.into_inner());
        g.queue.pop_front()
    }

    /// Give a processed record's buffer back for reuse.
    pub fn recycle(&self, bytes: Vec<u8>) {
        let mut g = self.lock();
        if g.free.len() <= self.capacity {
            g.free.push(bytes);
        }
    }

    /// No more records will come: wakes the consumer.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Whether [`RecordQueue::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Counters now.
    pub fn stats(&self) -> QueueStats {
        let g = self.lock();
        QueueStats {
            dropped: g.dropped,
            queued: g.queue.len(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn full_queue_drops_the_oldest_and_counts() {
        let q = RecordQueue::new(3);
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
            let r = q.pop(Duration::ZERO).unwrap();
            assert_eq!((r.bytes[0], r.tag), (want, want));
            q.recycle(r.bytes);
        }
        assert!(q.pop(Duration::ZERO).is_none());
    }

    #[test]
    fn buffers_are_recycled_so_memory_is_bounded() {
        let q = RecordQueue::new(2);
        let t = Instant::now();
        let mut ptrs = std::collections::HashSet::new();
        for i in 0..1000u32 {
            let mut b = q.buffer();
            b.resize(4096, 0);
            ptrs.insert(b.as_ptr() as usize);
            q.push(b, t, i);
            if i % 3 == 0 {
                let r = q.pop(Duration::ZERO).unwrap();
                q.recycle(r.bytes);
            }
        }
        // At most capacity queued + capacity + 1 free buffers ever existed.
        assert!(ptrs.len() <= 5, "{} distinct buffers", ptrs.len());
    }

    #[test]
    fn pop_waits_for_a_push_and_close_wakes_it() {
        let q = Arc::new(RecordQueue::<()>::new(4));
        let q2 = q.clone();
        let h = std::thread::spawn(move || q2.pop(Duration::from_secs(10)).map(|r| r.bytes));
        std::thread::sleep(Duration::from_millis(20));
        q.push(vec![7], Instant::now(), ());
        assert_eq!(h.join().unwrap(), Some(vec![7]));
        let q3 = q.clone();
        let h = std::thread::spawn(move || q3.pop(Duration::from_secs(10)).is_none());
        std::thread::sleep(Duration::from_millis(20));
        q.close();
        assert!(h.join().unwrap());
        assert!(q.is_closed());
    }
}
