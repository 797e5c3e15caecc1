"""Pose regression models: torchvision backbones x regression heads.

``PoseNetwork`` (uwpose.models.network) is the network alone, which evaluation, export
and inference load from a checkpoint without Lightning; ``PoseRegressor`` is the
LightningModule that trains it, imported on first use so that importing this package
does not import Lightning.
"""

from typing import TYPE_CHECKING, Any

from uwpose.models.backbones import BACKBONES, WeightsError, build_backbone, hub_cache_path
from uwpose.models.heads import (
    CORNERS,
    HEADS,
    AffineHead,
    AuxRegressor,
    CornerLSTMHead,
    LSTMHead,
    build_head,
    corner_scan_orders,
)
from uwpose.models.losses import LOSSES, build_loss, quaternion_distance
from uwpose.models.network import ModelConfig, PoseNetwork, model_name

if TYPE_CHECKING:
    from uwpose.models.regressor import MONITOR, PoseRegressor

_LIGHTNING = ("MONITOR", "PoseRegressor")  # from uwpose.models.regressor, imported lazily


def __getattr__(name: str) -> Any:
    if name in _LIGHTNING:
        from uwpose.models import regressor

        return getattr(regressor, name)
    raise AttributeError(f"module 'uwpose.models' has no attribute {name!r}")


__all__ = [
    "BACKBONES",
    "CORNERS",
    "HEADS",
    "LOSSES",
    "MONITOR",
    "AffineHead",
    "AuxRegressor",
    "CornerLSTMHead",
    "LSTMHead",
    "ModelConfig",
    "PoseNetwork",
    "PoseRegressor",
    "WeightsError",
    "build_backbone",
    "build_head",
    "build_loss",
    "corner_scan_orders",
    "hub_cache_path",
    "model_name",
    "quaternion_distance",
]
