//! Integration tests on real SocketCAN `vcan` interfaces (`test = false` in Cargo.toml: built by
//! `cargo test --test vcan`, run by tools/test on the host or in tools/vcan-vm).
//!
//! They need `vcan0` and `vcan1` up and root (for `ip link` / `tc`). `tools/test` runs them
//! with `--test-threads=1`, directly when the host kernel has vcan, otherwise inside the QEMU
//! guest of `tools/vcan-vm`. They never skip: a missing interface fails every test.
//!
//! Facts these tests pin down about vcan (kernel 6.1, Debian's stock build):
//! * a write while the link is down fails with `ENETDOWN`; once it is up again the very next
//!   write goes through, and a socket that was open across the down/up keeps working;
//! * vcan has no TX queue (`qdisc noqueue`, `txqueuelen 0`): a flood never fails a write;
//!   `txqueuelen 1` changes nothing, even across a down/up. A full TX queue (`ENOBUFS`, as a real controller gives)
//!   needs a queueing qdisc that holds frames: [`vcan_support::TxQueuePlug`]. Even then local
//!   listeners see every *accepted* frame at write time (vcan `echo=0`: the CAN core echoes
//!   before the qdisc), so the hold is visible only in `tx_packets`.
//!
//! End to end with the gateway (`tldv run`), the simulator (`tldv simulate --udp`), can-utils
//! (`candump`, `cansend`, `canplayer`), cantools and `tldv-replay`: cycle times, E2E and
//! values on an independent capture; CAN input from a head on vcan1 with junk injected; link
//! down and a full TX queue; replays of a gateway log; SIGTERM. Tolerances are set for a TCG
//! guest (≈ 10× slower than the host, with stalls of its own up to ≈ 70 ms, measured with
//! `cangen -g 10` in the same VM) and stated at each assertion.
// Test code: a failed step is a failed test, and the message says which.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod vcan_support;

use std::process::Command;
use std::time::{Duration, Instant};

use socketcan::{CanFrame, EmbeddedFrame, ExtendedId, Socket, SocketOptions};
use vcan_support::*;

/// Generous bound for one frame to come back on vcan: loopback is microseconds on the host,
/// but the TCG guest is ~10x slower and may be descheduled; a lost frame still fails fast.
const RX_TIMEOUT: Duration = Duration::from_secs(2);

/// (a) Frames written with the socketcan crate arrive unchanged on a second socket: standard
/// and extended IDs, every data length 0..=8.
#[test]
fn socketcan_round_trip_on_vcan0() {
    let _s = serial();
    let tx = open(VCAN0);
    let rx = open(VCAN0);
    let sent: Vec<CanFrame> = (0..=8u8)
        .map(|len| {
            let data: Vec<u8> = (0..len)
                .map(|i| i.wrapping_mul(37).wrapping_add(len))
                .collect();
            if len % 2 == 0 {
                frame(0x100 + u16::from(len), &data)
            } else {
                let id = ExtendedId::new(0x1ABC_DE00 + u32::from(len)).unwrap();
                CanFrame::new(id, &data).unwrap()
            }
        })
        .collect();
    for f in &sent {
        tx.write_frame(f).unwrap();
    }
    for f in &sent {
        let got = recv_matching(&rx, RX_TIMEOUT, |_| true)
            .unwrap_or_else(|| panic!("frame {f:?} did not come back within {RX_TIMEOUT:?}"));
        assert_eq!(got.id(), f.id());
        assert_eq!(got.is_extended(), f.is_extended());
        assert_eq!(got.data(), f.data());
    }
}

/// Many round trips, one at a time: none lost, none reordered.
#[test]
fn thousand_round_trips_in_order() {
    let _s = serial();
    let tx = open(VCAN0);
    let rx = open_filtered(VCAN0, 0x200);
    for i in 0..1000u32 {
        tx.write_frame(&frame(0x200, &i.to_le_bytes())).unwrap();
        let got = recv_matching(&rx, RX_TIMEOUT, |_| true)
            .unwrap_or_else(|| panic!("round trip {i} lost"));
        assert_eq!(got.data(), i.to_le_bytes(), "round trip {i}");
    }
}

/// (b) can-utils interop, direction 1: `cansend vcan0 123#DEADBEEF` reaches our socket.
#[test]
fn cansend_frame_reaches_our_socket() {
    let _s = serial();
    let rx = open_filtered(VCAN0, 0x123);
    cansend(VCAN0, "123#DEADBEEF");
    let got = recv_matching(&rx, RX_TIMEOUT, |_| true).expect("cansend's frame never arrived");
    assert_eq!(raw_id(&got), 0x123);
    assert!(!got.is_extended());
    assert_eq!(got.data(), [0xDE, 0xAD, 0xBE, 0xEF]);
}

/// (b) can-utils interop, direction 2: our frames are seen by `candump -L vcan0`, in order,
/// with the log syntax other tools (canplayer, cantools) read.
#[test]
fn our_frames_seen_by_candump() {
    let _s = serial();
    let dump = Candump::start(VCAN0, &[]);
    let tx = open(VCAN0);
    tx.write_frame(&frame(0x321, &[1, 2, 3, 4, 5, 6, 7, 8]))
        .unwrap();
    let ext = CanFrame::new(ExtendedId::new(0x1ABC_DE0F).unwrap(), &[0xCA, 0xFE]).unwrap();
    tx.write_frame(&ext).unwrap();
    tx.write_frame(&frame(0x010, &[])).unwrap();
    // Wait until all three are printed rather than sleeping a fixed time (asserted below).
    wait_until(RX_TIMEOUT, || dump.records_so_far().len() >= 3);
    let recs = dump.stop();
    let lines: Vec<String> = recs
        .iter()
        .map(|r| format!("{} {:X}", r.device, r.frame))
        .collect();
    assert_eq!(
        lines,
        [
            "vcan0 321#0102030405060708",
            "vcan0 1ABCDE0F#CAFE",
            "vcan0 010#"
        ],
        "candump saw {recs:?}"
    );
    assert!(
        recs.windows(2).all(|w| w[0].t_us <= w[1].t_us),
        "timestamps go backwards: {recs:?}"
    );
}

/// (c) Link down: our write fails with ENETDOWN (errno 100), not a silent drop; once the link
/// is up again a write goes through and is received within 1 s, on the same sockets.
#[test]
fn link_down_gives_enetdown_and_up_recovers_within_1s() {
    let _s = serial();
    let tx = open(VCAN0);
    let rx = open_filtered(VCAN0, 0x0D0);
    let probe = frame(0x0D0, &[0xD0]);

    let down = LinkDownGuard::down(VCAN0);
    let err = tx
        .write_frame(&probe)
        .expect_err("a write on a down link must fail");
    assert_eq!(
        err.raw_os_error(),
        Some(libc::ENETDOWN),
        "write on a down link gave {err}"
    );

    // The receiving socket is told too: its next read reports ENETDOWN once (the kernel sets
    // sk_err on NETDEV_DOWN), then it behaves normally again.
    let rerr = rx
        .read_frame_timeout(Duration::from_millis(100))
        .expect_err("no frame expected");
    assert_eq!(
        rerr.raw_os_error(),
        Some(libc::ENETDOWN),
        "read after link down gave {rerr}"
    );

    down.up();
    let t0 = Instant::now();
    let mut attempts = 0;
    let got = loop {
        attempts += 1;
        match tx.write_frame(&probe) {
            Ok(()) => {
                if let Some(f) = recv_matching(&rx, Duration::from_millis(50), |_| true) {
                    break f;
                }
            }
            Err(e) => assert_eq!(e.raw_os_error(), Some(libc::ENETDOWN), "unexpected {e}"),
        }
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "no frame through 1 s after link up"
        );
    };
    assert_eq!(got.data(), [0xD0]);
    // vcan is up as soon as `ip link set up` returns: the first write already works.
    assert_eq!(
        attempts,
        1,
        "writes failed for {:?} after link up",
        t0.elapsed()
    );
}

/// (d, part 1) vcan has no TX queue to fill. It runs the `noqueue` qdisc (`txqueuelen 0`), and
/// keeps it: `ip link set vcan0 txqueuelen 1` changes nothing, not even after a down/up (a
/// no-queue device: observed on 6.1, the kernel never gives it pfifo_fast). A flood of 10 000 frames
/// from a blocking socket never fails a write (no ENOBUFS, no EAGAIN): every frame is "sent"
/// inside `write()`. A slow reader loses frames at its own receive buffer instead, invisible
/// to the writer. To see a full queue, use [`TxQueuePlug`] (part 2).
#[test]
fn vcan_tx_queue_never_fills() {
    let _s = serial();
    let flood = |what: &str| {
        let tx = open(VCAN0);
        let failures: Vec<String> = (0..10_000u32)
            .filter_map(|i| tx.write_frame(&frame(0x0F1, &i.to_le_bytes())).err())
            .map(|e| e.to_string())
            .collect();
        assert!(
            failures.is_empty(),
            "{what}: {} writes failed, first: {}",
            failures.len(),
            failures[0]
        );
    };
    let qdisc = || tc(&["qdisc", "show", "dev", VCAN0]);
    assert!(
        qdisc().contains("noqueue"),
        "vcan0 should start with noqueue, has: {}",
        qdisc()
    );
    let before = std::fs::read_to_string("/sys/class/net/vcan0/tx_queue_len").unwrap();
    let before = before.trim().to_owned();
    let _restore = OnDrop::new(|| {
        ip(&["link", "set", VCAN0, "txqueuelen", &before]);
        drop(LinkDownGuard::down(VCAN0)); // as the test left it: after a down/up
    });

    ip(&["link", "set", VCAN0, "txqueuelen", "1"]);
    assert!(
        qdisc().contains("noqueue"),
        "txqueuelen alone changed the qdisc: {}",
        qdisc()
    );
    flood("noqueue, txqueuelen 1");

    drop(LinkDownGuard::down(VCAN0));
    assert!(
        qdisc().contains("noqueue"),
        "vcan0 got a queue after down/up: {}",
        qdisc()
    );
    flood("noqueue, txqueuelen 1, after down/up");
}

