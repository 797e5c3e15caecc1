"""The train verb: a Hydra app composing data x model x loss x optimiser x trainer.

``uwpose train [overrides]`` runs one training; ``uwpose train -m a=1,2 b=x,y`` a
sweep (one MLflow parent run, trials nested under it). Outputs land in ``run_dir``
(docs/architecture.md, "Training and evaluation outputs"): ``best.ckpt`` (lowest
validation selection score, weights only), ``last.ckpt`` (full state, for
``resume=auto``) and ``train_summary.json``. A run directory belongs to one run
(uwpose.rundir): a fresh run refuses one that holds another run's files, and a resume
refuses a checkpoint of another seed, dataset or configuration.

Everything that can be wrong with the input (dataset, model settings, weights
file, run directory, stopping rule) is checked in ``prepare`` before the first
training step; a run that ends without a finite validation result fails.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uwpose import rundir
from uwpose.errors import CheckpointError, ConfigError
from uwpose.machine import processor
from uwpose.rundir import BEST_NAME, LAST_NAME, SUMMARY_NAME

logger = logging.getLogger(__name__)


@dataclass
class Prepared:
    """Everything built and checked before training starts."""

    cfg: DictConfig
    run_dir: Path
    datamodule: Any
    model: Any
    trainer: Any
    logger: Any
    best_checkpoint: Any
    baseline_m: float
    ckpt_path: str | None


def resolve_precision(precision: str, accelerator: str) -> str:
    """``auto``: bf16-mixed where the device has fast bf16, else 16-mixed (GPU) / 32 (CPU)."""
    if precision != "auto":
        return str(precision)
    import torch

    if accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available()):
        return "bf16-mixed" if torch.cuda.is_bf16_supported() else "16-mixed"
    return "bf16-mixed" if processor().fast_bf16 else "32-true"


def _container(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if node is not None else None


def _instantiate(node: Any, **kwargs: Any) -> Any:
    """hydra.utils.instantiate, re-raising the constructor's own input error unwrapped."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        return instantiate(node, **kwargs)
    except InstantiationException as exc:
        if isinstance(exc.__cause__, (ValueError, OSError)):
            raise exc.__cause__ from None
        raise


def build_datamodule(cfg: DictConfig) -> Any:
    datamodule = _instantiate(cfg.data)
    datamodule.require_split("train")
    datamodule.require_split("val")
    return datamodule


def build_model(cfg: DictConfig, datamodule: Any) -> Any:
    from uwpose.models import PoseRegressor

    return PoseRegressor(
        model=_container(cfg.model),
        normalisation=datamodule.normalisation(),
        loss=_container(cfg.loss),
        optimizer=_container(cfg.optimizer),
        scheduler=_container(cfg.get("scheduler")) or None,
        selection=_container(cfg.get("selection")) or None,
    )


def run_tags(cfg: DictConfig, model: Any, datamodule: Any) -> dict[str, str]:
    from uwpose import tracking

    commit = tracking.git_commit()  # two git subprocesses: once for both tags
    tags = {
        "model": model.config.display_name,
        "backbone": model.config.backbone,
        "head": model.config.head,
        "dataset": datamodule.name,
        "loss": str(cfg.loss.get("kind", "fixed")),
        "position_units": str(cfg.loss.get("position_units", "metric")),
        # float() so that loss.beta=10 and loss.beta=10.0 tag (and compare) alike
        "beta": "learned" if cfg.loss.get("beta") is None else str(float(cfg.loss.beta)),
        "git_commit": commit,
        "dataset_fingerprint": str(datamodule.normalised.stats.get("source_fingerprint")),
        "uwpose.run_dir": str(cfg.run_dir),
        **tracking.source_tags("uwpose train", commit),
    }
    parent = tracking.sweep_parent_run_id()
    if parent:
        tags[tracking.PARENT_TAG] = parent
    return tags


def build_logger(cfg: DictConfig, model: Any, datamodule: Any) -> Any:
    """An MLflow run with tags, the resolved config as params and as an artifact."""
    from uwpose import tracking

    tracking.check_logger_config(cfg.logger)
    if not cfg.logger.get("enabled", False):
        return None
    run_name = f"{model.config.display_name}-{datamodule.name}"
    logger = tracking.make_logger(cfg.logger, run_name, run_tags(cfg, model, datamodule))
    resolved = OmegaConf.to_container(cfg, resolve=True)
    params = tracking.flatten_params(resolved)
    params["model.parameters"] = str(model.describe()["parameters"])
    logger.log_hyperparams(params)
    logger.experiment.log_text(logger.run_id, OmegaConf.to_yaml(resolved), "config/train.yaml")
    return logger


