//! `tldv simulate` with a `[[heads]]` scenario: every head on one body, on one clock.
//!
//! ```text
//! tldv simulate --scenario config/scenarios/two_heads.toml --out run.tldvrec
//! tldv simulate --scenario config/scenarios/two_heads.toml \
//!     --udp front=127.0.0.1:5700 --udp rear=127.0.0.1:5701
//! ```
//!
//! `--out P.tldvrec` (or `--out P`) writes, per head, `P.<name>.tldvrec` and its truth
//! `P.<name>.tldvrec.truth.csv`, and the body's truth `P.body.csv` (one row per block of body
//! time, see `crate::sim::truth`). `--udp NAME=HOST:PORT` sends head NAME's records to its
//! own address; every head needs one. All heads are paced on one clock: the records go out
//! in the order of their body time (a tie in head order), each due at its body time after
//! the start. A recording's receive time is the block's end in body time (the receiver's
//! clock, shared by the heads); its records' timestamps read the head's own clock (body
//! time + `clock_offset_s`). `--vehicle-log` writes the body's vehicle bus, as for one head.
//! `--count N` stops after N blocks of body time (a head in a cut sends fewer records).
//! `--framed`, `--csv` and `--truth` are single-head outputs and refused here.

use super::{create, recording_writer, udp_socket, write_vehicle_log, Args, Pace};
use crate::head::protocol::recording::RecordingWriter;
use crate::sim::{truth, Scenario, Simulator};
use anyhow::{bail, Context};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One head's simulator and outputs.
struct Head {
    name: String,
    sim: Simulator,
    rec: Option<RecordingWriter<BufWriter<File>>>,
    truth: Option<BufWriter<File>>,
    udp: Option<UdpSocket>,
    /// Its next record (truth, bytes), `None` when it is over.
    next: Option<(truth::Truth, Vec<u8>)>,
    sent: u64,
}

impl Head {
    /// Pulls the head's next record into `next`.
    fn advance(&mut self) -> anyhow::Result<()> {
        let mut buf = self.next.take().map(|(_, b)| b).unwrap_or_default();
        self.next = self.sim.next_record(&mut buf)?.map(|t| (t, buf));
        Ok(())
    }
}

/// `P` of `--out P.tldvrec` (a trailing `.tldvrec` dropped) with `suffix` appended.
fn out_path(out: &Path, suffix: &str) -> PathBuf {
    let s = out.as_os_str().to_string_lossy();
    let stem = s.strip_suffix(".tldvrec").unwrap_or(&s);
    PathBuf::from(format!("{stem}{suffix}"))
}

/// The `--udp NAME=ADDR` flags as one address per head, in head order (all `None` without
/// `--udp`).
fn udp_per_head(args: &Args, names: &[String]) -> anyhow::Result<Vec<Option<String>>> {
    let list = names.join(", ");
    let mut out: Vec<Option<String>> = vec![None; names.len()];
    for a in &args.udp {
        let Some((name, addr)) = a.split_once('=') else {
            bail!(
                "--udp {a}: the scenario has [[heads]] ({list}); give --udp NAME=HOST:PORT for \
                 each head"
            );
        };
        let Some(i) = names.iter().position(|n| n == name) else {
            bail!("--udp {a}: no head named {name:?}; the heads are: {list}");
        };
        if out[i].is_some() {
            bail!("--udp {a}: head {name:?} is given an address twice");
        }
        out[i] = Some(addr.to_string());
    }
    if !args.udp.is_empty() {
        let missing: Vec<&str> = names
            .iter()
            .zip(&out)
            .filter(|(_, a)| a.is_none())
            .map(|(n, _)| n.as_str())
            .collect();
        if !missing.is_empty() {
            bail!(
                "--udp: every head needs an address; none for {} (give --udp NAME=HOST:PORT)",
                missing.join(", ")
            );
        }
    }
    Ok(out)
}

