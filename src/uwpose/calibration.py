"""Calibration of predicted pose uncertainty (a runtime contract module: numpy, scipy).

A model with ``model.uncertainty`` predicts per frame the standard deviations of a
diagonal 6 x 6 covariance: position error in the world frame W (m) and rotation error as
a rotation vector in W, a LEFT perturbation ``R_pred = Exp(eps) R_true`` (rad), the
convention of ``uwpose.fusion.streams.PoseStream.covariance``. evaluate and predict write
them as ``STD_COLUMNS`` (rotation in degrees), the columns ``uwpose fuse`` reads.

What evaluation reports, per group (position, rotation; 3 dof each):

- ``nll``: the mean per-frame Gaussian negative log-likelihood of the residual,
  0.5 (m^2 + sum log(2 pi var_k)) with m^2 = sum_k r_k^2 / var_k (metres and radians);
- coverage at 1 / 2 / 3 sigma: the fraction of frames whose Mahalanobis^2 is below the
  chi-square(3) quantile of 0.6827 / 0.9545 / 0.9973 (3.53, 8.02, 14.16);
- a reliability curve: observed against nominal coverage at ``RELIABILITY_LEVELS``.

A group is "calibrated" when its 2-sigma coverage lies within ``CALIBRATED_2SIGMA``.

The honest baseline for a per-frame std: one constant std per group, the root mean
square of the same validation residuals the calibration is fitted on
(``constant_variances``). Where the model's NLL is not below the constant's, its
per-frame std carry no information a fixed covariance would not. The calibration
(uwpose.models.uncertainty.fit_log_affine) holds that constant as its slope-0 case.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

# The columns of predictions.csv and of `uwpose predict`'s CSV; `uwpose fuse` reads them.
STD_COLUMNS = (
    "pred_std_x_m",
    "pred_std_y_m",
    "pred_std_z_m",
    "pred_std_rx_deg",
    "pred_std_ry_deg",
    "pred_std_rz_deg",
)
GROUPS = ("position", "rotation")
DOF = 3
# Nominal coverage of the 1, 2 and 3 sigma regions of a 1-D Gaussian, applied to the
# 3-dof Mahalanobis distance through the chi-square(3) quantiles.
SIGMA_LEVELS = {"1sigma": 0.6827, "2sigma": 0.9545, "3sigma": 0.9973}
# The reliability curve's nominal levels (ten).
RELIABILITY_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.99)
# The acceptance rule: a group whose 2-sigma coverage is outside this range is reported
# as not calibrated (nominal 95.45 %).
CALIBRATED_2SIGMA = (0.80, 0.99)


def std_to_columns(std: np.ndarray) -> np.ndarray:
    """(N, 6) standard deviations in metres and radians -> the columns' m and degrees."""
    std = np.asarray(std, dtype=np.float64)
    return np.concatenate([std[:, :3], np.degrees(std[:, 3:])], axis=1)


def columns_to_std(values: np.ndarray) -> np.ndarray:
    """The inverse of ``std_to_columns``: (N, 6) m and degrees -> metres and radians."""
    values = np.asarray(values, dtype=np.float64)
    return np.concatenate([values[:, :3], np.radians(values[:, 3:])], axis=1)


def residuals(
    p_true: np.ndarray, q_true: np.ndarray, p_pred: np.ndarray, q_pred: np.ndarray
) -> np.ndarray:
    """(N, 6): position error p_pred - p_true in W (m), rotation vector eps with
    R_pred = Exp(eps) R_true in W (rad); quaternions w-first."""
    from scipy.spatial.transform import Rotation  # scipy on use: `uwpose --help` stays quick

    r_true = Rotation.from_quat(np.asarray(q_true, float), scalar_first=True)
    r_pred = Rotation.from_quat(np.asarray(q_pred, float), scalar_first=True)
    eps = (r_pred * r_true.inv()).as_rotvec()
    return np.concatenate([np.asarray(p_pred, float) - np.asarray(p_true, float), eps], axis=1)


def mahalanobis_sq(residual: np.ndarray, std: np.ndarray) -> dict[str, np.ndarray]:
    """Per group, (N,) sum over its 3 axes of (r / std)^2."""
    z2 = (np.asarray(residual, float) / np.asarray(std, float)) ** 2
    return {g: z2[:, DOF * i : DOF * (i + 1)].sum(axis=1) for i, g in enumerate(GROUPS)}


def gaussian_nll(residual: np.ndarray, std: np.ndarray) -> dict[str, np.ndarray]:
    """Per group, (N,) negative log-likelihood of the residual under N(0, diag(std^2))."""
    m2 = mahalanobis_sq(residual, std)
    log_det = np.log(2 * np.pi * np.asarray(std, float) ** 2)
    return {
        g: 0.5 * (m2[g] + log_det[:, DOF * i : DOF * (i + 1)].sum(axis=1))
        for i, g in enumerate(GROUPS)
    }