def build_callbacks(cfg: DictConfig, with_logger: bool) -> tuple[list[Any], Any]:
    """Every ``callbacks.<name>`` with a ``_target_``; returns them and the best checkpoint."""
    callbacks, best = [], None
    for name, node in (cfg.get("callbacks") or {}).items():
        if node is None or not node.get("_target_"):
            continue
        if name == "lr_monitor" and not with_logger:
            continue  # LearningRateMonitor refuses a trainer without a logger
        callback = _instantiate(node)
        callbacks.append(callback)
        if name == "best_checkpoint":
            best = callback
    if best is None:
        raise ConfigError("callbacks.best_checkpoint: the best-checkpoint callback is required")
    return callbacks, best


def build_trainer(cfg: DictConfig, callbacks: list[Any], logger: Any) -> Any:
    trainer_cfg = OmegaConf.to_container(cfg.trainer, resolve=True)
    precision = resolve_precision(
        str(trainer_cfg.pop("precision", "auto")), trainer_cfg.get("accelerator", "auto")
    )
    return _instantiate(
        trainer_cfg,
        precision=precision,
        callbacks=callbacks,
        logger=logger if logger is not None else False,
        default_root_dir=str(cfg.run_dir),
    )


def check_stopping(cfg: DictConfig) -> None:
    """Training must end: ``max_epochs`` positive, or -1 / null with a step or time limit.

    Lightning reads max_epochs -1 as "forever" and 0 as "nothing"; neither is a run."""
    trainer = cfg.trainer
    epochs, steps = trainer.get("max_epochs"), trainer.get("max_steps", -1)
    if steps is not None and steps != -1 and not int(steps) > 0:
        raise ConfigError(f"trainer.max_steps: expected a positive number or -1, got {steps}")
    other_rule = (steps is not None and int(steps) > 0) or trainer.get("max_time")
    if epochs is None or int(epochs) == -1:
        if other_rule:
            return
        raise ConfigError(
            f"trainer.max_epochs={epochs}: training would never stop; set a positive "
            "trainer.max_epochs, or +trainer.max_steps / +trainer.max_time"
        )
    if not int(epochs) > 0:
        raise ConfigError(f"trainer.max_epochs: expected a positive number of epochs, got {epochs}")


def check_run_dir(cfg: DictConfig, run_dir: Path) -> None:
    """Before any work: run_dir writable, and not another run's unless resuming."""
    from uwpose.atomic import check_output_dir, remove_stale_temps

    check_output_dir(run_dir, "run_dir")
    for name in (BEST_NAME, LAST_NAME, SUMMARY_NAME):
        remove_stale_temps(run_dir / name)  # left by a killed run: up to 330 MB each
    resume = cfg.get("resume")
    elsewhere = (
        resume not in (None, "auto") and Path(str(resume)).resolve().parent != run_dir.resolve()
    )
    if not resume or elsewhere:
        rundir.check_fresh(run_dir)  # a checkpoint from elsewhere starts this run_dir's run
        return
    completed = (run_dir / SUMMARY_NAME).is_file()
    if resume == "auto" and completed and not (run_dir / LAST_NAME).is_file():
        raise ConfigError(
            f"run_dir {run_dir}: holds a completed run ({SUMMARY_NAME}) and no {LAST_NAME} "
            "to resume; choose another run_dir (or delete this one) to train again"
        )


def check_checkpoint_space(run_dir: Path, model: Any) -> None:
    """Before training: room for best.ckpt (the weights) and last.ckpt (about three times
    them: weights and two optimiser moments). A replaced checkpoint stays until its
    successor is complete, so at least the larger one's size must be free."""
    from uwpose.atomic import require_space
    from uwpose.models.checkpoint_io import tensor_bytes

    weights = tensor_bytes(model.state_dict())
    present = sum(
        p.stat().st_size for p in (run_dir / BEST_NAME, run_dir / LAST_NAME) if p.is_file()
    )
    require_space(run_dir / LAST_NAME, max(4 * weights - present, 3 * weights))


