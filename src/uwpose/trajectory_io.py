"""TUM trajectory files (a contract module): what evaluate and predict write for evo.

A TUM line is ``timestamp tx ty tz qx qy qz qw``: seconds, metres, the quaternion
scalar last (uwpose.geometry converts from the project's w-first order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uwpose.atomic import atomic_file
from uwpose.geometry import quat_wxyz_to_xyzw


def write_tum(path: Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """TUM trajectory: `timestamp tx ty tz qx qy qz qw` (scalar last), as evo reads it."""
    xyzw = quat_wxyz_to_xyzw(poses[:, 3:7])
    with atomic_file(path) as handle:
        handle.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, p, q in zip(timestamps, poses[:, :3], xyzw, strict=True):
            handle.write(f"{t:.9f} " + " ".join(f"{v:.9f}" for v in (*p, *q)) + "\n")
