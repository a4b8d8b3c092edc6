"""MCAP output read back by two independent readers, rosbags (what ROS 2 tools are built on
here) and mcap + mcap-ros2-support (Foxglove's): schema, fields, offsets, stamps, points."""

from pathlib import Path

import numpy as np
import pytest

import pantilt
from conftest import bound, eq5

rosbags = pytest.importorskip("rosbags")
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

P, T = [0.01, -0.02, 0.08], [0.03, 0.01, 0.02]
RIG = pantilt.Rig(pan_translation=P, tilt_translation=T, angle_unit="deg")
FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32


def scan(path: Path, rng, n: int) -> np.ndarray:
    s = np.column_stack([rng.uniform(0.5, 30, n), rng.uniform(-180, 180, n), rng.uniform(-80, 80, n)])
    s = s.astype(np.float32)
    s[::17, 0] = 0.0  # no return: dropped
    s.tofile(path)
    return s


def reference(s: np.ndarray, flu: bool = True) -> np.ndarray:
    s = s[s[:, 0] > 0].astype(np.float64)
    x = eq5(P, T, s[:, 0], np.radians(s[:, 1]), np.radians(s[:, 2]))
    if flu:
        x[:, 1] = -x[:, 1]  # REP-103: y left
    return x


def rosbags_messages(path: Path):
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        return [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def points_of(msg, names) -> np.ndarray:
    """The named float32 fields of a PointCloud2 as columns, read through its own offsets."""
    assert not msg.is_bigendian
    data = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height * msg.width, msg.point_step)
    by_name = {f.name: f for f in msg.fields}
    cols = []
    for name in names:
        f = by_name[name]
        assert f.datatype == FLOAT32 and f.count == 1, (name, f)
        cols.append(data[:, f.offset : f.offset + 4].copy().view("<f4")[:, 0])
    return np.column_stack(cols)


def test_one_pointcloud2_per_input_in_the_ros_frame(tmp_path, rng, backend):
    a, b = scan(tmp_path / "a.bin", rng, 5000), scan(tmp_path / "b.bin", rng, 3000)
    out = tmp_path / "scan.mcap"
    counts = pantilt.convert([tmp_path / "a.bin", tmp_path / "b.bin"], out, rig=RIG, backend=backend, fields=["range"])
    assert counts.written == len(reference(a)) + len(reference(b))

    # The file itself: ROS 2 profile, the ros2msg schema, CDR messages.
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        (schema,) = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("sensor_msgs/msg/PointCloud2", "ros2msg")
        assert b"sensor_msgs/PointField[] fields" in schema.data
        (channel,) = summary.channels.values()
        assert (channel.topic, channel.message_encoding) == ("/pantilt/points", "cdr")
        assert summary.statistics.message_count == 2

    messages = rosbags_messages(out)
    assert [m[:2] for m in messages] == [("/pantilt/points", "sensor_msgs/msg/PointCloud2")] * 2
    for (_, _, _, msg), s in zip(messages, [a, b]):
        want = reference(s)
        assert msg.header.frame_id == "pantilt"
        assert (msg.height, msg.width) == (1, len(want))
        assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
            ("x", 0, FLOAT32, 1),
            ("y", 4, FLOAT32, 1),
            ("z", 8, FLOAT32, 1),
            ("range", 12, FLOAT32, 1),
        ]
        assert msg.point_step == 16 and msg.row_step == 16 * len(want) and msg.is_dense
        got = points_of(msg, ["x", "y", "z", "range"])
        d = s[s[:, 0] > 0, 0].astype(np.float64)
        err = np.abs(got[:, :3] - want).max(axis=1)
        assert (err <= bound(P, T, d)).all(), err.max()
        np.testing.assert_array_equal(got[:, 3], s[s[:, 0] > 0, 0])


