"""The fuse verb: a held-out split's regressor poses fused with the vehicle's sensors.

``uwpose fuse DATASET --predictions reports/eval/M-D/predictions.csv --out DIR
[--val-predictions reports/eval-val/M-D/predictions.csv] [--smooth] [--set KEY=VALUE]``
runs the error-state EKF of ``uwpose.fusion`` over each sequence of the predictions:
IMU propagation, depth and DVL updates from the dataset's sensor tables
(``sensors/<sequence>/{imu,depth,dvl}.csv``, extrinsics from metadata.json), and one
pose update per frame under its covariance, gated by chi-square. The pose covariance
comes from the predictions' own ``pred_std_*`` columns where the model predicts them
(a diagonal over (dp, eps)), else from the residuals of a validation predictions.csv
(their second moment over (dp, eps)), else from conf/fuse/default.yaml ``pose.*_std``.
Causal by default; ``--smooth`` adds the RTS pass (offline). DIR gets fused.csv,
fused.tum, true.tum (and sequences/ for a split of several passes), metrics.json and a
trajectory figure per sequence, written whole or not at all. A dataset without sensor
tables, or a split that evaluate skipped, gets a metrics.json saying so.
"""

from __future__ import annotations

import csv
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwpose import calibration, fusion
from uwpose.atomic import atomic_dir, atomic_file, check_output_target, read_json, write_json
from uwpose.calibration import STD_COLUMNS
from uwpose.dataset import METADATA_NAME, Dataset, load_dataset
from uwpose.errors import ConfigError, DatasetError, InputNotFoundError, RecordingError
from uwpose.trajectory_io import write_tum

logger = logging.getLogger(__name__)

FORMAT_NAME = "uwpose-fuse"
FORMAT_VERSION = 1
POSE_COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")
# A model that predicts its uncertainty writes these: standard deviations of a diagonal
# covariance over (dp in W, eps rotation vector in W, left perturbation), PoseStream's.
MIN_RESIDUALS = 12  # validation rows for a 6 x 6 residual covariance (21 unknowns, 6 each)
UNFUSED = "unfused"  # the gate column of a frame before the filter started


@dataclass(frozen=True)
class Predictions:
    """The rows of one predictions.csv (evaluate's): truth and prediction per frame."""

    path: Path
    ids: list[str]
    timestamps: np.ndarray  # (N,) s
    stamps_ns: np.ndarray  # (N,) the same, exact where the CSV has decimal seconds
    sequences: np.ndarray  # (N,) object
    truth: np.ndarray  # (N, 7) px py pz qw qx qy qz
    pred: np.ndarray  # (N, 7)
    std: np.ndarray | None  # (N, 6) m and deg (STD_COLUMNS), or None

    def __len__(self) -> int:
        return len(self.ids)


