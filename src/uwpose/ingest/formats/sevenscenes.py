"""Microsoft 7-Scenes scene folders: ``seq-XX/frame-XXXXXX.{color.png,pose.txt}``.

``pose.txt`` is a 4x4 camera-to-world matrix (KinectFusion; its rotation is not
exactly orthonormal and is projected onto SO(3)). ``TrainSplit.txt`` and
``TestSplit.txt`` list sequences as ``sequenceN`` = ``seq-0N``: the native split.
Depth images are not ingested. Intrinsics and the frame rate come from
``sevenscenes`` in the config; timestamps are frame index / fps.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from uwpose.errors import RecordingError
from uwpose.geometry import quat_from_matrix
from uwpose.ingest.calib import camera_entry
from uwpose.ingest.config import plain
from uwpose.ingest.formats.common import frame_ns, select_sequences
from uwpose.ingest.model import Calibration, Frames, RawSequence, Recording
from uwpose.ingest.sink import ImageSink

NAME = "sevenscenes"
DESCRIPTION = "7-Scenes scene folders"
SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}
_FRAME = re.compile(r"frame-(\d+)\.color\.png$")


def find_sequences(source: Path) -> list[tuple[str, Path]]:
    if not source.is_dir():
        return []
    return sorted(
        (d.name, d) for d in source.glob("seq-*") if d.is_dir() and any(d.glob("frame-*.pose.txt"))
    )


def detect(source: Path, cfg: DictConfig) -> bool:
    return bool(find_sequences(source))


def native_splits(source: Path) -> dict[str, str]:
    """seq-XX -> train / test from the split files ('sequence1' means seq-01)."""
    out: dict[str, str] = {}
    for split, name in SPLIT_FILES.items():
        path = source / name
        if not path.is_file():
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").split(), start=1):
            match = re.fullmatch(r"sequence(\d+)", line.strip())
            if match is None:
                raise RecordingError(f"{path}: entry {number}: expected 'sequenceN', got {line!r}")
            out[f"seq-{int(match.group(1)):02d}"] = split
    return out


def _pose(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        matrix = np.loadtxt(path, dtype=np.float64).reshape(4, 4)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{path}: expected a 4x4 camera-to-world matrix ({exc})") from None
    if not np.all(np.isfinite(matrix)):
        raise RecordingError(f"{path}: the pose matrix has non-finite values")
    return matrix[:3, 3], quat_from_matrix(matrix[:3, :3])


def _sequence(
    name: str, folder: Path, split: str | None, cfg: DictConfig, sink: ImageSink
) -> RawSequence:
    images = sorted(folder.glob("frame-*.color.png"))
    if not images:
        raise RecordingError(f"{folder}: no frame-*.color.png images")
    frames = [int(_FRAME.search(p.name).group(1)) for p in images]  # type: ignore[union-attr]
    poses = [_pose(folder / f"frame-{f:06d}.pose.txt") for f in frames]
    paths = [
        sink.copy_file("left", name, f"{name}_{f:06d}", p)
        for f, p in zip(frames, images, strict=True)
    ]
    stamps = np.array([frame_ns(f, cfg.sevenscenes.fps) for f in frames], dtype=np.int64)
    return RawSequence(
        name=name,
        source=str(folder),
        left=Frames(stamps, paths),
        frame_positions=np.array([p for p, _ in poses]),
        frame_quaternions=np.array([q for _, q in poses]),
        native_splits=None if split is None else np.full(len(frames), split, dtype=object),
        pose_source=f"{folder}/frame-*.pose.txt",
    )


def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording:
    chosen = select_sequences(find_sequences(source), cfg.sequences, source)
    splits = native_splits(source)
    sequences = [_sequence(n, f, splits.get(n), cfg, sink) for n, f in chosen]
    opts = cfg.sevenscenes
    camera = camera_entry(opts.width, opts.height, plain(opts.K), [], "none")
    return Recording(
        sequences,
        Calibration({"left": camera}, None, "config sevenscenes (published intrinsics)"),
        "scene model",
        {"split_files": [str(source / n) for n in SPLIT_FILES.values() if (source / n).is_file()]},
    )