/// (d, part 2) A TX queue that really fills (plug qdisc holding 8 frames, like a controller
/// whose bus is blocked): writes 1..=8 succeed, the 9th fails *immediately* with ENOBUFS
/// (errno 105) even on a blocking socket — no stall. Once the queue drains, the 8 held frames
/// are transmitted (tx_packets +8) and writes work again.
///
/// vcan quirk this pins down: with vcan's default `echo=0` the CAN core loops a frame back to
/// local sockets at `write()` time, *before* the qdisc, so listeners on vcan0 see the 8
/// accepted frames at once (and never the refused ones); the hold shows only in the
/// interface's TX counter. (A real controller echoes on TX completion instead.)
#[test]
fn full_tx_queue_gives_enobufs_without_blocking() {
    let _s = serial();
    const HELD: usize = 8;
    let tx = open(VCAN0);
    let rx = open_filtered(VCAN0, 0x0F2);
    let tx_packets = || -> u64 {
        let s = std::fs::read_to_string("/sys/class/net/vcan0/statistics/tx_packets").unwrap();
        s.trim().parse().unwrap()
    };
    let plug = TxQueuePlug::hold(VCAN0, HELD);
    let tx_before = tx_packets();
    let mut results = Vec::new();
    for i in 0..(HELD as u8 + 4) {
        let t0 = Instant::now();
        let r = tx.write_frame(&frame(0x0F2, &[i]));
        // 500 ms: a write that waited for queue space would hang forever here (the plug never
        // opens by itself); anything under that is "returned at once", with room for a loaded
        // TCG guest to be descheduled.
        assert!(
            t0.elapsed() < Duration::from_millis(500),
            "write {i} blocked"
        );
        results.push(r.map_err(|e| e.raw_os_error()));
    }
    let expected: Vec<Result<(), Option<i32>>> = (0..HELD + 4)
        .map(|i| {
            if i < HELD {
                Ok(())
            } else {
                Err(Some(libc::ENOBUFS))
            }
        })
        .collect();
    assert_eq!(results, expected);
    let drain = |timeout: Duration| -> Vec<u8> {
        std::iter::from_fn(|| recv_matching(&rx, timeout, |_| true))
            .map(|f| f.data()[0])
            .collect()
    };
    // Local echo already delivered the accepted frames, in order, and only those.
    assert_eq!(drain(RX_TIMEOUT / 4), (0..HELD as u8).collect::<Vec<_>>());
    assert_eq!(tx_packets(), tx_before, "the plug let frames out");

    plug.release();
    wait_until(RX_TIMEOUT, || tx_packets() >= tx_before + HELD as u64);
    assert_eq!(
        tx_packets(),
        tx_before + HELD as u64,
        "held frames transmitted on release"
    );
    assert!(
        drain(Duration::from_millis(100)).is_empty(),
        "release must not echo again"
    );
    drop(plug);
    tx.write_frame(&frame(0x0F2, &[0xFF])).unwrap();
    assert!(recv_matching(&rx, RX_TIMEOUT, |_| true).is_some());
}

/// The sensor-side bus exists and is independent of the output bus: a frame on vcan1 is not
/// seen on vcan0.
#[test]
fn vcan1_is_a_separate_bus() {
    let _s = serial();
    let rx0 = open_filtered(VCAN0, 0x111);
    let rx1 = open_filtered(VCAN1, 0x111);
    cansend(VCAN1, "111#01");
    assert!(
        recv_matching(&rx1, RX_TIMEOUT, |_| true).is_some(),
        "vcan1 frame lost"
    );
    assert!(
        recv_matching(&rx0, Duration::from_millis(100), |_| true).is_none(),
        "leaked to vcan0"
    );
}

/// The binary the end-to-end tests will drive is built and runs in this environment.
#[test]
fn tldv_binary_runs() {
    let _s = serial();
    let out = run(
        Command::new(tldv_bin()).arg("--help"),
        Duration::from_secs(10),
    );
    assert!(
        out.contains("Usage"),
        "unexpected `tldv --help` output:\n{out}"
    );
}

/// canplayer replays a candump log (written by hand here; by the gateway in the e2e tests)
/// onto another interface (`vcan0=vcan1` maps the log's vcan1 to vcan0), in order.
#[test]
fn canplayer_replays_a_candump_log() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sample.log");
    std::fs::write(
        &log,
        "(1765605220.000000) vcan1 333#01\n\
         (1765605220.010000) vcan1 333#0202\n\
         (1765605220.020000) vcan1 1FFFFFFF#030303\n",
    )
    .unwrap();
    let rx = open(VCAN0);
    let (eff, mask) = (libc::CAN_EFF_FLAG, libc::CAN_EFF_MASK);
    let filters = [(0x333, 0x7FF | eff), (0x1FFF_FFFF | eff, mask | eff)];
    rx.set_filters(&filters).unwrap();
    canplayer(&log, &[], &["vcan0=vcan1"], Duration::from_secs(10));
    let got: Vec<(u32, Vec<u8>)> =
        std::iter::from_fn(|| recv_matching(&rx, RX_TIMEOUT / 4, |_| true))
            .map(|f| (raw_id(&f), f.data().to_vec()))
            .collect();
    assert_eq!(
        got,
        [
            (0x333, vec![1]),
            (0x333, vec![2, 2]),
            (0x1FFF_FFFF, vec![3, 3, 3])
        ]
    );
}

// ---------------------------------------------------------------------------------------
// End to end with the gateway (`tldv run`), the simulator and can-utils.
// ---------------------------------------------------------------------------------------

/// The gateway config of these tests (CLI flags give input and output).
const GATEWAY_TOML: &str = "\
[gating]
# Under TCG the simulator's datagrams can arrive tens of ms late; 250 ms still flags a real
# outage but not emulation jitter.
input_timeout_ms = 250
[log]
summary_interval_s = 0
";

/// config/scenarios/straight.toml made light enough for a TCG guest (~10x slower than the
/// host, where simulating and estimating 1000 blocks/s of 3 x 1024 samples takes ~9 ms per
/// block): 2 s, 50 blocks/s (one per two Velocity cycles; at 100 blocks/s the simulator in
/// the guest needs ~13 ms per 10 ms block and falls 0.2–0.6 s behind in 2 s) of 256 samples
/// (N·SNR = 24 dB, still far above the ~17 dB peak-search threshold). Motion unchanged: vx
/// ramps 5 → 25 m/s over 4 s, so 5 → 15 here.
fn short_scenario(dir: &std::path::Path) -> std::path::PathBuf {
    edited_scenario(
        "straight.toml",
        &[
            ("duration_s = 5.0 ", "duration_s = 2.0 "),
            ("block_rate_hz = 1000.0 ", "block_rate_hz = 50.0 "),
            ("n = 1024 ", "n = 256 "),
        ],
        &dir.join("short.toml"),
    )
}

/// `config/scenarios/NAME` with each `from` replaced by `to` once (each must be there),
/// written to `out`.
fn edited_scenario(
    name: &str,
    edits: &[(&str, &str)],
    out: &std::path::Path,
) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/scenarios")
            .join(name),
    )
    .unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{name} no longer has {from:?}");
        text = text.replacen(from, to, 1);
    }
    std::fs::write(out, text).unwrap();
    out.to_path_buf()
}

/// Log timestamps of the frames of `name` (and multiplexer page, for Quality) in a
/// `tldv dump --json` output.
fn times_of(frames: &[serde_json::Value], name: &str, page: Option<u64>) -> Vec<f64> {
    frames
        .iter()
        .filter(|f| f["name"] == name)
        .filter(|f| page.is_none() || f["signals"]["QualityPage"].as_u64() == page)
        .map(|f| f["t"].as_f64().unwrap())
        .collect()
}