def resume_path(cfg: DictConfig, run_dir: Path, identity: dict[str, Any]) -> str | None:
    """``resume``: null (fresh), ``auto`` (run_dir/last.ckpt if present) or a checkpoint path.

    A checkpoint resumed must be of this run (``identity``): same seed, data and config.
    """
    resume = cfg.get("resume")
    if not resume:
        return None
    path = run_dir / LAST_NAME if resume == "auto" else Path(str(resume))
    if resume == "auto" and not path.is_file():
        best = run_dir / BEST_NAME
        if best.is_file():  # a run killed before its first last.ckpt: is it this one?
            rundir.check_resume(best, identity)
        logger.info(f"resume=auto: no {path}; starting from epoch 0")
        return None
    if not path.is_file():
        raise CheckpointError(f"resume: checkpoint {path} not found")
    rundir.check_resume(path, identity)
    return str(path)


def identity_of(cfg: DictConfig, datamodule: Any) -> dict[str, Any]:
    resolved = OmegaConf.to_container(cfg, resolve=True)
    ignore = list(cfg.get("resume_ignore") or [])
    return rundir.run_identity(resolved, ignore, datamodule.normalised.stats)


def prepare(cfg: DictConfig) -> Prepared:
    """Build and check data, model, logger and trainer; no training step runs here."""
    import lightning.pytorch as pl
    import torch

    check_stopping(cfg)
    calibration_method(cfg)  # a typo stops here, not after the training
    run_dir = Path(str(cfg.run_dir))
    check_run_dir(cfg, run_dir)
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg.threads))
    pl.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = build_datamodule(cfg)
    baseline = datamodule.mean_position_baseline("val")
    model = build_model(cfg, datamodule)
    model.run_identity = identity_of(cfg, datamodule)
    check_checkpoint_space(run_dir, model)
    ckpt_path = resume_path(cfg, run_dir, model.run_identity)
    logger = build_logger(cfg, model, datamodule)
    callbacks, best = build_callbacks(cfg, logger is not None)
    trainer = build_trainer(cfg, callbacks, logger)
    return Prepared(cfg, run_dir, datamodule, model, trainer, logger, best, baseline, ckpt_path)


def _progress(prep: Prepared) -> tuple[dict[str, float], int]:
    """Best validation metrics and epochs done, from the module or else from last.ckpt.

    Under ddp_spawn the training ran in child processes: only the checkpoint knows.
    """
    if prep.model.best_val:
        return prep.model.best_val, int(prep.trainer.current_epoch)
    last = prep.run_dir / LAST_NAME
    if not last.is_file():
        return {}, int(prep.trainer.current_epoch)
    import torch

    checkpoint = torch.load(last, map_location="cpu", weights_only=False)
    return checkpoint.get("uwpose", {}).get("best_val", {}), int(checkpoint["epoch"]) + 1


def summarise(prep: Prepared) -> dict[str, Any]:
    from uwpose import tracking

    best, epochs = _progress(prep)
    cfg = prep.cfg
    return {
        "mlflow_run_id": prep.logger.run_id if prep.logger is not None else None,
        "tracking_uri": tracking.tracking_uri(cfg.logger.get("tracking_uri"))
        if prep.logger is not None
        else None,
        "experiment": str(cfg.logger.get("experiment_name")) if prep.logger is not None else None,
        "model": prep.model.config.display_name,
        "dataset": prep.datamodule.name,
        "backbone": prep.model.config.backbone,
        "head": prep.model.config.head,
        "beta": cfg.loss.get("beta"),
        "epochs": epochs,
        "best_epoch": int(best["epoch"]) if "epoch" in best else None,
        "best_val_score": best.get("val/score"),
        "best_val_position_median_m": best.get("val/position_median_m"),
        "best_val_position_mean_m": best.get("val/position_mean_m"),
        "best_val_orientation_median_deg": best.get("val/orientation_median_deg"),
        "best_val_orientation_mean_deg": best.get("val/orientation_mean_deg"),
        "val_mean_baseline_position_median_m": prep.baseline_m,
        "dataset_fingerprint": prep.datamodule.normalised.stats.get("source_fingerprint"),
        "seed": int(cfg.seed),
        "config_sha256": prep.model.run_identity.get("config_sha256"),
        "checkpoint": BEST_NAME if (prep.run_dir / BEST_NAME).is_file() else None,
        "train_seconds": None,
        "failure": None,
    }


def failure(prep: Prepared, summary: dict[str, Any]) -> str | None:
    """Why a finished training produced no usable model; None when it did."""
    trainer = prep.trainer
    if trainer.received_sigterm:  # Lightning stops at the next step (fit catches it)
        return (
            f"stopped by SIGTERM after {summary['epochs']} of {trainer.max_epochs} epochs: "
            f"an unfinished run, not a result (resume=auto goes on from {LAST_NAME})"
        )
    if summary["best_val_score"] is None:
        return (
            f"no finite validation error in {summary['epochs']} epochs (the model diverged "
            "or validation never ran): lower optimizer.lr, check the data"
        )
    if summary["checkpoint"] is None:
        return f"no {BEST_NAME} was written (is callbacks.best_checkpoint.dirpath the run_dir?)"
    return None


