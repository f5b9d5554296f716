"""Checks `tldv export` files with the tools test engineers use (asammdf, pandas, cantools).

    see_export.py mf4  FILE.mf4 DUMP.jsonl DBC
    see_export.py bus  FILE.mf4 DUMP.jsonl DBC
    see_export.py csv  FILE.csv DUMP.jsonl DBC

DUMP.jsonl is `tldv dump --json` of the same log: the reference. Every signal value of every
decoded frame there must be found in the export (same frame time, same value), and the export
must hold nothing else. Prints one JSON line of counts on success; exits 1 with the first
mismatches on failure.

Tolerances: values are compared within 1e-9 relative (min 1e-9 absolute): both sides convert
the same raw integer with the same factor and offset in float64, and tldv dump prints it with
as many decimals as the factor has, so only float rounding separates them. Times within 2 µs:
the log has µs resolution, and the dump's absolute Unix time in float64 carries ~0.24 µs.
"""

import collections
import json
import math
import sys

import cantools


def close(a, b):
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def reference(dump_path):
    """(t0, {signal: [(t_rel, value or None, message)]}, {message: rows}) from the dump."""
    lines = [json.loads(l) for l in open(dump_path, encoding="utf-8") if l.strip()]
    t0 = lines[0]["t"]
    sigs = collections.defaultdict(list)
    rows = collections.Counter()
    for r in lines:
        if r["name"] is None or r["error"] is not None:
            continue
        rows[r["name"]] += 1
        for name, v in r["signals"].items():
            sigs[(r["name"], name)].append((r["t"] - t0, v))
    return t0, sigs, rows


def fail(errors):
    for e in errors[:20]:
        print(e, file=sys.stderr)
    print(f"{len(errors)} mismatch(es)", file=sys.stderr)
    sys.exit(1)


def compare_series(key, got, want, errors):
    """got/want: lists of (t, value or None) in frame order."""
    if len(got) != len(want):
        errors.append(f"{key}: {len(got)} samples in the export, {len(want)} in the dump")
        return 0
    n = 0
    for (tg, vg), (tw, vw) in zip(got, want):
        if abs(tg - tw) > 2e-6:
            errors.append(f"{key}: time {tg} in the export, {tw} in the dump")
        elif (vw is None) != (vg is None):
            errors.append(f"{key} at {tw:.6f}: {vg} in the export, {vw} in the dump")
        elif vw is not None and not close(float(vg), float(vw)):
            errors.append(f"{key} at {tw:.6f}: {vg!r} in the export, {vw!r} in the dump")
        else:
            n += 1
    return n


def check_mf4(path, dump, dbc):
    from asammdf import MDF

    lines = [json.loads(l) for l in open(dump, encoding="utf-8") if l.strip()]
    t0 = lines[0]["t"]
    frames = collections.defaultdict(list)
    for r in lines:
        if r["name"] is not None and r["error"] is None:
            frames[r["name"]].append(r)
    db = cantools.database.load_file(dbc)
    mdf = MDF(path)
    errors = []
    checked = 0
    seen = set()
    for gi, g in enumerate(mdf.groups):
        msg = g.channel_group.acq_name
        ref = frames.get(msg, [])
        if g.channel_group.cycles_nr != len(ref):
            errors.append(f"{msg}: {g.channel_group.cycles_nr} records, {len(ref)} frames in the dump")
            continue
        dbc_msg = db.get_message_by_name(msg)
        for ci, ch in enumerate(g.channels):
            if ch.name == "t":
                continue
            sig = mdf.get(ch.name, group=gi, index=ci, ignore_invalidation_bits=True)
            unit = dbc_msg.get_signal_by_name(ch.name).unit or ""
            if sig.unit != unit:
                errors.append(f"{msg}.{ch.name}: unit {sig.unit!r}, DBC {unit!r}")
            inval = sig.invalidation_bits
            # Record k is frame k of the message. A signal the dump does not list for that
            # frame (another multiplexer page) must be invalid; one it lists as null (NA) too.
            got, want = [], []
            for k, r in enumerate(ref):
                bad = inval is not None and bool(inval[k])
                t = float(sig.timestamps[k])
                if ch.name in r["signals"]:
                    got.append((t, None if bad else float(sig.samples[k])))
                    want.append((r["t"] - t0, r["signals"][ch.name]))
                elif not bad:
                    errors.append(f"{msg}.{ch.name} record {k}: valid, but not on the frame's page")
            checked += compare_series(f"{msg}.{ch.name}", got, want, errors)
            seen.add((msg, ch.name))
    listed = {(m, n) for m, rs in frames.items() for r in rs for n in r["signals"]}
    if listed - seen:
        errors.append(f"signals in the dump but not in the MDF4: {sorted(listed - seen)}")
    if errors:
        fail(errors)
    print(json.dumps({"groups": len(mdf.groups), "values": checked, "signals": len(seen)}))


