"""Progressive resizing of training batches (``data.progressive``; off by default).

A convolution's work grows with the pixels it sees, so the first epochs, which learn
coarse features, can see the crop scaled down and the last ones see it at full size
(fast.ai's progressive resizing; Howard, DAWNBench 2018). Measure before using it: on a
2-core AVX2 CPU the demo's schedule kept 0.85 of the step time and cost accuracy
(docs/recipe.md, "Progressive resizing"; benchmarks/bench_progressive.py). The whole crop is
resized, never cropped further: the field of view, and so the camera the label
describes, stays the same. The side grows linearly from ``scale`` times the crop at the
first epoch to the crop at epoch ``epochs``; every later epoch, validation, test and
prediction see the crop itself. The backbones end in global pooling, so every side works.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from uwpose.errors import ConfigError

MIN_SIDE = 16  # px: a ResNet's stride-32 map is then still 1 x 1
KEYS = ("scale", "epochs")


@dataclass(frozen=True)
class ProgressiveResize:
    scale: float  # the first epoch's side as a fraction of the crop
    epochs: int  # epochs of growth; from this epoch on the images keep the crop's size

    def side(self, epoch: int, crop: int) -> int:
        """The side of epoch ``epoch``'s training images (even, from MIN_SIDE to ``crop``)."""
        if epoch >= self.epochs:
            return crop
        fraction = self.scale + (1.0 - self.scale) * epoch / self.epochs
        return min(crop, max(MIN_SIDE, 2 * round(crop * fraction / 2)))

    def resize(self, images: torch.Tensor, epoch: int) -> torch.Tensor:
        """uint8 (B, C, S, S) -> uint8 (B, C, s, s), antialiased; unchanged at full size."""
        crop = images.shape[-1]
        side = self.side(epoch, crop)
        if side == crop:
            return images
        small = F.interpolate(
            images.float(), size=(side, side), mode="bilinear", antialias=True, align_corners=False
        )
        return small.round_().clamp_(0, 255).to(images.dtype)

    def pixel_fraction(self, max_epochs: int, crop: int) -> float:
        """Training pixels over ``max_epochs`` relative to every epoch at the crop."""
        sides = [self.side(epoch, crop) for epoch in range(max_epochs)]
        return sum(side * side for side in sides) / (max_epochs * crop * crop)


def parse_progressive(config: Mapping[str, Any] | None) -> ProgressiveResize | None:
    """``data.progressive`` -> ProgressiveResize, or None (null: every epoch at the crop)."""
    if config is None:
        return None
    if not isinstance(config, Mapping) or set(config) != set(KEYS):
        raise ConfigError(
            f"data.progressive: expected null or {{scale: <0-1>, epochs: <n>}}, got {config!r}"
        )
    scale, epochs = config["scale"], config["epochs"]
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale <= 1:
        raise ConfigError(
            f"data.progressive.scale: expected the first epoch's side as a fraction of the "
            f"crop, in (0, 1], got {scale!r}"
        )
    if isinstance(epochs, bool) or not isinstance(epochs, int) or epochs < 1:
        raise ConfigError(f"data.progressive.epochs: expected an integer >= 1, got {epochs!r}")
    return ProgressiveResize(scale=float(scale), epochs=epochs)
