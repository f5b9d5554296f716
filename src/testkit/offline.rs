//! The gateway run offline into memory: records in, the frames it sent (with their times)
//! out, for the tests and benches that compare what reaches the bus with a simulation's truth.

use crate::app::assemble::{run_offline, AssembleError};
use crate::app::config::Config;
use crate::bus::memory::MemorySink;
use crate::bus::queue::Output;
use crate::bus::Timestamp;
use crate::codec::CanFrame;
use crate::gateway::core::RunSummary;
use std::time::Duration;

/// Runs `records` through the gateway `config` builds, offline on the head clock, into a
/// [`MemorySink`] behind an output queue of `queue_len` frames (retry 200 ms); returns the
/// run's summary and every frame sent, with its time.
pub fn run_to_memory(
    config: &Config,
    records: &[Vec<u8>],
    queue_len: usize,
) -> Result<(RunSummary, Vec<(Timestamp, CanFrame)>), AssembleError> {
    let sink = MemorySink::new();
    let output = Output::new(
        Box::new(sink.clone()),
        None,
        queue_len,
        Duration::from_millis(200),
    );
    let summary = run_offline(config, records, output)?;
    Ok((summary, sink.frames()))
}
