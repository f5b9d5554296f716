//! Stream framing, recording files and the Doppler CSV form.

use proptest::prelude::*;
use std::io::Cursor;
use tldv::head::protocol::csv::{CsvReader, CsvRow, CsvWriter};
use tldv::head::protocol::recording::{FileInfo, RecordingReader, RecordingWriter, FILE_MAGIC};
use tldv::head::protocol::stream::{read_framed, split_frame, write_framed};
use tldv::head::protocol::{encode_doppler, DopplerBeam, Meta, ProtocolError, MAX_RECORD_LEN};

fn record(seq: u64) -> Vec<u8> {
    let m = Meta {
        sequence: seq,
        timestamp_ns: seq * 1_000_000,
        sample_rate_hz: 1e7,
        n: 1024,
    };
    let b = DopplerBeam {
        frequency_hz: seq as f64 * 1000.0 - 2.5,
        snr_db: 12.0,
        valid: true,
        sign_assumed: false,
    };
    let mut out = Vec::new();
    encode_doppler(&m, &[b, b, b], &mut out).unwrap();
    out
}

#[test]
fn framed_stream_round_trip_and_clean_eof() {
    let mut s = Vec::new();
    for k in 0..3 {
        write_framed(&mut s, &record(k)).unwrap();
    }
    let mut r = Cursor::new(&s);
    let mut buf = Vec::new();
    for k in 0..3 {
        assert!(read_framed(&mut r, &mut buf).unwrap());
        assert_eq!(buf, record(k));
        assert_eq!(
            tldv::head::protocol::decode(&buf).unwrap().header.sequence,
            k
        );
    }
    assert!(!read_framed(&mut r, &mut buf).unwrap(), "clean EOF");

    // split_frame on a growing buffer.
    assert_eq!(split_frame(&s[..3]).unwrap(), None);
    assert_eq!(split_frame(&s[..50]).unwrap(), None);
    let (rec, used) = split_frame(&s).unwrap().unwrap();
    assert_eq!(rec, &record(0)[..]);
    assert_eq!(used, 4 + record(0).len());
}

#[test]
fn framed_stream_errors() {
    let mut s = Vec::new();
    write_framed(&mut s, &record(1)).unwrap();
    let mut buf = Vec::new();
    let e = read_framed(&mut Cursor::new(&s[..30]), &mut buf).unwrap_err();
    assert_eq!(
        e,
        ProtocolError::Truncated {
            what: "framed record",
            need: 100,
            have: 26
        }
    );
    let e = read_framed(&mut Cursor::new(&s[..2]), &mut buf).unwrap_err();
    assert!(matches!(
        e,
        ProtocolError::Truncated {
            need: 4,
            have: 2,
            ..
        }
    ));
    let huge = (MAX_RECORD_LEN as u32 + 1).to_le_bytes();
    let e = read_framed(&mut Cursor::new(&huge), &mut buf).unwrap_err();
    assert!(matches!(e, ProtocolError::Oversized { .. }));
    assert!(split_frame(&huge).is_err());
}

/// A recording header without a sampling mode.
fn info(created_ns: u64, creator: &str) -> FileInfo {
    FileInfo {
        created_ns,
        creator: creator.into(),
        ..Default::default()
    }
}

#[test]
fn recording_round_trip() {
    let info = info(1_700_000_000_000_000_000, "tldv test");
    let mut w = RecordingWriter::new(Vec::new(), &info).unwrap();
    for k in 0..5 {
        w.write(10_000 + k, &record(k)).unwrap();
    }
    assert_eq!(w.entries(), 5);
    let bytes = w.finish().unwrap();
    assert_eq!(&bytes[..8], &FILE_MAGIC);

    let mut r = RecordingReader::new(Cursor::new(&bytes)).unwrap();
    assert_eq!(r.info(), &info);
    let mut k = 0;
    while let Some((t, v)) = r.next_record().unwrap() {
        assert_eq!(t, 10_000 + k);
        assert_eq!(v.header.sequence, k);
        k += 1;
    }
    assert_eq!(k, 5);
}

