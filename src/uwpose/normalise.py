"""The normalise stage: a dataset directory -> fast, memory-mappable training arrays.

Layout of a normalised directory (docs/architecture.md, "Normalised directory")::

    <normalised>/
      stats.json              image mean/std (training split), position min/max, sizes
      <split>/images.npy      uint8 (N, S, S, 3) RGB, resized to S x S
      <split>/poses.npy       float64 (N, 7) metric pose: px py pz qw qx qy qz (T_wc)
      <split>/frames.csv      id, timestamp, camera, sequence (row order = array order)

Images are stored resized but not cropped or scaled, so the data module crops and
normalises on the fly from a memory map, and the statistics stay exact.
"""

from __future__ import annotations

import csv
import errno
import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from uwpose.atomic import (
    atomic_dir,
    check_output_target,
    read_json,
    require_space,
    write_json,
)
from uwpose.dataset import SPLITS, Dataset, DatasetError, dataset_fingerprint, load_dataset
from uwpose.errors import ConfigError

FORMAT_NAME = "uwpose-normalised"
FORMAT_VERSION = 1
STATS_NAME = "stats.json"
ZERO_RANGE_EPS = 1e-9


@dataclass(frozen=True)
class PositionScaler:
    """Per-axis min-max scaling of positions to [-1, 1] with an exact inverse.

    An axis whose training range is (near) zero is only shifted, not scaled, so it
    maps to -1 and back without dividing by zero.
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


def _read_resized(path: Path, size: int) -> np.ndarray:
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise DatasetError(f"{path}: cannot decode image (missing, empty or corrupt)")
    return resize_square(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), size)


def resize_square(image: np.ndarray, size: int) -> np.ndarray:
    """uint8 (H, W, 3) -> (size, size, 3) with INTER_AREA: the one resize of training
    images, evaluation and ``uwpose predict`` (uwpose.inference)."""
    if image.shape[:2] == (size, size):
        return image
    return cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)


def _images_bytes(counts: dict[str, int], size: int) -> int:
    """What the images.npy files of every split take: N x S x S x 3 bytes."""
    return sum(counts.values()) * size * size * 3


def _preallocate(fd: int, nbytes: int) -> None:
    """Reserve ``nbytes`` for the file (where the platform can: not on macOS)."""
    fallocate = getattr(os, "posix_fallocate", None)
    if fallocate is not None:
        fallocate(fd, 0, nbytes)


def _write_images(path: Path, images: Iterable[np.ndarray], count: int, size: int) -> None:
    """Write ``count`` uint8 (S, S, 3) images as one .npy file, through a file object.

    Not through a writable memory map: on a full disk a store into a mapped page kills
    the process with SIGBUS, no message and no clean-up. The file is preallocated, so a
    full disk fails here at once as an OSError (ENOSPC), before any image is decoded."""
    header = {"descr": "|u1", "fortran_order": False, "shape": (count, size, size, 3)}
    with open(path, "wb") as handle:
        np.lib.format.write_array_header_1_0(handle, header)
        handle.flush()
        try:
            _preallocate(handle.fileno(), handle.tell() + count * size * size * 3)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                raise  # ENOSPC: reported by uwpose.atomic with the output's path
        written = 0
        for image in images:
            handle.write(np.ascontiguousarray(image, dtype=np.uint8).data)
            written += 1
    if written != count:
        raise DatasetError(f"{path}: wrote {written} images, expected {count}")


def _write_split(dataset: Dataset, split: str, size: int, out: Path, workers: int) -> np.ndarray:
    rows = dataset.split(split)
    directory = out / split
    directory.mkdir()
    paths = [dataset.image_path(rel) for rel in rows.images]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = pool.map(lambda p: _read_resized(p, size), paths)
        progress = tqdm(
            results, total=len(paths), desc=f"normalise {dataset.name}/{split}", unit="img"
        )
        _write_images(directory / "images.npy", progress, len(paths), size)
    images = np.load(directory / "images.npy", mmap_mode="r")  # complete: read-only is safe
    poses = np.concatenate([rows.positions, rows.quaternions], axis=1)
    np.save(directory / "poses.npy", poses)
    with open(directory / "frames.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["id", "timestamp", "camera", "sequence"])
        for i in range(len(rows)):
            writer.writerow(
                [rows.ids[i], f"{rows.timestamps[i]:.9f}", rows.cameras[i], rows.sequences[i]]
            )
    return np.asarray(images)


def _channel_stats(images: np.ndarray, chunk: int = 256) -> tuple[list[float], list[float]]:
    """Per-channel mean and std of uint8 RGB images on the [0, 1] scale."""
    total = np.zeros(3)
    total_sq = np.zeros(3)
    count = 0
    for start in range(0, len(images), chunk):
        block = images[start : start + chunk].reshape(-1, 3).astype(np.float64) / 255.0
        total += block.sum(axis=0)
        total_sq += np.square(block).sum(axis=0)
        count += len(block)
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean**2, 0.0))
    return mean.tolist(), np.maximum(std, 1e-6).tolist()


def normalise_dataset(
    source: str | os.PathLike, out: str | os.PathLike, size: int = 256, workers: int = 2
) -> NormalisedData:
    """Resize every image to ``size`` x ``size``, fit statistics on the training split."""
    if size < 8:
        raise ConfigError(f"--size must be at least 8 pixels, got {size}")
    check_output_target(out, "--out")
    dataset = load_dataset(source)
    train = dataset.split("train")
    if len(train) == 0:
        raise DatasetError(f"{dataset.root / 'manifest.csv'}, field 'split': no 'train' rows")
    scaler = PositionScaler.fit(train.positions)
    counts = {split: int(np.sum(dataset.manifest.splits == split)) for split in SPLITS}
    require_space(out, _images_bytes(counts, size))
    with atomic_dir(out) as tmp:
        image_mean = image_std = None
        for split in SPLITS:
            if counts[split] == 0:
                continue
            images = _write_split(dataset, split, size, tmp, workers)
            if split == "train":
                image_mean, image_std = _channel_stats(images)
            del images
        stats = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "dataset": dataset.name,
            "source": str(Path(source)),
            "source_fingerprint": dataset_fingerprint(dataset.root),
            "image_size": size,
            "image_channels": "RGB",
            "image_mean": image_mean,
            "image_std": image_std,
            "image_stats_scale": "pixel / 255, training split",
            "position_min": scaler.minimum.tolist(),
            "position_max": scaler.maximum.tolist(),
            "position_scaling": "p_norm = (p - min) / ((max - min) / 2) - 1, training split",
            "counts": counts,
            "metadata": dataset.metadata,
        }
        write_json(tmp / STATS_NAME, stats)
    return load_normalised(out)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "normalise",
        help="resize images, fit training-split image and position statistics",
        description="Turn a dataset directory into memory-mappable uint8 arrays resized to "
        "SIZE x SIZE, with the training split's per-channel image mean/std and per-axis "
        "position min/max saved in stats.json (the data module crops and normalises).",
    )
    parser.add_argument("dataset", type=Path, help="dataset directory (output of ingest/augment)")
    parser.add_argument("--out", type=Path, required=True, help="normalised output directory")
    parser.add_argument("--size", type=int, default=256, help="resize to SIZE x SIZE (default 256)")
    parser.add_argument("--workers", type=int, default=2, help="decoding threads (default 2)")
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    data = normalise_dataset(args.dataset, args.out, size=args.size, workers=args.workers)
    counts = ", ".join(f"{k} {v}" for k, v in data.stats["counts"].items())
    print(f"normalised {data.stats['dataset']} -> {args.out} ({counts}; {args.size} px)")
    return 0
