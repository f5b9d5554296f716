//! Golden-file tests of `tldv dump` (text and JSON) on a log written by the gateway's own
//! encoder and candump sink, with anomalies spliced in: a corrupted CRC, a lost frame
//! (counter jump), a late frame (cycle violation), a short frame, unknown IDs.
//!
//! Set `UPDATE_GOLDEN=1` to rewrite the files under `tests/golden/` after a deliberate change.

use crate::common::{
    assert_ok, json_lines, repo_path, tldv, tldv_ok, tldv_with_stdin, venv_script,
};
use serde_json::Value;
use std::path::PathBuf;
use tldv::bus::candump::{format_line, parse_line, CandumpSink};
use tldv::bus::{FrameSink, Timestamp};
use tldv::codec::{make_id, CanFrame};
use tldv::signals::*;

fn golden(name: &str) -> PathBuf {
    repo_path("tests/golden").join(name)
}

fn check_golden(name: &str, actual: &str) {
    let path = golden(name);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, actual).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (run with UPDATE_GOLDEN=1 to create)",
            path.display()
        )
    });
    if want != actual {
        let first = want.lines().zip(actual.lines()).position(|(a, b)| a != b);
        panic!(
            "{} differs from the output (first differing line {:?}); UPDATE_GOLDEN=1 rewrites it\n--- want\n{want}\n--- got\n{actual}",
            path.display(),
            first.map(|i| i + 1)
        );
    }
}

fn signals(t: usize) -> GatewaySignals {
    let k = t as f64;
    let mut s = GatewaySignals::default();
    s.velocity = VelocitySignals {
        vx: Some(15.0 + 0.01 * k),
        vy: Some(-0.25),
        vz: None,
        vz_assumed: true,
    };
    s.angles = AngleSignals {
        slip_deg: Some(-0.95),
        pitch_deg: Some(1.5),
        speed_mps: Some(15.002),
    };
    s.quality = QualitySignals {
        beam_snr_db: [Some(31.25), Some(28.0), None],
        beam_valid: [true, true, false],
        sigma_vx: Some(0.004),
        sigma_vy: Some(0.006),
        sigma_vz: None,
        state: SensorState::Degraded,
        input_age_ms: 3.4,
        frames_dropped: 2,
        sequence_gaps: 1,
        malformed_inputs: 2,
        rejected_senders: 3,
        sign_assumed: true,
        beam_line_width_hz: [Some(73_400.0), Some(71_900.0), None],
        ambiguity: AmbiguitySignals {
            state: 2,
            basis: 1,
            last_refusal: 2,
            implausible: 17,
            ambiguous: 3,
            locks_lost: 1,
        },
        head_clock: tldv::signals::HeadClockSignals {
            jumps_ahead: 2,
            jumps_back: 1,
            reboots: 1,
            stalls: 4,
        },
    };
    s.doppler = [
        DopplerSignal {
            hz: Some(-7_701_234.0),
            snr_db: Some(31.25),
        },
        DopplerSignal {
            hz: Some(7_712_001.0),
            snr_db: Some(28.0),
        },
        DopplerSignal {
            hz: None,
            snr_db: None,
        },
    ];
    s.distance_m = 1234.567 + 0.15 * k;
    s.info = InfoSignals {
        sw_version: (0, 1, 0),
        config_hash: 0xDEAD_BEEF,
        alpha_deg: 55.0,
        theta_deg: 45.0,
        wavelength_nm: 1550.0,
    };
    s
}

/// 0.2 s of gateway output on the DBC's cycle times, as the gateway writes it.
fn gateway_log() -> String {
    let mut enc = GatewayEncoder::from_default_dbc().unwrap();
    let mut sink = CandumpSink::new(Vec::new(), "vcan0", "memory");
    let mut buf = FrameBuf::new();
    let t0 = 1_700_000_000u64;
    for ms in (0..200u32).step_by(10) {
        // Frames of one tick go out 100 µs apart, in kind order.
        let mut n = 0u32;
        for kind in MessageKind::ALL {
            // Cyclic messages only (TLDV_VelocityRaw is sent on measurement).
            let Some(cycle) = enc.cycle_time_ms(kind).filter(|c| *c > 0) else {
                continue;
            };
            if ms % cycle != 0 {
                continue;
            }
            enc.encode(kind, &signals(ms as usize / 10), &mut buf)
                .unwrap();
            for f in buf.frames() {
                let at = Timestamp {
                    secs: t0,
                    micros: ms * 1000 + n * 100,
                };
                n += 1;
                sink.send(f, at).unwrap();
            }
        }
    }
    String::from_utf8(sink.into_inner()).unwrap()
}

/// The gateway log with anomalies spliced in.
fn anomalous_log() -> String {
    let mut lines: Vec<String> = gateway_log().lines().map(str::to_string).collect();
    let velocity: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].contains(" 300#"))
        .collect();
    // Flip a payload bit of the 3rd velocity frame: CRC error.
    let i = velocity[2];
    let mut r = parse_line(&lines[i], 1).unwrap();
    r.frame.data_mut()[3] ^= 0x01;
    lines[i] = format_line(r.t, "vcan0", &r.frame);
    // Drop the 5th velocity frame: counter jump and a 20 ms gap on the 6th.
    lines.remove(velocity[4]);
    // Delay the 8th velocity frame by 9 ms: late (19 ms > 15 ms), and the next one early.
    let i = velocity[7] - 1;
    let mut r = parse_line(&lines[i], 1).unwrap();
    r.t.micros += 9000;
    lines[i] = format_line(r.t, "vcan0", &r.frame);
    let id = |raw, ext| make_id(raw, ext).unwrap();
    let t = Timestamp {
        secs: 1_700_000_000,
        micros: 199_900,
    };
    lines.push(format_line(
        t,
        "vcan0",
        &CanFrame::new_data(id(0x123, false), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
    ));
    lines.push(format_line(
        t,
        "vcan0",
        &CanFrame::new_fd(id(0x1ABC_DEF0, true), &[0x11; 12], true).unwrap(),
    ));
    lines.push(format_line(
        t,
        "vcan0",
        &CanFrame::new_data(id(0x300, false), &[0x85, 0x10]).unwrap(),
    ));
    // A head input frame (beam 2, +7.25 MHz, SNR 30 dB, valid, counter 5) and a bad mux.
    lines.push(format!("({t}) can1 306#5150A06E00A00100"));
    lines.push(format!("({t}) can1 306#0F00000000000000"));
    lines.join("\n") + "\n"
}