/// Version 2 carries the sampling text after the creator; version-1 files (offset 22
/// reserved, no sampling text) still read, with an empty sampling text.
#[test]
fn recording_sampling_text_and_version_1_files() {
    let info = FileInfo {
        created_ns: 7,
        creator: "tldv test".into(),
        sampling: "direction = { real-shift = { shift_hz = 2500000.0 } }\n".into(),
    };
    let mut w = RecordingWriter::new(Vec::new(), &info).unwrap();
    w.write(5, &record(0)).unwrap();
    let v2 = w.finish().unwrap();
    assert_eq!(u16::from_le_bytes([v2[8], v2[9]]), 2);
    let mut r = RecordingReader::new(Cursor::new(&v2)).unwrap();
    assert_eq!(r.info(), &info);
    assert_eq!(r.next_record().unwrap().unwrap().0, 5);

    // The same file as version 1 wrote it: no sampling text, header_len 24 + creator.
    let creator = info.creator.as_bytes();
    let mut v1 = b"TLDVREC\0".to_vec();
    v1.extend_from_slice(&1u16.to_le_bytes());
    v1.extend_from_slice(&(24 + creator.len() as u16).to_le_bytes());
    v1.extend_from_slice(&7u64.to_le_bytes());
    v1.extend_from_slice(&(creator.len() as u16).to_le_bytes());
    v1.extend_from_slice(&0u16.to_le_bytes());
    v1.extend_from_slice(creator);
    v1.extend_from_slice(&v2[24 + creator.len() + info.sampling.len()..]);
    let mut r = RecordingReader::new(Cursor::new(&v1)).unwrap();
    assert_eq!(r.info().creator, info.creator);
    assert_eq!(r.info().sampling, "");
    assert_eq!(r.next_record().unwrap().unwrap().0, 5);

    // A sampling length that runs past the header is an error, not a misread.
    let mut bad = v2.clone();
    bad[22] += 1;
    assert!(matches!(
        RecordingReader::new(Cursor::new(&bad)).unwrap_err(),
        ProtocolError::PayloadLength { .. }
    ));
}

#[test]
fn recording_errors() {
    let mut w = RecordingWriter::new(Vec::new(), &info(0, "x")).unwrap();
    w.write(1, &record(0)).unwrap();
    let bytes = w.finish().unwrap();

    let mut bad = bytes.clone();
    bad[0] = b'Y';
    assert!(matches!(
        RecordingReader::new(Cursor::new(&bad)).unwrap_err(),
        ProtocolError::BadMagic { .. }
    ));
    let mut bad = bytes.clone();
    bad[8] = 9;
    assert!(matches!(
        RecordingReader::new(Cursor::new(&bad)).unwrap_err(),
        ProtocolError::UnsupportedVersion { found: 9, .. }
    ));
    assert!(matches!(
        RecordingReader::new(Cursor::new(&bytes[..10])).unwrap_err(),
        ProtocolError::Truncated { .. }
    ));
    // Cut inside the entry: truncated, not a clean end.
    let cut = &bytes[..bytes.len() - 10];
    let mut r = RecordingReader::new(Cursor::new(cut)).unwrap();
    let e = r.next_raw().unwrap_err();
    assert!(matches!(
        e,
        ProtocolError::Truncated {
            what: "recorded record",
            ..
        }
    ));
    assert_eq!(r.entry_number(), 1);
    // A corrupted record inside a well-framed entry is a decode error.
    let mut bad = bytes.clone();
    let last = bad.len() - 1;
    bad[last] ^= 1;
    let mut r = RecordingReader::new(Cursor::new(&bad)).unwrap();
    assert!(matches!(
        r.next_record().unwrap_err(),
        ProtocolError::BadCrc { .. }
    ));
}

#[test]
fn csv_round_trip_with_invalid_cells() {
    let mut w = CsvWriter::new(Vec::new(), 3).unwrap();
    w.write_row(0.0, &[Some(-2616643.791), Some(2616643.791), Some(1.5)])
        .unwrap();
    w.write_row(0.001, &[Some(-1.0), None, Some(2.0)]).unwrap();
    let text = String::from_utf8(w.finish().unwrap()).unwrap();
    assert_eq!(
        text,
        "t_s,f1_hz,f2_hz,f3_hz\n0.000000000,-2616643.791,2616643.791,1.500\n\
         0.001000000,-1.000,,2.000\n"
    );
    let mut r = CsvReader::new(Cursor::new(text)).unwrap();
    assert_eq!(r.beams(), 3);
    let mut row = CsvRow {
        t_s: 0.0,
        freqs_hz: Vec::new(),
    };
    assert!(r.read_row(&mut row).unwrap());
    assert_eq!(
        row.freqs_hz,
        vec![Some(-2616643.791), Some(2616643.791), Some(1.5)]
    );
    assert!(r.read_row(&mut row).unwrap());
    assert_eq!(row.t_s, 0.001);
    assert_eq!(row.freqs_hz, vec![Some(-1.0), None, Some(2.0)]);
    assert!(!r.read_row(&mut row).unwrap());
}

