#!/usr/bin/env python3
"""Test inputs for the head inputs of issue 22, written with the other side's own tools.

Tones for a known body velocity on the default Janus head (λ 1550 nm, α 55°, θ 45°), with
white noise, as
  wav-real OUT  3-channel 16-bit PCM WAV (Python's `wave` module), real samples
  wav-iq OUT    6-channel 32-bit float WAV (`wave` writes only PCM, so this one is a
                WAVE_FORMAT_IEEE_FLOAT written byte by byte), I1 Q1 I2 Q2 I3 Q3
  sigmf BASE    a SigMF ci16_le recording, 3 interleaved channels (the `sigmf` package),
                with core:datetime
  raw-file OUT  ci16 big-endian, planar per block of 1024 (a DAQ's binary file)
  raw-tcp HOST:PORT  interleaved i16, 3 beams, sent over TCP as fast as loopback takes it
                (or at its own rate with --realtime); prints the bytes and the seconds it took
  raw-udp HOST:PORT  interleaved i16, 3 beams, in datagrams of --datagram bytes as fast as
                it can (at its own rate with --realtime), then one datagram of 7 bytes (not a
                whole sample frame); prints what it sent
  serial DEV    Doppler lines (CSV form) written to a tty, with garbage lines in between
  serial-pty LINK  Doppler lines on a pseudo-terminal, --phases of them with a replug between
  check-sigmf BASE OUT  validate a SigMF recording with the `sigmf` package and write its
                samples (as read by the package, not scaled) to OUT as raw bytes

Options: --vx --vy (m/s), --fs (Hz), --seconds, --snr-db (per sample), --seed.
Prints the Doppler frequencies it used on stderr.
"""
import argparse
import math
import socket
import struct
import sys
import time

import numpy as np

LAMBDA = 1550e-9
ALPHA = math.radians(55.0)
THETAS = [math.radians(t) for t in (135.0, 45.0, -45.0)]


def doppler(vx, vy, vz=0.0):
    """f_i = (2/λ) A_i · v for the three Janus beams."""
    out = []
    for th in THETAS:
        a = (math.cos(ALPHA) * math.cos(th), math.cos(ALPHA) * math.sin(th), math.sin(ALPHA))
        out.append(2.0 / LAMBDA * (a[0] * vx + a[1] * vy + a[2] * vz))
    return out


def tones(args, complex_):
    """(beams, samples) array: a tone per beam at its Doppler, plus white noise."""
    rng = np.random.default_rng(args.seed)
    n = int(args.fs * args.seconds)
    t = np.arange(n) / args.fs
    f = doppler(args.vx, args.vy)
    print("doppler_hz", " ".join(f"{x:.1f}" for x in f), file=sys.stderr)
    sigma = 10 ** (-args.snr_db / 20.0)
    beams = []
    for i, fi in enumerate(f):
        ph = 2 * np.pi * fi * t + i
        if complex_:
            s = np.exp(1j * ph) + sigma / np.sqrt(2) * (
                rng.standard_normal(n) + 1j * rng.standard_normal(n)
            )
        else:
            # Real sampling gives |f| only (real unsigned: the sign is assumed).
            s = np.cos(ph) + sigma * rng.standard_normal(n)
        beams.append(s)
    return np.array(beams)


def wav_real(args):
    import wave

    x = tones(args, False)
    pcm = np.clip(np.round(x.T * 8000), -32768, 32767).astype("<i2")
    with wave.open(args.out, "wb") as w:
        w.setnchannels(3)
        w.setsampwidth(2)
        w.setframerate(int(args.fs))
        w.writeframes(pcm.tobytes())


