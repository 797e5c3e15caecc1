"""Pose regression models: torchvision backbones x regression heads, as LightningModules."""

from uwpose.models.backbones import BACKBONES, WeightsError, build_backbone, hub_cache_path
from uwpose.models.heads import HEADS, AffineHead, AuxRegressor, LSTMHead, build_head
from uwpose.models.losses import LOSSES, build_loss, quaternion_distance
from uwpose.models.regressor import MONITOR, ModelConfig, PoseRegressor, model_name

__all__ = [
    "BACKBONES",
    "HEADS",
    "LOSSES",
    "MONITOR",
    "AffineHead",
    "AuxRegressor",
    "LSTMHead",
    "ModelConfig",
    "PoseRegressor",
    "WeightsError",
    "build_backbone",
    "build_head",
    "build_loss",
    "hub_cache_path",
    "model_name",
    "quaternion_distance",
]
