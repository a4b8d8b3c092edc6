"""read and convert on files as DIY rigs write them, read back with readers no one here wrote
(plyfile, laspy, Open3D), and convert mapped over an archive with Dask."""

from pathlib import Path

import numpy as np
import pytest

import pantilt
from conftest import bound, eq5

# A serial capture as an Arduino sketch prints it: a BOM, a banner, a prompt as a # line,
# blank lines, a header printed again at the second run, a line the link mangled, CRLF ends.
LOG = (
    "\ufeffLIDAR-Lite v3 pan/tilt scanner\r\n"
    "# Press any key to start...\r\n"
    "\r\n"
    "run,distance (cm),pan,tilt,strength\r\n"
    "1,250,0,0,90\r\n"
    "1,251.5,1,0,91\r\n"
    "1,252,2,-1,92\r\n"
    "1,2#@3,\r\n"
    "run,distance (cm),pan,tilt,strength\r\n"
    "2,300,0,10,80\r\n"
    "2,0,1,10,0\r\n"
    "2,310,2,10,81\r\n"
)
GOOD = np.array(
    [[250, 0, 0], [251.5, 1, 0], [252, 2, -1], [300, 0, 10], [0, 1, 10], [310, 2, 10]], np.float32
)
P, T = [0.0, 0.0, 0.08], [0.03, 0.0, 0.02]
RIG = pantilt.Rig(pan_translation=P, tilt_translation=T, angle_unit="deg")


def reference(samples, flu=False):
    """float64 eq. 5 of samples in cm and degrees; FLU negates y."""
    s = np.asarray(samples, np.float64)
    x = eq5(P, T, s[:, 0] / 100.0, np.radians(s[:, 1]), np.radians(s[:, 2]))
    if flu:
        x[:, 1] = -x[:, 1]
    return x


def assert_points(got, want, d_m):
    err = np.abs(np.asarray(got, np.float64) - want).max(axis=1)
    assert (err <= bound(P, T, d_m) + 1e-9).all(), err.max()


@pytest.fixture
def log(tmp_path) -> Path:
    path = tmp_path / "scan.csv"
    path.write_bytes(LOG.encode())
    return path


def test_read_a_serial_log(log):
    with pytest.raises(ValueError, match=r"scan\.csv:8") as e:
        pantilt.read(log)
    assert "2 field(s), but column 'strength' is field 5" in str(e.value)
    samples = pantilt.read(log, on_bad_line="skip")
    assert samples.dtype == np.float32 and samples.shape == (6, 3)
    np.testing.assert_array_equal(samples, GOOD)
    np.testing.assert_array_equal(pantilt.read(str(log), on_bad_line="skip", where={"run": 2}), GOOD[3:])
    np.testing.assert_array_equal(pantilt.read(log, on_bad_line="skip", where="run=1"), GOOD[:3])


def test_read_text_and_raw_options(tmp_path):
    (tmp_path / "semi.txt").write_text("1,5;10;20\n2,0;0;30\n")
    s = pantilt.read(tmp_path / "semi.txt", format="text", delimiter=";", decimal=",", columns="distance,pan,tilt")
    np.testing.assert_array_equal(s, [[1.5, 10, 20], [2.0, 0, 30]])
    raw = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
    raw.tofile(tmp_path / "scan.bin")
    np.testing.assert_array_equal(pantilt.read(tmp_path / "scan.bin"), raw)
    servo = np.zeros(2, dtype=[("d", "<u2"), ("p", "<i2"), ("t", "<i2")])
    servo["d"], servo["p"], servo["t"] = [150, 300], [-10, 10], [5, 6]
    servo.tofile(tmp_path / "servo.bin")
    s = pantilt.read(tmp_path / "servo.bin", layout="distance:u16,pan:i16,tilt:i16")
    np.testing.assert_array_equal(s, [[150, -10, 5], [300, 10, 6]])
    with pytest.raises(ValueError, match="layout 'distance:u16,pan:i16': no tilt field"):
        pantilt.read(tmp_path / "servo.bin", layout="distance:u16,pan:i16")


