"""A numpy user's scan to an Open3D point cloud: one line to transform, one to view.

    python quickstart.py [scan.csv]      # without a file: a synthetic room scan

Opens a window where there is a display; else writes quickstart.ply.
"""

import os
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

import pantilt


def synthetic_scan() -> NDArray[np.float64]:
    """A 4 m sphere around the scanner, pan -180..180, tilt -60..60 degrees, in centimetres."""
    pan, tilt = np.meshgrid(np.arange(-180.0, 180.0, 1.0), np.arange(-60.0, 60.0, 1.0))
    distance = np.full(pan.size, 400.0)
    return np.column_stack([distance, pan.ravel(), tilt.ravel()])


def main() -> None:
    rig = pantilt.Rig(angle_unit="deg", distance_unit="cm", pan_translation=[0, 0, 0.08])
    samples = pantilt.read(sys.argv[1], on_bad_line="warn") if len(sys.argv) > 1 else synthetic_scan()
    points, valid = pantilt.transform(samples, rig, return_valid=True)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[valid].astype(np.float64)))
    print(f"{valid.sum()} of {len(valid)} samples are points")
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        o3d.visualization.draw_geometries([cloud])
    else:
        o3d.io.write_point_cloud(Path("quickstart.ply"), cloud)
        print("no display: wrote quickstart.ply")


if __name__ == "__main__":
    main()
