"""A ROS 2 bag of a tilting 2D lidar, written by rosbags (not by pantilt): LaserScan and the
stand's JointState in an MCAP bag folder, read by pantilt as samples, each beam at the joint's
position interpolated at its own time, against seed eq. 5 in float64."""

import numpy as np
import pytest

import pantilt
from conftest import bound, eq5

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402


def test_a_rosbags_bag_of_a_tilting_lidar_converts_beam_by_beam(tmp_path):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    scan_t, joint_t = ts.types["sensor_msgs/msg/LaserScan"], ts.types["sensor_msgs/msg/JointState"]
    header, time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]

    def stamp(t):
        return time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))

    rng = np.random.default_rng()
    nod = lambda t: -0.4 + 0.3 * t  # noqa: E731  the stand's angle, radians
    bag = tmp_path / "bag"
    beams, n = [], 181
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        js = w.add_connection("/joint_states", joint_t.__msgtype__, typestore=ts)
        ls = w.add_connection("/scan", scan_t.__msgtype__, typestore=ts)
        for k in range(31):
            t = k * 0.1
            msg = joint_t(header=header(stamp=stamp(t), frame_id="base"), name=["stand"],
                          position=np.array([nod(t)]), velocity=np.array([], float), effort=np.array([], float))
            w.write(js, int(t * 1e9), ts.serialize_cdr(msg, joint_t.__msgtype__))
        for k in range(25):
            t = 0.05 + k * 0.1
            ranges = rng.uniform(0.3, 6.0, n).astype(np.float32)
            ranges[rng.random(n) < 0.05] = np.nan
            msg = scan_t(header=header(stamp=stamp(t), frame_id="laser"), angle_min=-1.5, angle_max=1.5,
                         angle_increment=np.float32(3.0 / (n - 1)), time_increment=2e-4, scan_time=0.1,
                         range_min=0.1, range_max=10.0, ranges=ranges, intensities=np.array([], np.float32))
            w.write(ls, int(t * 1e9), ts.serialize_cdr(msg, scan_t.__msgtype__))
            for i, r in enumerate(ranges):
                tb = t + i * np.float32(2e-4)
                beams.append((r, -1.5 + i * float(np.float32(3.0 / (n - 1))), nod(tb)))
    b = np.array(beams, dtype=np.float64)
    valid = np.isfinite(b[:, 0])
    counts = pantilt.convert(bag, tmp_path / "out.xyz", backend="cpu")
    assert (counts.read, counts.written) == (len(b), int(valid.sum()))
    assert counts.dropped == [("non-finite", int((~valid).sum()))]
    got = np.loadtxt(tmp_path / "out.xyz")
    d, tilt, pan = b[valid, 0], b[valid, 1], b[valid, 2]
    want = eq5((0, 0, 0), (0, 0, 0), d, pan, tilt)
    # The kernel's bound, and the f32 rounding of the interpolated joint angle (u per radian).
    assert np.all(np.linalg.norm(got - want, axis=1) <= bound((0, 0, 0), (0, 0, 0), d) + 2 * 2**-24 * d * 2 + 1e-6)
    info = pantilt.info(bag)
    assert info.columns == ["range", "stand (joint position)", "beam angle", "time"]
    # The choices a recording leaves open, by keyword as on the command line.
    samples = pantilt.read(bag, scan_topic="/scan", joint="stand")
    assert samples.shape == (len(b), 3)
    with pytest.raises(ValueError, match=r"no sensor_msgs/msg/LaserScan topic '/nothing'.*'/scan'"):
        pantilt.read(bag, scan_topic="/nothing")
    with pytest.raises(ValueError, match=r"no joint 'wheel'.*'stand'"):
        pantilt.convert(bag, tmp_path / "x.ply", joint="wheel")
