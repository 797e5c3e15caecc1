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

- DenseVLAD retrieval (Torii et al., CVPR 2015; the retrieval method Sattler et al.
  compared regressors with): RootSIFT on a dense grid at several scales, a vocabulary
  learned by k-means on the training split, VLAD with intra-normalisation, PCA
  whitening learned on the training split, then the same cosine nearest neighbour.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np

from uwpose.config import config_dir, settings_with_overrides
from uwpose.errors import ConfigError, DatasetError
from uwpose.geometry import canonical_quat, quat_from_rotation, rotation_from_quat

DESCRIPTORS = ("thumbnail", "hog", "thumbnail+hog")


@dataclass(frozen=True)
class Prediction:
    """Predicted metric positions (N, 3) and unit w-first quaternions (N, 4)."""

    position: np.ndarray
    quaternion: np.ndarray


@dataclass(frozen=True)
class Retrieval:
    """A retrieval baseline's answer: poses, the neighbours' training rows, what it cost."""

    prediction: Prediction
    neighbours: np.ndarray
    fit_s: float  # describing the database (and learning what the descriptor learns)
    ms_per_query: float  # describing one query image and searching the database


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


# A fitted retrieval method: a describer of images ((N, S, S, 3) -> unit rows (N, D)) and
# the described training images, the database.
Describer = Callable[[np.ndarray], np.ndarray]
Fit = Callable[[np.ndarray], tuple[Describer, np.ndarray]]


def retrieve(
    fit: Fit, train_images: np.ndarray, train_poses: np.ndarray, queries: Mapping[str, np.ndarray]
) -> dict[str, Retrieval]:
    """Per query set, the poses of the nearest training images; the method is fitted once."""
    if len(train_images) == 0:
        raise DatasetError("a retrieval baseline needs a non-empty training split")
    start = time.perf_counter()
    describe, database = fit(np.asarray(train_images))
    fit_s = time.perf_counter() - start
    out = {}
    for name, images in queries.items():
        start = time.perf_counter()
        rows = nearest_indices(describe(np.asarray(images)), database)
        query_ms = 1000.0 * (time.perf_counter() - start) / max(len(images), 1)
        poses = train_poses[rows]
        prediction = Prediction(poses[:, :3].copy(), canonical_quat(poses[:, 3:7]))
        out[name] = Retrieval(prediction, rows, fit_s, query_ms)
    return out


def thumbnail_fit(
    descriptor: str = "thumbnail", thumbnail_size: int = 32, hog_size: int = 64
) -> Fit:
    """Retrieval by a classic global descriptor (``descriptor_fn``): nothing to learn."""
    describe_one = descriptor_fn(descriptor, thumbnail_size, hog_size)

    def fit(train_images: np.ndarray) -> tuple[Describer, np.ndarray]:
        def describe(images: np.ndarray) -> np.ndarray:
            return describe_images(images, describe_one)

        return describe, describe(train_images)

    return fit


def nearest_neighbour_predict(
    train_images: np.ndarray,
    train_poses: np.ndarray,
    query_images: np.ndarray,
    descriptor: str = "thumbnail",
    thumbnail_size: int = 32,
    hog_size: int = 64,
) -> Retrieval:
    """Poses of the nearest training images by a classic global descriptor."""
    fit = thumbnail_fit(descriptor, thumbnail_size, hog_size)
    return retrieve(fit, train_images, train_poses, {"query": query_images})["query"]


# --- DenseVLAD ------------------------------------------------------------------------


@dataclass(frozen=True)
class DenseVladConfig:
    """The ``densevlad`` block of conf/baselines/default.yaml (its defaults live there)."""

    vocabulary: int  # visual words (k-means centres)
    step: int  # grid spacing of the dense keypoints, pixels
    bins: tuple[int, ...]  # SIFT spatial bin widths, pixels (4 x 4 bins): one grid per scale
    sample: int  # descriptors the vocabulary is learned from (drawn from the training split)
    iterations: int  # k-means iterations
    pca_dim: int  # whitened dimensions kept (at most the training images - 1)
    max_size: int  # larger images are area-downsampled to this side first (cost ~ area)
    seed: int

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> DenseVladConfig:
        names = {f.name for f in fields(cls)}
        unknown, missing = sorted(set(values) - names), sorted(names - set(values))
        if unknown or missing:
            raise ConfigError(
                f"baselines.densevlad: unknown keys {unknown}, missing keys {missing}; "
                f"expected {sorted(names)}"
            )
        cfg = cls(**{**values, "bins": tuple(int(b) for b in values["bins"])})
        if min(cfg.vocabulary, cfg.step, cfg.sample, cfg.iterations, cfg.pca_dim, cfg.max_size) < 1:
            raise ConfigError(f"baselines.densevlad: every count must be >= 1, got {cfg}")
        if not cfg.bins or min(cfg.bins) < 1:
            raise ConfigError(f"baselines.densevlad.bins: expected widths >= 1 px, got {cfg.bins}")
        return cfg