def test_message_samples_and_rate_stamp_the_messages(tmp_path, rng):
    s = scan(tmp_path / "a.bin", rng, 1000)
    out = tmp_path / "split.mcap"
    pantilt.convert(tmp_path / "a.bin", out, rig=RIG, message_samples=300, rate=2000.0, topic="/scanner/cloud", frame_id="lidar_link")
    # mcap-ros2-support: stamps and sizes. A message holds N samples' points (the dropped
    # ones leave it shorter); its stamp is its first sample's index at the rate.
    with open(out, "rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert [channel.topic for _, channel, _, _ in msgs] == ["/scanner/cloud"] * 4
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, _, m in msgs]
    assert stamps == [0, 150_000_000, 300_000_000, 450_000_000]
    assert [message.log_time for _, _, message, _ in msgs] == stamps
    valid = s[:, 0] > 0
    assert [m.width for _, _, _, m in msgs] == [int(valid[i : i + 300].sum()) for i in range(0, 1000, 300)]
    assert {m.header.frame_id for _, _, _, m in msgs} == {"lidar_link"}
    # rosbags: every point, in order, across the messages.
    got = np.concatenate([points_of(m[3], ["x", "y", "z"]) for m in rosbags_messages(out)])
    err = np.abs(got - reference(s)).max(axis=1)
    assert (err <= bound(P, T, s[valid, 0])).all()


def test_the_seed_frame_when_asked_and_an_empty_scan(tmp_path, rng):
    s = scan(tmp_path / "a.bin", rng, 100)
    pantilt.convert(tmp_path / "a.bin", tmp_path / "seed.mcap", rig=RIG, frame="seed")
    (_, _, _, msg), = rosbags_messages(tmp_path / "seed.mcap")
    got = points_of(msg, ["x", "y", "z"])
    assert np.abs(got - reference(s, flu=False)).max() <= 1e-5
    np.zeros((0, 3), np.float32).tofile(tmp_path / "empty.bin")
    pantilt.convert(tmp_path / "empty.bin", tmp_path / "empty.mcap")
    (_, _, _, msg), = rosbags_messages(tmp_path / "empty.mcap")
    assert msg.width == 0 and len(msg.data) == 0


def test_bad_mcap_options_are_value_errors(tmp_path, rng):
    scan(tmp_path / "a.bin", rng, 10)
    with pytest.raises(ValueError, match="message_samples|message samples"):
        pantilt.convert(tmp_path / "a.bin", tmp_path / "x.mcap", message_samples=0)
    with pytest.raises(ValueError, match="rate"):
        pantilt.convert(tmp_path / "a.bin", tmp_path / "x.mcap", rate=-1.0)
    assert not (tmp_path / "x.mcap").exists()


def test_split_by_writes_an_mcap_per_run(tmp_path):
    (tmp_path / "log.csv").write_text("run,distance,pan,tilt\n" + "".join(f"{r},{1 + i},{i},0\n" for r in (1, 2) for i in range(5)))
    counts = pantilt.convert(tmp_path / "log.csv", tmp_path / "scan.mcap", split_by="run", message_samples=2)
    assert sorted(Path(p).name for p, _ in counts.outputs) == ["scan-1.mcap", "scan-2.mcap"]
    for run in (1, 2):
        messages = rosbags_messages(tmp_path / f"scan-{run}.mcap")
        # Sample indices are the input's: run 2's samples are 5..9, windows [4,6) [6,8) [8,10).
        assert [m[3].width for m in messages] == ([2, 2, 1] if run == 1 else [1, 2, 2])
        got = np.concatenate([points_of(m[3], ["x", "y", "z"]) for m in messages])
        d = np.arange(1, 6, dtype=np.float64)
        want = eq5([0, 0, 0], [0, 0, 0], d, np.radians(np.arange(5.0)), np.zeros(5))
        want[:, 1] = -want[:, 1]
        assert np.abs(got - want).max() <= 1e-5


def test_a_time_column_stamps_the_messages(tmp_path):
    # An Arduino's millis(), 25 ms apart from 5 s after boot; message windows of 4 samples.
    rows = "".join(f"{5000 + 25 * i},{2.0 + i / 10},{i},5\n" for i in range(10))
    (tmp_path / "log.csv").write_text("millis,distance,pan,tilt\n" + rows)
    pantilt.convert(tmp_path / "log.csv", tmp_path / "t.mcap", message_samples=4, rate=1.0)
    with open(tmp_path / "t.mcap", "rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    # The time column wins over rate=: each message at its first sample's millis().
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, _, m in msgs]
    assert stamps == [5_000_000_000, 5_100_000_000, 5_200_000_000]
    assert [m.width for _, _, _, m in msgs] == [4, 4, 2]
