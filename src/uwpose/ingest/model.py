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


# Sensor kinds and the fields of their values, as messages / files name them.
SENSOR_FIELDS = {
    "imu": (
        "angular_velocity.x",
        "angular_velocity.y",
        "angular_velocity.z",
        "linear_acceleration.x",
        "linear_acceleration.y",
        "linear_acceleration.z",
    ),
    "depth": ("fluid_pressure",),
    "dvl": ("twist.linear.x", "twist.linear.y", "twist.linear.z"),
}


@dataclass
class SensorStream:
    """One sensor of one sequence as read: imu (gyro rad/s, specific force m/s^2), depth
    (pressure Pa) or dvl (m/s in its frame). ``where`` names the topic or file; ``fields``
    the value columns by the recording's own names; ``lines`` the file line of each row
    (None for messages)."""

    kind: str
    stamps_ns: np.ndarray
    values: np.ndarray
    where: str
    frame_id: str = ""
    fields: tuple[str, ...] = ()
    lines: np.ndarray | None = None

    def check(self) -> None:
        """Raise RecordingError naming the message or line and the field of the first
        missing stamp, non-finite value or stamp that does not move forward."""
        stamps = np.asarray(self.stamps_ns, dtype=np.int64)
        values = np.asarray(self.values, dtype=np.float64).reshape(len(stamps), -1)
        fields = self.fields or SENSOR_FIELDS[self.kind]
        if not len(stamps):
            raise RecordingError(f"{self.where}: no {self.kind} readings")
        missing = np.flatnonzero(stamps <= 0)
        if missing.size:
            raise RecordingError(
                f"{self.where}: {self._row(int(missing[0]))}: stamp missing (zero or empty)"
            )
        bad = ~np.isfinite(values)
        if np.any(bad):
            row, col = (int(v[0]) for v in np.nonzero(bad))
            raise RecordingError(
                f"{self.where}: {self._row(row)}, stamp {format_stamp(int(stamps[row]))}, field "
                f"{fields[col]!r}: expected a finite number, got {values[row, col]}"
            )
        back = np.flatnonzero(np.diff(stamps) <= 0)
        if back.size:
            i = int(back[0]) + 1
            raise RecordingError(
                f"{self.where}: {self._row(i)}: timestamps go backwards or repeat: "
                f"{format_stamp(int(stamps[i]))} after {format_stamp(int(stamps[i - 1]))}"
            )

    def _row(self, i: int) -> str:
        return f"line {int(self.lines[i])}" if self.lines is not None else f"message {i + 1}"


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
    # Vehicle sensors by kind, and the extrinsics the recording gives for them (keys of
    # conf/ingest sensors: T_body_camera, T_body_depth, T_body_dvl; body = the IMU frame).
    sensors: dict[str, SensorStream] = field(default_factory=dict)
    sensor_extrinsics: dict[str, Pose] = field(default_factory=dict)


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
