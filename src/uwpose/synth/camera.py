"""Pinhole intrinsics, the rectified stereo rig and camera orientations.

Pixel centres lie at integer coordinates (OpenCV); the principal point is the image
centre, ``((W - 1) / 2, (H - 1) / 2)``; there is no distortion (a rectified rig).
Camera frame = optical frame: x right, y down, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from uwpose.geometry import Pose, quat_from_rotation

# Columns: the optical axes (x right, y down, z forward) in a body frame x forward,
# y left, z up (ROS REP 103).
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> Intrinsics:
        f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        return cls(width, height, float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def ray_directions(self) -> np.ndarray:
        """Unit ray directions through the pixel centres, camera frame, (H, W, 3) float32."""
        u, v = np.meshgrid(
            np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64)
        )
        d = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1)
        return (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of camera-frame points (N, 3) in front of the camera."""
        p = np.atleast_2d(points_cam)
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], -1
        )


@dataclass(frozen=True)
class StereoRig:
    """Rectified horizontal stereo pair: the right camera at (+baseline, 0, 0) in the left frame."""

    intrinsics: Intrinsics
    baseline: float

    @property
    def T_lr(self) -> Pose:
        return Pose(np.array([self.baseline, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))

    def right_pose(self, pose_wl: Pose) -> Pose:
        return pose_wl * self.T_lr

    def projection_matrix(self, right: bool) -> np.ndarray:
        """ROS CameraInfo P (3x4): the right camera's P[0, 3] = -fx * baseline."""
        k = self.intrinsics
        tx = -k.fx * self.baseline if right else 0.0
        return np.array([[k.fx, 0.0, k.cx, tx], [0.0, k.fy, k.cy, 0.0], [0.0, 0.0, 1.0, 0.0]])


def camera_rotation(yaw_deg: np.ndarray, pitch_deg: np.ndarray, roll_deg: np.ndarray) -> Rotation:
    """R_wc of an optical camera on a vehicle with heading ``yaw`` (about world z, 0 = +x),
    ``pitch`` (positive = looking down) and ``roll`` (positive = right side down)."""
    body = Rotation.from_euler(
        "ZYX", np.stack([yaw_deg, pitch_deg, roll_deg], axis=-1), degrees=True
    )
    return body * Rotation.from_matrix(R_BODY_OPTICAL)


def look_rotation(forward: np.ndarray, up: np.ndarray | None = None) -> Rotation:
    """R_wc of cameras looking along ``forward`` (N, 3) with image 'up' towards world +z."""
    f = np.atleast_2d(forward).astype(np.float64)
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    up_w = np.broadcast_to(np.array([0.0, 0.0, 1.0]) if up is None else up, f.shape)
    x = np.cross(f, up_w)  # camera x (right) = forward x up
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(f, x)  # camera y (down)
    return Rotation.from_matrix(np.stack([x, y, f], axis=-1))


def quaternions(rotation: Rotation) -> np.ndarray:
    """w-first, w >= 0 quaternions (uwpose convention)."""
    return quat_from_rotation(rotation).reshape(-1, 4)
