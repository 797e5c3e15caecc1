"""TUM trajectory files (a contract module): what evaluate and predict write for evo.

A TUM line is ``timestamp tx ty tz qx qy qz qw``: seconds, metres, the quaternion
scalar last (uwpose.geometry converts from the project's w-first order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uwpose.atomic import atomic_file
from uwpose.errors import InputError
from uwpose.geometry import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz


def write_tum(path: Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """TUM trajectory: `timestamp tx ty tz qx qy qz qw` (scalar last), as evo reads it."""
    xyzw = quat_wxyz_to_xyzw(poses[:, 3:7])
    with atomic_file(path) as handle:
        handle.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, p, q in zip(timestamps, poses[:, :3], xyzw, strict=True):
            handle.write(f"{t:.9f} " + " ".join(f"{v:.9f}" for v in (*p, *q)) + "\n")


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (s) and (N, 7) poses ``px py pz qw qx qy qz`` (w first) of a TUM file;
    ``#`` lines are comments."""
    rows = []
    for line_no, line in enumerate(Path(path).read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.split()
        try:
            values = [float(v) for v in fields]
        except ValueError:
            values = []
        if len(values) != 8:
            raise InputError(
                f"{path}: line {line_no}: expected 8 numbers (timestamp tx ty tz qx qy qz qw)"
            )
        rows.append(values)
    data = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return data[:, 0], np.concatenate([data[:, 1:4], quat_xyzw_to_wxyz(data[:, 4:8])], axis=1)
