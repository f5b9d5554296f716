#!/usr/bin/env python3
"""cantools side of the DBC interop tests (run with the venv python of tools/ensure-venv).

  decode DBC LOG          print one JSON line per frame of a candump -L log:
                          {"id": int, "extended": bool, "signals": {name: number} | null,
                           "e2e_ref": bool | null}
                          e2e_ref: for messages with TLDV_E2EDataID >= 0, the verdict of
                          autosar-e2e's e2e_p11_check (ZF's C implementation of AUTOSAR E2E,
                          Data ID mode BOTH, header at byte 0: CRC byte 0, counter low nibble
                          of byte 1, the layout of dbc/tldv.dbc); null for other messages.
  encode DBC N SEED LOG   for every message, N frames with random physical values (uniform
                          over the raw steps inside [min, max]); write them as a candump -L
                          log and print one JSON line per frame:
                          {"id", "extended", "inputs": {...}, "signals": {...}} where
                          signals is cantools' own decode of the frame it encoded.
                          Messages with TLDV_E2EDataID >= 0 get a running alive counter and
                          an AUTOSAR E2E Profile 11 CRC computed here, independently of the
                          Rust code (bitwise CRC-8, poly 0x1D, init 0, no final XOR, over
                          Data ID low, Data ID high, then every byte but the CRC byte).
"""
import json
import random
import sys

import cantools
from e2e.p11 import E2E_P11_DATAID_BOTH, e2e_p11_check

from candump_log import parse_log


def crc8_p11(data_id, payload, crc_byte):
    c = 0
    feed = [data_id & 0xFF, data_id >> 8] + [b for i, b in enumerate(payload) if i != crc_byte]
    for b in feed:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c


def frame_id(msg):
    return msg.frame_id, msg.is_extended_frame


def number(v):
    return v if isinstance(v, (int, float)) else float(v)


def decode(dbc, log):
    db = cantools.database.load_file(dbc, strict=True)
    for ident, ext, data in parse_log(log):
        try:
            msg = db.get_message_by_frame_id(ident)
        except KeyError:
            print(json.dumps({"id": ident, "extended": ext, "signals": None}))
            continue
        sig = msg.decode(data, decode_choices=False, scaling=True)
        data_id = e2e_data_id(msg)
        ref = None
        if data_id is not None:
            ref = bool(e2e_p11_check(bytearray(data), data_id, data_id_mode=E2E_P11_DATAID_BOTH,
                                     length=len(data)))
        print(json.dumps({"id": ident, "extended": ext,
                          "signals": {k: number(v) for k, v in sig.items()}, "e2e_ref": ref}))


def e2e_data_id(msg):
    try:
        attr = msg.dbc.attributes.get("TLDV_E2EDataID")
    except AttributeError:
        return None
    if attr is None or attr.value < 0:
        return None
    return int(attr.value)


def random_value(rng, s):
    lo_raw = -(1 << (s.length - 1)) if s.is_signed else 0
    hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
    scale, offset = s.scale, s.offset
    if s.minimum is not None and s.maximum is not None and not (s.minimum == 0 and s.maximum == 0):
        a = (s.minimum - offset) / scale
        b = (s.maximum - offset) / scale
        lo_raw = max(lo_raw, int(-(-min(a, b) // 1)))  # ceil
        hi_raw = min(hi_raw, int(max(a, b) // 1))      # floor
    raw = rng.randint(lo_raw, hi_raw)
    if isinstance(scale, int) and isinstance(offset, int):
        return raw * scale + offset
    return raw * scale + offset


def encode(dbc, n, seed, log):
    db = cantools.database.load_file(dbc, strict=True)
    rng = random.Random(seed)
    t = 1_700_000_000_000_000
    with open(log, "w") as out:
        for msg in db.messages:
            data_id = e2e_data_id(msg)
            counter = 0
            mux = next((s for s in msg.signals if s.is_multiplexer), None)
            pages = sorted(mux.choices.keys() if mux is not None and mux.choices else
                           {v for s in msg.signals for v in (s.multiplexer_ids or [])}) if mux else [None]
            for i in range(n):
                page = pages[i % len(pages)]
                values = {}
                for s in msg.signals:
                    if s.is_multiplexer:
                        values[s.name] = page
                    elif s.multiplexer_ids is None or page in s.multiplexer_ids:
                        values[s.name] = random_value(rng, s)
                crc_sig = None
                if data_id is not None:
                    crc_sig = next(s for s in msg.signals if s.name.endswith("_CRC"))
                    cnt_sig = next(s for s in msg.signals if s.name.endswith("_Counter"))
                    values[cnt_sig.name] = counter
                    values[crc_sig.name] = 0
                    counter = (counter + 1) % 15
                data = bytearray(msg.encode(values, scaling=True, strict=True, padding=False))
                if crc_sig is not None:
                    byte = crc_sig.start // 8
                    data[byte] = crc8_p11(data_id, data, byte)
                decoded = msg.decode(bytes(data), decode_choices=False, scaling=True)
                values = {k: number(v) for k, v in values.items()}
                if crc_sig is not None:
                    values[crc_sig.name] = data[crc_sig.start // 8]
                ident = ("%08X" if msg.is_extended_frame else "%03X") % msg.frame_id
                sep = "##0" if len(data) > 8 else "#"
                t += 1000
                out.write("(%d.%06d) vcan0 %s%s%s\n" % (t // 1_000_000, t % 1_000_000, ident, sep, data.hex().upper()))
                print(json.dumps({"id": msg.frame_id, "extended": msg.is_extended_frame, "inputs": values,
                                  "signals": {k: number(v) for k, v in decoded.items()}}))


def main(argv):
    if len(argv) >= 3 and argv[0] == "decode":
        decode(argv[1], argv[2])
    elif len(argv) >= 5 and argv[0] == "encode":
        encode(argv[1], int(argv[2]), int(argv[3]), argv[4])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
