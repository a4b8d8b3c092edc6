"""render, range_image and calibrate: against an independent numpy pinhole projection, a
raster laid out by hand, and a room ray-cast in numpy with known offsets."""

import numpy as np
import pytest

import pantilt
from conftest import eq5, room_scan


def test_render_is_the_pinhole_projection_of_the_points(backend, rng):
    # Points on a wall 5 m ahead, each at a pixel centre of a 64x48 camera at the origin.
    w, h, fov = 64, 48, 60.0
    f = (w / 2) / np.tan(np.radians(fov) / 2)
    cols, rows = rng.choice(w, 200), rng.choice(h, 200)
    depth = rng.uniform(2.0, 8.0, 200)
    # Seed frame: x forward, y right, z up; image right is +y, image down is -z.
    y = (cols + 0.5 - w / 2) / f * depth
    z = -(rows + 0.5 - h / 2) / f * depth
    d = np.sqrt(depth**2 + y**2 + z**2)
    pan = np.degrees(np.arctan2(y, depth))
    tilt = np.degrees(np.arctan2(z, np.hypot(depth, y)))
    samples = np.column_stack([d, pan, tilt])
    image = pantilt.render(samples, None, eye=(0, 0, 0), look_at=(1, 0, 0), fov=fov, size=(w, h), backend=backend)
    assert image.shape == (h, w) and image.dtype == np.float32
    want = np.full((h, w), np.inf)
    np.minimum.at(want, (rows, cols), depth)
    want[np.isinf(want)] = np.nan
    np.testing.assert_array_equal(np.isnan(image), np.isnan(want))
    hit = ~np.isnan(want)
    # f32 metres: the transform's f32 bound (16 u R, R = d here) and the projection's roundings.
    assert (np.abs(image[hit] - want[hit]) <= 32 * 2.0**-24 * (want[hit] + 1.0)).all()


def test_gpu_and_cpu_renders_agree(rng):
    from conftest import require

    require("gpu")
    s = np.column_stack([rng.uniform(1, 20, 100_000), rng.uniform(-180, 180, 100_000), rng.uniform(-60, 60, 100_000)])
    rig = pantilt.Rig(pan_translation=[0, 0, 0.1], tilt_translation=[0.03, 0, 0.02])
    args = dict(eye=(-2.0, 1.0, 0.5), look_at=(3.0, 0.0, 0.0), fov=90.0, size=(320, 240), point_size=2)
    cpu = pantilt.render(s, rig, backend="cpu", **args)
    gpu = pantilt.render(s, rig, backend="gpu", **args)
    # The two transforms differ in their last bits (within 16 u R each, R < 21 m here), and a
    # point within that of a pixel edge may land beside it on one of the two: at most 0.5%.
    tol = 2 * 16 * 2.0**-24 * 21.5
    same = (np.isnan(cpu) & np.isnan(gpu)) | (np.abs(cpu - gpu) <= tol)
    assert same.mean() >= 0.995, same.mean()
    assert (~np.isnan(cpu)).sum() > 10_000


