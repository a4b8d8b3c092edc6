#!/usr/bin/env python3
"""Streaming from a pipe against reading the file: `pantilt convert` of the same raw samples
to PLY, from the file and from `cat FILE |`, interleaved in one run (medians of whole
processes), and what the pipe alone costs (`cat FILE | cat > /dev/null`).

    python3 scripts/pipe_vs_file.py target/release/pantilt scan.bin [runs]
"""
import os
import statistics
import subprocess
import sys
import tempfile
import time


def piped(first: list, second: list) -> float:
    """Wall time of `first | second`, as a shell runs it."""
    start = time.perf_counter()
    r, w = os.pipe()
    a = subprocess.Popen(first, stdout=w)
    os.close(w)
    b = subprocess.Popen(second, stdin=r, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(r)
    a.wait()
    b.wait()
    if a.returncode or b.returncode:
        raise SystemExit(f"{first} | {second} failed")
    return time.perf_counter() - start


def timed(cmd: list) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    pantilt, scan = sys.argv[1], sys.argv[2]
    runs = int(sys.argv[3]) if len(sys.argv) > 3 else 5
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.ply")
        f, p, c = [], [], []
        for _ in range(runs):
            f.append(timed([pantilt, "convert", scan, "-o", out]))
            p.append(piped(["cat", scan], [pantilt, "convert", "-", "--format", "raw", "-o", out]))
            c.append(piped(["cat", scan], ["cat"]))
        mf, mp, mc = (statistics.median(x) for x in (f, p, c))
        print(f"file {mf:.3f} s, pipe {mp:.3f} s: the pipe at {100 * mf / mp:.0f}% of the file's rate; "
              f"the pipe alone (cat | cat) {mc:.3f} s")


if __name__ == "__main__":
    main()
