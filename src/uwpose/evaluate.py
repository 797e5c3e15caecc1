"""The evaluate stage: one checkpoint on one split of its normalised dataset.

``uwpose evaluate checkpoint=models/M-D/best.ckpt data.name=D out_dir=reports/eval/M-D``
writes atomically into ``out_dir`` (docs/architecture.md, "Training and evaluation
outputs"): metrics.json, predictions.csv, true.tum / pred.tum (TUM trajectory files
for evo), trajectory.png (the paper's Figure 4), error_cdf.png, error_time.png and
error_cdf.csv, and logs the metrics (prefixed with the split, ``test_``) and the files
into the checkpoint's MLflow training run.

The model runs in eval mode under ``torch.inference_mode`` (dropout off, identical
numbers on every run); the checkpoint's normalisation statistics must be those of
the normalised directory, or the de-normalised positions would be wrong.
"""

from __future__ import annotations

import csv
import logging
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from uwpose import baselines, calibration, log, metrics, plots, rundir
from uwpose.atomic import atomic_dir, atomic_file, check_output_target, read_json, write_json
from uwpose.baseline_format import read_baselines
from uwpose.checkpoint import CROP, DATASET, SOURCE_FINGERPRINT, check_normalisation, load_model
from uwpose.config import portable_path
from uwpose.errors import CheckpointError, ConfigError
from uwpose.geometry import canonical_quat
from uwpose.normalised import STATS_NAME, NormalisedData, NormalisedSplit, load_normalised
from uwpose.rundir import SUMMARY_NAME
from uwpose.trajectory_io import write_tum

logger = logging.getLogger(__name__)

FORMAT_NAME = "uwpose-metrics"
FORMAT_VERSION = 1
POSE_COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")


def resolve_device(name: str):
    import torch

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} but no CUDA device is available (use device=cpu)")
    return torch.device(name)


def _numpy(value: Any) -> np.ndarray:
    if hasattr(value, "detach"):
        value = value.detach().to("cpu").double().numpy()
    return np.asarray(value, dtype=np.float64)


def predict_split(
    model, data: NormalisedData, split: str, n: int, cfg: DictConfig, device
) -> tuple[np.ndarray, float, np.ndarray | None]:
    """(N, 7) metric predictions in split row order, inference ms per image, and the
    (N, 6) calibrated standard deviations (m, rad; None: the model predicts none)."""
    import torch

    from uwpose.data.splits import split_loader

    crop = int(model.hparams["normalisation"][CROP])
    loader = split_loader(data, split, crop, cfg.data.batch_size, cfg.data.num_workers)
    predictions = np.full((n, 7), np.nan)
    stds = np.full((n, 6), np.nan) if model.has_uncertainty else None
    seen = np.zeros(n, dtype=bool)
    timed_s, timed_images, total_s = 0.0, 0, 0.0
    model.eval()
    with torch.inference_mode():
        batches = log.progress(loader, desc=f"evaluate {split}", unit="batch")
        for batch_index, batch in enumerate(batches):
            images = batch["image"].to(device)
            start = time.perf_counter()
            position, quaternion, std = model.predict_metric_std(images)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            elapsed = time.perf_counter() - start
            total_s += elapsed
            if batch_index >= cfg.timing.warmup_batches:
                timed_s, timed_images = timed_s + elapsed, timed_images + len(images)
            index = _numpy(batch["index"]).astype(np.int64)
            predictions[index] = np.concatenate([_numpy(position), _numpy(quaternion)], axis=1)
            if stds is not None:
                stds[index] = _numpy(std)
            seen[index] = True
    if not seen.all():
        raise RuntimeError(f"data loader for split {split!r} left {int((~seen).sum())} rows out")
    if timed_images == 0:  # no batch after the warm-up: time them all rather than none
        timed_s, timed_images = total_s, n
    return predictions, 1000.0 * timed_s / timed_images, stds