fn run_dump(args: &[&str]) -> String {
    String::from_utf8(tldv_ok(&[&["dump"], args].concat()).stdout).unwrap()
}

#[test]
fn golden_input_log_is_what_the_gateway_writes() {
    check_golden("dump_input.log", &anomalous_log());
}

#[test]
fn golden_text_output() {
    let got = run_dump(&["--log", golden("dump_input.log").to_str().unwrap()]);
    check_golden("dump_text.out", &got);
    // The spliced anomalies are reported (a golden file could hide their absence).
    assert!(got.contains("[e2e crc_error]"));
    assert!(got.contains("[e2e counter_jump: "));
    assert!(got.contains("[cycle 19.0 ms, expected 10 ms]"));
    assert!(got.contains("123#DEADBEEF <unknown>"));
    assert!(got.contains("[error: TLDV_Velocity: frame has 2 bytes, message needs 8]"));
    assert!(got.contains("Head2_Freq=7250000 Hz Head2_Snr=30.00 dB Head2_Valid=1"));
    assert!(
        got.contains("[error: TLDV_HeadDoppler: multiplexer value 15 is not defined in the DBC]")
    );
}

#[test]
fn golden_json_output_and_stdin() {
    let log = std::fs::read(golden("dump_input.log")).unwrap();
    let out = tldv_with_stdin(&["dump", "--json", "-"], &log);
    assert_ok(&out, "tldv dump --json -");
    let got = String::from_utf8(out.stdout).unwrap();
    check_golden("dump_json.out", &got);
    let rows: Vec<Value> = got
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), log.iter().filter(|&&b| b == b'\n').count());
    for r in &rows {
        for k in ["t", "id", "name", "signals", "e2e"] {
            assert!(r.get(k).is_some(), "key {k} missing in {r}");
        }
    }
    let e2e: Vec<&str> = rows.iter().filter_map(|r| r["e2e"].as_str()).collect();
    assert!(e2e.contains(&"crc_error") && e2e.contains(&"counter_jump") && e2e.contains(&"ok"));
    assert!(rows.iter().any(|r| r["name"].is_null() && r["id"] == 0x123));
    let v = rows.iter().find(|r| r["name"] == "TLDV_Velocity").unwrap();
    assert_eq!(v["signals"]["Vx"], 15.0);
    assert_eq!(v["signals"]["VzValid"], 0);
    assert_eq!(v["signals"]["Velocity_Counter"], 0);
}

#[test]
fn bad_log_line_is_reported_with_its_number() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.log");
    std::fs::write(&p, "(1700000000.000000) vcan0 123#00\nnot a frame\n").unwrap();
    let out = tldv(&["dump", "--log", p.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 2"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("123#00 <unknown>"));
}

#[test]
fn gateway_log_decodes_the_same_with_cantools_and_tldv_dump() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("gw.log");
    std::fs::write(&p, gateway_log()).unwrap();
    let ours: Vec<Value> = run_dump(&["--json", "--log", p.to_str().unwrap()])
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let theirs = json_lines(&venv_script(
        "dbc_cantools.py",
        &[
            "decode",
            repo_path("dbc/tldv.dbc").to_str().unwrap(),
            p.to_str().unwrap(),
        ],
    ));
    assert_eq!(ours.len(), theirs.len());
    for (o, t) in ours.iter().zip(&theirs) {
        assert_eq!(o["e2e"].as_str().unwrap_or("ok"), "ok", "{o}");
        let (os, ts) = (
            o["signals"].as_object().unwrap(),
            t["signals"].as_object().unwrap(),
        );
        assert_eq!(os.len(), ts.len(), "{o} vs {t}");
        for (k, v) in os {
            // NA signals are null in tldv dump; cantools shows the raw NA value instead.
            let Some(ov) = v.as_f64() else { continue };
            let tv = ts[k].as_f64().unwrap();
            // tldv dump rounds to the signal's decimals, which are exact for its step:
            // agreement to 1e-9 (relative) is float noise only.
            assert!(
                (ov - tv).abs() <= 1e-9 * tv.abs().max(1.0),
                "{k}: tldv {ov} cantools {tv}"
            );
        }
    }
}

#[test]
fn no_source_says_what_to_give() {
    let out = tldv(&["dump"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--log FILE") && err.contains("stdin"), "{err}");
}

#[test]
fn dbc_flag_overrides_the_built_in_dbc() {
    let log = golden("dump_input.log");
    let features = golden("features.dbc");
    let got = run_dump(&[
        "--dbc",
        features.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    // None of tldv's IDs are in the feature DBC: every frame is shown raw.
    assert!(got.lines().all(|l| l.ends_with("<unknown>")), "{got}");
}