/// Builds the heads: each its own scenario, simulator and outputs.
fn open_heads(args: &Args, scenario: &Scenario) -> anyhow::Result<Vec<Head>> {
    let names = scenario.head_names();
    let udp = udp_per_head(args, &names)?;
    let file = args.scenario.display().to_string();
    let mut heads = Vec::with_capacity(names.len());
    for (name, addr) in names.into_iter().zip(udp) {
        let hs = scenario
            .for_head(&name)
            .with_context(|| format!("with the command-line overrides applied to {file}"))?;
        let mut sim = Simulator::new(&hs)?;
        if let Some(c) = args.count {
            sim.limit_blocks(c);
        }
        let (rec, truth) = match &args.out {
            Some(out) => {
                let rec_path = out_path(out, &format!(".{name}.tldvrec"));
                let rec = recording_writer(&rec_path, &format!("{file} head {name}"), &hs)?;
                let truth_path = out_path(out, &format!(".{name}.tldvrec.truth.csv"));
                let mut w = create(&truth_path)?;
                truth::write_header_with(&mut w, sim.beam_count(), true)?;
                (Some(rec), Some(w))
            }
            None => (None, None),
        };
        let udp = addr.as_deref().map(udp_socket).transpose()?;
        let mut head = Head {
            name,
            sim,
            rec,
            truth,
            udp,
            next: None,
            sent: 0,
        };
        head.advance()?;
        heads.push(head);
    }
    Ok(heads)
}

/// Runs a multi-head scenario (`scenario` has `[[heads]]`, the overrides applied).
pub(super) fn run(args: &Args, scenario: &Scenario) -> anyhow::Result<()> {
    let names = scenario.head_names().join(", ");
    for (flag, given) in [
        ("--framed", args.framed.is_some()),
        ("--csv", args.csv.is_some()),
        ("--truth", args.truth.is_some()),
    ] {
        if given {
            bail!(
                "{flag} writes one head's stream; {} has [[heads]] ({names}): use --out P \
                 (P.<head>.tldvrec with its truth, and P.body.csv) or --udp NAME=ADDR",
                args.scenario.display()
            );
        }
    }
    let mut heads = open_heads(args, scenario)?;
    let blocks = heads.iter().map(|h| h.sim.block_count()).max().unwrap_or(0);
    if let Some(p) = &args.vehicle_log {
        write_vehicle_log(scenario, blocks as f64 / scenario.block_rate_hz, p)?;
    }
    let body_path = args.out.as_ref().map(|o| out_path(o, ".body.csv"));
    if let Some(p) = &body_path {
        let mut w = create(p)?;
        truth::write_body(&mut w, scenario, blocks)?;
        w.flush()
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let block_ns = f64::from(scenario.n) / scenario.fs_hz * 1e9;
    let start = Instant::now();
    let period = Duration::from_secs_f64(1.0 / scenario.block_rate_hz);
    let mut pace = Pace {
        start,
        period,
        late: 0,
    };
    let mut total = 0u64;
    // The head whose next record is earliest in body time (the first such on a tie).
    while let Some(i) = heads
        .iter()
        .enumerate()
        .filter_map(|(i, h)| h.next.as_ref().map(|(t, _)| (i, t.t_s)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
    {
        let h = &mut heads[i];
        if let Some((t, buf)) = &h.next {
            if let Some(w) = h.rec.as_mut() {
                w.write((t.t_s * 1e9 + block_ns).round() as u64, buf)?;
            }
            if let Some(w) = h.truth.as_mut() {
                truth::write_row(w, t)?;
            }
            if let Some(s) = &h.udp {
                pace.send(s, Duration::from_secs_f64(t.t_s), buf)?;
            }
        }
        h.sent += 1;
        total += 1;
        h.advance()?;
    }
    for h in heads.iter_mut() {
        if let Some(w) = h.rec.take() {
            w.finish()?;
        }
        if let Some(mut w) = h.truth.take() {
            w.flush()?;
        }
    }
    if pace.late > 0 {
        eprintln!(
            "warning: {} of {total} datagrams left more than one block period late: the \
             simulator cannot keep up with the block rate of {} heads (try a release build, \
             or lower n or block_rate_hz)",
            pace.late,
            heads.len()
        );
    }
    let per_head: Vec<String> = heads
        .iter()
        .map(|h| format!("{} {}", h.name, h.sent))
        .collect();
    eprintln!(
        "simulated {total} records of {} heads ({}; {:.3} s of body time) in {:.3} s{}",
        heads.len(),
        per_head.join(", "),
        blocks as f64 / scenario.block_rate_hz,
        start.elapsed().as_secs_f64(),
        body_path
            .map(|p| format!("; body truth in {}", p.display()))
            .unwrap_or_default()
    );
    Ok(())
}
