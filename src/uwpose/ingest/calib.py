"""Camera intrinsics and the stereo extrinsic T_lr from CameraInfo and Kalibr files.

Camera entries of metadata.json: ``{width, height, K (3x3), distortion, distortion_model}``.
T_lr is the pose of the right camera in the left camera's frame (docs/architecture.md).
Kalibr's ``T_cn_cnm1`` of cam1 maps cam0 coordinates into cam1 coordinates, i.e. it
is T_rl, the inverse of T_lr.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from uwpose.errors import ConfigError, RecordingError
from uwpose.geometry import Pose, quat_from_matrix
from uwpose.ingest.model import Calibration


def camera_entry(
    width: int, height: int, K: Any, distortion: Any, model: str = "plumb_bob"
) -> dict[str, Any]:
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    return {
        "width": int(width),
        "height": int(height),
        "K": K.tolist(),
        "distortion": [float(v) for v in distortion],
        "distortion_model": str(model),
    }


def _field(msg: Any, name: str) -> Any:
    """ROS 2 CameraInfo fields are lower case (k, d, r, p), ROS 1 upper case."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())


def camera_from_info(msg: Any) -> dict[str, Any]:
    return camera_entry(
        msg.width,
        msg.height,
        _field(msg, "k"),
        _field(msg, "d"),
        msg.distortion_model or "plumb_bob",
    )


def stereo_from_infos(left: Any, right: Any, where: str) -> Pose:
    """T_lr from the right projection matrix P = [fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0].

    Tx = -fx' b, so the right camera sits at (b, 0, 0) in the rectified left frame; the
    rectification rotations R map each raw camera frame into its rectified one, hence
    T_lr = R_l^T * (b, 0, 0) * R_r, which is (+b, 0, 0) for already rectified images.
    """
    P = np.asarray(_field(right, "p"), dtype=np.float64).reshape(3, 4)
    if abs(P[0, 0]) < 1e-12:
        raise RecordingError(
            f"{where}: right CameraInfo p[0] (fx) is zero; cannot derive the baseline"
        )
    baseline = np.array([-P[0, 3] / P[0, 0], -P[1, 3] / P[1, 1] if P[1, 1] else 0.0, 0.0])
    R_l = _rect(left)
    R_r = _rect(right)
    rect_left = Pose(np.zeros(3), quat_from_matrix(R_l.T))
    rect_right = Pose(np.zeros(3), quat_from_matrix(R_r))
    return rect_left * Pose(baseline, [1.0, 0.0, 0.0, 0.0]) * rect_right


def _rect(msg: Any) -> np.ndarray:
    R = np.asarray(_field(msg, "r"), dtype=np.float64).reshape(3, 3)
    # Unset R (all zeros, as some drivers publish) means no rectification.
    return np.eye(3) if not np.any(R) else R


def pose_dict(pose: Pose | None) -> dict[str, list[float]] | None:
    if pose is None:
        return None
    return {"position": pose.position.tolist(), "quaternion": pose.quaternion.tolist()}


def pose_from_config(value: Any, key: str) -> Pose | None:
    """A {position: [3], quaternion: [w, x, y, z]} config entry, or a 4x4 matrix."""
    if value is None:
        return None
    try:
        if hasattr(value, "keys"):
            return Pose(list(value["position"]), list(value["quaternion"]))
        return Pose.from_matrix(np.asarray(list(value), dtype=np.float64).reshape(4, 4))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(
            f"{key}: expected {{position: [x, y, z], quaternion: [w, x, y, z]}} or a 4x4 "
            f"matrix, got {value!r} ({exc})"
        ) from None


