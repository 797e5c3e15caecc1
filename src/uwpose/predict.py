"""The predict verb: one pose per frame of an image, a folder, a video or a bag.

``uwpose predict --checkpoint MODEL INPUT [--out FILE]`` runs a checkpoint or an
export (uwpose.load) on every frame of INPUT and writes FILE (CSV:
``id,timestamp,px,py,pz,qw,qx,qy,qz``; metres, w-first quaternion with w >= 0, T_wc;
then, for a checkpoint that predicts uncertainty, the calibrated standard deviations
``uwpose.calibration.STD_COLUMNS``)
and FILE with the suffix ``.tum`` (``timestamp tx ty tz qx qy qz qw``). Timestamps:
the video position, or the header stamp of a bag message; image files have none
(empty in the CSV, the frame index in the TUM file). A FILE ending in ``.mcap`` is a
ROS 2 bag instead (uwpose.pose_bag: ``poses.mcap`` -> the bag directory ``poses/``,
PoseStamped per frame and one Path, stamped like the TUM file), with the CSV and TUM
files beside it (``poses.csv``, ``poses.tum``). All files are written whole or not at
all. A bad frame or a video that ends early stops the run: FILE is left
as it was (a complete result from an earlier run stays), the poses of the frames
before the problem go to FILE with ``.partial`` before its suffix (and its TUM
file), the problem is reported, and the exit status is non-zero. ``--fuse`` (a bag
input): the poses fused causally with the bag's IMU, pressure and DVL topics
(uwpose.sensor_bag, uwpose.fusion) into ``poses.fused.csv`` and ``poses.fused.tum``
beside FILE; the topics and settings are checked before the model runs.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_file, check_output_target
from uwpose.errors import ConfigError, ImageError, InputNotFoundError, RecordingError

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg")
CSV_HEADER = ("id", "timestamp", "px", "py", "pz", "qw", "qx", "qy", "qz")


@dataclass
class Frame:
    id: str
    timestamp: float | None
    image: np.ndarray  # uint8 RGB (H, W, 3)
    stamp_ns: int | None = None  # the exact stamp (a bag's header), for a bag output


@dataclass
class FrameSource:
    frames: Iterator[Frame]
    total: int | None  # for the progress bar; None when unknown
    topic: str | None = None  # a bag's image topic


# --- frame sources ---------------------------------------------------------------------


def _image_files(paths: list[Path]) -> FrameSource:
    from uwpose.inference import read_image

    def frames() -> Iterator[Frame]:
        for path in paths:
            yield Frame(path.stem, None, read_image(path))

    return FrameSource(frames(), len(paths))


def _folder(folder: Path) -> FrameSource:
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise ImageError(f"{folder}: no image files ({', '.join(IMAGE_SUFFIXES)})")
    return _image_files(paths)


def _video(path: Path) -> FrameSource:
    import cv2

    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ImageError(f"{path}: cannot open the video (unsupported or corrupt)")
    expected = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))

    def frames() -> Iterator[Frame]:
        index = 0
        try:
            while True:
                ok, bgr = capture.read()
                if not ok:
                    break
                msec = capture.get(cv2.CAP_PROP_POS_MSEC)
                rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                yield Frame(f"frame{index:06d}", msec / 1000.0, rgb, round(msec * 1e6))
                index += 1
        finally:
            capture.release()
        if index == 0 or (expected > 0 and index < expected):
            raise ImageError(
                f"{path}: video ended early at frame {index} of {max(expected, 0)} in its "
                "header (truncated or corrupt)"
            )

    return FrameSource(frames(), expected if expected > 0 else None)


def _bag_image(msg: Any, where: str) -> np.ndarray:
    import cv2

    from uwpose.inference import check_image
    from uwpose.rosbag_io import bgr_from_message

    rgb = cv2.cvtColor(bgr_from_message(msg, where), cv2.COLOR_BGR2RGB)
    return check_image(rgb, where)


def _image_topic(path: Path, topics: dict, topic: str | None) -> str:
    from uwpose.rosbag_io import IMAGE_TYPES

    images = sorted(t for t, info in topics.items() if info.msgtype in IMAGE_TYPES)
    if topic is None and len(images) == 1:
        return images[0]
    if topic is not None and topic in images:
        return topic
    what = f"topic {topic!r} is not an image topic" if topic else "several image topics"
    raise RecordingError(f"{path}: {what}; pass --topic, one of: {', '.join(images) or 'none'}")


def _bag(path: Path, topic: str | None) -> FrameSource:
    from uwpose.rosbag_io import header_stamp, messages, open_bag

    with open_bag(path) as reader:  # checks the topic before the progress bar starts
        name = _image_topic(path, reader.topics, topic)
        total = reader.topics[name].msgcount

    def frames() -> Iterator[Frame]:
        with open_bag(path) as reader:
            connections = [c for c in reader.connections if c.topic == name]
            for index, (_, msg) in enumerate(messages(reader, connections, path)):
                stamp = header_stamp(msg)
                where = f"{path}: topic {name}, message {index}"
                image = _bag_image(msg, where)
                yield Frame(f"{path.stem}_{index:06d}", stamp / 1e9, image, stamp)

    return FrameSource(frames(), total, name)


def open_frames(source: Path, topic: str | None = None) -> FrameSource:
    """The frames of an image file, an image folder, a video or a ROS bag."""
    from uwpose.rosbag_io import BAG_FILES

    if not source.exists():
        raise InputNotFoundError(f"{source}: input not found")
    if source.suffix in BAG_FILES or (source / "metadata.yaml").is_file():
        return _bag(source, topic)
    if source.is_dir():
        return _folder(source)
    if source.suffix.lower() in VIDEO_SUFFIXES:
        return _video(source)
    return _image_files([source])


# --- prediction and outputs ------------------------------------------------------------


def predict_frames(
    predictor,
    source: FrameSource,
    batch_size: int = 8,
    progress: bool = True,
    on_batch: Callable[[list, list], None] | None = None,
):
    """(ids, exact stamps (ns or None), poses, the first error or None): the poses of every
    frame before an error. ``on_batch(stamps, poses)`` after each batch (--fuse)."""
    from uwpose import log

    ids, stamps, poses, pending = [], [], [], []

    def flush() -> None:
        if not pending:
            return
        batch = predictor.predict_batch([f.image for f in pending], [f.timestamp for f in pending])
        ids.extend(f.id for f in pending)
        stamps.extend(f.stamp_ns for f in pending)
        poses.extend(batch)
        if on_batch is not None:
            on_batch([f.stamp_ns for f in pending], batch)
        pending.clear()

    frames = log.progress(source.frames, total=source.total, desc="predict", unit="frame",
                          enabled=progress)  # fmt: skip
    try:
        for frame in frames:
            pending.append(frame)
            if len(pending) >= batch_size:
                flush()
        flush()
    except ValueError as exc:  # a bad frame, an early end, a non-finite prediction
        # The frames read before the bad one; if that batch itself fails, keep the earlier.
        with contextlib.suppress(ValueError):
            flush()
        return ids, stamps, poses, exc
    finally:
        frames.close()
    return ids, stamps, poses, None


def stamp_text(exact_ns: int | None, pose) -> str:
    """A frame's stamp in seconds with 9 decimals: exact from the source's nanoseconds
    where it has them (a float of 1.7e9 s holds only about 0.2 us, which put a bag's first
    frame before the IMU sample at the same stamp), else the pose's float seconds."""
    if exact_ns is not None:
        return f"{exact_ns // 1_000_000_000}.{exact_ns % 1_000_000_000:09d}"
    return "" if pose.timestamp is None else f"{pose.timestamp:.9f}"


