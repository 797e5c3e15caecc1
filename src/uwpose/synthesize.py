"""The synthesize stage: novel training views from stereo depth (docs/synthesize.md).

For every left-camera training row with a right image: SGBM disparity with a left-right
consistency check, metric depth from the rectified calibration (z = f b / d), and the
left image re-rendered from ``views_per_pair`` poses offset from the recorded one by
z-buffered forward warping; small holes are inpainted, views with too many holes are
rejected and counted. New rows have the pose T_wc = T_wc_recorded * T_offset and their
provenance in views.csv (uwpose.dataset, "derived views"). Validation and test are copied
untouched; the output is written whole or not at all.

With ``--oracle DIR`` (``uwpose generate SCENARIO --poses OUT/nvs_poses.csv --out DIR``, the
renderer's own images at the same poses) the output also holds quality.json: PSNR and
SSIM of the synthesised views against those renders. With ``--recording RAW`` (the
generator's recording the dataset was ingested from) it also holds nvs_true_poses.csv:
each view at the TRUE pose of its source frame composed with its offset, the poses an
oracle render should be drawn at.

``--oracle-images DIR`` does not synthesise: it copies an already synthesised dataset
with each view's image replaced by the oracle render of the same view (the oracle-views
dataset of the novel-view study, docs/novel_views.md); rows, labels and views.csv stay.
"""

from __future__ import annotations

import csv
import logging
import math
import multiprocessing
import os
import shutil
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from uwpose import image_quality
from uwpose.atomic import (
    atomic_dir,
    atomic_file,
    check_output_target,
    read_json,
    require_space,
    tree_size,
    write_json,
)
from uwpose.config import config_dir, settings_with_overrides
from uwpose.dataset import (
    VIEWS_NAME,
    Dataset,
    DatasetError,
    DerivedViews,
    Manifest,
    load_dataset,
    write_dataset,
    write_views,
)
from uwpose.errors import ConfigError
from uwpose.geometry import Pose, quat_from_rotation
from uwpose.log import progress

logger = logging.getLogger(__name__)

SPLATS = ("nearest", "2x2")
SAMPLINGS = ("bilinear", "splat")
SGBM_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,  # 5 directions
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,  # 3 directions, parallel: ~2x faster
    "hh": cv2.STEREO_SGBM_MODE_HH,  # 8 directions, full-image buffers
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}
INPAINT_METHODS = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}
IMAGE_FOLDER = "images/nvs"  # new images: images/nvs/<sequence>/<id>.png
MASK_FOLDER = "nvs_masks"  # their pixel masks (MASK_MEASURED, MASK_FILLED, MASK_HOLE)
SUMMARY_NAME = "synthesize.json"
QUALITY_NAME = "quality.json"
QUALITY_TABLE = "quality.csv"
ORACLE_POSES = "poses.csv"
POSE_LIST = "nvs_poses.csv"  # the new rows' poses, as `uwpose generate --poses` reads them
# With --recording: each view at its source frame's true pose * T_offset (oracle renders).
TRUE_POSE_LIST = "nvs_true_poses.csv"
STAMP_TOLERANCE_S = 1e-6  # a dataset row and its ground-truth row: the same image stamp
# Mask codes: the pixel came from a left-right consistent disparity, from a filled-in one
# (occlusions, the left band SGBM cannot search), or no source pixel reached it (inpainted).
MASK_MEASURED, MASK_FILLED, MASK_HOLE = 255, 128, 0
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1]  # fastest zlib: 5 % larger than 3, 40 % less CPU
REMAP_COLUMNS = 4096
SOURCE_BITS = 27  # z-buffer key, int32: (distance bin: 4 bits, source pixel index)


# ----------------------------------------------------------------------------- settings


def settings(overrides: Sequence[str] = ()) -> dict[str, Any]:
    """conf/synthesize/default.yaml with ``KEY=VALUE`` overrides; a misspelt key is an error."""
    path = config_dir() / "synthesize" / "default.yaml"
    out = settings_with_overrides(path, overrides, "synthesize")
    _check_settings(out, path)
    return out


def _check_settings(cfg: dict[str, Any], path: Path) -> None:
    def need(ok: bool, key: str, expected: str) -> None:
        if not ok:
            raise ConfigError(f"{path}, key {key!r}: expected {expected}")

    need(int(cfg["views_per_pair"]) >= 1, "views_per_pair", "an integer >= 1")
    for key, value in cfg["envelope"].items():
        need(float(value) >= 0, f"envelope.{key}", "a number >= 0")
    stereo = cfg["stereo"]
    need(stereo["mode"] in SGBM_MODES, "stereo.mode", f"one of {sorted(SGBM_MODES)}")
    need(stereo["min_depth_m"] > 0, "stereo.min_depth_m", "a depth > 0")
    need(
        stereo["block_size"] % 2 == 1 and stereo["block_size"] >= 1,
        "stereo.block_size",
        "an odd number of pixels",
    )
    need(0 <= stereo["min_valid_fraction"] <= 1, "stereo.min_valid_fraction", "0 .. 1")
    need(cfg["warp"]["splat"] in SPLATS, "warp.splat", f"one of {SPLATS}")
    need(cfg["warp"]["sampling"] in SAMPLINGS, "warp.sampling", f"one of {SAMPLINGS}")
    need(cfg["warp"]["depth_tolerance"] > 0, "warp.depth_tolerance", "a fraction > 0")
    need(
        cfg["inpaint"]["method"] in INPAINT_METHODS,
        "inpaint.method",
        f"one of {sorted(INPAINT_METHODS)}",
    )
    need(0 <= cfg["reject"]["max_hole_fraction"] <= 1, "reject.max_hole_fraction", "0 .. 1")


