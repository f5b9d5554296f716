#!/usr/bin/env python3
"""Write the initial fuzz corpora (fuzz/corpus/<target>/seed-*) from the documented formats.

Run from the repository root: `python3 fuzz/seeds/make_seeds.py`. The corpora committed in
fuzz/corpus/ are these seeds plus what the fuzzers found, minimised with `cargo fuzz cmin`.
"""
import os, struct, zlib, shutil, glob

ROOT = os.path.join(os.path.dirname(__file__), "..", "corpus")

def put(target, name, data):
    d = os.path.join(ROOT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "seed-" + name), "wb") as f:
        f.write(data)

def record(kind, beams, fmt, payload, n, fs=10e6, seq=1, t=1000):
    h = b"TLDV" + bytes([1, kind, beams, fmt]) + struct.pack("<HHIQQdII", 48, 0, len(payload), seq, t, fs, n, 0)
    body = h + payload
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)

def doppler(freqs, seq=1):
    p = b"".join(struct.pack("<dfB3x", f, 20.0, 1) for f in freqs)
    return record(1, len(freqs), 0, p, 1024, 10e6, seq, seq * 1_000_000)

def real_i16(n, seq=1):
    import math
    p = b"".join(struct.pack("<h", int(8000 * math.cos(2 * math.pi * (0.1 + 0.05 * b) * i))) for b in range(3) for i in range(n))
    return record(2, 3, 1, p, n, 1e6, seq, seq * 1_000_000)

def iq_cf32(n, seq=1):
    import math
    p = b"".join(struct.pack("<ff", math.cos(0.3 * i * (b + 1)), math.sin(0.3 * i * (b + 1))) for b in range(3) for i in range(n))
    return record(3, 3, 4, p, n, 1e6, seq, seq * 1_000_000)

recs = [doppler([-7.0e6, 7.5e6, 7.2e6]), real_i16(64), iq_cf32(32), doppler([1.0, 2.0, 3.0, 4.0])]
for i, r in enumerate(recs):
    put("record", f"{i}", b"\x00" + r)
    put("record", f"{i}-fixcrc", b"\x01" + r)
put("record", "framed", b"\x00" + struct.pack("<I", len(recs[0])) + recs[0])

creator = b"tldv fuzz seed"
head = b"TLDVREC\0" + struct.pack("<HHQHH", 1, 24 + len(creator), 0, len(creator), 0) + creator
entries = b"".join(struct.pack("<QI", i * 1_000_000, len(r)) + r for i, r in enumerate(
    [doppler([-7.0e6, 7.5e6, 7.2e6], s) for s in range(1, 6)] + [iq_cf32(32, 6), real_i16(64, 7)]))
put("recording", "doppler", b"\x00" + head + entries)
put("recording", "doppler-fixcrc", b"\x01" + head + entries)
put("recording", "empty", b"\x00" + head)
# Version 2: the sampling text after the creator (real samples with a shift, the signs).
sampling = b'direction = { real-shift = { shift_hz = 250000.0 } }\nsign_pattern = ["negative", "positive", "positive"]\n'
head2 = b"TLDVREC\0" + struct.pack("<HHQHH", 2, 24 + len(creator) + len(sampling), 0, len(creator), len(sampling)) + creator + sampling
put("recording", "v2-sampling-fixcrc", b"\x01" + head2 + entries)

golden = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "golden", "dump_input.log")
lines = open(golden, "rb").read().splitlines(keepends=True)
put("candump", "golden", b"".join(lines[:40]))
put("candump", "fd", b"(1700000000.123456) vcan0 123##1DEADBEEF00112233\n(1.5) can1 12345678#R\n(0.000001) x 7FF#0102 R\n")

dbcs = os.path.join(os.path.dirname(__file__), "..", "..")
put("dbc", "tldv", open(os.path.join(dbcs, "dbc", "tldv.dbc"), "rb").read())
put("dbc", "features", open(os.path.join(dbcs, "tests", "golden", "features.dbc"), "rb").read())

for c in glob.glob(os.path.join(dbcs, "config", "*.toml")):
    put("config", os.path.basename(c), open(c, "rb").read())

def head_frame(beam, counter, hz, snr_raw=120, valid=1):
    data = bytes([beam | (counter << 4)]) + struct.pack("<i", hz) + bytes([snr_raw, valid, 0])
    return bytes([8, 1]) + data

seq = b""
for k in range(6):
    for b, hz in enumerate([-7_000_000, 7_500_000, 7_200_000]):
        seq += head_frame(b, k & 15, hz + k)
put("head_frame", "three-beams", seq)
put("head_frame", "lost-and-repeat", head_frame(0, 1, 5) + head_frame(0, 1, 5) + head_frame(1, 3, 7) + head_frame(2, 9, 1) + bytes([0x88, 20, 0x03, 0x03]) + bytes(8))
