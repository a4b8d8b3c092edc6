"""pantilt: pan/tilt lidar samples to point clouds and depth images, on the GPU or the CPU.

Each sample is a distance, a pan angle and a tilt angle in the rig's units; a `Rig` holds the
bracket translations, servo zeros, scales and range limits (the keys of a rig file).

    >>> import numpy as np, pantilt
    >>> rig = pantilt.Rig(angle_unit="deg", distance_unit="cm")
    >>> pantilt.transform(np.array([[250.0, 0.0, 0.0]]), rig)
    array([[2.5, 0. , 0. ]], dtype=float32)

Points are metres in the seed frame (x forward, y right, z up). `read` and `convert` take the
command line's input options as keyword arguments; `render`, `range_image`, `calibrate`, `info`
and `register` (a `Site`) are its other jobs. The GIL is released while they work; errors are `ValueError`, or `OSError`
for a file, with the message the command line prints.
"""

from ._native import (
    BadLineWarning,
    Calibration,
    Capture,
    Counts,
    Info,
    RangeImage,
    Rig,
    Site,
    __version__,
    calibrate,
    capture,
    convert,
    info,
    range_image,
    read,
    register,
    render,
    transform,
)

__all__ = [
    "BadLineWarning",
    "Calibration",
    "Capture",
    "Counts",
    "Info",
    "RangeImage",
    "Rig",
    "Site",
    "__version__",
    "calibrate",
    "capture",
    "convert",
    "info",
    "range_image",
    "read",
    "register",
    "render",
    "transform",
]