def log_results(prep: Prepared, summary: dict[str, Any]) -> None:
    if prep.logger is None:
        return
    client, run_id = prep.logger.experiment, prep.logger.run_id
    for key in (
        "best_val_score",
        "best_val_position_median_m",
        "best_val_orientation_median_deg",
        "val_mean_baseline_position_median_m",
        "train_seconds",
    ):
        if summary.get(key) is not None:
            client.log_metric(run_id, key, float(summary[key]))
    client.log_artifact(run_id, str(prep.run_dir / SUMMARY_NAME))
    best = prep.run_dir / BEST_NAME
    if prep.cfg.logger.get("log_checkpoint", False) and best.is_file():
        client.log_artifact(run_id, str(best), "checkpoints")


@contextmanager
def _no_checkpoint_dir_warning() -> Iterator[None]:
    """Lightning warns that a checkpoint directory "exists and is not empty" whenever it
    holds any file: Hydra's (``.hydra/``, ``train.log``) in every plain ``uwpose train``
    and sweep trial, or the checkpoints a resume continues. ``check_run_dir`` has
    already refused another run's files, so the warning says nothing."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Checkpoint directory .* is not empty")
        yield


def _validation_residuals(model: Any, datamodule: Any) -> tuple[Any, Any]:
    """(N, 6) residuals (m, rad) and raw variances of ``model`` on the validation split."""
    import numpy as np
    import torch

    from uwpose.models.uncertainty import pose_residuals

    residuals, variances = [], []
    with torch.inference_mode():
        for batch in datamodule.split_dataloader("val"):
            p, q, log_variance = model.predict_log_variance(batch["image"].to(model.device))
            true_p, true_q = (batch[k].to(model.device) for k in ("position", "quaternion"))
            residual = pose_residuals(p, q, true_p, true_q, model.position_scale)
            residuals.append(residual.double().cpu().numpy())
            variances.append(torch.exp(log_variance.double()).cpu().numpy())
    return np.concatenate(residuals), np.concatenate(variances)


def calibration_method(cfg: DictConfig) -> str:
    """The checked ``uncertainty_calibration`` (conf/train/train.yaml)."""
    from uwpose.models.uncertainty import CALIBRATION_METHODS

    method = str(cfg.get("uncertainty_calibration", "log_affine"))
    if method not in CALIBRATION_METHODS:
        raise ConfigError(
            f"uncertainty_calibration: expected one of {', '.join(CALIBRATION_METHODS)}, "
            f"got {method!r}"
        )
    return method


def calibrate_uncertainty(prep: Prepared) -> dict[str, Any] | None:
    """Fit the variance calibration of best.ckpt on the validation split and store it in
    its hyper-parameters (``calibration``), which evaluate, predict and uwpose.load read.

    Training residuals are smaller than held-out ones, so the raw variances are
    over-confident, and how much of their frame-to-frame variation holds on new frames
    differs by dataset; a shift and a slope per group (position, rotation) on the log
    variances correct both (uwpose.models.uncertainty.fit_log_affine). The record also
    holds the slope-1 scales (``variance_scale``, what checkpoints before the slope held)
    and the constant per-group variances of the same residuals, the baseline evaluate
    reports beside the per-frame std (uwpose.calibration.constant_variances). Only
    validation is read. None for a model without the variance layer or without best.ckpt."""
    best = prep.run_dir / BEST_NAME
    if not prep.model.has_uncertainty or not best.is_file():
        return None
    import torch

    from uwpose.atomic import atomic_file
    from uwpose.calibration import constant_variances
    from uwpose.checkpoint import load_model
    from uwpose.models.uncertainty import CALIBRATION_METHODS, fit_log_affine, fit_variance_scales

    method = calibration_method(prep.cfg)
    model = load_model(best, prep.model.device)
    residual, variance = _validation_residuals(model, prep.datamodule)
    record = {
        "method": CALIBRATION_METHODS[method],
        "split": "val",
        "n": int(len(residual)),
        # None under `scale`: evaluate and predict then apply variance_scale alone.
        "log_affine": fit_log_affine(residual, variance) if method == "log_affine" else None,
        "variance_scale": fit_variance_scales(residual, variance),
        # The baseline evaluate sets beside the per-frame std: one std per group.
        "constant_variance": constant_variances(residual),
    }
    # The file this run has just written (not a foreign one): plain torch.load is safe.
    checkpoint = torch.load(best, map_location="cpu", weights_only=False)
    checkpoint["hyper_parameters"] = {**checkpoint["hyper_parameters"], "calibration": record}
    with atomic_file(best, "wb") as handle:
        torch.save(checkpoint, handle)
    logger.info(f"uncertainty: validation calibration ({record['n']} frames) stored in {best}")
    if record["log_affine"]:
        slopes = {g: fit["slope"] for g, fit in record["log_affine"].items()}
        logger.info(
            f"uncertainty: slopes on the log variances position {slopes['position']:.2f}, "
            f"rotation {slopes['rotation']:.2f} (1: per-frame variation kept, 0: constant std)"
        )
    return record


def fit(prep: Prepared) -> dict[str, Any]:
    import time

    from lightning.pytorch.utilities.exceptions import SIGTERMException

    from uwpose.atomic import write_json

    start = time.perf_counter()
    try:
        with _no_checkpoint_dir_warning():
            prep.trainer.fit(prep.model, datamodule=prep.datamodule, ckpt_path=prep.ckpt_path)
    except SIGTERMException:
        # A SystemExit with no code: the process would exit 0 with an epoch-0 best.ckpt
        # in place, and DVC would record the cut-short run as the stage's result.
        logger.warning("SIGTERM: training stopped; the run is recorded as unfinished")
    interrupted = prep.trainer.received_sigterm
    run_calibration = prep.trainer.is_global_zero and not interrupted
    calibration = calibrate_uncertainty(prep) if run_calibration else None
    summary = summarise(prep)
    summary["uncertainty_calibration"] = calibration
    summary["train_seconds"] = round(time.perf_counter() - start, 2)
    summary["failure"] = failure(prep, summary)
    if prep.trainer.is_global_zero:
        write_json(prep.run_dir / SUMMARY_NAME, summary)
        log_results(prep, summary)
        if not prep.cfg.get("keep_last_checkpoint", True) and not interrupted:
            # last.ckpt only serves to resume an interrupted run; it is about three times
            # the size of best.ckpt (optimiser state) and would fill the DVC cache.
            (prep.run_dir / LAST_NAME).unlink(missing_ok=True)
    return summary


@contextmanager
def holding_run_dir(cfg: DictConfig) -> Iterator[None]:
    """The whole run holds run_dir's lock: a second `uwpose train` into the same run_dir
    is refused while this one runs (two runs writing one folder mixed their checkpoints
    and summaries). DDP ranks started as processes of their own run under rank 0's."""
    from uwpose.atomic import exclusive

    if int(os.environ.get("LOCAL_RANK", "0")) > 0 or int(os.environ.get("RANK", "0")) > 0:
        yield
        return
    with exclusive(Path(str(cfg.run_dir)), "run_dir"):
        yield


