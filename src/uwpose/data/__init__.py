"""Training data: Lightning data module over a normalised directory."""

from uwpose.data.module import EpochShuffleSampler, PoseDataModule, PoseSplitDataset
from uwpose.data.photometric import PhotometricAugmentation, parse_augmentation

__all__ = [
    "EpochShuffleSampler",
    "PhotometricAugmentation",
    "PoseDataModule",
    "PoseSplitDataset",
    "parse_augmentation",
]