fn csv_error(text: &str) -> String {
    let mut row = CsvRow {
        t_s: 0.0,
        freqs_hz: Vec::new(),
    };
    match CsvReader::new(Cursor::new(text.to_string())) {
        Err(e) => e.to_string(),
        Ok(mut r) => loop {
            match r.read_row(&mut row) {
                Err(e) => break e.to_string(),
                Ok(true) => continue,
                Ok(false) => panic!("no error in {text:?}"),
            }
        },
    }
}

/// A row with no end (`/dev/zero` as CSV) is an error naming its line once it passes
/// `limits::MAX_LINE_BYTES`, not an ever-growing string; a row that is not UTF-8 is an error
/// naming its line.
#[test]
fn csv_lines_are_bounded_and_text() {
    use std::io::Read;
    let mut row = CsvRow {
        t_s: 0.0,
        freqs_hz: Vec::new(),
    };
    let endless = Cursor::new(b"t_s,f1_hz\n0,1\n".to_vec()).chain(std::io::repeat(b'7'));
    let mut r = CsvReader::new(std::io::BufReader::new(endless)).unwrap();
    assert!(r.read_row(&mut row).unwrap());
    let e = r.read_row(&mut row).unwrap_err().to_string();
    assert!(
        e.contains("line 3") && e.contains("limit of 65536 bytes"),
        "{e}"
    );
    let mut r = CsvReader::new(Cursor::new(b"t_s,f1_hz\n0,\xff\n".to_vec())).unwrap();
    let e = r.read_row(&mut row).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("UTF-8"), "{e}");
}

#[test]
fn csv_errors_name_line_and_column() {
    let h = "t_s,f1_hz,f2_hz,f3_hz\n";
    assert_eq!(
        csv_error(&format!("{h}0,1,2,3\n0.1,1,abc,3\n")),
        "CSV line 3, column f2_hz: \"abc\" is not a number"
    );
    assert_eq!(
        csv_error(&format!("{h}0.1,1,NaN,3\n")),
        "CSV line 2, column f2_hz: \"NaN\" is not a finite number"
    );
    assert_eq!(
        csv_error(&format!("{h}0.1,1,2\n")),
        "CSV line 2, column f3_hz: missing column: 3 fields, the header has 4"
    );
    assert!(csv_error(&format!("{h}0.1,1,2,3,4\n")).contains("extra column"));
    assert!(csv_error(&format!("{h},1,2,3\n")).contains("column t_s: time is empty"));
    assert!(csv_error("time,f1_hz\n").contains("expected \"t_s\""));
    assert!(csv_error("t_s,f1_hz,f3_hz\n").contains("expected \"f2_hz\""));
    assert!(csv_error("").contains("empty input"));
}

proptest! {
    /// The CSV reader never panics on arbitrary text.
    #[test]
    fn csv_reader_never_panics(text in "\\PC{0,200}") {
        let mut row = CsvRow { t_s: 0.0, freqs_hz: Vec::new() };
        if let Ok(mut r) = CsvReader::new(Cursor::new(text)) {
            while let Ok(true) = r.read_row(&mut row) {}
        }
    }

    /// The recording reader never panics on arbitrary bytes after a valid magic.
    #[test]
    fn recording_reader_never_panics(tail in proptest::collection::vec(any::<u8>(), 0..200)) {
        let mut bytes = FILE_MAGIC.to_vec();
        bytes.extend_from_slice(&tail);
        if let Ok(mut r) = RecordingReader::new(Cursor::new(bytes)) {
            while let Ok(Some(_)) = r.next_record() {}
        }
    }
}

#[tokio::test]
async fn async_framing_matches_sync() {
    use tldv::head::protocol::asyncio::{read_framed_async, write_framed_async};
    let mut w: Vec<u8> = Vec::new();
    for k in 0..3 {
        write_framed_async(&mut w, &record(k)).await.unwrap();
    }
    let mut sync = Vec::new();
    for k in 0..3 {
        write_framed(&mut sync, &record(k)).unwrap();
    }
    assert_eq!(w, sync, "same bytes as the sync writer");
    let mut r: &[u8] = &w;
    let mut buf = Vec::new();
    for k in 0..3 {
        assert!(read_framed_async(&mut r, &mut buf).await.unwrap());
        assert_eq!(buf, record(k));
    }
    assert!(!read_framed_async(&mut r, &mut buf).await.unwrap());
    let mut cut: &[u8] = &w[..30];
    assert_eq!(
        read_framed_async(&mut cut, &mut buf).await.unwrap_err(),
        ProtocolError::Truncated {
            what: "framed record",
            need: 100,
            have: 26
        }
    );
}