def _number(text: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DatasetError(f"{path}: line {line}, field '{column}': expected a number, "
                           f"got {text!r}") from None  # fmt: skip
    if not math.isfinite(value):
        raise DatasetError(f"{path}: line {line}, field '{column}': expected a finite number, "
                           f"got {text!r} (a missing frame is a missing row)")  # fmt: skip
    return value


def _stamp_ns(text: str, seconds: float) -> int:
    """Decimal seconds as integer nanoseconds, exactly (a float of 1.7e9 s keeps only
    0.2 us: a frame at the first IMU stamp could fall before it); else from the float."""
    whole, dot, frac = text.strip().partition(".")
    if whole.isdigit() and (not dot or (frac.isdigit() and len(frac) <= 9)):
        return int(whole) * 1_000_000_000 + int((frac + "000000000")[:9])
    return round(seconds * 1e9)


def read_predictions(path: Path) -> Predictions:
    """evaluate's predictions.csv, checked: every pose field a finite number, the
    ``pred_std_*`` columns all or none, and each positive."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
            header = list(rows[0]) if rows else []
    except FileNotFoundError:
        raise InputNotFoundError(f"{path}: predictions not found") from None
    poses = [f"{kind}_{c}" for kind in ("true", "pred") for c in POSE_COLUMNS]
    missing = [c for c in ("id", "timestamp", "sequence", *poses) if c not in header]
    if not rows or missing:
        what = "no rows" if not rows else f"missing the columns {missing}"
        raise DatasetError(f"{path}: {what} (expected evaluate's predictions.csv)")
    stds = [c for c in STD_COLUMNS if c in header]
    if stds and len(stds) != len(STD_COLUMNS):
        lacking = [c for c in STD_COLUMNS if c not in header]
        raise DatasetError(f"{path}: has {stds} but not {lacking}: all six or none")
    columns = poses + stds
    values = np.array(
        [[_number(row[c], path, i + 2, c) for c in columns] for i, row in enumerate(rows)]
    )
    std = values[:, 14:] if stds else None
    if std is not None and np.any(std <= 0):
        row, col = (int(v[0]) for v in np.nonzero(std <= 0))
        raise DatasetError(f"{path}: line {row + 2}, field '{stds[col]}': expected a "
                           "standard deviation > 0")  # fmt: skip
    seconds = [_number(row["timestamp"], path, i + 2, "timestamp") for i, row in enumerate(rows)]
    return Predictions(
        path=path,
        ids=[row["id"] for row in rows],
        timestamps=np.array(seconds),
        stamps_ns=np.array(
            [_stamp_ns(row["timestamp"], t) for row, t in zip(rows, seconds, strict=True)],
            dtype=np.int64,
        ),
        sequences=np.array([row["sequence"] for row in rows], dtype=object),
        truth=values[:, :7],
        pred=values[:, 7:14],
        std=std,
    )


def pose_residuals(truth: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """(N, 6) errors in PoseStream's convention (``uwpose.calibration.residuals``): dp in W
    and eps with R_pred = Exp(eps) R_true, a rotation vector in W (a left perturbation)."""
    return calibration.residuals(truth[:, :3], truth[:, 3:7], pred[:, :3], pred[:, 3:7])


def residual_covariance(val: Predictions) -> np.ndarray:
    """The 6 x 6 second moment of the validation residuals about zero: a bias of the
    regressor counts as error (the filter takes the poses as unbiased)."""
    if len(val) < MIN_RESIDUALS:
        raise DatasetError(f"{val.path}: {len(val)} rows; a residual covariance needs at "
                           f"least {MIN_RESIDUALS}")  # fmt: skip
    r = pose_residuals(val.truth, val.pred)
    cov = r.T @ r / len(r)
    smallest = float(np.linalg.eigvalsh(cov).min())
    if smallest <= 1e-12 * max(float(np.trace(cov)), 1e-300):
        raise DatasetError(f"{val.path}: the residual covariance is singular (smallest "
                           f"eigenvalue {smallest:.3g}): are pred and true the same?")  # fmt: skip
    return cov


def diagonal_covariances(std: np.ndarray) -> np.ndarray:
    """(N, 6, 6) from the ``pred_std_*`` columns (m, deg)."""
    sigma = np.concatenate([std[:, :3], np.radians(std[:, 3:])], axis=1)
    return np.einsum("ni,ij->nij", sigma**2, np.eye(6))


def covariance_source(
    preds: Predictions, val: Predictions | None, settings: fusion.FusionSettings
) -> tuple[np.ndarray | None, dict[str, Any]]:
    """The pose covariance (per row, one for all, or None for the settings' stds) and what
    metrics.json says about it."""
    if preds.std is not None:
        return diagonal_covariances(preds.std), {"source": "predicted", "columns": STD_COLUMNS}
    if val is not None:
        cov = residual_covariance(val)
        stds = np.sqrt(np.diag(cov))
        return cov, {
            "source": "validation residuals",
            "file": str(val.path),
            "n": len(val),
            "position_std_m": stds[:3].tolist(),
            "orientation_std_deg": np.degrees(stds[3:]).tolist(),
            "covariance": cov.tolist(),
        }
    return None, {
        "source": "conf/fuse/default.yaml",
        "position_std_m": settings.pose.position_std,
        "orientation_std_deg": settings.pose.orientation_std_deg,
    }


# --- the dataset's sensors -------------------------------------------------------------


def _extrinsic(extrinsics: dict[str, Any], key: str, meta: Path, needed: bool):
    entry = extrinsics.get(key)
    if entry is None:
        if needed:
            raise DatasetError(f"{meta}, field 'sensors.extrinsics.{key}': missing (the "
                               "fusion needs where the sensor sits on the body)")  # fmt: skip
        return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    try:
        return np.asarray(entry["position"], float), np.asarray(entry["quaternion"], float)
    except (KeyError, TypeError, ValueError):
        raise DatasetError(f"{meta}, field 'sensors.extrinsics.{key}': expected position "
                           "[x, y, z] and quaternion [w, x, y, z]") from None  # fmt: skip


def extrinsics_of(dataset: Dataset, kinds: set[str]) -> fusion.Extrinsics:
    """T_BC, the depth sensor's and the DVL's place on the body, from metadata.json."""
    meta = dataset.root / METADATA_NAME
    extrinsics = (dataset.metadata.get("sensors") or {}).get("extrinsics") or {}
    t_bc, q_bc = _extrinsic(extrinsics, "T_body_camera", meta, True)
    t_bp, _ = _extrinsic(extrinsics, "T_body_depth", meta, "depth" in kinds)
    t_bd, q_bd = _extrinsic(extrinsics, "T_body_dvl", meta, "dvl" in kinds)
    try:
        return fusion.Extrinsics(t_bc, q_bc, t_bp, q_bd, t_bd)
    except ConfigError as exc:
        raise DatasetError(f"{meta}, field 'sensors': {exc}") from None


@dataclass(frozen=True)
class SequenceStreams:
    imu: fusion.ImuStream
    depth: fusion.DepthStream | None
    dvl: fusion.DvlStream | None
    t0_ns: int  # the first IMU stamp: streams are in seconds since it (float precision)
    where: str  # the sensor folder, for messages


def sequence_streams(
    dataset: Dataset, sequence: str, settings: fusion.FusionSettings
) -> SequenceStreams:
    """The sequence's sensor tables as fusion streams; an absent sequence or IMU table is
    an error naming metadata.json's field."""
    meta = dataset.root / METADATA_NAME
    if sequence not in dataset.sensor_sequences():
        have = ", ".join(dataset.sensor_sequences())
        raise DatasetError(f"{meta}, field 'sensors.tables': no sensor tables for sequence "
                           f"{sequence!r} (has: {have})")  # fmt: skip
    tables = dataset.sensors(sequence)
    if "imu" not in tables:
        raise DatasetError(f"{meta}, field 'sensors.tables.{sequence}.imu': missing; the "
                           f"fusion propagates with the IMU (has: {sorted(tables)})")  # fmt: skip
    t0 = int(tables["imu"].stamps_ns[0])

    def seconds(kind: str) -> np.ndarray:
        return (tables[kind].stamps_ns - t0) * 1e-9

    imu = tables["imu"].values
    depth = dvl = None
    if "depth" in tables:
        depth = fusion.DepthStream(seconds("depth"), tables["depth"].values[:, 0],
                                   settings.depth.std)  # fmt: skip
    if "dvl" in tables:
        dvl = fusion.DvlStream(seconds("dvl"), tables["dvl"].values, settings.dvl.std)
    return SequenceStreams(
        fusion.ImuStream(seconds("imu"), imu[:, :3], imu[:, 3:]),
        depth,
        dvl,
        t0,
        str(dataset.root / "sensors" / sequence),
    )


# --- fusion per sequence ---------------------------------------------------------------


@dataclass(frozen=True)
class Fused:
    """The split's fused poses in the predictions' row order (NaN where unfused)."""

    poses: np.ndarray  # (N, 7)
    std: np.ndarray  # (N, 6) m, deg: sqrt of the fused covariance's diagonal
    gate: list[str]  # per row: accepted, rejected, forced (past the gate after a run of
    # rejections, max_rejected_run) or unfused (before the filter started)
    filtered: np.ndarray  # (N, 7) the causal estimate (== poses unless smoothing)
    counts: dict[str, dict[str, dict[str, int]]]  # sequence -> stream -> used/rejected/skipped


def _check_increasing(preds: Predictions, rows: np.ndarray, sequence: str) -> None:
    step = np.diff(preds.stamps_ns[rows])
    if np.any(step <= 0):
        k = int(np.argmax(step <= 0)) + 1
        raise DatasetError(
            f"{preds.path}: line {int(rows[k]) + 2}, field 'timestamp': "
            f"{preds.timestamps[rows[k]]:.6f} s does not come after "
            f"{preds.timestamps[rows[k - 1]]:.6f} s in sequence {sequence!r} (the poses of a "
            "sequence must be in time order)"
        )


def _sequences(preds: Predictions) -> dict[str, np.ndarray]:
    names = list(dict.fromkeys(preds.sequences.tolist()))
    return {name: np.flatnonzero(preds.sequences == name) for name in names}


def fuse_split(
    dataset: Dataset,
    preds: Predictions,
    covariance: np.ndarray | None,
    settings: fusion.FusionSettings,
) -> Fused:
    n = len(preds)
    poses, filtered, std = np.full((n, 7), np.nan), np.full((n, 7), np.nan), np.full((n, 6), np.nan)
    gate = [UNFUSED] * n
    counts: dict[str, dict[str, dict[str, int]]] = {}
    tables = (dataset.metadata.get("sensors") or {}).get("tables") or {}
    kinds = {kind for by_kind in tables.values() for kind in by_kind}
    extrinsics = extrinsics_of(dataset, kinds)
    for sequence, rows in _sequences(preds).items():
        _check_increasing(preds, rows, sequence)
        streams = sequence_streams(dataset, sequence, settings)
        cov = covariance[rows] if covariance is not None and covariance.ndim == 3 else covariance
        t = (preds.stamps_ns[rows] - streams.t0_ns) * 1e-9
        try:
            pose_stream = fusion.PoseStream(t, preds.pred[rows, :3], preds.pred[rows, 3:], cov)
            result = fusion.fuse(streams.imu, pose_stream, settings, extrinsics,
                                 depth=streams.depth, dvl=streams.dvl)  # fmt: skip
        except (RecordingError, ConfigError) as exc:
            raise RecordingError(f"sequence {sequence!r} of {preds.path} with the sensors "
                                 f"of {streams.where}: {exc}") from None  # fmt: skip
        index = rows[result.frame_index]
        best = result.smoothed or result.filtered
        poses[index] = np.concatenate([best.position, best.quaternion], axis=1)
        filtered[index] = np.concatenate(
            [result.filtered.position, result.filtered.quaternion], axis=1
        )
        diag = np.sqrt(np.diagonal(best.covariance, axis1=1, axis2=2))
        std[index] = np.concatenate([diag[:, :3], np.degrees(diag[:, 3:])], axis=1)
        outcomes = zip(
            index.tolist(), result.accepted.tolist(), result.forced.tolist(), strict=True
        )
        for row, accepted, forced in outcomes:
            gate[row] = "forced" if forced else "accepted" if accepted else "rejected"
        counts[sequence] = {k: vars(v) for k, v in result.counts.items()}
        logger.info(f"{sequence}: {len(index)} of {len(rows)} poses fused, "
                    f"{int((~result.accepted).sum())} gated out")  # fmt: skip
    return Fused(poses, std, gate, filtered, counts)


# --- outputs ---------------------------------------------------------------------------


def _errors(truth: np.ndarray, poses: np.ndarray):
    from uwpose.metrics import pose_errors

    return pose_errors(truth[:, :3], truth[:, 3:], poses[:, :3], poses[:, 3:])


def _stats(errors) -> dict[str, Any]:
    from uwpose.metrics import summary

    return {
        "position_error_m": summary(errors.position_m),
        "orientation_error_deg": summary(errors.orientation_deg),
    }


def _change(raw: dict[str, Any], fused: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Fused against raw in % (negative: fusion lowered the error)."""
    return {
        key: {
            stat: 100.0 * (fused[key][stat] / raw[key][stat] - 1.0) if raw[key][stat] else 0.0
            for stat in ("median", "p90", "mean")
        }
        for key in ("position_error_m", "orientation_error_deg")
    }


def split_metrics(preds: Predictions, fused: Fused, smooth: bool) -> dict[str, Any]:
    """Raw and fused statistics over the frames that have a fused pose (the same frames
    for both), the change in %, and the gate counts."""
    done = np.flatnonzero([g != UNFUSED for g in fused.gate])
    truth = preds.truth[done]
    raw = _stats(_errors(truth, preds.pred[done]))
    out = _stats(_errors(truth, fused.poses[done]))
    result: dict[str, Any] = {
        "n": len(preds),
        "n_fused": len(done),
        "estimate": "smoothed" if smooth else "filtered",
        "raw": raw,
        "fused": out,
        "change_percent": _change(raw, out),
    }
    if smooth:
        result["filtered"] = _stats(_errors(truth, fused.filtered[done]))
    keys = ("used", "rejected", "skipped", "forced")
    total = {k: dict.fromkeys(keys, 0) for k in ("imu", "depth", "dvl", "pose")}
    for by_stream in fused.counts.values():
        for stream, counts in by_stream.items():
            for key, value in counts.items():
                total[stream][key] += value
    result["gated"] = {stream: total[stream]["rejected"] for stream in ("pose", "depth", "dvl")}
    result["forced"] = {stream: total[stream]["forced"] for stream in ("pose", "depth", "dvl")}
    result["counts"] = total
    result["sequences"] = fused.counts
    return result


def _fmt(value: float) -> str:
    return "" if not math.isfinite(value) else f"{value:.9g}"


def write_fused_csv(path: Path, preds: Predictions, fused: Fused) -> None:
    done = np.array([g != UNFUSED for g in fused.gate])
    fused_errors = np.full((len(preds), 2), np.nan)
    if done.any():
        errors = _errors(preds.truth[done], fused.poses[done])
        fused_errors[done] = np.stack([errors.position_m, errors.orientation_deg], axis=1)
    raw = _errors(preds.truth, preds.pred)
    header = ["id", "timestamp", "sequence", *(f"fused_{c}" for c in POSE_COLUMNS)]
    header += ["fused_std_x_m", "fused_std_y_m", "fused_std_z_m"]
    header += ["fused_std_rx_deg", "fused_std_ry_deg", "fused_std_rz_deg"]
    header += ["fused_position_error_m", "fused_orientation_error_deg"]
    header += ["raw_position_error_m", "raw_orientation_error_deg", "gate"]
    with atomic_file(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(header)
        for i, ident in enumerate(preds.ids):
            row = [ident, f"{preds.timestamps[i]:.9f}", preds.sequences[i]]
            row += [_fmt(v) for v in (*fused.poses[i], *fused.std[i], *fused_errors[i])]
            row += [
                _fmt(raw.position_m[i]),
                _fmt(raw.orientation_deg[i]),
                fused.gate[i],
            ]
            writer.writerow(row)


def _safe_names(names: list[str]) -> dict[str, str]:
    safe = {n: re.sub(r"[^A-Za-z0-9._-]", "_", str(n)) or "sequence" for n in names}
    if len(set(safe.values())) < len(names):
        safe = {n: f"{i:02d}-{safe[n]}" for i, n in enumerate(names)}
    return safe


def _write_outputs(
    tmp: Path, preds: Predictions, fused: Fused, title: str, dpi: int | None
) -> None:
    """The tables and, unless ``dpi`` is None, a trajectory figure per sequence."""
    from uwpose.plots import fusion_trajectory_figure

    write_fused_csv(tmp / "fused.csv", preds, fused)
    groups = _sequences(preds)
    safe = _safe_names(list(groups))
    done = np.array([g != UNFUSED for g in fused.gate])
    write_tum(tmp / "fused.tum", preds.timestamps[done], fused.poses[done])
    write_tum(tmp / "true.tum", preds.timestamps, preds.truth)
    for name, rows in groups.items():
        if len(groups) > 1:  # passes of one split may share stamps: one pair per pass too
            kept = rows[done[rows]]
            write_tum(tmp / "sequences" / f"{safe[name]}.fused.tum",
                      preds.timestamps[kept], fused.poses[kept])  # fmt: skip
            write_tum(tmp / "sequences" / f"{safe[name]}.true.tum",
                      preds.timestamps[rows], preds.truth[rows])  # fmt: skip
        if dpi is None:
            continue
        fusion_trajectory_figure(
            tmp / f"trajectory-{safe[name]}.png",
            preds.timestamps[rows],
            preds.truth[rows],
            preds.pred[rows],
            fused.poses[rows],
            f"{title}, sequence {name}",
            dpi,
        )


def _skip(out: Path, reason: str, base: dict[str, Any]) -> dict[str, Any]:
    result = {**base, "n": 0, "skipped": reason}
    with atomic_dir(out) as tmp:
        write_json(tmp / "metrics.json", result)
    logger.info(f"fusion skipped: {reason}")
    return result


def _evaluation(predictions: Path) -> dict[str, Any]:
    """The metrics.json beside the predictions (model, split), or {}."""
    path = predictions.parent / "metrics.json"
    try:
        data = read_json(path)
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def run_fuse(
    dataset_dir: Path,
    predictions: Path,
    out: Path,
    val_predictions: Path | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    smooth: bool = False,
    dpi: int = 120,
    figures: bool = True,
) -> dict[str, Any]:
    """Fuse and write ``out``; returns metrics.json's content. ``figures`` false leaves
    out the trajectory figures (seconds each; the tables and metrics stay the same)."""
    settings = fusion.load([*overrides, *(["smooth=true"] if smooth else [])])
    check_output_target(out, "--out", directory=True)
    evaluation = _evaluation(Path(predictions))
    base = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "model": evaluation.get("model"),
        "dataset": Path(dataset_dir).name,
        "split": evaluation.get("split"),
        "predictions": str(predictions),
        "smooth": settings.smooth,
    }
    if not Path(predictions).is_file():
        if evaluation.get("skipped"):
            reason = f"evaluate skipped this split ({evaluation['skipped']})"
            return _skip(out, f"{Path(predictions).parent / 'metrics.json'}: {reason}", base)
        raise InputNotFoundError(f"{predictions}: predictions not found")
    dataset = load_dataset(dataset_dir)
    if not dataset.sensor_sequences():
        reason = (f"{dataset.root / METADATA_NAME} has no sensor tables (field 'sensors'): "
                  "no IMU to fuse the poses with")  # fmt: skip
        return _skip(out, reason, base)
    preds = read_predictions(predictions)
    val = read_predictions(val_predictions) if val_predictions is not None else None
    covariance, source = covariance_source(preds, val, settings)
    fused = fuse_split(dataset, preds, covariance, settings)
    result = {**base, "covariance": source, **split_metrics(preds, fused, settings.smooth)}
    result["gate_probability"] = {
        "pose": settings.pose.gate_probability,
        "depth": settings.depth.gate_probability,
        "dvl": settings.dvl.gate_probability,
    }
    title = f"{base['model'] or 'predictions'} on {base['dataset']}"
    title += f" ({base['split']} pass)" if base["split"] else ""
    with atomic_dir(out) as tmp:
        _write_outputs(tmp, preds, fused, title, dpi if figures else None)
        write_json(tmp / "metrics.json", result)
    return result


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "fuse",
        help="fuse a split's predicted poses with the vehicle's IMU, depth and DVL",
        description="Fuse the poses of evaluate's predictions.csv with the dataset's sensor "
        "tables (IMU, depth, DVL) in an error-state EKF (docs/fusion.md): each pose under its "
        "covariance (the model's pred_std_* columns, else the residuals of --val-predictions, "
        "else conf/fuse/default.yaml pose.*_std), outliers gated by chi-square. Causal unless "
        "--smooth. Writes OUT/fused.csv, fused.tum, true.tum, metrics.json and "
        "trajectory-<sequence>.png (raw, fused and true). A dataset without sensor tables "
        "gets a metrics.json that says fusion was skipped.",
    )
    parser.add_argument("dataset", type=Path, help="dataset folder (sensor tables, extrinsics)")
    parser.add_argument(
        "--predictions", type=Path, required=True, help="evaluate's predictions.csv of a split"
    )
    parser.add_argument(
        "--val-predictions",
        type=Path,
        help="a validation predictions.csv: the fixed pose covariance from its residuals "
        "(used when the predictions have no pred_std_* columns)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (replaced whole)")
    parser.add_argument(
        "--smooth", action="store_true", help="RTS smoother over the causal pass (offline)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of conf/fuse/default.yaml, e.g. pose.gate_probability=null "
        "(repeatable)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    result = run_fuse(
        args.dataset, args.predictions, args.out, args.val_predictions, args.set, args.smooth
    )
    if result.get("skipped"):
        return 0
    raw, fused = result["raw"], result["fused"]
    position = [b["position_error_m"]["median"] for b in (raw, fused)]
    orientation = [b["orientation_error_deg"]["median"] for b in (raw, fused)]
    logger.info(
        f"{args.out}: {result['n_fused']} of {result['n']} poses fused, "
        f"{result['gated']['pose']} gated out; median position {position[0]:.4f} -> "
        f"{position[1]:.4f} m, orientation {orientation[0]:.3f} -> {orientation[1]:.3f} deg"
    )
    return 0