def check_bus(path, dump, dbc):
    from asammdf import MDF

    _, want, _ = reference(dump)
    mdf = MDF(path)
    out = mdf.extract_bus_logging({"CAN": [(dbc, 0)]})
    db = cantools.database.load_file(dbc)
    owner = {s.name: m.name for m in db.messages for s in m.signals}
    got = collections.defaultdict(list)
    for gi, g in enumerate(out.groups):
        for ci, ch in enumerate(g.channels):
            if ch.name in owner:
                s = out.get(ch.name, group=gi, index=ci)
                if s.samples.dtype.kind in "SOU":
                    # A value-to-text conversion (the multiplexor's VAL_ names) despite
                    # ignore_value2text_conversion: its raw value is what tldv dump shows.
                    s = out.get(ch.name, group=gi, index=ci, raw=True)
                got[(owner[ch.name], ch.name)] += [(float(t), float(v)) for t, v in zip(s.timestamps, s.samples)]
    errors = []
    checked = 0
    for key, ref in want.items():
        # asammdf knows no "not available": it converts the NA raw value like any other, so
        # frames where the dump says null are left out of the comparison (and counted).
        g = sorted(got.get(key, []))
        r = sorted((t, v) for t, v in ref)
        if len(g) != len(r):
            errors.append(f"{key}: {len(g)} samples from extract_bus_logging, {len(r)} in the dump")
            continue
        for (tg, vg), (tw, vw) in zip(g, r):
            if abs(tg - tw) > 2e-6:
                errors.append(f"{key}: time {tg} extracted, {tw} in the dump")
            elif vw is not None and not close(vg, float(vw)):
                errors.append(f"{key} at {tw:.6f}: {vg} extracted, {vw} in the dump")
            elif vw is not None:
                checked += 1
    if errors:
        fail(errors)
    print(json.dumps({"groups": len(out.groups), "values": checked, "signals": len(got)}))


def check_csv(path, dump, dbc):
    import csv

    import pandas as pd

    lines = [json.loads(l) for l in open(dump, encoding="utf-8") if l.strip()]
    ref = [r for r in lines if r["name"] is not None and r["error"] is None]
    errors = []
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    frame = pd.read_csv(path)
    if len(frame) != len(ref) or len(rows) != len(ref):
        errors.append(f"{len(rows)} CSV rows ({len(frame)} by pandas), {len(ref)} decoded frames in the dump")
    checked = 0
    for k, (row, r) in enumerate(zip(rows, ref)):
        if row["message"] != r["name"] or abs(float(row["t"]) - r["t"]) > 2e-6:
            errors.append(f"row {k}: {row['message']} at {row['t']}, dump {r['name']} at {r['t']}")
            continue
        for name, v in r["signals"].items():
            col = name if name in row else f"{r['name']}.{name}"
            cell = row.get(col)
            if cell is None:
                errors.append(f"no CSV column for {r['name']}.{name}")
            elif v is None:
                if cell != "":
                    errors.append(f"row {k} {col}: {cell!r}, dump null")
            elif cell == "" or not close(float(cell), float(v)):
                errors.append(f"row {k} {col}: {cell!r}, dump {v!r}")
            else:
                checked += 1
        # pandas reads the same numbers (spot check of the numeric columns).
        for name, v in r["signals"].items():
            col = name if name in frame.columns else f"{r['name']}.{name}"
            pv = frame.at[k, col]
            if v is not None and not close(float(pv), float(v)):
                errors.append(f"pandas row {k} {col}: {pv}, dump {v}")
            elif v is None and not (isinstance(pv, float) and math.isnan(pv)):
                errors.append(f"pandas row {k} {col}: {pv}, dump null")
    if errors:
        fail(errors)
    print(json.dumps({"rows": len(rows), "values": checked, "columns": len(frame.columns)}))


if __name__ == "__main__":
    mode, path, dump, dbc = sys.argv[1:5]
    {"mf4": check_mf4, "bus": check_bus, "csv": check_csv}[mode](path, dump, dbc)
