"""The normalise stage: a dataset directory -> fast, memory-mappable training arrays.

Layout of a normalised directory (docs/architecture.md, "Normalised directory")::

    <normalised>/
      stats.json              image mean/std (training split), position min/max, sizes
      <split>/images.npy      uint8 (N, S, S, 3) RGB, resized to S x S
      <split>/poses.npy       float64 (N, 7) metric pose: px py pz qw qx qy qz (T_wc)
      <split>/frames.csv      id, timestamp, camera, sequence (row order = array order)

Images are stored resized but not cropped or scaled, so the data module crops and
normalises on the fly from a memory map, and the statistics stay exact.

The format and the reader (PositionScaler, load_normalised, resize_square) are the
contract module uwpose.normalised; this stage only writes.
"""

from __future__ import annotations

import csv
import errno
import logging
import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uwpose import log
from uwpose.atomic import (
    atomic_dir,
    check_output_target,
    require_space,
    write_json,
)
from uwpose.dataset import SPLITS, Dataset, DatasetError, dataset_fingerprint, load_dataset
from uwpose.errors import ConfigError
from uwpose.normalised import (
    FORMAT_NAME,
    FORMAT_VERSION,
    STATS_NAME,
    NormalisedData,
    PositionScaler,
    load_normalised,
    resize_square,
)

logger = logging.getLogger(__name__)


def _read_resized(path: Path, size: int) -> np.ndarray:
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise DatasetError(f"{path}: cannot decode image (missing, empty or corrupt)")
    return resize_square(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), size)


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
        progress = log.progress(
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
    logger.info(f"normalised {data.stats['dataset']} -> {args.out} ({counts}; {args.size} px)")
    return 0
