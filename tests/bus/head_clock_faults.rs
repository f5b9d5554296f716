//! Faults of the head's clock, through the whole gateway on the head's clock
//! (`tldv-replay offline`): a record a minute ahead, a clock that jumps and stays, a head
//! reboot (clock and sequence restart at 0), a stalled clock. The drive keeps its frames,
//! the velocities are valid again right after the fault and never valid-and-wrong, and
//! `TLDV_Quality` page 6 counts each fault once.

use crate::common::{read_frames, signal_value};
use std::path::Path;
use tldv::codec::Database;
use tldv::head::protocol::record::crc32;
use tldv::head::protocol::recording::{FileInfo, RecordingWriter};
use tldv::sim::{truth::Truth, Scenario, Simulator};

const MS: u64 = 1_000_000;

/// One record: sequence number, head time, the record's bytes.
type Record = (u64, u64, Vec<u8>);

/// 3 s of the straight scenario (5 → 25 m/s), the head sending Doppler records at 1 kHz
/// (no DSP: fast in a debug build): the records and the truth.
fn drive() -> (Vec<Record>, Vec<Truth>) {
    let text = std::fs::read_to_string(crate::common::repo_path("config/scenarios/straight.toml"))
        .expect("scenario");
    let text = text.replace("output = \"samples\"", "output = \"doppler\"");
    let mut sc = Scenario::from_toml_str(&text, "straight, Doppler").expect("scenario");
    sc.duration_s = 3.0;
    let mut sim = Simulator::new(&sc).expect("simulator");
    let (mut recs, mut truth) = (Vec::new(), Vec::new());
    let mut buf = Vec::new();
    while let Some(t) = sim.next_record(&mut buf).expect("record") {
        let seq = u64::from_le_bytes(buf[16..24].try_into().expect("8 bytes"));
        let ts = u64::from_le_bytes(buf[24..32].try_into().expect("8 bytes"));
        recs.push((seq, ts, buf.clone()));
        truth.push(t);
    }
    (recs, truth)
}

