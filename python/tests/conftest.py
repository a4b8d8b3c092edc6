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


def room_scan(rng, tx, ty, tilt_offset, distance_offset, pan_backlash=0.0):
    """A pan/tilt scan of a 6 x 5 x 3 m box room, ray-cast in numpy: the beam of (pan, tilt)
    starts at p + R_pan t and runs along R_pan R_tilt x. The raw values are what a rig with
    these offsets reports: tilt_raw = beta - tilt_offset, d_raw = d - distance_offset. Rows go
    along pan; with a pan backlash they are serpentine (every other row reversed) and each
    beam stops half the backlash short of its command, on the side the servo came from."""
    p, t = np.array([0.0, 0.0, 0.1]), np.array([tx, ty, 0.05])
    pan, tilt = np.meshgrid(np.arange(-180.0, 180.0, 1.5), np.arange(-60.0, 75.0, 1.5))
    sign = np.ones_like(pan)
    if pan_backlash:
        pan[1::2] = pan[1::2, ::-1].copy()
        sign[1::2] = -1.0
        sign[0, 0] = 0.0  # before the first move
        # Each row's first sample is at its turn: no pan move yet, the last row's sign.
        sign[1::2, 0] = 1.0
        sign[2::2, 0] = -1.0
    a = np.radians(pan.ravel() - sign.ravel() * pan_backlash / 2)
    b = np.radians(tilt.ravel() + tilt_offset)
    origin = np.column_stack([t[0] * np.cos(a) - t[1] * np.sin(a), t[0] * np.sin(a) + t[1] * np.cos(a), np.full_like(a, t[2])]) + p
    direction = np.column_stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.sin(b)])
    # Walls at x = -2, 4, y = -2, 3, floor z = -1.2, ceiling z = 1.8 (the rig at the origin).
    lo, hi = np.array([-2.0, -2.0, -1.2]), np.array([4.0, 3.0, 1.8])
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(direction > 0, (hi - origin) / direction, (lo - origin) / direction)
    d = np.nanmin(np.where(ts > 0, ts, np.inf), axis=1)
    d = d + rng.normal(0, 0.003, d.shape)  # 3 mm range noise
    return np.column_stack([d - distance_offset, pan.ravel(), tilt.ravel()])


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
