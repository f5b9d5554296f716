//! Integration tests on real SocketCAN `vcan` interfaces (feature `vcan-tests`).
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
#![cfg(feature = "vcan-tests")]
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
