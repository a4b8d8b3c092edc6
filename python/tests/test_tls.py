"""The formats of terrestrial-scanner, GIS and web tools, read back by readers no one here
wrote: E57 by pye57 (libE57Format), LAZ by laspy with lazrs (LASzip)."""

from pathlib import Path

import numpy as np
import pytest

import pantilt
from conftest import room_scan

import copclib
import laspy
import pye57
from laspy import CopcReader

# Two stations of a site, placed by poses with every term non-zero (yaw, pitch, roll, and a
# position with y): the E57 scan's transform must be the pose mirrored into the right-handed
# frame, which only such a pose shows.
POSES = [
    {"position": [1.5, -2.25, 0.4], "yaw": 37.0, "pitch": 4.0, "roll": -3.0},
    {"position": [-3.0, 4.5, -0.2], "yaw": -121.0, "pitch": -2.5, "roll": 6.0},
]


def site(rng, tmp_path, intensity=False):
    """Two station files (a CSV log with a strength column when `intensity`) and their rigs
    (poses, a sensor named)."""
    paths, rigs = [], []
    for k, pose in enumerate(POSES):
        s = room_scan(rng, 0.03, 0.01, 0.0, 0.0)
        keys = dict(pan_translation=[0, 0, 0.1], tilt_translation=[0.03, 0.01, 0.05], pose=pose)
        if k == 0:
            keys.update(sensor_model="LIDAR-Lite v3", sensor_serial="LL3-0042")
        rig = pantilt.Rig(**keys)
        path = tmp_path / f"station{k}.csv"
        if intensity:
            strength = rng.integers(0, 255, len(s))
            table = np.column_stack([s, strength])
            np.savetxt(path, table, delimiter=",", header="distance,pan,tilt,strength", comments="", fmt="%.6f")
        else:
            np.savetxt(path, s, delimiter=",", header="distance,pan,tilt", comments="", fmt="%.6f")
        (tmp_path / f"station{k}.toml").write_text(rig.to_toml())
        paths.append(path)
        rigs.append(rig)
    return paths, rigs


def test_e57_places_each_station_by_its_pose(rng, tmp_path):
    paths, rigs = site(rng, tmp_path, intensity=True)
    counts = pantilt.convert(paths, tmp_path / "site.e57", rig=rigs, fields="intensity")
    e57 = pye57.E57(str(tmp_path / "site.e57"))
    assert e57.scan_count == 2 and counts.written == counts.read
    for k, (path, rig) in enumerate(zip(paths, rigs)):
        # The same station placed by pantilt itself in the right-handed frame.
        pantilt.convert(path, tmp_path / f"posed{k}.xyz", rig=rig, frame="flu")
        want = np.loadtxt(tmp_path / f"posed{k}.xyz")[:, :3]
        got = e57.read_scan(k, transform=True)
        placed = np.column_stack([got["cartesianX"], got["cartesianY"], got["cartesianZ"]])
        assert placed.shape == want.shape
        assert np.abs(placed - want).max() <= 1e-4, np.abs(placed - want).max()
        header = e57.get_header(k)
        assert header["name"].value() == path.name
        x, y, z = POSES[k]["position"]
        np.testing.assert_allclose(header.translation, [x, -y, z], atol=1e-12)
        # The header's rotation turns the station's own points onto the posed ones.
        raw = e57.read_scan_raw(k)
        own = np.column_stack([raw["cartesianX"], raw["cartesianY"], raw["cartesianZ"]])
        moved = own @ header.rotation_matrix.T + header.translation
        assert np.abs(moved - want).max() <= 1e-4
        # Spherical coordinates of the same points, from the station's origin.
        r, az, el = raw["sphericalRange"], raw["sphericalAzimuth"], raw["sphericalElevation"]
        sph = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)])
        assert np.abs(sph - own).max() <= 1e-4, np.abs(sph - own).max()
        # A raster: its rows and columns are the bins of its angles (1.5 degree steps).
        table = np.loadtxt(path, delimiter=",", skiprows=1)
        pan, tilt = table[:, 1], table[:, 2]
        np.testing.assert_array_equal(raw["columnIndex"], np.round((pan - pan.min()) / 1.5))
        np.testing.assert_array_equal(raw["rowIndex"], np.round((tilt.max() - tilt) / 1.5))
        np.testing.assert_array_equal(raw["intensity"], table[:, 3])
        assert header.intensityMinimum == table[:, 3].min() and header.intensityMaximum == table[:, 3].max()
    first = e57.get_header(0)
    names = [first.node.get(i).elementName() for i in range(first.node.childCount())]
    assert "sensorModel" in names and first["sensorModel"].value() == "LIDAR-Lite v3"
    assert first["sensorSerialNumber"].value() == "LL3-0042"


