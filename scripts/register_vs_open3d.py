#!/usr/bin/env python3
"""`pantilt register` beside Open3D's global registration pipeline, on hobby sites.

Each site is a furnished room (the tests' workshop: a cupboard, a bench, a crate, a pillar
and a corner shelf) scanned from 3 or 4 random spots, several metres apart and at any yaw,
by a hobby rangefinder (1 cm noise) on a 1-degree grid, pan a whole turn and tilt -60..60.
The rays are cast here with numpy, independently of pantilt's own scene code.

pantilt: the whole `pantilt register` process on the CSV scans (reading, registering,
writing the site file). Open3D: the whole pipeline as its tutorial builds it, on the same
clouds as PLY (written beforehand by `pantilt convert`, not timed): reading, voxel
down-sampling, normals, FPFH, RANSAC on feature matches, point-to-plane ICP, each station
against station 0, at voxel sizes of 5, 10 and 20 cm; the best voxel size of each site is
the one reported. Open3D is timed twice: the pipeline's calls inside this process, and the
whole script as a process of its own at the best voxel size (`python3`, `import open3d`, the
same pipeline: what the issue compares with the whole `pantilt register` process). A
station's error is the RMS displacement of its own points placed by the fitted pose against
the true one. Runs are interleaved.

    python3 scripts/register_vs_open3d.py [--pantilt target/release/pantilt] [--sites 3]
    python3 scripts/register_vs_open3d.py --write-site big --stations 10 --step 0.2
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOM = ((-4.0, -3.0, -1.2), (5.0, 4.0, 1.4))
BOXES = [
    ((3.9, 1.5, -1.2), (5.0, 3.6, 0.9)),
    ((-1.5, 2.0, -1.2), (0.3, 3.0, -0.45)),
    ((1.0, -2.2, -1.2), (1.7, -1.4, -0.5)),
    ((-2.8, -1.2, -1.2), (-2.4, -0.8, 1.4)),
    ((-4.0, -3.0, -1.2), (-2.9, -2.2, 0.2)),
]


def rot(yaw_deg):
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def slabs(lo, hi, o, d):
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (np.array(lo) - o) / d
        t1 = (np.array(hi) - o) / d
    near = np.minimum(t0, t1).max(axis=1)
    far = np.maximum(t0, t1).min(axis=1)
    return near, far


def scan(position, yaw, rng, step=1.0, noise=0.01):
    pan = np.arange(-180.0, 180.0, step)
    tilt = np.arange(-60.0, 60.0 + step / 2, step)
    a, b = np.meshgrid(np.radians(pan), np.radians(tilt), indexing="ij")
    a, b = a.ravel(), b.ravel()
    local = np.stack([np.cos(b) * np.cos(a), np.cos(b) * np.sin(a), np.sin(b)], axis=1)
    d = local @ rot(yaw).T
    o = np.array(position)
    _, dist = slabs(*ROOM, o, d)
    for lo, hi in BOXES:
        near, far = slabs(lo, hi, o, d)
        hit = (near <= far) & (near >= 0)
        dist = np.where(hit & (near < dist), near, dist)
    dist = dist + rng.normal(0.0, noise, dist.shape)
    return np.degrees(a), np.degrees(b), dist, local


def spots(rng, n, apart=2.5):
    out = []
    while len(out) < n:
        p = np.array([rng.uniform(ROOM[0][k] + 1.0, ROOM[1][k] - 1.0) for k in range(2)] + [rng.uniform(-0.2, 0.3)])
        clear = all(not np.all((p > np.array(lo) - 0.5) & (p < np.array(hi) + 0.5)) for lo, hi in BOXES)
        if clear and all(np.linalg.norm(p - q) > apart for q, _ in out):
            out.append((p, rng.uniform(-180, 180)))
    return out


def rms_error(local_pts, fit_r, fit_t, true_r, true_t):
    diff = local_pts @ fit_r.T + fit_t - (local_pts @ true_r.T + true_t)
    return float(np.sqrt((diff**2).sum(axis=1).mean()))


def relative(truth, k):
    (p0, y0), (pk, yk) = truth[0], truth[k]
    r0 = rot(y0)
    return r0.T @ rot(yk), r0.T @ (pk - p0)


def open3d_register(o3d, plys, voxel):
    reg = o3d.pipelines.registration
    def prep(path):
        pc = o3d.io.read_point_cloud(path)
        down = pc.voxel_down_sample(voxel)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 2, max_nn=30))
        f = reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 5, max_nn=100))
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=voxel, max_nn=30))
        return pc, down, f
    clouds = [prep(p) for p in plys]
    poses = [np.eye(4)]
    for pc, down, f in clouds[1:]:
        tgt = clouds[0]
        dist = voxel * 1.5
        ransac = reg.registration_ransac_based_on_feature_matching(
            down, tgt[1], f, tgt[2], True, dist,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(100000, 0.999))
        icp = reg.registration_icp(pc, tgt[0], voxel * 0.4, ransac.transformation,
                                   reg.TransformationEstimationPointToPlane())
        poses.append(icp.transformation)
    return poses


def write_site(folder, stations, step, seed=7):
    """Writes `stations` CSV scans of one site (every `step` degrees) into `folder`, for timing
    and memory on big scans: `/usr/bin/time -v pantilt register folder/s*.csv -o site.toml`."""
    rng = np.random.default_rng(seed)
    os.makedirs(folder, exist_ok=True)
    for k, (p, yaw) in enumerate(spots(rng, stations, apart=1.5)):
        pan, tilt, dist, _ = scan(p, yaw, rng, step=step)
        np.savetxt(os.path.join(folder, f"s{k}.csv"), np.stack([pan, tilt, dist], 1), fmt="%.3f",
                   delimiter=",", header="pan,tilt,distance", comments="")
        print(f"{folder}/s{k}.csv: {len(dist)} samples", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pantilt", default="target/release/pantilt")
    ap.add_argument("--sites", type=int, default=3)
    ap.add_argument("--write-site", metavar="FOLDER", help="only write one site's scans there")
    ap.add_argument("--stations", type=int, default=10)
    ap.add_argument("--step", type=float, default=0.2)
    args = ap.parse_args()
    if args.write_site:
        write_site(args.write_site, args.stations, args.step)
        return
    import open3d as o3d
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    rows = []
    for n in (3, 4):
        for seed in range(args.sites):
            rng = np.random.default_rng(1000 * n + seed)
            truth = spots(rng, n)
            with tempfile.TemporaryDirectory() as d:
                csvs, plys, locals_ = [], [], []
                for k, (p, yaw) in enumerate(truth):
                    pan, tilt, dist, local = scan(p, yaw, rng)
                    path = os.path.join(d, f"s{k}.csv")
                    np.savetxt(path, np.stack([pan, tilt, dist], 1), fmt="%.3f", delimiter=",",
                               header="pan,tilt,distance", comments="")
                    csvs.append(path)
                    ply = os.path.join(d, f"s{k}.ply")
                    subprocess.run([args.pantilt, "convert", path, "-o", ply, "-q"], check=True)
                    plys.append(ply)
                    locals_.append(local * dist[:, None])
                site = os.path.join(d, "site.toml")
                report = os.path.join(d, "report.json")
                t = time.perf_counter()
                ok = subprocess.run([args.pantilt, "register", *csvs, "-o", site, "--report", report, "-q"],
                                    capture_output=True, text=True)
                t_pantilt = time.perf_counter() - t
                if ok.returncode == 0:
                    st = json.load(open(report))["stations"]
                    err_p = max(rms_error(locals_[k], rot(s["pose"]["yaw"]), np.array(s["pose"]["position"]),
                                          *relative(truth, k)) for k, s in enumerate(st))
                else:
                    err_p = float("nan")
                    print("pantilt refused:", ok.stderr.strip().splitlines()[-1], file=sys.stderr)
                best = None
                for voxel in (0.05, 0.1, 0.2):
                    t = time.perf_counter()
                    poses = open3d_register(o3d, plys, voxel)
                    t_o3d = time.perf_counter() - t
                    # PLY is in pantilt's seed frame, the same frame the truth is in.
                    err = max(rms_error(locals_[k], m[:3, :3], m[:3, 3], *relative(truth, k))
                              for k, m in enumerate(poses))
                    if best is None or err < best[1]:
                        best = (voxel, err, t_o3d)
                # The whole Open3D script as a process, at the best voxel: interpreter, import,
                # reading and registering, as a user runs it.
                here = os.path.dirname(os.path.abspath(__file__))
                job = (f"import sys; sys.path.insert(0, {here!r}); import open3d as o3d; "
                       f"o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error); "
                       f"import register_vs_open3d as r; r.open3d_register(o3d, {plys!r}, {best[0]!r})")
                t = time.perf_counter()
                subprocess.run([sys.executable, "-c", job], check=True)
                t_script = time.perf_counter() - t
                rows.append((n, seed, err_p, t_pantilt, *best, t_script))
                print(f"{n} stations, site {seed}: pantilt {err_p * 1e3:.2f} mm in {t_pantilt:.2f} s; "
                      f"Open3D best at {best[0] * 100:.0f} cm: {best[1] * 1e3:.2f} mm in {best[2]:.2f} s (the whole script {t_script:.2f} s)", flush=True)
    print("\n| stations | site | pantilt worst station | pantilt process | Open3D best voxel | Open3D worst station | Open3D calls | Open3D script | speed-up (script, calls) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n, seed, ep, tp, vox, eo, to, ts in rows:
        print(f"| {n} | {seed} | {ep * 1e3:.2f} mm | {tp:.2f} s | {vox * 100:.0f} cm | {eo * 1e3:.1f} mm | {to:.2f} s | {ts:.2f} s | {ts / tp:.1f}×, {to / tp:.1f}× |")


if __name__ == "__main__":
    main()
