//! Record codec: round trips, every error kind, and arbitrary bytes never panic.

use num_complex::Complex;
use proptest::prelude::*;
use tldv::head::protocol::record::{crc32, DOPPLER_BEAM_LEN};
use tldv::head::protocol::{
    decode, encode_doppler, encode_samples, DopplerBeam, Meta, ProtocolError, RecordKind,
    SampleData, SampleFormat, HEADER_LEN, MAX_BEAMS,
};

fn meta(n: u32) -> Meta {
    Meta {
        sequence: 0x0102_0304_0506_0708,
        timestamp_ns: 123_456_789_012,
        sample_rate_hz: 10.0e6,
        n,
    }
}

fn beams3() -> Vec<DopplerBeam> {
    vec![
        DopplerBeam {
            frequency_hz: -4.1e6,
            snr_db: 20.0,
            valid: true,
            sign_assumed: false,
        },
        DopplerBeam {
            frequency_hz: 4.2e6,
            snr_db: -3.5,
            valid: false,
            sign_assumed: true,
        },
        DopplerBeam {
            frequency_hz: 0.0,
            snr_db: 0.0,
            valid: true,
            sign_assumed: true,
        },
    ]
}

fn doppler_bytes() -> Vec<u8> {
    let mut out = Vec::new();
    encode_doppler(&meta(1024), &beams3(), &mut out).unwrap();
    out
}