/// The truth's vx at head time `t`, interpolated between rows (clamped to the first and last).
fn truth_vx_at(truth: &[tldv::sim::truth::Truth], t: f64) -> f64 {
    match truth.iter().position(|r| r.t_s >= t) {
        None => truth[truth.len() - 1].v_mps[0],
        Some(0) => truth[0].v_mps[0],
        Some(i) => {
            let (p, q) = (&truth[i - 1], &truth[i]);
            let w = (t - p.t_s) / (q.t_s - p.t_s);
            p.v_mps[0] + w * (q.v_mps[0] - p.v_mps[0])
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty(), "median of nothing");
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The simulator streams 2 s of a straight-line run over UDP to `tldv run --output vcan0`;
/// `candump -L vcan0` records the bus. Checked on that independent capture:
/// - every message at its DBC cycle time: median period within 20 %, at most 5 % of the
///   gaps over 3 periods and none over 250 ms, at least 75 % of span / cycle frames
///   (generous for a TCG guest, whose own hiccups reach ~70 ms; still fails a wrong,
///   drifting or stalling schedule);
/// - E2E ok on every frame (`tldv dump`), and cantools decodes the same values;
/// - Vx follows the truth ramp (5 → 15 m/s) and Vy ≈ 0.
#[test]
fn e2e_simulator_udp_to_vcan0_seen_by_candump() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = short_scenario(dir.path());
    let port = free_udp_port();
    let input = format!("udp://127.0.0.1:{port}");
    let dump = Candump::start(VCAN0, &[]);
    let gw = Gateway::start(
        dir,
        GATEWAY_TOML,
        &["--input", &input, "--output", VCAN0],
        Some(VCAN0),
    );
    let rec = gw.path("run.tldvrec");
    // The head is another device in a car; here it shares the guest's two CPUs with the
    // gateway, so it runs at a lower priority.
    let sim = Spawned::start(
        Command::new("nice")
            .args(["-n", "10"])
            .arg(tldv_bin())
            .args(["simulate", "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(&rec)
            .args(["--udp", &format!("127.0.0.1:{port}")]),
    )
    .wait(Duration::from_secs(60));
    assert!(sim.status.success(), "simulator: {sim:?}");
    // Whether the simulated head kept its block rate (shown when a check below fails).
    eprintln!("simulator: {}", sim.stderr.trim());
    std::thread::sleep(Duration::from_millis(300));
    let log = gw.path("vcan0.log");
    std::fs::write(&log, dump.stop_log()).unwrap();
    let gw_out = gw.proc.stop();
    assert!(gw_out.status.success(), "gateway: {gw_out:?}");

    let frames = tldv_dump_json(&log);
    for f in &frames {
        assert!(f["name"].is_string(), "unknown frame on vcan0: {f}");
        assert!(f["e2e"].is_null() || f["e2e"] == "ok", "E2E: {f}");
    }
    check_cycle_times(&frames);
    check_velocity_against_truth(&frames, &rec);
    check_cantools_agrees(&log, &frames);
}

/// Every message of `frames` (`tldv dump --json`) at its DBC cycle time (see
/// [`e2e_simulator_udp_to_vcan0_seen_by_candump`]).
fn check_cycle_times(frames: &[serde_json::Value]) {
    for (name, page, cycle_s) in [
        ("TLDV_Velocity", None, 0.010),
        ("TLDV_Angles", None, 0.010),
        ("TLDV_Quality", Some(0), 0.100),
        ("TLDV_Quality", Some(2), 0.100),
        ("TLDV_Quality", Some(3), 0.100),
        ("TLDV_Distance", None, 0.100),
    ] {
        let ts = times_of(frames, name, page);
        assert!(ts.len() >= 10, "{name}: only {} frames", ts.len());
        let gaps: Vec<f64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
        let med = median(gaps.clone());
        let max = gaps.iter().copied().fold(0.0, f64::max);
        assert!(
            (med - cycle_s).abs() <= 0.2 * cycle_s,
            "{name}: median period {med} s"
        );
        let long: Vec<String> = gaps
            .iter()
            .enumerate()
            .filter(|(_, g)| **g > 3.0 * cycle_s)
            .map(|(i, g)| format!("{:.3} s after the first: {g:.3} s", ts[i] - ts[0]))
            .collect();
        // The TCG guest itself stalls now and then: can-utils' `cangen -g 10` in the same VM
        // showed ~1 % of its gaps over 30 ms, the longest 64 ms (the idle gateway: 71 ms).
        // So: at most 5 % of the gaps over 3 periods, none over 250 ms (a real stall), and
        // few frames missing overall (below).
        assert!(
            long.len() * 20 <= gaps.len() && max <= 0.25,
            "{name}: {} of {} gaps over 3 periods: {long:?}",
            long.len(),
            gaps.len()
        );
        // After a stall longer than a period the schedule skips the missed slots (no burst of
        // stale frames), so guest stalls cost frames: at least 75 % of span / cycle.
        let span = ts[ts.len() - 1] - ts[0];
        let expected = span / cycle_s;
        let mut sorted = gaps.clone();
        sorted.sort_by(f64::total_cmp);
        let pct = |p: f64| sorted[((sorted.len() - 1) as f64 * p) as usize];
        assert!(
            (gaps.len() as f64) >= 0.75 * expected,
            "{name}: {} frames in {span:.3} s; gaps p50 {:.4} p90 {:.4} p99 {:.4} max {max:.4} s",
            ts.len(),
            pct(0.5),
            pct(0.9),
            pct(0.99)
        );
    }
}

/// The valid Vx of `frames` follow the truth ramp of the recording `rec` (its truth CSV)
/// within the transit delay, Vy ≈ 0, and Vx moves frame to frame as the ramp does.
fn check_velocity_against_truth(frames: &[serde_json::Value], rec: &std::path::Path) {
    // Ground truth: the simulator's own CSV. The bus has wall-clock times, the truth head
    // times. Each frame carries the filter's prediction to its send instant, mapped to head
    // time through the newest record's arrival, so a frame's lag behind the truth is that
    // record's delay in transit — which the emulated guest lets grow from ~0 at the start to
    // ~80 ms (guest stalls; measured spread from the 5 % percentile: median 0.01–0.02 s,
    // 95 % 0.02–0.04 s, max 0.06–0.09 s). So no single offset fits every frame: the
    // zero-delay offset is fitted as a low percentile (5 %) of where each Vx sits on the
    // ramp, and every valid Vx must lie on the ramp at its own time delayed by 0–250 ms.
    // What that window cannot see — a jump or a noisy value — the frame-to-frame check
    // below does.
    let truth = tldv::sim::truth::read_all(std::io::BufReader::new(
        std::fs::File::open(format!("{}.truth.csv", rec.display())).unwrap(),
    ))
    .unwrap();
    let vel: Vec<(f64, f64, f64)> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_Velocity" && f["signals"]["VxValid"] == 1)
        .map(|f| {
            let s = &f["signals"];
            (
                f["t"].as_f64().unwrap(),
                s["Vx"].as_f64().unwrap(),
                s["Vy"].as_f64().unwrap_or(0.0),
            )
        })
        .collect();
    // 2 s at 10 ms is 200 frames; start-up, the tail and dropouts take some.
    assert!(vel.len() >= 120, "only {} valid velocity frames", vel.len());
    let t_on_ramp = |vx: f64| truth.iter().find(|r| r.v_mps[0] >= vx).map(|r| r.t_s);
    let mut delays: Vec<f64> = vel
        .iter()
        .filter_map(|(t, vx, _)| t_on_ramp(*vx).map(|h| t - h))
        .collect();
    delays.sort_by(f64::total_cmp);
    let offset = delays[delays.len() / 20];
    let (lo, hi) = vel.iter().fold((f64::MAX, f64::MIN), |(lo, hi), v| {
        (lo.min(v.1), hi.max(v.1))
    });
    assert!(
        lo < 6.0 && hi > 14.0,
        "Vx spans only {lo}..{hi} m/s (truth 5..15)"
    );
    let last_t = truth.last().unwrap().t_s;
    for (t, vx, vy) in &vel {
        let head_t = t - offset;
        // The cycle filter's start-up (step overshoot ≤ 18 %, settled within ~0.3 s of head
        // time, docs/performance.md) is not the steady-state accuracy checked here.
        if head_t < 0.3 {
            continue;
        }
        // The value: within 0.05 m/s (speckle-limited estimator error plus the 0.01 m/s DBC
        // step) of the true vx near its time. Near: at most 250 ms before
        // (the transit delay, above) or 20 ms after (the 5 % percentile is not the very
        // least delay) the fitted head time. The exact-time check of the same values is the
        // offline replay test.
        // After the run the gateway holds the last record until input_timeout_ms.
        let (a, b) = ((head_t - 0.25).min(last_t), head_t + 0.02);
        // The truth rows are one block apart (20 ms, 0.1 m/s of ramp): interpolate between
        // them, so the bound is not eaten by the rows' spacing.
        let (lo, hi) = truth
            .iter()
            .filter(|r| r.t_s > a && r.t_s < b)
            .map(|r| r.v_mps[0])
            .chain([truth_vx_at(&truth, a), truth_vx_at(&truth, b)])
            .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let near = (lo - vx).max(vx - hi).max(0.0);
        // After the last record the cycle filter keeps predicting with the ramp's
        // acceleration (5 m/s², 5 → 15 m/s in 2 s) until its staleness timeout, while the
        // truth CSV ends: allow that extrapolation, 5 m/s² × the time past the last record.
        let past_end = (head_t - last_t).max(0.0);
        assert!(
            near < 0.05 + 5.0 * past_end,
            "Vx {vx} at {t} (head time {head_t:.3} s): {near} m/s off; delays p5 {offset:.3} \
             p50 {:.3} p95 {:.3} max {:.3} s",
            delays[delays.len() / 2],
            delays[delays.len() * 19 / 20],
            delays[delays.len() - 1]
        );
        // Vy: truth 0. Offline on the host this scenario (N = 256, 0.7 % speckle broadening)
        // gives Vy rms 0.068 m/s, max 0.28 m/s over 10 s up to 25 m/s: allow 0.35 m/s per
        // frame (≈ 5 σ) and an rms of 0.1 m/s below.
        assert!(vy.abs() < 0.35, "Vy {vy} at {t}");
    }
    // Frame to frame, Vx moves as the ramp does (5 m/s² × Δt) plus the filter's response to
    // each new measurement: offline, on the host, this scenario (seeds 1–3) steps by at most
    // 0.15–0.23 m/s beyond the ramp (p95 0.11–0.12): allow 0.3 m/s. A fold, a restart, or a
    // send-instant mapping that follows the transit jitter (a 30 ms jitter moves the
    // prediction by 0.15 m/s on top of that) jumps further.
    for w in vel.windows(2) {
        let ((t0, v0, _), (t1, v1, _)) = (w[0], w[1]);
        if t0 - offset < 0.3 {
            continue;
        }
        assert!(
            (v1 - v0 - 5.0 * (t1 - t0)).abs() <= 0.3,
            "Vx jumps {v0} → {v1} m/s in {:.3} s at {t1}",
            t1 - t0
        );
    }
    let vy_rms = (vel.iter().map(|v| v.2 * v.2).sum::<f64>() / vel.len() as f64).sqrt();
    assert!(vy_rms < 0.1, "Vy rms {vy_rms} m/s");
}

/// cantools, an independent decoder, reads the same values as `frames` from the capture
/// `log` (skipped without a `.venv` with cantools).
fn check_cantools_agrees(log: &std::path::Path, frames: &[serde_json::Value]) {
    // cantools, an independent decoder, reads the same values from the same capture.
    match cantools_decode(log) {
        None => {
            eprintln!("(no .venv with cantools: run tools/ensure-venv; cantools check skipped)")
        }
        Some(ct) => {
            assert_eq!(ct.len(), frames.len());
            for (c, f) in ct.iter().zip(frames) {
                assert_eq!(c["id"], f["id"]);
                let (cs, fs) = (&c["signals"], f["signals"].as_object().unwrap());
                for (k, v) in fs {
                    // NA (null) is tldv's reading of a raw value cantools shows as a number.
                    if let Some(v) = v.as_f64() {
                        let cv = cs[k]
                            .as_f64()
                            .unwrap_or_else(|| panic!("cantools lacks {k}: {c}"));
                        // Both scale the same raw integer: agree to float rounding.
                        assert!(
                            (cv - v).abs() <= 1e-9 * v.abs().max(1.0),
                            "{k}: {cv} vs {v}"
                        );
                    }
                }
            }
        }
    }
}

/// One `TLDV_HeadDoppler` frame (see dbc/tldv.dbc): byte 0 = beam | counter << 4, bytes 1..5
/// the signed frequency in Hz (little-endian), byte 5 the SNR ((dB + 10) / 0.25), byte 6 bit 0
/// valid.
fn head_frame(beam: u8, counter: u8, hz: i32, valid: bool) -> String {
    let mut d = [0u8; 8];
    d[0] = beam | (counter << 4);
    d[1..5].copy_from_slice(&hz.to_le_bytes());
    d[5] = ((30.0 + 10.0) / 0.25) as u8;
    d[6] = u8::from(valid);
    let hex: String = d.iter().map(|b| format!("{b:02X}")).collect();
    format!("306#{hex}")
}

/// Doppler of the paper's Janus head (α = 55°, θ = 45°, λ = 1550 nm) at vx = `vx`:
/// f = (2/λ)·A·v with A1x = −cos α cos θ, A2x = A3x = +cos α cos θ.
fn janus_doppler(vx: f64) -> [i32; 3] {
    let a = 55f64.to_radians().cos() * 45f64.to_radians().cos();
    let f = 2.0 / 1550e-9 * a * vx;
    [(-f).round() as i32, f.round() as i32, f.round() as i32]
}

/// Pulls "N malformed" and "N sequence gaps" out of the gateway's final summary line.
fn summary_count(stderr: &str, what: &str) -> u64 {
    let line = stderr
        .lines()
        .rev()
        .find(|l| l.contains("done:"))
        .unwrap_or_else(|| panic!("no summary line in:\n{stderr}"));
    let before = line
        .split(&format!(" {what}"))
        .next()
        .filter(|b| b.len() < line.len())
        .unwrap_or_else(|| panic!("no '{what}' in {line}"));
    before.rsplit(' ').next().unwrap().parse().unwrap()
}

/// A head's `TLDV_HeadDoppler` frames, played with canplayer on vcan1 (100 sets, 10 ms
/// apart, vx = 10 m/s), become valid velocity frames on vcan0. Then junk is injected with
/// cansend: an unknown ID (other traffic on the head's bus: ignored), a short frame, a
/// repeated counter; and a set whose counter jumps. The gateway counts the head's bad frames
/// (malformed ≥ 2, sequence gaps ≥ 1) and keeps running. The
/// recorder (`--record`) writes each assembled measurement as a Doppler record, and
/// `tldv-replay offline` of the recording gives the same velocity.
#[test]
fn can_input_head_doppler_on_vcan1_to_velocity_on_vcan0() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let f = janus_doppler(10.0);
    let mut log = String::new();
    for k in 0..100u32 {
        for b in 0..3u8 {
            let t = 1_765_605_220.0 + f64::from(k) * 0.010 + f64::from(b) * 0.0002;
            log += &format!(
                "({t:.6}) vcan1 {}\n",
                head_frame(b, (k % 16) as u8, f[usize::from(b)], true)
            );
        }
    }
    let head_log = dir.path().join("head.log");
    std::fs::write(&head_log, log).unwrap();

    let dump = Candump::start(VCAN0, &[]);
    let mut gw = Gateway::start(
        dir,
        GATEWAY_TOML,
        &[
            "--input",
            "can:vcan1",
            "--output",
            VCAN0,
            "--record",
            "{dir}/head.tldvrec",
        ],
        Some(VCAN0),
    );
    std::thread::sleep(Duration::from_millis(200)); // the CAN input opens its socket
    canplayer(&head_log, &[], &[], Duration::from_secs(30));
    // Last set used counter 99 % 16 = 3.
    cansend(VCAN1, "123#DEADBEEF"); // not a head frame: another node's, not malformed
    cansend(VCAN1, "306#01"); // too short
    cansend(VCAN1, &head_frame(2, 3, f[2], true)); // beam 3 repeats counter 3
    for b in 0..3u8 {
        cansend(VCAN1, &head_frame(b, 9, f[usize::from(b)], true)); // 4..8 lost
    }
    std::thread::sleep(Duration::from_millis(200));
    assert!(gw.proc.is_running(), "junk on vcan1 stopped the gateway");
    let out_log = gw.path("vcan0.log");
    std::fs::write(&out_log, dump.stop_log()).unwrap();
    let (rec, re, cfg) = (
        gw.path("head.tldvrec"),
        gw.path("re.log"),
        gw.path("gateway.toml"),
    );
    let (fin, _) = gw.proc.terminate(Duration::from_secs(1));
    assert!(fin.status.success(), "{fin:?}");

    let frames = tldv_dump_json(&out_log);
    let vx: Vec<f64> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_Velocity" && f["signals"]["VxValid"] == 1)
        .map(|f| f["signals"]["Vx"].as_f64().unwrap())
        .collect();
    // 1 s of input at a 10 ms cycle: ~100 frames; at least half under TCG.
    assert!(vx.len() >= 50, "only {} valid velocity frames", vx.len());
    // Frequencies rounded to 1 Hz are 2e-6 m/s of vx; the DBC step is 0.01 m/s.
    assert!(vx.iter().all(|v| (v - 10.0).abs() <= 0.01), "{vx:?}");
    let malformed = summary_count(&fin.stderr, "malformed");
    assert!(malformed >= 2, "{}", fin.stderr);
    // The ECU sees the rejects too: TLDV_Quality page 3 (sent every 100 ms; the 200 ms wait
    // after the junk covers a cycle even with TCG's stalls).
    let on_bus = frames
        .iter()
        .rev()
        .filter(|f| f["name"] == "TLDV_Quality" && f["signals"]["QualityPage"] == 3)
        .find_map(|f| f["signals"]["MalformedInputs"].as_u64());
    assert!(
        on_bus.is_some_and(|n| (2..=malformed).contains(&n)),
        "MalformedInputs on the bus {on_bus:?}, gateway summary {malformed}"
    );
    assert!(
        summary_count(&fin.stderr, "sequence gaps") >= 1,
        "{}",
        fin.stderr
    );
    // The recording: one Doppler record per measurement the gateway took in (101 sets
    // assembled; the summary counts the same), replayed offline to the same vx.
    let out = Spawned::start(
        Command::new(replay_bin())
            .args(["-q", "offline"])
            .arg(&rec)
            .arg("--config")
            .arg(&cfg)
            .arg("--out")
            .arg(&re),
    )
    .wait(Duration::from_secs(60));
    assert!(out.status.success(), "tldv-replay offline: {out:?}");
    let measured = summary_count(&fin.stderr, "measurements");
    let replayed: Option<u64> = out
        .stderr
        .lines()
        .find_map(|l| l.strip_prefix("tldv-replay offline: "))
        .and_then(|l| l.split(' ').next()?.parse().ok());
    assert!(
        replayed == Some(measured) && measured >= 100,
        "replayed {replayed:?} of {measured} measurements: {}",
        out.stderr
    );
    let vx_re: Vec<f64> = tldv_dump_json(&re)
        .iter()
        .filter(|f| f["name"] == "TLDV_Velocity" && f["signals"]["VxValid"] == 1)
        .map(|f| f["signals"]["Vx"].as_f64().unwrap())
        .collect();
    // The same 1 s of input on the head's clock: ~100 cycles. A CAN head's head time is the
    // frames' arrival, so TCG's stalls (gaps beyond stale_ms) are in the recording too: at
    // least half, as live (measured 67 and more in the guest).
    assert!(
        vx_re.len() >= 50,
        "{} valid velocity frames offline",
        vx_re.len()
    );
    assert!(vx_re.iter().all(|v| (v - 10.0).abs() <= 0.01), "{vx_re:?}");
}

/// `ip link set vcan0 down` for 0.5 s while the gateway sends: it keeps running, and once
/// the link is up again its frames are back within 1 s (it retries every 200 ms).
#[test]
fn gateway_survives_link_down_and_resumes_within_1s() {
    let _s = serial();
    let port = free_udp_port().to_string();
    let input = format!("udp://127.0.0.1:{port}");
    let mut gw = Gateway::start(
        tempfile::tempdir().unwrap(),
        GATEWAY_TOML,
        &["--input", &input, "--output", VCAN0],
        Some(VCAN0),
    );
    let down = LinkDownGuard::down(VCAN0);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        gw.proc.is_running(),
        "the gateway exited on link down: {:?}",
        gw.proc.stop()
    );
    down.up();
    let t0 = Instant::now();
    let rx = open_filtered(VCAN0, VELOCITY_ID);
    let got = recv_matching(&rx, Duration::from_secs(1), |_| true);
    let took = t0.elapsed();
    assert!(
        got.is_some() && took < Duration::from_secs(1),
        "no frame {took:?} after link up"
    );
    std::thread::sleep(Duration::from_millis(200));
    assert!(gw.proc.is_running());
    let (fin, _) = gw.proc.terminate(Duration::from_secs(1));
    assert!(fin.status.success(), "{fin:?}");
    assert!(
        fin.stderr.contains("down"),
        "the outage was not logged: {}",
        fin.stderr
    );
}

/// A plug qdisc holding 8 frames makes the TX queue full (ENOBUFS) for 1 s: the gateway's
/// own queue (16 here) overflows and drops the oldest; it never stalls. After release,
/// frames resume within 1 s and `TLDV_Quality` page 2 reports FramesDropped > 0.
#[test]
fn full_tx_queue_drops_are_counted_and_frames_resume() {
    let _s = serial();
    let port = free_udp_port().to_string();
    let input = format!("udp://127.0.0.1:{port}");
    let config = format!("{GATEWAY_TOML}[output]\nqueue_len = 16\n");
    let dump = Candump::start(VCAN0, &[]);
    let mut gw = Gateway::start(
        tempfile::tempdir().unwrap(),
        &config,
        &["--input", &input, "--output", VCAN0],
        Some(VCAN0),
    );
    let plug = TxQueuePlug::hold(VCAN0, 8);
    std::thread::sleep(Duration::from_secs(1));
    assert!(gw.proc.is_running(), "gateway exited on a full TX queue");
    let released = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    plug.release();
    let rx = open_filtered(VCAN0, VELOCITY_ID);
    let t0 = Instant::now();
    assert!(
        recv_matching(&rx, Duration::from_secs(1), |_| true).is_some(),
        "no frame within 1 s of the release"
    );
    let resumed = t0.elapsed();
    std::thread::sleep(Duration::from_millis(400)); // a few Quality cycles after the release
    drop(plug);
    let log = gw.path("vcan0.log");
    std::fs::write(&log, dump.stop_log()).unwrap();
    let (fin, _) = gw.proc.terminate(Duration::from_secs(1));
    assert!(fin.status.success(), "{fin:?}");
    let dropped: Vec<u64> = tldv_dump_json(&log)
        .iter()
        .filter(|f| f["name"] == "TLDV_Quality" && f["t"].as_f64().unwrap() > released)
        .filter_map(|f| f["signals"]["FramesDropped"].as_u64())
        .collect();
    assert!(!dropped.is_empty(), "no Quality page 2 after the release");
    assert!(
        dropped.iter().any(|d| *d > 0),
        "FramesDropped stayed 0: {dropped:?} (resumed after {resumed:?})"
    );
}

/// (ID, data) of each frame of a `tldv dump --json` output, and the decoded part (name,
/// E2E verdict, signals) without the timestamp and cycle notes.
fn frames_and_decoding(frames: &[serde_json::Value]) -> Vec<(String, String)> {
    frames
        .iter()
        .map(|f| {
            let mut f = f.clone();
            let o = f.as_object_mut().unwrap();
            o.remove("t");
            o.remove("cycle");
            o.remove("iface");
            (
                format!("{}#{}", f["id"], f["data"].as_str().unwrap()),
                f.to_string(),
            )
        })
        .collect()
}

/// A candump log written by the gateway (`--output log:FILE`, 1 s of the simulated head),
/// played onto vcan0 with canplayer and with `tldv-replay can`, is captured by candump and
/// decodes identically with `tldv dump` (same frames in the same order, same values and E2E
/// verdicts; timestamps differ by design).
#[test]
fn gateway_log_replayed_by_canplayer_and_tldv_replay_decodes_identically() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = short_scenario(dir.path());
    let log = dir.path().join("gw.log");
    let config = format!("[input]\nsim_duration_s = 1.0\n{GATEWAY_TOML}");
    let gw = Gateway::start(
        dir,
        &config,
        &[
            "--input",
            &format!("sim:{}", scenario.display()),
            "--output",
            &format!("log:{}", log.display()),
        ],
        None,
    );
    let fin = gw.proc.wait(Duration::from_secs(60));
    assert!(fin.status.success(), "{fin:?}");
    let original = frames_and_decoding(&tldv_dump_json(&log));
    assert!(
        original.len() >= 200,
        "the gateway logged only {} frames",
        original.len()
    );

    let capture = |name: &str, play: &mut dyn FnMut()| {
        let dump = Candump::start(VCAN0, &[]);
        play();
        let n = original.len();
        wait_until(RX_TIMEOUT, || dump.records_so_far().len() >= n);
        let p = gw.dir.path().join(name);
        std::fs::write(&p, dump.stop_log()).unwrap();
        frames_and_decoding(&tldv_dump_json(&p))
    };
    let by_canplayer = capture("canplayer.log", &mut || {
        canplayer(&log, &[], &[], Duration::from_secs(30));
    });
    let mut replay_err = String::new();
    let by_replay = capture("replay.log", &mut || {
        let out = Spawned::start(Command::new(replay_bin()).arg("can").arg(&log))
            .wait(Duration::from_secs(30));
        assert!(out.status.success(), "tldv-replay can: {out:?}");
        replay_err = out.stderr;
    });
    assert_eq!(by_canplayer, original, "canplayer's replay differs");
    assert_eq!(by_replay, original, "tldv-replay's replay differs");
    assert!(
        replay_err.contains(&format!("{} sent", original.len())),
        "tldv-replay summary: {replay_err}"
    );
}

