#!/usr/bin/env python3
"""The peer a user would write instead of pantilt: raw f32 (distance, pan, tilt) in degrees
and metres -> binary little-endian PLY, with numpy, the same rig math (seed eq. 5, all six
translation terms). Used by BENCHMARKS.md to time pantilt against it on the same input.

    python3 scripts/numpy_peer.py scan.bin out.ply [px py pz tx ty tz]
"""
import sys

import numpy as np


def main() -> None:
    src, dst = sys.argv[1], sys.argv[2]
    px, py, pz, tx, ty, tz = (float(v) for v in (sys.argv[3:9] or [0] * 6))
    raw = np.fromfile(src, dtype="<f4").reshape(-1, 3)
    d, a, b = raw[:, 0], np.radians(raw[:, 1]), np.radians(raw[:, 2])
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    u = d * cb + tx
    xyz = np.empty((raw.shape[0], 3), dtype="<f4")
    xyz[:, 0] = ca * u - sa * ty + px
    xyz[:, 1] = sa * u + ca * ty + py
    xyz[:, 2] = d * sb + tz + pz
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {raw.shape[0]}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    with open(dst, "wb") as f:
        f.write(header.encode())
        xyz.tofile(f)


if __name__ == "__main__":
    main()
