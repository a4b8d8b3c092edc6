"""pantilt.Rig: the rig file's keys as keyword arguments, checked as the rig file's are."""

import numpy as np
import pytest

import pantilt


def test_keys_as_keywords_are_the_rig_file():
    rig = pantilt.Rig(
        pan_translation=[0.0, 0.0, 0.08],
        tilt_translation=(0.02, 0, 0.03),
        angle_unit="deg",
        distance_unit="cm",
        tilt_offset=-1.5,
        max_range=12,
        pose={"position": [1.0, 2.0, 0.0], "yaw": 30.0},
    )
    text = (
        "pan_translation = [0.0, 0.0, 0.08]\ntilt_translation = [0.02, 0.0, 0.03]\n"
        'angle_unit = "deg"\ndistance_unit = "cm"\ntilt_offset = -1.5\nmax_range = 12.0\n'
        "[pose]\nposition = [1.0, 2.0, 0.0]\nyaw = 30.0\n"
    )
    assert rig == pantilt.Rig.from_toml(text)
    assert pantilt.Rig.from_toml(rig.to_toml()) == rig
    assert pantilt.Rig() == pantilt.Rig.from_toml("")


def test_repr_shows_the_keys_and_evaluates_back():
    rig = pantilt.Rig(tilt_translation=[0.02, 0.0, 0.03], angle_unit="rad", pan_scale=-1)
    text = repr(rig)
    assert text.startswith("Rig(") and "angle_unit=\"rad\"" in text and "pan_scale=-1" in text
    assert "tilt_offset" not in text  # defaults are left out
    assert eval(text, {"Rig": pantilt.Rig}) == rig
    assert repr(pantilt.Rig()) == "Rig()"


def test_an_unknown_key_is_named():
    with pytest.raises(ValueError, match="unknown field `tilt_ofset`") as e:
        pantilt.Rig(tilt_ofset=3.0)
    assert "tilt_offset" in str(e.value)  # the keys it could be
    with pytest.raises(ValueError, match="unknown field `yawn`"):
        pantilt.Rig(pose={"yawn": 3.0})


@pytest.mark.parametrize(
    "keys, says",
    [
        ({"pan_scale": 0.0}, "pan_scale = 0 is not allowed"),
        ({"min_range": 5.0, "max_range": 1.0}, "max_range = 1 is below min_range = 5"),
        ({"angle_unit": "grad"}, "grad"),
        ({"pan_translation": [0.0, 1.0]}, "pan_translation"),
        ({"tilt_offset": "zero"}, "tilt_offset"),
        ({"tilt_offset": object()}, "is not a number, a string, a list or a dict"),
    ],
)
def test_bad_values_are_value_errors(keys, says):
    with pytest.raises(ValueError) as e:
        pantilt.Rig(**keys)
    assert says in str(e.value), str(e.value)


def test_load_names_the_file(tmp_path):
    (tmp_path / "rig.toml").write_text('angle_unit = "rad"\npan_translation = [0, 0, 0.1]\n')
    rig = pantilt.Rig.load(tmp_path / "rig.toml")
    assert rig == pantilt.Rig(angle_unit="rad", pan_translation=[0, 0, 0.1])
    (tmp_path / "bad.toml").write_text("pan_scale = 0\n")
    with pytest.raises(ValueError, match=r"rig file '.*bad\.toml': pan_scale = 0 is not allowed"):
        pantilt.Rig.load(str(tmp_path / "bad.toml"))
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        pantilt.Rig.load(tmp_path / "missing.toml")


def test_the_rig_is_used(backend):
    # 250 cm straight ahead, the pan joint 8 cm up: (2.5, 0, 0.08).
    rig = pantilt.Rig(distance_unit="cm", pan_translation=[0, 0, 0.08])
    np.testing.assert_allclose(
        pantilt.transform(np.array([[250.0, 0.0, 0.0]]), rig, backend=backend),
        [[2.5, 0.0, 0.08]],
        atol=1e-6,
    )


def test_the_module_docstring_example_runs():
    import doctest

    result = doctest.testmod(pantilt)
    assert result.attempted >= 3 and result.failed == 0


def test_a_rig_pickles_as_itself(rng):
    import pickle

    rig = pantilt.Rig(
        pan_translation=rng.uniform(-0.1, 0.1, 3).tolist(),
        tilt_translation=rng.uniform(-0.1, 0.1, 3).tolist(),
        tilt_offset=float(rng.uniform(-3, 3)),
        distance_unit="mm",
        pose={"position": [1.5, -2.0, 0.25], "yaw": float(rng.uniform(-180, 180))},
    )
    assert pickle.loads(pickle.dumps(rig)) == rig


def test_keys_read_back_as_attributes():
    rig = pantilt.Rig(tilt_translation=[0.02, 0.0, 0.03], angle_unit="rad", pose={"yaw": 30.0})
    assert rig.tilt_translation == [0.02, 0.0, 0.03]
    assert rig.angle_unit == "rad" and rig.distance_unit is None
    assert rig.pan_scale == 1.0 and rig.max_range == float("inf")
    assert rig.pose["yaw"] == 30.0
    assert rig.to_dict()["tilt_translation"] == [0.02, 0.0, 0.03]
    with pytest.raises(AttributeError, match="no key 'tilt_ofset'"):
        rig.tilt_ofset  # noqa: B018


def test_backlash_keys_are_checked_and_honoured():
    with pytest.raises(ValueError, match="pan_backlash"):
        pantilt.Rig(pan_backlash=-0.5)
    rig = pantilt.Rig(pan_backlash=2.0, tilt_backlash=1.0)
    assert rig.pan_backlash == 2.0 and "tilt_backlash = 1" in rig.to_toml()
    # An independent float64 model: each sample's angle short of its command by half the
    # backlash, on the side its servo last came from (none before its first move).
    pan = np.array([0.0, 10.0, 20.0, 20.0, 10.0, 10.0, 30.0])
    tilt = np.array([5.0, 5.0, 5.0, 0.0, 0.0, 3.0, 3.0])
    s = np.column_stack([np.full(len(pan), 2.0), pan, tilt])
    got = pantilt.transform(s, rig, backend="cpu")

    def signs(v):
        out, last, sign = [], None, 0.0
        for x in v:
            if last is not None and x != last:
                sign = np.sign(x - last)
            out.append(sign)
            last = x
        return np.array(out)

    a = np.radians(pan - signs(pan) * 1.0)
    b = np.radians(tilt - signs(tilt) * 0.5)
    want = 2.0 * np.column_stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.sin(b)])
    np.testing.assert_allclose(got, want, atol=2e-6)
    # The samples alone (no order) are taken as not yet moved: not the same points.
    alone = np.vstack([pantilt.transform(s[i : i + 1], rig, backend="cpu") for i in range(len(s))])
    assert np.abs(alone - got).max() > 0.01
