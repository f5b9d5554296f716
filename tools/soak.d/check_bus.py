"""Reader half of tools/soak: consumes the gateway's candump log on stdin as it is written.

Arguments: DBC, scenario TOML, head seconds. Prints the bus figures (counters, E2E counter
continuity, distance against the scenario truth) and a PASS/FAIL line for the distance.
"""
import sys
import tomllib

import cantools

DBC, SCENARIO, HEAD_S = sys.argv[1], sys.argv[2], float(sys.argv[3])
TOLERANCE = 0.0005  # 0.05 % of the distance travelled (issue 14)

db = cantools.database.load_file(DBC)
by_id = {m.frame_id: m for m in db.messages}
counter_sig = {m.frame_id: s.name for m in db.messages for s in m.signals if s.name.endswith("_Counter")}

last_counter = {}
breaks = {}
frames = {}
last_distance = None
quality_pages = {}
for line in sys.stdin:
    parts = line.split()
    if len(parts) < 3 or "#" not in parts[2]:
        continue
    ident, data = parts[2].split("#", 1)
    fid = int(ident, 16)
    m = by_id.get(fid)
    if m is None or data.startswith("#") or data.startswith("R"):
        continue
    payload = bytes.fromhex(data)
    frames[m.name] = frames.get(m.name, 0) + 1
    if fid in counter_sig:
        c = m.decode(payload, decode_choices=False, scaling=False)[counter_sig[fid]]
        prev = last_counter.get(fid)
        if prev is not None and c != (prev + 1) % 15:
            breaks[m.name] = breaks.get(m.name, 0) + 1
        last_counter[fid] = c
    if m.name == "TLDV_Distance":
        last_distance = payload
    elif m.name == "TLDV_Quality":
        page = (payload[1] >> 4) & 0xF
        quality_pages[page] = payload

print("frames: " + ", ".join(f"{k} {v}" for k, v in sorted(frames.items())))
print("E2E counter breaks (0…14 wrap): " + (", ".join(f"{k} {v}" for k, v in sorted(breaks.items())) or "none"))
q = by_id[db.get_message_by_name("TLDV_Quality").frame_id]
for page in (2, 3):
    if page in quality_pages:
        d = q.decode(quality_pages[page], decode_choices=True)
        keep = {k: v for k, v in d.items() if not k.startswith("Quality_") and k != "QualityPage"}
        print(f"TLDV_Quality page {page} (last): " + ", ".join(f"{k}={v}" for k, v in keep.items()))

# Truth: the scenario's vx keyframes, linear in between, the last held (as the simulator does).
sc = tomllib.load(open(SCENARIO, "rb"))
keys = [(k["t_s"], k.get("vx_mps", 0.0)) for k in sc["motion"]]
block = 1.0 / sc["block_rate_hz"]
t_end = HEAD_S - block  # the gateway integrates from the first to the last record


def vx(t):
    if t <= keys[0][0]:
        return keys[0][1]
    for (t0, v0), (t1, v1) in zip(keys, keys[1:]):
        if t <= t1:
            return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    return keys[-1][1]


points = sorted({0.0, t_end} | {t for t, _ in keys if 0.0 < t < t_end})
truth = sum((b - a) * (vx(a) + vx(b)) / 2 for a, b in zip(points, points[1:]))
if last_distance is None:
    print("distance: FAIL, no TLDV_Distance frame")
    sys.exit(0)
dist = db.get_message_by_name("TLDV_Distance").decode(last_distance)["Distance"]
rel = (dist - truth) / truth
verdict = "PASS" if abs(rel) <= TOLERANCE else "FAIL"
print(f"distance: {verdict}, bus {dist:.3f} m, truth {truth:.3f} m, error {rel * 100:+.4f} % (limit ±{TOLERANCE * 100:.2f} %)")