def run_baselines(
    data: NormalisedData, split: str, cfg: DictConfig
) -> dict[str, baselines.BaselineAnswer]:
    """method -> answer on ``split``: read from the dataset's `uwpose baselines` folder
    (baselines.dir) when given, else computed here with conf/baselines/default.yaml."""
    query = data.split(split)
    if cfg.dir is not None:
        ids = [f["id"] for f in query.frames]
        return read_baselines(Path(cfg.dir), split, ids, data.stats["source_fingerprint"])
    train = data.split("train")
    settings = baselines.settings(list(cfg.set))
    return baselines.compute(train.images, train.poses, {split: query.images}, settings)[split]


def _errors(truth: np.ndarray, pred: np.ndarray, ids: list[str]) -> metrics.PoseErrors:
    return metrics.pose_errors(truth[:, :3], truth[:, 3:7], pred[:, :3], pred[:, 3:7], ids)


def write_predictions(
    path: Path,
    frames: list[dict[str, str]],
    truth: np.ndarray,
    pred: np.ndarray,
    errors: metrics.PoseErrors,
    nn_ids: list[str] | None,
    std: np.ndarray | None = None,
) -> None:
    """``std``: (N, 6) calibrated standard deviations (m, rad), written as
    calibration.STD_COLUMNS (m, deg) when the model predicts them."""
    header = ["id", "timestamp", "sequence"]
    header += [f"true_{c}" for c in POSE_COLUMNS] + [f"pred_{c}" for c in POSE_COLUMNS]
    header += ["position_error_m", "orientation_error_deg"]
    header += list(calibration.STD_COLUMNS) if std is not None else []
    header += ["nn_train_id"] if nn_ids is not None else []
    std_columns = calibration.std_to_columns(std) if std is not None else None
    with atomic_file(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(header)
        for i, frame in enumerate(frames):
            row = [frame["id"], frame["timestamp"], frame.get("sequence", "")]
            row += [f"{v:.9g}" for v in (*truth[i], *pred[i])]
            row += [f"{errors.position_m[i]:.9g}", f"{errors.orientation_deg[i]:.9g}"]
            row += [f"{v:.9g}" for v in std_columns[i]] if std_columns is not None else []
            row += [nn_ids[i]] if nn_ids is not None else []
            writer.writerow(row)


def sequence_rows(frames: list[dict[str, str]]) -> dict[str, np.ndarray]:
    """Row indices of each sequence (pass) of a split, by a file-safe name; {} where the
    split holds a single sequence (its true.tum / pred.tum are that pass already)."""
    names = np.array([frame.get("sequence", "") for frame in frames], dtype=object)
    unique = list(dict.fromkeys(names))
    if len(unique) < 2:
        return {}
    safe = {name: re.sub(r"[^A-Za-z0-9._-]", "_", str(name)) or "sequence" for name in unique}
    if len(set(safe.values())) < len(unique):  # two names alike once made safe: number them
        safe = {name: f"{i:02d}-{safe[name]}" for i, name in enumerate(unique)}
    return {safe[name]: np.flatnonzero(names == name) for name in unique}


def _train_summary(checkpoint: Path, cfg: DictConfig, model) -> dict[str, Any] | None:
    """The training summary of the checkpoint's run; None only under allow_missing_summary.

    A best.ckpt alone is what a killed run leaves, and a summary beside another run's
    best.ckpt was how two runs mixed: the summary must name the checkpoint's epoch and
    dataset (and configuration, where both record it)."""
    path = Path(cfg.train_summary) if cfg.train_summary else checkpoint.parent / SUMMARY_NAME
    allow = bool(cfg.get("allow_missing_summary", False))
    hint = "or pass allow_missing_summary=true to evaluate it anyway (not logged to MLflow)"
    if not path.is_file():
        problem = (
            f"{path}: file not found; {checkpoint} has no training summary (a run stopped "
            f"before it finished leaves none): finish it with `uwpose train ... resume=auto`, "
            f"{hint}"
        )
    else:
        summary = read_json(path)
        norm = model.hparams["normalisation"]
        mismatch = rundir.summary_mismatch(
            summary, model.checkpoint_epoch, norm.get(SOURCE_FINGERPRINT), model.run_identity
        )
        if mismatch is None:
            return summary
        problem = f"{path}: {mismatch} (checkpoint {checkpoint}); {hint}"
    if not allow:
        raise CheckpointError(problem)
    logger.warning(f"allow_missing_summary: {problem.split(';')[0]}")
    return None


def _run_id(summary: dict | None) -> str | None:
    return (summary or {}).get("mlflow_run_id") or None


def _model_name(summary: dict | None, model) -> str:
    from uwpose.models import model_name

    if summary and summary.get("model"):
        return str(summary["model"])
    return model_name(dict(model.hparams["model"]))


def mlflow_metrics(result: dict[str, Any], prefix: str) -> dict[str, float]:
    """The flat metric names logged to MLflow, e.g. test_position_error_m_median."""
    keys = ("position_error_m", "orientation_error_deg", "position_axis_error_m", "rpy_error_deg")
    flat = metrics.flatten({k: result[k] for k in keys}, prefix)
    for key, acc in result["accuracy"].items():
        flat[f"{prefix}accuracy_{key}"] = acc["fraction"]
    if np.isfinite(result["inference_ms_per_image"]):
        flat[f"{prefix}inference_ms_per_image"] = result["inference_ms_per_image"]
    for name, block in result.get("baselines", {}).items():
        for key in ("position_error_m", "orientation_error_deg"):
            flat.update(metrics.flatten(block[key], f"{prefix}baseline_{name}_{key}_"))
    for group in calibration.GROUPS if "calibration" in result else ():
        block = result["calibration"][group]
        flat[f"{prefix}calibration_{group}_nll_mean"] = block["nll_mean"]
        # e.g. test_calibration_position_coverage_2sigma
        for level, value in block["coverage"].items():
            flat[f"{prefix}calibration_{group}_coverage_{level}"] = value
    return flat


def log_to_mlflow(result: dict[str, Any], files: Path, summary: dict, cfg: DictConfig) -> str:
    import mlflow
    from mlflow.exceptions import MlflowException

    uri = cfg.mlflow.tracking_uri or os.environ.get("MLFLOW_TRACKING_URI")
    uri = uri or summary.get("tracking_uri")
    if not uri:
        raise ConfigError("train_summary.json, field 'tracking_uri': missing and no override set")
    mlflow.set_tracking_uri(uri)
    run_id = summary.get("mlflow_run_id")
    try:
        mlflow.get_run(run_id)
    except MlflowException as exc:
        raise ConfigError(
            f"train_summary.json, field 'mlflow_run_id': run {run_id!r} not found in {uri} "
            f"({exc.message}); set MLFLOW_TRACKING_URI to the store training used, or "
            "mlflow.enabled=false"
        ) from None
    with mlflow.start_run(run_id=run_id):
        mlflow.log_metrics(mlflow_metrics(result, f"{result['split']}_"))
        mlflow.set_tag(f"evaluated_{result['split']}", "true")
        mlflow.log_artifacts(str(files), artifact_path=f"evaluate/{result['split']}")
    return uri


def _model_info(model, summary: dict | None) -> dict[str, Any]:
    """backbone, head and beta: from the train summary, else the checkpoint's hparams."""
    hparams = model.hparams
    loss = hparams.get("loss") or {}
    fallback = {
        "backbone": hparams["model"].get("backbone"),
        "head": hparams["model"].get("head"),
        "beta": loss.get("beta"),
    }
    info = {k: (summary or {}).get(k, fallback[k]) for k in fallback}
    # Checkpoints from before the metric loss trained on normalised positions.
    info["position_units"] = loss.get("position_units", "normalised")
    return info


def _baseline_results(
    data: NormalisedData, split: NormalisedSplit, cfg: DictConfig, thresholds: list, curves: dict
) -> tuple[dict[str, Any], list[str] | None]:
    """Baseline metrics blocks; adds their error curves to ``curves``; the training frame
    ids the thumbnail retrieval matched (predictions.csv names them)."""
    ids = [f["id"] for f in split.frames]
    train_ids = np.array([f["id"] for f in data.split("train").frames])
    blocks, nn_ids = {}, None
    for key, answer in run_baselines(data, cfg.split, cfg.baselines).items():
        errors = _errors(split.poses, answer.poses, ids)
        if key == "nearest_neighbour":
            nn_ids = train_ids[answer.train_rows].tolist()
        blocks[key] = {**metrics.error_report(errors, thresholds), **answer.info}
        curves[baselines.LABELS.get(key, key)] = (errors.position_m, errors.orientation_deg)
    return blocks, nn_ids


def _load_checked(cfg: DictConfig) -> tuple[Path, NormalisedData, Any, Any]:
    """Checkpoint path, normalised data, eval-mode model and device, checked to agree."""
    if cfg.split == "train":
        raise ConfigError("split=train: evaluate reports held-out splits (val, test, unexplored)")
    checkpoint = Path(cfg.checkpoint)
    data = load_normalised(cfg.data.root)
    device = resolve_device(cfg.device)
    model = load_model(checkpoint, device)
    norm = dict(model.hparams["normalisation"])
    check_normalisation(norm, data.stats, str(checkpoint), data.root / STATS_NAME)
    if norm.get(DATASET) != cfg.data.name:
        raise ConfigError(
            f"{checkpoint}: trained on dataset {norm.get(DATASET)!r}, "
            f"but data.name={cfg.data.name!r}"
        )
    return checkpoint, data, model, device


def calibration_result(model, truth: np.ndarray, pred: np.ndarray, std: np.ndarray) -> dict:
    """metrics.json's ``calibration`` block: the predicted uncertainty against the errors."""
    residual = calibration.residuals(truth[:, :3], truth[:, 3:7], pred[:, :3], pred[:, 3:7])
    record = model.calibration or {}
    if not record:
        logger.warning("the checkpoint holds no validation calibration: raw variances")
    return calibration.calibration_report(
        residual,
        std,
        record.get("variance_scale"),
        record.get("constant_variance"),
        record.get("log_affine"),
    )


def _write_outputs(
    out_dir: Path, cfg: DictConfig, result: dict, split: NormalisedSplit, pred: np.ndarray,
    errors: metrics.PoseErrors, curves: dict, nn_ids: list[str] | None, summary: dict | None,
    std: np.ndarray | None = None,
) -> None:  # fmt: skip
    title = f"{result['model']} on {result['dataset']} ({result['split']})"
    with atomic_dir(out_dir) as tmp:
        write_json(tmp / "metrics.json", _json_safe(result))
        write_predictions(
            tmp / "predictions.csv", split.frames, split.poses, pred, errors, nn_ids, std
        )
        if "calibration" in result:
            plots.write_calibration_csv(tmp / "calibration.csv", result["calibration"])
            plots.calibration_figure(
                tmp / "calibration.png", result["calibration"], title, cfg.plots.dpi
            )
        write_tum(tmp / "true.tum", split.timestamps, split.poses)
        write_tum(tmp / "pred.tum", split.timestamps, pred)
        for name, rows in sequence_rows(split.frames).items():
            # One trajectory per pass as well: passes of one split may share stamps,
            # which evo would pair across passes in the split's files.
            write_tum(
                tmp / "sequences" / f"{name}.true.tum", split.timestamps[rows], split.poses[rows]
            )
            write_tum(tmp / "sequences" / f"{name}.pred.tum", split.timestamps[rows], pred[rows])
        plots.write_all(tmp, split.timestamps, split.poses, pred, curves, title, cfg.plots.dpi)
        if cfg.mlflow.enabled and _run_id(summary):
            # Logged from the temporary directory: a failed log leaves no output either.
            result["mlflow_tracking_uri"] = log_to_mlflow(result, tmp, summary, cfg)
            write_json(tmp / "metrics.json", _json_safe(result))


def _skip_missing(cfg: DictConfig, data: NormalisedData, out_dir: Path) -> dict[str, Any]:
    """metrics.json of a split the dataset does not have (``skip_missing_split``)."""
    result = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "dataset": cfg.data.name,
        "split": cfg.split,
        "n": 0,
        "skipped": f"{data.root / STATS_NAME} has no {cfg.split!r} rows",
    }
    with atomic_dir(out_dir) as tmp:
        write_json(tmp / "metrics.json", result)
    return result


