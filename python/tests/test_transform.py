"""pantilt.transform against an independent float64 eq. 5, on the CPU and the GPU, for the
array shapes, dtypes and orders numpy users hand it."""

import threading
import time

import numpy as np
import pytest

import pantilt
from conftest import bound, eq5


def random_rig(rng):
    p = rng.uniform(-0.1, 0.1, 3)
    t = rng.uniform(-0.1, 0.1, 3)
    rig = pantilt.Rig(pan_translation=p.tolist(), tilt_translation=t.tolist(), angle_unit="deg")
    return rig, p, t


def random_samples(rng, n):
    return np.column_stack(
        [rng.uniform(0.05, 40.0, n), rng.uniform(-360, 360, n), rng.uniform(-90, 90, n)]
    )


def check(points, samples, p, t):
    """Every point within the documented bound of float64 eq. 5 (samples in m and degrees)."""
    s = np.asarray(samples, dtype=np.float32).astype(np.float64)
    want = eq5(p, t, s[:, 0], np.radians(s[:, 1]), np.radians(s[:, 2]))
    err = np.abs(points.astype(np.float64) - want).max(axis=1)
    tol = bound(p, t, s[:, 0])
    worst = int(np.argmax(err / tol))
    assert (err <= tol).all(), f"sample {s[worst]}: error {err[worst]:.3g} m > {tol[worst]:.3g} m"


def test_matches_float64_eq5(backend, rng):
    rig, p, t = random_rig(rng)
    samples = random_samples(rng, 10_000).astype(np.float32)
    points = pantilt.transform(samples, rig, backend=backend)
    assert points.dtype == np.float32 and points.shape == (10_000, 3)
    assert points.flags.c_contiguous
    check(points, samples, p, t)


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda s: s.astype(np.float64), id="float64"),
        pytest.param(lambda s: np.asfortranarray(s), id="fortran"),
        pytest.param(lambda s: np.repeat(s, 2, axis=0)[::2], id="strided-rows"),
        pytest.param(lambda s: np.column_stack([s, s])[:, ::2], id="strided-columns"),
        pytest.param(lambda s: s.astype(np.float32)[:, [0, 1, 2]].T.copy().T, id="transposed"),
        pytest.param(lambda s: s.tolist(), id="list"),
        pytest.param(lambda s: np.rint(s).astype(np.int32), id="int32"),
        pytest.param(lambda s: np.rint(np.abs(s)).astype(np.uint16), id="uint16"),
    ],
)
def test_any_numeric_array_is_taken(backend, rng, make):
    rig, p, t = random_rig(rng)
    base = random_samples(rng, 2_000)
    base[:, 0] += 1.0  # integer distances that round to 0 would be "no return"
    given = make(base)
    points = pantilt.transform(given, rig, backend=backend)
    check(points, np.asarray(given), p, t)
    # The same points as from the C-contiguous float32 copy: the conversion is numpy's.
    same = pantilt.transform(np.ascontiguousarray(given, dtype=np.float32), rig, backend=backend)
    np.testing.assert_array_equal(points, same)


def test_columns_are_the_samples_array(backend, rng):
    rig, _, _ = random_rig(rng)
    s = random_samples(rng, 1_000)
    by_columns = pantilt.transform(distance=s[:, 0], pan=s[:, 1], tilt=s[:, 2], rig=rig, backend=backend)
    np.testing.assert_array_equal(by_columns, pantilt.transform(s, rig, backend=backend))


def test_invalid_samples_are_nan_rows_with_a_mask(backend):
    rig = pantilt.Rig(min_range=0.5, max_range=10.0)
    s = np.array(
        [
            [1.0, 10.0, 5.0],  # valid
            [0.0, 0.0, 0.0],  # no return
            [np.nan, 0.0, 0.0],  # not finite
            [0.2, 0.0, 0.0],  # below min_range
            [20.0, 0.0, 0.0],  # beyond max_range
            [3.0, 1e9, 0.0],  # angle out of range
            [5.0, -30.0, 40.0],  # valid
        ]
    )
    points, valid = pantilt.transform(s, rig, backend=backend, return_valid=True)
    assert valid.dtype == np.bool_
    assert valid.tolist() == [True, False, False, False, False, False, True]
    assert np.isnan(points[~valid]).all()
    assert np.isfinite(points[valid]).all()
    np.testing.assert_array_equal(points, pantilt.transform(s, rig, backend=backend))


def test_empty_input(backend):
    points, valid = pantilt.transform(np.zeros((0, 3)), backend=backend, return_valid=True)
    assert points.shape == (0, 3) and valid.shape == (0,)


@pytest.mark.parametrize(
    "bad, says",
    [
        (np.zeros((4, 2)), "not shape [4, 2]"),
        (np.zeros(3), "not shape [3]"),
        (np.zeros((2, 3, 1)), "not shape [2, 3, 1]"),
        (np.array([["a", "b", "c"]]), "not dtype <U1"),
        (np.zeros((2, 3), dtype=np.complex64), "not dtype complex64"),
        (np.array([[1, None, 2]], dtype=object), "not dtype object"),
        (np.zeros((2, 3), dtype=bool), "not dtype bool"),
    ],
)
def test_bad_shapes_and_dtypes_are_value_errors(bad, says):
    with pytest.raises(ValueError, match="samples must") as e:
        pantilt.transform(bad)
    assert says in str(e.value)


