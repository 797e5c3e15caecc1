"""Camera poses as a ROS 2 bag (a contract module): ``uwpose predict --out X.mcap`` writes
one, and any verb that publishes a trajectory for ROS tools can.

The bag is a rosbag2 directory (MCAP storage, written with rosbags, no ROS install):
``X/metadata.yaml`` and ``X/X.mcap``, what ``ros2 bag record -s mcap -o X`` makes; the
MCAP file also carries the metadata, so Foxglove opens it alone. It holds

- the pose topic (default ``/uwpose/pose``): one ``geometry_msgs/msg/PoseStamped`` per
  frame, ``header.stamp`` the frame's stamp, ``header.frame_id`` the world frame, the pose
  ``T_wc`` (camera centre in metres, orientation as ROS's x, y, z, w), logged at its stamp
  so that the bag plays in step with the recording;
- the path topic (default ``/uwpose/path``): one ``nav_msgs/msg/Path`` holding every pose,
  logged once, at the last stamp. Once, not growing: a Path republished per frame holds
  N (N + 1) / 2 poses in all (50 million for a 10,000-frame dive), and the pose topic
  already gives the pose at every instant.

It is written aside and renamed into place when complete (uwpose.atomic).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_dir
from uwpose.errors import ConfigError
from uwpose.geometry import quat_wxyz_to_xyzw

POSE_TOPIC = "/uwpose/pose"
PATH_TOPIC = "/uwpose/path"
FRAME_ID = "world"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
PATH_TYPE = "nav_msgs/msg/Path"
BAG_VERSION = 8  # rosbag2 metadata version (Iron and later read it; rosbags writes 8 or 9)


def bag_dir(out: Path) -> Path:
    """The bag directory of an ``.mcap`` output path: ``poses.mcap`` -> ``poses/``."""
    return out.with_suffix("")


def mcap_file(bag: Path) -> Path:
    """The MCAP file inside a bag directory written here."""
    return bag / f"{bag.name}.mcap"


def check_topics(
    pose_topic: str = POSE_TOPIC, path_topic: str = PATH_TOPIC, frame_id: str = FRAME_ID
) -> None:
    """ROS names: topics absolute and distinct, a frame id without a leading slash (the
    settings are named by predict's options)."""
    for option, topic in (("--pose-topic", pose_topic), ("--path-topic", path_topic)):
        if not topic.startswith("/") or len(topic) < 2 or " " in topic:
            raise ConfigError(f"{option}: expected an absolute ROS topic name, got {topic!r}")
    if pose_topic == path_topic:
        raise ConfigError(f"--pose-topic and --path-topic are both {pose_topic!r}")
    if not frame_id or frame_id.startswith("/") or " " in frame_id:
        raise ConfigError(f"--frame-id: expected a tf frame name (no leading /), got {frame_id!r}")


def _messages(typestore: Any, frame_id: str) -> tuple[Any, Any]:
    t = typestore.types

    def header(stamp: int) -> Any:
        time = t["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
        return t["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def pose_stamped(stamp: int, pose: np.ndarray) -> Any:
        x, y, z, w = (float(v) for v in quat_wxyz_to_xyzw(pose[3:7]))
        return t[POSE_TYPE](
            header=header(stamp),
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=pose[0], y=pose[1], z=pose[2]),
                orientation=t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            ),
        )

    return header, pose_stamped


def _write(inner: Path, stamps_ns: Sequence[int], poses: np.ndarray, frame_id: str,
           pose_topic: str, path_topic: str) -> None:  # fmt: skip
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    header, pose_stamped = _messages(typestore, frame_id)
    messages = [pose_stamped(int(s), p) for s, p in zip(stamps_ns, poses, strict=True)]
    with Writer(inner, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as writer:
        pose_conn = writer.add_connection(pose_topic, POSE_TYPE, typestore=typestore)
        path_conn = writer.add_connection(path_topic, PATH_TYPE, typestore=typestore)
        for stamp, msg in zip(stamps_ns, messages, strict=True):
            writer.write(pose_conn, int(stamp), typestore.serialize_cdr(msg, POSE_TYPE))
        if messages:
            last = int(max(stamps_ns))
            path = typestore.types[PATH_TYPE](header=header(last), poses=messages)
            writer.write(path_conn, last, typestore.serialize_cdr(path, PATH_TYPE))


@contextlib.contextmanager
def pose_bag(
    target: Path,
    stamps_ns: Sequence[int],
    poses: np.ndarray,
    frame_id: str = FRAME_ID,
    pose_topic: str = POSE_TOPIC,
    path_topic: str = PATH_TOPIC,
) -> Iterator[Path]:
    """Write the bag directory ``target`` aside; it replaces ``target`` when the block ends
    without an error (so files written inside the block are replaced first). Yields the
    MCAP file's final path. ``stamps_ns``: integer nanoseconds, one per row of ``poses``
    (N, 7) ``px py pz qw qx qy qz``."""
    check_topics(pose_topic, path_topic, frame_id)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
    if min(stamps_ns, default=0) < 0:
        raise ConfigError(f"{target}: a ROS stamp cannot be negative ({min(stamps_ns)} ns)")
    with atomic_dir(target) as tmp:
        # rosbags names the storage file after its directory, which must not exist yet.
        inner = tmp / target.name
        _write(inner, stamps_ns, poses, frame_id, pose_topic, path_topic)
        for name in os.listdir(inner):
            os.replace(inner / name, tmp / name)
        inner.rmdir()
        yield mcap_file(target)


def write_pose_bag(target: Path, stamps_ns: Sequence[int], poses: np.ndarray, **kw: str) -> Path:
    """``pose_bag`` on its own: write the bag directory and return its MCAP file."""
    with pose_bag(target, stamps_ns, poses, **kw) as mcap:
        return mcap
