"""Cambridge Landmarks scenes: ``dataset_train.txt`` / ``dataset_test.txt``.

Three header lines, then ``seqN/frameNNNNN.png X Y Z W P Q R``: XYZ is the camera
centre in the world, WPQR a w-first quaternion of the WORLD-TO-CAMERA rotation R_cw
(as the reference loaders read it: vislearn/dsacstar computes t = -R c). The camera
to world pose is therefore position c, rotation R_cw^T. Each seqN is a sequence; the
list it appears in is its native split (train / test). The lists carry no time, so
timestamps are frame number / cambridge.fps.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import numpy as np
from omegaconf import DictConfig

from uwpose.errors import RecordingError
from uwpose.geometry import quat_from_rotation, rotation_from_quat
from uwpose.ingest.formats.common import floats, frame_ns, select_sequences
from uwpose.ingest.model import Calibration, Frames, PoseTrack, RawSequence, Recording
from uwpose.ingest.sink import ImageSink

NAME = "cambridge"
DESCRIPTION = "Cambridge Landmarks scene folders"
LISTS = {"train": "dataset_train.txt", "test": "dataset_test.txt"}
HEADER_LINES = 3
_FRAME = re.compile(r"(\d+)\D*$")


def detect(source: Path, cfg: DictConfig) -> bool:
    return source.is_dir() and any((source / name).is_file() for name in LISTS.values())


class _Row(NamedTuple):
    sequence: str
    image: str
    frame: int
    values: list[float]  # X Y Z W P Q R
    split: str


def _rows(source: Path) -> list[_Row]:
    """The rows of both lists."""
    rows = []
    for split, name in LISTS.items():
        path = source / name
        if not path.is_file():
            continue
        lines = path.read_text(encoding="utf-8").splitlines()
        for number, line in enumerate(lines[HEADER_LINES:], start=HEADER_LINES + 1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) != 8:
                raise RecordingError(
                    f"{path}: line {number}: expected 'image X Y Z W P Q R', got {line!r}"
                )
            image = fields[0]
            match = _FRAME.search(Path(image).stem)
            if "/" not in image or match is None:
                raise RecordingError(
                    f"{path}: line {number}: expected seqN/frameNNNNN.png, got {image!r}"
                )
            values = floats(fields, slice(1, 8), path, number)
            if not np.all(np.isfinite(values)) or not any(values[3:]):
                raise RecordingError(
                    f"{path}: line {number}: pose of {image} is not finite or has a zero "
                    f"quaternion: {values}"
                )
            seq, frame = image.split("/")[0], int(match.group(1))
            rows.append(_Row(seq, image, frame, values, split))
    return rows


def _sequence(
    name: str, rows: list[_Row], source: Path, cfg: DictConfig, sink: ImageSink
) -> RawSequence:
    rows = sorted(rows, key=lambda r: r.frame)
    stamps = np.array([frame_ns(r.frame, cfg.cambridge.fps) for r in rows], dtype=np.int64)
    values = np.array([r.values for r in rows], dtype=np.float64)
    where = f"{source / LISTS['train']} / {LISTS['test']}, sequence {name}"
    # Validate (finite, non-zero quaternion, one row per frame) with the world-to-camera values.
    track = PoseTrack.build(stamps, values[:, :3], values[:, 3:], where)
    quats = quat_from_rotation(rotation_from_quat(track.quaternions).inv())
    paths = [sink.copy_file("left", name, f"{name}_{r.frame:06d}", source / r.image) for r in rows]
    return RawSequence(
        name=name,
        source=str(source),
        left=Frames(stamps, paths),
        frame_positions=track.positions,
        frame_quaternions=quats,
        native_splits=np.array([r.split for r in rows], dtype=object),
        pose_source=where,
    )


def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording:
    rows = _rows(source)
    by_sequence: dict[str, list] = {}
    for row in rows:
        by_sequence.setdefault(row.sequence, []).append(row)
    found = [(name, source) for name in sorted(by_sequence)]
    chosen = select_sequences(found, cfg.sequences, source)
    sequences = [_sequence(name, by_sequence[name], source, cfg, sink) for name, _ in chosen]
    return Recording(
        sequences,
        Calibration(source="none in the lists (per-image focal lengths live in the .nvm model)"),
        "scene model",
        {"lists": [str(source / n) for n in LISTS.values() if (source / n).is_file()]},
    )
