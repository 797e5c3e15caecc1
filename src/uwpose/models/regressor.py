"""``PoseRegressor``: the LightningModule that trains a pose network.

The network itself, what a trained model does with an image (backbone x head, the image
normalisation inside the model, the exact inverse of the position scaling), is
``uwpose.models.network.PoseInference``, mixed in here and in the Lightning-free
``PoseNetwork`` that evaluation, export and inference load. This module adds the
training: loss, optimiser and schedule, validation metrics and model selection, and
what a checkpoint saves beyond the weights. All hyperparameters, including the
normalisation statistics (field names: uwpose.checkpoint), are saved, so a checkpoint
rebuilds the network with no other input.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, fields
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch import nn

from uwpose.errors import ConfigError
from uwpose.geometry import orientation_error_deg, position_error
from uwpose.models.losses import build_loss, pose_terms, position_units
from uwpose.models.network import PoseInference
from uwpose.models.uncertainty import pose_residuals, uncertainty_settings, variance_nll

# best.ckpt and early stopping follow this validation score (see ``SelectionConfig``).
MONITOR = "val/score"


@dataclass(frozen=True)
class SelectionConfig:
    """The ``selection`` config: which validation score picks best.ckpt.

    ``pose`` (default): median position error (m) + view_distance_m x median orientation
    error (rad). An orientation error of theta moves what the camera sees at a distance d
    by about d theta, as far as a position error of d theta would: with d the typical
    distance to the inspected surface (1 m in the built-in tank and around the pipe),
    both errors count in the same metres. ``position``: the median position error alone.
    """

    score: str = "pose"
    view_distance_m: float = 1.0

    @classmethod
    def from_dict(cls, config: dict[str, Any] | None) -> SelectionConfig:
        values = dict(config or {})
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise ConfigError(
                f"selection: unknown setting(s) {unknown}; known: score, view_distance_m"
            )
        selection = cls(**values)
        if selection.score not in ("pose", "position"):
            raise ConfigError(
                f"selection.score: expected pose or position, got {selection.score!r}"
            )
        if not selection.view_distance_m >= 0:
            raise ConfigError(
                f"selection.view_distance_m: expected a distance >= 0 (m), "
                f"got {selection.view_distance_m!r}"
            )
        return selection

    def score_of(self, position_median_m: float, orientation_median_deg: float) -> float:
        if self.score == "position":
            return position_median_m
        return position_median_m + self.view_distance_m * np.radians(orientation_median_deg)


def validation_errors(
    p_true_m: np.ndarray, p_pred_m: np.ndarray, q_true: np.ndarray, q_pred: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame errors (m, deg); a non-finite prediction scores +inf, never NaN."""
    ok = np.all(np.isfinite(p_pred_m), axis=1) & np.all(np.isfinite(q_pred), axis=1)
    ok &= np.linalg.norm(np.where(np.isfinite(q_pred), q_pred, 0.0), axis=1) > 1e-12
    pos = np.full(len(p_true_m), np.inf)
    ori = np.full(len(p_true_m), np.inf)
    if np.any(ok):
        pos[ok] = position_error(p_true_m[ok], p_pred_m[ok])
        ori[ok] = orientation_error_deg(q_true[ok], q_pred[ok])
    return pos, ori


def optimizer_from_config(
    module: nn.Module, config: dict[str, Any] | None
) -> torch.optim.Optimizer:
    """The ``optimizer`` config (conf/train/optimizer) over ``module``'s parameters in two
    groups, with and without weight decay."""
    from hydra.utils import instantiate

    decay, no_decay = [], []
    for name, param in module.named_parameters():
        # Biases, norm layers and the learned loss weights take no weight decay.
        (decay if param.ndim > 1 and not name.startswith("criterion.") else no_decay).append(param)
    groups = [{"params": decay}, {"params": no_decay, "weight_decay": 0.0}]
    opt_cfg = config or {"_target_": "torch.optim.Adam", "lr": 1e-3}
    return instantiate({**opt_cfg, "_partial_": True})(groups)


def scheduler_from_config(
    optimizer: torch.optim.Optimizer, config: dict[str, Any] | None, *, steps: int, epochs: int
) -> dict[str, Any] | None:
    """The ``scheduler`` config (conf/train/scheduler) as Lightning's ``lr_scheduler``
    entry, None without a ``_target_``; ``steps`` and ``epochs``: the whole training's."""
    from hydra.utils import instantiate

    sched_cfg = dict(config or {})
    if not sched_cfg.get("_target_"):
        return None
    interval = sched_cfg.pop("interval", "epoch")
    factory = instantiate({**sched_cfg, "_partial_": True})
    length = _schedule_length(factory, sched_cfg, steps if interval == "step" else epochs, steps)
    return {"scheduler": factory(optimizer, **length), "interval": interval}