def same_calibration(a: Calibration, b: Calibration) -> bool:
    """Same image sizes, K and T_lr (to 1e-9): one dataset holds one calibration."""

    def close(x: Any, y: Any) -> bool:
        return np.allclose(np.asarray(x, dtype=float), np.asarray(y, dtype=float), atol=1e-9)

    for side in a.cameras.keys() | b.cameras.keys():
        ca, cb = a.cameras.get(side), b.cameras.get(side)
        if ca is None or cb is None or (ca["width"], ca["height"]) != (cb["width"], cb["height"]):
            return False
        if not close(ca["K"], cb["K"]):
            return False
    if (a.T_lr is None) != (b.T_lr is None):
        return False
    return a.T_lr is None or close(a.T_lr.as_vector(), b.T_lr.as_vector())  # type: ignore[union-attr]


def _kalibr_camera(entry: dict[str, Any], where: str) -> dict[str, Any]:
    try:
        fu, fv, cu, cv = (float(v) for v in entry["intrinsics"])
        width, height = (int(v) for v in entry["resolution"])
        distortion = entry.get("distortion_coeffs", [])
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(
            f"{where}: expected intrinsics [fu, fv, cu, cv] and resolution [w, h] ({exc})"
        ) from None
    model = {"radtan": "plumb_bob", "equidistant": "equidistant"}.get(
        entry.get("distortion_model", "radtan"), entry.get("distortion_model", "")
    )
    return camera_entry(width, height, [[fu, 0, cu], [0, fv, cv], [0, 0, 1]], distortion, model)


def read_camchain(path: Path) -> Calibration:
    """Kalibr camchain YAML: cam0 = left, cam1 = right; T_lr = inverse(cam1 T_cn_cnm1)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(
            f"{path}: Kalibr camchain file not found (config key 'calibration')"
        ) from None
    if not isinstance(data, dict) or "cam0" not in data:
        raise RecordingError(f"{path}: expected a Kalibr camchain with a 'cam0' entry")
    cameras = {"left": _kalibr_camera(data["cam0"], f"{path}, field 'cam0'")}
    t_lr = None
    if "cam1" in data:
        cameras["right"] = _kalibr_camera(data["cam1"], f"{path}, field 'cam1'")
        try:
            t_rl = np.asarray(data["cam1"]["T_cn_cnm1"], dtype=np.float64).reshape(4, 4)
        except (KeyError, ValueError) as exc:
            raise RecordingError(
                f"{path}, field 'cam1.T_cn_cnm1': expected a 4x4 matrix ({exc})"
            ) from None
        t_lr = Pose.from_matrix(t_rl).inverse()
    return Calibration(cameras=cameras, T_lr=t_lr, source=str(path))


def write_camchain(path: Path, cameras: dict[str, Any], t_lr: Pose | None) -> None:
    """Write cameras and T_lr as a Kalibr camchain (cam1 T_cn_cnm1 = T_lr^-1)."""
    out: dict[str, Any] = {}
    for index, name in enumerate(("left", "right")):
        if name not in cameras:
            continue
        cam = cameras[name]
        K = np.asarray(cam["K"], dtype=np.float64)
        entry = {
            "camera_model": "pinhole",
            "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
            "distortion_model": "radtan",
            "distortion_coeffs": list(cam["distortion"]),
            "resolution": [cam["width"], cam["height"]],
        }
        if index == 1 and t_lr is not None:
            entry["T_cn_cnm1"] = t_lr.inverse().as_matrix().tolist()
        out[f"cam{index}"] = entry
    Path(path).write_text(yaml.safe_dump(out, sort_keys=False), encoding="utf-8")


def read_kalibr_imucam(path: Path) -> Pose:
    """T_BC, the left camera in the IMU (body) frame, from a Kalibr camchain-imucam YAML:
    cam0 ``T_cam_imu`` maps IMU coordinates into camera coordinates, so T_BC is its inverse."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(
            f"{path}: Kalibr file not found (config key 'sensors.kalibr')"
        ) from None
    try:
        t_cam_imu = np.asarray(data["cam0"]["T_cam_imu"], dtype=np.float64).reshape(4, 4)
        return Pose.from_matrix(t_cam_imu).inverse()
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(
            f"{path}, field 'cam0.T_cam_imu': expected a 4x4 matrix (IMU to camera) ({exc})"
        ) from None
