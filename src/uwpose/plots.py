"""Evaluation figures (PNG, matplotlib Agg) and the CSVs `dvc plots` draws from.

- trajectory.png: the seed paper's Figure 4, predicted against true trajectory: a top
  view (x-y) and x, y, z, roll, pitch, yaw over time;
- error_cdf.png: cumulative distribution of position and orientation error, the
  model beside its baselines;
- error_time.png: position and orientation error over time;
- trajectory-<sequence>.png of `uwpose fuse`: raw, fused and true trajectory with both
  errors over time (``fusion_trajectory_figure``);
- calibration.png / calibration.csv (models that predict uncertainty): observed against
  nominal coverage of the predicted uncertainty (uwpose.calibration).

Roll, pitch, yaw are ``uwpose.geometry.euler_rpy_deg`` (extrinsic x-y-z, degrees);
the true angles are unwrapped and each prediction drawn within 180 degrees of its
true value, so a +-180 degree wrap does not draw as a jump.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_file
from uwpose.calibration import CSV_HEADER as CALIBRATION_CSV_HEADER
from uwpose.calibration import GROUPS, reliability_rows
from uwpose.geometry import euler_rpy_deg, orientation_error_deg, position_error
from uwpose.metrics import wrap_deg

TRUE_STYLE = {"color": "black", "linewidth": 1.2, "label": "true"}
PRED_STYLE = {"color": "tab:red", "linewidth": 0.9, "alpha": 0.85, "label": "predicted"}


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display), for every figure uwpose writes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike, dpi: int) -> None:
    """Write ``fig`` as a PNG at ``path`` atomically."""
    with atomic_file(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=dpi, bbox_inches="tight")


def rpy_for_plot(q_true: np.ndarray, q_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped true roll/pitch/yaw and predictions placed within 180 deg of them."""
    true = np.unwrap(euler_rpy_deg(q_true), period=360.0, axis=0)
    pred = true + wrap_deg(euler_rpy_deg(q_pred) - true)
    return true, pred