def test_e57_refuses_the_left_handed_frame_and_fields_it_has_no_place_for(rng, tmp_path):
    paths, rigs = site(rng, tmp_path)
    with pytest.raises(ValueError, match="E57 is written in the flu frame"):
        pantilt.convert(paths[0], tmp_path / "a.e57", rig=rigs[0], frame="seed")
    with pytest.raises(ValueError, match="E57 has no place for the field 'index'"):
        pantilt.convert(paths[0], tmp_path / "a.e57", rig=rigs[0], fields="index")
    assert not (tmp_path / "a.e57").exists()


def test_e57_marks_invalid_samples_kept(tmp_path):
    s = np.array([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.5, 2.0, 0.0]], np.float32)
    s.tofile(tmp_path / "s.bin")
    counts = pantilt.convert(tmp_path / "s.bin", tmp_path / "k.e57", keep_invalid=True)
    assert counts.kept_nan == 1
    raw = pye57.E57(str(tmp_path / "k.e57")).read_scan_raw(0)
    np.testing.assert_array_equal(raw["cartesianInvalidState"], [0, 2, 0])
    assert raw["cartesianX"][0] == pytest.approx(2.0)


@pytest.fixture
def room(rng, tmp_path):
    """A room scan (3 mm noise) as a raw file, and its rig."""
    s = room_scan(rng, 0.03, 0.01, 0.0, 0.0).astype(np.float32)
    path = tmp_path / "room.bin"
    s.tofile(path)
    return path, pantilt.Rig(pan_translation=[0, 0, 0.1], tilt_translation=[0.03, 0.01, 0.05])


@pytest.mark.parametrize("version", ["1.2", "1.4"])
def test_laz_holds_the_las_points_in_less_than_half_the_bytes(room, tmp_path, version):
    path, rig = room
    for ext in ["las", "laz"]:
        counts = pantilt.convert(path, tmp_path / f"room.{ext}", rig=rig, fields="index", las_version=version, frame="flu")
        assert counts.written == counts.read > 20_000
    las = laspy.read(str(tmp_path / "room.las"))
    laz = laspy.read(str(tmp_path / "room.laz"))
    assert laz.header.point_format.id == las.header.point_format.id == (1 if version == "1.2" else 6)
    assert str(laz.header.version) == version and laz.header.are_points_compressed
    # The same integers, so the same points within the scale (0.1 mm), in the same order.
    for axis in "XYZ":
        np.testing.assert_array_equal(laz[axis], las[axis])
    np.testing.assert_array_equal(laz.gps_time, np.arange(len(laz.gps_time)))
    assert laz.header.scales[0] == 1e-4 and len(laz.points) == counts.written
    size = {ext: (tmp_path / f"room.{ext}").stat().st_size for ext in ["las", "laz"]}
    assert size["laz"] * 2 <= size["las"], size
    # An independent transform of the same samples: the points within the scale's rounding.
    points = pantilt.transform(np.fromfile(path, np.float32).reshape(-1, 3), rig, backend="cpu")
    points[:, 1] = -points[:, 1]
    got = np.column_stack([laz.x, laz.y, laz.z])
    assert np.abs(got - points).max() <= 0.5e-4 + 1e-5


def test_laz_refuses_what_it_cannot_hold(room, tmp_path):
    path, rig = room
    with pytest.raises(ValueError, match="LAZ.*range|range.*LAZ"):
        pantilt.convert(path, tmp_path / "r.laz", rig=rig, fields="range")
    assert not (tmp_path / "r.laz").exists()


def test_e57_time_stamps_and_acquisition_dates(tmp_path):
    # Unix seconds (2026-12-15): the acquisition's start and end as GPS time; a clock time
    # without a date: stamps, but no date.
    t0 = 1_797_350_400.0
    for name, times, dated in [("epoch", t0 + np.arange(4) * 0.5, True), ("clock", ["12:00:00", "12:00:01", "12:00:02", "12:00:03"], False)]:
        rows = [f"{2.0 + i},{10 * i},0,{t}" for i, t in enumerate(times)]
        (tmp_path / f"{name}.csv").write_text("distance,pan,tilt,time\n" + "\n".join(rows) + "\n")
        pantilt.convert(tmp_path / f"{name}.csv", tmp_path / f"{name}.e57")
        e57 = pye57.E57(str(tmp_path / f"{name}.e57"))
        header = e57.get_header(0)
        names = [header.node.get(i).elementName() for i in range(header.node.childCount())]
        # pye57 reads no time stamps (not among its fields); libE57Format lists them.
        assert "timeStamp" in header.point_fields
        if dated:
            gps = t0 - 315_964_800 + 18
            assert header.acquisitionStart_dateTimeValue == pytest.approx(gps)
            assert header.acquisitionEnd_dateTimeValue == pytest.approx(gps + 1.5)
        else:
            assert "acquisitionStart" not in names



def ints(record):
    return np.column_stack([np.asarray(record.X), np.asarray(record.Y), np.asarray(record.Z)]).astype(np.int64)


def as_set(a):
    return set(map(tuple, a.tolist()))