def _stamps_ns(stamps: list[int | None], poses: list) -> list[int]:
    """The bag's stamps: the exact ones, else the seconds the TUM file has, in ns."""
    return [
        s if s is not None else round((i if p.timestamp is None else p.timestamp) * 1e9)
        for i, (s, p) in enumerate(zip(stamps, poses, strict=True))
    ]


def output_paths(out: Path) -> dict[str, Path]:
    """What ``--out`` writes: the CSV and the TUM file, and the bag for an ``.mcap`` out
    (``poses.mcap`` -> ``poses.csv``, ``poses.tum``, the bag directory ``poses/``)."""
    from uwpose.pose_bag import bag_dir

    if out.suffix != ".mcap":
        return {"csv": out, "tum": out.with_suffix(".tum")}
    return {"csv": out.with_suffix(".csv"), "tum": out.with_suffix(".tum"), "bag": bag_dir(out)}


def write_poses(
    out: Path,
    ids: list[str],
    poses: list,
    stamps: list[int | None] | None = None,
    bag: dict[str, str] | None = None,
) -> list[Path]:
    """The files of ``output_paths(out)``, each replaced only once all are complete;
    returns the paths written (the bag's MCAP file for the bag). ``bag``: pose_bag's
    frame_id, pose_topic, path_topic where not its defaults."""
    from uwpose.calibration import STD_COLUMNS, std_to_columns
    from uwpose.pose_bag import pose_bag
    from uwpose.trajectory_io import write_tum

    paths = output_paths(out)
    stamps = stamps if stamps is not None else [None] * len(poses)
    vectors = np.array([p.as_vector() for p in poses]).reshape(-1, 7)
    tum_stamps = np.array([i if p.timestamp is None else p.timestamp for i, p in enumerate(poses)])
    with contextlib.ExitStack() as stack:
        written = []
        if "bag" in paths:
            bag_file = pose_bag(paths["bag"], _stamps_ns(stamps, poses), vectors, **(bag or {}))
            written.append(stack.enter_context(bag_file))
        # The calibrated standard deviations, where the model predicts them (checkpoints
        # with model.uncertainty): the columns of evaluate's predictions.csv.
        with_std = bool(poses) and all(getattr(p, "std", None) is not None for p in poses)
        with atomic_file(paths["csv"]) as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(CSV_HEADER + (STD_COLUMNS if with_std else ()))
            for ident, pose, exact in zip(ids, poses, stamps, strict=True):
                row = [ident, stamp_text(exact, pose), *(f"{v:.9g}" for v in pose.as_vector())]
                if with_std:
                    row += [f"{v:.9g}" for v in std_to_columns(pose.std[None])[0]]
                writer.writerow(row)
            write_tum(paths["tum"], tum_stamps, vectors)
    return [paths["csv"], paths["tum"], *written]