def test_convert_to_ply_reads_back_in_plyfile(log, tmp_path, backend):
    plyfile = pytest.importorskip("plyfile")
    rig = pantilt.Rig(pan_translation=P, tilt_translation=T, angle_unit="deg")
    counts = pantilt.convert(log, tmp_path / "scan.ply", rig=rig, backend=backend, on_bad_line="skip")
    assert (counts.read, counts.written, counts.bad_lines) == (6, 5, 1)
    assert (counts.repeated_headers, counts.banner_lines) == (1, 1)
    assert counts.dropped == [("no return", 1)]
    assert [(Path(p).name, n) for p, n in counts.outputs] == [("scan.ply", 5)]
    assert str(counts) == (
        "read 6, written 5, dropped 1 (no return 1), 1 bad line; 1 repeated header skipped; "
        "1 banner line before the header skipped"
    )
    v = plyfile.PlyData.read(str(tmp_path / "scan.ply"))["vertex"]
    got = np.column_stack([v["x"], v["y"], v["z"]])
    keep = GOOD[:, 0] > 0
    assert_points(got, reference(GOOD[keep]), GOOD[keep, 0] / 100)
    np.testing.assert_array_equal(v["intensity"], [90, 91, 92, 80, 81])


def test_convert_to_las_reads_back_in_laspy(log, tmp_path):
    laspy = pytest.importorskip("laspy")
    pantilt.convert([log], tmp_path / "scan.las", rig=RIG, on_bad_line="skip", frame="flu")
    las = laspy.read(str(tmp_path / "scan.las"))
    got = np.column_stack([las.x, las.y, las.z])
    keep = GOOD[:, 0] > 0
    # LAS stores integers of 0.1 mm (scale 0.0001): 0.05 mm of rounding more.
    err = np.abs(got - reference(GOOD[keep], flu=True)).max()
    assert err <= 0.00005 + 1e-6, err


def test_points_into_open3d_and_laspy(backend, tmp_path):
    o3d = pytest.importorskip("open3d")
    laspy = pytest.importorskip("laspy")
    s = np.column_stack([np.full(100, 500.0), np.linspace(-90, 90, 100), np.zeros(100)])
    s[::10, 0] = 0  # no return: NaN rows, dropped below
    points = pantilt.transform(s, RIG, backend=backend)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[~np.isnan(points[:, 0])]))
    assert len(cloud.points) == 90
    np.testing.assert_allclose(np.asarray(cloud.points), points[~np.isnan(points[:, 0])])
    # The README's laspy recipe.
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = [0.001] * 3
    las = laspy.LasData(header)
    valid = ~np.isnan(points[:, 0])
    las.x, las.y, las.z = points[valid].T
    las.write(str(tmp_path / "o.las"))
    back = laspy.read(str(tmp_path / "o.las"))
    np.testing.assert_allclose(np.column_stack([back.x, back.y, back.z]), points[valid], atol=0.0006)


def test_open3d_reads_every_format(log, tmp_path):
    o3d = pytest.importorskip("open3d")
    for ext in ["ply", "pcd", "xyz"]:
        out = tmp_path / f"scan.{ext}"
        pantilt.convert(log, out, rig=RIG, on_bad_line="skip")
        cloud = o3d.io.read_point_cloud(str(out))
        keep = GOOD[:, 0] > 0
        got = np.asarray(cloud.points)
        if ext == "xyz":  # text with 6 decimals: half a micrometre of rounding more
            assert np.abs(got - reference(GOOD[keep])).max() <= 5e-7 + 1e-6
        else:
            assert_points(got, reference(GOOD[keep]), GOOD[keep, 0] / 100)