def relative_time(timestamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Seconds since the first frame, and the order that sorts frames by time."""
    timestamps = np.asarray(timestamps, dtype=np.float64)
    order = np.argsort(timestamps, kind="stable")
    return timestamps - (timestamps.min() if timestamps.size else 0.0), order


def trajectory_figure(
    path: str | os.PathLike,
    timestamps: np.ndarray,
    true_poses: np.ndarray,
    pred_poses: np.ndarray,
    title: str = "",
    dpi: int = 120,
) -> None:
    """Figure 4 of the seed paper for (N, 7) metric poses px py pz qw qx qy qz."""
    plt = pyplot()
    t, order = relative_time(timestamps)
    t, true_poses, pred_poses = t[order], true_poses[order], pred_poses[order]
    rpy_true, rpy_pred = rpy_for_plot(true_poses[:, 3:7], pred_poses[:, 3:7])
    fig = plt.figure(figsize=(13, 7), layout="constrained")
    grid = fig.add_gridspec(3, 3, width_ratios=[1.4, 1, 1])
    top = fig.add_subplot(grid[:, 0])
    top.plot(true_poses[:, 0], true_poses[:, 1], **TRUE_STYLE)
    top.plot(pred_poses[:, 0], pred_poses[:, 1], ".", markersize=2.5, color="tab:red",
             label="predicted")  # fmt: skip
    top.set(xlabel="x (m)", ylabel="y (m)", title="top view", aspect="equal")
    top.legend(loc="best", fontsize="small")
    series = [
        ("x (m)", true_poses[:, 0], pred_poses[:, 0]),
        ("roll (deg)", rpy_true[:, 0], rpy_pred[:, 0]),
        ("y (m)", true_poses[:, 1], pred_poses[:, 1]),
        ("pitch (deg)", rpy_true[:, 1], rpy_pred[:, 1]),
        ("z (m)", true_poses[:, 2], pred_poses[:, 2]),
        ("yaw (deg)", rpy_true[:, 2], rpy_pred[:, 2]),
    ]
    for i, (label, true, pred) in enumerate(series):
        ax = fig.add_subplot(grid[i // 2, 1 + i % 2])
        ax.plot(t, true, **TRUE_STYLE)
        ax.plot(t, pred, **PRED_STYLE)
        ax.set(ylabel=label, xlabel="time (s)" if i >= 4 else None)
    fig.suptitle(title or "predicted vs true trajectory")
    save_figure(fig, path, dpi)
    plt.close(fig)


def cdf_points(errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted errors and the fraction of frames at or below each."""
    sorted_errors = np.sort(np.asarray(errors, dtype=np.float64))
    return sorted_errors, np.arange(1, len(sorted_errors) + 1) / len(sorted_errors)


def error_cdf_figure(
    path: str | os.PathLike,
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str = "",
    dpi: int = 120,
) -> None:
    """CDFs of (position_m, orientation_deg) errors per predictor name (model first)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for name, (position, orientation) in curves.items():
        for ax, errors in zip(axes, (position, orientation), strict=True):
            x, y = cdf_points(errors)
            ax.step(x, y, where="post", label=name)
    axes[0].set(xlabel="position error (m)", ylabel="fraction of frames")
    axes[1].set(xlabel="orientation error (deg)")
    for ax in axes:
        ax.set_xlim(left=0)
        ax.set_ylim(0, 1.01)
        ax.grid(alpha=0.3)
    axes[1].legend(loc="lower right", fontsize="small")
    fig.suptitle(title or "error CDF")
    save_figure(fig, path, dpi)
    plt.close(fig)


def error_time_figure(
    path: str | os.PathLike,
    timestamps: np.ndarray,
    position_m: np.ndarray,
    orientation_deg: np.ndarray,
    title: str = "",
    dpi: int = 120,
) -> None:
    plt = pyplot()
    t, order = relative_time(timestamps)
    t, position_m, orientation_deg = t[order], position_m[order], orientation_deg[order]
    fig, axes = plt.subplots(2, 1, figsize=(11, 5), sharex=True, layout="constrained")
    axes[0].plot(t, position_m, color="tab:blue", linewidth=0.9)
    axes[0].set(ylabel="position error (m)")
    axes[1].plot(t, orientation_deg, color="tab:orange", linewidth=0.9)
    axes[1].set(ylabel="orientation error (deg)", xlabel="time (s)")
    for ax in axes:
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    fig.suptitle(title or "error over time")
    save_figure(fig, path, dpi)
    plt.close(fig)


def write_cdf_csv(
    path: str | os.PathLike, curves: Mapping[str, tuple[np.ndarray, np.ndarray]]
) -> None:
    """Long-format CDF table for `dvc plots`: predictor, fraction, position, orientation."""
    with atomic_file(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["predictor", "fraction", "position_error_m", "orientation_error_deg"])
        for name, (position, orientation) in curves.items():
            pos_sorted, fraction = cdf_points(position)
            ori_sorted = np.sort(orientation)
            for f, p, o in zip(fraction, pos_sorted, ori_sorted, strict=True):
                writer.writerow([name, f"{f:.6f}", f"{p:.6g}", f"{o:.6g}"])


def write_all(
    out_dir: str | os.PathLike,
    timestamps: np.ndarray,
    true_poses: np.ndarray,
    pred_poses: np.ndarray,
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str,
    dpi: int = 120,
) -> list[Path]:
    """All evaluation figures and the CDF CSV into ``out_dir``; the first curve is the model."""
    out_dir = Path(out_dir)
    model_position, model_orientation = next(iter(curves.values()))
    trajectory_figure(out_dir / "trajectory.png", timestamps, true_poses, pred_poses, title, dpi)
    error_cdf_figure(out_dir / "error_cdf.png", curves, title, dpi)
    error_time_figure(
        out_dir / "error_time.png", timestamps, model_position, model_orientation, title, dpi
    )
    write_cdf_csv(out_dir / "error_cdf.csv", curves)
    return [out_dir / n for n in ("trajectory.png", "error_cdf.png", "error_time.png")]


FUSED_STYLE = {"color": "tab:blue", "linewidth": 1.1, "label": "fused"}
RAW_MARKER = {"marker": ".", "markersize": 2.5, "linestyle": "none", "color": "tab:red",
              "label": "raw (regressor)"}  # fmt: skip


def fusion_trajectory_figure(
    path: str | os.PathLike,
    timestamps: np.ndarray,
    true_poses: np.ndarray,
    raw_poses: np.ndarray,
    fused_poses: np.ndarray,
    title: str = "",
    dpi: int = 120,
) -> None:
    """Raw, fused and true trajectory of one sequence (N, 7 each; NaN rows of the fused
    poses are frames without a fused pose): the top view, x, y, z, roll, pitch, yaw and
    both errors over time. The raw poses are dots (each frame on its own), the fused a
    line (one estimate carried through time)."""
    plt = pyplot()
    t, order = relative_time(timestamps)
    t, true_poses = t[order], true_poses[order]
    raw_poses, fused_poses = raw_poses[order], fused_poses[order]
    done = np.all(np.isfinite(fused_poses), axis=1)
    rpy_true, rpy_raw = rpy_for_plot(true_poses[:, 3:7], raw_poses[:, 3:7])
    rpy_fused = np.full_like(rpy_true, np.nan)
    if done.any():
        rpy_fused[done] = rpy_for_plot(true_poses[done, 3:7], fused_poses[done, 3:7])[1]
    fig = plt.figure(figsize=(14, 9), layout="constrained")
    grid = fig.add_gridspec(4, 3, width_ratios=[1.4, 1, 1])
    top = fig.add_subplot(grid[:, 0])
    top.plot(true_poses[:, 0], true_poses[:, 1], **TRUE_STYLE)
    top.plot(raw_poses[:, 0], raw_poses[:, 1], **RAW_MARKER)
    top.plot(fused_poses[:, 0], fused_poses[:, 1], **FUSED_STYLE)
    top.set(xlabel="x (m)", ylabel="y (m)", title="top view", aspect="equal")
    top.legend(loc="best", fontsize="small")
    series = [
        ("x (m)", true_poses[:, 0], raw_poses[:, 0], fused_poses[:, 0]),
        ("roll (deg)", rpy_true[:, 0], rpy_raw[:, 0], rpy_fused[:, 0]),
        ("y (m)", true_poses[:, 1], raw_poses[:, 1], fused_poses[:, 1]),
        ("pitch (deg)", rpy_true[:, 1], rpy_raw[:, 1], rpy_fused[:, 1]),
        ("z (m)", true_poses[:, 2], raw_poses[:, 2], fused_poses[:, 2]),
        ("yaw (deg)", rpy_true[:, 2], rpy_raw[:, 2], rpy_fused[:, 2]),
    ]
    for i, (label, true, raw, fused) in enumerate(series):
        ax = fig.add_subplot(grid[i // 2, 1 + i % 2])
        ax.plot(t, true, **TRUE_STYLE)
        ax.plot(t, raw, **RAW_MARKER)
        ax.plot(t, fused, **FUSED_STYLE)
        ax.set(ylabel=label)
    errors = [
        ("position error (m)", position_error, slice(0, 3)),
        ("orientation error (deg)", orientation_error_deg, slice(3, 7)),
    ]
    for j, (label, error, part) in enumerate(errors):
        ax = fig.add_subplot(grid[3, 1 + j])
        raw_error = error(true_poses[:, part], raw_poses[:, part])
        fused_error = np.full(len(t), np.nan)
        if done.any():
            fused_error[done] = error(true_poses[done, part], fused_poses[done, part])
        ax.plot(t, raw_error, **RAW_MARKER)
        ax.plot(t, fused_error, **FUSED_STYLE)
        ax.set(ylabel=label, xlabel="time (s)", ylim=(0, None))
        ax.grid(alpha=0.3)
    fig.suptitle(title or "raw, fused and true trajectory")
    save_figure(fig, path, dpi)
    plt.close(fig)


def calibration_figure(
    path: str | os.PathLike, report: Mapping[str, Any], title: str = "", dpi: int = 120
) -> None:
    """Reliability plot: observed against nominal coverage of the predicted uncertainty,
    position and rotation (``uwpose.calibration.calibration_report``); the diagonal is a
    calibrated model, below it over-confident, above it under-confident."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 5), layout="constrained")
    levels = report["reliability_levels"]
    ax.plot([0, 1], [0, 1], color="grey", linestyle="--", linewidth=0.8, label="calibrated")
    for group in GROUPS:
        block = report[group]
        label = f"{group} (2 sigma {100 * block['coverage']['2sigma']:.1f} %)"
        ax.plot(levels, block["reliability"], marker="o", label=label)
    ax.set(xlabel="nominal coverage", ylabel="observed fraction of frames", xlim=(0, 1))
    ax.set_ylim(0, 1.01)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    fig.suptitle(title or "calibration")
    save_figure(fig, path, dpi)
    plt.close(fig)


def write_calibration_csv(path: str | os.PathLike, report: Mapping[str, Any]) -> None:
    """calibration.csv: nominal level, observed coverage of position and of rotation."""
    with atomic_file(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(CALIBRATION_CSV_HEADER)
        for row in reliability_rows(report):
            writer.writerow([f"{v:.6g}" for v in row])
