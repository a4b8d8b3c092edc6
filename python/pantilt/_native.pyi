"""Types of pantilt's native module (re-exported by `pantilt`)."""

import os
from pathlib import Path
from typing import Literal, Mapping, Optional, Sequence, Tuple, Union, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str

_Path = Union[str, "os.PathLike[str]"]
_Vec3 = Sequence[float]
_Backend = Literal["auto", "cpu", "gpu"]
_Where = Union[str, Sequence[str], Mapping[str, object]]
_RigValue = Union[float, int, str, bool, Sequence[float], Mapping[str, object]]

class BadLineWarning(UserWarning):
    """A line of a scan skipped with on_bad_line="warn" (a line the serial link mangled)."""

class Rig:
    """A rig: the rig file's keys (`pan_translation`, `tilt_translation`, `angle_unit`,
    `distance_unit`, `pan_offset`, `tilt_offset`, `pan_scale`, `tilt_scale`,
    `distance_offset`, `pan_backlash`, `tilt_backlash`, `min_range`, `max_range`, `sensor`,
    `sensor_model`, `sensor_serial`, `pose`, `schedule`, `columns`),
    checked as the rig file's are, and read back as attributes."""

    pan_translation: list[float]
    tilt_translation: list[float]
    angle_unit: Optional[str]
    distance_unit: Optional[str]
    pan_offset: float
    tilt_offset: float
    pan_scale: float
    tilt_scale: float
    distance_offset: float
    pan_backlash: float
    tilt_backlash: float
    min_range: float
    max_range: float
    sensor: Optional[str]
    sensor_model: Optional[str]
    sensor_serial: Optional[str]
    pose: dict[str, object]
    schedule: Optional[dict[str, object]]
    columns: Optional[dict[str, str]]

    def __init__(self, **keys: _RigValue) -> None: ...
    @staticmethod
    def load(path: _Path) -> "Rig":
        """The rig of a rig file (TOML)."""
    @staticmethod
    def from_toml(text: str) -> "Rig":
        """The rig of a rig file's text."""
    def to_toml(self) -> str:
        """The rig file's text."""
    def to_dict(self) -> dict[str, object]:
        """The rig's keys and values."""
    def with_units(self, counts: "Counts") -> "Rig":
        """The rig with the units the scan's header names (from `read(..., return_counts=True)`)."""

class Counts:
    """What a read or a conversion did."""

    read: int
    written: int
    kept_nan: int
    dropped: list[Tuple[str, int]]
    bad_lines: int
    repeated_headers: int
    banner_lines: int
    unselected: int
    outputs: list[Tuple[Path, int]]
    units: list[dict[str, Tuple[str, str]]]
    path: Path
    summary: str

class RangeImage:
    """A range image: `metres` (H, W) float32, NaN where no sample fell; `grid` (pan0,
    tilt_top, pan_step, tilt_step, degrees); `stats` (samples, placed, invalid, shared,
    saturated)."""

    metres: NDArray[np.float32]
    grid: dict[str, float]
    stats: dict[str, int]

class Calibration:
    """A calibration: the fitted rig, its terms (key, value, sigma), the terms kept at their
    start values (key, value, sigma or None, why), the point-to-plane RMS before and after
    (metres), the range noise (metres), the number of planes, and the raw distances left out
    of the fit as no surface's (a sensor's floor or sentinel: raw, distance, samples, share)."""

    rig: Rig
    terms: list[dict[str, Union[str, float]]]
    kept: list[dict[str, Union[str, float, None]]]
    rms_before: float
    rms_after: float
    noise: float
    planes: int
    left_out: list[dict[str, float]]

@overload
def transform(
    samples: Optional[ArrayLike] = None,
    rig: Optional[Rig] = None,
    backend: _Backend = "auto",
    *,
    distance: Optional[ArrayLike] = None,
    pan: Optional[ArrayLike] = None,
    tilt: Optional[ArrayLike] = None,
    return_valid: Literal[False] = False,
    out: Optional[NDArray[np.float32]] = None,
) -> NDArray[np.float32]:
    """Points of raw samples, (N, 3) float32 metres in the seed frame; NaN rows for
    invalid samples. `out`, an (N, 3) float32 C-contiguous array, receives them instead of
    a new array."""

