#!/usr/bin/env python3
"""The depth-render peer a user would write instead of `pantilt render`: raw f32 (distance,
pan, tilt; metres, degrees) -> points with numpy (seed eq. 5) -> Open3D's
t.geometry.PointCloud.project_to_depth_image -> 16-bit PNG of millimetres. The camera is
pantilt's `--eye 0,0,0 --look-at 1,0,0 --fov 90 --size 1920x1080`.

    python3 scripts/open3d_render_peer.py scan.bin depth.png

Needs `pip install numpy open3d` (and Debian's libusb-1.0-0 for Open3D 0.20).
"""
import sys
import time

import numpy as np
import open3d as o3d


def main() -> None:
    src, dst = sys.argv[1], sys.argv[2]
    t0 = time.perf_counter()
    raw = np.fromfile(src, dtype="<f4").reshape(-1, 3)
    d, a, b = raw[:, 0], np.radians(raw[:, 1]), np.radians(raw[:, 2])
    cb = np.cos(b)
    xyz = np.empty((raw.shape[0], 3), dtype=np.float32)
    xyz[:, 0] = d * np.cos(a) * cb
    xyz[:, 1] = d * np.sin(a) * cb
    xyz[:, 2] = d * np.sin(b)
    t1 = time.perf_counter()
    w, h = 1920, 1080
    f = (w / 2) / np.tan(np.radians(90) / 2)
    intrinsics = o3d.core.Tensor([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], o3d.core.float64)
    # Seed frame (x forward, y right, z up) to Open3D's camera (x right, y down, z forward).
    extrinsics = o3d.core.Tensor(
        [[0, 1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], o3d.core.float64
    )
    pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(xyz))
    depth = pcd.project_to_depth_image(w, h, intrinsics, extrinsics, depth_scale=1000.0, depth_max=65.535)
    t2 = time.perf_counter()
    mm = np.asarray(depth.as_tensor().numpy()).reshape(h, w)
    o3d.t.io.write_image(dst, o3d.t.geometry.Image(o3d.core.Tensor(mm.astype(np.uint16))))
    t3 = time.perf_counter()
    print(
        f"transform {t1 - t0:.2f} s, projection {t2 - t1:.2f} s "
        f"({raw.shape[0] / (t2 - t1) / 1e6:.1f} M points/s), write {t3 - t2:.2f} s, "
        f"total {t3 - t0:.2f} s",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