def _may_skip(cfg: DictConfig) -> bool:
    """skip_missing_split: true, or a list of the splits a dataset may lack."""
    skip = cfg.get("skip_missing_split", False)
    if isinstance(skip, bool):
        return skip
    if OmegaConf.is_list(skip):
        return cfg.split in skip
    raise ConfigError(f"skip_missing_split: expected true, false or a list of splits, got {skip!r}")


def _out_dir(cfg: DictConfig, name: str) -> Path:
    if cfg.out_dir:
        return Path(cfg.out_dir)
    if cfg.split not in cfg.out_dirs:
        raise ConfigError(f"out_dirs: no folder for split {cfg.split!r}; set out_dir=...")
    return Path(cfg.out_dirs[cfg.split]) / f"{name}-{cfg.data.name}"


def run_evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.checkpoint`` on ``cfg.split`` of ``cfg.data.root``; returns metrics.json."""
    checkpoint, data, model, device = _load_checked(cfg)
    summary = _train_summary(checkpoint, cfg, model)
    name = _model_name(summary, model)
    check_output_target(_out_dir(cfg, name), "out_dir")  # before computing any metric
    if _may_skip(cfg) and not data.has_split(cfg.split):
        return _skip_missing(cfg, data, _out_dir(cfg, name))
    split = data.split(cfg.split)
    ids = [f["id"] for f in split.frames]
    pred, ms_per_image, std = predict_split(model, data, cfg.split, len(split), cfg, device)
    errors = _errors(split.poses, pred, ids)  # raises on a NaN or zero prediction
    pred[:, 3:7] = canonical_quat(pred[:, 3:7])
    thresholds = OmegaConf.to_container(cfg.metrics.thresholds)
    result: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "model": name,
        "dataset": cfg.data.name,
        "split": cfg.split,
        **_model_info(model, summary),
        "checkpoint": portable_path(checkpoint),
        "mlflow_run_id": _run_id(summary),
        "dataset_fingerprint": data.stats["source_fingerprint"],
        **metrics.error_report(errors, thresholds),
        "inference_ms_per_image": ms_per_image,
        "inference": _inference_info(device, cfg),
    }
    if std is not None:
        result["calibration"] = calibration_result(model, split.poses, pred, std)
    curves = {name: (errors.position_m, errors.orientation_deg)}
    nn_ids = None
    if cfg.baselines.enabled:
        result["baselines"], nn_ids = _baseline_results(data, split, cfg, thresholds, curves)
    _write_outputs(
        _out_dir(cfg, name), cfg, result, split, pred, errors, curves, nn_ids, summary, std
    )
    if cfg.mlflow.enabled and not _run_id(summary):
        logger.warning(f"no MLflow run in a train_summary.json beside {checkpoint}; "
                       "metrics not logged to MLflow")  # fmt: skip
    return result


def _inference_info(device, cfg: DictConfig) -> dict[str, Any]:
    import torch

    return {
        "device": str(device),
        "batch_size": int(cfg.data.batch_size),
        "torch_threads": torch.get_num_threads(),
        "warmup_batches": int(cfg.timing.warmup_batches),
    }


def _json_safe(value: Any) -> Any:
    """NaN (e.g. an untimed inference) as null: metrics.json stays strict JSON."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _log_summary(result: dict[str, Any]) -> None:
    if result.get("skipped"):
        logger.info(f"{result['split']} skipped: {result['skipped']}")
        return
    pos, ori = result["position_error_m"], result["orientation_error_deg"]
    line = (
        f"{result['model']} on {result['dataset']}/{result['split']} (n={result['n']}): "
        f"position mean {pos['mean']:.4f} m, median {pos['median']:.4f} m; "
        f"orientation mean {ori['mean']:.2f} deg, median {ori['median']:.2f} deg"
    )
    logger.info(line)
    for key, block in result.get("baselines", {}).items():
        logger.info(
            f"  baseline {key}: position median {block['position_error_m']['median']:.4f} m"
        )


def hydra_entry() -> int:
    """`uwpose evaluate [overrides]`: Hydra app on conf/evaluate/evaluate.yaml."""
    from uwpose.entry import run_hydra

    return run_hydra("evaluate", _main, config_name="evaluate")  # conf/evaluate/evaluate.yaml


def _main(cfg: DictConfig) -> None:
    _log_summary(run_evaluate(cfg))
