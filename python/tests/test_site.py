"""pantilt.register and pantilt.Site: stations of one furnished room, ray-cast here in numpy
(nothing of pantilt's), placed from their scans alone; the site file round trip; convert with a
site; and the refusals a user meets."""

from pathlib import Path

import numpy as np
import pytest

import pantilt

# A 7 x 5.5 x 2.8 m room and three boxes (furniture), nothing symmetric: (lo, hi) corners.
ROOM = (np.array([-3.0, -2.5, -1.2]), np.array([4.0, 3.0, 1.6]))
BOXES = [
    (np.array([-3.0, 1.5, -1.2]), np.array([-1.8, 3.0, 0.6])),
    (np.array([1.0, -2.5, -1.2]), np.array([2.6, -1.7, -0.4])),
    (np.array([2.5, 1.0, -1.2]), np.array([3.1, 1.8, 0.2])),
]


def cast(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The distance along each unit `direction` from `origin` to the first surface."""
    lo, hi = ROOM
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(direction > 0, (hi - origin) / direction, (lo - origin) / direction)
        d = np.nanmin(np.where(ts > 0, ts, np.inf), axis=1)
        for blo, bhi in BOXES:
            t1, t2 = (blo - origin) / direction, (bhi - origin) / direction
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (near <= far) & (near > 0)
            d = np.where(hit & (near < d), near, d)
    return d


def station_scan(rng: np.random.Generator, position, yaw_deg: float) -> np.ndarray:
    """(distance m, pan deg, tilt deg) of a level station at `position` turned by `yaw`
    (world = Rz(yaw) x + position; a positive yaw turns like a positive pan), 1 degree grid,
    5 mm range noise."""
    pan, tilt = np.meshgrid(np.arange(-180.0, 180.0, 1.0), np.arange(-60.0, 80.0, 1.0))
    a, b = np.radians(pan.ravel() + yaw_deg), np.radians(tilt.ravel())
    direction = np.column_stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.sin(b)])
    d = cast(np.asarray(position, dtype=float), direction)
    d = d + rng.normal(0, 0.005, d.shape)
    return np.column_stack([d, pan.ravel(), tilt.ravel()])


def write(path: Path, scan: np.ndarray) -> None:
    with open(path, "w") as f:
        f.write("# serial log\ndistance,pan,tilt\n")
        np.savetxt(f, scan, fmt="%.4f", delimiter=",")


TRUTH = [([0.0, 0.0, 0.0], 0.0), ([1.6, 1.2, 0.05], 35.0), ([-1.4, -0.9, -0.1], -120.0)]


def test_register_places_stations(tmp_path: Path, rng: np.random.Generator) -> None:
    scans = []
    for k, (position, yaw) in enumerate(TRUTH):
        scans.append(tmp_path / f"s{k}.csv")
        write(scans[-1], station_scan(rng, position, yaw))
    site = pantilt.register(scans)
    assert len(site.stations) == 3
    for s, (position, yaw) in zip(site.stations, TRUTH):
        # 5 mm noise, 1 degree grid: the fit is well within a centimetre and a tenth of a degree.
        assert np.allclose(s["pose"]["position"], position, atol=0.01), s
        assert abs((s["pose"]["yaw"] - yaw + 180.0) % 360.0 - 180.0) < 0.1, s
        assert 0.0 < s["overlap"] <= 1.0 and s["rms"] < 0.02
    assert site.stations[0]["sigma"]["yaw"] == 0.0
    assert all(s["sigma"]["yaw"] > 0.0 for s in site.stations[1:])

    # A scan added to a site of the other two: their poses kept as they are, the new one placed.
    two = pantilt.register(scans[:2])
    three = pantilt.register(scans[2:], add=two)
    assert [s["pose"] for s in three.stations[:2]] == [s["pose"] for s in two.stations]
    assert np.allclose(three.stations[2]["pose"]["position"], TRUTH[2][0], atol=0.01)

    # The site file, read back, and convert with it: every station's points in the site
    # frame, the same as from the Site object itself.
    path = tmp_path / "site.toml"
    site.save(path)
    assert "[[station]]" in path.read_text() and 's0.csv' in path.read_text()
    again = pantilt.Site.load(path)
    for a, b in zip(again.stations, site.stations):
        assert np.allclose(a["pose"]["position"], b["pose"]["position"], atol=1e-6)
    counts = pantilt.convert(None, tmp_path / "site.xyz", site=path)
    counts_obj = pantilt.convert(site, tmp_path / "obj.xyz")
    assert counts.written == counts_obj.written > 0
    points = np.loadtxt(tmp_path / "site.xyz", comments="#")[:, :3]
    # The file holds poses to 1e-6 m and 1e-6 degree.
    assert np.allclose(points, np.loadtxt(tmp_path / "obj.xyz", comments="#")[:, :3], atol=1e-4)
    # Every point lies on the room's walls or its boxes, placed by the fitted poses.
    lo, hi = ROOM
    on_wall = np.min(np.abs(np.concatenate([points - lo, hi - points], axis=1)), axis=1) < 0.03
    in_box = np.zeros(len(points), dtype=bool)
    for blo, bhi in BOXES:
        in_box |= np.all((points > blo - 0.03) & (points < bhi + 0.03), axis=1)
    assert np.mean(on_wall | in_box) > 0.999


def test_register_refuses_a_bare_room(tmp_path: Path, rng: np.random.Generator) -> None:
    global BOXES
    kept, BOXES = BOXES, []
    try:
        scans = []
        for k, (position, yaw) in enumerate(TRUTH[:2]):
            scans.append(tmp_path / f"s{k}.csv")
            write(scans[-1], station_scan(rng, position, yaw))
    finally:
        BOXES = kept
    # A bare box room maps onto itself under half a turn: ambiguous, never a guess.
    with pytest.raises(ValueError, match="ambiguous"):
        pantilt.register(scans)


def test_register_refusals(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least two"):
        pantilt.register([tmp_path / "only.csv"])
    with pytest.raises(ValueError, match="one for all, or one per scan"):
        pantilt.register(["a.csv", "b.csv", "c.csv"], ["r1.toml", "r2.toml"])
    bad = tmp_path / "site.toml"
    bad.write_text('[[station]]\nscan = "gone.csv"\n[station.pose]\nyaw = 10.0\n')
    with pytest.raises((OSError, ValueError), match="gone.csv"):
        pantilt.Site.load(bad)