/// SIGTERM → `tldv run` drains and exits 0 within 1 s.
#[test]
fn sigterm_exits_0_within_1s() {
    let _s = serial();
    let port = free_udp_port().to_string();
    let input = format!("udp://127.0.0.1:{port}");
    let gw = Gateway::start(
        tempfile::tempdir().unwrap(),
        GATEWAY_TOML,
        &["--input", &input, "--output", VCAN0],
        Some(VCAN0),
    );
    let (fin, took) = gw.proc.terminate(Duration::from_secs(1));
    assert!(
        fin.status.success(),
        "exit status {}: {}",
        fin.status,
        fin.stderr
    );
    assert!(took < Duration::from_secs(1), "took {took:?} to exit");
}

/// `tldv dump vcan0 --json` reads a live interface: a known `TLDV_Velocity` frame (vx 12.34
/// m/s, counter 0, CRC 0x85, from dbc/README.md) decodes with E2E ok, an unknown ID is shown
/// raw, and a corrupted CRC is reported.
#[test]
fn tldv_dump_reads_a_live_interface() {
    let _s = serial();
    require_vcan(VCAN0);
    let dump = Spawned::start(Command::new(tldv_bin()).args(["dump", VCAN0, "--json"]));
    // The socket is open once the process is up; give it a moment under emulation.
    std::thread::sleep(Duration::from_millis(1500));
    cansend(VCAN0, "300#8510D20400000000");
    cansend(VCAN0, "123#DEADBEEF");
    cansend(VCAN0, "300#0011D20400000000");
    let seen = wait_until(Duration::from_secs(10), || {
        dump.stdout_so_far().lines().count() >= 3
    });
    let fin = dump.stop();
    assert!(
        seen,
        "tldv dump printed: {:?} / {:?}",
        fin.stdout, fin.stderr
    );
    let lines: Vec<serde_json::Value> = fin
        .stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    assert_eq!(lines[0]["name"], "TLDV_Velocity");
    assert_eq!(lines[0]["e2e"], "ok");
    // 12.34 m/s at 0.01 m/s resolution: exact to half a step.
    let vx = lines[0]["signals"]["Vx"].as_f64().unwrap();
    assert!((vx - 12.34).abs() <= 0.005, "{vx}");
    assert_eq!(lines[1]["id"], 0x123);
    assert!(
        lines[1]["name"].is_null(),
        "unknown ID shown raw: {}",
        lines[1]
    );
    assert_eq!(lines[1]["data"], "DEADBEEF");
    assert_eq!(lines[2]["e2e"], "crc_error", "{}", lines[2]);
}

