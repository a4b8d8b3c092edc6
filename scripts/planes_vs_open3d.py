#!/usr/bin/env python3
"""Points on planes before and after a calibration, counted by Open3D rather than by pantilt.

    scripts/planes_vs_open3d.py PANTILT SCAN START.toml FITTED.toml [convert options...]

converts SCAN with each rig (`PANTILT convert`, the options after the rig files passed on,
e.g. `--column pan=pan_cmd_deg --column tilt=tilt_cmd_deg`), then finds planes in each cloud
with Open3D's RANSAC (`segment_plane`, one plane after another from the points left) with the
same settings for both, and prints the points on them. A rig that straightens the room's walls
puts more of its points on planes at the same inlier distance. Needs open3d (the Python test
extras install it).
"""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import open3d as o3d

# The settings, the same for both clouds: a hobby rangefinder's 4 cm of noise is within 5 cm of
# its plane two times in three (PLANE_DISTANCE in the environment sets another, in metres);
# planes of at least 2 % of the points, at most 12 of them.
DISTANCE = float(os.environ.get("PLANE_DISTANCE", "0.05"))
MIN_SHARE = 0.02
MAX_PLANES = 12


def points_on_planes(cloud: o3d.geometry.PointCloud) -> tuple[int, int, list[int]]:
    """The points on planes, the points, and each plane's points."""
    total = len(cloud.points)
    rest, sizes = cloud, []
    while len(sizes) < MAX_PLANES and len(rest.points) >= 3:
        _, inliers = rest.segment_plane(DISTANCE, 3, 2000)
        if len(inliers) < MIN_SHARE * total:
            break
        sizes.append(len(inliers))
        rest = rest.select_by_index(inliers, invert=True)
    return sum(sizes), total, sizes


def main() -> None:
    if len(sys.argv) < 5:
        sys.exit(__doc__)
    pantilt, scan, start, fitted, *options = sys.argv[1:]
    o3d.utility.random.seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        for name, rig in (("start", start), ("fitted", fitted)):
            ply = Path(tmp) / f"{name}.ply"
            subprocess.run(
                [pantilt, "convert", scan, "--rig", rig, "-o", str(ply), "-q", *options], check=True
            )
            cloud = o3d.io.read_point_cloud(str(ply))
            cloud.points = o3d.utility.Vector3dVector(np.asarray(cloud.points, dtype=np.float64))
            on, total, sizes = points_on_planes(cloud)
            print(f"{name:6} {on:7d} of {total:7d} points on {len(sizes)} planes "
                  f"({100 * on / total:.1f} %): {sizes}")


if __name__ == "__main__":
    main()
