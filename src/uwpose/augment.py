"""The augment stage: add the right camera's images to the training split.

For every left-camera training row with a paired right image, the right camera's
pose is T_wr = T_wl * T_lr, with T_lr (the right camera in the left camera's frame)
from the dataset metadata. Validation and test stay left-camera only, so results
of an augmented dataset compare with those of its source.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_dir, check_output_target, require_space, tree_size
from uwpose.dataset import SPLITS, Dataset, DatasetError, Manifest, load_dataset, write_dataset
from uwpose.geometry import Pose, compose_arrays

logger = logging.getLogger(__name__)


def stereo_extrinsic(dataset: Dataset) -> Pose:
    """T_lr from metadata['T_lr'] = {'position': [x, y, z], 'quaternion': [w, x, y, z]}."""
    where = f"{dataset.root / 'metadata.json'}, field 'T_lr'"
    t_lr = dataset.metadata.get("T_lr")
    if not isinstance(t_lr, dict) or "position" not in t_lr or "quaternion" not in t_lr:
        raise DatasetError(f"{where}: expected {{position: [3], quaternion: [w, x, y, z]}}")
    try:
        return Pose(t_lr["position"], t_lr["quaternion"])
    except ValueError as exc:
        raise DatasetError(f"{where}: {exc}") from None


def right_camera_rows(dataset: Dataset) -> Manifest:
    """New manifest rows for the right images of the left-camera training rows."""
    manifest = dataset.manifest
    mask = (
        (manifest.splits == "train") & (manifest.cameras == "left") & (manifest.stereo_images != "")
    )
    if not np.any(mask):
        raise DatasetError(
            f"{dataset.root / 'manifest.csv'}, field 'stereo_image': no training row has a "
            "right image to augment with"
        )
    left = manifest.select(mask)
    positions, quaternions = compose_arrays(
        left.positions, left.quaternions, stereo_extrinsic(dataset)
    )
    return Manifest(
        ids=np.array([f"{i}_right" for i in left.ids], dtype=object),
        timestamps=left.timestamps,
        cameras=np.full(len(left), "right", dtype=object),
        images=left.stereo_images,
        positions=positions,
        quaternions=quaternions,
        splits=left.splits,
        sequences=left.sequences,
        stereo_images=np.full(len(left), "", dtype=object),
    )


def augment_stereo(source: str | Path, out: str | Path, name: str | None = None) -> Dataset:
    check_output_target(out, "--out")
    dataset = load_dataset(source)
    extra = right_camera_rows(dataset)
    manifest = Manifest.concatenate([dataset.manifest, extra])
    metadata = dict(dataset.metadata)
    metadata["name"] = name or f"{dataset.name}_aug"
    metadata["provenance"] = {
        **dict(dataset.metadata.get("provenance", {})),
        "augmented_from": str(Path(source)),
        "augmentation": f"stereo: {len(extra)} right-camera training rows, T_wr = T_wl * T_lr",
    }
    folders = [entry for entry in Path(source).iterdir() if entry.is_dir()]
    require_space(out, sum(tree_size(folder) for folder in folders))  # the copied images
    with atomic_dir(out) as tmp:
        for entry in folders:
            shutil.copytree(entry, tmp / entry.name)
        write_dataset(tmp, manifest, metadata)
    return load_dataset(out)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "augment",
        help="add right-camera images to the training split (T_wr = T_wl * T_lr)",
        description="Stereo augmentation of the seed paper: copy a dataset and add, for every "
        "left-camera training image with a paired right image, a training row for the right "
        "image with pose T_wr = T_wl * T_lr. Validation and test stay left-camera.",
    )
    parser.add_argument("dataset", type=Path, help="source dataset directory")
    parser.add_argument("--out", type=Path, required=True, help="augmented dataset directory")
    parser.add_argument("--name", help="dataset name (default: <source name>_aug)")
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    dataset = augment_stereo(args.dataset, args.out, args.name)
    counts = {s: int(np.sum(dataset.manifest.splits == s)) for s in SPLITS}
    logger.info(f"augmented {dataset.name} -> {args.out}: {counts}")
    return 0
