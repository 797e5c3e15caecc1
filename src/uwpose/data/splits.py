"""One split of a normalised directory as torch data, without Lightning.

``PoseSplitDataset`` gives an item as the centre crop, a uint8 (3, crop, crop) tensor
(images are memory-mapped; nothing is decoded or scaled per item, the model normalises
on the batch), the position min-max scaled with the training statistics and the
w-first quaternion. ``EpochShuffleSampler`` orders training rows; ``split_loader`` is
evaluation's loader over one split in row order. The training data module
(uwpose.data.module.PoseDataModule) builds on these; evaluation uses them directly, so
that it imports no Lightning.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from uwpose.errors import ConfigError
from uwpose.normalised import STATS_NAME, NormalisedData, PositionScaler


class PoseSplitDataset(Dataset):
    """One split: centre-cropped uint8 images, normalised positions, w-first quaternions."""

    def __init__(self, images: np.ndarray, poses: np.ndarray, scaler: PositionScaler, crop: int):
        size = images.shape[1]
        self.images = images
        self.offset = (size - crop) // 2
        self.crop = crop
        self.positions = scaler.transform(poses[:, :3]).astype(np.float32)
        self.quaternions = np.ascontiguousarray(poses[:, 3:7], dtype=np.float32)

    def __len__(self) -> int:
        return len(self.positions)

    def __getitem__(self, index: int) -> dict[str, Any]:
        o, c = self.offset, self.crop
        patch = self.images[index, o : o + c, o : o + c]
        return {
            "image": torch.from_numpy(np.ascontiguousarray(patch.transpose(2, 0, 1))),
            "position": torch.from_numpy(self.positions[index]),
            "quaternion": torch.from_numpy(self.quaternions[index]),
            "index": index,
        }


class EpochShuffleSampler(Sampler[int]):
    """A random order that depends only on (seed, epoch).

    Lightning calls ``set_epoch`` each epoch, so a run resumed from a checkpoint sees
    the same batches as an uninterrupted one, and the global RNG is left untouched.
    With ``groups`` (a group id per row, e.g. the stereo views of one frame), an epoch
    visits every group once, through one of its rows drawn at random: a stereo-augmented
    dataset then trains for as many steps per epoch as its source. Where every group
    has a single row the order is the plain one.
    """

    def __init__(self, length: int, seed: int, groups: np.ndarray | None = None):
        self.length = length
        self.seed = seed
        self.epoch = 0
        self.members: list[np.ndarray] | None = None
        if groups is not None:
            if len(groups) != length:
                raise ValueError(f"groups: expected {length} group ids, got {len(groups)}")
            _, inverse = np.unique(np.asarray(groups), return_inverse=True)
            order = np.argsort(inverse, kind="stable")
            members = np.split(order, np.flatnonzero(np.diff(inverse[order])) + 1)
            if len(members) < length:
                self.members = members

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length if self.members is None else len(self.members)

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed + self.epoch)
        if self.members is None:
            return iter(torch.randperm(self.length, generator=generator).tolist())
        order = torch.randperm(len(self.members), generator=generator).tolist()
        picks = torch.rand(len(self.members), generator=generator).tolist()
        return iter(int(self.members[g][int(picks[g] * len(self.members[g]))]) for g in order)


def frame_groups(frames: list[dict[str, str]]) -> np.ndarray | None:
    """A group id per row: rows of one (sequence, timestamp) are the views of one frame.

    None where a group holds two rows of one camera: the stamps do not identify frames
    there (a recording without real timestamps), so every row counts on its own.
    """
    keys = np.array([f"{f['sequence']}\0{f['timestamp']}" for f in frames], dtype=object)
    views = {(key, f["camera"]) for key, f in zip(keys, frames, strict=True)}
    if len(views) < len(frames):
        return None
    return np.unique(keys, return_inverse=True)[1]


def check_crop(crop: int, data: NormalisedData) -> int:
    """``crop`` if it fits the stored images; else the ConfigError naming data.crop."""
    size = int(data.stats["image_size"])
    if not 1 <= int(crop) <= size:
        raise ConfigError(
            f"data.crop: expected 1 to the stored image size {size} of "
            f"{data.root / STATS_NAME}, got {crop}"
        )
    return int(crop)


def check_batch_size(batch_size: int) -> int:
    if int(batch_size) < 1:
        raise ConfigError(f"data.batch_size: expected a positive integer, got {batch_size}")
    return int(batch_size)


def split_loader(
    data: NormalisedData, split: str, crop: int, batch_size: int, num_workers: int = 0
) -> DataLoader:
    """An unshuffled loader over ``split`` in row order, every row once (evaluation's)."""
    rows = data.split(split)
    dataset = PoseSplitDataset(rows.images, rows.poses, data.scaler, check_crop(crop, data))
    return DataLoader(
        dataset,
        batch_size=check_batch_size(batch_size),
        num_workers=int(num_workers),
        persistent_workers=int(num_workers) > 0,
        # An own generator: creating the iterator must not advance the global RNG.
        generator=torch.Generator().manual_seed(0),
    )
