"""Pose error statistics: what every uwpose table and metrics.json reports.

Errors follow docs/architecture.md ("Errors"): position error is the Euclidean
distance between camera centres in metres (after de-normalisation), orientation
error is 2 acos(clip(|<q_true, q_pred_unit>|, 0, 1)) in degrees, from
``uwpose.geometry``. A non-finite or zero prediction raises ValueError naming the
frames instead of becoming a NaN that a median would silently skip.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uwpose.errors import CheckpointError, ConfigError
from uwpose.geometry import euler_rpy_deg, orientation_error_deg, position_error

STAT_NAMES = ("mean", "median", "rmse", "p75", "p90", "p95", "max")
AXES = ("x", "y", "z")
RPY = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class PoseErrors:
    """Per-frame errors of N predictions against the truth."""

    position_m: np.ndarray  # (N,) Euclidean distance, m
    orientation_deg: np.ndarray  # (N,) relative rotation angle, deg
    axis_m: np.ndarray  # (N, 3) |true - pred| per position axis, m
    rpy_deg: np.ndarray  # (N, 3) wrapped |true - pred| of roll, pitch, yaw, deg

    def __len__(self) -> int:
        return len(self.position_m)


def _check_finite(name: str, values: np.ndarray, ids: Sequence[str] | None) -> None:
    bad = ~np.all(np.isfinite(values), axis=-1)
    if np.any(bad):
        first = int(np.argmax(bad))
        where = f"id {ids[first]}" if ids is not None else f"row {first}"
        raise CheckpointError(
            f"{name}: {int(bad.sum())} of {len(values)} predictions are not finite "
            f"(first at {where}); a NaN or inf prediction counts as a failure, not a "
            "missing value (did the model diverge?)"
        )


def _check_nonzero(values: np.ndarray, ids: Sequence[str] | None) -> None:
    zero = np.linalg.norm(values, axis=-1) < 1e-12
    if np.any(zero):
        first = int(np.argmax(zero))
        where = f"id {ids[first]}" if ids is not None else f"row {first}"
        raise CheckpointError(
            f"predicted quaternion: {int(zero.sum())} of {len(values)} have zero norm "
            f"(first at {where}); a zero quaternion is no rotation"
        )


def wrap_deg(angle: np.ndarray) -> np.ndarray:
    """Wrap angles in degrees to [-180, 180)."""
    return (np.asarray(angle, dtype=np.float64) + 180.0) % 360.0 - 180.0


def pose_errors(
    p_true: np.ndarray,
    q_true: np.ndarray,
    p_pred: np.ndarray,
    q_pred: np.ndarray,
    ids: Sequence[str] | None = None,
) -> PoseErrors:
    """Errors of metric positions (N, 3) and w-first quaternions (N, 4).

    Predicted quaternions need not be unit norm (they are normalised first) nor on
    the w >= 0 hemisphere. ``ids`` only makes error messages name the frame.
    """
    p_true, q_true = np.asarray(p_true, float), np.asarray(q_true, float)
    p_pred, q_pred = np.asarray(p_pred, float), np.asarray(q_pred, float)
    if not (len(p_true) == len(q_true) == len(p_pred) == len(q_pred)):
        raise ValueError(
            f"pose arrays disagree in length: true {len(p_true)}/{len(q_true)}, "
            f"predicted {len(p_pred)}/{len(q_pred)}"
        )
    if len(p_true) == 0:
        raise ValueError("no poses to evaluate (empty split?)")
    _check_finite("predicted position", p_pred, ids)
    _check_finite("predicted quaternion", q_pred, ids)
    _check_nonzero(q_pred, ids)
    with warnings.catch_warnings():
        # At pitch +-90 deg roll and yaw are not unique (scipy warns); the rotation
        # angle above is the error that counts, roll/pitch/yaw only describe it.
        warnings.simplefilter("ignore", UserWarning)
        rpy = np.abs(wrap_deg(euler_rpy_deg(q_true) - euler_rpy_deg(q_pred)))
    return PoseErrors(
        position_m=position_error(p_true, p_pred),
        orientation_deg=orientation_error_deg(q_true, q_pred),
        axis_m=np.abs(p_true - p_pred),
        rpy_deg=rpy,
    )


def summary(errors: np.ndarray) -> dict[str, float]:
    """mean, median, RMSE (as evo's APE reports it), p75, p90, p95, max of a 1-D error
    array (all values counted)."""
    errors = np.asarray(errors, dtype=np.float64)
    if errors.size == 0 or not np.all(np.isfinite(errors)):
        raise ValueError("error statistics need a non-empty array of finite errors")
    p75, p90, p95 = np.percentile(errors, [75, 90, 95])
    return {
        "mean": float(errors.mean()),
        "median": float(np.median(errors)),
        "rmse": float(np.sqrt(np.mean(errors**2))),
        "p75": float(p75),
        "p90": float(p90),
        "p95": float(p95),
        "max": float(errors.max()),
    }


def threshold_key(position_m: float, orientation_deg: float) -> str:
    """A stable name for a threshold pair, e.g. (0.025, 2) -> '2.5cm_2deg'."""
    return f"{position_m * 100:g}cm_{orientation_deg:g}deg"


def accuracy(
    errors: PoseErrors, thresholds: Sequence[Sequence[float]]
) -> dict[str, dict[str, float]]:
    """Fraction of frames within BOTH the position (m) and orientation (deg) threshold."""
    result = {}
    for pair in thresholds:
        if len(pair) != 2:
            raise ConfigError(f"accuracy threshold must be [metres, degrees], got {list(pair)}")
        t_m, t_deg = float(pair[0]), float(pair[1])
        within = (errors.position_m <= t_m) & (errors.orientation_deg <= t_deg)
        result[threshold_key(t_m, t_deg)] = {
            "position_m": t_m,
            "orientation_deg": t_deg,
            "fraction": float(within.mean()),
        }
    return result


def error_report(errors: PoseErrors, thresholds: Sequence[Sequence[float]] = ()) -> dict[str, Any]:
    """The JSON-ready block of statistics metrics.json holds for one predictor."""
    return {
        "n": len(errors),
        "position_error_m": summary(errors.position_m),
        "orientation_error_deg": summary(errors.orientation_deg),
        "position_axis_error_m": {a: summary(errors.axis_m[:, i]) for i, a in enumerate(AXES)},
        "rpy_error_deg": {a: summary(errors.rpy_deg[:, i]) for i, a in enumerate(RPY)},
        "accuracy": accuracy(errors, thresholds),
    }


def flatten(block: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """Nested numeric dict -> {'a_b_c': value}, e.g. for MLflow metric names."""
    flat: dict[str, float] = {}
    for key, value in block.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, f"{name}_"))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            flat[name] = float(value)
    return flat
