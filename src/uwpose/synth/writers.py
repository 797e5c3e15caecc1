"""Raw recordings as a real vehicle writes them (docs/architecture.md, "Raw recordings").

- tank: one ROS 2 bag (MCAP storage) per pass under ``bags/<pass>/``, written with
  rosbags: JPEG left/right images with one shared stamp, CameraInfo for both cameras,
  and the tracker's *measured* PoseStamped at its own rate; ``ground_truth/<pass>.csv``
  holds the exact left-camera pose at every image stamp.
- simulator: one EuRoC/ASL folder per pass, ``<pass>/mav0/{cam0,cam1}`` (PNG, data.csv,
  sensor.yaml with T_BS) and ``state_groundtruth_estimate0/data.csv`` (body = left
  camera optical frame, exact poses at the image stamps).

Bag contents depend only on the messages: rosbags writes no wall-clock time (the
metadata's start and duration come from the message stamps), so the same seed gives
byte-identical bags.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from uwpose.synth.camera import StereoRig

TOPICS = {
    "left_image": "/stereo/left/image_raw/compressed",
    "right_image": "/stereo/right/image_raw/compressed",
    "left_info": "/stereo/left/camera_info",
    "right_info": "/stereo/right/camera_info",
    "pose": "/tracking/camera_pose",
}
MSGTYPES = {
    "left_image": "sensor_msgs/msg/CompressedImage",
    "right_image": "sensor_msgs/msg/CompressedImage",
    "left_info": "sensor_msgs/msg/CameraInfo",
    "right_info": "sensor_msgs/msg/CameraInfo",
    "pose": "geometry_msgs/msg/PoseStamped",
}
LEFT_FRAME = "left_camera_optical_frame"
RIGHT_FRAME = "right_camera_optical_frame"
GROUND_TRUTH_HEADER = "timestamp,px,py,pz,qw,qx,qy,qz"


def format_pose_rows(stamps_ns: np.ndarray, positions: np.ndarray, quats: np.ndarray) -> list[str]:
    """CSV rows: seconds (ns exact), position to 1e-9 m, quaternion to 1e-12."""
    rows = []
    for t, p, q in zip(stamps_ns.tolist(), positions.tolist(), quats.tolist(), strict=True):
        rows.append(
            f"{t // 1_000_000_000}.{t % 1_000_000_000:09d},"
            + ",".join(f"{x:.9f}" for x in p)
            + ","
            + ",".join(f"{x:.12f}" for x in q)
        )
    return rows


def write_ground_truth(
    path: Path, stamps_ns: np.ndarray, positions: np.ndarray, quats: np.ndarray
) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "\n".join([GROUND_TRUTH_HEADER, *format_pose_rows(stamps_ns, positions, quats)]) + "\n"
    )


class BagWriter:
    """One pass as a ROS 2 MCAP bag; messages go in stamp order across topics."""

    def __init__(self, path: Path, rig: StereoRig, world_frame: str = "tank") -> None:
        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.types = self.store.types
        self.rig = rig
        self.world_frame = world_frame  # frame_id of the tracker's poses
        self.writer = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns = {
            key: self.writer.add_connection(TOPICS[key], MSGTYPES[key], typestore=self.store)
            for key in TOPICS
        }
        self._pending: list[tuple[int, bytes]] = []  # pose messages not yet written

    def _header(self, stamp_ns: int, frame: str) -> Any:
        t = self.types
        stamp = t["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def _write(self, key: str, stamp_ns: int, msg: Any) -> None:
        self.writer.write(self.conns[key], stamp_ns, self.store.serialize_cdr(msg, MSGTYPES[key]))

    def camera_info(self, stamp_ns: int, right: bool) -> Any:
        t, k = self.types, self.rig.intrinsics
        roi = t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return t["sensor_msgs/msg/CameraInfo"](
            header=self._header(stamp_ns, RIGHT_FRAME if right else LEFT_FRAME),
            height=k.height,
            width=k.width,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=k.K.ravel(),
            r=np.eye(3).ravel(),
            p=self.rig.projection_matrix(right).ravel(),
            binning_x=0,
            binning_y=0,
            roi=roi,
        )

    def queue_poses(self, stamps_ns: np.ndarray, positions: np.ndarray, quats: np.ndarray) -> None:
        """Measured poses of the left camera optical frame in the tank frame (PoseStamped)."""
        t = self.types
        for stamp, p, q in zip(stamps_ns.tolist(), positions.tolist(), quats.tolist(), strict=True):
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                orientation=t["geometry_msgs/msg/Quaternion"](
                    x=q[1], y=q[2], z=q[3], w=q[0]
                ),  # ROS: x, y, z, w
            )
            msg = t["geometry_msgs/msg/PoseStamped"](
                header=self._header(stamp, self.world_frame), pose=pose
            )
            self._pending.append((stamp, self.store.serialize_cdr(msg, MSGTYPES["pose"])))
        self._pending.sort(key=lambda item: item[0])

    def _flush_poses(self, until_ns: int) -> None:
        while self._pending and self._pending[0][0] <= until_ns:
            stamp, data = self._pending.pop(0)
            self.writer.write(self.conns["pose"], stamp, data)

    def write_frame(self, stamp_ns: int, left_jpeg: bytes, right_jpeg: bytes) -> None:
        self._flush_poses(stamp_ns)
        image = self.types["sensor_msgs/msg/CompressedImage"]
        for key, frame, data in (
            ("left_image", LEFT_FRAME, left_jpeg),
            ("right_image", RIGHT_FRAME, right_jpeg),
        ):
            msg = image(
                header=self._header(stamp_ns, frame),
                format="jpeg",
                data=np.frombuffer(data, np.uint8),
            )
            self._write(key, stamp_ns, msg)
        self._write("left_info", stamp_ns, self.camera_info(stamp_ns, right=False))
        self._write("right_info", stamp_ns, self.camera_info(stamp_ns, right=True))

    def close(self) -> None:
        self._flush_poses(2**63 - 1)
        self.writer.close()


class EurocWriter:
    """One pass as an EuRoC/ASL folder: ``<pass>/mav0/cam0``, ``cam1``, ground truth."""

    def __init__(self, root: Path, rig: StereoRig, rate_hz: float) -> None:
        self.mav0 = root / "mav0"
        self.rig = rig
        self.rows: dict[str, list[str]] = {"cam0": [], "cam1": []}
        for cam, right in (("cam0", False), ("cam1", True)):
            (self.mav0 / cam / "data").mkdir(parents=True)
            (self.mav0 / cam / "sensor.yaml").write_text(self._sensor_yaml(cam, right, rate_hz))

    def _sensor_yaml(self, cam: str, right: bool, rate_hz: float) -> str:
        k = self.rig.intrinsics
        t_bs = self.rig.T_lr.as_matrix() if right else np.eye(4)  # body = left camera
        body = {
            "sensor_type": "camera",
            "comment": f"uwpose synthetic {'right' if right else 'left'} camera ({cam}), "
            "rectified pinhole",
            "T_BS": {"cols": 4, "rows": 4, "data": [float(x) for x in t_bs.ravel()]},
            "rate_hz": float(rate_hz),
            "resolution": [k.width, k.height],
            "camera_model": "pinhole",
            "intrinsics": [k.fx, k.fy, k.cx, k.cy],
            "distortion_model": "radial-tangential",
            "distortion_coefficients": [0.0, 0.0, 0.0, 0.0],
        }
        head = "# Sensor definitions (EuRoC/ASL). T_BS: sensor to body, row-major; body = cam0.\n"
        return head + yaml.safe_dump(body, sort_keys=False, default_flow_style=None)

    def write_frame(self, stamp_ns: int, left_png: bytes, right_png: bytes) -> None:
        for cam, data in (("cam0", left_png), ("cam1", right_png)):
            (self.mav0 / cam / "data" / f"{stamp_ns}.png").write_bytes(data)
            self.rows[cam].append(f"{stamp_ns},{stamp_ns}.png")

    def close(
        self,
        stamps_ns: np.ndarray,
        positions: np.ndarray,
        quats: np.ndarray,
        velocities: np.ndarray,
    ) -> None:
        for cam, rows in self.rows.items():
            (self.mav0 / cam / "data.csv").write_text(
                "\n".join(["#timestamp [ns],filename", *rows]) + "\n"
            )
        header = ", ".join(
            ["#timestamp", "p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]"]
            + [f"q_RS_{c} []" for c in "wxyz"]
            + [f"v_RS_R_{c} [m s^-1]" for c in "xyz"]
            + [f"b_w_RS_S_{c} [rad s^-1]" for c in "xyz"]
            + [f"b_a_RS_S_{c} [m s^-2]" for c in "xyz"]
        )
        rows = []
        for t, p, q, v in zip(
            stamps_ns.tolist(), positions.tolist(), quats.tolist(), velocities.tolist(), strict=True
        ):
            values = (
                [f"{x:.9f}" for x in p]
                + [f"{x:.12f}" for x in q]
                + [f"{x:.9f}" for x in v]
                + ["0"] * 6
            )
            rows.append(",".join([str(t), *values]))
        gt = self.mav0 / "state_groundtruth_estimate0"
        gt.mkdir(parents=True)
        (gt / "data.csv").write_text("\n".join([header, *rows]) + "\n")


def ingest_config(
    fmt: str, world_frame: str, world_description: str, passes: list[str]
) -> dict[str, Any]:
    """The recording's ingest.yaml, in the keys of conf/ingest/default.yaml."""
    config: dict[str, Any] = {
        "format": fmt,
        "world_frame": {"name": world_frame, "description": world_description},
        "sequences": passes,
        "splits": {"method": "names", "names": {p: [p] for p in passes}},
        "stereo": {"pairing": "exact", "require": True},
    }
    if fmt == "rosbag":
        config["topics"] = dict(TOPICS)
        config["pose"] = {"of": "camera"}  # measured pose of the left camera optical frame
        # The tracker runs at 30 Hz on its own clock: interpolate between its samples.
        config["sync"] = {
            "method": "interpolate",
            "tolerance": 0.02,
            "max_gap": None,
            "time_offset": 0.0,
        }
    else:
        config["euroc"] = {"left": "cam0", "right": "cam1", "pose": "state_groundtruth_estimate0"}
        config["pose"] = {"of": "camera"}  # body = left camera optical frame (cam0 T_BS = I)
        config["sync"] = {
            "method": "nearest",
            "tolerance": 0.001,
            "time_offset": 0.0,
        }  # exact stamps
    return config


def write_ingest_yaml(path: Path, config: dict[str, Any]) -> None:
    head = (
        "# How `uwpose ingest` reads this recording (keys of conf/ingest/default.yaml).\n"
        "# Written by `uwpose generate`; splits follow the pass names.\n"
    )
    path.write_text(head + yaml.safe_dump(config, sort_keys=False))
