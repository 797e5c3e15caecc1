"""The filter's inputs as arrays: sensor streams and the vehicle's extrinsics, checked.

Frames and units (docs/fusion.md, "Conventions"): W is the world (z up), B the body =
the IMU frame, C the camera's optical frame, D the DVL's frame. Times are float seconds
on one clock, strictly increasing within a stream. A dropout is a missing row; a NaN
in a reading is an error, never a silent gap.

Every check raises ``RecordingError`` (a stream) or ``ConfigError`` (an extrinsic)
whose message names the stream, the field, the first bad row and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uwpose.errors import ConfigError, RecordingError


def _array(stream: str, name: str, value: object, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as float64 of ``shape`` (None: any length) with finite entries."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RecordingError(
            f"{stream}.{name}: expected numbers, got {type(value).__name__}"
        ) from None
    wrong = array.ndim != len(shape) or any(
        want is not None and have != want for have, want in zip(array.shape, shape, strict=True)
    )
    if wrong:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise RecordingError(f"{stream}.{name}: expected shape {want}, got {array.shape}")
    bad = ~np.isfinite(array).reshape(len(array), -1).all(axis=1) if array.size else []
    if np.any(bad):
        raise RecordingError(
            f"{stream}.{name}: row {int(np.argmax(bad))} is not finite (NaN or inf); "
            "a missing sample is a missing row"
        )
    return array


def _stamps(stream: str, t: object) -> np.ndarray:
    stamps = _array(stream, "t", t, (None,))
    if len(stamps) == 0:
        raise RecordingError(f"{stream}.t: the stream is empty")
    step = np.diff(stamps)
    if np.any(step <= 0):
        row = int(np.argmax(step <= 0)) + 1
        raise RecordingError(
            f"{stream}.t: stamps must increase strictly; row {row} ({float(stamps[row]):.6f} s) "
            f"follows {float(stamps[row - 1]):.6f} s"
        )
    return stamps


def _rows(stream: str, name: str, value: object, n: int, width: tuple[int, ...]) -> np.ndarray:
    """A per-row array (n, *width), or one value (*width) repeated for every row."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape == width:
        array = np.broadcast_to(array, (n, *width))
    return _array(stream, name, array, (n, *width))


def _positive(stream: str, name: str, value: np.ndarray) -> None:
    if np.any(value <= 0):
        row = int(np.argmax((value <= 0).reshape(len(value), -1).any(axis=1)))
        raise RecordingError(f"{stream}.{name}: row {row}: standard deviations must be > 0")


def unit_quaternions(stream: str, name: str, q: np.ndarray) -> np.ndarray:
    """Rows of w-first quaternions, normalised; a norm far from 1 is an error (a wrong
    order or units, not rounding)."""
    norm = np.linalg.norm(q, axis=-1)
    bad = np.abs(norm - 1.0) > 1e-3
    if np.any(bad):
        row = int(np.argmax(bad))
        raise RecordingError(
            f"{stream}.{name}: row {row}: expected a unit quaternion (w, x, y, z), "
            f"norm {norm[row]:.6g}"
        )
    return q / norm[..., None]


@dataclass(frozen=True)
class ImuStream:
    """IMU samples: gyro w_B (rad/s) and specific force f_B = R_WB^T (a_W - g_W) (m/s^2)."""

    t: np.ndarray  # (N,)
    gyro: np.ndarray  # (N, 3)
    accel: np.ndarray  # (N, 3)

    def __post_init__(self) -> None:
        t = _stamps("imu", self.t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "gyro", _array("imu", "gyro", self.gyro, (len(t), 3)))
        object.__setattr__(self, "accel", _array("imu", "accel", self.accel, (len(t), 3)))


@dataclass(frozen=True)
class DepthStream:
    """World height z_W of the depth sensor (m; ingest converts pressure or depth to it)."""

    t: np.ndarray  # (N,)
    z: np.ndarray  # (N,)
    std: np.ndarray | float  # (N,) or one value, m

    def __post_init__(self) -> None:
        t = _stamps("depth", self.t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "z", _array("depth", "z", self.z, (len(t),)))
        std = _rows("depth", "std", self.std, len(t), ())
        _positive("depth", "std", std)
        object.__setattr__(self, "std", std)


