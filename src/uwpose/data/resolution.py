"""Low-resolution warm-up: the first training epochs on downscaled crops.

A convolutional network's cost per image grows with its pixels, so epochs on crops of
half the side cost about a quarter of a full-size epoch (less on a CPU, whose small
convolutions run less efficiently). A network with global pooling (every backbone here)
takes any input size, and a downscaled centre crop shows the same field of view, so the
pose each image is labelled with stays true: only the detail is coarser. The last epochs
run at the full crop, which also re-fits the batch-norm statistics to the deployment
resolution (train and test at one resolution: Touvron et al. 2019, "Fixing the
train-test resolution discrepancy"). Validation always sees the full crop, so model
selection and every reported number are at the resolution the model is used at.

Used by ``experiment=cpu224`` (docs/recipe.md, "At the paper's crop"); a callback, so the
data module, the model and the checkpoint do not change.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812 (the PyTorch convention)
from lightning.pytorch.callbacks import Callback

from uwpose.errors import ConfigError


class LowResolutionWarmup(Callback):
    """Train epochs ``0 .. epochs - 1`` on the batch's crops resized to ``crop`` pixels.

    The resize is an area average (antialiased) of the uint8 batch, rounded back to
    uint8, so the model's own normalisation and the photometric augmentation see the
    same dtype and range as at full size.
    """

    def __init__(self, crop: int, epochs: int) -> None:
        if int(crop) < 8:
            raise ConfigError(f"callbacks.low_resolution.crop: expected >= 8 pixels, got {crop}")
        if int(epochs) < 0:
            raise ConfigError(f"callbacks.low_resolution.epochs: expected >= 0, got {epochs}")
        self.crop = int(crop)
        self.epochs = int(epochs)

    def active(self, epoch: int) -> bool:
        return epoch < self.epochs

    def on_train_batch_start(
        self, trainer: Any, pl_module: Any, batch: dict[str, torch.Tensor], batch_idx: int
    ) -> None:
        if not self.active(trainer.current_epoch):
            return
        images = batch["image"]
        if images.shape[-1] <= self.crop:
            raise ConfigError(
                f"callbacks.low_resolution.crop: {self.crop} is not below the training crop "
                f"{images.shape[-1]} (data.crop)"
            )
        batch["image"] = downscale(images, self.crop)


def downscale(images: torch.Tensor, crop: int) -> torch.Tensor:
    """(B, 3, C, C) uint8 -> (B, 3, crop, crop) uint8 by area averaging."""
    small = F.interpolate(images.float(), size=(crop, crop), mode="area")
    return small.round_().clamp_(0, 255).to(torch.uint8)
