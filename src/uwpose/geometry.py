"""Poses, quaternions and SE(3) operations in the project's one convention.

Convention (docs/architecture.md, "Conventions"):
- a pose is camera-to-world, T_wc: ``position`` is the camera centre in the world
  frame (metres); ``quaternion`` rotates camera-frame vectors into the world frame;
- quaternions are Hamilton, scalar first (w, x, y, z), unit norm, stored with w >= 0;
- the camera frame is the optical frame (x right, y down, z forward).

scipy's ``Rotation`` does the rotation algebra; this module only fixes the
scalar-first order and the hemisphere at the boundary, where libraries disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

ArrayLike = np.ndarray | list | tuple


def _as_quat_array(q: ArrayLike) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion must have 4 components (w, x, y, z), got shape {q.shape}")
    return q


def canonical_quat(q: ArrayLike) -> np.ndarray:
    """Unit-normalise w-first quaternions and put them on the hemisphere w >= 0.

    Raises ValueError for a zero-norm or non-finite quaternion: those have no rotation.
    """
    q = _as_quat_array(q)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norm < 1e-12):
        raise ValueError("quaternion must be finite with non-zero norm")
    q = q / norm
    # Flip whole quaternions with w < 0; on w == 0 use the first non-zero component
    # so the choice is deterministic.
    sign = np.sign(q[..., :1])
    tie = sign == 0
    if np.any(tie):
        first_nonzero = np.take_along_axis(
            q, np.argmax(np.abs(q) > 1e-12, axis=-1)[..., None], axis=-1
        )
        sign = np.where(tie, np.sign(first_nonzero), sign)
    return q * sign


def quat_wxyz_to_xyzw(q: ArrayLike) -> np.ndarray:
    q = _as_quat_array(q)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quat_xyzw_to_wxyz(q: ArrayLike) -> np.ndarray:
    q = _as_quat_array(q)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def rotation_from_quat(q_wxyz: ArrayLike) -> Rotation:
    """scipy Rotation from w-first quaternion(s) (normalised by scipy)."""
    return Rotation.from_quat(_as_quat_array(q_wxyz), scalar_first=True)


def quat_from_rotation(rotation: Rotation) -> np.ndarray:
    """w-first quaternion(s) on the w >= 0 hemisphere."""
    return canonical_quat(rotation.as_quat(scalar_first=True))


def quat_from_matrix(matrix: ArrayLike) -> np.ndarray:
    return quat_from_rotation(Rotation.from_matrix(np.asarray(matrix, dtype=np.float64)))


def matrix_from_quat(q_wxyz: ArrayLike) -> np.ndarray:
    return rotation_from_quat(q_wxyz).as_matrix()


@dataclass(frozen=True)
class Pose:
    """A rigid transform T_ab (frame b expressed in frame a), e.g. T_wc camera-to-world.

    ``position`` is the origin of b in a; ``quaternion`` (w, x, y, z) rotates b-vectors
    into a. The quaternion is canonicalised (unit norm, w >= 0) on construction.
    """

    position: np.ndarray
    quaternion: np.ndarray

    def __post_init__(self) -> None:
        position = np.asarray(self.position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(position)):
            raise ValueError(f"position must be finite, got {position}")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "quaternion", canonical_quat(self.quaternion).reshape(4))

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Pose:
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"SE(3) matrix must be 4x4, got {m.shape}")
        return cls(m[:3, 3], quat_from_matrix(m[:3, :3]))

    @property
    def rotation(self) -> Rotation:
        return rotation_from_quat(self.quaternion)

    def as_matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation.as_matrix()
        m[:3, 3] = self.position
        return m

    def __mul__(self, other: Pose) -> Pose:
        """Composition T_ac = T_ab * T_bc."""
        rotation = self.rotation * other.rotation
        return Pose(
            self.position + self.rotation.apply(other.position), quat_from_rotation(rotation)
        )

    def inverse(self) -> Pose:
        inv = self.rotation.inv()
        return Pose(-inv.apply(self.position), quat_from_rotation(inv))

    def transform_points(self, points: ArrayLike) -> np.ndarray:
        """Map points (N, 3) given in frame b into frame a."""
        return self.rotation.apply(np.asarray(points, dtype=np.float64)) + self.position

    def as_vector(self) -> np.ndarray:
        """(px, py, pz, qw, qx, qy, qz)."""
        return np.concatenate([self.position, self.quaternion])


def compose_arrays(
    positions_ab: np.ndarray, quats_ab: np.ndarray, pose_bc: Pose
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised T_ac = T_ab * T_bc for N poses T_ab and one fixed T_bc."""
    rot_ab = rotation_from_quat(quats_ab)
    positions = np.asarray(positions_ab, dtype=np.float64) + rot_ab.apply(pose_bc.position)
    return positions, quat_from_rotation(rot_ab * pose_bc.rotation)


def position_error(p_true: ArrayLike, p_pred: ArrayLike) -> np.ndarray:
    """Euclidean distance between camera centres, in the units of the inputs (metres)."""
    p_true = np.asarray(p_true, dtype=np.float64)
    p_pred = np.asarray(p_pred, dtype=np.float64)
    if not (np.all(np.isfinite(p_true)) and np.all(np.isfinite(p_pred))):
        raise ValueError("position error of non-finite positions (NaN or inf in a pose)")
    return np.linalg.norm(p_true - p_pred, axis=-1)


def orientation_error_deg(q_true: ArrayLike, q_pred: ArrayLike) -> np.ndarray:
    """Angle of the relative rotation, 2 acos(clip(|<q_true, q_pred_unit>|, 0, 1)), degrees.

    Both quaternions are unit-normalised first; |.| makes q and -q equal; the clip keeps
    acos finite. Non-finite or zero quaternions raise instead of becoming NaN.
    """
    q_true = canonical_quat(q_true)
    q_pred = canonical_quat(q_pred)
    dot = np.abs(np.sum(q_true * q_pred, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def interpolate_poses(
    stamps: np.ndarray, positions: np.ndarray, quats: np.ndarray, query: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linear position and SLERP rotation at ``query`` times inside [stamps[0], stamps[-1]]."""
    stamps = np.asarray(stamps, dtype=np.float64)
    query = np.asarray(query, dtype=np.float64)
    if np.any(np.diff(stamps) <= 0):
        raise ValueError("pose timestamps must be strictly increasing to interpolate")
    if query.size and (query.min() < stamps[0] or query.max() > stamps[-1]):
        raise ValueError("interpolation query outside the pose time range")
    pos = np.stack([np.interp(query, stamps, positions[:, i]) for i in range(3)], axis=-1)
    slerp = Slerp(stamps, rotation_from_quat(quats))
    return pos, quat_from_rotation(slerp(query))


def euler_rpy_deg(q_wxyz: ArrayLike) -> np.ndarray:
    """Roll, pitch, yaw (extrinsic x-y-z, degrees) of w-first quaternions, for plots."""
    return rotation_from_quat(q_wxyz).as_euler("xyz", degrees=True)


def metre_equivalent_deg(beta: float, metres: float = 1.0) -> float:
    """The rotation angle (deg) whose quaternion distance, times beta, costs as much as
    ``metres`` of position error (metric loss): "1 cm costs as much as this many degrees".

    beta * 2 sin(theta / 4) = metres. Quaternions on one hemisphere are at most sqrt(2)
    apart (180 deg), so where metres / beta exceeds that, no rotation costs as much: 180.
    """
    if beta <= 0:
        return math.inf
    ratio = metres / (2.0 * beta)
    if ratio >= math.sqrt(0.5):
        return 180.0
    return math.degrees(4.0 * math.asin(ratio))