def wav_iq(args):
    x = tones(args, True)
    inter = np.empty((x.shape[1], 6), dtype="<f4")
    for b in range(3):
        inter[:, 2 * b] = x[b].real * 0.25
        inter[:, 2 * b + 1] = x[b].imag * 0.25
    data = inter.tobytes()
    ch, fs, bits = 6, int(args.fs), 32
    fmt = struct.pack("<HHIIHH", 3, ch, fs, fs * ch * bits // 8, ch * bits // 8, bits)
    fact = struct.pack("<I", inter.shape[0])
    with open(args.out, "wb") as f:
        body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt
        body += b"fact" + struct.pack("<I", 4) + fact
        body += b"data" + struct.pack("<I", len(data)) + data
        f.write(b"RIFF" + struct.pack("<I", len(body)) + body)


def sigmf_ci16(args):
    import sigmf
    from sigmf import SigMFFile

    x = tones(args, True)
    inter = np.empty((x.shape[1], 3, 2), dtype="<i2")
    for b in range(3):
        inter[:, b, 0] = np.clip(np.round(x[b].real * 8000), -32768, 32767)
        inter[:, b, 1] = np.clip(np.round(x[b].imag * 8000), -32768, 32767)
    inter.tofile(args.out + ".sigmf-data")
    meta = SigMFFile(
        data_file=args.out + ".sigmf-data",
        global_info={
            SigMFFile.DATATYPE_KEY: "ci16_le",
            SigMFFile.SAMPLE_RATE_KEY: args.fs,
            SigMFFile.NUM_CHANNELS_KEY: 3,
            SigMFFile.HW_KEY: "heads_gen.py bench digitizer",
            SigMFFile.DESCRIPTION_KEY: f"tones for vx={args.vx} vy={args.vy}",
        },
    )
    meta.add_capture(0, metadata={sigmf.DATETIME_KEY: "2026-12-18T10:00:00.000000Z"})
    meta.validate()
    meta.tofile(args.out + ".sigmf-meta")
    print("sigmf", sigmf.__version__, file=sys.stderr)


def raw_tcp(args):
    # Made chunk by chunk (5 s at 10 MS/s of three beams is 300 MB of i16, 1.2 GB as floats),
    # phase-continuous, all in memory before the first byte is sent.
    n = int(args.fs * args.seconds)
    pcm = np.empty((n, 3), dtype="<i2")
    rng = np.random.default_rng(args.seed)
    f = doppler(args.vx, args.vy)
    print("doppler_hz", " ".join(f"{x:.1f}" for x in f), file=sys.stderr)
    sigma = 10 ** (-args.snr_db / 20.0)
    step = 1 << 20
    for a in range(0, n, step):
        t = np.arange(a, min(n, a + step)) / args.fs
        for b, fb in enumerate(f):
            x = np.cos(2 * np.pi * fb * t + b) + sigma * rng.standard_normal(len(t))
            pcm[a : a + len(t), b] = np.clip(np.round(x * 8000), -32768, 32767)
    pcm = pcm.tobytes()
    host, port = args.out.rsplit(":", 1)
    for _ in range(100):
        try:
            s = socket.create_connection((host or "127.0.0.1", int(port)))
            break
        except OSError:
            time.sleep(0.1)
    else:
        sys.exit("cannot connect")
    t0 = time.monotonic()
    view = memoryview(pcm)
    step = 1 << 20
    for i in range(0, len(view), step):
        if args.realtime:
            # At the digitizer's own rate: byte i is due at i / (bytes per second).
            due = t0 + i / (args.fs * 3 * 2)
            time.sleep(max(0.0, due - time.monotonic()))
        s.sendall(view[i : i + step])
    s.shutdown(socket.SHUT_WR)
    dt = time.monotonic() - t0
    s.close()
    print(f"sent {len(pcm)} bytes in {dt:.3f} s ({len(pcm) / dt / 1e6:.1f} MB/s)")


def raw_udp(args):
    """Interleaved i16 of three beams in datagrams of --datagram bytes, flat out (or paced at
    the stream's rate), and last a 7-byte datagram (not a whole 6-byte sample frame)."""
    n = int(args.fs * args.seconds)
    t = np.arange(n) / args.fs
    rng = np.random.default_rng(args.seed)
    sigma = 10 ** (-args.snr_db / 20.0)
    pcm = np.empty((n, 3), dtype="<i2")
    for b, fb in enumerate(doppler(args.vx, args.vy)):
        x = np.cos(2 * np.pi * fb * t + b) + sigma * rng.standard_normal(n)
        pcm[:, b] = np.clip(np.round(x * 8000), -32768, 32767)
    data = pcm.tobytes()
    host, port = args.out.rsplit(":", 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    sent = 0
    for i in range(0, len(data), args.datagram):
        if args.realtime:
            due = t0 + i / (args.fs * 3 * 2)
            time.sleep(max(0.0, due - time.monotonic()))
        sent += s.sendto(data[i : i + args.datagram], (host, int(port)))
    # Time for the gateway to empty its socket buffer, so the last one is not dropped there.
    time.sleep(0.3)
    sent += s.sendto(b"\x01" * 7, (host, int(port)))
    print(f"sent {sent} bytes in {len(range(0, len(data), args.datagram)) + 1} datagrams")


def raw_file(args):
    """Raw ci16 big-endian samples in the planar layout (per block of 1024: all of beam 1,
    then beam 2, then beam 3) into a file: the other [input.raw] options than raw-tcp's."""
    x = tones(args, True)
    block = 1024
    blocks = x.shape[1] // block
    out = np.empty((blocks, 3, block, 2), dtype=">i2")
    for b in range(3):
        v = x[b, : blocks * block].reshape(blocks, block)
        out[:, b, :, 0] = np.clip(np.round(v.real * 8000), -32768, 32767)
        out[:, b, :, 1] = np.clip(np.round(v.imag * 8000), -32768, 32767)
    out.tofile(args.out)


def serial_lines(args):
    f = doppler(args.vx, args.vy)
    rate = 200.0
    n = int(args.seconds * rate)
    with open(args.out, "wb", buffering=0) as tty:
        tty.write(b"t_s,f1_hz,f2_hz,f3_hz\r\n")
        for k in range(n):
            t = args.t0 + k / rate
            tty.write(f"{t:.6f},{f[0]:.3f},{f[1]:.3f},{f[2]:.3f}\r\n".encode())
            if k % 50 == 7:
                tty.write(b"#ERR overrange\r\n")
            if k % 50 == 21:
                tty.write(b"0.1,12,,\xff\xfe\r\n")
            time.sleep(1.0 / rate)


def serial_pty(args):
    """A pseudo-terminal at the path args.out (a symlink to its slave side), written like
    an LDV processor's port: lines for --seconds, then the cable pulled (the master closed,
    the link removed) for 1 s, then plugged back (a new pty at the same path) for --seconds
    more. The times go on across the replug."""
    import os
    import pty

    f = doppler(args.vx, args.vy)
    rate = 200.0
    k = 0
    for phase in range(args.phases):
        master, slave = pty.openpty()
        name = os.ttyname(slave)
        if os.path.lexists(args.out):
            os.unlink(args.out)
        os.symlink(name, args.out)
        os.close(slave)
        time.sleep(1.0)  # the gateway opens it within its 200 ms retry
        lines = 0
        if phase == 0:
            os.write(master, b"t_s,f1_hz,f2_hz,f3_hz\r\n")
        for _ in range(int(args.seconds * rate)):
            t = args.t0 + k / rate
            os.write(master, f"{t:.6f},{f[0]:.3f},{f[1]:.3f},{f[2]:.3f}\r\n".encode())
            lines += 1
            if k % 50 == 7:
                os.write(master, b"#ERR overrange\r\n")
            if k % 50 == 21:
                os.write(master, b"0.1,12,,\xff\xfe\r\n")
            k += 1
            time.sleep(1.0 / rate)
        print(f"phase {phase}: {lines} lines on {name}", file=sys.stderr)
        time.sleep(0.2)
        os.unlink(args.out)
        os.close(master)
        if phase + 1 < args.phases:
            time.sleep(1.0)
    print(f"garbage {sum(1 for j in range(k) if j % 50 in (7, 21))}")


def check_sigmf(args):
    """Validate with the sigmf package and write what it reads, in the dataset's own sample
    type (i16 read back as floats must be whole numbers in range: then converted exactly),
    channels interleaved, I then Q."""
    import sigmf

    rec = sigmf.fromfile(args.out, autoscale=False)
    rec.validate()
    g = rec.get_global_info()
    x = rec.read_samples()
    dt = g["core:datatype"]
    if np.iscomplexobj(x):
        x = np.stack([x.real, x.imag], axis=-1)
    if "i16" in dt:
        assert np.all(x == np.round(x)) and np.abs(x).max() <= 32768, "not i16 values"
        x = x.astype("<i2")
    else:
        x = x.astype("<f4")
    print("valid", dt, g.get("core:num_channels"), len(rec.get_annotations()), x.shape)
    np.ascontiguousarray(x).tofile(args.extra)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("what")
    p.add_argument("out")
    p.add_argument("extra", nargs="?")
    p.add_argument("--vx", type=float, default=3.0)
    p.add_argument("--vy", type=float, default=0.5)
    p.add_argument("--fs", type=float, default=10e6)
    p.add_argument("--seconds", type=float, default=0.2)
    p.add_argument("--snr-db", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=22)
    p.add_argument("--t0", type=float, default=0.0)
    p.add_argument("--realtime", action="store_true", help="raw-tcp, raw-udp: at the stream's own rate")
    p.add_argument("--phases", type=int, default=2, help="serial-pty: plugged-in phases")
    p.add_argument("--datagram", type=int, default=6000, help="raw-udp: bytes per datagram")
    args = p.parse_args()
    {
        "wav-real": wav_real,
        "wav-iq": wav_iq,
        "sigmf": sigmf_ci16,
        "raw-tcp": raw_tcp,
        "raw-udp": raw_udp,
        "raw-file": raw_file,
        "serial": serial_lines,
        "serial-pty": serial_pty,
        "check-sigmf": check_sigmf,
    }[args.what](args)


if __name__ == "__main__":
    main()