@overload
def transform(
    samples: Optional[ArrayLike] = None,
    rig: Optional[Rig] = None,
    backend: _Backend = "auto",
    *,
    distance: Optional[ArrayLike] = None,
    pan: Optional[ArrayLike] = None,
    tilt: Optional[ArrayLike] = None,
    return_valid: Literal[True],
    out: Optional[NDArray[np.float32]] = None,
) -> Tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Points of raw samples and the (N,) mask of the valid ones."""

@overload
def read(
    path: _Path,
    *,
    format: Optional[Literal["raw", "text"]] = None,
    layout: Optional[str] = None,
    columns: Optional[str] = None,
    column: Optional[dict[str, str]] = None,
    delimiter: Optional[str] = None,
    decimal: Optional[str] = None,
    on_bad_line: Literal["error", "warn", "skip"] = "error",
    where: Optional[_Where] = None,
    scan_topic: Optional[str] = None,
    joint: Optional[str] = None,
    return_counts: Literal[False] = False,
) -> NDArray[np.float32]:
    """A scan file's raw samples, (N, 3) float32 (distance, pan, tilt), in the units the
    scan was recorded in (a header's units are not applied: see `return_counts`). A ROS 2
    recording (an MCAP file or bag folder of LaserScan and JointState) gives each beam:
    `scan_topic` and `joint` choose where it has several."""

@overload
def read(
    path: _Path,
    *,
    format: Optional[Literal["raw", "text"]] = None,
    layout: Optional[str] = None,
    columns: Optional[str] = None,
    column: Optional[dict[str, str]] = None,
    delimiter: Optional[str] = None,
    decimal: Optional[str] = None,
    on_bad_line: Literal["error", "warn", "skip"] = "error",
    where: Optional[_Where] = None,
    scan_topic: Optional[str] = None,
    joint: Optional[str] = None,
    return_counts: Literal[True],
) -> Tuple[NDArray[np.float32], Counts]:
    """The samples and what was read: bad lines, banners, the units the header names."""

class Site:
    """The stations of a site, placed (`pantilt register`): `stations` holds one dict a
    station (`scan`, `rig`, `pose`: `position` metres, `yaw`/`pitch`/`roll` degrees; `sigma`:
    the same keys, one-sigma, or None for a site file without them; and after `register`,
    `rms` metres, `overlap` 0..1, `points`), `noise` the residuals' robust sigma (metres;
    NaN for a loaded file)."""

    stations: list[dict[str, object]]
    noise: float
    def to_toml(self, path: _Path) -> str:
        """The site file's text for a file at `path` (scans relative to its folder)."""
    def save(self, path: _Path) -> None:
        """Writes the site file `pantilt convert --site` reads."""
    @staticmethod
    def load(path: _Path) -> "Site":
        """Reads a site file, checked: every scan there and unchanged since."""

def register(
    scans: Sequence[_Path],
    rigs: Optional[Sequence[_Path]] = None,
    *,
    dof: Literal[4, 6] = 4,
    add: Union[Site, _Path, None] = None,
    format: Optional[Literal["raw", "text"]] = None,
    layout: Optional[str] = None,
    columns: Optional[str] = None,
    column: Optional[dict[str, str]] = None,
    delimiter: Optional[str] = None,
    decimal: Optional[str] = None,
    on_bad_line: Literal["error", "warn", "skip"] = "error",
    where: Optional[_Where] = None,
    scan_topic: Optional[str] = None,
    joint: Optional[str] = None,
) -> Site:
    """Places the stations of one site from their scans alone, as `pantilt register`: rig
    files one for all or one per scan; station 0's world frame is the site's. `add`: a site
    (or a site file's path) to place the scans into, its stations first and kept. Raises
    ValueError for stations that share nothing, a scene that looks the same under two poses
    (`ambiguous`), or too few points or walls."""

def convert(
    inputs: Union[_Path, Sequence[_Path], Site, None],
    output: _Path,
    *,
    rig: Union[Rig, Sequence[Rig], None] = None,
    backend: _Backend = "auto",
    fields: Union[str, Sequence[str], None] = None,
    frame: Optional[Literal["seed", "flu"]] = None,
    keep_invalid: bool = False,
    strict: bool = False,
    split_by: Optional[str] = None,
    ascii: bool = False,
    las_version: Optional[Literal["1.2", "1.4"]] = None,
    grid: Optional[Tuple[int, int]] = None,
    topic: Optional[str] = None,
    frame_id: Optional[str] = None,
    message_samples: Optional[int] = None,
    rate: Optional[float] = None,
    format: Optional[Literal["raw", "text"]] = None,
    layout: Optional[str] = None,
    columns: Optional[str] = None,
    column: Optional[dict[str, str]] = None,
    delimiter: Optional[str] = None,
    decimal: Optional[str] = None,
    on_bad_line: Literal["error", "warn", "skip"] = "error",
    where: Optional[_Where] = None,
    scan_topic: Optional[str] = None,
    joint: Optional[str] = None,
    site: Union[Site, _Path, None] = None,
) -> Counts:
    """Scans to a point cloud file (.ply .pcd .las .laz .copc.laz .e57 .xyz .mcap), as
    `pantilt convert`; a `Site` (as `inputs` or `site=`, or a site file's path) gives every
    station's scan, rig and pose."""

