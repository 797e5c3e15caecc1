"""Baselines a pose regressor must beat, from the training split alone.

- mean pose: always predict the training split's mean position and its chordal L2
  mean orientation (scipy ``Rotation.mean``: the rotation nearest, in Frobenius
  norm, to the average rotation matrix; sign-invariant in the quaternions);
- nearest neighbour: predict the pose of the training image whose global descriptor
  is closest in cosine distance (Sattler et al., CVPR 2019: a regressor that does
  not beat image retrieval has learned a lookup table, not geometry).

Descriptors are classic and cheap, computed from the normalised uint8 arrays:
``thumbnail`` (a colour image downsampled by area averaging, zero-mean per image),
``hog`` (a histogram of oriented gradients of a grey thumbnail) or both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from uwpose.errors import ConfigError, DatasetError
from uwpose.geometry import canonical_quat, quat_from_rotation, rotation_from_quat

DESCRIPTORS = ("thumbnail", "hog", "thumbnail+hog")


@dataclass(frozen=True)
class Prediction:
    """Predicted metric positions (N, 3) and unit w-first quaternions (N, 4)."""

    position: np.ndarray
    quaternion: np.ndarray


def mean_pose(train_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean position and chordal L2 mean quaternion (w >= 0) of (N, 7) poses."""
    if len(train_poses) == 0:
        raise DatasetError("mean-pose baseline needs a non-empty training split")
    position = train_poses[:, :3].mean(axis=0)
    quaternion = quat_from_rotation(rotation_from_quat(train_poses[:, 3:7]).mean())
    return position, quaternion


def mean_pose_predict(train_poses: np.ndarray, n: int) -> Prediction:
    position, quaternion = mean_pose(train_poses)
    return Prediction(np.tile(position, (n, 1)), np.tile(quaternion, (n, 1)))


def _unit_rows(features: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(features, axis=1, keepdims=True)
    return features / np.maximum(norm, 1e-12)


def _thumbnail(image: np.ndarray, size: int) -> np.ndarray:
    small = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)
    # Zero-mean per channel: a global brightness or water-colour shift is not a pose cue.
    small -= small.reshape(-1, 3).mean(axis=0)
    return small.ravel()


def _hog_extractor(size: int, cells: int = 8, bins: int = 9) -> Callable[[np.ndarray], np.ndarray]:
    """HOG-like descriptor: per cell of a cells x cells grid, a magnitude-weighted
    histogram of unsigned gradient orientations, L2-normalised per cell (OpenCV 5 has
    no HOGDescriptor in the main modules)."""
    if size < cells:
        raise ConfigError(f"hog_size {size} must be at least the {cells} cells per side")
    edges = np.linspace(0, size, cells + 1).astype(int)
    cell_of = np.repeat(np.arange(cells), np.diff(edges))

    def extract(image: np.ndarray) -> np.ndarray:
        grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        grey = cv2.resize(grey, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)
        gx, gy = cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)
        magnitude = np.hypot(gx, gy)
        orientation = np.mod(np.arctan2(gy, gx), np.pi)  # unsigned: edge direction only
        bin_index = np.minimum((orientation / np.pi * bins).astype(int), bins - 1)
        flat = (cell_of[:, None] * cells + cell_of[None, :]) * bins + bin_index
        hist = np.bincount(flat.ravel(), magnitude.ravel(), cells * cells * bins)
        return _unit_rows(hist.reshape(cells * cells, bins)).ravel()

    return extract


def descriptor_fn(
    kind: str = "thumbnail", thumbnail_size: int = 32, hog_size: int = 64
) -> Callable[[np.ndarray], np.ndarray]:
    """A function from one uint8 RGB image (S, S, 3) to a unit-norm float32 descriptor."""
    if kind not in DESCRIPTORS:
        raise ConfigError(f"nearest-neighbour descriptor {kind!r}: expected one of {DESCRIPTORS}")
    parts: list[Callable[[np.ndarray], np.ndarray]] = []
    if "thumbnail" in kind:
        parts.append(lambda image: _thumbnail(image, thumbnail_size))
    if "hog" in kind:
        parts.append(_hog_extractor(hog_size))

    def describe(image: np.ndarray) -> np.ndarray:
        # Each part unit-normalised so that both weigh the same in the concatenation.
        pieces = [_unit_rows(part(image)[None, :])[0] for part in parts]
        return _unit_rows(np.concatenate(pieces)[None, :])[0].astype(np.float32)

    return describe


def describe_images(images: np.ndarray, describe: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """(N, D) descriptors of (N, S, S, 3) images; reads a memory map one image at a time."""
    return np.stack([describe(np.asarray(image)) for image in images])


def nearest_indices(query: np.ndarray, database: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """Index of the database row of highest cosine similarity to each unit query row."""
    out = np.empty(len(query), dtype=np.int64)
    for start in range(0, len(query), chunk):
        similarity = query[start : start + chunk] @ database.T
        out[start : start + chunk] = np.argmax(similarity, axis=1)
    return out


def nearest_neighbour_predict(
    train_images: np.ndarray,
    train_poses: np.ndarray,
    query_images: np.ndarray,
    descriptor: str = "thumbnail",
    thumbnail_size: int = 32,
    hog_size: int = 64,
) -> tuple[Prediction, np.ndarray]:
    """Poses of the nearest training images, and their training-row indices."""
    if len(train_images) == 0:
        raise DatasetError("nearest-neighbour baseline needs a non-empty training split")
    describe = descriptor_fn(descriptor, thumbnail_size, hog_size)
    database = describe_images(train_images, describe)
    neighbours = nearest_indices(describe_images(query_images, describe), database)
    poses = train_poses[neighbours]
    return Prediction(poses[:, :3].copy(), canonical_quat(poses[:, 3:7])), neighbours