def test_split_by_and_stations(log, tmp_path):
    counts = pantilt.convert(log, tmp_path / "run.ply", rig=RIG, on_bad_line="skip", split_by="run")
    assert sorted((Path(p).name, n) for p, n in counts.outputs) == [("run-1.ply", 3), ("run-2.ply", 2)]
    # Two stations, one rig each, merged into one cloud.
    moved = pantilt.Rig(pan_translation=P, tilt_translation=T, angle_unit="deg", pose={"position": [10.0, 0.0, 0.0]})
    counts = pantilt.convert([log, log], tmp_path / "both.xyz", rig=[RIG, moved], on_bad_line="skip")
    xyz = np.loadtxt(tmp_path / "both.xyz")[:, :3]  # x y z intensity
    assert counts.written == 10 and xyz.shape == (10, 3)
    np.testing.assert_allclose(xyz[5:] - xyz[:5], [[10.0, 0, 0]] * 5, atol=2e-6)
    with pytest.raises(ValueError, match="3 rigs for 2 inputs"):
        pantilt.convert([log, log], tmp_path / "x.ply", rig=[RIG] * 3)


def test_errors_name_the_file_and_leave_nothing(log, tmp_path):
    with pytest.raises(ValueError, match=r"scan\.csv:8"):
        pantilt.convert(log, tmp_path / "out.ply", rig=RIG)
    assert not (tmp_path / "out.ply").exists()
    with pytest.raises(FileNotFoundError, match="nothing.csv"):
        pantilt.convert(tmp_path / "nothing.csv", tmp_path / "out.ply")
    with pytest.raises(ValueError, match="not a frame"):
        pantilt.convert(log, tmp_path / "out.ply", frame="enu")
    with pytest.raises(ValueError, match="on_bad_line"):
        pantilt.convert(log, tmp_path / "out.ply", on_bad_line="ignore")
    with pytest.raises(ValueError, match="COLUMN=VALUE"):
        pantilt.read(log, where="run")
    with pytest.raises(TypeError):
        pantilt.convert(log, tmp_path / "out.ply", bogus=1)  # type: ignore[call-arg]
    assert not (tmp_path / "out.ply").exists()


def test_dask_maps_convert_over_an_archive(tmp_path):
    dask = pytest.importorskip("dask")
    import dask.bag

    archive = tmp_path / "archive"
    archive.mkdir()
    rng = np.random.default_rng(7)
    for i in range(12):
        s = np.column_stack([rng.uniform(1, 20, 5000), rng.uniform(-180, 180, 5000), rng.uniform(-60, 60, 5000)])
        s.astype(np.float32).tofile(archive / f"scan{i:02}.bin")
    files = sorted(archive.glob("*.bin"))
    rig = pantilt.Rig(angle_unit="deg")
    bag = dask.bag.from_sequence(files, npartitions=4).map(
        lambda f: pantilt.convert(f, f.with_suffix(".las"), rig=rig).written
    )
    written = bag.compute(scheduler="threads")
    assert written == [5000] * 12
    # Processes, as on a cluster: the function and its rig are pickled to each worker.
    again = dask.bag.from_sequence(files[:2], npartitions=2).map(
        lambda f: pantilt.convert(f, f.with_suffix(".ply"), rig=rig).written
    )
    assert again.compute(scheduler="processes", num_workers=2) == [5000] * 2
    for f in files:
        las = pytest.importorskip("laspy").read(str(f.with_suffix(".las")))
        s = np.fromfile(f, np.float32).reshape(-1, 3).astype(np.float64)
        want = eq5([0, 0, 0], [0, 0, 0], s[:, 0], np.radians(s[:, 1]), np.radians(s[:, 2]))
        assert np.abs(np.column_stack([las.x, las.y, las.z]) - want).max() <= 0.00005 + 2e-5


def test_warn_warns_once_per_bad_line_then_sums_up(tmp_path):
    lines = ["distance,pan,tilt"] + [f"{i},0,0" if i % 3 else f"{i},x{i},0" for i in range(1, 90)]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    for call in (
        lambda: pantilt.read(path, on_bad_line="warn"),
        lambda: pantilt.convert(path, tmp_path / "o.ply", on_bad_line="warn"),
    ):
        with pytest.warns(pantilt.BadLineWarning) as caught:
            call()
        messages = [str(w.message) for w in caught]
        # The first 20 named (file, line, field and value), then how many more.
        assert len(messages) == 21, messages
        assert messages[0] == f"skipped a bad line: {path}:4: field 2 ('pan') is 'x3', not a number: 3,x3,0"
        assert messages[-1] == "... and 9 more bad lines skipped (29 in all)"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pantilt.read(path, on_bad_line="skip")  # skip says nothing