# ----------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class StereoRig:
    """A rectified horizontal pair: one pinhole K for both cameras, right at (+b, 0, 0)."""

    K: np.ndarray
    width: int
    height: int
    baseline: float

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    def rays(self) -> np.ndarray:
        """(H * W, 3) camera-frame rays with z = 1 through the pixel centres (row major)."""
        u, v = np.meshgrid(
            np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64)
        )
        k = self.K
        x = (u - k[0, 2]) / k[0, 0]
        y = (v - k[1, 2]) / k[1, 1]
        return np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=-1)


def stereo_rig(dataset: Dataset) -> StereoRig:
    """The calibration of metadata.json; refuses anything but a rectified horizontal pair
    (the warp uses z = f b / d, true only there)."""
    meta = dataset.metadata
    where = dataset.root / "metadata.json"
    cameras = meta.get("cameras") or {}
    if "left" not in cameras or "right" not in cameras:
        raise DatasetError(f"{where}, field 'cameras': expected 'left' and 'right' calibration")
    left, right = cameras["left"], cameras["right"]
    k_left, k_right = np.asarray(left["K"], float), np.asarray(right["K"], float)
    if k_left.shape != (3, 3) or not np.allclose(k_left, k_right, rtol=1e-6, atol=1e-6):
        raise DatasetError(
            f"{where}, field 'cameras.*.K': expected one K for both cameras (a rectified pair)"
        )
    for name, cam in (("left", left), ("right", right)):
        if np.any(np.abs(np.asarray(cam.get("distortion") or [0.0], float)) > 1e-9):
            raise DatasetError(
                f"{where}, field 'cameras.{name}.distortion': expected zeros (rectified images)"
            )
    t_lr = meta.get("T_lr") or {}
    try:
        pose = Pose(t_lr["position"], t_lr["quaternion"])
    except (KeyError, TypeError, ValueError):
        raise DatasetError(f"{where}, field 'T_lr': expected {{position, quaternion}}") from None
    b = float(pose.position[0])
    off_axis = np.abs(pose.position[1:]).max()
    if pose.quaternion[0] < 1 - 1e-9 or b <= 0 or off_axis > 1e-6 * max(b, 1e-9):
        raise DatasetError(
            f"{where}, field 'T_lr': expected rotation identity and translation "
            f"(+b, 0, 0), got {pose.position.tolist()}, "
            f"{pose.quaternion.tolist()}"
        )
    width, height = int(left["width"]), int(left["height"])
    if width * height >= 1 << SOURCE_BITS:  # the z-buffer's packed keys hold pixel indices
        raise DatasetError(
            f"{where}, field 'cameras.left': {width}x{height} is more than "
            f"{(1 << SOURCE_BITS) - 1} pixels, the most synthesize handles"
        )
    return StereoRig(k_left, width, height, b)


# ----------------------------------------------------------------------------- disparity


def num_disparities(rig: StereoRig, min_depth_m: float) -> int:
    """SGBM's search range for depths down to ``min_depth_m``: a multiple of 16."""
    return max(16, int(math.ceil(rig.fx * rig.baseline / min_depth_m / 16.0)) * 16)


def _matcher(rig: StereoRig, stereo: dict[str, Any]) -> Any:
    block = int(stereo["block_size"])
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num_disparities(rig, stereo["min_depth_m"]),
        blockSize=block,
        P1=8 * block * block,  # OpenCV's advice for one channel
        P2=32 * block * block,
        uniquenessRatio=int(stereo["uniqueness_ratio"]),
        speckleWindowSize=int(stereo["speckle_window"]),
        speckleRange=int(stereo["speckle_range"]),
        mode=SGBM_MODES[stereo["mode"]],
    )


