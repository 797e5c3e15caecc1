"""Feature extractors over torchvision classifiers, by name.

A backbone maps a normalised image batch (B, 3, H, W) to a pooled feature (B, D), or,
with ``spatial=True``, to its final feature map before global pooling (B, D, h, w):
D channels (``out_dim``) on a grid of about H / 32 x W / 32 cells. GoogLeNet can also
return the maps after inception 4a and 4d, where PoseNet's auxiliary regressors sit.
Classifier layers are removed, so every parameter of a backbone is trained (DDP
requires that) and counted.

Pretrained ImageNet weights load through torchvision's weight enums and the torch
hub cache, or from a local file (``weights_path``); nothing is downloaded at import.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torchvision
from torch import nn

from uwpose.errors import ConfigError, WeightsError  # WeightsError re-exported

PRETRAINED_CHOICES = ("none", "imagenet")
DOWNLOAD_TIMEOUT_S = 30


class Backbone(nn.Module):
    """Run ``segments`` in order; the output of every segment but the last is a tap."""

    def __init__(self, segments: list[nn.Module], out_dim: int, tap_channels: tuple[int, ...]):
        super().__init__()
        self.segments = nn.ModuleList(segments)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.out_dim = out_dim
        self.tap_channels = tap_channels

    def forward(
        self, x: torch.Tensor, with_taps: bool = False, spatial: bool = False
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """(pooled feature (B, D), or the final map (B, D, h, w) if ``spatial``; taps)."""
        taps = []
        for i, segment in enumerate(self.segments):
            x = segment(x)
            if with_taps and i < len(self.segments) - 1:
                taps.append(x)
        return (x if spatial else torch.flatten(self.pool(x), 1)), taps


def _googlenet_segments(net: nn.Module) -> list[nn.Module]:
    # Split after inception 4a and 4d: PoseNet's auxiliary regressors read those maps.
    return [
        nn.Sequential(
            net.conv1, net.maxpool1, net.conv2, net.conv3, net.maxpool2,
            net.inception3a, net.inception3b, net.maxpool3, net.inception4a,
        ),
        nn.Sequential(net.inception4b, net.inception4c, net.inception4d),
        nn.Sequential(net.inception4e, net.maxpool4, net.inception5a, net.inception5b),
    ]  # fmt: skip


def _resnet_segments(net: nn.Module) -> list[nn.Module]:
    return [
        nn.Sequential(
            net.conv1,
            net.bn1,
            net.relu,
            net.maxpool,
            net.layer1,
            net.layer2,
            net.layer3,
            net.layer4,
        )
    ]


def _features_segments(net: nn.Module) -> list[nn.Module]:
    return [net.features]


@dataclass(frozen=True)
class BackboneSpec:
    constructor: str  # attribute of torchvision.models
    weights_enum: str  # weight enum class in torchvision.models
    out_dim: int
    segments: Callable[[nn.Module], list[nn.Module]]
    tap_channels: tuple[int, ...] = ()
    kwargs: dict = field(default_factory=dict)
    residual: bool = False  # has torchvision's zero_init_residual option


BACKBONES: dict[str, BackboneSpec] = {
    "googlenet": BackboneSpec(
        "googlenet",
        "GoogLeNet_Weights",
        1024,
        _googlenet_segments,
        tap_channels=(512, 528),
        # transform_input off: images are normalised by the dataset's own statistics.
        kwargs={"aux_logits": False, "init_weights": True, "transform_input": False},
    ),
    "resnet18": BackboneSpec("resnet18", "ResNet18_Weights", 512, _resnet_segments, residual=True),
    "resnet34": BackboneSpec("resnet34", "ResNet34_Weights", 512, _resnet_segments, residual=True),
    "resnet50": BackboneSpec("resnet50", "ResNet50_Weights", 2048, _resnet_segments, residual=True),
    "mobilenet_v3_large": BackboneSpec(
        "mobilenet_v3_large", "MobileNet_V3_Large_Weights", 960, _features_segments
    ),
    "efficientnet_b0": BackboneSpec(
        "efficientnet_b0", "EfficientNet_B0_Weights", 1280, _features_segments
    ),
}


def backbone_spec(name: str) -> BackboneSpec:
    if name not in BACKBONES:
        raise ConfigError(
            f"model.backbone: unknown backbone {name!r}; known backbones: {', '.join(BACKBONES)}"
        )
    return BACKBONES[name]


def hub_cache_path(name: str) -> tuple[Path, str]:
    """Where torch hub keeps the default ImageNet weights of ``name``, and their URL."""
    weights = getattr(torchvision.models, backbone_spec(name).weights_enum).DEFAULT
    url = weights.url
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(url), url


def _read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise WeightsError(f"model.weights_path: weights file {path} not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt or foreign file
        raise WeightsError(
            f"model.weights_path: cannot read {path} as a PyTorch state dict ({exc})"
        ) from None
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise WeightsError(f"model.weights_path: {path} holds no state dict")
    return state


def _download_state_dict(name: str) -> dict[str, torch.Tensor]:
    cached, url = hub_cache_path(name)
    if cached.is_file():
        return _read_state_dict(cached)
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(DOWNLOAD_TIMEOUT_S)
    try:
        return torch.hub.load_state_dict_from_url(url, map_location="cpu", progress=False)
    except (OSError, RuntimeError) as exc:
        raise WeightsError(
            f"model.pretrained=imagenet: ImageNet weights for backbone {name!r} are not in "
            f"the torch hub cache and cannot be downloaded ({exc}). Put the file "
            f"{cached.name} (from {url}) at {cached}, or set model.weights_path to a local "
            "copy, or use model.pretrained=none."
        ) from None
    finally:
        socket.setdefaulttimeout(previous)


def _load_into(net: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    own = net.state_dict()
    # torchvision's GoogLeNet file carries auxiliary classifiers the backbone does not use.
    state = {k: v for k, v in state.items() if not k.startswith(("aux1.", "aux2."))}
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or shapes:
        raise WeightsError(
            f"{source}: weights do not fit this backbone (missing {missing[:3]}, "
            f"unexpected {unexpected[:3]}, wrong shape {shapes[:3]})"
        )
    net.load_state_dict(state)


def build_backbone(
    name: str,
    pretrained: str = "none",
    weights_path: str | os.PathLike | None = None,
    zero_init_residual: bool = False,
) -> Backbone:
    """A torchvision backbone without its classifier, randomly initialised or ImageNet.

    ``zero_init_residual`` (ResNets; ignored elsewhere) starts every residual branch's
    last batch norm at zero, so each block starts as the identity: from random
    initialisation a deep ResNet then trains in few epochs (Goyal et al. 2017).
    """
    spec = backbone_spec(name)
    if pretrained not in PRETRAINED_CHOICES:
        raise ConfigError(
            f"model.pretrained: expected one of {PRETRAINED_CHOICES}, got {pretrained!r}"
        )
    kwargs = dict(spec.kwargs)
    if spec.residual:
        kwargs["zero_init_residual"] = bool(zero_init_residual)
    net = getattr(torchvision.models, spec.constructor)(weights=None, **kwargs)
    if pretrained == "imagenet":
        if weights_path:
            _load_into(
                net, _read_state_dict(Path(weights_path)), f"model.weights_path={weights_path}"
            )
        else:
            _load_into(net, _download_state_dict(name), f"ImageNet weights of {name}")
    return Backbone(spec.segments(net), spec.out_dim, spec.tap_channels)
