#!/usr/bin/env python3
"""Writing LAZ (and LAS beside it): `pantilt convert` as a whole process (raw f32 samples on
disk -> the file) against laspy + lazrs writing the same points (the points handed to it in
memory, its start-up and the write timed; lazrs in parallel, its fastest backend), interleaved
in one run; medians of the wall times.

    python3 scripts/laz_vs_laspy.py target/release/pantilt [runs]

Needs numpy, laspy and lazrs (pip install laspy lazrs), and the pantilt Python package for the
points (pantilt.transform, the same f32 points the command writes).
"""
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PEER = r"""
import sys, time, numpy as np, laspy
t = time.perf_counter()
pts = np.load(sys.argv[1])
header = laspy.LasHeader(point_format=6, version="1.4")
header.scales = [1e-4] * 3
header.offsets = [0.0] * 3
las = laspy.LasData(header)
las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
if sys.argv[2].endswith(".laz"):
    las.write(sys.argv[2], laz_backend=laspy.LazBackend.LazrsParallel)
else:
    las.write(sys.argv[2])
"""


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
    import pantilt

    exe = sys.argv[1]
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    n = 1 << 24
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        samples = synthetic(n)
        scan = tmp / "s16.bin"
        samples.tofile(scan)
        pts = tmp / "points.npy"
        np.save(pts, pantilt.transform(samples, backend="cpu"))
        peer = tmp / "peer.py"
        peer.write_text(PEER)
        times = {k: [] for k in ["pantilt las", "laspy las", "pantilt laz", "laspy laz"]}
        for _ in range(runs):
            for ext in ["las", "laz"]:
                out = tmp / f"out.{ext}"
                times[f"pantilt {ext}"].append(timed([exe, "convert", str(scan), "-o", str(out), "-q"]))
                size_p = out.stat().st_size
                out.unlink()
                times[f"laspy {ext}"].append(timed([sys.executable, str(peer), str(pts), str(out)]))
                size_l = out.stat().st_size
                out.unlink()
                times[f"size {ext}"] = (size_p, size_l)
        print(f"{n} samples, medians of {runs} interleaved runs")
        print("| output | pantilt convert | laspy + lazrs | ratio | sizes (pantilt, laspy) |")
        print("| --- | ---: | ---: | ---: | ---: |")
        for ext in ["las", "laz"]:
            a = statistics.median(times[f"pantilt {ext}"])
            b = statistics.median(times[f"laspy {ext}"])
            sp, sl = times[f"size {ext}"]
            print(f"| .{ext} | {a:.2f} s | {b:.2f} s | {b / a:.2f} x | {sp / 1e6:.0f} MB, {sl / 1e6:.0f} MB |")


if __name__ == "__main__":
    main()
