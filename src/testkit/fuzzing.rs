//! Fuzz entry points: one function per untrusted-input parser, shared by the cargo-fuzz
//! targets in `fuzz/` (nightly, libFuzzer) and by `tests/head/fuzz_corpus.rs`, which replays the
//! committed corpora (`fuzz/corpus/<target>/*`) on stable Rust.
//!
//! Each function takes arbitrary bytes and must never panic; where the parser has an
//! invariant stronger than "no panic" it is asserted here (a decoded record re-encodes to
//! the same bytes, a parsed candump line formats and parses back to the same frame, a valid
//! configuration serialises to a valid, equal configuration). Inputs that pass the parser go
//! on through the downstream gateway code the service would run them through, so a value a
//! parser lets pass but a later stage chokes on is found too.
//!
//! Checksums would stop a fuzzer at the first gate, so targets whose format has one (record
//! CRC-32) use the first input byte as a mode: bit 0 set = fix the checksum(s) before
//! parsing, so mutations reach the checks behind it.

use crate::app::assemble::{build_core, build_encoder, build_pipeline, run_offline_from};
use crate::app::config::Config;
use crate::bus::candump::{format_line, parse_line, CandumpSink, IfaceName, LogRecord};
use crate::bus::queue::Output;
use crate::bus::Timestamp;
use crate::codec::{make_id, CanFrame, Database};
use crate::gateway::head_frames::HeadAssembler;
use crate::head::protocol::record::crc32;
use crate::head::protocol::recording::{
    RecordingEntries, RecordingReader, ENTRY_PREFIX_LEN, FILE_HEADER_FIXED_LEN,
};
use crate::head::protocol::{self, stream::split_frame, CRC_LEN, HEADER_LEN};
use crate::head::sampling::SamplingHeader;
use crate::signals::DEFAULT_DBC;
use crate::tools::dump::{json_value, text_line, Dumper};
use embedded_can::Frame;
use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime};

/// Names of the fuzz targets, as in `fuzz/fuzz_targets/<name>.rs` and `fuzz/corpus/<name>/`.
pub const TARGETS: &[&str] = &[
    "record",
    "recording",
    "candump",
    "dbc",
    "config",
    "head_frame",
];

/// Run the entry point of target `name` on `data`; `false` for an unknown name.
pub fn run(name: &str, data: &[u8]) -> bool {
    match name {
        "record" => record(data),
        "recording" => recording(data),
        "candump" => candump(data),
        "dbc" => dbc(data),
        "config" => config(data),
        "head_frame" => head_frame(data),
        _ => return false,
    }
    true
}

/// The configuration the targets run the gateway with: the embedded default, reading
/// records from a stream (so no simulator scenario overrides the DSP settings).
fn gateway_config() -> &'static Config {
    static CONFIG: OnceLock<Config> = OnceLock::new();
    CONFIG.get_or_init(|| {
        let mut c = Config::embedded_default().unwrap_or_default();
        c.input.source = crate::app::config::InputSource::Stdin;
        c
    })
}

fn default_db() -> &'static Option<Database> {
    static DB: OnceLock<Option<Database>> = OnceLock::new();
    DB.get_or_init(|| Database::from_dbc_str(DEFAULT_DBC).ok())
}

/// An output that formats every frame as a candump line into nothing.
fn null_output() -> Output {
    let sink = CandumpSink::new(std::io::sink(), "vcan0", "fuzz");
    Output::new(Box::new(sink), None, 256, Duration::from_millis(200))
}

/// Rewrite the CRC-32 trailer of `rec` (a whole record) to match its body.
fn fix_record_crc(rec: &mut [u8]) {
    if rec.len() >= HEADER_LEN + CRC_LEN {
        let body = rec.len() - CRC_LEN;
        let crc = crc32(&rec[..body]).to_le_bytes();
        rec[body..].copy_from_slice(&crc);
    }
}

/// One record (a UDP datagram) and the same bytes as a length-prefixed stream.
pub fn record(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut buf = rest.to_vec();
    if mode & 1 == 1 {
        fix_record_crc(&mut buf);
    }
    check_record(&buf);
    // The stream framing (TCP, Unix, stdin): split frames off until one is incomplete.
    let mut at = 0;
    while let Ok(Some((rec, used))) = split_frame(&buf[at..]) {
        let _ = protocol::decode(rec);
        at += used;
    }
}