# --- fusion with the bag's IMU, depth and DVL (--fuse) ---------------------------------


FUSED_HEADER = (*CSV_HEADER, "std_x_m", "std_y_m", "std_z_m", "std_rx_deg", "std_ry_deg",
                "std_rz_deg", "gate")  # fmt: skip


@dataclass(frozen=True)
class FuseOptions:
    """--fuse: the filter's settings (conf/fuse/default.yaml) and where the bag's sensors
    are (conf/fuse/bag.yaml), each with its KEY=VALUE overrides."""

    filter_set: tuple[str, ...] = ()
    sensor_set: tuple[str, ...] = ()


def fused_paths(out: Path) -> dict[str, Path]:
    """Where --fuse writes: ``poses.csv`` (or ``poses.mcap``) -> ``poses.fused.csv``, ``.tum``."""
    stem = out.with_suffix("").name
    return {k: out.with_name(f"{stem}.fused.{k}") for k in ("csv", "tum")}


def _prepare_fusion(source: Path, options: FuseOptions):
    """The settings, checked with the bag's topics before the model runs."""
    from uwpose import fusion, sensor_bag
    from uwpose.rosbag_io import BAG_FILES

    if not (source.suffix in BAG_FILES or (source / "metadata.yaml").is_file()):
        raise ConfigError(f"--fuse: {source} is not a bag; fusion needs the bag's IMU topic")
    settings = fusion.load(list(options.filter_set))
    if settings.smooth:
        raise ConfigError("--fuse-set smooth=true: predict fuses causally, as on the vehicle; "
                          "`uwpose fuse --smooth` smooths a dataset offline")  # fmt: skip
    bag_settings = sensor_bag.load_settings(options.sensor_set)
    sensor_bag.check_bag(source, bag_settings)
    return settings, bag_settings


