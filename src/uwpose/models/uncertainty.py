"""Predicted pose uncertainty: the variance layer, its loss, and the validation calibration.

The regressor may predict, per frame, a diagonal 6 x 6 covariance of its pose error in
the convention of ``uwpose.fusion.streams.PoseStream.covariance``: three variances of
the position error in the world frame W (m^2) and three of the rotation error as a
rotation vector in W, a LEFT perturbation ``R_pred = Exp(eps) R_true`` (rad^2).

- ``VarianceHead``: one linear layer from the vector the pose's FC 3 / FC 4 read
  (``head.embed``), DETACHED and (``layer_norm``) standardised per frame, to 6
  log-variances, clamped to ``LOG_VARIANCE_RANGE``. Detached input and detached
  residuals: the variance loss trains this layer only, so the pose network trains
  exactly as without it.
- ``variance_nll``: Gaussian (or Laplace) negative log-likelihood of the residuals.
- ``fit_log_affine``: per group (position, rotation), calibrated log variance = shift +
  slope * raw log variance, fitted on the validation split by Gaussian NLL (slope >= 0):
  slope 1 is a variance scale, slope 0 a constant std; ``calibrated_log_variance``
  applies it. ``fit_variance_scales``: the slope-1 fit alone, one factor per group such
  that mean Mahalanobis^2 / 3 = 1 (the factor minimising the validation NLL), which
  checkpoints before the log-affine fit hold.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from uwpose.errors import ConfigError

# Log-variance clamp, a numerical guard rather than a setting: exp(-20) = (4.5e-5)^2 and
# exp(10) = 148^2, in m^2 and rad^2, are far outside any pose error a regressor makes,
# and keep exp() and 1 / variance finite in bf16 and fp32.
LOG_VARIANCE_RANGE = (-20.0, 10.0)
GROUPS = ("position", "rotation")  # the two 3-dof blocks, in the order of the 6 outputs
NLL_KINDS = ("gaussian", "laplace")
# The calibration methods (train's ``uncertainty_calibration``) and the ``method`` each
# writes into the record in the checkpoint's hyper-parameters (``calibration``).
CALIBRATION_METHODS = {"log_affine": "log_affine_nll", "scale": "mean_mahalanobis_sq_per_dof"}


class VarianceHead(nn.Module):
    """(B, embed_dim) -> (B, 6) clamped log-variances: position x y z (m^2), rotation
    vector x y z in W (rad^2).

    ``layer_norm``: the embedding is standardised per frame (zero mean, unit variance
    over its features, no learned parameters) before the linear layer. A backbone trained
    from scratch changes the scale of its features by orders of magnitude around the
    learning-rate peak; on the raw embedding the layer's log-variances jumped with it (a
    validation NLL of 10^4 at the demo's second epoch) and ten epochs did not bring them
    back to the residuals' level (docs/uncertainty.md, "Standardised input").
    """

    def __init__(self, in_dim: int, layer_norm: bool = False):
        super().__init__()
        self.layer_norm = layer_norm
        self.linear = nn.Linear(in_dim, 6)

    def forward(self, embedding: torch.Tensor) -> torch.Tensor:
        # Detached: the variance loss must not move the pose network (docs/uncertainty.md).
        x = embedding.detach()
        if self.layer_norm:
            x = nn.functional.layer_norm(x.float(), x.shape[-1:])
        return torch.clamp(self.linear(x).float(), *LOG_VARIANCE_RANGE)


def hamilton_product(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(..., 4) w-first Hamilton product a * b."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def rotation_residual(q_pred: torch.Tensor, q_true: torch.Tensor) -> torch.Tensor:
    """(B, 4) unit quaternions -> (B, 3) eps with R_pred = Exp(eps) R_true (rad, in W).

    Hand-written (no torch rotation library in the training stack): q_err = q_pred *
    conj(q_true) on w >= 0, eps = 2 atan2(|v|, w) v / |v|; tested against scipy's
    ``Rotation.as_rotvec``. Near zero angle 2 atan2(n, w) / n -> 2 / w.
    """
    conj = q_true * q_true.new_tensor([1.0, -1.0, -1.0, -1.0])
    err = hamilton_product(q_pred, conj)
    err = torch.where(err[..., :1] < 0, -err, err)
    w, v = err[..., 0], err[..., 1:]
    n = torch.linalg.vector_norm(v, dim=-1)
    small = n < 1e-9
    factor = torch.where(
        small, 2.0 / w.clamp_min(1e-12), 2.0 * torch.atan2(n, w) / n.clamp_min(1e-12)
    )
    return v * factor.unsqueeze(-1)


def pose_residuals(
    p_pred_n: torch.Tensor,
    q_pred: torch.Tensor,
    p_true_n: torch.Tensor,
    q_true: torch.Tensor,
    position_scale: torch.Tensor,
) -> torch.Tensor:
    """(B, 6) residuals of a DETACHED prediction: position in metres (normalised
    difference times the half range of each axis), rotation vector in W (rad)."""
    dp = (p_pred_n.detach().double() - p_true_n.double()) * position_scale.double()
    dr = rotation_residual(q_pred.detach().double(), q_true.double())
    return torch.cat([dp, dr], dim=1).float()


def variance_nll(residual: torch.Tensor, log_variance: torch.Tensor, kind: str) -> torch.Tensor:
    """Mean over the batch of the per-frame NLL summed over the 6 components.

    gaussian: 0.5 (r^2 / var + log var + log 2 pi); laplace (scale b with var = 2 b^2):
    |r| / b + log 2b. Both read the same log-variances, so the calibration and the
    outputs do not depend on the choice.
    """
    if kind == "gaussian":
        terms = 0.5 * (
            residual**2 * torch.exp(-log_variance) + log_variance + math.log(2 * math.pi)
        )
    elif kind == "laplace":
        log_b = 0.5 * (log_variance - math.log(2.0))
        terms = residual.abs() * torch.exp(-log_b) + log_b + math.log(2.0)
    else:
        raise ConfigError(
            f"loss.uncertainty_nll: expected one of {', '.join(NLL_KINDS)}, got {kind!r}"
        )
    return terms.sum(dim=1).mean()


def uncertainty_settings(loss: dict[str, Any]) -> tuple[float, str]:
    """(weight, nll kind) of the loss config's ``uncertainty_weight`` / ``uncertainty_nll``."""
    weight = float(loss.get("uncertainty_weight", 1.0))
    kind = str(loss.get("uncertainty_nll", "gaussian"))
    if not weight >= 0:
        raise ConfigError(f"loss.uncertainty_weight: expected a weight >= 0, got {weight!r}")
    if kind not in NLL_KINDS:
        raise ConfigError(
            f"loss.uncertainty_nll: expected one of {', '.join(NLL_KINDS)}, got {kind!r}"
        )
    return weight, kind


