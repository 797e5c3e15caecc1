"""``PoseDataModule``: training batches from a normalised directory (docs/architecture.md).

Items and the epoch order come from uwpose.data.splits (centre-cropped uint8 images,
positions min-max scaled with the training statistics of stats.json). ``setup("fit")``
opens train and val only: the test split is read by evaluation, once. ``augmentation``
(conf/train/augmentation/, default off) changes the appearance of training batches
only, on the device (uwpose.data.photometric); ``progressive`` (default off) scales the
first epochs' training batches down (uwpose.data.progressive).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader

from uwpose.checkpoint import normalisation_record
from uwpose.data.photometric import augmentation_generator, parse_augmentation
from uwpose.data.progressive import parse_progressive
from uwpose.data.splits import (
    EpochShuffleSampler,
    PoseSplitDataset,
    check_batch_size,
    check_crop,
    frame_groups,
)
from uwpose.dataset import DatasetError
from uwpose.errors import ConfigError
from uwpose.geometry import position_error
from uwpose.normalised import STATS_NAME, NormalisedData, load_normalised

EPOCHS = ("frames", "images")


class PoseDataModule(pl.LightningDataModule):
    def __init__(
        self,
        root: str | os.PathLike,
        crop: int,
        batch_size: int = 32,
        num_workers: int = 0,
        pin_memory: bool = False,
        name: str | None = None,
        seed: int = 0,
        augmentation: Mapping[str, Any] | None = None,
        epoch: str = "frames",
        progressive: Mapping[str, Any] | None = None,
    ):
        super().__init__()
        self.root = root
        self.normalised: NormalisedData = load_normalised(root)
        self.name = name or str(self.normalised.stats.get("dataset", os.path.basename(root)))
        check_crop(crop, self.normalised)
        check_batch_size(batch_size)
        if epoch not in EPOCHS:
            raise ConfigError(f"data.epoch: expected one of {', '.join(EPOCHS)}, got {epoch!r}")
        self.epoch = epoch
        self.crop = int(crop)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.pin_memory = bool(pin_memory)
        self.seed = int(seed)
        self.augmentation = parse_augmentation(augmentation)
        self.progressive = parse_progressive(progressive)
        self._datasets: dict[str, PoseSplitDataset] = {}
        self._groups: dict[str, np.ndarray | None] = {}
        # (trainer, epoch) of the training batches counted so far, and their count.
        self._counted: tuple[Any, int] | None = None
        self._batches = 0

    def require_split(self, split: str) -> None:
        if not self.normalised.has_split(split):
            raise DatasetError(
                f"{self.normalised.root / STATS_NAME}, field 'counts': the {split!r} split "
                f"is empty; training needs 'train' and 'val' rows (model selection uses val)"
            )

    def split_dataset(self, split: str) -> PoseSplitDataset:
        if split not in self._datasets:
            self.require_split(split)
            data = self.normalised.split(split)
            self._datasets[split] = PoseSplitDataset(
                data.images, data.poses, self.normalised.scaler, self.crop
            )
            self._groups[split] = frame_groups(data.frames)
        return self._datasets[split]

    def split_dataloader(self, split: str, shuffle: bool = False) -> DataLoader:
        dataset = self.split_dataset(split)
        groups = self._groups[split] if self.epoch == "frames" else None
        sampler = EpochShuffleSampler(len(dataset), self.seed, groups) if shuffle else None
        rows_per_epoch = len(sampler) if sampler is not None else len(dataset)
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=sampler,
            # Drop a ragged last training batch only where full batches remain.
            drop_last=shuffle and rows_per_epoch >= self.batch_size,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
            # An own generator: creating iterators must not advance the global RNG.
            generator=torch.Generator().manual_seed(self.seed),
        )

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit", "validate"):
            self.split_dataset("train")
            self.split_dataset("val")

    def train_dataloader(self) -> DataLoader:
        return self.split_dataloader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self.split_dataloader("val")

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        """Augment, then resize, training batches (never validation, test or prediction)."""
        trainer = self.trainer
        untouched = self.augmentation is None and self.progressive is None
        if untouched or trainer is None or not trainer.training:
            return batch
        images = batch["image"]
        if self.augmentation is not None:
            generator = augmentation_generator(
                self.seed,
                trainer.current_epoch,
                self._training_batch_index(trainer),
                trainer.global_rank,  # ranks see different images: independent draws
                images.device,
            )
            images = self.augmentation(images, generator)
        if self.progressive is not None:
            images = self.progressive.resize(images, trainer.current_epoch)
        return {**batch, "image": images}

    def _training_batch_index(self, trainer: pl.Trainer) -> int:
        """The index of this training batch in its epoch, counted here.

        The hook has no batch index. The count restarts with each epoch and each
        trainer, so augmentation depends only on (seed, epoch, batch index, rank), as
        the order does on (seed, epoch): a run resumed from an epoch-end checkpoint
        sees the same augmented batches as an uninterrupted one. It follows the
        batches the loader yields, validation ones not counted.
        """
        epoch = trainer.current_epoch
        if self._counted is None or self._counted[0] is not trainer or self._counted[1] != epoch:
            self._counted, self._batches = (trainer, epoch), 0
        index = self._batches
        self._batches += 1
        return index

    def normalisation(self) -> dict[str, Any]:
        """What a checkpoint needs to rebuild preprocessing and de-normalisation."""
        return normalisation_record(self.normalised.stats, self.crop, self.name)

    def mean_position_baseline(self, split: str = "val") -> float:
        """Median error (m) of always predicting the training split's mean position."""
        self.require_split("train")
        self.require_split(split)
        mean = self.normalised.split("train").poses[:, :3].mean(axis=0)
        truth = self.normalised.split(split).poses[:, :3]
        return float(np.median(position_error(truth, np.broadcast_to(mean, truth.shape))))
