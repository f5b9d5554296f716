"""Reading candump log files (`(1700000000.000000) vcan0 300#0102…`, CAN FD `##<flags>`), for
the cantools interop scripts beside this file (`dbc_cantools.py`, `dbc_interop.py`)."""


def parse_log(path):
    """Yields `(id, extended, data)` for each frame line of the candump log at `path`."""
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            _ts, _iface, frame = line.split()[:3]
            ident, data = frame.split("#", 1)
            if data.startswith("#"):
                data = data[2:]
            yield int(ident, 16), len(ident) == 8, bytes.fromhex(data)