def _check_pair(residual: np.ndarray, variance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    residual, variance = np.asarray(residual, float), np.asarray(variance, float)
    if residual.shape != variance.shape or residual.ndim != 2 or residual.shape[1] != 6:
        raise ValueError(f"expected two (N, 6) arrays, got {residual.shape}, {variance.shape}")
    if len(residual) == 0:
        raise ValueError("no frames to fit the variance calibration on")
    return residual, variance


def fit_variance_scales(residual: np.ndarray, variance: np.ndarray) -> dict[str, float]:
    """Per group, s = mean over frames of (sum_k r_k^2 / var_k) / 3.

    Scaling the variances by s makes the mean Mahalanobis^2 per dof 1 and minimises the
    group's mean Gaussian NLL over all single factors. ``residual`` and ``variance``:
    (N, 6), metres and radians.
    """
    residual, variance = _check_pair(residual, variance)
    m2 = residual**2 / variance
    return {
        g: float(np.mean(m2[:, 3 * i : 3 * i + 3].sum(axis=1)) / 3.0) for i, g in enumerate(GROUPS)
    }


def _fit_log_affine_group(r2: np.ndarray, log_var: np.ndarray) -> dict[str, float]:
    """(shift, slope) minimising the mean Gaussian NLL of r2 (N, 3) under log variances
    shift + slope * log_var, slope >= 0. Convex in both; fitted on log_var centred on its
    mean (the two parameters then nearly decouple), starting from the constant."""
    from scipy.optimize import minimize  # scipy on use, as uwpose.calibration does

    centre = float(log_var.mean())
    x = log_var - centre

    def nll_and_gradient(params: np.ndarray) -> tuple[float, np.ndarray]:
        log_v = params[0] + params[1] * x
        ratio = r2 * np.exp(-log_v)  # r^2 / v
        excess = 1.0 - ratio  # d/d log_v of 0.5 (r2 / v + log v), doubled
        value = 0.5 * float(np.mean((ratio + log_v).sum(axis=1)))
        gradient = 0.5 * np.array([np.mean(excess.sum(axis=1)), np.mean((excess * x).sum(axis=1))])
        return value, gradient

    start = np.array([np.log(max(float(r2.mean()), 1e-300)), 0.0])
    # Bounds: slope >= 0 (a negative one would rank frames against their std); the rest
    # only keep a degenerate validation set (all residuals zero) finite.
    bounds = [(-80.0, 40.0), (0.0, 10.0)]
    result = minimize(nll_and_gradient, start, jac=True, method="L-BFGS-B", bounds=bounds)
    level, slope = (float(v) for v in result.x)
    return {"shift": level - slope * centre, "slope": slope}


def fit_log_affine(residual: np.ndarray, variance: np.ndarray) -> dict[str, dict[str, float]]:
    """Per group, calibrated log variance = shift + slope * raw log variance, fitted by
    minimising the validation Gaussian NLL with slope >= 0.

    It holds both one-parameter calibrations: slope 1 is a variance scale (exp(shift) =
    ``fit_variance_scales``'s factor), slope 0 the constant isotropic std of
    ``uwpose.calibration.constant_variances``. A slope below 1 shrinks the per-frame
    variation towards the constant by as much as validation says it is worth: on the
    tank 1 recordings the per-frame std lost to the constant on every test pass
    (docs/uncertainty.md, "Shift and slope"). ``residual``, ``variance``: (N, 6), metres
    and radians.
    """
    residual, variance = _check_pair(residual, variance)
    log_var = np.log(np.clip(variance, np.exp(LOG_VARIANCE_RANGE[0]), None))
    return {
        g: _fit_log_affine_group(residual[:, 3 * i : 3 * i + 3] ** 2, log_var[:, 3 * i : 3 * i + 3])
        for i, g in enumerate(GROUPS)
    }


def log_affine_vectors(calibration: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
    """(6,) shifts and (6,) slopes on the six raw log variances, from the checkpoint's
    calibration record: its ``log_affine`` fit, else (checkpoints before it) the log of its
    ``variance_scale`` with slope 1, else the raw variances (shift 0, slope 1)."""
    record = calibration or {}
    affine = record.get("log_affine")
    if affine:
        shift = [float(affine[g]["shift"]) for g in GROUPS]
        slope = [float(affine[g]["slope"]) for g in GROUPS]
    else:
        scales = record.get("variance_scale") or {}
        shift = [math.log(float(scales.get(g, 1.0))) for g in GROUPS]
        slope = [1.0, 1.0]
    return np.repeat(shift, 3), np.repeat(slope, 3)


def calibrated_log_variance(
    log_variance: torch.Tensor, calibration: dict[str, Any] | None
) -> torch.Tensor:
    """(B, 6) raw log variances -> calibrated ones, float64 (``log_affine_vectors``)."""
    shift, slope = (
        torch.from_numpy(v).to(log_variance.device) for v in log_affine_vectors(calibration)
    )
    return shift + slope * log_variance.double()