/// Vehicle bus end to end: the head's `TLDV_HeadDoppler` frames (vx = 10 m/s, 1.2 s) and
/// `VEH_Dynamics` yaw-rate frames (10 deg/s, every 10 ms for the first 0.6 s only) played
/// with canplayer on vcan1; the gateway reads both there (head input `can:vcan1`, which
/// ignores the yaw-rate frames as other traffic; `[vehicle] source = "can:vcan1"` with the
/// example vehicle DBC) and sends `TLDV_RefPoint` and
/// `TLDV_YawRate` on vcan0. Checked on the vcan0 capture by `tldv dump` and cantools: the
/// rear axle, 1.5 m behind the head, moves at vy = −1.5 m × 10°/s = −0.262 m/s while the yaw
/// rate flows; once it stops, `RefValid` drops to 0 within the yaw-rate timeout (+ one 20 ms
/// cycle + TCG stalls ≤ 70 ms) while `TLDV_Velocity` stays valid.
#[test]
fn yaw_rate_on_vcan1_to_reference_points_on_vcan0_and_invalid_when_it_stops() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let log = head_and_yaw_log();
    let head_log = dir.path().join("head.log");
    std::fs::write(&head_log, log).unwrap();
    let config = format!(
        "{GATEWAY_TOML}\
[mounting]
position_m = [1.5, 0.0, 0.0]
[[reference_points]]
name = \"rear_axle\"
position_m = [0.0, 0.0, 0.0]
[[reference_points]]
name = \"below_head\"
position_m = [1.5, 0.0, 0.5]
[vehicle]
source = \"can:vcan1\"
yaw_rate = {{ message = \"VEH_Dynamics\", signal = \"YawRate\", unit = \"deg/s\" }}
timeout_ms = {YAW_TIMEOUT_MS}
[filter]
# As input_timeout_ms: the TCG guest's gateway fell up to 0.2 s behind its input at times
# (measured by YawRateAge), and 50 ms made the head-level velocity honestly stale then.
stale_ms = 250.0
"
    );
    let dump0 = Candump::start(VCAN0, &[]);
    let dump1 = Candump::start(VCAN1, &[]);
    let mut gw = Gateway::start(
        dir,
        &config,
        &["--input", "can:vcan1", "--output", VCAN0],
        Some(VCAN0),
    );
    std::thread::sleep(Duration::from_millis(300)); // both CAN sockets open
    canplayer(&head_log, &[], &[], Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(100));
    assert!(gw.proc.is_running(), "the gateway stopped");
    let out_log = gw.path("vcan0.log");
    std::fs::write(&out_log, dump0.stop_log()).unwrap();
    let in_recs = dump1.stop();
    let (fin, _) = gw.proc.terminate(Duration::from_secs(1));
    assert!(fin.status.success(), "{fin:?}");
    // The yaw-rate frames share vcan1 with the head's: other traffic, not malformed input.
    assert_eq!(summary_count(&fin.stderr, "malformed"), 0, "{}", fin.stderr);

    // When the last yaw-rate and head frames were actually on vcan1 (candump's clock, the
    // same system clock as the vcan0 capture).
    let when = |id: u32| {
        in_recs
            .iter()
            .filter(|r| raw_id(&r.frame) == id)
            .map(|r| r.t_us as f64 * 1e-6)
            .fold(f64::NAN, f64::max)
    };
    let (last_yaw, last_head) = (when(0x130), when(0x306));
    assert!(last_yaw < last_head, "yaw {last_yaw} head {last_head}");

    let frames = tldv_dump_json(&out_log);
    check_reference_points(&frames, last_yaw, last_head);
    check_cantools_ref_points(&out_log, &frames);
}

/// `[vehicle] timeout_ms` of the reference-point test: 250 ms, not a car's 100. The TCG
/// guest's gateway fell up to 0.2 s behind its input at times (guest on the HPET clock), and
/// a yaw rate that old is stale (it was, for every rear-axle frame but one, in CI).
const YAW_TIMEOUT_MS: u64 = 250;

/// 1.2 s of candump log on vcan1: the head's `TLDV_HeadDoppler` frames at vx = 10 m/s every
/// 20 ms, and `VEH_Dynamics` yaw-rate frames (10 deg/s) for the first 0.6 s only.
fn head_and_yaw_log() -> String {
    let f = janus_doppler(10.0);
    let mut log = String::new();
    let t0 = 1_765_605_220.0;
    for k in 0..120u32 {
        let t = t0 + f64::from(k) * 0.010;
        // The head every 20 ms: half the guest's load of a 100 Hz head, which with the yaw
        // rate's 100 Hz left the TCG guest's gateway up to 0.2 s behind at times.
        if k % 2 == 0 {
            for b in 0..3u8 {
                log += &format!(
                    "({:.6}) vcan1 {}\n",
                    t + f64::from(b) * 0.0002,
                    head_frame(b, ((k / 2) % 16) as u8, f[usize::from(b)], true)
                );
            }
        }
        if k < 60 {
            // VEH_Dynamics (0x130): YawRate 10.00 deg/s = raw 1000 = 0x03E8, Intel.
            log += &format!("({:.6}) vcan1 130#E803000000000000\n", t + 0.0007);
        }
    }
    log
}

/// The rear axle's `TLDV_RefPoint` frames in `frames` (the vcan0 capture) valid and right
/// while the yaw rate flowed (until `last_yaw`), invalid after its timeout, while the point
/// below the head, `TLDV_YawRate`'s reason and `TLDV_Velocity` behave (until `last_head`).
fn check_reference_points(frames: &[serde_json::Value], last_yaw: f64, last_head: f64) {
    let t_of = |f: &serde_json::Value| f["t"].as_f64().unwrap();
    let refs: Vec<&serde_json::Value> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_RefPoint" && f["e2e"] == "ok")
        .collect();
    let rear = |f: &&&serde_json::Value| f["signals"]["RefPointIndex"] == 0;
    // While the yaw rate flows: valid, vx = 10, vy = −0.262 (DBC step 0.01 m/s: ±0.005,
    // plus 1 Hz rounding of the Doppler ≈ 2e-6 m/s).
    let flowing: Vec<_> = refs
        .iter()
        .filter(rear)
        .filter(|f| t_of(f) < last_yaw)
        .collect();
    let valid: Vec<_> = flowing
        .iter()
        .filter(|f| f["signals"]["RefValid"] == 1)
        .collect();
    assert!(
        valid.len() >= 10,
        "{} valid rear-axle frames of {}",
        valid.len(),
        flowing.len()
    );
    for f in &valid {
        let s = &f["signals"];
        assert!((s["RefVx"].as_f64().unwrap() - 10.0).abs() <= 0.0051, "{f}");
        let vy = s["RefVy"].as_f64().unwrap();
        assert!((vy + 1.5 * 10f64.to_radians()).abs() <= 0.0051, "{f}");
        // atan2(−0.262, 10) = −1.50°, to the 0.01 m/s steps of neither: computed unrounded.
        let slip = s["RefSlipAngle"].as_f64().unwrap();
        assert!((slip + 1.4999).abs() <= 0.01, "{f}");
    }
    // After the timeout: invalid, never a zero yaw rate in disguise.
    let late = last_yaw + YAW_TIMEOUT_MS as f64 * 1e-3 + 0.020 + 0.070;
    let after: Vec<_> = refs
        .iter()
        .filter(rear)
        .filter(|f| t_of(f) > late && t_of(f) < last_head)
        .collect();
    assert!(
        !after.is_empty(),
        "no rear-axle frames between {late} and {last_head}"
    );
    assert!(
        after.iter().all(|f| f["signals"]["RefValid"] == 0),
        "RefValid still 1 after the yaw rate stopped: {:?}",
        after.iter().find(|f| f["signals"]["RefValid"] == 1)
    );
    // The point straight below the head needs no yaw rate: still valid.
    assert!(refs
        .iter()
        .filter(|f| f["signals"]["RefPointIndex"] == 1 && t_of(f) > late && t_of(f) < last_head)
        .all(|f| f["signals"]["RefValid"] == 1));
    // TLDV_YawRate says why, and the head-level velocity stays valid.
    let yaw_late: Vec<_> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_YawRate" && t_of(f) > late && t_of(f) < last_head)
        .collect();
    assert!(!yaw_late.is_empty());
    assert!(yaw_late
        .iter()
        .all(|f| f["signals"]["YawRateValid"] == 0 && f["signals"]["YawRateState"] == 3));
    let vel_late: Vec<_> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_Velocity" && t_of(f) > late && t_of(f) < last_head)
        .collect();
    assert!(!vel_late.is_empty());
    assert!(
        vel_late.iter().all(|f| f["signals"]["VxValid"] == 1),
        "{vel_late:?}"
    );
}

/// cantools decodes the same RefPoint values as `frames` from the capture `out_log`.
fn check_cantools_ref_points(out_log: &std::path::Path, frames: &[serde_json::Value]) {
    // cantools decodes the same RefPoint values from the same capture.
    if let Some(ct) = cantools_decode(out_log) {
        let ct_refs: Vec<_> = ct.iter().filter(|c| c["id"] == 0x308).collect();
        let all_refs: Vec<_> = frames
            .iter()
            .filter(|f| f["name"] == "TLDV_RefPoint")
            .collect();
        assert_eq!(ct_refs.len(), all_refs.len());
        for (c, f) in ct_refs.iter().zip(&all_refs) {
            for k in ["RefPointIndex", "RefValid", "RefVx", "RefVy"] {
                let (cv, v) = (
                    c["signals"][k].as_f64().unwrap(),
                    f["signals"][k].as_f64().unwrap(),
                );
                assert!(
                    (cv - v).abs() <= 1e-9 * v.abs().max(1.0),
                    "{k}: {cv} vs {v}"
                );
            }
        }
    } else {
        eprintln!("(no .venv with cantools: run tools/ensure-venv; cantools check skipped)");
    }
}

/// A `TLDV_Command` frame (ID 0x30C) for `cansend`: counter, command, and the E2E Profile
/// 11 CRC over Data ID 0x030C (computed with the gateway's own CRC; the DBC tests check it
/// against autosar-e2e); `corrupt` flips a bit of the CRC.
fn command_frame(counter: u8, command: u8, corrupt: bool) -> String {
    let mut d = [0u8; 8];
    d[1] = counter & 0x0F;
    d[2] = command;
    d[0] = tldv::codec::e2e::crc(0x030C, &d, 0) ^ u8::from(corrupt);
    let hex: String = d.iter().map(|b| format!("{b:02X}")).collect();
    format!("30C#{hex}")
}

/// Issue 21 in the VM: one gateway with a CAN output (vcan0), a log output beside it and
/// the recorder. `cansend` commands on vcan0: a reset with a good CRC is done and
/// acknowledged with its counter; one with a bad CRC, and the good one sent again (its
/// counter repeated), are refused (bad_e2e) and counted in `MalformedInputs`. The log output holds exactly the frames candump saw the gateway send,
/// and the recording has the head's records.
#[test]
fn cansend_commands_can_and_log_outputs_and_the_recorder() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = short_scenario(dir.path());
    let dump = Candump::start(VCAN0, &[]);
    let mut gw = Gateway::start(
        dir,
        &format!("{GATEWAY_TOML}[control]\n"),
        &[
            "--input",
            &format!("sim:{}", scenario.display()),
            "--output",
            VCAN0,
            "--output",
            "log:{dir}/out.log",
            "--record",
            "{dir}/r.tldvrec",
        ],
        Some(VCAN0),
    );
    std::thread::sleep(Duration::from_millis(300)); // the command reader opens vcan0
    cansend(VCAN0, &command_frame(5, 1, false));
    cansend(VCAN0, &command_frame(6, 1, true));
    // The good frame again (same counter): a replay, refused; then the next counter is done.
    cansend(VCAN0, &command_frame(5, 1, false));
    cansend(VCAN0, &command_frame(7, 1, false));
    std::thread::sleep(Duration::from_millis(400));
    assert!(gw.proc.is_running(), "commands stopped the gateway");
    let (fin, _) = gw.proc.terminate(Duration::from_secs(2));
    assert!(fin.status.success(), "{fin:?}");
    let bus = gw.dir.path().join("bus.log");
    std::fs::write(&bus, dump.stop_log()).unwrap();
    let frames = tldv_dump_json(&bus);
    let acks: Vec<(u64, u64, u64)> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_CommandAck")
        .map(|f| {
            let s = &f["signals"];
            (
                s["AckCommand"].as_u64().unwrap(),
                s["AckCounter"].as_u64().unwrap(),
                s["AckResult"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        acks,
        vec![(1, 5, 0), (1, 6, 2), (1, 5, 2), (1, 7, 0)],
        "acks (command, counter, result)"
    );
    let malformed = frames
        .iter()
        .rev()
        .filter(|f| f["name"] == "TLDV_Quality" && f["signals"]["QualityPage"] == 3)
        .find_map(|f| f["signals"]["MalformedInputs"].as_u64());
    // The bad CRC and the repeated counter.
    assert!(malformed.is_some_and(|n| n >= 2), "{malformed:?}");
    // CAN and log carry the same frames: the log's ID#DATA sequence is what candump saw
    // from the gateway (the test's own 0x30C frames left out).
    let ids = |text: &str| -> Vec<String> {
        text.lines()
            .filter_map(|l| l.split_whitespace().nth(2))
            .filter(|f| !f.starts_with("30C#"))
            .map(str::to_string)
            .collect()
    };
    let on_bus = ids(&std::fs::read_to_string(&bus).unwrap());
    let in_log = ids(&std::fs::read_to_string(gw.dir.path().join("out.log")).unwrap());
    assert!(!in_log.is_empty());
    assert_eq!(on_bus, in_log, "the CAN and the log output differ");
    let rec = std::fs::File::open(gw.dir.path().join("r.tldvrec")).unwrap();
    let mut r = tldv::head::protocol::recording::RecordingReader::new(std::io::BufReader::new(rec))
        .unwrap();
    let mut n = 0;
    while r.next_raw().unwrap().is_some() {
        n += 1;
    }
    // 2 s at 50 blocks/s; TCG may stop the run before the end.
    assert!(n >= 20, "{n} records recorded");
}

/// Issue 21, live calibration with the yaw rate from the vehicle bus: `tldv calibrate` on a
/// UDP head with `[vehicle] source = "can:vcan1"`, the vehicle bus (`VEH_Dynamics`, written
/// by `tldv simulate --vehicle-log`) played onto vcan1 by canplayer while the simulator
/// sends the head. The drive is the slalom with a mounting the config does not know (yaw
/// 2.3°, pitch −0.8°), its head sending frequencies (`output = "doppler"`) at 200 records/s,
/// light enough for a TCG guest. Its straight parts (3 s before and after the bends) are
/// found from the CAN yaw rate (`yaw_rate_checked`), and the angles are read within the
/// issue's 0.05° (yaw) and 0.1° (pitch). Measured in the guest: 2.2998° and −0.79996°
/// (frequencies from the head carry no DSP noise; the bound is what a user needs).
#[test]
fn live_calibration_with_the_yaw_rate_from_vcan1() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = edited_scenario(
        "slalom.toml",
        &[
            ("yaw_deg = 1.0", "yaw_deg = 2.3"),
            ("pitch_deg = 0.6", "pitch_deg = -0.8"),
            ("seed = 11", "seed = 4711"),
            ("block_rate_hz = 1000.0", "block_rate_hz = 200.0"),
            ("output = \"samples\"", "output = \"doppler\""),
        ],
        &dir.path().join("unseen.toml"),
    );
    let vlog = dir.path().join("vehicle.log");
    run(
        Command::new(tldv_bin())
            .args(["simulate", "--scenario"])
            .arg(&scenario)
            .arg("--vehicle-log")
            .arg(&vlog)
            .arg("--out")
            .arg(dir.path().join("unused.tldvrec")),
        Duration::from_secs(120),
    );
    let port = free_udp_port();
    let cfg = dir.path().join("car.toml");
    std::fs::write(
        &cfg,
        format!(
            "[input]\nsource = \"udp://127.0.0.1:{port}\"\n[mounting]\n\
             position_m = [1.5, -0.4, 0.45]\nroll_deg = 0.3\n[vehicle]\nsource = \"can:vcan1\"\n\
             yaw_rate = {{ message = \"VEH_Dynamics\", signal = \"YawRate\", unit = \"deg/s\" }}\n\
             timeout_ms = 250\n"
        ),
    )
    .unwrap();
    let cal = Spawned::start(
        Command::new(tldv_bin())
            .args([
                "calibrate",
                "--json",
                "--sigma-deg",
                "0.002",
                "--max-s",
                "60",
                "--config",
            ])
            .arg(&cfg),
    );
    std::thread::sleep(Duration::from_millis(500)); // its sockets open
    let head = Spawned::start(
        Command::new(tldv_bin())
            .args(["simulate", "--scenario"])
            .arg(&scenario)
            .args(["--udp", &format!("127.0.0.1:{port}")]),
    );
    canplayer(&vlog, &[], &["vcan1=can1"], Duration::from_secs(60));
    let _ = head.wait(Duration::from_secs(60));
    let _ = Command::new("kill")
        .args(["-INT", &cal.id().to_string()])
        .status();
    let fin = cal.wait(Duration::from_secs(20));
    assert!(fin.status.success(), "{fin:?}");
    assert!(
        fin.stderr.contains("straight"),
        "progress lines: {}",
        fin.stderr
    );
    let j: serde_json::Value =
        serde_json::from_str(fin.stdout.trim()).unwrap_or_else(|e| panic!("{e}: {}", fin.stdout));
    let (yaw, pitch) = (
        j["yaw_deg"].as_f64().unwrap(),
        j["pitch_deg"].as_f64().unwrap(),
    );
    eprintln!("live calibration from the yaw rate on vcan1: yaw {yaw}°, pitch {pitch}°: {j}");
    assert!(
        j["yaw_rate_checked"] == true && (yaw - 2.3).abs() <= 0.05 && (pitch + 0.8).abs() <= 0.1,
        "yaw {yaw}° pitch {pitch}°: {}",
        fin.stderr
    );
}

/// Issue 24 on vcan: two heads of config/scenarios/two_heads.toml (made light for TCG: 100
/// Doppler records per second per head) streamed by `tldv simulate --udp front=… --udp
/// rear=…` on one clock to a gateway with `[[heads]]`, fused onto vcan0 and captured by
/// candump. Checked on the capture: `TLDV_HeadVelocity` for both heads, `TLDV_Quality`
/// page 7 with 2 heads and the rear head stale through its 2 s cut, the fused yaw rate
/// against the body truth (no vehicle yaw rate is given), invalid through the cut and back
/// after it.
#[test]
fn two_heads_over_udp_fused_onto_vcan0() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = edited_scenario(
        "two_heads.toml",
        &[
            ("block_rate_hz = 1000.0", "block_rate_hz = 100.0"),
            ("output = \"samples\"", "output = \"doppler\""),
        ],
        &dir.path().join("two.toml"),
    );
    let (pf, pr) = (free_udp_port(), free_udp_port());
    // stale_ms 250: TCG stalls of up to ~70 ms must not make a head stale (a real outage,
    // the 2 s cut, still shows).
    let config = format!(
        "{GATEWAY_TOML}[fusion]\nstale_ms = 250.0\n\
         [[reference_points]]\nname = \"front_axle\"\nposition_m = [1.4, 0.0, 0.45]\n\
         [[heads]]\nname = \"front\"\nsource = \"udp://127.0.0.1:{pf}\"\n\
         mounting = {{ position_m = [1.4, 0.0, 0.45], yaw_deg = 0.5, pitch_deg = 0.3 }}\n\
         [[heads]]\nname = \"rear\"\nsource = \"udp://127.0.0.1:{pr}\"\n\
         mounting = {{ position_m = [-1.4, 0.0, 0.45], yaw_deg = -0.8, pitch_deg = 0.5, roll_deg = 0.2 }}\n"
    );
    let dump = Candump::start(VCAN0, &[]);
    let gw = Gateway::start(dir, &config, &["--output", VCAN0], Some(VCAN0));
    let rec = gw.path("two.tldvrec");
    let sim = Spawned::start(
        Command::new("nice")
            .args(["-n", "10"])
            .arg(tldv_bin())
            .args(["simulate", "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(&rec)
            .args(["--udp", &format!("front=127.0.0.1:{pf}")])
            .args(["--udp", &format!("rear=127.0.0.1:{pr}")]),
    )
    .wait(Duration::from_secs(90));
    assert!(sim.status.success(), "simulator: {sim:?}");
    eprintln!("simulator: {}", sim.stderr.trim());
    std::thread::sleep(Duration::from_millis(300));
    let log = gw.path("vcan0.log");
    let body_path = gw.path("two.body.csv");
    std::fs::write(&log, dump.stop_log()).unwrap();
    let (gw_out, _dir) = (gw.proc.stop(), gw.dir);
    assert!(gw_out.status.success(), "gateway: {gw_out:?}");
    let body = tldv::sim::truth::read_body(std::io::BufReader::new(
        std::fs::File::open(&body_path).unwrap(),
    ))
    .unwrap();
    if let Some(keep) = std::env::var_os("TLDV_VCAN_KEEP") {
        // A failure's evidence: the capture and the truth, kept where the host sees them.
        let keep = std::path::PathBuf::from(keep);
        let _ = std::fs::create_dir_all(&keep);
        let _ = std::fs::copy(&log, keep.join("two_heads.vcan0.log"));
        let _ = std::fs::copy(&body_path, keep.join("two_heads.body.csv"));
    }
    let frames = tldv_dump_json(&log);
    for f in &frames {
        assert!(f["name"].is_string(), "unknown frame on vcan0: {f}");
        assert!(f["e2e"].is_null() || f["e2e"] == "ok", "E2E: {f}");
    }
    let sig = |f: &serde_json::Value, n: &str| f["signals"][n].as_f64();
    // Both heads' own velocities, ≈ 20 m/s forward.
    for head in [0.0, 1.0] {
        let vx: Vec<f64> = frames
            .iter()
            .filter(|f| f["name"] == "TLDV_HeadVelocity" && sig(f, "HeadIndex") == Some(head))
            .filter(|f| sig(f, "HeadVxValid") == Some(1.0))
            .filter_map(|f| sig(f, "HeadVx"))
            .collect();
        assert!(
            vx.len() > 100,
            "head {head}: {} valid HeadVelocity",
            vx.len()
        );
        // 20 m/s straight and slalom, 15–20 m/s in the circle (two_heads.toml).
        assert!(
            vx.iter().all(|v| (10.0..=21.0).contains(v)),
            "head {head}: {vx:?}"
        );
    }
    // Body time of a frame: its capture time less that of the first valid head velocity
    // (the first record's arrival), plus the one offset (±2 s, 5 ms steps) that fits the
    // yaw rate best: the simulator and the gateway share no clock. A body time B is frame
    // time B − off.
    let t_first = frames
        .iter()
        .find(|f| f["name"] == "TLDV_HeadVelocity" && sig(f, "HeadVxValid") == Some(1.0))
        .and_then(|f| f["t"].as_f64())
        .expect("a valid head velocity");
    let truth_yaw = |t: f64| {
        let i = body.partition_point(|b| b.t_s < t).min(body.len() - 1);
        body[i].yaw_rate_dps
    };
    let yaw: Vec<(f64, Option<f64>, f64)> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_YawRate")
        .map(|f| {
            let valid = sig(f, "YawRateValid") == Some(1.0);
            let t = f["t"].as_f64().unwrap() - t_first;
            (
                t,
                sig(f, "YawRate").filter(|_| valid),
                sig(f, "YawRateSigma").unwrap_or(0.0),
            )
        })
        .collect();
    let rms_at = |off: f64| {
        let e: Vec<f64> = yaw
            .iter()
            .filter(|(t, v, _)| v.is_some() && *t > 0.5 && !(9.9..12.5).contains(t))
            .map(|(t, v, _)| (v.unwrap() - truth_yaw(t + off)).powi(2))
            .collect();
        (
            (e.iter().sum::<f64>() / e.len().max(1) as f64).sqrt(),
            e.len(),
        )
    };
    let (off, (rms, n)) = (-400..=400)
        .map(|k| f64::from(k) * 0.005)
        .map(|o| (o, rms_at(o)))
        .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
        .unwrap();
    // In the TCG guest the simulator and the gateway stall for tens of ms at a time, and
    // the simulator's lag behind real time drifts (it warns of datagrams sent late): a
    // frame's value can be right for a body time up to ~0.25 s from the one the single
    // offset gives it, which in the slalom is errors of several °/s that are the guest's
    // scheduling, not the fusion's (that is measured in-process, tests/bus/fused_heads.rs).
    // So each frame is scored against the truth it is nearest to within ±SLACK of its
    // body time: a value the truth never took nearby (wrong sign, scale, bias, a head
    // missing) still fails, and on the straight and the circle the check is as tight.
    const SLACK: f64 = 0.25;
    let tolerant: Vec<f64> = yaw
        .iter()
        .filter(|(t, v, _)| v.is_some() && *t > 0.5 && !(9.9..12.5).contains(t))
        .map(|(t, v, _)| {
            (-50..=50)
                .map(|k| (v.unwrap() - truth_yaw(t + off + SLACK * f64::from(k) / 50.0)).abs())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let rms_tolerant =
        (tolerant.iter().map(|e| e * e).sum::<f64>() / tolerant.len().max(1) as f64).sqrt();
    eprintln!(
        "yaw rate: RMS {rms:.3} °/s over {n} valid frames (offset {off:+.3} s); \
         within ±{SLACK} s of it {rms_tolerant:.3} °/s"
    );
    // Per second, to see where a failure comes from (TCG stalls are local).
    for sec in 0..15 {
        let e: Vec<f64> = yaw
            .iter()
            .filter(|(t, v, _)| v.is_some() && (f64::from(sec)..f64::from(sec + 1)).contains(t))
            .map(|(t, v, _)| v.unwrap() - truth_yaw(t + off))
            .collect();
        let max = e.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        eprintln!("  {sec:2} s: {} valid, max |error| {max:.2} °/s", e.len());
    }
    // The heads are Doppler records at the bound (no speckle): 0.08–0.10 °/s on the host,
    // 0.16 °/s in the TCG guest alone, 0.76 °/s with the host busy compiling (plain RMS). On
    // a slower host (Zen 1 EPYC, 2026-12-23) the guest's stalls gave plain 0.5–3.3 °/s;
    // within the slack 0.17 °/s where the simulator kept up (12 of 2800 datagrams late),
    // 5.9 °/s in a run where it did not (1176 late), which still fails. 1 °/s, as the
    // plain RMS had: every check here is at least as lenient as before the slack.
    assert!(n > 300, "{n} valid yaw frames");
    assert!(
        rms_tolerant <= 1.0,
        "yaw rate RMS {rms_tolerant:.3} °/s within ±{SLACK} s (plain {rms:.3} °/s)"
    );
    // The rear head is cut 10–12 s of body time. Where that lies in capture time is read
    // off the capture itself, not the offset: the gap in the rear head's own valid
    // `TLDV_HeadVelocity` frames (the last before it, the first after it). The yaw rate
    // goes invalid within 0.4 s of the last (stale_ms 250 ms + a 20 ms cycle + TCG), stays
    // so until the first (less 0.1 s: the two messages' ticks need not be in order), and
    // is valid again within 0.4 s of it.
    let rear: Vec<f64> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_HeadVelocity" && sig(f, "HeadIndex") == Some(1.0))
        .filter(|f| sig(f, "HeadVxValid") == Some(1.0))
        .filter_map(|f| f["t"].as_f64())
        .map(|t| t - t_first)
        .collect();
    let (last, first) = rear
        .windows(2)
        .map(|w| (w[0], w[1]))
        .max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0)))
        .expect("rear head frames");
    assert!(
        (1.5..2.5).contains(&(first - last)) && (9.0..12.5).contains(&last),
        "the rear head's cut: valid frames at {last:.3} s, then {first:.3} s"
    );
    let (cut_from, cut_to) = (last + 0.4, first - 0.1);
    let cut: Vec<_> = yaw
        .iter()
        .filter(|(t, _, _)| (cut_from..cut_to).contains(t))
        .collect();
    assert!(
        cut.len() > 50 && cut.iter().all(|(_, v, _)| v.is_none()),
        "yaw valid in the cut ({} frames from {cut_from:.3} to {cut_to:.3} s)",
        cut.len()
    );
    let back = yaw
        .iter()
        .find(|(t, v, _)| *t > first && v.is_some())
        .map(|(t, _, _)| *t - first)
        .expect("the yaw rate comes back");
    assert!(back <= 0.4, "yaw rate back {back:.3} s after the head");
    // Page 7: two heads, the rear stale in the cut and ok before it.
    let page7: Vec<(f64, f64, f64)> = frames
        .iter()
        .filter(|f| f["name"] == "TLDV_Quality" && sig(f, "QualityPage") == Some(7.0))
        .map(|f| {
            (
                f["t"].as_f64().unwrap() - t_first,
                sig(f, "HeadCount").unwrap(),
                sig(f, "Head2State").unwrap(),
            )
        })
        .collect();
    assert!(page7.iter().all(|p| p.1 == 2.0), "HeadCount");
    assert!(
        page7
            .iter()
            .filter(|p| (cut_from..cut_to).contains(&p.0))
            .all(|p| p.2 == 1.0),
        "Head2State not stale in the cut"
    );
    assert!(
        page7
            .iter()
            .filter(|p| (3.0..9.5).contains(&p.0))
            .all(|p| p.2 == 0.0),
        "Head2State not ok before the cut"
    );
}
