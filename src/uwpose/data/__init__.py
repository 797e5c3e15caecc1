"""Training data: Lightning data module over a normalised directory."""

from uwpose.data.module import EpochShuffleSampler, PoseDataModule, PoseSplitDataset

__all__ = ["EpochShuffleSampler", "PoseDataModule", "PoseSplitDataset"]