@dataclass(frozen=True)
class DvlStream:
    """Velocity of the DVL over the ground in its own frame D (m/s), std per axis."""

    t: np.ndarray  # (N,)
    velocity: np.ndarray  # (N, 3)
    std: np.ndarray | float  # (N, 3), (3,) or one value, m/s

    def __post_init__(self) -> None:
        t = _stamps("dvl", self.t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "velocity", _array("dvl", "velocity", self.velocity, (len(t), 3)))
        std = np.asarray(self.std, dtype=np.float64)
        std = _rows(
            "dvl", "std", np.broadcast_to(std, (3,)) if std.ndim == 0 else std, len(t), (3,)
        )
        _positive("dvl", "std", std)
        object.__setattr__(self, "std", std)


@dataclass(frozen=True)
class PoseStream:
    """Regressor poses T_WC: camera centre (m) and w-first quaternion camera-to-world.

    ``covariance`` (6 x 6 per row, one for all rows, or None for conf/fuse/default.yaml's
    ``pose.position_std`` / ``pose.orientation_std_deg``) is over (dp, eps): dp the
    position error in W, eps the rotation error as a rotation vector in W, a *left*
    perturbation: R_measured = Exp(eps) R_true.
    """

    t: np.ndarray  # (N,)
    position: np.ndarray  # (N, 3)
    quaternion: np.ndarray  # (N, 4), w first
    covariance: np.ndarray | None = None  # (N, 6, 6), (6, 6) or None

    def __post_init__(self) -> None:
        t = _stamps("pose", self.t)
        n = len(t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", _array("pose", "position", self.position, (n, 3)))
        q = _array("pose", "quaternion", self.quaternion, (n, 4))
        object.__setattr__(self, "quaternion", unit_quaternions("pose", "quaternion", q))
        if self.covariance is not None:
            cov = _rows("pose", "covariance", self.covariance, n, (6, 6))
            check_covariance("pose", "covariance", cov, RecordingError)
            object.__setattr__(self, "covariance", cov)


def check_covariance(stream: str, name: str, cov: np.ndarray, error: type[Exception]) -> None:
    """Each (k, k) block symmetric and positive definite."""
    asymmetric = np.abs(cov - np.swapaxes(cov, -1, -2)).max(axis=(-1, -2)) > 1e-9 * (
        1.0 + np.abs(cov).max(axis=(-1, -2))
    )
    if np.any(asymmetric):
        raise error(f"{stream}.{name}: row {int(np.argmax(asymmetric))}: not symmetric")
    eigen_min = np.linalg.eigvalsh(cov).min(axis=-1)
    if np.any(eigen_min <= 0):
        raise error(
            f"{stream}.{name}: row {int(np.argmax(eigen_min <= 0))}: not positive definite "
            f"(smallest eigenvalue {eigen_min.min():.3g})"
        )


def _vector(name: str, value: object, size: int) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"extrinsics.{name}: expected {size} finite numbers, got {value!r}")
    return array


@dataclass(frozen=True)
class Extrinsics:
    """Where the sensors sit on the body B (the IMU frame); from the vehicle's calibration.

    ``camera_position`` / ``camera_quaternion``: T_BC, the camera optical frame in B.
    ``depth_lever_arm``: the depth sensor's position in B. ``dvl_quaternion`` /
    ``dvl_lever_arm``: R_BD (D-vectors into B) and the DVL's position in B.
    """

    camera_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    camera_quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    depth_lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dvl_quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    dvl_lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for name in ("camera_position", "depth_lever_arm", "dvl_lever_arm"):
            object.__setattr__(self, name, _vector(name, getattr(self, name), 3))
        for name in ("camera_quaternion", "dvl_quaternion"):
            q = _vector(name, getattr(self, name), 4)
            if abs(np.linalg.norm(q) - 1.0) > 1e-3:
                raise ConfigError(f"extrinsics.{name}: expected a unit quaternion (w, x, y, z)")
            object.__setattr__(self, name, q / np.linalg.norm(q))
