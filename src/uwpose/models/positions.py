"""Positions between the network's normalised units and metres, in torch.

The network regresses positions min-max scaled per axis to [-1, 1] with the training
split's range (uwpose.normalised.PositionScaler). ``denormalise_positions`` is the one
torch inverse, used by ``PoseRegressor`` (evaluation, validation, ``uwpose.load``) and
inside the exported graph (uwpose.export); it equals ``PositionScaler.inverse``,
``p = (p_n + 1) * scale + min`` in float64 (tests/test_models.py checks that they agree).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from uwpose.checkpoint import POSITION_MAX, POSITION_MIN
from uwpose.normalised import PositionScaler


def position_scaling(normalisation: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
    """float64 (minimum, scale) of a checkpoint's normalisation record, as PositionScaler
    computes them (an axis with zero range has scale 1)."""
    scaler = PositionScaler(
        np.asarray(normalisation[POSITION_MIN]), np.asarray(normalisation[POSITION_MAX])
    )
    return (
        torch.tensor(scaler.minimum, dtype=torch.float64),
        torch.tensor(scaler.scale, dtype=torch.float64),
    )


def denormalise_positions(
    position: torch.Tensor, minimum: torch.Tensor, scale: torch.Tensor
) -> torch.Tensor:
    """Normalised -> metric positions (float64); the same as PositionScaler.inverse."""
    return (position.to(torch.float64) + 1.0) * scale + minimum
