#!/usr/bin/env python3
"""cantools side of the any-DBC interop tests and corpus check (venv python of tools/ensure-venv).

Every DBC is loaded strictly, with the text encoding tldv uses: UTF-8 (BOM dropped) if the
bytes are valid UTF-8, else Windows-1252 (cantools' own default for .dbc).

  load DBC                  exit 0 and print {"messages": N} if cantools loads DBC strictly,
                            else exit 3 and print {"error": "..."}.
  encode DBC N SEED LOG     for every message, N frames with random values: every
                            multiplexer takes a random page among those it has (its
                            children's ids and its VAL_ keys), nested ones too, and every
                            signal of the chosen branch a random raw value inside [min, max]
                            (IEEE floats: a random finite value). Writes a candump -L log
                            and prints one JSON line per frame: {"id", "extended",
                            "signals": cantools' decode of that frame, choices by name}.
  decode DBC LOG            one JSON line per frame of a candump -L log: {"id", "extended",
                            "signals": {name: number | choice name} | null, "error": str|null}.
"""
import json
import math
import random
import struct
import sys

import cantools

from candump_log import parse_log


def encoding_of(path):
    with open(path, "rb") as f:
        raw = f.read()
    try:
        raw.decode("utf-8")
        return "utf-8-sig"
    except UnicodeDecodeError:
        return "cp1252"


def load(path):
    return cantools.database.load_file(path, strict=True, encoding=encoding_of(path))


def plain(v):
    if isinstance(v, (int, float)):
        return v
    if hasattr(v, "name"):  # NamedSignalValue
        return str(v.name)
    return str(v)


def random_raw(rng, s):
    """A raw value the field holds, inside [min, max] when any raw value is (some real DBCs
    give limits the field cannot reach; then any raw value)."""
    rlo = -(1 << (s.length - 1)) if s.is_signed else 0
    rhi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
    lo, hi = rlo, rhi
    scale, offset = s.scale, s.offset
    if s.minimum is not None and s.maximum is not None and scale != 0:
        a = (s.minimum - offset) / scale
        b = (s.maximum - offset) / scale
        lo = max(lo, math.ceil(min(a, b)))
        hi = min(hi, math.floor(max(a, b)))
    if lo > hi:
        lo, hi = rlo, rhi
    return rng.randint(lo, hi)


FD_LENGTHS = [12, 16, 20, 24, 32, 48, 64]


def random_value(rng, s):
    if s.is_float:
        lo = s.minimum if s.minimum is not None else -1e6
        hi = s.maximum if s.maximum is not None else 1e6
        raw = (rng.uniform(lo, hi) - s.offset) / s.scale
        if s.length == 32:
            raw = struct.unpack("<f", struct.pack("<f", raw))[0]
        return raw * s.scale + s.offset
    raw = random_raw(rng, s)
    if isinstance(s.scale, int) and isinstance(s.offset, int):
        return raw * s.scale + s.offset
    return raw * s.scale + s.offset


def fill(rng, node, values):
    """Random values for the signals of one codec node and the branch each multiplexer picks."""
    for s in node["signals"]:
        if s.name in node["multiplexers"]:
            values[s.name] = rng.choice(sorted(node["multiplexers"][s.name].keys()))
        else:
            values[s.name] = random_value(rng, s)
    for name, pages in node["multiplexers"].items():
        fill(rng, pages[values[name]], values)


def encode(dbc, n, seed, log):
    db = load(dbc)
    rng = random.Random(seed)
    t = 1_700_000_000_000_000
    with open(log, "w") as out:
        for msg in db.messages:
            for _ in range(n):
                values = {}
                fill(rng, msg._codecs, values)
                try:
                    data = msg.encode(values, scaling=True, strict=True, padding=False)
                except Exception:  # noqa: BLE001 - limits no raw value meets: encode anyway
                    data = msg.encode(values, scaling=True, strict=False, padding=False)
                if len(data) > 8 and len(data) not in FD_LENGTHS:
                    # A CAN FD controller pads to the next length a frame can have.
                    data = data + bytes(next(n for n in FD_LENGTHS if n >= len(data)) - len(data))
                decoded = msg.decode(data, decode_choices=True, scaling=True)
                ident = ("%08X" if msg.is_extended_frame else "%03X") % msg.frame_id
                sep = "##0" if len(data) > 8 else "#"
                t += 1000
                out.write("(%d.%06d) vcan0 %s%s%s\n" % (t // 1_000_000, t % 1_000_000, ident, sep,
                                                        data.hex().upper()))
                print(json.dumps({"id": msg.frame_id, "extended": msg.is_extended_frame,
                                  "signals": {k: plain(v) for k, v in decoded.items()}}))


def decode(dbc, log):
    db = load(dbc)
    for ident, ext, data in parse_log(log):
        row = {"id": ident, "extended": ext, "signals": None, "error": None}
        try:
            msg = db.get_message_by_frame_id(ident, force_extended_id=ext)
        except KeyError:
            print(json.dumps(row))
            continue
        try:
            sig = msg.decode(data, decode_choices=True, scaling=True)
            row["signals"] = {k: plain(v) for k, v in sig.items()}
        except Exception as e:  # noqa: BLE001 - the error text is the result
            row["error"] = str(e)
        print(json.dumps(row))


def main(argv):
    if len(argv) == 2 and argv[0] == "load":
        try:
            db = load(argv[1])
        except Exception as e:  # noqa: BLE001
            print(json.dumps({"error": "%s: %s" % (type(e).__name__, e)}))
            sys.exit(3)
        print(json.dumps({"messages": len(db.messages)}))
    elif len(argv) == 5 and argv[0] == "encode":
        encode(argv[1], int(argv[2]), int(argv[3]), argv[4])
    elif len(argv) == 3 and argv[0] == "decode":
        decode(argv[1], argv[2])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