def test_read_returns_the_header_units_a_rig_then_applies(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("distance (cm),pan,tilt\n250,0,0\n250,90,0\n")
    samples = pantilt.read(path)
    np.testing.assert_array_equal(samples, [[250, 0, 0], [250, 90, 0]])  # as recorded
    samples, counts = pantilt.read(path, return_counts=True)
    assert (counts.read, counts.bad_lines, counts.written) == (2, 0, 0)
    assert counts.units == [{"distance": ("cm", "header 'distance (cm)'"), "angle": ("deg", "assumed")}]
    rig = pantilt.Rig().with_units(counts)
    assert rig.distance_unit == "cm"
    np.testing.assert_allclose(pantilt.transform(samples, rig), [[2.5, 0, 0], [0, 2.5, 0]], atol=1e-6)
    # The same points convert writes by itself.
    pantilt.convert(path, tmp_path / "o.xyz")
    np.testing.assert_allclose(np.loadtxt(tmp_path / "o.xyz"), [[2.5, 0, 0], [0, 2.5, 0]], atol=1e-6)
    with pytest.raises(ValueError, match="the rig sets distance_unit = \"mm\""):
        pantilt.Rig(distance_unit="mm").with_units(counts)


def test_keywords_take_what_a_user_writes(tmp_path, log):
    # fields as one string or a list; a where value of None is an error, not a silent nothing.
    c = pantilt.convert(log, tmp_path / "a.ply", rig=RIG, on_bad_line="skip", fields="range")
    assert c.written == 5
    c = pantilt.convert(log, tmp_path / "b.ply", rig=RIG, on_bad_line="skip", fields="range,pan")
    assert c.written == 5
    with pytest.raises(ValueError, match="fields: 'rnge' is not a field"):
        pantilt.convert(log, tmp_path / "c.ply", fields="rnge")
    with pytest.raises(ValueError, match="where: the value for 'run' is None"):
        pantilt.read(log, on_bad_line="skip", where={"run": None})
    with pytest.raises(ValueError, match="the option 'las_version' does not apply to PLY"):
        pantilt.convert(log, tmp_path / "d.ply", on_bad_line="skip", las_version="1.2")
    with pytest.raises(ValueError, match="the option 'topic' does not apply to PLY"):
        pantilt.convert(log, tmp_path / "d.ply", on_bad_line="skip", topic="/scan")
    with pytest.raises(ValueError, match="the option 'grid' does not apply to PLY"):
        pantilt.convert(log, tmp_path / "d.ply", on_bad_line="skip", grid=(5, 1))
    assert not (tmp_path / "d.ply").exists()


def test_columns_by_the_owners_names(tmp_path):
    """A header in the owner's own names (a YDLidar's), read with column= and the header's
    units kept; a column the header lacks is a ValueError naming the header's columns."""
    rng = np.random.default_rng()
    n = 100
    pan, tilt = rng.integers(-180, 180, n), rng.integers(-90, 90, n)
    mm = rng.integers(50, 12000, n)
    log = tmp_path / "yd.csv"
    rows = "".join(f"47,{t},{d},{p}\n" for p, t, d in zip(pan, tilt, mm))
    log.write_text("Quality,Angle (degrees),Distance (mm),Rotation\n" + rows)
    column = {"pan": "Rotation", "tilt": "Angle (degrees)"}
    samples, counts = pantilt.read(log, column=column, return_counts=True)
    np.testing.assert_array_equal(samples, np.stack([mm, pan, tilt], 1).astype(np.float32))
    out = tmp_path / "yd.xyz"
    pantilt.convert([log], out, column=column, backend="cpu")
    want = eq5((0, 0, 0), (0, 0, 0), mm / 1000.0, np.radians(pan), np.radians(tilt))
    got = np.loadtxt(out)
    assert np.all(np.linalg.norm(got - want, axis=1) <= bound((0, 0, 0), (0, 0, 0), mm / 1000.0) + 1e-6)
    with pytest.raises(ValueError, match=r"no column 'Turn' for the pan \(columns: Quality, Angle"):
        pantilt.read(log, column={"pan": "Turn"})


def test_a_schedule_gives_the_angles_of_distances_alone(tmp_path):
    """A rig's schedule (a dict, as the rig file's [schedule] table) gives a log of one distance
    a line its angles: a 4 x 3 serpentine, the firmware moving before it measures."""
    rng = np.random.default_rng()
    cm = rng.integers(20, 900, 12)
    log = tmp_path / "LengthData.txt"
    log.write_text("".join(f"{d}\n" for d in cm))
    rig = pantilt.Rig(
        distance_unit="cm",
        schedule={
            "fast": "tilt",
            "tilt": {"start": 30.0, "step": -10.0, "count": 4},
            "pan": {"start": 0.0, "step": 5.0, "count": 3},
            "serpentine": True,
        },
    )
    out = tmp_path / "out.xyz"
    pantilt.convert([log], out, rig=rig, backend="cpu")
    tilt = np.array([20, 10, 0, -10, 0, 10, 20, 30, 20, 10, 0, -10], dtype=float)
    pan = np.repeat([5.0, 10.0, 15.0], 4)
    want = eq5((0, 0, 0), (0, 0, 0), cm / 100.0, np.radians(pan), np.radians(tilt))
    got = np.loadtxt(out)
    assert np.all(np.linalg.norm(got - want, axis=1) <= bound((0, 0, 0), (0, 0, 0), cm / 100.0) + 1e-6)
    with pytest.raises(ValueError, match=r"schedule\.pan\.count = 0"):
        pantilt.Rig(schedule={"fast": "pan", "pan": {"start": 0.0, "step": 1.0, "count": 0},
                              "tilt": {"start": 0.0, "step": 1.0, "count": 1}})


def test_a_sensor_drops_its_sentinels_and_info_names_a_pile(tmp_path):
    """A TFMini's 65535 (no signal) and 30 cm floor pass as ranges until the rig names the
    sensor; `info` names the pile-up at 30 cm and the 16-bit maximum, with their counts."""
    rng = np.random.default_rng()
    cm = rng.integers(31, 1200, 400)
    cm[rng.random(400) < 0.25] = 30
    cm[rng.random(400) < 0.05] = 65535
    floor, no_signal = int((cm == 30).sum()), int((cm == 65535).sum())
    log = tmp_path / "LengthData.txt"
    log.write_text("".join(f"{d}\n" for d in cm))
    schedule = {"fast": "tilt", "tilt": {"start": 0.0, "step": 1.0, "count": 20},
                "pan": {"start": 0.0, "step": 1.0, "count": 20}}
    bare = pantilt.Rig(distance_unit="cm", schedule=schedule)
    assert bare.sensor is None
    info = pantilt.info(log, bare)
    piles = {p["raw"]: p for p in info.piles}
    assert piles[30.0]["samples"] == floor and piles[30.0]["end"] == "least"
    assert piles[65535.0]["samples"] == no_signal and piles[65535.0]["integer_max"]
    rig = pantilt.Rig(distance_unit="cm", schedule=schedule, sensor="tfmini")
    assert rig.sensor == "TFMini"
    out = tmp_path / "out.xyz"
    counts = pantilt.convert([log], out, rig=rig, backend="cpu")
    assert counts.dropped == [("the sensor's sentinel", floor + no_signal)]
    assert len(np.loadtxt(out)) == 400 - floor - no_signal
    assert pantilt.info(log, rig).piles == []
    with pytest.raises(ValueError, match=r"'HC-SR04' is not a sensor pantilt knows \(TFMini"):
        pantilt.Rig(sensor="HC-SR04")
