#!/usr/bin/env python3
"""pantilt.transform against the numpy peer's vectorized eq. 5 and against the Rust API, in
one process, on the same 16 Mi samples (BENCHMARKS.md quotes it; build the wheel --release).

    python python/bench_transform.py [--samples N] [--runs R]
"""

import argparse
import statistics
import time
from typing import Callable

import numpy as np
from numpy.typing import NDArray

import pantilt
from pantilt import _native

P, T = (0.0, 0.0, 0.08), (0.03, 0.01, 0.02)


def numpy_peer(raw: NDArray[np.float32]) -> NDArray[np.float32]:
    """What a numpy user writes: eq. 5 expanded, vectorized, in float32 (scripts/numpy_peer.py)."""
    d, a, b = raw[:, 0], np.radians(raw[:, 1]), np.radians(raw[:, 2])
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    u = d * cb + np.float32(T[0])
    xyz = np.empty(raw.shape, dtype=np.float32)
    xyz[:, 0] = ca * u - sa * np.float32(T[1]) + np.float32(P[0])
    xyz[:, 1] = sa * u + ca * np.float32(T[1]) + np.float32(P[1])
    xyz[:, 2] = d * sb + np.float32(T[2] + P[2])
    return xyz


def median_seconds(f: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=16 << 20)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    n = args.samples
    raw = np.column_stack([rng.uniform(0.1, 40, n), rng.uniform(-180, 180, n), rng.uniform(-90, 90, n)]).astype(np.float32)
    rig = pantilt.Rig(pan_translation=list(P), tilt_translation=list(T))
    # Warm up: the backends open once per process.
    pantilt.transform(raw[:1000], rig, backend="cpu")
    out = np.empty_like(raw)
    rows = []
    # Interleaved, so that the machine's drift touches every row alike.
    for _ in range(args.runs):
        rows.append(
            (
                _native._rust_transform_seconds(raw, rig, 1, fresh=True),
                median_seconds(lambda: pantilt.transform(raw, rig, backend="cpu"), 1),
                _native._rust_transform_seconds(raw, rig, 1, fresh=False),
                median_seconds(lambda: pantilt.transform(raw, rig, backend="cpu", out=out), 1),
                median_seconds(lambda: numpy_peer(raw), 1),
            )
        )
    rust_new, cpu_new, rust_out, cpu_out, peer = (statistics.median(c) for c in zip(*rows))
    rate = lambda s: n / s / 1e6  # noqa: E731
    print(f"{n} samples, median of {args.runs} interleaved runs")
    print(f"  Rust API, fresh output buffers       {rust_new:8.4f} s  {rate(rust_new):7.1f} M samples/s")
    print(f"  pantilt.transform(backend='cpu')     {cpu_new:8.4f} s  {rate(cpu_new):7.1f} M samples/s  {cpu_new / rust_new:5.2f}x the Rust API's time")
    print(f"  Rust API, buffers reused             {rust_out:8.4f} s  {rate(rust_out):7.1f} M samples/s")
    print(f"  pantilt.transform(..., out=points)   {cpu_out:8.4f} s  {rate(cpu_out):7.1f} M samples/s  {cpu_out / rust_out:5.2f}x the Rust API's time")
    print(f"  numpy peer (vectorized eq. 5)        {peer:8.4f} s  {rate(peer):7.1f} M samples/s  pantilt {peer / cpu_new:5.1f}x / {peer / cpu_out:5.1f}x faster")
    try:
        pantilt.transform(raw[:1000], rig, backend="gpu")
        gpu = median_seconds(lambda: pantilt.transform(raw, rig, backend="gpu"), args.runs)
        print(f"  pantilt.transform(backend='gpu')     {gpu:8.4f} s  {rate(gpu):7.1f} M samples/s")
    except ValueError as e:
        print(f"  gpu: {e}")


if __name__ == "__main__":
    main()
