#!/usr/bin/env python3
"""The whole render job, pantilt against the numpy + Open3D peer (open3d_render_peer.py),
interleaved in one run: raw f32 samples on disk -> 1920x1080 16-bit PNG of millimetres, the
same camera. Medians of the wall times of whole processes (start-up, reading, drawing and
writing included), and pantilt's start-up alone: the same command on a file of one sample.

    python3 scripts/render_vs_peer.py target/release/pantilt [runs]

Needs numpy and open3d (see open3d_render_peer.py).
"""
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CAMERA = ["--eye", "0,0,0", "--look-at", "1,0,0", "--fov", "90", "--size", "1920x1080"]


def synthetic(n: int) -> np.ndarray:
    """pantilt::bench::synthetic: 1-31 m, a full turn of pan, +-60 degrees of tilt."""
    f = np.arange(n, dtype=np.float32)
    out = np.empty((n, 3), dtype=np.float32)
    out[:, 0] = 1.0 + np.fmod(f * np.float32(0.37), np.float32(30.0))
    out[:, 1] = np.fmod(f * np.float32(0.13), np.float32(360.0)) - np.float32(180.0)
    out[:, 2] = np.fmod(f * np.float32(0.071), np.float32(120.0)) - np.float32(60.0)
    return out


def timed(cmd: list) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def main() -> None:
    pantilt = sys.argv[1]
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        one = tmp / "one.bin"
        synthetic(1).tofile(one)
        print("| samples | pantilt (cpu) | pantilt start-up | numpy + Open3D | ratio |")
        print("| ---: | ---: | ---: | ---: | ---: |")
        for n in [1 << 24, 1 << 20]:
            scan = tmp / f"scan{n}.bin"
            synthetic(n).tofile(scan)
            ours, start, peer = [], [], []
            for _ in range(runs):
                base = [pantilt, "render", "--backend", "cpu", *CAMERA, "-o"]
                ours.append(timed([*base, str(tmp / "a.png"), str(scan)]))
                start.append(timed([*base, str(tmp / "c.png"), str(one)]))
                peer.append(timed([sys.executable, str(HERE / "open3d_render_peer.py"), str(scan), str(tmp / "b.png")]))
            o, s, p = (statistics.median(x) for x in (ours, start, peer))
            print(f"| {n} | {o:.3f} s | {s:.3f} s | {p:.3f} s | {p / o:.1f}x |", flush=True)


if __name__ == "__main__":
    main()