def test_bad_calls_are_value_errors():
    with pytest.raises(ValueError, match="one length, not 3, 2 and 3"):
        pantilt.transform(distance=[1, 2, 3], pan=[0, 0], tilt=[0, 0, 0])
    with pytest.raises(ValueError, match="give either samples"):
        pantilt.transform(np.zeros((1, 3)), distance=[1.0], pan=[0.0], tilt=[0.0])
    with pytest.raises(ValueError, match="give either samples"):
        pantilt.transform(distance=[1.0], pan=[0.0])
    with pytest.raises(ValueError, match="pan must be a 1-D array"):
        pantilt.transform(distance=[1.0], pan=[[0.0]], tilt=[0.0])
    with pytest.raises(ValueError, match="backend"):
        pantilt.transform(np.zeros((1, 3)), backend="tpu")
    with pytest.raises(TypeError):
        pantilt.transform(np.zeros((1, 3)), rig="rig.toml")  # type: ignore[arg-type]


def test_sixteen_mebisamples(backend, rng):
    n = 16 << 20
    rig, p, t = random_rig(rng)
    samples = random_samples(rng, n).astype(np.float32)
    points = pantilt.transform(samples, rig, backend=backend)
    assert points.shape == (n, 3)
    # Every point finite; a random thousand and the last ones (the kernels' tails) exact.
    assert np.isfinite(points).all()
    pick = np.concatenate([rng.choice(n, 1000, replace=False), np.arange(n - 37, n)])
    check(points[pick], samples[pick], p, t)


def test_the_gil_is_released_while_it_works(rng):
    # Long enough (tens of milliseconds) that the edges of the call, where the GIL is held to
    # take the arguments and hand back the array, are a small part of it.
    samples = random_samples(rng, 16 << 20).astype(np.float32)
    call, results = [], []

    def work():
        call.append(time.perf_counter())
        results.append(pantilt.transform(samples, backend="cpu"))
        call.append(time.perf_counter())

    # This thread keeps running Python while the other transforms and notes when it ran. With
    # the GIL held inside the call it could run only at the call's edges (a switch interval,
    # 5 ms, either side), never in its middle. Whether it ran there does not depend on how long
    # the scheduler kept it waiting (on two cores the transform's threads fill both), as a
    # bound on its longest pause did; the result is kept, so freeing its 200 MB (with the GIL,
    # after the call) falls outside the call too.
    worker = threading.Thread(target=work)
    ran = []
    worker.start()
    while worker.is_alive():
        ran.append(time.perf_counter())
    worker.join()
    start, end = call
    quarter = (end - start) / 4
    middle = [t for t in ran if start + quarter < t < end - quarter]
    assert end - start > 0.02, f"the call took {end - start:.3f} s, too short to tell"
    assert results[0].shape == samples.shape
    assert len(middle) > 0, (
        f"Python did not run in the middle half of a {end - start:.3f} s call "
        f"({len(ran)} turns of the loop, none between {quarter:.3f} s and {3 * quarter:.3f} s)"
    )


def test_out_receives_the_points(backend, rng):
    rig, p, t = random_rig(rng)
    samples = random_samples(rng, 5_000).astype(np.float32)
    samples[::50, 0] = np.nan
    out = np.full((5_000, 3), 7.0, dtype=np.float32)
    got, valid = pantilt.transform(samples, rig, backend=backend, out=out, return_valid=True)
    assert got is out
    np.testing.assert_array_equal(out, pantilt.transform(samples, rig, backend=backend))
    assert (~valid).sum() == 100 and np.isnan(out[~valid]).all()
    for bad, says in [
        (np.empty((4_999, 3), np.float32), r"shape \(5000, 3\), one row per sample, not \(4999, 3\)"),
        (np.empty((5_000, 3), np.float64), "float32 numpy array"),
        # The right shape in Fortran order is said as such, not as a shape it has.
        (np.empty((3, 5_000), np.float32).T, r"C-contiguous \(row after row\), not Fortran-ordered"),
        ([[0.0] * 3] * 5_000, "float32 numpy array"),
    ]:
        with pytest.raises(ValueError, match=says):
            pantilt.transform(samples, rig, backend=backend, out=bad)
    # The samples' own memory cannot be the output, said in words (not "already borrowed").
    with pytest.raises(ValueError, match="out must not share memory with the samples"):
        pantilt.transform(samples, rig, backend=backend, out=samples)
    readonly = np.empty((5_000, 3), np.float32)
    readonly.flags.writeable = False
    with pytest.raises(ValueError, match="out"):
        pantilt.transform(samples, rig, backend=backend, out=readonly)
