"""``PoseRegressor``: backbone x head as a self-contained LightningModule.

The module takes uint8 RGB images and does the image normalisation itself (buffers
from stats.json), so a checkpoint or an exported graph needs no preprocessing code.
It predicts normalised positions; ``predict_metric`` inverts the min-max scaling
exactly like ``uwpose.normalised.PositionScaler.inverse`` (one torch definition,
uwpose.models.positions, shared with the export). All hyperparameters, including the
normalisation statistics (field names: uwpose.checkpoint), are saved, so
``PoseRegressor.load_from_checkpoint(path)`` rebuilds it with no other input.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass, fields
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from uwpose.checkpoint import IMAGE_MEAN, IMAGE_STD, missing_fields
from uwpose.errors import CheckpointError, ConfigError
from uwpose.geometry import orientation_error_deg, position_error
from uwpose.models.backbones import build_backbone
from uwpose.models.heads import HEADS, AuxRegressor, build_head
from uwpose.models.losses import build_loss, pose_terms, position_units
from uwpose.models.positions import denormalise_positions, position_scaling
from uwpose.models.uncertainty import (
    VarianceHead,
    pose_residuals,
    scale_vector,
    uncertainty_settings,
    variance_nll,
)

# A model's derived name is <family>_<backbone> (ModelConfig.display_name).
FAMILIES = {"affine": "posenet", "lstm": "poselstm", "lstm_corners": "poselstm_corners"}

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


@dataclass(frozen=True)
class ModelConfig:
    """The ``model`` config group (conf/train/model/*.yaml)."""

    backbone: str = "googlenet"
    head: str = "affine"
    name: str | None = None  # None: <family of the head (FAMILIES)>_<backbone>
    pretrained: str = "none"
    weights_path: str | None = None
    aux_heads: bool = False  # PoseNet's auxiliary regressors; GoogLeNet only
    aux_loss_weight: float = 0.3
    feature_dim: int = 2048
    dropout: float = 0.5
    lstm_hidden: int = 256
    lstm_grid: tuple[int, int] = (32, 64)
    corner_channels: int | None = 256  # lstm_corners: 1x1 conv to this many (None: none)
    channels_last: bool = True
    zero_init_residual: bool = False  # ResNets: residual branches start at zero
    # Predict a per-frame diagonal pose covariance (uwpose.models.uncertainty). The presets
    # (conf/train/model) set it; False here only so that checkpoints written before the
    # key existed load as what they are, models without the variance layer.
    uncertainty: bool = False

    @classmethod
    def from_dict(cls, config: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(config) - known)
        if unknown:
            raise ConfigError(f"model: unknown setting(s) {unknown}; known: {sorted(known)}")
        values = dict(config)
        if "lstm_grid" in values:
            values["lstm_grid"] = tuple(int(v) for v in values["lstm_grid"])
        return cls(**values)

    @property
    def display_name(self) -> str:
        return self.name or f"{FAMILIES.get(self.head, self.head)}_{self.backbone}"


def model_name(config: dict[str, Any]) -> str:
    return ModelConfig.from_dict(config).display_name


def _check_normalisation(normalisation: dict[str, Any]) -> None:
    missing = missing_fields(normalisation)
    if missing:
        raise CheckpointError(f"normalisation: missing field(s) {missing}")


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


class PoseRegressor(pl.LightningModule):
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
        self.config = ModelConfig.from_dict(dict(model))
        _check_normalisation(normalisation)
        self._build_network(load_pretrained)
        loss = loss or {"kind": "fixed", "beta": 30.0, "position_units": "metric"}
        self.criterion = build_loss(loss)
        self.metric_loss = position_units(loss) == "metric"
        self.uncertainty_weight, self.uncertainty_nll = uncertainty_settings(loss)
        # The validation variance scales (train.calibrate_uncertainty); None: uncalibrated.
        self.calibration = dict(calibration) if calibration else None
        self.selection = SelectionConfig.from_dict(selection)
        self._register_normalisation(normalisation)
        self.best_val: dict[str, float] = {}
        # The training run's seed, data and configuration (uwpose.rundir.run_identity),
        # set by train.prepare and saved in every checkpoint; empty for older checkpoints.
        self.run_identity: dict[str, Any] = {}
        # The epoch of the checkpoint this module was loaded from (None: not loaded).
        self.checkpoint_epoch: int | None = None
        self._val_outputs: list[tuple[torch.Tensor, ...]] = []
        if self.config.channels_last:
            self.to(memory_format=torch.channels_last)

    # -- construction ---------------------------------------------------------------
    def _build_network(self, load_pretrained: bool) -> None:
        cfg = self.config
        if cfg.head not in HEADS:
            raise ConfigError(
                f"model.head: unknown head {cfg.head!r}; known heads: {', '.join(HEADS)}"
            )
        pretrained = cfg.pretrained if load_pretrained else "none"
        self.backbone = build_backbone(
            cfg.backbone, pretrained, cfg.weights_path, zero_init_residual=cfg.zero_init_residual
        )
        self.head = build_head(
            cfg.head,
            self.backbone.out_dim,
            hidden=cfg.feature_dim,
            dropout=cfg.dropout,
            lstm_hidden=cfg.lstm_hidden,
            lstm_grid=cfg.lstm_grid,
            corner_channels=cfg.corner_channels,
        )
        # Auxiliary regressors exist only where the backbone has taps (GoogLeNet).
        taps = self.backbone.tap_channels if cfg.aux_heads else ()
        self.aux = nn.ModuleList(AuxRegressor(c) for c in taps)
        # Built last and on a forked RNG: the pose layers draw the same initial weights and
        # training the same dropout masks with or without it (docs/uncertainty.md).
        self.variance = None
        if cfg.uncertainty:
            with torch.random.fork_rng(devices=[]):
                self.variance = VarianceHead(self.head.embed_dim)

    def _register_normalisation(self, norm: dict[str, Any]) -> None:
        mean = torch.tensor(norm[IMAGE_MEAN], dtype=torch.float32).view(1, 3, 1, 1)
        std = torch.tensor(norm[IMAGE_STD], dtype=torch.float32).view(1, 3, 1, 1)
        position_min, position_scale = position_scaling(norm)
        # Non-persistent: the hyperparameters are the source of truth on reload.
        self.register_buffer("image_mean", mean, persistent=False)
        self.register_buffer("image_std", std, persistent=False)
        self.register_buffer("position_min", position_min, persistent=False)
        self.register_buffer("position_scale", position_scale, persistent=False)

    # -- inference ------------------------------------------------------------------
    def _prepare(self, images: torch.Tensor) -> torch.Tensor:
        if images.dtype != torch.uint8 or images.ndim != 4 or images.shape[1] != 3:
            raise TypeError(
                f"PoseRegressor expects uint8 RGB images (B, 3, H, W), got {images.dtype} "
                f"{tuple(images.shape)}"
            )
        x = (images.float() / 255.0 - self.image_mean) / self.image_std
        return x.contiguous(memory_format=torch.channels_last) if self.config.channels_last else x

    def _forward_all(
        self, images: torch.Tensor, with_aux: bool, with_variance: bool = True
    ) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor | None]:
        """(position, unit quaternion) of the final head, then of the auxiliary heads;
        and the final head's (B, 6) log-variances (None without the variance layer or
        when not asked for: the pose-only forward, which exports trace, skips it)."""
        use_aux = with_aux and len(self.aux) > 0
        # The corner-scanning head reads the map before global pooling (head.spatial).
        feature, taps = self.backbone(
            self._prepare(images), with_taps=use_aux, spatial=self.head.spatial
        )
        embedding = self.head.embed(feature)
        raw = [self.head.out(embedding)] + (
            [aux(t) for aux, t in zip(self.aux, taps, strict=True)] if use_aux else []
        )
        poses = [(p.float(), F.normalize(q.float(), dim=1, eps=1e-12)) for p, q in raw]
        wanted = with_variance and self.variance is not None
        return poses, (self.variance(embedding) if wanted else None)

    def _outputs(
        self, images: torch.Tensor, with_aux: bool
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(position, unit quaternion) of the final head, then of the auxiliary heads."""
        return self._forward_all(images, with_aux, with_variance=False)[0]

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """uint8 (B, 3, H, W) RGB -> normalised position (B, 3), unit quaternion (B, 4)."""
        return self._outputs(images, with_aux=False)[0]

    @property
    def has_uncertainty(self) -> bool:
        return self.variance is not None

    def denormalise(self, position: torch.Tensor) -> torch.Tensor:
        """Normalised -> metric positions (float64), as PositionScaler.inverse."""
        return denormalise_positions(position, self.position_min, self.position_scale)

    @torch.no_grad()
    def predict_metric(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        position, quaternion = self(images)
        return self.denormalise(position), quaternion

    @torch.no_grad()
    def predict_log_variance(
        self, images: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Normalised position, unit quaternion and the raw (uncalibrated) log-variances."""
        outputs, log_variance = self._forward_all(images, with_aux=False)
        return outputs[0][0], outputs[0][1], log_variance

    @torch.no_grad()
    def predict_metric_std(
        self, images: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Metric position, unit quaternion and (B, 6) float64 standard deviations: position
        x y z (m), rotation vector x y z in W (rad), scaled by the validation calibration
        (raw where the checkpoint has none); None without the variance layer."""
        position, quaternion, log_variance = self.predict_log_variance(images)
        if log_variance is None:
            return self.denormalise(position), quaternion, None
        scale = torch.from_numpy(scale_vector(self.calibration)).to(log_variance.device)
        std = torch.sqrt(torch.exp(log_variance.double()) * scale)
        return self.denormalise(position), quaternion, std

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

    def describe(self) -> dict[str, Any]:
        """Model settings and parameter count, for logs and reports."""
        return {
            **asdict(self.config),
            "name": self.config.display_name,
            "parameters": sum(p.numel() for p in self.parameters()),
        }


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
