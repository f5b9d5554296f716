//! Codec speed: encoding a full set of gateway messages (all six kinds, 12 frames with E2E),
//! and decoding one frame of each kind with the compiled plans.
//!
//! Run: `cargo bench --bench codec`.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::field_reassign_with_default
)]
// criterion_group! generates undocumented items.
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use embedded_can::Frame;
use std::hint::black_box;
use tldv::codec::CanFrame;
use tldv::signals::*;

fn signals() -> GatewaySignals {
    let mut s = GatewaySignals::default();
    s.velocity = VelocitySignals {
        vx: Some(15.03),
        vy: Some(-0.25),
        vz: Some(0.01),
        vz_assumed: false,
    };
    s.angles = AngleSignals {
        slip_deg: Some(-0.95),
        pitch_deg: Some(1.5),
        speed_mps: Some(15.03),
    };
    s.quality.beam_snr_db = [Some(31.0), Some(28.0), Some(25.0)];
    s.quality.beam_valid = [true; 3];
    s.quality.sigma_vx = Some(0.004);
    s.doppler[0].hz = Some(-7.7e6);
    s.doppler[1].hz = Some(7.7e6);
    s.doppler[2].hz = Some(7.6e6);
    s.distance_m = 1234.5;
    s.info.wavelength_nm = 1550.0;
    s
}

fn bench(c: &mut Criterion) {
    let mut enc = GatewayEncoder::from_default_dbc().unwrap();
    let mut buf = FrameBuf::new();
    let s = signals();
    c.bench_function("encode full set (6 kinds, 12 frames)", |b| {
        b.iter(|| {
            let mut n = 0;
            for kind in MessageKind::ALL {
                enc.encode(kind, black_box(&s), &mut buf).unwrap();
                n += buf.len();
            }
            black_box(n)
        })
    });
    c.bench_function("encode TLDV_Velocity", |b| {
        b.iter(|| {
            enc.encode(MessageKind::Velocity, black_box(&s), &mut buf)
                .unwrap();
            black_box(buf.len())
        })
    });
    let vel = enc
        .message(MessageKind::Velocity)
        .expect("TLDV_Velocity")
        .clone();
    let vx = &vel.signals[vel.signal_index("Vx").unwrap()];
    let mut data = [0u8; 8];
    c.bench_function("one signal: physical -> raw -> bits (Vx)", |b| {
        b.iter(|| {
            vx.encode(&mut data, black_box(12.34)).unwrap();
            black_box(data[2])
        })
    });
    c.bench_function("E2E P11 CRC of an 8-byte frame", |b| {
        b.iter(|| black_box(tldv::codec::e2e::crc(0x300, black_box(&data), 0)))
    });
    let mut frames: Vec<CanFrame> = Vec::new();
    for kind in MessageKind::ALL {
        enc.encode(kind, &s, &mut buf).unwrap();
        frames.extend(buf.frames().copied());
    }
    let db = enc.database().clone();
    c.bench_function("decode all signals of 12 frames", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for f in &frames {
                let m = db.message(f.id()).unwrap();
                let mux = m.check_payload(f.data()).unwrap();
                for sig in m.active_signals(mux) {
                    acc += sig.decode(f.data()).unwrap_or(0.0);
                }
                acc += f64::from(u8::from(m.crc_ok(f.data()) == Some(true)));
            }
            black_box(acc)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
