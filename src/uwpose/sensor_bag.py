"""A bag's vehicle sensors as fusion streams, for ``uwpose predict --fuse`` (a contract
module on the runtime install: rosbags, numpy and scipy only).

Reads the IMU (``sensor_msgs/msg/Imu``), the pressure sensor
(``sensor_msgs/msg/FluidPressure``, converted to the world height of the sensor) and the
DVL (``geometry_msgs/msg/TwistWithCovarianceStamped`` or ``TwistStamped``, in its own
frame) of a ROS 1 or ROS 2 bag on their header stamps, and the extrinsics from
/tf_static: the camera (the image topic's ``frame_id``), the pressure sensor and the DVL
in the IMU's ``frame_id`` (the body frame), through any chain of static transforms.
conf/fuse/bag.yaml names the topics (null: the bag's only topic of that type), the
pressure conversion and extrinsics that override /tf_static; it is read strictly, with
``KEY=VALUE`` overrides. The same conventions as the dataset's sensor tables
(docs/sensors.md): a dropout is a missing message, a NaN an error.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from uwpose.config import config_dir
from uwpose.errors import ConfigError, RecordingError
from uwpose.fusion import DepthStream, DvlStream, Extrinsics, FusionSettings, ImuStream
from uwpose.geometry import Pose
from uwpose.rosbag_io import header_stamp, messages, open_bag, sensor_row

FILE = "fuse/bag.yaml"  # under the config directory
TYPES = {
    "imu": ("sensor_msgs/msg/Imu",),
    "depth": ("sensor_msgs/msg/FluidPressure",),
    "dvl": ("geometry_msgs/msg/TwistWithCovarianceStamped", "geometry_msgs/msg/TwistStamped"),
}
TF_STATIC = "/tf_static"
EXTRINSIC_KEYS = {"camera": "T_body_camera", "depth": "T_body_depth", "dvl": "T_body_dvl"}
PRESSURE_KEYS = ("water_density", "surface_pressure", "surface_z", "gravity")


@dataclass(frozen=True)
class BagSensorSettings:
    topics: dict[str, str | None]  # kind -> topic, None: the only topic of the type
    pressure: dict[str, float]  # PRESSURE_KEYS
    extrinsics: dict[str, Pose | None]  # EXTRINSIC_KEYS values -> pose in the body frame


def _pose(value: Any, key: str) -> Pose | None:
    if value is None:
        return None
    try:
        return Pose(np.asarray(value["position"], float), np.asarray(value["quaternion"], float))
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f"{FILE}: {key}: expected {{position: [x, y, z], quaternion: "
                          f"[w, x, y, z]}} or null, got {value!r}") from None  # fmt: skip


def _check_keys(values: Any, known: Sequence[str], where: str) -> dict[str, Any]:
    if not isinstance(values, dict):
        raise ConfigError(f"{FILE}: {where}: expected a mapping, got {values!r}")
    unknown = sorted(set(values) - set(known))
    missing = sorted(set(known) - set(values))
    if unknown or missing:
        key = unknown[0] if unknown else missing[0]
        what = "unknown key" if unknown else "missing"
        raise ConfigError(f"{FILE}: {where}.{key}: {what} (keys: {', '.join(known)})")
    return values


def load_settings(overrides: Sequence[str] = (), path: Path | None = None) -> BagSensorSettings:
    """conf/fuse/bag.yaml (or ``path``) with ``KEY=VALUE`` overrides (values read as YAML)."""
    path = path or config_dir() / FILE
    try:
        tree = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the bag sensor settings: {exc}") from None
    for item in overrides:
        key, sep, text = item.partition("=")
        parent, _, last = key.strip().rpartition(".")
        node = tree.get(parent) if isinstance(tree, dict) else None
        if not sep or not isinstance(node, dict) or last not in node:
            raise ConfigError(f"--sensor-set {item}: expected KEY=VALUE with KEY one of "
                              f"conf/{FILE}'s, e.g. pressure.surface_z=0.92")  # fmt: skip
        node[last] = yaml.safe_load(text)
    _check_keys(tree, ("topics", "pressure", "extrinsics"), "top")
    topics = _check_keys(tree["topics"], tuple(TYPES), "topics")
    for kind, topic in topics.items():
        if topic is not None and not isinstance(topic, str):
            raise ConfigError(f"{FILE}: topics.{kind}: expected a topic name or null")
    pressure = _check_keys(tree["pressure"], PRESSURE_KEYS, "pressure")
    for key, value in pressure.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{FILE}: pressure.{key}: expected a number, got {value!r}")
    if pressure["water_density"] <= 0 or pressure["gravity"] <= 0:
        raise ConfigError(f"{FILE}: pressure: water_density and gravity must be > 0")
    extrinsics = _check_keys(tree["extrinsics"], tuple(EXTRINSIC_KEYS.values()), "extrinsics")
    return BagSensorSettings(
        dict(topics),
        {k: float(v) for k, v in pressure.items()},
        {k: _pose(v, f"extrinsics.{k}") for k, v in extrinsics.items()},
    )


def _topic(path: Path, topics: dict[str, Any], kind: str, wanted: str | None) -> str | None:
    """The topic of ``kind``: the one named (it must exist and have the type) or the bag's
    only one of the type; None for an optional sensor the bag does not have."""
    found = sorted(t for t, info in topics.items() if info.msgtype in TYPES[kind])
    if wanted is not None:
        if wanted not in found:
            types, have = " or ".join(TYPES[kind]), ", ".join(found) or "none"
            raise RecordingError(
                f"{path}: topics.{kind} {wanted!r}: no such {types} topic (has: {have})"
            )
        return wanted
    if len(found) > 1:
        raise RecordingError(f"{path}: several {kind} topics ({', '.join(found)}); name one "
                             f"with --sensor-set topics.{kind}=TOPIC")  # fmt: skip
    if not found and kind == "imu":
        raise RecordingError(f"{path}: no sensor_msgs/msg/Imu topic: --fuse propagates with "
                             "the IMU")  # fmt: skip
    return found[0] if found else None


def check_bag(path: Path, settings: BagSensorSettings) -> dict[str, str]:
    """The sensor topics of the bag (kind -> topic), checked before any work."""
    with open_bag(path) as reader:
        named = {k: _topic(path, reader.topics, k, settings.topics[k]) for k in TYPES}
    return {k: v for k, v in named.items() if v is not None}


class _Collector:
    def __init__(self, kind: str, msgtype: str) -> None:
        self.kind, self.msgtype = kind, msgtype
        self.stamps: list[int] = []
        self.rows: list[tuple[float, ...]] = []
        self.frame_id = ""

    def add(self, msg: Any) -> None:
        if not self.stamps:
            self.frame_id = msg.header.frame_id.lstrip("/")
        self.stamps.append(header_stamp(msg))
        self.rows.append(sensor_row(self.kind, self.msgtype, msg))


class _StaticTf:
    """The static transforms of /tf_static as a graph; a pose of one frame in another
    through any chain of them (edges walked both ways)."""

    def __init__(self) -> None:
        self.edges: dict[str, dict[str, Pose]] = {}

    def add(self, msg: Any) -> None:
        for tf in msg.transforms:
            t, r = tf.transform.translation, tf.transform.rotation
            pose = Pose(np.array([t.x, t.y, t.z]), np.array([r.w, r.x, r.y, r.z]))
            parent, child = tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/")
            self.edges.setdefault(parent, {})[child] = pose
            self.edges.setdefault(child, {})[parent] = pose.inverse()

    def pose(self, parent: str, child: str) -> Pose | None:
        """T_parent_child, or None when no chain joins them."""
        seen, queue = {parent: Pose.identity()}, deque([parent])
        while queue:
            frame = queue.popleft()
            if frame == child:
                return seen[frame]
            for nxt, edge in self.edges.get(frame, {}).items():
                if nxt not in seen:
                    seen[nxt] = seen[frame] * edge
                    queue.append(nxt)
        return None


@dataclass(frozen=True)
class BagSensors:
    imu: ImuStream
    depth: DepthStream | None
    dvl: DvlStream | None
    extrinsics: Extrinsics
    t0_ns: int  # the first IMU stamp: the streams are in seconds since it
    topics: dict[str, str]


def _extrinsic(
    path: Path, settings: BagSensorSettings, tf: _StaticTf, key: str, body: str, frame: str
) -> Pose:
    given = settings.extrinsics[key]
    if given is not None:
        return given
    found = tf.pose(body, frame) if body and frame else None
    if found is None:
        raise RecordingError(f"{path}: {TF_STATIC}: no transform from the IMU frame {body!r} to "
                             f"{frame!r}; set extrinsics.{key} in conf/{FILE}")  # fmt: skip
    return found


def read_sensors(
    path: Path,
    image_topic: str,
    settings: BagSensorSettings,
    fusion: FusionSettings,
) -> BagSensors:
    """The bag's IMU, depth and DVL streams (depth and DVL stds from ``fusion``) and the
    extrinsics, in one pass over the bag."""
    topics = check_bag(path, settings)
    tf, camera_frame = _StaticTf(), ""
    with open_bag(path) as reader:
        collectors = {t: _Collector(k, reader.topics[t].msgtype) for k, t in topics.items()}
        wanted = {*collectors, TF_STATIC, image_topic}
        connections = [c for c in reader.connections if c.topic in wanted]
        for conn, msg in messages(reader, connections, path):
            if conn.topic == TF_STATIC:
                tf.add(msg)
            elif conn.topic == image_topic:
                camera_frame = camera_frame or msg.header.frame_id.lstrip("/")
            else:
                collectors[conn.topic].add(msg)
    by_kind = {c.kind: c for c in collectors.values()}
    imu = by_kind["imu"]
    if not imu.stamps:
        raise RecordingError(f"{path}: topic {topics['imu']}: no messages")
    t0 = min(imu.stamps)
    body = imu.frame_id
    t_bc = _extrinsic(path, settings, tf, "T_body_camera", body, camera_frame)

    def stream(kind: str) -> tuple[np.ndarray, np.ndarray]:
        c = by_kind[kind]
        try:
            stamps = (np.asarray(c.stamps, dtype=np.int64) - t0) * 1e-9
            return stamps, np.asarray(c.rows, dtype=np.float64).reshape(len(c.stamps), -1)
        except ValueError as exc:
            raise RecordingError(f"{path}: topic {topics[kind]}: {exc}") from None

    def checked(kind: str, build):
        try:
            return build()
        except RecordingError as exc:
            raise RecordingError(f"{path}: topic {topics[kind]}: {exc}") from None

    t, values = stream("imu")
    imu_stream = checked("imu", lambda: ImuStream(t, values[:, :3], values[:, 3:]))
    depth = dvl = None
    t_bp = t_bd = Pose.identity()
    if "depth" in by_kind and by_kind["depth"].stamps:
        p = settings.pressure
        t_d, pa = stream("depth")
        z = p["surface_z"] - (pa[:, 0] - p["surface_pressure"]) / (
            p["water_density"] * p["gravity"]
        )
        depth = checked("depth", lambda: DepthStream(t_d, z, fusion.depth.std))
        t_bp = _extrinsic(path, settings, tf, "T_body_depth", body, by_kind["depth"].frame_id)
    if "dvl" in by_kind and by_kind["dvl"].stamps:
        t_v, v = stream("dvl")
        dvl = checked("dvl", lambda: DvlStream(t_v, v, fusion.dvl.std))
        t_bd = _extrinsic(path, settings, tf, "T_body_dvl", body, by_kind["dvl"].frame_id)
    extrinsics = Extrinsics(t_bc.position, t_bc.quaternion, t_bp.position, t_bd.quaternion,
                            t_bd.position)  # fmt: skip
    return BagSensors(imu_stream, depth, dvl, extrinsics, t0, topics)