def _schedule_length(factory: Any, config: dict, length: int, steps: int) -> dict[str, int]:
    """Fill T_max / total_steps from the training's length when the config leaves them out."""
    import inspect

    params = inspect.signature(factory.func).parameters
    default = params["pct_start"].default if "pct_start" in params else None
    pct_start = config.get("pct_start", default)
    if "total_steps" in params and isinstance(pct_start, float) and pct_start * steps == 1:
        # OneCycleLR divides by the warm-up's length in steps less one: zero here.
        raise ConfigError(
            f"scheduler.pct_start {pct_start:g} of {steps} training steps is a one-step "
            "warm-up, which one-cycle cannot schedule; change scheduler.pct_start, the "
            "epochs or data.batch_size"
        )
    return {
        key: (steps if key == "total_steps" else length)
        for key in ("T_max", "total_steps")
        if key in params and config.get(key) is None
    }


class PoseRegressor(PoseInference, pl.LightningModule):
    def __init__(
        self,
        model: dict[str, Any],
        normalisation: dict[str, Any],
        loss: dict[str, Any] | None = None,
        optimizer: dict[str, Any] | None = None,
        scheduler: dict[str, Any] | None = None,
        load_pretrained: bool = True,
        selection: dict[str, Any] | None = None,
        calibration: dict[str, Any] | None = None,
    ):
        super().__init__()
        # logger=False: train.py logs the whole resolved config itself.
        self.save_hyperparameters(logger=False)
        self._init_network(model, normalisation, calibration, load_pretrained)
        loss = loss or {"kind": "fixed", "beta": 30.0, "position_units": "metric"}
        self.criterion = build_loss(loss)
        self.metric_loss = position_units(loss) == "metric"
        self.uncertainty_weight, self.uncertainty_nll = uncertainty_settings(loss)
        self.selection = SelectionConfig.from_dict(selection)
        self._val_outputs: list[tuple[torch.Tensor, ...]] = []

    # -- training -------------------------------------------------------------------
    def _loss(self, outputs: list, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        weights = [1.0] + [self.config.aux_loss_weight] * (len(outputs) - 1)
        # Metric loss: each normalised axis is scaled back by its half range (metres).
        unit = self.position_scale.float() if self.metric_loss else None
        total = torch.zeros((), device=self.device)
        for i, ((p, q), w) in enumerate(zip(outputs, weights, strict=True)):
            lp, lq = pose_terms(p, q, batch["position"], batch["quaternion"], unit)
            total = total + w * self.criterion(lp, lq)
            if i == 0:
                final_lp, final_lq = lp, lq
        return {"loss": total, "position": final_lp, "orientation": final_lq}

    def _variance_loss(
        self, pose: tuple[torch.Tensor, torch.Tensor], log_variance: torch.Tensor,
        batch: dict[str, torch.Tensor],
    ) -> torch.Tensor:  # fmt: skip
        """NLL of the final head's DETACHED residuals (m, rad) under its log-variances."""
        residual = pose_residuals(
            pose[0], pose[1], batch["position"], batch["quaternion"], self.position_scale
        )
        return variance_nll(residual, log_variance, self.uncertainty_nll)

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        outputs, log_variance = self._forward_all(batch["image"], with_aux=True)
        terms = self._loss(outputs, batch)
        n = len(batch["image"])
        loss = terms["loss"]
        if log_variance is not None:
            nll = self._variance_loss(outputs[0], log_variance, batch)
            self.log("train/uncertainty_nll", nll, on_epoch=True, batch_size=n)
            loss = loss + self.uncertainty_weight * nll
        self.log("train/loss", loss, on_step=True, on_epoch=True, batch_size=n)
        self.log("train/position_loss", terms["position"], on_epoch=True, batch_size=n)
        self.log("train/orientation_loss", terms["orientation"], on_epoch=True, batch_size=n)
        return loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        outputs, log_variance = self._forward_all(batch["image"], with_aux=False)
        p, q = outputs[0]
        terms = self._loss([(p, q)], batch)
        self.log("val/loss", terms["loss"], on_epoch=True, batch_size=len(p), sync_dist=True)
        if log_variance is not None:
            nll = self._variance_loss((p, q), log_variance, batch)
            self.log("val/uncertainty_nll", nll, on_epoch=True, batch_size=len(p), sync_dist=True)
        self._val_outputs.append((p, q, batch["position"], batch["quaternion"]))

    def on_validation_epoch_start(self) -> None:
        self._val_outputs = []

    def on_validation_epoch_end(self) -> None:
        if not self._val_outputs:
            return
        p, q, p_true, q_true = (torch.cat(t) for t in zip(*self._val_outputs, strict=True))
        self._val_outputs = []
        if self.trainer.world_size > 1:
            p, q, p_true, q_true = (
                self.all_gather(t).flatten(0, 1) for t in (p, q, p_true, q_true)
            )
        pos, ori = validation_errors(
            self.denormalise(p_true).cpu().numpy(),
            self.denormalise(p).cpu().numpy(),
            q_true.double().cpu().numpy(),
            q.double().cpu().numpy(),
        )
        metrics = {
            "val/position_median_m": float(np.median(pos)),
            "val/position_mean_m": float(np.mean(pos)),
            "val/orientation_median_deg": float(np.median(ori)),
            "val/orientation_mean_deg": float(np.mean(ori)),
        }
        metrics[MONITOR] = float(
            self.selection.score_of(
                metrics["val/position_median_m"], metrics["val/orientation_median_deg"]
            )
        )
        self.log_dict(metrics, sync_dist=False)
        improved = metrics[MONITOR] < self.best_val.get(MONITOR, np.inf)
        if not self.trainer.sanity_checking and improved:
            self.best_val = {**metrics, "epoch": float(self.current_epoch)}

    def build_optimizer(self) -> torch.optim.Optimizer:
        return optimizer_from_config(self, self.hparams.optimizer)

    def configure_optimizers(self) -> Any:
        optimizer = self.build_optimizer()
        if not (self.hparams.scheduler or {}).get("_target_"):
            return optimizer
        steps = int(self.trainer.estimated_stepping_batches)
        schedule = scheduler_from_config(
            optimizer, self.hparams.scheduler, steps=steps, epochs=int(self.trainer.max_epochs)
        )
        return {"optimizer": optimizer, "lr_scheduler": schedule}

    def configure_gradient_clipping(
        self,
        optimizer: torch.optim.Optimizer,
        gradient_clip_val: float | None = None,
        gradient_clip_algorithm: str | None = None,
    ) -> None:
        """Clip as Lightning does, also for fused optimisers under bf16-mixed.

        Lightning refuses to clip gradients of an optimiser that can unscale them itself
        (``fused=True``) under any mixed precision (Lightning-AI/pytorch-lightning#21435),
        but bf16 has no gradient scaler: the gradients are already unscaled. With a
        scaler (16-mixed) Lightning's own check stays.
        """
        plugin = self.trainer.precision_plugin
        if not gradient_clip_val or getattr(plugin, "scaler", None) is not None:
            super().configure_gradient_clipping(
                optimizer, gradient_clip_val, gradient_clip_algorithm
            )
            return
        params = [p for group in optimizer.param_groups for p in group["params"]]
        if gradient_clip_algorithm == "value":
            torch.nn.utils.clip_grad_value_(params, gradient_clip_val)
        else:
            torch.nn.utils.clip_grad_norm_(params, gradient_clip_val)

    # -- checkpoints ----------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # The weights are in the checkpoint: reloading must not fetch ImageNet weights.
        checkpoint["hyper_parameters"] = {
            **checkpoint["hyper_parameters"],
            "load_pretrained": False,
        }
        checkpoint["uwpose"] = {
            "best_val": dict(self.best_val),
            "run": dict(self.run_identity),
            # RNG states make a resumed run continue exactly like an uninterrupted one.
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": _numpy_rng_state(),
                "python": random.getstate(),
            },
        }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = checkpoint.get("uwpose", {})
        self.best_val = dict(state.get("best_val", {}))
        self.run_identity = dict(state.get("run") or {})
        self.checkpoint_epoch = checkpoint.get("epoch")
        if getattr(self, "_trainer", None) is not None and "rng" in state:
            torch.set_rng_state(state["rng"]["torch"])
            _set_numpy_rng_state(state["rng"]["numpy"])
            random.setstate(state["rng"]["python"])


def _numpy_rng_state() -> dict[str, Any]:
    """numpy's legacy RNG state as tensors and numbers: a checkpoint that holds numpy
    arrays cannot be read with torch.load(weights_only=True), the safe default."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "name": name,
        "keys": torch.from_numpy(keys.astype(np.int64)),
        "pos": int(pos),
        "has_gauss": int(has_gauss),
        "cached_gaussian": float(cached),
    }


def _set_numpy_rng_state(state: dict[str, Any]) -> None:
    keys = state["keys"].numpy().astype(np.uint32)
    np.random.set_state(
        (state["name"], keys, state["pos"], state["has_gauss"], state["cached_gaussian"])
    )
