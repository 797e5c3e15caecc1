"""Pose losses on normalised positions and unit quaternions.

- ``fixed`` (seed paper eq. 1, PoseNet): L = ||p - p_hat|| + beta ||q - q_hat||, beta 30.
- ``learned`` (Kendall and Cipolla, CVPR 2017): L = Lp exp(-s_x) + s_x + Lq exp(-s_q) + s_q,
  with s_x, s_q trained (start 0 and -3).

Positions are the network's normalised [-1, 1] targets (docs/architecture.md, "Loss
units"), so beta trades a normalised unit (0.1 to 0.3 m in the tank) against the
quaternion distance. q and -q are one rotation: Lq compares against the closer of the
two (hemisphere-consistent), so a target near w = 0 does not pull the network across.
"""

from __future__ import annotations

import torch
from torch import nn

LOSSES = ("fixed", "learned")


def quaternion_distance(q_true: torch.Tensor, q_pred: torch.Tensor) -> torch.Tensor:
    """min(||q - q_hat||, ||q + q_hat||) per row."""
    return torch.minimum(
        torch.linalg.vector_norm(q_true - q_pred, dim=-1),
        torch.linalg.vector_norm(q_true + q_pred, dim=-1),
    )


def pose_terms(
    p_pred: torch.Tensor, q_pred: torch.Tensor, p_true: torch.Tensor, q_true: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batch means of the position distance and the hemisphere-consistent quaternion distance."""
    lp = torch.linalg.vector_norm(p_true - p_pred, dim=-1).mean()
    return lp, quaternion_distance(q_true, q_pred).mean()


class FixedWeightLoss(nn.Module):
    def __init__(self, beta: float = 30.0):
        super().__init__()
        if beta < 0:
            raise ValueError(f"loss.beta: expected a non-negative weight, got {beta}")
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


def build_loss(config: dict) -> nn.Module:
    """From the ``loss`` config: {kind: fixed, beta} or {kind: learned, s_x, s_q}."""
    config = dict(config)
    kind = config.pop("kind", "fixed")
    try:
        if kind == "fixed":
            return FixedWeightLoss(**config)
        if kind == "learned":
            return LearnedWeightLoss(**config)
    except TypeError as exc:
        raise ValueError(f"loss: bad settings for loss kind {kind!r} ({exc})") from None
    raise ValueError(f"loss.kind: unknown loss {kind!r}; known losses: {', '.join(LOSSES)}")