def _grid(shape: tuple[int, int], step: int, bins: tuple[int, ...]) -> list[cv2.KeyPoint]:
    """Keypoints every ``step`` pixels, one grid per bin width, whose 4 x 4-bin window
    lies inside the image."""
    height, width = shape
    points = []
    for bin_px in bins:
        # OpenCV's SIFT bins are 1.5 x the keypoint size wide (3 x its scale, size / 2).
        size, margin = bin_px / 1.5, 2 * bin_px
        for y in range(margin, height - margin + 1, step):
            points += [cv2.KeyPoint(float(x), float(y), size)
                       for x in range(margin, width - margin + 1, step)]  # fmt: skip
    if not points:
        raise ConfigError(
            f"baselines.densevlad.bins {bins}: no 4 x 4-bin window fits a {width}x{height} image"
        )
    return points


def dense_root_sift(images: np.ndarray, cfg: DenseVladConfig) -> list[np.ndarray]:
    """Per image, (M, 128) RootSIFT descriptors (L1-normalised, square-rooted) on the grid."""
    height, width = images.shape[1:3]
    scale = min(1.0, cfg.max_size / max(height, width))
    shape = (round(height * scale), round(width * scale))
    sift, grid = cv2.SIFT_create(), _grid(shape, cfg.step, cfg.bins)
    out = []
    for image in images:
        grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        if scale < 1.0:
            grey = cv2.resize(grey, shape[::-1], interpolation=cv2.INTER_AREA)
        _, descriptors = sift.compute(grey, grid)
        descriptors = descriptors.astype(np.float32)
        descriptors /= np.maximum(descriptors.sum(axis=1, keepdims=True), 1e-12)
        out.append(np.sqrt(descriptors))
    return out


def _vlad(descriptors: np.ndarray, words: np.ndarray) -> np.ndarray:
    """Intra-normalised VLAD: per word, the summed residuals, L2 per word, then overall."""
    distances = (words**2).sum(axis=1)[None, :] - 2.0 * descriptors @ words.T
    assignment = np.zeros((len(descriptors), len(words)), dtype=np.float32)
    assignment[np.arange(len(descriptors)), np.argmin(distances, axis=1)] = 1.0
    residuals = assignment.T @ descriptors - assignment.sum(axis=0)[:, None] * words
    return _unit_rows(_unit_rows(residuals).reshape(1, -1))[0]