/// Decode, re-encode (must give the same bytes), read every beam, then run the record
/// through the gateway's record pipeline (DSP for sample records).
fn check_record(bytes: &[u8]) {
    let view = match protocol::decode(bytes) {
        Ok(v) => v,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let mut again = Vec::with_capacity(bytes.len());
    view.encode_into(&mut again);
    assert_eq!(
        again, bytes,
        "re-encoding a decoded record changed its bytes"
    );
    for b in 0..view.beam_count() + 1 {
        if let Some(d) = view.doppler(b) {
            // NaN SNR: "no SNR" (flag bit 2); never infinite.
            assert!(d.frequency_hz.is_finite() && !d.snr_db.is_infinite());
        }
        if let Some(s) = view.samples(b) {
            if let Some(it) = s.real() {
                assert!(it.count() == s.len());
            }
            if let Some(it) = s.complex() {
                assert!(it.count() == s.len());
            }
        }
    }
    let config = gateway_config();
    if let Ok(mut pipeline) = build_pipeline(config, view.beam_count()) {
        if let Ok(m) = pipeline.process(bytes) {
            for b in 0..m.beams {
                assert!(
                    !m.valid[b] || m.doppler_hz[b].is_finite(),
                    "valid beam {b} is not finite: {m:?}"
                );
            }
        }
    }
}

/// Rewrite the CRC of every complete entry of a recording file image.
fn fix_recording_crcs(file: &mut [u8]) {
    if file.len() < FILE_HEADER_FIXED_LEN {
        return;
    }
    let creator = usize::from(u16::from_le_bytes([file[20], file[21]]));
    let mut at = FILE_HEADER_FIXED_LEN + creator;
    while at + ENTRY_PREFIX_LEN <= file.len() {
        let l = &file[at + 8..at + 12];
        let len = u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize;
        let start = at + ENTRY_PREFIX_LEN;
        let Some(end) = start.checked_add(len).filter(|e| *e <= file.len()) else {
            return;
        };
        fix_record_crc(&mut file[start..end]);
        at = end;
    }
}

/// A recording file image: the reader, then the whole gateway on the head clock (what
/// `tldv run` with `file:REC` and `pace = "fast"` does), frames into a candump sink.
pub fn recording(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut file = rest.to_vec();
    if mode & 1 == 1 {
        fix_recording_crcs(&mut file);
    }
    let Ok(reader) = RecordingReader::new(file.as_slice()) else {
        return;
    };
    // The header's sampling text: parsed, and when it is a mode, the run uses it (as a
    // `file:` input would in place of the default `dsp.direction`).
    let mut config = std::borrow::Cow::Borrowed(gateway_config());
    if let Ok(Some(sampling)) = SamplingHeader::from_header_text(&reader.info().sampling) {
        let c = config.to_mut();
        sampling.apply(&mut c.dsp.direction, &mut c.input.sign_pattern);
    }
    let mut entries = RecordingEntries::new(reader, "<fuzz input>");
    let mut n = 0u64;
    let summary = run_offline_from(
        &config,
        |buf| {
            let r = entries.next_into(buf);
            n += u64::from(r.is_some());
            r
        },
        null_output(),
    );
    if let Ok(s) = summary {
        assert_eq!(
            s.measurements + s.malformed + s.held_back,
            n,
            "every entry is a measurement, counted as malformed, or held back by the \
             head-clock check"
        );
    }
}

/// Lines of a `candump -L` log: parse, format back, parse again (same record), and decode
/// each frame with `tldv dump`'s DBC decoder (text and JSON).
pub fn candump(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let mut dumper = default_db().clone().map(Dumper::new);
    for (i, line) in text.lines().enumerate() {
        let Ok(rec) = parse_line(line, i + 1) else {
            continue;
        };
        let again = format_line(rec.t, rec.iface.as_str(), &rec.frame);
        match parse_line(&again, i + 1) {
            Ok(back) => assert_eq!(back, rec, "{line:?} formatted as {again:?}"),
            Err(e) => panic!("{line:?} formatted as {again:?}, which does not parse: {e}"),
        }
        if let Some(d) = dumper.as_mut() {
            let r = d.process(&rec);
            let _ = text_line(&r);
            let _ = json_value(&r).to_string();
        }
    }
}

/// A DBC file: load and compile; a database that compiles is exercised (every message
/// built, each signal encoded at its limits and NaN and decoded, E2E protection, the
/// gateway's requirement checks, `tldv dump`'s decoder).
pub fn dbc(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let db = match Database::from_dbc_str(&text) {
        Ok(db) => db,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    for m in db.messages() {
        let mut frame = m.new_frame();
        for s in &m.signals {
            for v in [s.phys_lo, s.phys_hi, 0.0, f64::NAN, f64::INFINITY, -1e300] {
                let _ = s.encode(frame.data_mut(), v);
                let _ = s.decode(frame.data());
            }
            let _ = s.choice(s.decode_raw(frame.data()));
        }
        m.protect(frame.data_mut(), 5);
        let _ = m.crc_ok(frame.data());
        let _ = m.counter(frame.data());
        if let Ok(mux) = m.check_payload(frame.data()) {
            for s in m.active_signals(mux) {
                let _ = s.decode(frame.data());
            }
        }
    }
    let _ = crate::signals::HeadDopplerDecoder::new(&db);
    let _ = crate::signals::GatewayEncoder::new(db.clone());
    let Some(iface) = IfaceName::new("vcan0") else {
        return;
    };
    let frames: Vec<CanFrame> = db.messages().iter().map(|m| m.new_frame()).collect();
    let mut dumper = Dumper::new(db);
    for frame in frames {
        let rec = LogRecord {
            t: Timestamp::default(),
            iface,
            frame,
        };
        let _ = text_line(&dumper.process(&rec));
    }
}

/// A configuration file: parse and validate; a valid one must serialise to TOML that loads
/// back to an equal configuration (what `tldv check` prints must be loadable).
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let c = match Config::from_toml(text, "fuzz.toml") {
        Ok(c) => c,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let _ = c.hash32();
    let out = match toml::to_string(&c) {
        Ok(s) => s,
        Err(e) => panic!("a valid config does not serialise: {e}"),
    };
    match Config::from_toml(&out, "fuzz.toml") {
        Ok(back) => assert_eq!(back, c, "config changed through TOML:\n{out}"),
        Err(e) => panic!("a valid config serialises to an invalid one: {e}\n{out}"),
    }
}

/// `TLDV_HeadDoppler` frames from a CAN head: assembled into measurements and run through
/// the gateway (tracker, schedule, encoder, output). Input: a sequence of frames, each
/// `[sel, dt_ms, data…]`: `sel` bit 7 = use another ID (next 2 bytes), bits 0..4 = payload
/// length code (0..=8, then the FD lengths 12 … 64), `dt_ms` the time since the previous one.
pub fn head_frame(data: &[u8]) {
    let Some(db) = default_db() else { return };
    let Ok(mut asm) = HeadAssembler::new(db) else {
        return;
    };
    let config = gateway_config();
    let Ok((encoder, _)) = build_encoder(config) else {
        return;
    };
    let start = Instant::now();
    let Ok(mut core) = build_core(
        config,
        encoder,
        null_output(),
        start,
        SystemTime::UNIX_EPOCH,
    ) else {
        return;
    };
    let Some(head_id) = db
        .message_by_name(crate::signals::HEAD_DOPPLER)
        .map(|m| m.id)
    else {
        return;
    };
    const LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    let mut t = start;
    let mut rest = data;
    while let [sel, dt, tail @ ..] = rest {
        rest = tail;
        t += Duration::from_millis(u64::from(*dt));
        let mut id = head_id;
        if sel & 0x80 != 0 {
            let [a, b, tail @ ..] = rest else { return };
            rest = tail;
            id = make_id(u32::from(u16::from_le_bytes([*a, *b])) & 0x7ff, false).unwrap_or(id);
        }
        let len = LENGTHS[usize::from(sel & 0x0f)];
        if rest.len() < len {
            return;
        }
        let (payload, tail) = rest.split_at(len);
        rest = tail;
        let Some(frame) = CanFrame::new_data(id, payload) else {
            continue;
        };
        let ns = t.duration_since(start).as_nanos() as u64;
        match asm.push(&frame, ns) {
            Ok(Some(m)) => core.on_measurement(&m, t),
            Ok(None) => {}
            Err(e) => core.on_malformed(&e, t),
        }
        while let Some(d) = core.next_deadline().filter(|d| *d <= t) {
            if core.tick(d).is_err() {
                return;
            }
        }
    }
}