def disparity(
    left_grey: np.ndarray, right_grey: np.ndarray, rig: StereoRig, stereo: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray]:
    """Left disparity (px, float32) and its left-right consistent pixels.

    The right image's disparity comes from the same matcher on the mirrored pair (mirrored,
    the right image is a left one), so no opencv-contrib right matcher is needed."""
    matcher = _matcher(rig, stereo)
    d_left = matcher.compute(left_grey, right_grey).astype(np.float32) / 16.0
    # SGBM leaves its reference image's first numDisparities columns unsearched: for the
    # left image they see what the right camera does not, but the right image's (its right
    # edge, mirrored) see the scene the left image shows. Padding the mirrored pair there
    # with its border moves that band off the image.
    pad = num_disparities(rig, stereo["min_depth_m"])
    mirrored = [
        cv2.copyMakeBorder(np.ascontiguousarray(img[:, ::-1]), 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        for img in (right_grey, left_grey)
    ]
    d_right = matcher.compute(*mirrored)[:, pad:][:, ::-1].astype(np.float32) / 16.0
    h, w = d_left.shape
    x_right = np.rint(np.arange(w, dtype=np.float32)[None, :] - d_left).astype(np.int64)
    inside = (x_right >= 0) & (x_right < w)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    back = d_right[rows, np.clip(x_right, 0, w - 1)]
    consistent = (d_left > 0) & inside & (back > 0)
    consistent &= np.abs(d_left - back) <= stereo["lr_tolerance_px"]
    return d_left, consistent


def fill_disparity(d: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Every invalid pixel takes the smaller (farther) of the nearest valid disparities to
    its left and right in its row: occlusions belong to the background, and the band at
    the left edge that SGBM cannot search continues the surface beside it. Rows without a
    valid pixel take the image's median."""
    h, w = d.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    big = np.float32(np.inf)
    from_left = np.where(left_idx >= 0, d[rows, np.clip(left_idx, 0, w - 1)], big)
    from_right = np.where(right_idx < w, d[rows, np.clip(right_idx, 0, w - 1)], big)
    filled = np.where(valid, d, np.minimum(from_left, from_right))
    return np.where(np.isfinite(filled), filled, np.median(d[valid])).astype(np.float32)


# ----------------------------------------------------------------------------- warping


@dataclass(frozen=True)
class View:
    image: np.ndarray  # (H, W, 3) uint8, holes inpainted
    mask: np.ndarray  # (H, W) uint8: MASK_MEASURED, MASK_FILLED or MASK_HOLE
    hole_fraction: float  # pixels no source pixel reached
    measured_fraction: float  # pixels from a consistent disparity

    @property
    def valid(self) -> np.ndarray:
        return self.mask == MASK_MEASURED


def forward_warp(
    image: np.ndarray,
    points: np.ndarray,
    measured: np.ndarray,
    rig: StereoRig,
    offset: Pose,
    splat: str = "nearest",
    depth_tolerance: float = 0.02,
    sampling: str = "bilinear",
) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffered forward warp of ``image`` (source pixels at camera-frame ``points``,
    (3, H*W) float32) into the camera at ``offset`` (its pose in the source camera's frame).

    Returns the warped image (holes black) and its mask. Each source pixel lands on its
    rounded target pixel (``nearest``) or on the four around it (``2x2``); per target pixel
    the nearest surface wins: candidates within ``depth_tolerance`` (relative) of the
    nearest count as that surface (stereo depth is noisy by a few percent), and among them
    the one closest to the pixel centre. Two ``np.minimum.at``: the nearest depth, then
    packed int32 keys (distance bin, source index) of the candidates on that surface.

    ``sampling``: ``splat`` gives each target pixel its winner's colour (positions rounded
    to whole pixels: up to half a pixel off); ``bilinear`` takes the winner's depth as the
    target pixel's, maps the pixel centre back into the source image and interpolates
    there (the forward warp decides visibility, the backward map the colour)."""
    h, w = rig.height, rig.width
    x, y, z = _to_target(points, offset)
    front = z > 1e-6
    src = np.flatnonzero(front).astype(np.int32)
    z = z[front]
    u = np.float32(rig.K[0, 0]) * x[front] / z + np.float32(rig.K[0, 2])
    v = np.float32(rig.K[1, 1]) * y[front] / z + np.float32(rig.K[1, 2])
    if splat == "nearest":
        corners = [(np.rint(u), np.rint(v))]
    else:
        u0, v0 = np.floor(u), np.floor(v)
        corners = [(u0 + du, v0 + dv) for dv in (0, 1) for du in (0, 1)]
    targets, depths, keys = [], [], []
    for cu, cv in corners:
        inside = (cu >= 0) & (cu < w) & (cv >= 0) & (cv < h)
        du, dv = cu[inside] - u[inside], cv[inside] - v[inside]
        # squared distance to the pixel centre (0 .. 2 px^2) in 16 bins
        dist = np.minimum(du * du + dv * dv, np.float32(2.0)) * np.float32(7.5)
        targets.append(cv[inside].astype(np.int32) * w + cu[inside].astype(np.int32))
        depths.append(z[inside])
        keys.append((dist.astype(np.int32) << SOURCE_BITS) | src[inside])
    target, depth, key = (np.concatenate(parts) for parts in (targets, depths, keys))
    nearest = np.full(h * w, np.inf, dtype=np.float32)
    np.minimum.at(nearest, target, depth)
    surface = depth <= nearest[target] * np.float32(1.0 + depth_tolerance)
    empty = np.iinfo(np.int32).max
    buffer = np.full(h * w, empty, dtype=np.int32)
    np.minimum.at(buffer, target[surface], key[surface])
    reached = buffer != empty
    winner = buffer[reached] & ((1 << SOURCE_BITS) - 1)
    if sampling == "bilinear":
        colours = _resample(
            image, rig, offset, np.flatnonzero(reached), _winner_depth(z, src, winner)
        )
    else:
        colours = image.reshape(-1, image.shape[-1])[winner]
    out = np.zeros((h * w, image.shape[-1]), dtype=np.uint8)
    out[reached] = colours
    mask = np.full(h * w, MASK_HOLE, dtype=np.uint8)
    mask[reached] = np.where(measured[winner], MASK_MEASURED, MASK_FILLED)
    return out.reshape(h, w, -1), mask.reshape(h, w)


def _to_target(points: np.ndarray, offset: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source-frame points (3, N) in the target camera: R_sn^T (P - t_sn), written out per
    component (a BLAS matrix product of (N, 3) by (3, 3) is slower, and its threads fight
    the process's other work on a loaded machine)."""
    r = offset.rotation.as_matrix().astype(np.float32)
    d = [points[i] - np.float32(offset.position[i]) for i in range(3)]
    return tuple(d[0] * r[0, j] + d[1] * r[1, j] + d[2] * r[2, j] for j in range(3))


def _winner_depth(z: np.ndarray, src: np.ndarray, winner: np.ndarray) -> np.ndarray:
    """Target-frame depth of the winning source pixels (``z`` is indexed like ``src``)."""
    lookup = np.zeros(int(src[-1]) + 1 if src.size else 1, dtype=np.float32)
    lookup[src] = z
    return lookup[winner]


def _resample(
    image: np.ndarray, rig: StereoRig, offset: Pose, pixels: np.ndarray, depth: np.ndarray
) -> np.ndarray:
    """Colours of target ``pixels`` (flat indices) at ``depth`` (target frame): their
    points mapped into the source camera, bilinear samples of ``image`` there."""
    k = rig.K.astype(np.float32)
    u = (pixels % rig.width).astype(np.float32)
    v = (pixels // rig.width).astype(np.float32)
    cam = ((u - k[0, 2]) / k[0, 0] * depth, (v - k[1, 2]) / k[1, 1] * depth, depth)
    r = offset.rotation.as_matrix().astype(np.float32)
    t = offset.position.astype(np.float32)
    # T_sn applied to the points: R_sn P + t_sn
    x, y, z = (cam[0] * r[i, 0] + cam[1] * r[i, 1] + cam[2] * r[i, 2] + t[i] for i in range(3))
    map_x = k[0, 0] * x / z + k[0, 2]
    map_y = k[1, 1] * y / z + k[1, 2]
    # remap takes maps of fewer than 32767 columns: lay the list out in rows
    rows = -(-len(pixels) // REMAP_COLUMNS)
    maps = [np.resize(m, rows * REMAP_COLUMNS).reshape(rows, REMAP_COLUMNS) for m in (map_x, map_y)]
    sampled = cv2.remap(image, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return sampled.reshape(-1, image.shape[-1])[: len(pixels)]


def offsets_for(source_id: str, count: int, cfg: dict[str, Any]) -> list[Pose]:
    """The ``count`` offsets of one source frame, uniform in the envelope, seeded by
    (seed, CRC-32 of its id): the same views whatever else the dataset holds."""
    env = cfg["envelope"]
    rng = np.random.default_rng([int(cfg["seed"]), zlib.crc32(source_id.encode())])
    scale = np.array(
        [
            env["lateral_m"],
            env["vertical_m"],
            env["forward_m"],
            env["yaw_deg"],
            env["pitch_deg"],
            env["roll_deg"],
        ],
        float,
    )
    out = []
    for draw in rng.uniform(-1.0, 1.0, size=(count, 6)) * scale:
        # yaw about camera y (down), pitch about x (right), roll about z (forward)
        rotation = Rotation.from_euler("yxz", draw[3:], degrees=True)
        out.append(Pose(draw[:3], quat_from_rotation(rotation)))
    return out


@dataclass(frozen=True)
class PairResult:
    consistent_fraction: float
    views: list[View | None]  # None: rejected (too many holes)


def synthesize_pair(
    left: np.ndarray, right: np.ndarray, rig: StereoRig, offsets: list[Pose], cfg: dict[str, Any]
) -> PairResult:
    """Disparity once, then one warped, inpainted view per offset (None if rejected); no
    views at all when too few disparities are consistent (a textureless pair)."""
    grey_l = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
    grey_r = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY)
    d, consistent = disparity(grey_l, grey_r, rig, cfg["stereo"])
    fraction = float(consistent.mean())
    if fraction < cfg["stereo"]["min_valid_fraction"]:
        return PairResult(fraction, [])
    depth = (rig.fx * rig.baseline) / fill_disparity(d, consistent)
    points = (rig.rays() * depth.reshape(-1, 1)).T.astype(np.float32)  # (3, H * W)
    measured = consistent.ravel()
    views: list[View | None] = []
    for offset in offsets:
        warp = cfg["warp"]
        image, mask = forward_warp(
            left,
            points,
            measured,
            rig,
            offset,
            warp["splat"],
            warp["depth_tolerance"],
            warp["sampling"],
        )
        holes = mask == MASK_HOLE
        hole_fraction = float(holes.mean())
        if hole_fraction > cfg["reject"]["max_hole_fraction"]:
            views.append(None)
            continue
        if holes.any():
            method = INPAINT_METHODS[cfg["inpaint"]["method"]]
            image = cv2.inpaint(image, holes.astype(np.uint8), cfg["inpaint"]["radius_px"], method)
        views.append(View(image, mask, hole_fraction, float((mask == MASK_MEASURED).mean())))
    return PairResult(fraction, views)


# ----------------------------------------------------------------------------- the stage


@dataclass
class Counts:
    pairs: int = 0
    pairs_rejected_textureless: int = 0
    views_made: int = 0
    views_rejected_holes: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def stereo_rows(dataset: Dataset) -> Manifest:
    """The left-camera training rows with a right image: the pairs to synthesise from."""
    m = dataset.manifest
    mask = (m.splits == "train") & (m.cameras == "left") & (m.stereo_images != "")
    if not np.any(mask):
        raise DatasetError(
            f"{dataset.root / 'manifest.csv'}, field 'stereo_image': no left-camera training "
            "row has a right image; synthesize needs stereo pairs (a dataset ingested from a "
            "stereo recording, or its augmented copy)"
        )
    return m.select(mask)


def _read(path: Path, rig: StereoRig) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{path}: not a readable image")
    if image.shape[:2] != (rig.height, rig.width):
        raise DatasetError(
            f"{path}: image is {image.shape[1]}x{image.shape[0]}, the calibration "
            f"(metadata.json cameras) says {rig.width}x{rig.height}"
        )
    return image


_WORKER: dict[str, Any] = {}  # what the pair jobs read: set before the pool forks


def _pair_job(i: int) -> tuple[int, list[tuple[bytes, bytes, float, float] | None] | None]:
    """Synthesise the views of pair ``i`` and encode them (runs in a worker process or
    in-process); None for a textureless pair, None per view rejected for holes."""
    dataset, pairs, rig, cfg = (_WORKER[k] for k in ("dataset", "pairs", "rig", "cfg"))
    left = _read(dataset.image_path(pairs.images[i]), rig)
    right = _read(dataset.image_path(pairs.stereo_images[i]), rig)
    offsets = offsets_for(str(pairs.ids[i]), int(cfg["views_per_pair"]), cfg)
    result = synthesize_pair(left, right, rig, offsets, cfg)
    if not result.views:
        return i, None
    encoded = []
    for view in result.views:
        if view is None:
            encoded.append(None)
            continue
        image, mask = (_png(x) for x in (view.image, view.mask))
        encoded.append((image, mask, view.hole_fraction, view.measured_fraction))
    return i, encoded


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image, PNG_PARAMS)
    if not ok:
        raise OSError("encoding a PNG failed")
    return data.tobytes()


def _pair_results(count: int, workers: int) -> Iterator[tuple[int, Any]]:
    """The pair jobs in order, in ``workers`` processes (fork: they inherit _WORKER)."""
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        yield from map(_pair_job, range(count))
        return
    # OpenCV's thread pool does not survive fork: one thread per worker process instead
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            yield from pool.imap(_pair_job, range(count), chunksize=2)
    finally:
        cv2.setNumThreads(threads)


def _synthesize_into(
    tmp: Path,
    dataset: Dataset,
    cfg: dict[str, Any],
    counts: Counts,
    rejected: list[str],
    workers: int = 1,
) -> tuple[Manifest, DerivedViews]:
    """Write the new images and masks under ``tmp``; returns their rows and views."""
    rig = stereo_rig(dataset)
    pairs = stereo_rows(dataset)
    k = int(cfg["views_per_pair"])
    rows: dict[str, list] = {
        c: [] for c in ("ids", "timestamps", "images", "positions", "quaternions", "sequences")
    }
    views: dict[str, list] = {c: [] for c in ("ids", "source_ids", "positions", "quaternions")}
    extra: dict[str, list[str]] = {"hole_fraction": [], "measured_fraction": [], "mask": []}
    _WORKER.update(dataset=dataset, pairs=pairs, rig=rig, cfg=cfg)
    try:
        results = progress(
            _pair_results(len(pairs), workers), total=len(pairs), desc="synthesize", unit="pair"
        )
        for i, encoded in results:
            ident, sequence = str(pairs.ids[i]), str(pairs.sequences[i])
            counts.pairs += 1
            if encoded is None:
                counts.pairs_rejected_textureless += 1
                rejected.append(ident)
                continue
            source = Pose(pairs.positions[i], pairs.quaternions[i])
            offsets = offsets_for(ident, k, cfg)
            for j, (offset, view) in enumerate(zip(offsets, encoded, strict=True)):
                if view is None:
                    counts.views_rejected_holes += 1
                    continue
                counts.views_made += 1
                image_png, mask_png, hole_fraction, measured_fraction = view
                new_id = f"{ident}_nvs{j}"
                image_rel = f"{IMAGE_FOLDER}/{sequence}/{new_id}.png"
                mask_rel = f"{MASK_FOLDER}/{sequence}/{new_id}.png"
                for rel, data in ((image_rel, image_png), (mask_rel, mask_png)):
                    (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                    (tmp / rel).write_bytes(data)
                pose = source * offset
                for key, value in (
                    ("ids", new_id),
                    ("timestamps", pairs.timestamps[i]),
                    ("images", image_rel),
                    ("positions", pose.position),
                    ("quaternions", pose.quaternion),
                    ("sequences", sequence),
                ):
                    rows[key].append(value)
                for key, value in (
                    ("ids", new_id),
                    ("source_ids", ident),
                    ("positions", offset.position),
                    ("quaternions", offset.quaternion),
                ):
                    views[key].append(value)
                extra["hole_fraction"].append(f"{hole_fraction:.6f}")
                extra["measured_fraction"].append(f"{measured_fraction:.6f}")
                extra["mask"].append(mask_rel)
    finally:
        _WORKER.clear()
    n = len(rows["ids"])
    manifest = Manifest(
        ids=np.array(rows["ids"], dtype=object),
        timestamps=np.array(rows["timestamps"], dtype=np.float64),
        cameras=np.full(n, "left", dtype=object),
        images=np.array(rows["images"], dtype=object),
        positions=np.array(rows["positions"]).reshape(n, 3),
        quaternions=np.array(rows["quaternions"]).reshape(n, 4),
        splits=np.full(n, "train", dtype=object),
        sequences=np.array(rows["sequences"], dtype=object),
    )
    derived = DerivedViews(
        ids=np.array(views["ids"], dtype=object),
        source_ids=np.array(views["source_ids"], dtype=object),
        positions=np.array(views["positions"]).reshape(n, 3),
        quaternions=np.array(views["quaternions"]).reshape(n, 4),
        extra=extra,
    )
    return manifest, derived


def synthesize_dataset(
    source: str | Path,
    out: str | Path,
    overrides: Sequence[str] = (),
    name: str | None = None,
    oracle: str | Path | None = None,
    workers: int = 1,
    recording: str | Path | None = None,
) -> tuple[Dataset, dict[str, Any]]:
    """Copy ``source`` and add its novel training views; returns the new dataset and the
    summary (counts, seconds; quality medians when ``oracle`` is given). ``workers``
    processes synthesise the pairs (the output does not depend on their number).
    ``recording``: the raw recording ``source`` was ingested from; adds
    nvs_true_poses.csv (true_view_poses)."""
    started = time.perf_counter()
    cfg = settings(overrides)
    check_output_target(out, "--out")
    dataset = load_dataset(source)
    stereo_rig(dataset)  # calibration errors before any work
    stereo_rows(dataset)
    if oracle is not None and not (Path(oracle) / ORACLE_POSES).is_file():
        raise DatasetError(
            f"--oracle {oracle}: {ORACLE_POSES} not found (expected the output of "
            "`uwpose generate SCENARIO --poses FILE --out DIR`)"
        )
    if recording is not None:
        _truth_source(Path(recording))  # a recording without exact poses: before any work
    folders = [entry for entry in Path(source).iterdir() if entry.is_dir()]
    require_space(out, sum(tree_size(folder) for folder in folders))  # the copy, at least
    counts, rejected = Counts(), []
    with atomic_dir(out) as tmp:
        for entry in folders:
            shutil.copytree(entry, tmp / entry.name)
        extra, derived = _synthesize_into(tmp, dataset, cfg, counts, rejected, workers)
        if not len(extra):
            raise DatasetError(
                f"{dataset.root}: no view synthesised ({counts.pairs} pairs: "
                f"{counts.pairs_rejected_textureless} with fewer than "
                f"{cfg['stereo']['min_valid_fraction']:.0%} consistent disparities, "
                f"{counts.views_rejected_holes} views over "
                f"{cfg['reject']['max_hole_fraction']:.0%} holes); nothing was written"
            )
        seconds = time.perf_counter() - started
        summary = {
            "source": str(source),
            "settings": cfg,
            "counts": counts.as_dict(),
            "rejected_pairs": rejected,
            "seconds": round(seconds, 3),
            "workers": workers,
            "views_per_second": round(counts.views_made / max(seconds, 1e-9), 3),
        }
        metadata = dict(dataset.metadata)
        metadata["name"] = name or f"{dataset.name}_nvs"
        metadata["provenance"] = {
            **dict(dataset.metadata.get("provenance", {})),
            "synthesized_from": str(Path(source)),
            "synthesis": f"novel views from stereo depth: {counts.views_made} training rows, "
            f"T_wc = T_wc_recorded * T_offset, offsets and sources in {VIEWS_NAME}",
            "synthesis_settings": cfg,
            "synthesis_counts": counts.as_dict(),
        }
        write_dataset(tmp, Manifest.concatenate([dataset.manifest, extra]), metadata)
        write_views(tmp / VIEWS_NAME, derived)
        write_pose_list(tmp / POSE_LIST, extra)
        if recording is not None:
            true = true_view_poses(load_dataset(tmp), Path(recording))
            _write_poses(tmp / TRUE_POSE_LIST, *true)
            summary["true_poses"] = {"recording": str(recording), "file": TRUE_POSE_LIST}
        if oracle is not None:
            quality = measure_quality(load_dataset(tmp), Path(oracle))
            write_quality(tmp, quality)
            summary["quality"] = quality["median"]
        write_json(tmp / SUMMARY_NAME, summary)
    return load_dataset(out), summary


# ----------------------------------------------------------------------------- quality


def write_pose_list(path: Path, rows: Manifest) -> None:
    """id, timestamp, px..qz of the new rows: the pose list for the oracle renders."""
    poses = [Pose(rows.positions[i], rows.quaternions[i]) for i in range(len(rows))]
    _write_poses(path, list(rows.ids), [float(t) for t in rows.timestamps], poses)


def _write_poses(path: Path, ids: list[str], stamps: list[float], poses: list[Pose]) -> None:
    with atomic_file(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["id", "timestamp", "px", "py", "pz", "qw", "qx", "qy", "qz"])
        for ident, stamp, pose in zip(ids, stamps, poses, strict=True):
            values = [float(v) for v in pose.as_vector()]
            writer.writerow([ident, f"{stamp:.9f}", *map(repr, values)])


def _truth_source(recording: Path) -> str:
    """How a generated recording states its exact poses (its scenario.json ``poses``):
    ``ground_truth`` (ground_truth/<pass>.csv; the ingested poses carry tracking noise) or
    ``ingested`` (the ingested poses are the exact ones, as in the EuRoC simulator)."""
    where = recording / "scenario.json"
    if not where.is_file():
        raise DatasetError(
            f"--recording {recording}: no scenario.json (a `uwpose generate` output)"
        )
    poses = read_json(where).get("poses") or {}
    if "ground_truth" in poses:
        return "ground_truth"
    if str(poses.get("ingested", "")).startswith("exact"):
        return "ingested"
    raise DatasetError(
        f"{where}, field 'poses': expected 'ground_truth' or an exact 'ingested' entry, got {poses}"
    )


def _ground_truth(path: Path) -> tuple[np.ndarray, list[Pose]]:
    """A generator's ground_truth/<pass>.csv: stamps (s) and exact left-camera poses."""
    if not path.is_file():
        raise DatasetError(f"{path}: ground truth of the pass not found")
    with open(path, newline="", encoding="utf-8") as handle:
        table = list(csv.DictReader(handle))
    stamps = np.array([float(row["timestamp"]) for row in table])
    poses = [
        Pose(
            [float(row[c]) for c in ("px", "py", "pz")],
            [float(row[c]) for c in ("qw", "qx", "qy", "qz")],
        )
        for row in table
    ]
    return stamps, poses


def true_view_poses(dataset: Dataset, recording: Path) -> tuple[list[str], list[float], list[Pose]]:
    """Each view of ``dataset`` (views.csv) at T_wc_true(source) * T_offset: the exact pose
    of its source frame in the generator's ``recording`` composed with the view's offset.
    The rows' own labels compose the ingested pose instead, which for the tank scenarios
    carries the tracker's noise (3 mm, 0.3 degrees): an oracle render at the label would
    show the scene from where the noise put the camera, not from where it was."""
    if dataset.views is None:
        raise DatasetError(f"{dataset.root}: no {VIEWS_NAME}, no views to pose")
    kind = _truth_source(recording)
    index = {ident: i for i, ident in enumerate(dataset.manifest.ids)}
    truth: dict[str, tuple[np.ndarray, list[Pose]]] = {}
    ids, stamps, poses = [], [], []
    views = dataset.views
    for k, (ident, source_id) in enumerate(zip(views.ids, views.source_ids, strict=True)):
        i = index[source_id]
        stamp = float(dataset.manifest.timestamps[i])
        if kind == "ingested":
            source = Pose(dataset.manifest.positions[i], dataset.manifest.quaternions[i])
        else:
            sequence = str(dataset.manifest.sequences[i])
            if sequence not in truth:
                truth[sequence] = _ground_truth(recording / "ground_truth" / f"{sequence}.csv")
            table_stamps, table_poses = truth[sequence]
            nearest = int(np.argmin(np.abs(table_stamps - stamp)))
            if abs(table_stamps[nearest] - stamp) > STAMP_TOLERANCE_S:
                raise DatasetError(
                    f"{recording / 'ground_truth' / f'{sequence}.csv'}: no row at the stamp "
                    f"{stamp:.9f} s of {source_id} (nearest {table_stamps[nearest]:.9f} s)"
                )
            source = table_poses[nearest]
        ids.append(str(ident))
        stamps.append(stamp)
        poses.append(source * Pose(views.positions[k], views.quaternions[k]))
    return ids, stamps, poses


def oracle_views_dataset(
    source: str | Path, out: str | Path, oracle: str | Path, name: str | None = None
) -> Dataset:
    """Copy the synthesised dataset ``source`` with every view's image replaced by the
    oracle render of the same view id (``uwpose generate SCENARIO --poses
    nvs_true_poses.csv --out ORACLE``): the same rows, labels, splits and views.csv, so a
    model trained on it differs from one trained on ``source`` only by the views' pixels.
    Every view must have a render; the output is written whole or not at all."""
    check_output_target(out, "--out")
    dataset = load_dataset(source)
    if dataset.views is None:
        raise DatasetError(
            f"{dataset.root}: no {VIEWS_NAME} (--oracle-images replaces the views of a "
            "synthesised dataset: run `uwpose synthesize` on the source first)"
        )
    oracle = Path(oracle)
    if not (oracle / ORACLE_POSES).is_file():
        raise DatasetError(
            f"--oracle-images {oracle}: {ORACLE_POSES} not found (expected the output of "
            "`uwpose generate SCENARIO --poses FILE --out DIR`)"
        )
    renders = read_oracle(oracle)
    missing = [ident for ident in dataset.views.ids if ident not in renders]
    if missing:
        raise DatasetError(
            f"--oracle-images {oracle}, {ORACLE_POSES}: no render of {len(missing)} of the "
            f"{len(dataset.views)} views (first: {missing[0]}); expected every id of {VIEWS_NAME}"
        )
    index = {ident: i for i, ident in enumerate(dataset.manifest.ids)}
    root = Path(source)
    require_space(out, tree_size(root))
    with atomic_dir(out) as tmp:
        for entry in root.iterdir():
            copy = shutil.copytree if entry.is_dir() else shutil.copy2
            copy(entry, tmp / entry.name)
        for ident in progress(list(dataset.views.ids), desc="oracle views", unit="view"):
            image = _oracle_image(renders[ident])
            target = tmp / str(dataset.manifest.images[index[ident]])
            if not cv2.imwrite(str(target), image, PNG_PARAMS):
                raise DatasetError(f"{target}: could not write the oracle image")
        metadata = dict(dataset.metadata)
        metadata["name"] = name or f"{dataset.name}_oracle"
        metadata["provenance"] = {
            **dict(dataset.metadata.get("provenance", {})),
            "oracle_images": f"{len(dataset.views)} view images replaced by the renders of "
            f"{oracle} (same ids; labels unchanged)",
        }
        write_dataset(tmp, dataset.manifest, metadata)
    return load_dataset(out)


def read_oracle(oracle: Path) -> dict[str, Path]:
    """id -> image of an oracle folder (`uwpose generate --poses`: poses.csv, images/)."""
    with open(oracle / ORACLE_POSES, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        if "id" not in (reader.fieldnames or []) or "image" not in (reader.fieldnames or []):
            raise DatasetError(f"{oracle / ORACLE_POSES}: expected columns 'id' and 'image'")
        return {row["id"]: oracle / row["image"] for row in reader}


def measure_quality(dataset: Dataset, oracle: Path) -> dict[str, Any]:
    """PSNR and SSIM of every synthesised view with an oracle render: over the pixels from
    consistent disparities (``valid``) and over the whole image; beside them the recorded
    source image itself against the same render (what not warping would give) and, where
    the oracle also rendered the source pose, the source against that (the floor set by
    sensor noise, specks and JPEG, which the warp cannot remove)."""
    if dataset.views is None:
        raise DatasetError(f"{dataset.root}: no {VIEWS_NAME}, nothing to measure")
    renders = read_oracle(oracle)
    index = {ident: i for i, ident in enumerate(dataset.manifest.ids)}
    masks = dict(zip(dataset.views.ids, dataset.views.extra.get("mask", []), strict=False))
    table = []
    for ident, source_id in zip(dataset.views.ids, dataset.views.source_ids, strict=True):
        if ident not in renders:
            continue
        truth = _oracle_image(renders[ident])
        view = cv2.imread(str(dataset.image_path(dataset.manifest.images[index[ident]])))
        source = cv2.imread(str(dataset.image_path(dataset.manifest.images[index[source_id]])))
        valid = cv2.imread(str(dataset.root / masks[ident]), cv2.IMREAD_GRAYSCALE)
        valid = valid == MASK_MEASURED
        row = {
            "id": ident,
            "source_id": source_id,
            "psnr_valid": image_quality.psnr(view, truth, valid),
            "psnr_image": image_quality.psnr(view, truth),
            "ssim_valid": image_quality.ssim(view, truth, valid),
            "ssim_image": image_quality.ssim(view, truth),
            "valid_fraction": float(valid.mean()),
            "unwarped_psnr_image": image_quality.psnr(source, truth),
            "unwarped_ssim_image": image_quality.ssim(source, truth),
        }
        if source_id in renders:
            at_source = _oracle_image(renders[source_id])
            row["floor_psnr_image"] = image_quality.psnr(source, at_source)
            row["floor_ssim_image"] = image_quality.ssim(source, at_source)
        table.append(row)
    if not table:
        raise DatasetError(
            f"--oracle {oracle}: none of the {len(dataset.views)} synthesised "
            f"views has a render there (ids of {VIEWS_NAME})"
        )
    columns = [c for c in table[0] if c not in ("id", "source_id")]
    median = {}
    for c in columns:
        values = np.array([row[c] for row in table if c in row], dtype=np.float64)
        median[c] = float(np.median(values[np.isfinite(values)])) if values.size else None
    return {"oracle": str(oracle), "views": len(table), "median": median, "table": table}


def _oracle_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError(f"{path}: oracle image missing or unreadable")
    return image


def write_quality(root: Path, quality: dict[str, Any]) -> None:
    table = quality["table"]
    columns = list(dict.fromkeys(c for row in table for c in row))
    with atomic_file(root / QUALITY_TABLE) as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        for row in table:
            writer.writerow(
                {c: (f"{v:.6f}" if isinstance(v, float) else v) for c, v in row.items()}
            )
    write_json(
        root / QUALITY_NAME,
        {k: v for k, v in quality.items() if k != "table"} | {"table": QUALITY_TABLE},
    )


# ----------------------------------------------------------------------------- verb


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "synthesize",
        help="add novel training views rendered from stereo depth (offset poses)",
        description="Copy a dataset and add, for every left-camera training image with a "
        "right image, views from poses offset from the recorded one (conf/synthesize/default.yaml: "
        "envelope), rendered by forward-warping the left image with its SGBM stereo depth. "
        "New rows: pose T_wc_recorded * T_offset, provenance in views.csv. Validation and "
        "test are copied untouched.",
    )
    parser.add_argument("dataset", type=Path, help="source dataset directory (stereo)")
    parser.add_argument("--out", type=Path, required=True, help="output dataset directory")
    parser.add_argument("--name", help="dataset name (default: <source name>_nvs)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of conf/synthesize/default.yaml, e.g. views_per_pair=8 (repeatable)",
    )
    parser.add_argument("--workers", type=int, default=0, help="processes (default: all cores)")
    parser.add_argument(
        "--oracle",
        type=Path,
        help="renders of the same poses (`uwpose generate SCENARIO --poses OUT/nvs_poses.csv`): "
        "adds quality.json (PSNR, SSIM against them)",
    )
    parser.add_argument(
        "--recording",
        type=Path,
        help="the `uwpose generate` recording DATASET was ingested from: adds "
        f"{TRUE_POSE_LIST}, each view at its source frame's true pose * offset",
    )
    parser.add_argument(
        "--oracle-images",
        type=Path,
        metavar="ORACLE",
        help="no synthesis: copy the synthesised DATASET with each view's image replaced by "
        "ORACLE's render of the same id (`uwpose generate SCENARIO --poses FILE --out ORACLE`)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    if args.oracle_images is not None:
        if args.set or args.oracle or args.recording:
            raise ConfigError(
                "--oracle-images copies a synthesised dataset: --set, --oracle and "
                "--recording do not apply"
            )
        data = oracle_views_dataset(args.dataset, args.out, args.oracle_images, args.name)
        logger.info(
            f"oracle views {data.name} -> {args.out}: {len(data.views)} view images "
            f"replaced by the renders of {args.oracle_images}"
        )
        return 0
    workers = args.workers if args.workers > 0 else len(os.sched_getaffinity(0))
    dataset, summary = synthesize_dataset(
        args.dataset, args.out, args.set, args.name, args.oracle, workers, args.recording
    )
    c = summary["counts"]
    logger.info(
        f"synthesized {dataset.name} -> {args.out}: {c['views_made']} views from {c['pairs']} "
        f"pairs ({c['pairs_rejected_textureless']} pairs rejected as textureless, "
        f"{c['views_rejected_holes']} views rejected for holes), "
        f"{summary['views_per_second']:.1f} views/s"
    )
    if "quality" in summary:
        q = summary["quality"]
        logger.info(
            f"  against the oracle: median PSNR {q['psnr_valid']:.2f} dB (valid pixels), "
            f"{q['psnr_image']:.2f} dB (image); SSIM {q['ssim_valid']:.3f}, "
            f"{q['ssim_image']:.3f}"
        )
    return 0
