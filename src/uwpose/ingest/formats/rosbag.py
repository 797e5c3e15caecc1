"""ROS bags: ROS 1 ``.bag``, ROS 2 sqlite3 and MCAP, read with rosbags (no ROS install).

One bag = one sequence, named after the bag (directory name, or file stem). SOURCE is
a bag (ROS 2 bag directory, .bag/.mcap/.db3 file), a directory of bags, or a recording
directory holding ``bags/``. Each bag is read in a single pass over the configured
topics: image bytes go straight to the staging directory (compressed images are not
re-encoded; raw images of any encoding and compressed Bayer mosaics become 8-bit PNG,
uwpose.rosbag_io), CameraInfo gives intrinsics and the baseline, and the pose comes from a
PoseStamped / PoseWithCovarianceStamped / TransformStamped / Odometry topic or a /tf
chain. Stamps are header stamps, never the bag's receive time. The vehicle sensors
named in ``topics.imu`` / ``depth`` / ``dvl`` are collected in the same pass, and their
extrinsics looked up in /tf_static from the IMU's frame_id (the body frame).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from uwpose.errors import ConfigError, RecordingError
from uwpose.geometry import Pose
from uwpose.ingest.calib import (
    camera_from_info,
    pose_from_config,
    same_calibration,
    stereo_from_infos,
)
from uwpose.ingest.config import plain
from uwpose.ingest.formats.common import select_sequences
from uwpose.ingest.model import (
    Calibration,
    Frames,
    PoseTrack,
    RawSequence,
    Recording,
    SensorStream,
    check_increasing,
    format_stamp,
)
from uwpose.ingest.sink import ImageSink
from uwpose.ingest.tf import TfBuffer
from uwpose.rosbag_io import (
    BAG_FILES,
    IMAGE_TYPES,
    header_stamp,
    messages,
    needs_decoding,
    open_bag,
    pixels_from_image,
    sensor_row,
)

NAME = "rosbag"
DESCRIPTION = "ROS 1 .bag, ROS 2 sqlite3 and MCAP bags"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/TransformStamped",
    "nav_msgs/msg/Odometry",
    TF_TYPE,
)
TF_STATIC = "/tf_static"
SENSOR_TYPES = {
    "imu": ("sensor_msgs/msg/Imu",),
    "depth": ("sensor_msgs/msg/FluidPressure",),
    "dvl": ("geometry_msgs/msg/TwistWithCovarianceStamped", "geometry_msgs/msg/TwistStamped"),
}
# The extrinsic of each sensor kind (conf/ingest sensors.*) and the frame it places.
EXTRINSIC_KEYS = {"depth": "T_body_depth", "dvl": "T_body_dvl"}


# --- discovery ------------------------------------------------------------------------


def _is_ros2_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def find_bags(source: Path) -> list[tuple[str, Path]]:
    """(sequence name, bag path) for every bag SOURCE designates, sorted by name."""
    if source.is_file():
        return [(source.stem, source)] if source.suffix in BAG_FILES else []
    if _is_ros2_dir(source):
        return [(source.name, source)]
    folder = source / "bags" if (source / "bags").is_dir() else source
    if not folder.is_dir():
        return []
    bags = [(p.name, p) for p in folder.iterdir() if _is_ros2_dir(p)]
    bags += [(p.stem, p) for p in folder.iterdir() if p.is_file() and p.suffix in BAG_FILES]
    return sorted(bags)


def detect(source: Path, cfg: DictConfig) -> bool:
    return bool(find_bags(source))


# --- reading: bags are opened and read through uwpose.rosbag_io (shared with predict) ---


class _Images:
    """Collects one image topic: writes each image and keeps its stamp and path."""

    def __init__(self, sink: ImageSink, camera: str, sequence: str, stem: str, where: str) -> None:
        self.sink, self.camera, self.sequence = sink, camera, sequence
        self.stem, self.where = stem, where
        self.stamps: list[int] = []
        self.paths: list[str] = []
        self.frame_id = ""

    def __call__(self, msg: Any) -> None:
        stamp = header_stamp(msg)
        where = f"{self.where}, stamp {format_stamp(stamp)}"
        name = f"{self.stem}{len(self.paths):06d}"
        if not needs_decoding(msg):  # JPEG / PNG bytes kept as they are
            rel = self.sink.write_encoded(self.camera, self.sequence, name, msg.data, where)
        else:
            pixels = pixels_from_image(msg, where)
            rel = self.sink.write_pixels(self.camera, self.sequence, name, pixels, where)
        if not self.paths:
            self.frame_id = msg.header.frame_id.lstrip("/")
        self.stamps.append(stamp)
        self.paths.append(rel)

    def frames(self) -> Frames:
        if not self.paths:
            raise RecordingError(f"{self.where}: no image messages")
        stamps = np.asarray(self.stamps, dtype=np.int64)
        check_increasing(stamps, self.where)
        return Frames(stamps, self.paths, self.frame_id)


class _Poses:
    """Collects a pose topic of any supported type (ROS quaternions are x, y, z, w)."""

    def __init__(self, msgtype: str, where: str) -> None:
        self.msgtype, self.where = msgtype, where
        self.stamps: list[int] = []
        self.rows: list[tuple[float, ...]] = []
        self.frame_id = ""
        self.child = ""

    def __call__(self, msg: Any) -> None:
        if self.msgtype.endswith("TransformStamped"):
            p, q = msg.transform.translation, msg.transform.rotation
        elif self.msgtype.endswith("PoseStamped"):
            p, q = msg.pose.position, msg.pose.orientation
        else:  # PoseWithCovarianceStamped, Odometry
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
        if not self.stamps:
            self.frame_id = msg.header.frame_id.lstrip("/")
            self.child = getattr(msg, "child_frame_id", "").lstrip("/")
        self.stamps.append(header_stamp(msg))
        self.rows.append((p.x, p.y, p.z, q.w, q.x, q.y, q.z))

    def track(self) -> PoseTrack:
        if not self.rows:
            raise RecordingError(f"{self.where}: no pose messages")
        data = np.asarray(self.rows, dtype=np.float64)
        return PoseTrack.build(
            self.stamps, data[:, :3], data[:, 3:], self.where, self.frame_id, self.child
        )


class _Sensor:
    """Collects one sensor topic: header stamp and the values of SENSOR_FIELDS[kind]."""

    def __init__(self, kind: str, msgtype: str, where: str) -> None:
        self.kind, self.msgtype, self.where = kind, msgtype, where
        self.stamps: list[int] = []
        self.rows: list[tuple[float, ...]] = []
        self.frame_id = ""

    def __call__(self, msg: Any) -> None:
        if not self.stamps:
            self.frame_id = msg.header.frame_id.lstrip("/")
        self.stamps.append(header_stamp(msg))
        self.rows.append(sensor_row(self.kind, self.msgtype, msg))

    def stream(self) -> SensorStream:
        width = 6 if self.kind == "imu" else 1 if self.kind == "depth" else 3
        stream = SensorStream(
            self.kind,
            np.asarray(self.stamps, dtype=np.int64),
            np.asarray(self.rows, dtype=np.float64).reshape(-1, width),
            self.where,
            self.frame_id,
        )
        stream.check()
        return stream


class _First:
    """Keeps the first message of a topic (CameraInfo)."""

    def __init__(self) -> None:
        self.msg: Any = None

    def __call__(self, msg: Any) -> None:
        if self.msg is None:
            self.msg = msg


def _topic_list(topics: dict[str, Any]) -> str:
    return ", ".join(f"{t} ({i.msgtype}, {i.msgcount} msgs)" for t, i in sorted(topics.items()))


def _check_topic(path: Path, topics: dict, key: str, topic: str, types: tuple[str, ...]) -> None:
    if topic not in topics:
        raise RecordingError(
            f"{path}: topic {topic!r} (config topics.{key}) not in the bag; topics present: "
            f"{_topic_list(topics) or 'none'}"
        )
    if topics[topic].msgtype not in types:
        raise RecordingError(
            f"{path}: topic {topic!r} (config topics.{key}) is {topics[topic].msgtype}, "
            f"expected one of {list(types)}"
        )


def _wanted(cfg: DictConfig) -> dict[str, tuple[str, tuple[str, ...]]]:
    t = cfg.topics
    if not t.left_image or not t.pose:
        raise ConfigError("config topics.left_image and topics.pose must name bag topics")
    wanted = {"left_image": (t.left_image, IMAGE_TYPES), "pose": (t.pose, POSE_TYPES)}
    for key, types in (
        ("right_image", IMAGE_TYPES),
        ("left_info", (INFO_TYPE,)),
        ("right_info", (INFO_TYPE,)),
        *SENSOR_TYPES.items(),
    ):
        if t[key]:
            wanted[key] = (t[key], types)
    return wanted


class _BagRead:
    """The collectors of one bag, filled in one pass."""

    def __init__(
        self, name: str, path: Path, cfg: DictConfig, sink: ImageSink, topics: dict
    ) -> None:
        wanted = _wanted(cfg)
        for key, (topic, types) in wanted.items():
            _check_topic(path, topics, key, topic, types)
        self.tf = TfBuffer()
        where = f"{path}: topic "
        self.left = _Images(sink, "left", name, f"{name}_", where + wanted["left_image"][0])
        self.right = None
        if "right_image" in wanted:
            self.right = _Images(sink, "right", name, f"{name}_r", where + wanted["right_image"][0])
        pose_topic = wanted["pose"][0]
        self.pose_type = topics[pose_topic].msgtype
        self.poses = _Poses(self.pose_type, where + pose_topic)
        self.infos = {k: _First() for k in ("left_info", "right_info") if k in wanted}
        self.handlers: dict[str, Callable[[Any], None]] = {wanted["left_image"][0]: self.left}
        if self.right is not None:
            self.handlers[wanted["right_image"][0]] = self.right
        for key, collector in self.infos.items():
            self.handlers[wanted[key][0]] = collector
        if self.pose_type == TF_TYPE:
            self.handlers[pose_topic] = lambda m: self.tf.add(m, static=False)
        else:
            self.handlers[pose_topic] = self.poses
        self.sensors = {
            kind: _Sensor(kind, topics[wanted[kind][0]].msgtype, where + wanted[kind][0])
            for kind in SENSOR_TYPES
            if kind in wanted
        }
        for kind, collector in self.sensors.items():
            self.handlers[wanted[kind][0]] = collector
        if TF_STATIC in topics:
            self.handlers[TF_STATIC] = lambda m: self.tf.add(m, static=True)

    def sensor_extrinsics(self, streams: dict[str, SensorStream], camera: str, path: Path):
        """The /tf_static poses of the camera, pressure sensor and DVL in the IMU's frame,
        where the bag has them (the config may give what it lacks)."""
        if "imu" not in streams or not streams["imu"].frame_id:
            return {}
        body = streams["imu"].frame_id
        frames = {"T_body_camera": camera}
        frames.update(
            {EXTRINSIC_KEYS[k]: streams[k].frame_id for k in EXTRINSIC_KEYS if k in streams}
        )
        found = {}
        for key, frame in frames.items():
            if frame:
                try:
                    found[key] = self.tf.static_pose(body, frame, f"{path}: /tf_static")
                except RecordingError:
                    continue  # not in the bag: from the config, or an error naming the key
        return found


def _pose_track(read: _BagRead, cfg: DictConfig, path: Path) -> PoseTrack:
    if read.pose_type != TF_TYPE:
        return read.poses.track()
    parent, child = cfg.pose.tf_parent, cfg.pose.tf_child
    if not parent or not child:
        raise RecordingError(
            f"{path}: pose topic {cfg.topics.pose!r} is a tf2_msgs/TFMessage; set pose.tf_parent "
            f"(world frame) and pose.tf_child (camera or body frame); frames: {read.tf.frames()}"
        )
    return read.tf.track(parent, child, f"{path}: tf")


def _body_camera(
    read: _BagRead, track: PoseTrack, cfg: DictConfig, camera_frame: str, path: Path
) -> Pose | None:
    """Camera in body frame: from config, else the static tf chain body -> image frame."""
    if cfg.pose.of == "camera":
        return None
    if cfg.pose.of != "body":
        raise ConfigError(f"pose.of: expected camera or body, got {cfg.pose.of!r}")
    configured = pose_from_config(plain(cfg.pose.T_body_camera), "pose.T_body_camera")
    if configured is not None:
        return configured
    body = track.child_frame_id or cfg.pose.tf_child
    if not body or not camera_frame:
        raise RecordingError(
            f"{path}: pose.of is body but the body frame or the image frame_id is unknown; "
            "set pose.T_body_camera"
        )
    return read.tf.static_pose(body, camera_frame, f"{path}: camera-to-body extrinsic")


def read_bag(name: str, path: Path, cfg: DictConfig, sink: ImageSink) -> tuple[RawSequence, dict]:
    with open_bag(path) as reader:
        read = _BagRead(name, path, cfg, sink, reader.topics)
        connections = [c for c in reader.connections if c.topic in read.handlers]
        handlers = read.handlers
        images = [t for t, handler in handlers.items() if isinstance(handler, _Images)]
        sink.expect(name, sum(reader.topics[t].msgcount for t in images))  # the bar's total
        for conn, msg in messages(reader, connections, path):
            handlers[conn.topic](msg)
    left = read.left.frames()
    track = _pose_track(read, cfg, path)
    sequence = RawSequence(
        name=name,
        source=str(path),
        left=left,
        right=read.right.frames() if read.right else None,
        poses=track,
        pose_source=f"{path}: topic {cfg.topics.pose}",
        body_camera=_body_camera(read, track, cfg, left.frame_id, path),
    )
    sequence.sensors = {kind: c.stream() for kind, c in read.sensors.items()}
    sequence.sensor_extrinsics = read.sensor_extrinsics(sequence.sensors, left.frame_id, path)
    infos = {k.split("_")[0]: c.msg for k, c in read.infos.items()}
    for side, msg in infos.items():
        if msg is None:
            raise RecordingError(
                f"{path}: topic {cfg.topics[side + '_info']!r} holds no CameraInfo"
            )
    return sequence, infos


def _calibration(infos: dict, path: Path) -> Calibration:
    cameras = {side: camera_from_info(msg) for side, msg in infos.items()}
    t_lr = None
    if "left" in infos and "right" in infos:
        t_lr = stereo_from_infos(infos["left"], infos["right"], str(path))
    return Calibration(cameras=cameras, T_lr=t_lr, source=f"{path}: CameraInfo")


def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording:
    bags = select_sequences(find_bags(source), cfg.sequences, source)
    sequences, calibration = [], None
    for name, path in bags:
        sequence, infos = read_bag(name, path, cfg, sink)
        sequences.append(sequence)
        calib = _calibration(infos, path)
        if calibration is None:
            calibration = calib
        elif not (cfg.calibration or cfg.cameras) and not same_calibration(calibration, calib):
            raise RecordingError(
                f"{path}: CameraInfo differs from that of {bags[0][1]}; one dataset has one "
                "calibration: ingest the bags separately or set 'calibration' / 'cameras'"
            )
    world = sequences[0].poses.frame_id if sequences[0].poses is not None else ""
    return Recording(
        sequences=sequences,
        calibration=calibration or Calibration(),
        world_frame=world,
        provenance={"topics": plain(cfg.topics), "bags": [str(p) for _, p in bags]},
    )