/// Writes the records with `edit(k, seq, t) -> (seq, t)` applied (CRC fixed) as a
/// recording, runs it offline and returns the frames (time since the first, frame).
fn run_faulty(
    dir: &Path,
    recs: &[Record],
    edit: impl Fn(usize, u64, u64) -> (u64, u64),
) -> Vec<(f64, tldv::codec::CanFrame)> {
    let rec = dir.join("faulty.tldvrec");
    let mut w = RecordingWriter::new(
        std::fs::File::create(&rec).expect("create"),
        &FileInfo::default(),
    )
    .expect("writer");
    for (k, (seq, t, bytes)) in recs.iter().enumerate() {
        let (s, tt) = edit(k, *seq, *t);
        let mut b = bytes.clone();
        b[16..24].copy_from_slice(&s.to_le_bytes());
        b[24..32].copy_from_slice(&tt.to_le_bytes());
        let end = b.len() - 4;
        let crc = crc32(&b[..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
        w.write(k as u64 * MS, &b).expect("write");
    }
    w.finish().expect("finish");
    let log = dir.join("faulty.log");
    let cfg = tldv::app::config::Config::embedded_default().expect("config");
    tldv::tools::replay::replay_offline(
        &rec,
        cfg,
        log.to_str().expect("path"),
        &indicatif::ProgressBar::hidden(),
    )
    .expect("offline replay");
    read_frames(&log)
}

/// What the bus says about one faulty drive.
struct Seen {
    velocity_frames: usize,
    /// Valid velocity frames from 0.5 s after the last bad record to the end / all there.
    valid_after: (usize, usize),
    /// Page 6 counters of the last TLDV_Quality frame: ahead, back, reboots, stalls.
    counts: [f64; 4],
}

fn look(frames: &[(f64, tldv::codec::CanFrame)], truth: &[Truth], last_bad_s: f64) -> Seen {
    let db = Database::from_dbc_str(tldv::signals::DEFAULT_DBC).expect("DBC");
    let t0 = truth[0].t_s;
    let mut seen = Seen {
        velocity_frames: 0,
        valid_after: (0, 0),
        counts: [f64::NAN; 4],
    };
    for (t, f) in frames {
        if let Some(page_6) = signal_value(&db, f, "HeadReboots") {
            seen.counts = [
                signal_value(&db, f, "ClockJumpsAhead").unwrap_or(f64::NAN),
                signal_value(&db, f, "ClockJumpsBack").unwrap_or(f64::NAN),
                page_6,
                signal_value(&db, f, "ClockStalls").unwrap_or(f64::NAN),
            ];
        }
        let Some(valid) = signal_value(&db, f, "VxValid") else {
            continue;
        };
        seen.velocity_frames += 1;
        let after = *t >= last_bad_s + 0.5;
        if after {
            seen.valid_after.1 += 1;
        }
        if valid != 1.0 {
            continue;
        }
        if after {
            seen.valid_after.0 += 1;
        }
        // Never valid-and-wrong: the frame's time on the log is head time since the first
        // record (offline), and the head time the gateway kept is the true one through every
        // fault here. 0.05 m/s: speckle broadening (0.7 % of ≈ 4–13 MHz) dominates the error
        // of a Doppler record; plus the DBC's 0.01 m/s step; the ramp (5 m/s² × 10 ms of
        // prediction) adds at most 0.05 m/s more: 0.1 m/s in all.
        let vx = signal_value(&db, f, "Vx").expect("Vx");
        let head_t = t0 + t;
        let newest = truth
            .iter()
            .rev()
            .find(|r| r.t_s <= head_t + 1e-6)
            .expect("a record before the frame");
        assert!(
            (vx - newest.v_mps[0]).abs() < 0.1,
            "Vx {vx} at {t:.3} s, truth {}",
            newest.v_mps[0]
        );
    }
    seen
}

/// A 3 s drive's velocity frames all there, and valid again after the last bad record.
fn check_recovered(name: &str, seen: &Seen) {
    // 3 s of head time at the 10 ms cycle (± one at either end).
    assert!(
        (299..=301).contains(&seen.velocity_frames),
        "{name}: {} velocity frames",
        seen.velocity_frames
    );
    let (valid, all) = seen.valid_after;
    // ≥ 90 % valid again within 0.5 s of the last bad record (the bar); the
    // scenario's own beam dropouts (0.5/s per beam, 5 ms) cost a few frames.
    assert!(
        all > 0 && valid * 10 >= all * 9,
        "{name}: {valid} of {all} valid"
    );
}

fn check(name: &str, seen: &Seen, counts: [f64; 4]) {
    check_recovered(name, seen);
    assert_eq!(seen.counts, counts, "{name}: page 6 counters");
}

#[test]
fn head_clock_faults_are_survived_and_counted_on_the_bus() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (recs, truth) = drive();

    // One record a minute ahead at 1 s (offline: 10 s of gap fill, then no frames).
    let frames = run_faulty(dir.path(), &recs, |k, s, t| {
        (s, if k == 1000 { t + 60_000 * MS } else { t })
    });
    check(
        "one record +60 s",
        &look(&frames, &truth, 1.0),
        [1.0, 0.0, 0.0, 0.0],
    );

    // The clock jumps a day ahead at 1 s and stays there.
    let frames = run_faulty(dir.path(), &recs, |k, s, t| {
        (s, if k >= 1000 { t + 86_400_000 * MS } else { t })
    });
    check(
        "clock +1 day",
        &look(&frames, &truth, 1.0),
        [1.0, 0.0, 0.0, 0.0],
    );

    // The head reboots at 1 s: clock and sequence restart at 0 (nothing was sent after it).
    let frames = run_faulty(dir.path(), &recs, |k, s, t| {
        if k >= 1000 {
            (s - recs[1000].0, t - recs[1000].1)
        } else {
            (s, t)
        }
    });
    check("reboot", &look(&frames, &truth, 1.0), [0.0, 0.0, 1.0, 0.0]);

    // The clock stalls for 0.2 s at 1 s, then resumes where it stopped.
    let stall_at = recs[1000].1;
    let frames = run_faulty(dir.path(), &recs, |k, s, t| match k {
        1000..1200 => (s, stall_at),
        1200.. => (s, t - 199 * MS),
        _ => (s, t),
    });
    check("stall", &look(&frames, &truth, 1.2), [0.0, 0.0, 0.0, 1.0]);
}

/// Fault drives not seen before (the bar): 16 drives, each with one to three
/// faults at random records — jumps of ±1 ms … ±2 days that stay, one to three glitched
/// records, stalls of 10 … 200 records (resuming where the clock stopped or where it should
/// be), reboots — from a fixed seed. Every drive keeps its 300 velocity frames, ≥ 90 % are
/// valid from 0.5 s after the last bad record, and none valid is off the truth.
#[test]
fn random_fault_drives_keep_valid_and_right_velocities() {
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().expect("tempdir");
    let (recs, truth) = drive();
    let period = recs[1].1 - recs[0].1;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(25);
    for drive_no in 0..16 {
        let mut seq: Vec<i128> = recs.iter().map(|r| i128::from(r.0)).collect();
        let mut t: Vec<i128> = recs.iter().map(|r| i128::from(r.1)).collect();
        let mut at: Vec<usize> = (0..rng.random_range(1..=3))
            .map(|_| rng.random_range(300..2300))
            .collect();
        at.sort_unstable();
        let mut last_bad = 0;
        let mut what = Vec::new();
        for k in at {
            // ±1 ms … ±2 days, log-uniform.
            let jump = |rng: &mut rand_chacha::ChaCha8Rng| -> i128 {
                let ms = 10f64.powf(rng.random_range(0.0..8.24));
                let sign = if rng.random_bool(0.5) { 1 } else { -1 };
                sign * (ms * 1e6) as i128
            };
            match rng.random_range(0..4) {
                0 => {
                    let (n, j) = (rng.random_range(1..=3), jump(&mut rng));
                    for x in &mut t[k..k + n] {
                        *x = (*x + j).max(0);
                    }
                    last_bad = last_bad.max(k + n - 1);
                    what.push(format!("{n} glitched by {j} ns at {k}"));
                }
                1 => {
                    let j = jump(&mut rng).max(10_000 * i128::from(MS) - t[k]);
                    for x in &mut t[k..] {
                        *x += j;
                    }
                    last_bad = last_bad.max(k);
                    what.push(format!("jump {j} ns at {k}"));
                }
                2 => {
                    let n = rng.random_range(10..=200);
                    let where_stopped = rng.random_bool(0.5);
                    let t_stop = t[k];
                    for x in &mut t[k..k + n] {
                        *x = t_stop;
                    }
                    if where_stopped {
                        for x in &mut t[k + n..] {
                            *x -= (n as i128 - 1) * i128::from(period);
                        }
                    }
                    last_bad = last_bad.max(k + n);
                    what.push(format!("stall of {n} at {k} ({where_stopped})"));
                }
                _ => {
                    let (s0, t0) = (seq[k], t[k]);
                    for i in k..seq.len() {
                        seq[i] -= s0;
                        t[i] -= t0;
                    }
                    last_bad = last_bad.max(k);
                    what.push(format!("reboot at {k}"));
                }
            }
        }
        let frames = run_faulty(dir.path(), &recs, |k, _, _| {
            (
                u64::try_from(seq[k]).unwrap_or(0),
                u64::try_from(t[k]).unwrap_or(0),
            )
        });
        let last_bad_s = truth[last_bad].t_s - truth[0].t_s;
        let seen = look(&frames, &truth, last_bad_s);
        let name = format!("drive {drive_no}: {}", what.join(", "));
        check_recovered(&name, &seen);
    }
}