class FusionAsItGoes:
    """--fuse: each batch of predicted poses, after the bag's IMU, depth and DVL readings
    up to its stamps, goes to the online filter (``uwpose.fusion.OnlineFusion``) as the
    frames are predicted; a frame's fused pose comes out with the IMU sample after it,
    as on the vehicle. The sensor topics are read first (one pass over the bag)."""

    def __init__(self, source: Path, topic: str, prepared) -> None:
        from uwpose import fusion, sensor_bag

        settings, bag_settings = prepared
        self.source = source
        self.sensors = sensor_bag.read_sensors(source, topic, bag_settings, settings)
        self.online = fusion.OnlineFusion(settings, self.sensors.extrinsics)
        streams = [("imu", self.sensors.imu), ("depth", self.sensors.depth),
                   ("dvl", self.sensors.dvl)]  # fmt: skip
        order = sorted(
            (float(t), k, i)
            for k, (_, stream) in enumerate(streams)
            if stream is not None
            for i, t in enumerate(stream.t)
        )
        self.readings = [(t, streams[k][0], i) for t, k, i in order]
        self.next_reading = 0
        self.frames: list = []
        self.n = 0
        self.error: RecordingError | None = None

    def add(self, stamps_ns: list[int], poses: list) -> None:
        """One batch. A fusion error is kept for ``finish`` (it is not a bad frame: the
        prediction goes on, and nothing is written)."""
        self.n += len(poses)
        if self.error is not None:
            return
        try:
            for stamp, pose in zip(stamps_ns, poses, strict=True):
                t = (int(stamp) - self.sensors.t0_ns) * 1e-9
                self._sensors_until(t)
                vector = pose.as_vector()
                self.frames += self.online.add_pose(t, vector[:3], vector[3:])
        except RecordingError as exc:
            self.error = RecordingError(f"--fuse: {self.source}: {exc}")

    def finish(self) -> dict:
        """Per frame the fused pose (NaN before the filter starts), its standard
        deviations and the gate outcome."""
        try:
            if self.error is None:
                self._sensors_until(np.inf)
                self.frames += self.online.finish()
        except RecordingError as exc:
            self.error = RecordingError(f"--fuse: {self.source}: {exc}")
        if self.error is not None:
            raise self.error
        fused, std = np.full((self.n, 7), np.nan), np.full((self.n, 6), np.nan)
        gate = ["unfused"] * self.n
        for frame in self.frames:
            fused[frame.row] = np.concatenate([frame.position, frame.quaternion])
            sigma = np.sqrt(np.diag(frame.covariance))
            std[frame.row] = np.concatenate([sigma[:3], np.degrees(sigma[3:])])
            gate[frame.row] = (
                "forced" if frame.forced else "accepted" if frame.accepted else "rejected"
            )
        topics = ", ".join(self.sensors.topics.values())
        logger.info(f"fused {len(self.frames)} of {self.n} poses with {topics}; "
                    f"{gate.count('rejected')} gated out")  # fmt: skip
        return {"poses": fused, "std": std, "gate": gate}

    def _sensors_until(self, t: float) -> None:
        sensors, online = self.sensors, self.online
        while self.next_reading < len(self.readings) and self.readings[self.next_reading][0] <= t:
            _, kind, i = self.readings[self.next_reading]
            if kind == "imu":
                self.frames += online.add_imu(sensors.imu.t[i], sensors.imu.gyro[i],
                                              sensors.imu.accel[i])  # fmt: skip
            elif kind == "depth":
                self.frames += online.add_depth(sensors.depth.t[i], sensors.depth.z[i],
                                                sensors.depth.std[i])  # fmt: skip
            else:
                self.frames += online.add_dvl(sensors.dvl.t[i], sensors.dvl.velocity[i],
                                              sensors.dvl.std[i])  # fmt: skip
            self.next_reading += 1


def write_fused(
    out: Path, ids: list[str], poses: list, stamps: list[int | None], fused: dict
) -> list[Path]:
    from uwpose.trajectory_io import write_tum

    paths = fused_paths(out)
    done = np.array([g != "unfused" for g in fused["gate"]], dtype=bool)
    with atomic_file(paths["csv"]) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(FUSED_HEADER)
        for i, (ident, pose, exact) in enumerate(zip(ids, poses, stamps, strict=True)):
            values = [*fused["poses"][i], *fused["std"][i]] if done[i] else [""] * 13
            cells = [f"{v:.9g}" if done[i] else v for v in values]
            writer.writerow([ident, stamp_text(exact, pose), *cells, fused["gate"][i]])
        stamps = np.array([p.timestamp for p in poses], dtype=np.float64)
        write_tum(paths["tum"], stamps[done], fused["poses"][done])
    return list(paths.values())


