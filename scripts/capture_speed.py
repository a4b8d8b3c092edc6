#!/usr/bin/env python3
"""`pantilt capture` through a pseudo-terminal as fast as it takes the bytes: N samples of
text (`pan,tilt,distance` lines) and of raw f32 records, with and without `--live`, each
run to `--until samples=N`; the medians of whole runs, from the first byte written to the
process's exit (the output and the log written, the live server stopped).

    python3 scripts/capture_speed.py target/release/pantilt [samples] [runs]
"""
import os
import pty
import statistics
import subprocess
import sys
import tempfile
import time
import tty

import numpy as np


def stream(n: int, raw: bool) -> bytes:
    i = np.arange(n)
    pan, tilt = i % 360 - 180, (i // 360) % 90 - 45
    if raw:
        rec = np.zeros(n, dtype=[("d", "<f4"), ("p", "<f4"), ("t", "<f4")])
        rec["d"], rec["p"], rec["t"] = 2.0 + (i % 1000) / 1000, pan, tilt
        return rec.tobytes()
    lines = [f"{p},{t},2.{k:03d}\n" for p, t, k in zip(pan, tilt, i % 1000)]
    return ("pan,tilt,distance\n" + "".join(lines)).encode()


def run(binary: str, data: bytes, n: int, raw: bool, live: bool, folder: str) -> float:
    master, slave = pty.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    os.close(slave)
    os.set_inheritable(master, False)
    for f in ("out.xyz", "out.log"):
        if os.path.exists(os.path.join(folder, f)):
            os.remove(os.path.join(folder, f))
    args = [binary, "capture", name, "-o", "out.xyz", "--until", f"samples={n}"]
    args += ["--layout", "f32"] if raw else []
    args += ["--live", "127.0.0.1:0"] if live else []
    cap = subprocess.Popen(args, cwd=folder, stderr=subprocess.PIPE, text=True)
    assert cap.stderr is not None
    for line in cap.stderr:
        if "capturing" in line:
            break
    start = time.perf_counter()
    view, at = memoryview(data), 0
    while at < len(view):
        at += os.write(master, view[at : at + (1 << 16)])
    cap.wait()
    took = time.perf_counter() - start
    rest = cap.stderr.read()
    os.close(master)
    if cap.returncode != 0 or f"read {n}," not in rest:
        raise SystemExit(f"the capture failed: {rest}")
    return took


def main() -> None:
    binary = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 2_000_000
    runs = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    data = {raw: stream(n, raw) for raw in (False, True)}
    times: dict = {}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(runs):  # interleaved: the machine's drift falls on every case alike
            for raw in (False, True):
                for live in (False, True):
                    t = run(binary, data[raw], n, raw, live, folder)
                    times.setdefault((raw, live), []).append(t)
    for (raw, live), ts in times.items():
        t = statistics.median(ts)
        what = f"{'raw f32' if raw else 'text'}{' --live' if live else ''}"
        mb = len(data[raw]) / 1e6
        print(f"{what:14} {n} samples ({mb:.0f} MB): {t:.2f} s, {n / t / 1e6:.2f} M samples/s")


if __name__ == "__main__":
    main()
