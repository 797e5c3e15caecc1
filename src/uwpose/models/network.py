"""The network of a pose regressor, without its training loop (imports no Lightning).

``PoseInference`` holds what a trained model does with an image: backbone x head (with
GoogLeNet's auxiliary regressors and the variance layer), the image normalisation inside
the model (buffers from the checkpoint's normalisation record) and the exact inverse of
the position scaling (uwpose.models.positions). Two modules share it:

- ``uwpose.models.regressor.PoseRegressor``, the LightningModule that trains it;
- ``PoseNetwork``, a plain ``nn.Module`` that ``uwpose.checkpoint.load_model`` rebuilds
  from a checkpoint's hyper-parameters and weights for evaluation, export and inference,
  so that they need neither Lightning nor its start-up time.

Both register the same submodules under the same names, so a checkpoint's ``state_dict``
loads into either one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from uwpose.checkpoint import IMAGE_MEAN, IMAGE_STD, missing_fields
from uwpose.errors import CheckpointError, ConfigError
from uwpose.models.backbones import build_backbone
from uwpose.models.heads import HEADS, AuxRegressor, build_head
from uwpose.models.positions import denormalise_positions, position_scaling
from uwpose.models.uncertainty import VarianceHead, calibrated_log_variance

# A model's derived name is <family>_<backbone> (ModelConfig.display_name).
FAMILIES = {"affine": "posenet", "lstm": "poselstm", "lstm_corners": "poselstm_corners"}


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
    # The variance layer reads the embedding standardised per frame (VarianceHead). False
    # here for checkpoints written before the key (their layer read the raw embedding).
    uncertainty_layer_norm: bool = False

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


def check_normalisation_fields(normalisation: dict[str, Any]) -> None:
    missing = missing_fields(normalisation)
    if missing:
        raise CheckpointError(f"normalisation: missing field(s) {missing}")


class PoseInference:
    """The network half of a pose regressor, mixed into an ``nn.Module`` subclass.

    ``_init_network`` builds it; the subclass calls it once from its ``__init__``, after
    ``nn.Module.__init__``, and before anything else that creates parameters (the order
    of registration is the order of the initial random draws and of the optimiser's
    parameter groups).
    """

    config: ModelConfig
    calibration: dict[str, Any] | None

    def _init_network(
        self,
        model: Mapping[str, Any],
        normalisation: Mapping[str, Any],
        calibration: Mapping[str, Any] | None,
        load_pretrained: bool,
    ) -> None:
        self.config = ModelConfig.from_dict(dict(model))
        check_normalisation_fields(dict(normalisation))
        self._build_network(load_pretrained)
        # The validation calibration record (train.calibrate_uncertainty); None: uncalibrated.
        self.calibration = dict(calibration) if calibration else None
        self._register_normalisation(dict(normalisation))
        self.best_val: dict[str, float] = {}
        # The training run's seed, data and configuration (uwpose.rundir.run_identity),
        # set by train.prepare and saved in every checkpoint; empty for older checkpoints.
        self.run_identity: dict[str, Any] = {}
        # The epoch of the checkpoint this module was loaded from (None: not loaded).
        self.checkpoint_epoch: int | None = None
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
                self.variance = VarianceHead(self.head.embed_dim, cfg.uncertainty_layer_norm)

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
                f"the pose network expects uint8 RGB images (B, 3, H, W), got {images.dtype} "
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
        x y z (m), rotation vector x y z in W (rad), through the validation calibration
        (uwpose.models.uncertainty.calibrated_log_variance; raw where the checkpoint has
        none); None without the variance layer."""
        position, quaternion, log_variance = self.predict_log_variance(images)
        if log_variance is None:
            return self.denormalise(position), quaternion, None
        std = torch.exp(0.5 * calibrated_log_variance(log_variance, self.calibration))
        return self.denormalise(position), quaternion, std

    def describe(self) -> dict[str, Any]:
        """Model settings and parameter count, for logs and reports."""
        return {
            **asdict(self.config),
            "name": self.config.display_name,
            "parameters": sum(p.numel() for p in self.parameters()),
        }


class PoseNetwork(PoseInference, nn.Module):
    """A trained regressor's network from its checkpoint's hyper-parameters (``model``,
    ``normalisation``, ``calibration``): what evaluation, export and inference run.

    ``hparams`` is that mapping, as a PoseRegressor's ``hparams`` is; the weights come
    from the checkpoint (uwpose.checkpoint.load_model), never from ImageNet.
    """

    def __init__(self, hparams: Mapping[str, Any]):
        super().__init__()
        self.hparams = dict(hparams)
        for key in ("model", "normalisation"):
            if key not in self.hparams:
                raise CheckpointError(f"hyper_parameters: no field {key!r}")
        self._init_network(
            self.hparams["model"],
            self.hparams["normalisation"],
            self.hparams.get("calibration"),
            load_pretrained=False,
        )

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device
