//! Encoding a full set of gateway messages allocates nothing (counted by an instrumented
//! global allocator; this binary holds a single test so no other thread allocates meanwhile).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::field_reassign_with_default
)]

use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};
use std::alloc::System;
use tldv::signals::*;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn full_encode_allocates_nothing() {
    // With the `[[heads]]` signals: every message and page there is.
    let db = tldv::codec::Database::from_dbc_str(DEFAULT_DBC).unwrap();
    let mut enc = GatewayEncoder::with_heads(db, true).unwrap();
    let mut buf = FrameBuf::new();
    let mut s = GatewaySignals::default();
    s.velocity.vx = Some(15.0);
    s.velocity.vz = None;
    s.quality.beam_snr_db = [Some(30.0), None, Some(-50.0)];
    s.doppler[0].hz = Some(-7.7e6);
    s.distance_m = 1e12; // saturates
    s.ref_points.count = 8; // the most reference points: 8 TLDV_RefPoint frames
    s.heads.count = 8; // the most heads: 8 TLDV_HeadVelocity frames
    let mut frames = 0usize;
    // Warm-up outside the region (nothing lazy is expected, but be fair).
    for kind in MessageKind::ALL {
        enc.encode(kind, &s, &mut buf).unwrap();
    }
    let region = Region::new(GLOBAL);
    for _ in 0..100 {
        for kind in MessageKind::ALL {
            enc.encode(kind, &s, &mut buf).unwrap();
            frames += buf.len();
        }
    }
    let stats = region.change();
    // The counter itself works: one known allocation is seen.
    let probe = Region::new(GLOBAL);
    let v = std::hint::black_box(vec![0u8; 16]);
    assert_eq!(probe.change().allocations, 1);
    drop(v);
    // 1 + 1 + 8 Quality pages + 3 Doppler + 1 + 2 Info + 1 VelocityRaw + 8 RefPoint + 1 YawRate
    // + 1 Time + 1 Path + 1 CommandAck + 8 HeadVelocity
    assert_eq!(frames, 100 * 37);
    assert_eq!(
        (stats.allocations, stats.reallocations),
        (0, 0),
        "{stats:?}"
    );
}