def run_train(cfg: DictConfig) -> dict[str, Any]:
    """Train one model as ``cfg`` says; returns train_summary.json's content."""
    with holding_run_dir(cfg):
        return fit(prepare(cfg))


def _is_sweep_trial() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def _task(cfg: DictConfig) -> float:
    with holding_run_dir(cfg):
        prep = prepare(cfg)  # input errors: uwpose.entry reports them (one line, exit 2)
        summary = fit(prep)
    if summary["failure"]:
        # The error policy's one line (uwpose.entry), as for an input error.
        print(f"uwpose train: error: {prep.run_dir}: {summary['failure']}", file=sys.stderr)
        if _is_sweep_trial():
            return float("inf")  # the sweeper records a failed trial and goes on
        raise SystemExit(2)
    best = summary["best_val_position_median_m"]
    logger.info(
        f"trained {summary['model']} on {summary['dataset']}: val median {best:.4f} m / "
        f"{summary['best_val_orientation_median_deg']:.2f} deg (mean-position baseline "
        f"{summary['val_mean_baseline_position_median_m']:.4f} m) -> {prep.run_dir}"
    )
    # A float return lets Hydra sweepers minimise the validation selection score.
    return float(summary["best_val_score"])


def hydra_entry() -> int:
    """Run the Hydra app on sys.argv (cli.main sets it to the overrides)."""
    from uwpose.entry import run_hydra

    return run_hydra("train", _task, config_name="train")  # conf/train/train.yaml
