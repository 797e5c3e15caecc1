"""The normalised directory: its format and its reader (a contract module).

Layout (docs/architecture.md, "Normalised directory")::

    <normalised>/
      stats.json              image mean/std (training split), position min/max, sizes
      <split>/images.npy      uint8 (N, S, S, 3) RGB, resized to S x S
      <split>/poses.npy       float64 (N, 7) metric pose: px py pz qw qx qy qz (T_wc)
      <split>/frames.csv      id, timestamp, camera, sequence (row order = array order)

The normalise stage (uwpose.normalise) writes it; the data module, evaluation, export
and inference read it through this module, so none of them imports the stage.
``resize_square`` is the one resize of training images, evaluation and prediction.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uwpose.atomic import read_json
from uwpose.dataset import SPLITS
from uwpose.errors import ConfigError, DatasetError

FORMAT_NAME = "uwpose-normalised"
FORMAT_VERSION = 1
STATS_NAME = "stats.json"
ZERO_RANGE_EPS = 1e-9


@dataclass(frozen=True)
class PositionScaler:
    """Per-axis min-max scaling of positions to [-1, 1] with an exact inverse.

    An axis whose training range is (near) zero is only shifted, not scaled, so it
    maps to -1 and back without dividing by zero. The torch inverse of the model and
    the export (uwpose.models.positions.denormalise_positions) is the same formula.
    """

    minimum: np.ndarray
    maximum: np.ndarray

    @property
    def scale(self) -> np.ndarray:
        span = np.asarray(self.maximum, dtype=np.float64) - np.asarray(self.minimum)
        return np.where(span > ZERO_RANGE_EPS, span / 2.0, 1.0)

    def transform(self, positions: np.ndarray) -> np.ndarray:
        return (np.asarray(positions, dtype=np.float64) - self.minimum) / self.scale - 1.0

    def inverse(self, normalised: np.ndarray) -> np.ndarray:
        return (np.asarray(normalised, dtype=np.float64) + 1.0) * self.scale + self.minimum

    @classmethod
    def fit(cls, positions: np.ndarray) -> PositionScaler:
        return cls(minimum=positions.min(axis=0), maximum=positions.max(axis=0))


@dataclass
class NormalisedSplit:
    images: np.ndarray  # uint8 (N, S, S, 3), memory-mapped
    poses: np.ndarray  # float64 (N, 7) metric
    frames: list[dict[str, str]]

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def timestamps(self) -> np.ndarray:
        return np.array([float(f["timestamp"]) for f in self.frames])


@dataclass
class NormalisedData:
    root: Path
    stats: dict[str, Any]

    @property
    def scaler(self) -> PositionScaler:
        return PositionScaler(
            np.array(self.stats["position_min"]), np.array(self.stats["position_max"])
        )

    @property
    def image_mean(self) -> np.ndarray:
        return np.array(self.stats["image_mean"], dtype=np.float64)

    @property
    def image_std(self) -> np.ndarray:
        return np.array(self.stats["image_std"], dtype=np.float64)

    def has_split(self, split: str) -> bool:
        return self.stats["counts"].get(split, 0) > 0

    def split(self, split: str) -> NormalisedSplit:
        if split not in SPLITS:
            raise ConfigError(f"unknown split {split!r}; expected one of {SPLITS}")
        directory = self.root / split
        if not self.has_split(split):
            raise DatasetError(f"{self.root}: split {split!r} is empty")
        size = int(self.stats["image_size"])
        images = _load_array(
            directory / "images.npy", np.uint8, (size, size, 3), f"uint8 (N, {size}, {size}, 3)"
        )
        poses = _load_array(directory / "poses.npy", np.float64, (7,), "float64 (N, 7)", mmap=False)
        if not np.isfinite(poses).all():
            row = int(np.flatnonzero(~np.isfinite(poses).all(axis=1))[0])
            raise DatasetError(
                f"{directory / 'poses.npy'}: row {row}: expected finite poses "
                f"(px py pz qw qx qy qz), got {poses[row].tolist()}; {RERUN}"
            )
        try:
            with open(directory / "frames.csv", newline="", encoding="utf-8") as handle:
                frames = list(csv.DictReader(handle))
        except FileNotFoundError:
            raise DatasetError(f"{directory / 'frames.csv'}: file not found; {RERUN}") from None
        if not (len(images) == len(poses) == len(frames)):
            raise DatasetError(
                f"{directory}: images.npy, poses.npy and frames.csv disagree in length "
                f"({len(images)}, {len(poses)}, {len(frames)})"
            )
        return NormalisedSplit(images=images, poses=poses, frames=frames)


RERUN = "re-run `uwpose normalise`"


def _load_array(
    path: Path, dtype: type, tail: tuple[int, ...], expected: str, mmap: bool = True
) -> np.ndarray:
    """One array of a split, checked against its contract (docs/architecture.md): a
    truncated or foreign file is named with what it should hold, not a numpy error."""
    try:
        array = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except FileNotFoundError:
        raise DatasetError(f"{path}: file not found; expected {expected}; {RERUN}") from None
    except (ValueError, OSError, EOFError) as exc:  # truncated, not .npy, or a pickle
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if "pickle" in reason:  # numpy reads a file without the .npy magic as a pickle
            reason = "not in .npy format"
        raise DatasetError(
            f"{path}: not a readable {expected} array ({reason}); a kill or a full disk "
            f"while it was written can truncate it: {RERUN}"
        ) from None
    if not isinstance(array, np.ndarray) or array.dtype != dtype or array.shape[1:] != tail:
        got = f"{array.dtype} {array.shape}" if isinstance(array, np.ndarray) else "an archive"
        raise DatasetError(f"{path}: expected {expected}, got {got}; {RERUN}")
    return array


def load_normalised(root: str | os.PathLike) -> NormalisedData:
    root = Path(root)
    stats_path = root / STATS_NAME
    try:
        stats = read_json(stats_path)
    except (FileNotFoundError, ValueError) as exc:
        raise DatasetError(f"{exc} (is {root} the output of `uwpose normalise`?)") from None
    if stats.get("format") != FORMAT_NAME or stats.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{stats_path}, field 'format': expected {FORMAT_NAME!r} version {FORMAT_VERSION}"
        )
    check_statistics(stats, stats_path)
    return NormalisedData(root=root, stats=stats)


# stats.json fields that scale every image and pose: three finite numbers each.
STAT_FIELDS = ("image_mean", "image_std", "position_min", "position_max")


def check_statistics(stats: dict[str, Any], stats_path: Path) -> None:
    """Raise DatasetError unless the statistics are finite (a NaN trains nothing, silently:
    every loss and validation error is NaN)."""
    for field in STAT_FIELDS:
        value = stats.get(field)
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            array = np.empty(0)
        if array.shape != (3,) or not np.isfinite(array).all():
            raise DatasetError(
                f"{stats_path}, field {field!r}: expected three finite numbers, got {value!r}; "
                "re-run `uwpose normalise`"
            )
    if not (np.asarray(stats["image_std"]) > 0).all():
        raise DatasetError(
            f"{stats_path}, field 'image_std': expected positive numbers, got "
            f"{stats['image_std']!r}; re-run `uwpose normalise`"
        )
    if not (np.asarray(stats["position_min"]) <= np.asarray(stats["position_max"])).all():
        raise DatasetError(
            f"{stats_path}, fields 'position_min' / 'position_max': a minimum exceeds its "
            "maximum; re-run `uwpose normalise`"
        )


def resize_square(image: np.ndarray, size: int) -> np.ndarray:
    """uint8 (H, W, 3) -> (size, size, 3) with INTER_AREA: the one resize of training
    images, evaluation and ``uwpose predict`` (uwpose.inference)."""
    if image.shape[:2] == (size, size):
        return image
    return cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
