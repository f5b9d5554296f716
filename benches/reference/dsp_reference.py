#!/usr/bin/env python3
"""NumPy reference of the default TLDV Doppler estimator (real input), run side by side
with the Rust one (issue 3 item 5).

Same algorithm as src/dsp: rfft -> peak in band -> Jacobsen seed (Candan-corrected) ->
one Aboutanios-Mulgrew step on the DTFT at +-1/2 bin with the negative-frequency image and
DC removed via a 3x3 least-squares fit -> SNR from the fit residual.

Prints one JSON object: timings (per block in a Python loop, and batched over all blocks in
NumPy), the accuracy of both implementations on the same blocks, and their agreement.
Usage: dsp_reference.py --tldv PATH/TO/tldv [--blocks 400] [--n 1024] [--nsnr-db 30]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def dirichlet(mu, n):
    """sum_{k<n} exp(j 2 pi mu k / n), vectorised over mu."""
    mu = np.asarray(mu, dtype=float)
    den = np.sin(np.pi * mu / n)
    small = np.abs(den) < 1e-12
    val = np.where(small, n, np.sin(np.pi * mu) / np.where(small, 1.0, den))
    return val * np.exp(1j * np.pi * mu * (n - 1) / n)


def dtft(x, nu):
    n = x.shape[-1]
    k = np.arange(n)
    return np.exp(-2j * np.pi * np.multiply.outer(np.atleast_1d(nu), k) / n) @ x


def real_fit(x0, s, nu, n):
    """LS fit x ~ a e^{jwn} + a* e^{-jwn} + c at nu bins; returns (a, c)."""
    s2, s1 = dirichlet(2 * nu, n), dirichlet(nu, n)
    cc, ss, cs = 2 * (n + s2.real), 2 * (n - s2.real), -2 * s2.imag
    h = np.array([[cc, cs, 2 * s1.real], [cs, ss, -2 * s1.imag], [2 * s1.real, -2 * s1.imag, n]])
    t = np.linalg.solve(h, np.array([2 * x0.real, 2 * x0.imag, s]))
    return t[0] + 1j * t[1], t[2]


def estimate(x, band):
    """One block of real samples -> (frequency in bins, per-sample SNR eta)."""
    n = x.size
    spec = np.fft.rfft(x)
    lo, hi = band
    k = lo + int(np.argmax(np.abs(spec[lo:hi + 1]) ** 2))
    xm, x0, xp = spec[k - 1], spec[k], spec[k + 1]
    c = np.pi / n
    nu = k + float(np.clip(-((xp - xm) / (2 * x0 - xm - xp)).real * np.tan(c) / c, -0.5, 0.5))
    xm, x0, xp = dtft(x, [nu - 0.5, nu, nu + 0.5])
    s = x.sum()
    a, dc = real_fit(x0, s, nu, n)
    leak = lambda at: np.conj(a) * dirichlet(-(at + nu), n) + dc * dirichlet(-at, n)
    xm, xp = xm - leak(nu - 0.5), xp - leak(nu + 0.5)
    nu_new = nu + float(np.clip(0.5 * ((xp + xm) / (xp - xm)).real, -1, 1))
    a, dc = real_fit(x0, s, nu, n)
    proj = 2 * (np.conj(a) * x0).real + dc * s
    noise = max((x @ x - proj) / (n - 3), 1e-300)
    return nu_new, 2 * abs(a) ** 2 / noise


def estimate_batched(xs, band):
    """The same on a (blocks, n) matrix, vectorised over blocks."""
    b, n = xs.shape
    spec = np.fft.rfft(xs, axis=1)
    lo, hi = band
    k = lo + np.argmax(np.abs(spec[:, lo:hi + 1]) ** 2, axis=1)
    r = np.arange(b)
    xm, x0, xp = spec[r, k - 1], spec[r, k], spec[r, k + 1]
    c = np.pi / n
    nu = k + np.clip(-((xp - xm) / (2 * x0 - xm - xp)).real * np.tan(c) / c, -0.5, 0.5)
    t = np.arange(n)
    ph = lambda f: np.exp(-2j * np.pi * f[:, None] * t[None, :] / n)
    xm = np.einsum("bn,bn->b", ph(nu - 0.5), xs)
    x0 = np.einsum("bn,bn->b", ph(nu), xs)
    xp = np.einsum("bn,bn->b", ph(nu + 0.5), xs)
    s = xs.sum(axis=1)
    s2, s1 = dirichlet(2 * nu, n), dirichlet(nu, n)
    h = np.zeros((b, 3, 3))
    h[:, 0, 0], h[:, 1, 1], h[:, 2, 2] = 2 * (n + s2.real), 2 * (n - s2.real), n
    h[:, 0, 1] = h[:, 1, 0] = -2 * s2.imag
    h[:, 0, 2] = h[:, 2, 0] = 2 * s1.real
    h[:, 1, 2] = h[:, 2, 1] = -2 * s1.imag
    th = np.linalg.solve(h, np.stack([2 * x0.real, 2 * x0.imag, s], axis=1)[..., None])[..., 0]
    a, dc = th[:, 0] + 1j * th[:, 1], th[:, 2]
    leak = lambda at: np.conj(a) * dirichlet(-(at + nu), n) + dc * dirichlet(-at, n)
    xm, xp = xm - leak(nu - 0.5), xp - leak(nu + 0.5)
    return nu + np.clip(0.5 * ((xp + xm) / (xp - xm)).real, -1, 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tldv", required=True)
    ap.add_argument("--blocks", type=int, default=400)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--nsnr-db", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args()
    n, b = a.n, a.blocks
    rng = np.random.default_rng(a.seed)
    f = rng.uniform(0.05 * n / 2, 0.95 * n / 2, b)
    eta = 10 ** ((a.nsnr_db - 10 * np.log10(n)) / 10)
    sigma = 1 / np.sqrt(2 * eta)
    t = np.arange(n)
    xs = (np.cos(2 * np.pi * f[:, None] * t / n + rng.uniform(0, 2 * np.pi, (b, 1)))
          + sigma * rng.standard_normal((b, n))).astype(np.float32)
    x64 = xs.astype(np.float64)
    band = (2, n // 2 - 2)  # the Rust default: 2 bins guard at DC and Nyquist

    t0 = time.perf_counter()
    loop = np.array([estimate(x, band)[0] for x in x64])
    t_loop = (time.perf_counter() - t0) / b
    t0 = time.perf_counter()
    batched = estimate_batched(x64, band)
    t_batch = (time.perf_counter() - t0) / b

    with tempfile.NamedTemporaryFile(suffix=".f32", delete=False) as fh:
        fh.write(xs.astype("<f4").tobytes())
        path = fh.name
    try:
        out = subprocess.run(
            [a.tldv, "estimate", "--fs-hz", str(n), "--n", str(n), "--format", "f32",
             "--min-block-snr-db", "-1000", "--json", "--input", path],
            check=True, capture_output=True, text=True).stdout
    finally:
        os.unlink(path)
    rust = np.array([json.loads(l)["peak_hz"] for l in out.splitlines()], dtype=float)
    crlb = 12 / ((2 * np.pi) ** 2 * eta * n * (n * n - 1)) * n * n  # bins^2
    rmse = lambda e: float(np.sqrt(np.mean((e - f) ** 2) / crlb))
    print(json.dumps({
        "n": n, "blocks": b, "nsnr_db": a.nsnr_db, "numpy": np.__version__,
        "numpy_loop_us_per_block": t_loop * 1e6,
        "numpy_batched_us_per_block": t_batch * 1e6,
        "rmse_over_sqrt_crlb": {"rust": rmse(rust), "numpy": rmse(loop)},
        "max_abs_diff_bins": {"rust_vs_numpy": float(np.max(np.abs(rust - loop))),
                              "loop_vs_batched": float(np.max(np.abs(batched - loop)))},
    }))


if __name__ == "__main__":
    sys.exit(main())