/// Rewrite the CRC trailer after tampering with the body, so a later check is reached.
fn fix_crc(b: &mut [u8]) {
    let end = b.len() - 4;
    let crc = crc32(&b[..end]);
    b[end..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn doppler_round_trip() {
    let bytes = doppler_bytes();
    let v = decode(&bytes).unwrap();
    assert_eq!(v.header.kind, RecordKind::Doppler);
    assert_eq!(v.header.format, SampleFormat::None);
    assert_eq!(v.header.sequence, 0x0102_0304_0506_0708);
    assert_eq!(v.header.timestamp_ns, 123_456_789_012);
    assert_eq!(v.header.sample_rate_hz, 10.0e6);
    assert_eq!(v.header.n, 1024);
    assert_eq!(v.doppler_beams().collect::<Vec<_>>(), beams3());
    assert_eq!(v.doppler(1), Some(beams3()[1]));
    assert_eq!(v.doppler(3), None);
    assert!(v.samples(0).is_none());
    let mut again = Vec::new();
    v.encode_into(&mut again);
    assert_eq!(again, bytes);
}

#[test]
fn sample_round_trips_all_formats() {
    let n = 5usize;
    let nb = 3usize;
    let re: Vec<f32> = (0..n * nb).map(|i| i as f32 * 0.5 - 3.0).collect();
    let ri: Vec<i16> = (0..n * nb).map(|i| (i as i16 - 7) * 1000).collect();
    let cf: Vec<Complex<f32>> = re.iter().map(|&x| Complex::new(x, -2.0 * x)).collect();
    let ci: Vec<Complex<i16>> = ri.iter().map(|&x| Complex::new(x, x / 2)).collect();
    let mut buf = Vec::new();
    let m = meta(n as u32);

    encode_samples(&m, nb, SampleData::F32(&re), &mut buf).unwrap();
    let v = decode(&buf).unwrap();
    assert_eq!(v.header.kind, RecordKind::RealSamples);
    let mut got = Vec::new();
    for b in 0..nb {
        got.extend(v.samples(b).unwrap().real().unwrap());
    }
    assert_eq!(got, re);
    assert!(v.samples(0).unwrap().complex().is_none());

    buf.clear();
    encode_samples(&m, nb, SampleData::I16(&ri), &mut buf).unwrap();
    let v = decode(&buf).unwrap();
    let mut out = vec![0f32; n];
    assert_eq!(v.samples(2).unwrap().copy_real_into(&mut out), Some(n));
    let want: Vec<f32> = ri[2 * n..].iter().map(|&x| f32::from(x)).collect();
    assert_eq!(out, want);

    buf.clear();
    encode_samples(&m, nb, SampleData::Cf32(&cf), &mut buf).unwrap();
    let v = decode(&buf).unwrap();
    assert_eq!(v.header.kind, RecordKind::IqSamples);
    let got: Vec<_> = (0..nb)
        .flat_map(|b| v.samples(b).unwrap().complex().unwrap().collect::<Vec<_>>())
        .collect();
    assert_eq!(got, cf);

    buf.clear();
    encode_samples(&m, nb, SampleData::Ci16(&ci), &mut buf).unwrap();
    let v = decode(&buf).unwrap();
    let mut out = vec![Complex::new(0f32, 0.0); n];
    assert_eq!(v.samples(1).unwrap().copy_complex_into(&mut out), Some(n));
    let want: Vec<_> = ci[n..2 * n]
        .iter()
        .map(|c| Complex::new(f32::from(c.re), f32::from(c.im)))
        .collect();
    assert_eq!(out, want);
    assert_eq!(v.samples(1).unwrap().len(), n);
}

#[test]
fn encoder_appends_and_reuses_the_buffer() {
    let mut buf = Vec::with_capacity(4096);
    let cap = buf.capacity();
    let a = encode_doppler(&meta(1), &beams3(), &mut buf).unwrap();
    let b = encode_doppler(&meta(1), &beams3(), &mut buf).unwrap();
    assert_eq!(a, HEADER_LEN + 3 * DOPPLER_BEAM_LEN + 4);
    assert_eq!(buf.len(), a + b);
    assert_eq!(buf.capacity(), cap, "no reallocation for records that fit");
    assert_eq!(decode(&buf[a..]).unwrap().header.beam_count, 3);
}

#[test]
fn truncated_names_need_and_have() {
    let b = doppler_bytes();
    assert_eq!(
        decode(&b[..20]),
        Err(ProtocolError::Truncated {
            what: "record header",
            need: 52,
            have: 20
        })
    );
    let e = decode(&b[..b.len() - 1]).unwrap_err();
    assert_eq!(
        e,
        ProtocolError::Truncated {
            what: "record",
            need: b.len(),
            have: b.len() - 1
        }
    );
    assert!(e.to_string().contains("need 100 bytes, have 99"), "{e}");
}

#[test]
fn trailing_bytes_are_a_length_error() {
    let mut b = doppler_bytes();
    b.push(0);
    assert!(matches!(
        decode(&b),
        Err(ProtocolError::PayloadLength { .. })
    ));
}

#[test]
fn bad_magic_version_header_len() {
    let mut b = doppler_bytes();
    b[0] = b'X';
    let e = decode(&b).unwrap_err();
    assert!(matches!(e, ProtocolError::BadMagic { .. }));
    assert!(e.to_string().contains("bad magic"), "{e}");

    let mut b = doppler_bytes();
    b[4] = 2;
    assert_eq!(
        decode(&b),
        Err(ProtocolError::UnsupportedVersion {
            what: "record",
            found: 2,
            supported: 1
        })
    );

    let mut b = doppler_bytes();
    b[8] = 40;
    assert_eq!(
        decode(&b),
        Err(ProtocolError::BadHeaderLength { found: 40 })
    );
}

#[test]
fn wrong_crc_reports_both_values() {
    let mut b = doppler_bytes();
    b[60] ^= 0x40;
    match decode(&b) {
        Err(ProtocolError::BadCrc { expected, got }) => assert_ne!(expected, got),
        other => panic!("expected BadCrc, got {other:?}"),
    }
}

#[test]
fn wrong_counts_and_codes() {
    let mut b = doppler_bytes();
    b[6] = 0;
    assert_eq!(decode(&b), Err(ProtocolError::BadBeamCount(0)));
    b[6] = 9;
    assert_eq!(decode(&b), Err(ProtocolError::BadBeamCount(9)));

    let mut b = doppler_bytes();
    b[5] = 7;
    assert_eq!(decode(&b), Err(ProtocolError::UnknownKind(7)));
    let mut b = doppler_bytes();
    b[7] = 9;
    assert_eq!(decode(&b), Err(ProtocolError::UnknownFormat(9)));
    let mut b = doppler_bytes();
    b[7] = 3; // ci16 in a Doppler record
    assert!(matches!(
        decode(&b),
        Err(ProtocolError::FormatMismatch { .. })
    ));

    // Beam count 2 while the payload holds 3 beams: names both lengths.
    let mut b = doppler_bytes();
    b[6] = 2;
    let e = decode(&b).unwrap_err();
    assert_eq!(
        e,
        ProtocolError::PayloadLength {
            found: 48,
            expected: 32,
            why: "2 beams × 16 bytes (Doppler)".into()
        }
    );

    // Samples: N disagreeing with the payload length.
    let s = vec![Complex::new(1i16, 2); 8];
    let mut b = Vec::new();
    encode_samples(&meta(4), 2, SampleData::Ci16(&s), &mut b).unwrap();
    b[40] = 5;
    let e = decode(&b).unwrap_err();
    assert!(
        e.to_string()
            .contains("does not match 40 implied by 2 beams × 5 samples × 4 bytes (ci16)"),
        "{e}"
    );
    b[40] = 0;
    assert_eq!(decode(&b), Err(ProtocolError::BadSampleCount(0)));
}

/// A source that gives no SNR (serial lines): a NaN SNR is written as flag bit 2 with the
/// field 0, reads back NaN, and re-encodes to the same bytes; the flag with a non-zero field,
/// and a NaN in the field without the flag, are refused.
#[test]
fn no_snr_is_flag_bit_2_and_reads_back_nan() {
    let mut beams = beams3();
    beams[1].snr_db = f32::NAN;
    let mut b = Vec::new();
    encode_doppler(&meta(1024), &beams, &mut b).unwrap();
    let at = HEADER_LEN + DOPPLER_BEAM_LEN; // beam 2
    assert_eq!(b[at + 12] & 0x04, 0x04);
    assert_eq!(&b[at + 8..at + 12], &[0, 0, 0, 0]);
    let v = decode(&b).unwrap();
    assert!(v.doppler(1).unwrap().snr_db.is_nan());
    assert_eq!(v.doppler(0).unwrap().snr_db, beams3()[0].snr_db);
    let mut again = Vec::new();
    v.encode_into(&mut again);
    assert_eq!(again, b);

    let mut bad = b.clone();
    bad[at + 8..at + 12].copy_from_slice(&5.0f32.to_le_bytes());
    fix_crc(&mut bad);
    assert!(matches!(decode(&bad), Err(ProtocolError::Reserved { .. })));
    let mut bad = doppler_bytes();
    bad[at + 8..at + 12].copy_from_slice(&f32::NAN.to_le_bytes());
    fix_crc(&mut bad);
    assert!(matches!(
        decode(&bad),
        Err(ProtocolError::NonFiniteSnr { beam: 2, .. })
    ));
    beams[1].snr_db = f32::INFINITY;
    assert!(encode_doppler(&meta(1024), &beams, &mut Vec::new()).is_err());
}

#[test]
fn nan_doppler_snr_and_samples_are_rejected() {
    let mut b = doppler_bytes();
    let at = HEADER_LEN + DOPPLER_BEAM_LEN; // beam 2's frequency
    b[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    fix_crc(&mut b);
    assert!(matches!(
        decode(&b),
        Err(ProtocolError::NonFiniteDoppler { beam: 2, .. })
    ));

    let mut b = doppler_bytes();
    b[HEADER_LEN + 8..HEADER_LEN + 12].copy_from_slice(&f32::INFINITY.to_le_bytes());
    fix_crc(&mut b);
    assert!(matches!(
        decode(&b),
        Err(ProtocolError::NonFiniteSnr { beam: 1, .. })
    ));

    let mut b = doppler_bytes();
    b[HEADER_LEN + 12] = 0x80;
    fix_crc(&mut b);
    assert!(matches!(decode(&b), Err(ProtocolError::Reserved { .. })));

    let mut bad = beams3();
    bad[2].frequency_hz = f64::NAN;
    let mut out = Vec::new();
    assert!(matches!(
        encode_doppler(&meta(0), &bad, &mut out),
        Err(ProtocolError::NonFiniteDoppler { beam: 3, .. })
    ));
    assert!(out.is_empty(), "nothing appended on error");

    let mut s = vec![0.5f32; 6];
    s[4] = f32::NAN;
    assert_eq!(
        encode_samples(&meta(3), 2, SampleData::F32(&s), &mut out),
        Err(ProtocolError::NonFiniteSample { beam: 2, index: 1 })
    );
    // And on the decode side, for data that did not come from our encoder.
    s[4] = 1.0;
    encode_samples(&meta(3), 2, SampleData::F32(&s), &mut out).unwrap();
    let at = HEADER_LEN + 4 * 4;
    out[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    fix_crc(&mut out);
    assert_eq!(
        decode(&out),
        Err(ProtocolError::NonFiniteSample { beam: 2, index: 1 })
    );
}

#[test]
fn encoder_rejects_bad_inputs() {
    let mut out = Vec::new();
    assert_eq!(
        encode_doppler(&meta(0), &[], &mut out),
        Err(ProtocolError::BadBeamCount(0))
    );
    let many = vec![beams3()[0]; MAX_BEAMS + 1];
    assert_eq!(
        encode_doppler(&meta(0), &many, &mut out),
        Err(ProtocolError::BadBeamCount(9))
    );
    // A Doppler record's n (the block length) is 1 ..= 2²⁰ like a sample record's: n = 0
    // and n = 2³¹ were accepted by both sides.
    for n in [0, (1 << 20) + 1, 1 << 31] {
        assert_eq!(
            encode_doppler(&meta(n), &beams3(), &mut out),
            Err(ProtocolError::BadSampleCount(u64::from(n)))
        );
        let mut b = Vec::new();
        encode_doppler(&meta(1024), &beams3(), &mut b).unwrap();
        b[40..44].copy_from_slice(&n.to_le_bytes());
        fix_crc(&mut b);
        assert_eq!(
            decode(&b).map(|_| ()),
            Err(ProtocolError::BadSampleCount(u64::from(n)))
        );
    }
    assert!(out.is_empty());
    let mut ok = Vec::new();
    encode_doppler(&meta(1 << 20), &beams3(), &mut ok).unwrap();
    encode_doppler(&meta(1), &beams3(), &mut ok).unwrap();
    let s = vec![0i16; 7];
    assert!(matches!(
        encode_samples(&meta(4), 2, SampleData::I16(&s), &mut out),
        Err(ProtocolError::PayloadLength { .. })
    ));
    let mut m = meta(4);
    m.sample_rate_hz = 0.0;
    assert_eq!(
        encode_samples(&m, 2, SampleData::I16(&[0; 8]), &mut out),
        Err(ProtocolError::BadSampleRate(0.0))
    );
    assert!(out.is_empty());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Arbitrary bytes: never a panic; whatever decodes re-encodes to the same bytes.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        if let Ok(v) = decode(&bytes) {
            let mut again = Vec::new();
            v.encode_into(&mut again);
            prop_assert_eq!(again, bytes);
        }
    }

    /// Valid records with corrupted bytes: never a panic, and a flipped bit is always caught
    /// (CRC-32 detects every single-bit error).
    #[test]
    fn single_bit_flips_are_caught(pos in 0usize..100, bit in 0u8..8) {
        let mut b = doppler_bytes();
        b[pos] ^= 1 << bit;
        prop_assert!(decode(&b).is_err());
    }

    /// Structured records with a random header tail and payload: a valid header with a
    /// fixed-up CRC decodes, and any decoded record re-encodes identically.
    #[test]
    fn fuzzed_headers_with_good_crc(
        kind in 0u8..5, beams in 0u8..10, format in 0u8..6, n in 0u32..6,
        payload in proptest::collection::vec(any::<u8>(), 0..200),
        seq in any::<u64>(), ts in any::<u64>(), fs in any::<f64>(),
    ) {
        let mut b = Vec::new();
        b.extend_from_slice(b"TLDV");
        b.extend_from_slice(&[1, kind, beams, format]);
        b.extend_from_slice(&48u16.to_le_bytes());
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&ts.to_le_bytes());
        b.extend_from_slice(&fs.to_le_bytes());
        b.extend_from_slice(&n.to_le_bytes());
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&payload);
        b.extend_from_slice(&[0; 4]);
        fix_crc(&mut b);
        if let Ok(v) = decode(&b) {
            let mut again = Vec::new();
            v.encode_into(&mut again);
            prop_assert_eq!(again, b);
        }
    }

    /// Any finite Doppler record round-trips exactly.
    #[test]
    fn doppler_round_trip_prop(
        f in proptest::collection::vec((-1e9f64..1e9, -50f32..80.0, any::<bool>(), any::<bool>()), 1..=8),
        seq in any::<u64>(), ts in any::<u64>(),
    ) {
        let beams: Vec<DopplerBeam> = f.iter().map(|&(frequency_hz, snr_db, valid, sign_assumed)| {
            DopplerBeam { frequency_hz, snr_db, valid, sign_assumed }
        }).collect();
        let m = Meta { sequence: seq, timestamp_ns: ts, sample_rate_hz: 1e7, n: 1024 };
        let mut b = Vec::new();
        encode_doppler(&m, &beams, &mut b).unwrap();
        let v = decode(&b).unwrap();
        prop_assert_eq!(v.doppler_beams().collect::<Vec<_>>(), beams);
        prop_assert_eq!(v.header.sequence, seq);
        prop_assert_eq!(v.header.timestamp_ns, ts);
    }
}

#[test]
fn reserved_fields_and_sample_rate_are_checked() {
    // The Doppler sample with `bytes` written at `at`, its CRC fixed: what `decode` says.
    let patched = |at: usize, bytes: &[u8]| {
        let mut b = doppler_bytes();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        fix_crc(&mut b);
        decode(&b).map(|_| ())
    };
    let reserved = |what, value| Err(ProtocolError::Reserved { what, value });
    assert_eq!(patched(10, &[1]), reserved("header bytes 10..12", 1));
    assert_eq!(
        patched(47, &[0x80]),
        reserved("header bytes 44..48", 0x8000_0000)
    );
    assert!(matches!(
        patched(32, &f64::NAN.to_le_bytes()),
        Err(ProtocolError::BadSampleRate(_))
    ));
    // Beam padding.
    assert!(matches!(
        patched(HEADER_LEN + 14, &[1]),
        Err(ProtocolError::Reserved { .. })
    ));
}

#[test]
fn oversized_input_is_rejected_before_parsing() {
    let big = vec![0u8; tldv::head::protocol::MAX_RECORD_LEN + 1];
    assert!(matches!(
        decode(&big),
        Err(ProtocolError::Oversized { what: "record", .. })
    ));
}