def partial_path(out: Path) -> Path:
    """Where an interrupted run's poses go: ``poses.csv`` -> ``poses.partial.csv``."""
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def _listing(paths: list[Path]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    names = [str(p) for p in paths]
    return " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def run_predict(
    model: Path,
    source: Path,
    out: Path,
    topic: str | None = None,
    batch_size: int = 8,
    bag: dict[str, str] | None = None,
    fuse: FuseOptions | None = None,
) -> int:
    """Predict and write; raises ValueError, ``out`` untouched, when a frame was bad.
    ``bag``: the ``.mcap`` output's frame_id, pose_topic, path_topic (uwpose.pose_bag).
    ``fuse``: also fuse the poses with the bag's IMU, depth and DVL (``fused_paths``)."""
    from uwpose.inference import load
    from uwpose.pose_bag import check_topics

    if batch_size < 1:
        raise ConfigError(f"--batch-size: expected a positive integer, got {batch_size}")
    paths = output_paths(out)
    if bag and "bag" not in paths:
        options = ", ".join("--" + k.replace("_", "-") for k in bag)
        raise ConfigError(f"{options}: only for a bag output (--out ending in .mcap)")
    if "bag" in paths:
        check_topics(**(bag or {}))  # before the model runs
    for key, path in paths.items():
        check_output_target(path, "--out", directory=key == "bag")
    prepared = None
    if fuse is not None:
        prepared = _prepare_fusion(source, fuse)  # before the model runs
        for path in fused_paths(out).values():
            check_output_target(path, "--out", directory=False)
    predictor = load(model)
    frames = open_frames(source, topic)
    fusing = FusionAsItGoes(source, frames.topic, prepared) if prepared else None
    on_batch = fusing.add if fusing is not None else None
    ids, stamps, poses, error = predict_frames(predictor, frames, batch_size, on_batch=on_batch)
    partial = partial_path(out)
    if error is None:
        fused = fusing.finish() if fusing is not None else None
        written = write_poses(out, ids, poses, stamps, bag)
        if fused is not None:
            written += write_fused(out, ids, poses, stamps, fused)
        for stale in output_paths(partial).values():  # an earlier failed run's
            _remove(stale)
        logger.info(f"wrote {len(poses)} poses to {_listing(written)}")
        return len(poses)
    kept = "no poses written"
    if poses:
        kept = f"the {len(poses)} poses before it are in "
        kept += _listing(write_poses(partial, ids, poses, stamps, bag))
    main = paths.get("bag", out)
    left = f"{main} left as it was" if main.exists() else f"{main} not written"
    raise ImageError(f"{error}; {kept}; {left}")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "predict",
        help="predict one pose per frame of an image, folder, video or bag",
        description="Run a checkpoint or an export on every frame of INPUT (an image, a "
        "folder of images, a video file, or a ROS 1/ROS 2 bag with an image topic) and write "
        "the camera-to-world poses (metres; quaternion w-first, w >= 0) as CSV and TUM, and "
        "for an --out ending in .mcap as a ROS 2 bag too (PoseStamped per frame, one Path). "
        "A bad frame stops the run (exit status 2): the output is left as it was and the "
        "poses before the bad frame go to OUT.partial.csv / .partial.tum (/ .partial/).",
    )
    parser.add_argument(
        "--checkpoint", type=Path, required=True, help="a checkpoint, .onnx or TorchScript file"
    )
    parser.add_argument("input", type=Path, help="image, image folder, video or bag")
    parser.add_argument(
        "--out",
        type=Path,
        help="CSV file (default INPUT_poses.csv), the TUM file beside it; X.mcap: the ROS 2 "
        "bag directory X/ (X/X.mcap, metadata.yaml) and X.csv, X.tum beside it",
    )
    parser.add_argument("--topic", help="bag image topic (needed when the bag has several)")
    parser.add_argument("--batch-size", type=int, default=8, help="frames per forward pass")
    parser.add_argument(
        "--frame-id", help="header.frame_id of the .mcap output's poses (default: world)"
    )
    parser.add_argument(
        "--pose-topic", help="the .mcap output's PoseStamped topic (default: /uwpose/pose)"
    )
    parser.add_argument(
        "--path-topic", help="the .mcap output's nav_msgs/Path topic (default: /uwpose/path)"
    )
    parser.add_argument(
        "--fuse",
        action="store_true",
        help="a bag with an IMU topic (and pressure, DVL): also fuse the poses with them "
        "causally, as on the vehicle (docs/fusion.md) into OUT.fused.csv and OUT.fused.tum",
    )
    parser.add_argument(
        "--fuse-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --fuse: override a key of conf/fuse/default.yaml (the filter), repeatable",
    )
    parser.add_argument(
        "--sensor-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --fuse: override a key of conf/fuse/bag.yaml (topics, pressure conversion, "
        "extrinsics), e.g. pressure.surface_z=0.92; repeatable",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    out = args.out or Path(f"{args.input.stem or args.input.name}_poses.csv")
    options = {k: getattr(args, k) for k in ("frame_id", "pose_topic", "path_topic")}
    bag = {k: v for k, v in options.items() if v is not None}
    if (args.fuse_set or args.sensor_set) and not args.fuse:
        raise ConfigError("--fuse-set and --sensor-set: only with --fuse")
    fuse = FuseOptions(tuple(args.fuse_set), tuple(args.sensor_set)) if args.fuse else None
    run_predict(args.checkpoint, args.input, out, args.topic, args.batch_size, bag, fuse)
    return 0
