"""Pose regression models: torchvision backbones x regression heads, as LightningModules."""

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
from uwpose.models.regressor import MONITOR, ModelConfig, PoseRegressor, model_name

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
