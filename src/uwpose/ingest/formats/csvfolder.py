"""A plain folder of images with a CSV of poses (one row per image).

Column names come from the ``csv`` config block: image path (relative to the CSV's
folder), optional right image, timestamp (s; absent = row index / fps), position and
w-first quaternion columns, optional sequence and split columns. ``direction`` says
whether the row is the camera-to-world pose (camera centre, rotation camera -> world)
or the world-to-camera transform T_cw (translation t, rotation world -> camera),
which is inverted: c = -R_cw^T t.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from uwpose.dataset import SPLITS
from uwpose.errors import ConfigError, RecordingError
from uwpose.geometry import compose_arrays, quat_from_rotation, rotation_from_quat
from uwpose.ingest.formats.common import (
    body_camera_from_config,
    frame_ns,
    seconds_to_ns,
    select_sequences,
)
from uwpose.ingest.model import Calibration, Frames, PoseTrack, RawSequence, Recording
from uwpose.ingest.sink import ImageSink

NAME = "csv"
DESCRIPTION = "image folder + CSV of poses"
DIRECTIONS = ("camera_to_world", "world_to_camera")


def _table(source: Path, cfg: DictConfig) -> Path:
    return source if source.is_file() else source / cfg.csv.file


def detect(source: Path, cfg: DictConfig) -> bool:
    return _table(source, cfg).is_file() and _table(source, cfg).suffix == ".csv"


def _read_rows(path: Path, opts: DictConfig) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        needed = [opts.image, *opts.position, *opts.quaternion]
        needed += [c for c in (opts.timestamp, opts.sequence, opts.split, opts.right_image) if c]
        missing = [c for c in needed if c not in header]
        if missing:
            raise RecordingError(
                f"{path}: missing column(s) {missing} (config csv.*); header is {header}"
            )
        return list(reader)


def _number(row: dict[str, str], column: str, path: Path, line: int) -> float:
    try:
        return float(row[column])
    except (TypeError, ValueError):
        raise RecordingError(
            f"{path}: line {line}, column {column!r}: expected a number, got {row[column]!r}"
        ) from None


def _stamp(row: dict[str, str], opts: DictConfig, index: int, path: Path, line: int) -> int:
    if not opts.timestamp:
        return frame_ns(index, opts.fps)
    try:
        return seconds_to_ns(row[opts.timestamp])
    except ValueError as exc:
        raise RecordingError(f"{path}: line {line}, column {opts.timestamp!r}: {exc}") from None


def _to_camera_to_world(positions: np.ndarray, quats: np.ndarray, direction: str) -> tuple:
    if direction not in DIRECTIONS:
        raise ConfigError(f"csv.direction: expected one of {DIRECTIONS}, got {direction!r}")
    if direction == "camera_to_world":
        return positions, quats
    r_wc = rotation_from_quat(quats).inv()
    return -r_wc.apply(positions), quat_from_rotation(r_wc)


def _sequence(
    name: str, rows: list[tuple[int, dict[str, str]]], path: Path, cfg: DictConfig, sink: ImageSink
) -> RawSequence:
    opts = cfg.csv
    folder = path.parent
    stamps = [_stamp(row, opts, i, path, line) for i, (line, row) in enumerate(rows)]
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")
    rows = [rows[i] for i in order]
    stamps = np.asarray(stamps, dtype=np.int64)[order]
    values = np.array(
        [
            [_number(r, c, path, line) for c in (*opts.position, *opts.quaternion)]
            for line, r in rows
        ]
    )
    track = PoseTrack.build(stamps, values[:, :3], values[:, 3:], f"{path} (sequence {name})")
    positions, quats = _to_camera_to_world(track.positions, track.quaternions, opts.direction)
    if (body := body_camera_from_config(cfg)) is not None:  # rows are of a body: T_wc = T_wb T_bc
        positions, quats = compose_arrays(positions, quats, body)
    left = [
        sink.copy_file("left", name, f"{name}_{i:06d}", folder / r[opts.image])
        for i, (_, r) in enumerate(rows)
    ]
    right = None
    if opts.right_image:
        paths = [
            sink.copy_file("right", name, f"{name}_r{i:06d}", folder / r[opts.right_image])
            for i, (_, r) in enumerate(rows)
        ]
        right = Frames(stamps, paths)
    return RawSequence(
        name=name,
        source=str(path),
        left=Frames(stamps, left),
        right=right,
        frame_positions=positions,
        frame_quaternions=quats,
        native_splits=_splits(rows, opts.split, path),
        pose_source=str(path),
    )


def _splits(rows: list[tuple[int, dict[str, str]]], column: str | None, path: Path) -> Any:
    if not column:
        return None
    for line, row in rows:
        if row[column] not in SPLITS:
            raise RecordingError(
                f"{path}: line {line}, column {column!r}: expected one of {SPLITS}, "
                f"got {row[column]!r}"
            )
    return np.array([row[column] for _, row in rows], dtype=object)


def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording:
    path = _table(source, cfg)
    opts = cfg.csv
    rows = list(enumerate(_read_rows(path, opts), start=2))
    groups: dict[str, list] = {}
    for line, row in rows:
        name = row[opts.sequence] if opts.sequence else path.parent.name
        groups.setdefault(name, []).append((line, row))
    chosen = select_sequences([(n, path) for n in sorted(groups)], cfg.sequences, path)
    sequences = [_sequence(n, groups[n], path, cfg, sink) for n, _ in chosen]
    return Recording(
        sequences, Calibration(source="none in the format"), "world", {"table": str(path)}
    )
