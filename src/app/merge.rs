//! [`TimeMerge`]: the records of several heads' pull sources (`[[heads]]` read from files or
//! simulators at the fast pace) taken in the order of their head times.

use std::sync::Arc;

/// An error of one head's source, kept with its causes.
pub type SourceError = Arc<dyn std::error::Error + Send + Sync>;

/// One head's source: `pull(buf)` fills `buf` with its next record, as
/// [`crate::app::assemble::run_offline_from`]'s `next` does.
pub type Pull<'a> = Box<dyn FnMut(&mut Vec<u8>) -> Option<Result<(), SourceError>> + 'a>;

/// K-way merge of the heads' records by the head time in each record's header (the heads
/// are taken to share one clock). One record per head is held, in a buffer per head that is
/// swapped with the caller's: no copy, and no allocation once the buffers have grown. A
/// record whose header cannot be read sorts first: the pipeline then counts it as
/// malformed.
pub struct TimeMerge<'a> {
    pulls: Vec<Pull<'a>>,
    /// Per head: its next record's bytes (valid while `times[i]` is `Some`).
    bufs: Vec<Vec<u8>>,
    /// Per head: the head time of the record held, if one is.
    times: Vec<Option<u64>>,
    ended: Vec<bool>,
}

impl<'a> TimeMerge<'a> {
    /// Merge `pulls` (head `i` is `pulls[i]`).
    pub fn new(pulls: Vec<Pull<'a>>) -> Self {
        let n = pulls.len();
        TimeMerge {
            pulls,
            bufs: vec![Vec::new(); n],
            times: vec![None; n],
            ended: vec![false; n],
        }
    }

    /// The next record of all heads into `buf`, and whose it is; `Some(Err)` for an entry a
    /// source could not read; `None` when every source has ended.
    pub fn next_into(&mut self, buf: &mut Vec<u8>) -> Option<Result<usize, SourceError>> {
        for i in 0..self.pulls.len() {
            if self.times[i].is_some() || self.ended[i] {
                continue;
            }
            match (self.pulls[i])(&mut self.bufs[i]) {
                Some(Ok(())) => {
                    let t = crate::head::protocol::decode(&self.bufs[i])
                        .map(|r| r.header.timestamp_ns)
                        .unwrap_or(0);
                    self.times[i] = Some(t);
                }
                Some(Err(e)) => return Some(Err(e)),
                None => self.ended[i] = true,
            }
        }
        let (i, _) = self
            .times
            .iter()
            .enumerate()
            .filter_map(|(i, t)| t.map(|t| (i, t)))
            .min_by_key(|(_, t)| *t)?;
        self.times[i] = None;
        std::mem::swap(buf, &mut self.bufs[i]);
        Some(Ok(i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(t_ns: u64) -> Vec<u8> {
        let mut m = crate::gateway::tracker::Measurement::empty(3, t_ns, t_ns / 1000);
        m.valid = [true; 8];
        m.doppler_hz = [1e6; 8];
        let mut out = Vec::new();
        crate::gateway::head_frames::doppler_record(&m, &mut out).unwrap();
        out
    }

    #[test]
    fn records_come_in_head_time_order_with_their_head() {
        let a = vec![0u64, 2000, 4000];
        let b = vec![1000u64, 1500, 5000];
        let mut ia = a.clone().into_iter();
        let mut ib = b.clone().into_iter();
        let pulls: Vec<Pull> = vec![
            Box::new(move |buf| {
                ia.next().map(|t| {
                    *buf = record(t);
                    Ok(())
                })
            }),
            Box::new(move |buf| {
                ib.next().map(|t| {
                    *buf = record(t);
                    Ok(())
                })
            }),
        ];
        let mut m = TimeMerge::new(pulls);
        let mut buf = Vec::new();
        let mut got = Vec::new();
        while let Some(r) = m.next_into(&mut buf) {
            let head = r.unwrap();
            let t = crate::head::protocol::decode(&buf)
                .unwrap()
                .header
                .timestamp_ns;
            got.push((head, t));
        }
        assert_eq!(
            got,
            vec![
                (0, 0),
                (1, 1000),
                (1, 1500),
                (0, 2000),
                (0, 4000),
                (1, 5000)
            ]
        );
    }
}