def test_copc_streams_every_point_and_answers_box_queries(room, tmp_path, rng):
    path, rig = room
    pantilt.convert(path, tmp_path / "room.copc.laz", rig=rig)
    pantilt.convert(path, tmp_path / "room.las", rig=rig, frame="flu")
    every = ints(laspy.read(str(tmp_path / "room.las")))
    with CopcReader.open(str(tmp_path / "room.copc.laz")) as r:
        assert r.header.version.minor == 4 and r.header.point_format.id == 6
        got = ints(r.query())
        assert len(got) == len(every) and as_set(got) == as_set(every)
        lo, hi = every.min(axis=0), every.max(axis=0)
        for _ in range(6):
            a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
            mins, maxs = np.minimum(a, b) * 1e-4, np.maximum(a, b) * 1e-4
            box = r.query(bounds=laspy.copc.Bounds(mins=mins, maxs=maxs))
            q_lo = np.round(mins / 1e-4).astype(np.int64)
            q_hi = np.round(maxs / 1e-4).astype(np.int64)
            inside = every[((every >= q_lo) & (every <= q_hi)).all(axis=1)]
            assert as_set(ints(box)) == as_set(inside) and len(ints(box)) == len(inside)
    # A second reader (copc-lib, C++): the same points, node by node.
    f = copclib.FileReader(str(tmp_path / "room.copc.laz"))
    assert f.copc_config.las_header.point_count == len(every)
    nodes = f.GetAllNodes()
    assert sum(n.point_count for n in nodes) == len(every)
    assert f.FindNode(copclib.VoxelKey.RootKey()).point_count > 0


def test_a_million_points_make_levels_at_the_stated_spacing(tmp_path, rng):
    n = 1 << 20
    s = np.column_stack([rng.uniform(1.0, 10.0, n), rng.uniform(-180, 180, n), rng.uniform(-60, 60, n)]).astype(np.float32)
    s.tofile(tmp_path / "m.bin")
    pantilt.convert(tmp_path / "m.bin", tmp_path / "m.copc.laz")
    with CopcReader.open(str(tmp_path / "m.copc.laz")) as r:
        info = r.copc_info
        origin = np.asarray(info.center) - info.halfsize
        keys = list(r.root_page.entries)
        levels = sorted({k.level for k in keys})
        assert len(levels) > 1 and levels[0] == 0
        # Nodes with children (split); the others are leaves, which hold all they get.
        parents = {(k.level - 1, k.x >> 1, k.y >> 1, k.z >> 1) for k in keys if k.level > 0}
        total, checked = 0, 0
        for level in levels:
            pts = r.query(level=level)
            xyz = np.column_stack([pts.x, pts.y, pts.z])
            total += len(xyz)
            if level == 0:
                assert len(xyz) > 0 and (0, 0, 0, 0) in parents
            node = np.floor((xyz - origin) / (2 * info.halfsize / 2**level)).astype(np.int64)
            split = np.array([(level, *t) in parents for t in map(tuple, node.tolist())], bool)
            # In a split node, at most one point in each cell of the level's spacing: a
            # subsample at it.
            cells = np.floor((xyz[split] - origin) / (info.spacing / 2**level)).astype(np.int64)
            assert len(np.unique(cells, axis=0)) == len(cells), level
            checked += split.sum()
        assert total == n and checked > n // 10


def test_copc_split_outputs_keep_their_double_extension(tmp_path):
    (tmp_path / "log.csv").write_text("run,distance,pan,tilt\n" + "".join(f"{1 + i % 2},{2 + i / 100},{i},0\n" for i in range(40)))
    counts = pantilt.convert(tmp_path / "log.csv", tmp_path / "scan.copc.laz", split_by="run")
    assert sorted(Path(p).name for p, _ in counts.outputs) == ["scan-1.copc.laz", "scan-2.copc.laz"]
    for k in [1, 2]:
        with CopcReader.open(str(tmp_path / f"scan-{k}.copc.laz")) as r:
            assert len(r.query()) == 20


def test_a_copc_of_no_points_has_the_root_its_readers_expect(tmp_path):
    """Every sample invalid: the COPC holds no point, and its hierarchy the root node (of no
    points), which laspy and copc-lib both find."""
    np.array([[0.0, 10.0, 5.0], [-1.0, 20.0, 5.0]], np.float32).tofile(tmp_path / "none.bin")
    counts = pantilt.convert(tmp_path / "none.bin", tmp_path / "none.copc.laz")
    assert counts.written == 0
    with CopcReader.open(str(tmp_path / "none.copc.laz")) as r:
        keys = [(k.level, k.x, k.y, k.z) for k in r.root_page.entries]
        assert keys == [(0, 0, 0, 0)]
        assert len(r.query(level=0)) == 0
    f = copclib.FileReader(str(tmp_path / "none.copc.laz"))
    assert f.copc_config.las_header.point_count == 0
    assert f.FindNode(copclib.VoxelKey.RootKey()).point_count == 0
