"""Shared pieces of the Python tests: the independent float64 eq. 5, its f32 bound, and the
backends (the GPU is required, not skipped, when PANTILT_REQUIRE_GPU=1, as in CI)."""

import os
import tempfile
from typing import Iterator

import numpy as np
import pytest

import pantilt

# Mesa prints an error on every Vulkan instance without a valid XDG_RUNTIME_DIR.
if not os.environ.get("XDG_RUNTIME_DIR"):
    os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp()

U = 2.0**-24


def eq5(p, t, d, alpha, beta):
    """Seed eq. 5 in float64 with plain 4x4 matrices, written from the design document and
    nothing of pantilt's: M_pan(alpha) . M_tilt(beta) . [d 0 0 1]^T; angles in radians, d in
    metres, arrays of shape (N,)."""
    d, alpha, beta = (np.asarray(v, dtype=np.float64) for v in (d, alpha, beta))
    n = d.shape[0]
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    pan = np.zeros((n, 4, 4))
    pan[:, 0, 0], pan[:, 0, 1], pan[:, 1, 0], pan[:, 1, 1] = ca, -sa, sa, ca
    pan[:, 2, 2] = pan[:, 3, 3] = 1.0
    pan[:, :3, 3] = p
    tilt = np.zeros((n, 4, 4))
    tilt[:, 0, 0], tilt[:, 0, 2], tilt[:, 2, 0], tilt[:, 2, 2] = cb, -sb, sb, cb
    tilt[:, 1, 1] = tilt[:, 3, 3] = 1.0
    tilt[:, :3, 3] = t
    x = np.zeros((n, 4))
    x[:, 0], x[:, 3] = d, 1.0
    return np.einsum("nij,njk,nk->ni", pan, tilt, x)[:, :3]


def bound(p, t, d_m):
    """The documented per-point bound of an f32 kernel against float64 (README, Accuracy):
    16 * 2^-24 * R with R = |d| + |t| + |p| (unscaled angles, no pose)."""
    return 16.0 * U * (np.abs(d_m) + np.linalg.norm(t) + np.linalg.norm(p))


def gpu_available() -> bool:
    try:
        pantilt.transform(np.array([[1.0, 0.0, 0.0]]), backend="gpu")
        return True
    except ValueError as e:
        if os.environ.get("PANTILT_REQUIRE_GPU") == "1":
            raise AssertionError(f"PANTILT_REQUIRE_GPU=1 but the GPU backend failed: {e}")
        return False


_GPU = None


def require(backend: str) -> None:
    """Skips a GPU test where no adapter exists, unless CI requires one."""
    global _GPU
    if backend == "gpu":
        if _GPU is None:
            _GPU = gpu_available()
        if not _GPU:
            pytest.skip("no GPU adapter (set PANTILT_REQUIRE_GPU=1 to fail instead)")


@pytest.fixture(params=["cpu", "gpu"])
def backend(request: pytest.FixtureRequest) -> Iterator[str]:
    require(request.param)
    yield request.param


@pytest.fixture
def rng(request: pytest.FixtureRequest) -> np.random.Generator:
    """A fresh random generator per test, its seed printed on failure (PANTILT_SEED replays)."""
    seed = int(os.environ.get("PANTILT_SEED", np.random.SeedSequence().entropy % 2**32))
    print(f"seed {seed} (PANTILT_SEED={seed} replays it)")
    return np.random.default_rng(seed)
