"""Frames per second of `uwpose ingest` on an MCAP bag of 640x480 JPEG stereo pairs.

    .venv/bin/python benchmarks/bench_ingest.py [--frames 600] [--size 640x480]

Writes a ROS 2 MCAP bag (left/right CompressedImage at 10 Hz, CameraInfo, PoseStamped
at 30 Hz) in a temporary folder, then times the full ingestion (read, decode-check,
write images, synchronise, write the dataset). A frame is one stereo pair. For
reference it also times a bare pass over the bag's messages (the reading floor).
Target on the 2-core machine of this project's kind: >= 400 frames/s.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from uwpose.ingest import ingest
from uwpose.machine import describe

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types


def textures(count: int, width: int, height: int, seed: int = 0) -> list[bytes]:
    """JPEGs of smooth random texture (about the size of real underwater frames)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        noise = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
        image = cv2.GaussianBlur(noise, (0, 0), 2.0)
        out.append(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    return out


def header(ns: int, frame: str) -> object:
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def camera_info(ns: int, width: int, height: int, baseline: float) -> object:
    fx = 0.8 * width
    roi = T["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(ns, "cam"),
        height=height,
        width=width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array([fx, 0, width / 2, 0, fx, height / 2, 0, 0, 1.0]),
        r=np.eye(3).ravel(),
        p=np.array([fx, 0, width / 2, -fx * baseline, 0, fx, height / 2, 0, 0, 0, 1, 0]),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def pose(ns: int, t: float) -> object:
    g = T
    return g["geometry_msgs/msg/PoseStamped"](
        header=header(ns, "tank"),
        pose=g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=0.1 * t, y=0.0, z=0.5),
            orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def write_bag(path: Path, frames: int, width: int, height: int) -> int:
    jpegs = textures(16, width, height)
    t0 = 1_700_000_000 * 10**9
    image_ns = t0 + np.arange(frames) * 100_000_000
    pose_ns = t0 - 50_000_000 + np.arange(3 * frames + 6) * 33_333_333
    items: list[tuple[int, str, str, object]] = []
    for side, b in (("left", 0.0), ("right", 0.08)):
        items.append((t0 - 1, f"/stereo/{side}/camera_info", "sensor_msgs/msg/CameraInfo",
                      camera_info(t0, width, height, b)))  # fmt: skip
    for i, ns in enumerate(image_ns):
        for k, side in enumerate(("left", "right")):
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=header(int(ns), f"{side}_camera_optical_frame"),
                format="jpeg",
                data=np.frombuffer(jpegs[(2 * i + k) % len(jpegs)], dtype=np.uint8),
            )
            items.append((int(ns) + 1000, f"/stereo/{side}/image_raw/compressed",
                          "sensor_msgs/msg/CompressedImage", msg))  # fmt: skip
    for ns in pose_ns:
        items.append((int(ns), "/tracking/camera_pose", "geometry_msgs/msg/PoseStamped",
                      pose(int(ns), (ns - t0) * 1e-9)))  # fmt: skip
    items.sort(key=lambda m: m[0])
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conns: dict[str, object] = {}
        for ns, topic, kind, msg in items:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, kind, typestore=TS)
            writer.write(conns[topic], ns, TS.serialize_cdr(msg, kind))
    return sum(len(j) for j in jpegs) // len(jpegs)


def bare_read(path: Path) -> float:
    start = time.perf_counter()
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600, help="stereo pairs in the bag")
    parser.add_argument("--size", default="640x480", help="image size WxH")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs (best is reported)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="bench_ingest_") as tmp:
        bag = Path(tmp) / "raw" / "bags" / "train"
        jpeg_bytes = write_bag(bag, args.frames, width, height)
        bag_mb = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        read_s = min(bare_read(bag) for _ in range(args.repeats))
        times = []
        for r in range(args.repeats):
            start = time.perf_counter()
            # one sequence, no val split: carving one (guard bands drop frames) would
            # time less than the whole bag
            summary = ingest(bag.parent.parent, Path(tmp) / f"ds{r}",
                             overrides=["splits.val_from_train.enabled=false"])  # fmt: skip
            times.append(time.perf_counter() - start)
        assert summary.kept == args.frames, summary.format_text()
    best = min(times)
    print(describe())
    print(f"bag: {args.frames} stereo pairs {width}x{height}, JPEG ~{jpeg_bytes / 1e3:.0f} kB, "
          f"{bag_mb:.1f} MB")  # fmt: skip
    print(f"bare read+deserialise: {args.frames / read_s:8.0f} frames/s ({read_s:.2f} s)")
    print(f"uwpose ingest:         {args.frames / best:8.0f} frames/s ({best:.2f} s best of "
          f"{args.repeats}; {bag_mb / best:.0f} MB/s)  target >= 400")  # fmt: skip


if __name__ == "__main__":
    main()