def test_bad_cameras_are_value_errors():
    s = np.array([[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="three numbers"):
        pantilt.render(s, None, eye=(0, 0), look_at=(1, 0, 0))
    with pytest.raises(ValueError):
        pantilt.render(s, None, eye=(0, 0, 0), look_at=(0, 0, 0))
    with pytest.raises(ValueError):
        pantilt.render(s, None, eye=(0, 0, 0), look_at=(1, 0, 0), fov=200)


def test_range_image_lays_the_raster_out(tmp_path):
    pans, tilts = np.arange(-10.0, 10.5, 0.5), np.arange(-5.0, 5.5, 0.5)
    p, t = np.meshgrid(pans, tilts)
    d = 1.0 + 0.01 * (p + 10) + 0.1 * (t + 5)
    s = np.column_stack([d.ravel(), p.ravel(), t.ravel()]).astype(np.float32)
    s[7, 0] = 0.0  # no return: an empty pixel
    for scan in (s, tmp_path / "r.bin"):
        s.tofile(tmp_path / "r.bin")
        r = pantilt.range_image(scan)
        assert r.metres.shape == (len(tilts), len(pans))
        assert r.grid == {"pan0": -10.0, "tilt_top": 5.0, "pan_step": 0.5, "tilt_step": 0.5}
        assert r.stats["samples"] == s.shape[0] and r.stats["invalid"] == 1
        # Row 0 the highest tilt, column 0 the most negative pan; millimetres.
        want = np.flipud(d).copy()
        want[-1, 7] = np.nan
        np.testing.assert_array_equal(np.isnan(r.metres), np.isnan(want))
        ok = ~np.isnan(want)
        assert np.abs(r.metres[ok] - want[ok]).max() <= 0.0005 + 1e-6
    r = pantilt.range_image(s, pan_step=1.0, tilt_step=1.0)
    assert r.metres.shape == (11, 21)
    with pytest.raises(ValueError, match="step"):
        pantilt.range_image(s, pan_step=-1.0, tilt_step=1.0)


def test_calibrate_finds_the_offsets_of_a_room_scan(rng):
    truth = {"tilt_translation_x": 0.04, "tilt_translation_y": -0.015, "tilt_offset": 2.0, "distance_offset": 0.03}
    s = room_scan(rng, truth["tilt_translation_x"], truth["tilt_translation_y"], truth["tilt_offset"], truth["distance_offset"])
    start = pantilt.Rig(pan_translation=[0, 0, 0.1], tilt_translation=[0, 0, 0.05])
    cal = pantilt.calibrate(s, start)
    assert cal.planes >= 4
    assert cal.rms_after < 0.005 < cal.rms_before
    for term in cal.terms:
        key, value, sigma = term["key"], term["value"], term["sigma"]
        assert isinstance(key, str) and isinstance(value, float) and isinstance(sigma, float)
        assert abs(value - truth[key]) <= max(5 * sigma, 1e-4), (key, value, sigma)
    # The fitted rig transforms the scan onto the room's walls.
    points = pantilt.transform(s, cal.rig)
    assert np.isfinite(points).all()
    fitted = cal.rig.to_toml()
    assert "tilt_offset" in fitted and "distance_offset" in fitted
    # A subset from a start whose other terms are right fits as the whole did; from one whose
    # tilt zero is 2° off it is refused (tx and ty would take up that error), naming them.
    right = pantilt.Rig(
        pan_translation=[0, 0, 0.1], tilt_translation=[0, 0, 0.05], tilt_offset=2.0, distance_offset=0.03
    )
    only = pantilt.calibrate(s, right, fit=["tx", "ty"])
    assert [t["key"] for t in only.terms] == ["tilt_translation_x", "tilt_translation_y"]
    for term in only.terms:
        assert abs(term["value"] - truth[term["key"]]) <= max(5 * term["sigma"], 1e-4), term
    assert cal.left_out == []
    # A sentinel the rig names no sensor for, in a tenth of the samples: left out, and named.
    piled = s.copy()
    piled[rng.random(len(s)) < 0.1, 0] = 65535.0
    with_pile = pantilt.calibrate(piled, start)
    (pile,) = with_pile.left_out
    assert pile["raw"] == 65535.0 and pile["samples"] == int((piled[:, 0] == 65535.0).sum())
    for term in with_pile.terms:
        assert abs(term["value"] - truth[term["key"]]) <= max(5 * term["sigma"], 1e-4), term
    with pytest.raises(ValueError, match="tilt_offset = 0"):
        pantilt.calibrate(s, start, fit=["tx", "ty"])
    with pytest.raises(ValueError, match="not a term"):
        pantilt.calibrate(s, start, fit=["pan_offset"])


def test_calibrate_fits_the_pan_backlash_of_a_serpentine_scan(rng, tmp_path):
    truth = {"tilt_translation_x": 0.04, "tilt_translation_y": -0.015, "tilt_offset": 2.0, "distance_offset": 0.03, "pan_backlash": 1.2}
    s = room_scan(rng, *truth.values())
    start = pantilt.Rig(pan_translation=[0, 0, 0.1], tilt_translation=[0, 0, 0.05])
    cal = pantilt.calibrate(s, start)
    fitted = {t["key"]: (t["value"], t["sigma"]) for t in cal.terms}
    assert set(fitted) == set(truth), fitted
    for key, (value, sigma) in fitted.items():
        assert abs(value - truth[key]) <= max(5 * sigma, 1e-4), (key, value, sigma)
    assert cal.rig.pan_backlash == fitted["pan_backlash"][0]
    # Rows go down the tilt one way: its backlash cannot be seen, and says so.
    (kept,) = cal.kept
    assert kept["key"] == "tilt_backlash" and "cannot be seen" in kept["why"] and kept["sigma"] is None
    # The same scan in a file: info names the pattern.
    path = tmp_path / "serpentine.csv"
    np.savetxt(path, s, delimiter=",", header="distance,pan,tilt", comments="")
    info = pantilt.info(path)
    assert info.pattern["pan"]["kind"] == "serpentine" and info.pattern["tilt"]["kind"] == "one-way"
    assert info.pattern["pan"]["positions"] == (240, 240, 240) and info.pattern["pan"]["turns"] == 89
    assert abs(info.pattern["pan"]["step"] - 1.5) < 1e-6
    assert info.counts.read == len(s) and info.tilt is not None
    assert "serpentine" in repr(info)


def test_render_defaults_are_the_command_lines():
    import inspect

    sig = str(inspect.signature(pantilt.render))
    assert "fov=90.0" in sig and "size=(640, 480)" in sig, sig
    s = np.column_stack([np.full(200, 3.0), np.linspace(-40, 40, 200), np.zeros(200)])
    a = pantilt.render(s, None, eye=(0, 0, 0), look_at=(1, 0, 0), backend="cpu")
    b = pantilt.render(s, None, eye=(0, 0, 0), look_at=(1, 0, 0), fov=90, size=[640, 480], backend="cpu")
    assert a.shape == (480, 640)
    np.testing.assert_array_equal(a, b)  # a list is a size, and 90 the default