def chi2_quantile(probability: float, dof: int) -> float:
    """chi2.ppf(probability, dof), computed as scipy.stats computes it (twice the inverse
    regularised lower incomplete gamma function at dof / 2: the same float), without
    importing scipy.stats (0.5 s of every process's start). The coverage regions here and
    the fusion filter's innovation gate both use it."""
    from scipy.special import gammaincinv

    return float(2.0 * gammaincinv(dof / 2, probability))


def coverage(m2: np.ndarray, levels: Sequence[float]) -> list[float]:
    """Fraction of ``m2`` (3-dof Mahalanobis^2) inside the chi-square(3) region of each level
    (bounded by ``chi2_quantile(level, 3)``)."""
    m2 = np.asarray(m2, float)
    return [float(np.mean(m2 <= chi2_quantile(level, DOF))) for level in levels]


def is_calibrated(coverage_2sigma: float) -> bool:
    low, high = CALIBRATED_2SIGMA
    return bool(low <= coverage_2sigma <= high)


def constant_variances(residual: np.ndarray) -> dict[str, float]:
    """Per group, the mean over frames and axes of r^2 (m^2, rad^2): the variance of the
    constant isotropic std that fits ``residual`` (N, 6) best in Gaussian NLL."""
    r2 = np.asarray(residual, float) ** 2
    if r2.ndim != 2 or r2.shape[1] != 2 * DOF or len(r2) == 0:
        raise ValueError(f"expected (N, 6) residuals with N > 0, got {r2.shape}")
    return {g: float(r2[:, DOF * i : DOF * (i + 1)].mean()) for i, g in enumerate(GROUPS)}


def constant_baseline(residual: np.ndarray, variances: dict[str, float]) -> dict[str, Any]:
    """Per group, the mean NLL and 2-sigma coverage of ``residual`` under the constant
    isotropic variances of ``constant_variances`` (fitted on other frames)."""
    std = np.repeat([np.sqrt(float(variances[g])) for g in GROUPS], DOF)
    std = np.broadcast_to(std, np.shape(residual))
    m2, nll = mahalanobis_sq(residual, std), gaussian_nll(residual, std)
    return {
        g: {
            "variance": float(variances[g]),
            "nll_mean": float(np.mean(nll[g])),
            "coverage_2sigma": coverage(m2[g], [SIGMA_LEVELS["2sigma"]])[0],
        }
        for g in GROUPS
    }


def calibration_report(
    residual: np.ndarray,
    std: np.ndarray,
    variance_scale: dict[str, float] | None,
    constant_variance: dict[str, float] | None = None,
    log_affine: dict[str, dict[str, float]] | None = None,
) -> dict[str, Any]:
    """metrics.json's ``calibration`` block: per group NLL, sigma coverages, verdict and
    the reliability curve; ``variance_scale``: the validation scales (slope 1);
    ``log_affine``: the validation shift and slope per group the std went through, where
    the checkpoint has them; ``constant_variance`` (from validation too): the
    constant-std baseline beside them (``constant`` per group), left out when None."""
    m2 = mahalanobis_sq(residual, std)
    nll = gaussian_nll(residual, std)
    report: dict[str, Any] = {
        "convention": "diagonal; position error in W (m); rotation vector in W, "
        "R_pred = Exp(eps) R_true (rad)",
        "variance_scale": dict(variance_scale) if variance_scale else None,
        "log_affine": {g: dict(v) for g, v in log_affine.items()} if log_affine else None,
        "nominal": dict(SIGMA_LEVELS),
        "calibrated_2sigma_range": list(CALIBRATED_2SIGMA),
        "reliability_levels": list(RELIABILITY_LEVELS),
    }
    for g in GROUPS:
        sigma = dict(zip(SIGMA_LEVELS, coverage(m2[g], SIGMA_LEVELS.values()), strict=True))
        report[g] = {
            "nll_mean": float(np.mean(nll[g])),
            "nll_median": float(np.median(nll[g])),
            "mahalanobis_sq_per_dof_mean": float(np.mean(m2[g]) / DOF),
            "coverage": sigma,
            "calibrated": is_calibrated(sigma["2sigma"]),
            "reliability": coverage(m2[g], RELIABILITY_LEVELS),
        }
    if constant_variance:
        for g, block in constant_baseline(residual, constant_variance).items():
            report[g]["constant"] = block
    std = np.asarray(std, float)
    report["position"]["std_median_m"] = float(np.median(std[:, :DOF]))
    report["rotation"]["std_median_deg"] = float(np.degrees(np.median(std[:, DOF:])))
    return report


def reliability_rows(report: dict[str, Any]) -> list[list[Any]]:
    """calibration.csv rows (after its header ``CSV_HEADER``): one per nominal level."""
    levels = report["reliability_levels"]
    rows = []
    for i, level in enumerate(levels):
        rows.append([level] + [report[g]["reliability"][i] for g in GROUPS])
    return rows


CSV_HEADER = ("nominal", "position_observed", "rotation_observed")
