"""Pose losses: a position distance plus a weighted quaternion distance.

- ``fixed`` (seed paper eq. 1, PoseNet): L = ||p - p_hat|| + beta ||q - q_hat||.
- ``learned`` (Kendall and Cipolla, CVPR 2017): L = Lp exp(-s_x) + s_x + Lq exp(-s_q) + s_q,
  with s_x, s_q trained (start 0 and -3).

``position_units`` says in which units ||p - p_hat|| is measured:

- ``metric`` (the default, ``loss=metric``): metres. The network still regresses
  positions min-max scaled per axis to [-1, 1]; the loss scales each axis's difference
  back by its half range, so beta weighs one metre against the quaternion distance the
  same way on every dataset and every axis.
- ``normalised`` (``loss=paper``, the seed paper's literal formulation): the per-axis
  [-1, 1] units, so one unit is a different length on every dataset and axis (0.1 to
  0.3 m in the built-in tank, 1 to 2 m in the simulator).

q and -q are one rotation: Lq compares against the closer of the two
(hemisphere-consistent), so a target near w = 0 does not pull the network across. For
unit quaternions ||q - q_hat|| = 2 sin(theta / 4), theta the rotation angle between
them; ``uwpose.geometry.metre_equivalent_deg`` turns beta into words.
"""

from __future__ import annotations

import torch
from torch import nn

from uwpose.errors import ConfigError

LOSSES = ("fixed", "learned")
POSITION_UNITS = ("metric", "normalised")


def quaternion_distance(q_true: torch.Tensor, q_pred: torch.Tensor) -> torch.Tensor:
    """min(||q - q_hat||, ||q + q_hat||) per row."""
    return torch.minimum(
        torch.linalg.vector_norm(q_true - q_pred, dim=-1),
        torch.linalg.vector_norm(q_true + q_pred, dim=-1),
    )


def pose_terms(
    p_pred: torch.Tensor,
    q_pred: torch.Tensor,
    p_true: torch.Tensor,
    q_true: torch.Tensor,
    position_unit: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batch means of the position distance and the hemisphere-consistent quaternion distance.

    ``position_unit`` (3,): the length of one normalised unit per axis (metres), or None
    to measure in normalised units.
    """
    difference = p_true - p_pred
    if position_unit is not None:
        difference = difference * position_unit
    lp = torch.linalg.vector_norm(difference, dim=-1).mean()
    return lp, quaternion_distance(q_true, q_pred).mean()


class FixedWeightLoss(nn.Module):
    def __init__(self, beta: float = 30.0):
        super().__init__()
        if beta < 0:
            raise ConfigError(f"loss.beta: expected a non-negative weight, got {beta}")
        self.beta = float(beta)

    def forward(self, lp: torch.Tensor, lq: torch.Tensor) -> torch.Tensor:
        return lp + self.beta * lq


class LearnedWeightLoss(nn.Module):
    def __init__(self, s_x: float = 0.0, s_q: float = -3.0):
        super().__init__()
        self.s_x = nn.Parameter(torch.tensor(float(s_x)))
        self.s_q = nn.Parameter(torch.tensor(float(s_q)))

    def forward(self, lp: torch.Tensor, lq: torch.Tensor) -> torch.Tensor:
        return lp * torch.exp(-self.s_x) + self.s_x + lq * torch.exp(-self.s_q) + self.s_q


def position_units(config: dict) -> str:
    """The ``loss.position_units`` setting, checked (default metric)."""
    units = config.get("position_units", "metric")
    if units not in POSITION_UNITS:
        raise ConfigError(
            f"loss.position_units: expected one of {', '.join(POSITION_UNITS)}, got {units!r}"
        )
    return units


def build_loss(config: dict) -> nn.Module:
    """From the ``loss`` config: {kind: fixed, beta} or {kind: learned, s_x, s_q}
    (plus ``position_units``, read by ``position_units``, and ``uncertainty_weight`` /
    ``uncertainty_nll``, read by ``uwpose.models.uncertainty.uncertainty_settings``)."""
    config = dict(config)
    position_units(config)
    config.pop("position_units", None)
    # The variance head's loss settings (uwpose.models.uncertainty.uncertainty_settings).
    config.pop("uncertainty_weight", None)
    config.pop("uncertainty_nll", None)
    kind = config.pop("kind", "fixed")
    try:
        if kind == "fixed":
            return FixedWeightLoss(**config)
        if kind == "learned":
            return LearnedWeightLoss(**config)
    except TypeError as exc:
        raise ConfigError(f"loss: bad settings for loss kind {kind!r} ({exc})") from None
    raise ConfigError(f"loss.kind: unknown loss {kind!r}; known losses: {', '.join(LOSSES)}")
