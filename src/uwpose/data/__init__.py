"""Training and evaluation data over a normalised directory.

``uwpose.data.splits`` (datasets, sampler, evaluation's loader) imports no Lightning;
``PoseDataModule``, the training data module, is imported on first use.
"""

from typing import TYPE_CHECKING, Any

from uwpose.data.photometric import PhotometricAugmentation, parse_augmentation
from uwpose.data.splits import EpochShuffleSampler, PoseSplitDataset, split_loader

if TYPE_CHECKING:
    from uwpose.data.module import PoseDataModule


def __getattr__(name: str) -> Any:
    if name == "PoseDataModule":
        from uwpose.data.module import PoseDataModule

        return PoseDataModule
    raise AttributeError(f"module 'uwpose.data' has no attribute {name!r}")


__all__ = [
    "EpochShuffleSampler",
    "PhotometricAugmentation",
    "PoseDataModule",
    "PoseSplitDataset",
    "parse_augmentation",
    "split_loader",
]
