"""Points into laspy with per-point ranges, and a depth image as a numpy array.

    python laspy_and_depth.py OUT_DIR
"""

import sys
from pathlib import Path

import laspy  # type: ignore[import-untyped]
import numpy as np
from numpy.typing import NDArray

import pantilt


def scan() -> NDArray[np.float32]:
    """A box room seen from its middle: distances to 3 m walls, degrees."""
    pan, tilt = np.meshgrid(np.arange(-180.0, 180.0, 0.5), np.arange(-45.0, 45.0, 0.5))
    a, b = np.radians(pan.ravel()), np.radians(tilt.ravel())
    d = 3.0 / np.maximum(np.abs(np.cos(a) * np.cos(b)), np.abs(np.sin(a) * np.cos(b)))
    return np.column_stack([d, pan.ravel(), tilt.ravel()]).astype(np.float32)


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(".")
    samples = scan()
    rig = pantilt.Rig(tilt_translation=[0.02, 0.0, 0.03])
    points, valid = pantilt.transform(samples, rig, return_valid=True)

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    las = laspy.LasData(header)
    las.x, las.y, las.z = points[valid, 0], points[valid, 1], points[valid, 2]
    las.intensity = np.clip(samples[valid, 0] * 1000, 0, 65535).astype(np.uint16)
    las.write(str(out / "room.las"))

    depth = pantilt.render(samples, rig, eye=(0, 0, 0), look_at=(1, 0, 0), fov=90, size=(320, 240))
    seen = ~np.isnan(depth)
    print(f"room.las: {valid.sum()} points; depth image {depth.shape}, {seen.mean():.0%} drawn, nearest {np.nanmin(depth):.2f} m")


if __name__ == "__main__":
    main()
