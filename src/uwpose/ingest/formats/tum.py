"""TUM RGB-D style folders: an image list plus a trajectory file.

``rgb.txt`` lines are ``timestamp filename`` (filename relative to the folder);
``groundtruth.txt`` lines are ``timestamp tx ty tz qx qy qz qw``: the camera pose in
the world, scalar-last quaternion. SOURCE is one such folder (one sequence, named
after it) or a folder of them. Images are matched to the trajectory like bag images.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from uwpose.errors import RecordingError
from uwpose.ingest.formats.common import (
    body_camera_from_config,
    floats,
    read_table,
    seconds_to_ns,
    select_sequences,
)
from uwpose.ingest.model import (
    Calibration,
    Frames,
    PoseTrack,
    RawSequence,
    Recording,
    check_increasing,
)
from uwpose.ingest.sink import ImageSink

NAME = "tum"
DESCRIPTION = "TUM trajectory + image list folders"


def _is_sequence(folder: Path, cfg: DictConfig) -> bool:
    return (folder / cfg.tum.images).is_file() and (folder / cfg.tum.trajectory).is_file()


def find_sequences(source: Path, cfg: DictConfig) -> list[tuple[str, Path]]:
    if not source.is_dir():
        return []
    if _is_sequence(source, cfg):
        return [(source.name, source)]
    return sorted((d.name, d) for d in source.iterdir() if d.is_dir() and _is_sequence(d, cfg))


def detect(source: Path, cfg: DictConfig) -> bool:
    return bool(find_sequences(source, cfg))


def _stamp(text: str, path: Path, line: int) -> int:
    try:
        return seconds_to_ns(text)
    except ValueError as exc:
        raise RecordingError(f"{path}: line {line}: {exc}") from None


def read_images(folder: Path, listing: str, side: str, name: str, sink: ImageSink) -> Frames:
    path = folder / listing
    stem = f"{name}_" if side == "left" else f"{name}_r"
    stamps, paths = [], []
    for index, (line, fields) in enumerate(read_table(path, 2)):
        stamps.append(_stamp(fields[0], path, line))
        paths.append(sink.copy_file(side, name, f"{stem}{index:06d}", folder / fields[1]))
    if not paths:
        raise RecordingError(f"{path}: no images listed")
    frames = Frames(np.asarray(stamps, dtype=np.int64), paths)
    check_increasing(frames.stamps_ns, str(path))
    return frames


def read_trajectory(path: Path) -> PoseTrack:
    stamps, rows = [], []
    for line, fields in read_table(path, 8):
        stamps.append(_stamp(fields[0], path, line))
        rows.append(floats(fields, slice(1, 8), path, line))
    if not rows:
        raise RecordingError(f"{path}: no poses")
    data = np.asarray(rows, dtype=np.float64)
    quats = data[:, [6, 3, 4, 5]]  # qx qy qz qw -> w, x, y, z
    return PoseTrack.build(stamps, data[:, :3], quats, str(path))


def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording:
    found = select_sequences(find_sequences(source, cfg), cfg.sequences, source)
    body_camera = body_camera_from_config(cfg)
    sequences = []
    for name, folder in found:
        right = None
        if cfg.tum.right_images:
            right = read_images(folder, cfg.tum.right_images, "right", name, sink)
        trajectory = folder / cfg.tum.trajectory
        sequences.append(
            RawSequence(
                name=name,
                source=str(folder),
                left=read_images(folder, cfg.tum.images, "left", name, sink),
                right=right,
                poses=read_trajectory(trajectory),
                pose_source=str(trajectory),
                body_camera=body_camera,
            )
        )
    return Recording(sequences, Calibration(source="none in the format"), "world", {})
