"""Data passed from a format reader to the ingestion pipeline.

A reader turns one source (bag, folder) into a ``Recording``: per sequence the left
(and right) frames already written into the staging dataset directory, and either a
stamped pose track to synchronise with or one pose per left frame. Stamps are int64
nanoseconds so that exact stereo pairing is exact; they become float seconds only in
the manifest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwpose.errors import RecordingError
from uwpose.geometry import Pose, canonical_quat


def check_increasing(stamps_ns: np.ndarray, where: str) -> None:
    """Raise naming the first stamp that does not move forward."""
    steps = np.diff(stamps_ns)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0])
        raise RecordingError(
            f"{where}: timestamps go backwards or repeat at message {i + 1}: "
            f"{format_stamp(int(stamps_ns[i + 1]))} after {format_stamp(int(stamps_ns[i]))}"
        )


def format_stamp(stamp_ns: int) -> str:
    return f"{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d} s"


@dataclass
class Frames:
    """Images of one camera in one sequence, in stamp order, written to the staging dir."""

    stamps_ns: np.ndarray
    paths: list[str]
    frame_id: str = ""

    def __post_init__(self) -> None:
        self.stamps_ns = np.asarray(self.stamps_ns, dtype=np.int64)
        if len(self.stamps_ns) != len(self.paths):
            raise ValueError("Frames: one stamp per image path expected")

    def __len__(self) -> int:
        return len(self.paths)


@dataclass
class PoseTrack:
    """Stamped poses T_w<frame> (positions (N, 3), w-first quaternions (N, 4), w >= 0)."""

    stamps_ns: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    frame_id: str = ""
    child_frame_id: str = ""

    @classmethod
    def build(
        cls,
        stamps_ns: Any,
        positions: Any,
        quats_wxyz: Any,
        where: str,
        frame_id: str = "",
        child_frame_id: str = "",
    ) -> PoseTrack:
        """Validate (finite, non-zero quaternion, increasing stamps) and canonicalise."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        quat = np.asarray(quats_wxyz, dtype=np.float64).reshape(-1, 4)
        if not len(stamps):
            raise RecordingError(f"{where}: no poses")
        bad = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(quat), axis=1))
        bad |= np.linalg.norm(np.nan_to_num(quat), axis=1) < 1e-12
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise RecordingError(
                f"{where}: pose at {format_stamp(int(stamps[i]))} is not finite or has a zero "
                f"quaternion: position {pos[i].tolist()}, "
                f"quaternion (w, x, y, z) {quat[i].tolist()}"
            )
        check_increasing(stamps, where)
        return cls(stamps, pos, canonical_quat(quat), frame_id, child_frame_id)

    def __len__(self) -> int:
        return len(self.stamps_ns)


@dataclass
class RawSequence:
    """One pass (bag, EuRoC pass, scene sequence) as a reader found it."""

    name: str
    source: str
    left: Frames
    right: Frames | None = None
    poses: PoseTrack | None = None
    pose_source: str = ""
    # Formats with one exact pose per image (Cambridge, 7-Scenes, CSV): no synchronisation.
    frame_positions: np.ndarray | None = None
    frame_quaternions: np.ndarray | None = None
    native_splits: np.ndarray | None = None
    # Camera in the body frame when ``poses`` is of a body (None: poses are of the camera).
    body_camera: Pose | None = None


@dataclass
class Calibration:
    cameras: dict[str, Any] = field(default_factory=dict)
    T_lr: Pose | None = None
    source: str = ""


@dataclass
class Recording:
    sequences: list[RawSequence]
    calibration: Calibration
    world_frame: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)