def _vocabulary(descriptor_sets: list[np.ndarray], cfg: DenseVladConfig) -> np.ndarray:
    """k-means words of a sample spread over every training image."""
    rng = np.random.default_rng(cfg.seed)
    per_image = max(1, -(-cfg.sample // len(descriptor_sets)))  # ceil
    drawn = [d[rng.choice(len(d), min(per_image, len(d)), replace=False)] for d in descriptor_sets]
    sample = np.ascontiguousarray(np.concatenate(drawn)[: cfg.sample])
    if len(sample) < cfg.vocabulary:
        raise ConfigError(
            f"baselines.densevlad.vocabulary {cfg.vocabulary}: only {len(sample)} "
            "descriptors to learn it from"
        )
    cv2.setRNGSeed(cfg.seed)  # k-means++ seeding draws from OpenCV's global generator
    criteria = (cv2.TERM_CRITERIA_MAX_ITER + cv2.TERM_CRITERIA_EPS, cfg.iterations, 1e-4)
    _, _, words = cv2.kmeans(sample, cfg.vocabulary, None, criteria, 1, cv2.KMEANS_PP_CENTERS)
    return words


@dataclass(frozen=True)
class DenseVlad:
    """A fitted DenseVLAD encoder: vocabulary and PCA whitening of the training split."""

    words: np.ndarray  # (K, 128)
    mean: np.ndarray  # (K * 128,) mean training VLAD
    projection: np.ndarray  # (K * 128, d) principal axes divided by their spread

    @classmethod
    def fit(cls, descriptor_sets: list[np.ndarray], cfg: DenseVladConfig) -> DenseVlad:
        if len(descriptor_sets) < 2:
            raise DatasetError("DenseVLAD baseline needs at least two training images")
        words = _vocabulary(descriptor_sets, cfg)
        vlads = np.stack([_vlad(d, words) for d in descriptor_sets])
        mean = vlads.mean(axis=0)
        _, spread, axes = np.linalg.svd(vlads - mean, full_matrices=False)
        keep = min(cfg.pca_dim, len(descriptor_sets) - 1)
        # Whitening: each kept axis divided by its standard deviation, regularised so that
        # near-empty axes are not blown up into noise.
        std = spread[:keep] / np.sqrt(len(descriptor_sets) - 1)
        projection = axes[:keep].T / (std + 1e-3 * std[0])
        return cls(words, mean, projection.astype(np.float32))

    def encode(self, descriptor_sets: list[np.ndarray]) -> np.ndarray:
        """(N, d) unit-norm whitened DenseVLAD vectors of N images' descriptor sets."""
        vlads = np.stack([_vlad(d, self.words) for d in descriptor_sets])
        return _unit_rows((vlads - self.mean) @ self.projection)


def densevlad_fit(cfg: DenseVladConfig) -> Fit:
    """Retrieval by whitened DenseVLAD: vocabulary and whitening learned on the database."""

    def fit(train_images: np.ndarray) -> tuple[Describer, np.ndarray]:
        train_sets = dense_root_sift(train_images, cfg)
        encoder = DenseVlad.fit(train_sets, cfg)

        def describe(images: np.ndarray) -> np.ndarray:
            return encoder.encode(dense_root_sift(images, cfg))

        return describe, encoder.encode(train_sets)

    return fit


def densevlad_predict(
    train_images: np.ndarray,
    train_poses: np.ndarray,
    query_images: np.ndarray,
    cfg: DenseVladConfig,
) -> Retrieval:
    """Poses of the nearest training images by whitened DenseVLAD."""
    return retrieve(densevlad_fit(cfg), train_images, train_poses, {"query": query_images})["query"]


# --- every baseline of one query split ------------------------------------------------

METHODS = ("mean_pose", "nearest_neighbour", "densevlad")  # the order of every table
# How figures and CSVs name each method (the predictor column of error_cdf.csv).
LABELS = {
    "mean_pose": "mean pose",
    "nearest_neighbour": "nearest neighbour",
    "densevlad": "DenseVLAD",
}


@dataclass(frozen=True)
class BaselineAnswer:
    """One baseline's (N, 7) poses on a query split, the training rows it retrieved (None
    for the mean pose) and the JSON fields that describe it."""

    poses: np.ndarray
    train_rows: np.ndarray | None
    info: dict[str, Any]


def _answer(found: Retrieval, **info: Any) -> BaselineAnswer:
    poses = np.concatenate([found.prediction.position, found.prediction.quaternion], axis=1)
    # "inference_ms_per_image": the report's Details column, what one query costs here.
    timing = {"fit_s": found.fit_s, "inference_ms_per_image": found.ms_per_query}
    return BaselineAnswer(poses, found.neighbours, {**info, **timing})


def compute(
    train_images: np.ndarray,
    train_poses: np.ndarray,
    queries: Mapping[str, np.ndarray],
    settings: Mapping[str, Any],
) -> dict[str, dict[str, BaselineAnswer]]:
    """query split -> method -> answer, for every baseline that ``settings`` (the keys of
    conf/baselines/default.yaml) enables; each retrieval is fitted once for all query splits."""
    mean_position, mean_quaternion = mean_pose(train_poses)
    mean_info = {"position": mean_position.tolist(), "quaternion": mean_quaternion.tolist()}
    out = {
        split: {"mean_pose": BaselineAnswer(
            np.tile(np.concatenate([mean_position, mean_quaternion]), (len(images), 1)),
            None,
            mean_info,
        )}
        for split, images in queries.items()
    }  # fmt: skip
    nn = settings["nearest_neighbour"]
    methods = {"nearest_neighbour": (thumbnail_fit(**nn), nn["descriptor"])}
    vlad = dict(settings["densevlad"])
    if vlad.pop("enabled"):
        methods["densevlad"] = (densevlad_fit(DenseVladConfig.from_dict(vlad)), "densevlad")
    for method, (fit, descriptor) in methods.items():
        for split, found in retrieve(fit, train_images, train_poses, queries).items():
            out[split][method] = _answer(found, descriptor=descriptor)
    return out


def settings(overrides: Sequence[str] = ()) -> dict[str, Any]:
    """conf/baselines/default.yaml with ``KEY=VALUE`` overrides; a misspelt key is an error."""
    out = settings_with_overrides(
        config_dir() / "baselines" / "default.yaml", overrides, "baseline"
    )
    thumbnail_fit(**out["nearest_neighbour"])  # checked here, not at the first query
    vlad = {k: v for k, v in out["densevlad"].items() if k != "enabled"}
    DenseVladConfig.from_dict(vlad)
    return out