class Capture:
    """A capture running (`capture`): iterate it for `(points, samples)` as chunks arrive."""

    def __iter__(self) -> "Capture": ...
    def __next__(self) -> Tuple[NDArray[np.float32], NDArray[np.float32]]: ...
    def __enter__(self) -> "Capture": ...
    def __exit__(self, *exc: object) -> bool: ...
    def stop(self) -> None:
        """Ends the capture (what arrived is written) and waits for it."""
    @property
    def ended(self) -> Optional[str]: ...
    @property
    def bytes(self) -> Optional[int]: ...
    @property
    def counts(self) -> Optional[Counts]: ...

def capture(
    port: _Path,
    output: Optional[_Path] = None,
    *,
    baud: int = 115200,
    rig: Union[Rig, _Path, None] = None,
    log: Optional[_Path] = None,
    until_samples: Optional[int] = None,
    until_idle: Optional[float] = None,
    until_done: bool = False,
    reconnect: bool = False,
    send: Optional[bytes] = None,
    frame: Optional[Literal["seed", "flu"]] = None,
    backend: _Backend = "auto",
    format: Optional[Literal["raw", "text"]] = None,
    layout: Optional[str] = None,
    columns: Optional[str] = None,
    column: Optional[dict[str, str]] = None,
    delimiter: Optional[str] = None,
    decimal: Optional[str] = None,
    on_bad_line: Literal["error", "warn", "skip"] = "warn",
    where: Optional[_Where] = None,
) -> Capture:
    """Captures a rig's port (a serial port, a FIFO, a pseudo-terminal) as the scan is taken:
    iterate it for `(points, samples)` chunks, float32 (n, 3) arrays (points NaN where a
    sample is invalid), as they arrive. Every byte goes to `log` as it arrives, the points
    to `output` at the end (as `convert` writes them). Ends on `until_*`, `.stop()`, Ctrl-C
    (the output written, then `KeyboardInterrupt`), or the port going away."""

def render(
    samples: ArrayLike,
    rig: Optional[Rig],
    eye: _Vec3,
    look_at: _Vec3,
    up: Optional[_Vec3] = None,
    fov: float = 90.0,
    size: Optional[Sequence[int]] = None,
    point_size: int = 1,
    *,
    far: float = 65.535,
    backend: _Backend = "auto",
) -> NDArray[np.float32]:
    """A depth image, (H, W) float32 metres along the view axis, NaN where no point."""

def range_image(
    scan: Union[_Path, ArrayLike],
    rig: Optional[Rig] = None,
    *,
    pan_step: Optional[float] = None,
    tilt_step: Optional[float] = None,
) -> RangeImage:
    """The scan's own range image (pan by tilt)."""

def calibrate(
    scan: Union[_Path, ArrayLike],
    rig: Optional[Rig] = None,
    *,
    fit: Optional[Sequence[str]] = None,
) -> Calibration:
    """The rig's offsets (and its servos' backlash, where the scan sweeps an axis both ways)
    fitted from one scan of a room."""

class Info:
    """What a scan holds, as `pantilt info` prints it: counts, the ranges of its valid
    samples (metres, degrees; None when none is valid), their points' box, its columns and
    runs, and how the servos moved: `pattern["pan"]["kind"]` is "serpentine", "one-way",
    "irregular" or "still"; `piles` lists raw distances that pass as valid yet look like a
    sensor's floor or sentinel (`raw`, `distance`, `samples`, `share`, `integer_max`, `end`):
    a rig's `sensor` or `min_range`/`max_range` makes them invalid."""

    counts: Counts
    distance: Optional[Tuple[float, float]]
    pan: Optional[Tuple[float, float]]
    tilt: Optional[Tuple[float, float]]
    bbox: Optional[Tuple[Tuple[float, float, float], Tuple[float, float, float]]]
    columns: list[str]
    run_column: Optional[str]
    runs: dict[str, int]
    pattern: dict[str, dict[str, object]]
    piles: list[dict[str, object]]

def info(
    path: _Path,
    rig: Optional[Rig] = None,
    *,
    format: Optional[Literal["raw", "text"]] = None,
    layout: Optional[str] = None,
    columns: Optional[str] = None,
    column: Optional[dict[str, str]] = None,
    delimiter: Optional[str] = None,
    decimal: Optional[str] = None,
    on_bad_line: Literal["error", "warn", "skip"] = "skip",
    where: Optional[_Where] = None,
    scan_topic: Optional[str] = None,
    joint: Optional[str] = None,
) -> Info:
    """Reads the scan to the end and describes it."""
