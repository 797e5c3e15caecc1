"""Photometric augmentation of uint8 training batches (conf/train/augmentation/).

Models trained on a few recordings learn the water's haze and lighting as a position
cue; varying them per image removes that shortcut. Only the image's appearance
changes, never its geometry (a flip, crop or rotation would move the camera without
moving its label). Ops run in the order light meets them: water (colour cast, haze),
optics (blur), sensor (brightness, contrast, noise), then uint8 quantisation.

Every op is ``{p: probability per image, <name>: [min, max], ...}`` and is drawn per
image from the caller's ``torch.Generator``, so the global RNG is never advanced.
An absent or null op is off; unknown keys and bad ranges raise ConfigError naming the key.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from uwpose.errors import ConfigError

MAX_BLUR_SIGMA = 3.0  # px; bounds the kernel (2 * ceil(3 sigma) + 1 taps)


@dataclass(frozen=True)
class Interval:
    low: float
    high: float


@dataclass(frozen=True)
class Rule:
    """What one key accepts: a [min, max] range inside (lo, hi), or an RGB colour."""

    lo: float
    hi: float
    lo_open: bool = False
    colour: bool = False

    def describe(self) -> str:
        if self.colour:
            return "[r, g, b] with each in [0, 1]"
        low = f"{self.lo:g} {'<' if self.lo_open else '<='} min"
        high = "" if math.isinf(self.hi) else f" <= {self.hi:g}"
        return f"[min, max] with {low} <= max{high}"


POSITIVE = Rule(0.0, math.inf, lo_open=True)
UNIT = Rule(0.0, 1.0)
COLOUR = Rule(0.0, 1.0, colour=True)

# Op -> key -> rule; "p" (probability in [0, 1]) is implied for every op.
SCHEMA: dict[str, dict[str, Rule]] = {
    "colour": {"red": POSITIVE, "green": POSITIVE, "blue": POSITIVE},
    "haze": {"strength": UNIT, "gradient": UNIT, "colour": COLOUR, "mean_weight": UNIT},
    "blur": {"sigma": Rule(0.0, MAX_BLUR_SIGMA)},
    "brightness": {"factor": POSITIVE},
    "contrast": {"factor": POSITIVE},
    "noise": {"sigma": Rule(0.0, 0.5)},
}
TOP_KEYS = ("enabled", *SCHEMA)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _pair(value: Any, rule: Rule, where: str) -> Interval | tuple[float, ...]:
    items = list(value) if isinstance(value, Sequence) and not isinstance(value, str) else None
    size = 3 if rule.colour else 2
    ok = items is not None and len(items) == size and all(_number(v) for v in items)
    if ok and rule.colour:
        ok = all(0.0 <= v <= 1.0 for v in items)
    elif ok:
        low, high = items
        above = low > rule.lo if rule.lo_open else low >= rule.lo
        ok = above and low <= high <= rule.hi
    if not ok:
        raise ConfigError(f"{where}: expected {rule.describe()}, got {value!r}")
    return tuple(float(v) for v in items) if rule.colour else Interval(*map(float, items))


def _keys(config: Any, allowed: Sequence[str], where: str) -> Mapping[str, Any]:
    if not isinstance(config, Mapping):
        raise ConfigError(f"{where}: expected a mapping of {', '.join(allowed)}, got {config!r}")
    unknown = [str(k) for k in config if k not in allowed]
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; expected some of {', '.join(allowed)}"
        )
    return config


def _op(name: str, config: Any, where: str) -> dict[str, Any]:
    rules = SCHEMA[name]
    config = _keys(config, ("p", *rules), where)
    missing = [k for k in ("p", *rules) if k not in config]
    if missing:
        raise ConfigError(f"{where}: missing key {missing[0]!r}")
    p = config["p"]
    if not _number(p) or not 0.0 <= p <= 1.0:
        raise ConfigError(f"{where}.p: expected a probability in [0, 1], got {p!r}")
    params = {k: _pair(config[k], rule, f"{where}.{k}") for k, rule in rules.items()}
    return {"p": float(p), **params}


def parse_augmentation(
    config: Mapping[str, Any] | None, where: str = "data.augmentation"
) -> PhotometricAugmentation | None:
    """The augmentation a config describes; None where it is None or ``enabled: false``."""
    if config is None:
        return None
    config = _keys(config, TOP_KEYS, where)
    enabled = config.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ConfigError(f"{where}.enabled: expected true or false, got {enabled!r}")
    # Validated even when disabled: a typo should not wait until someone enables it.
    ops = {
        name: _op(name, config[name], f"{where}.{name}")
        for name in SCHEMA
        if config.get(name) is not None  # null: that op off
    }
    return PhotometricAugmentation(ops) if enabled else None


def augmentation_generator(
    seed: int, epoch: int, batch: int, rank: int = 0, device: torch.device | str = "cpu"
) -> torch.Generator:
    """A generator that depends only on (seed, epoch, batch, rank).

    Hash-free (Python's str hash differs per process) and well mixed: a linear mix such
    as ``seed * a + epoch * b + batch`` repeats itself once ``batch`` reaches ``b``.
    """
    words = [int(v) % 2**63 for v in (seed, epoch, batch, rank)]
    state = int(np.random.SeedSequence(words).generate_state(1, dtype=np.uint64)[0])
    return torch.Generator(device=device).manual_seed(state)


class PhotometricAugmentation:
    """uint8 (B, 3, H, W) RGB -> uint8 (B, 3, H, W), per-image random appearance."""

    def __init__(self, ops: Mapping[str, Mapping[str, Any]]):
        self.ops = {name: dict(ops[name]) for name in SCHEMA if name in ops}

    def __repr__(self) -> str:
        return f"PhotometricAugmentation({self.ops})"

    def __call__(self, images: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        if images.dtype != torch.uint8 or images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(
                f"photometric augmentation expects uint8 (B, 3, H, W) images, got "
                f"{images.dtype} {tuple(images.shape)}"
            )
        x = images.float().div_(255.0)
        for name, params in self.ops.items():
            x = OPS[name](x, params, _Draw(generator, x.shape[0], x.device))
        return x.clamp_(0.0, 1.0).mul_(255.0).round_().to(torch.uint8)


class _Draw:
    """Per-image draws from one generator, in a fixed order."""

    def __init__(self, generator: torch.Generator, batch: int, device: torch.device):
        self.generator, self.batch, self.device = generator, batch, device

    def uniform(self, *shape: int) -> torch.Tensor:
        return torch.rand((self.batch, *shape), generator=self.generator, device=self.device)

    def chosen(self, p: float) -> torch.Tensor:
        """(B,) bool: the images this op changes."""
        return self.uniform() < p

    def value(self, interval: Interval, chosen: torch.Tensor, identity: float) -> torch.Tensor:
        """(B,) values drawn in the interval, ``identity`` where the op is not chosen."""
        drawn = interval.low + (interval.high - interval.low) * self.uniform()
        return torch.where(chosen, drawn, torch.full_like(drawn, identity))


def _per_image(values: torch.Tensor) -> torch.Tensor:
    return values.view(-1, 1, 1, 1)


def _colour(x: torch.Tensor, params: Mapping[str, Any], draw: _Draw) -> torch.Tensor:
    chosen = draw.chosen(params["p"])
    gains = [draw.value(params[c], chosen, 1.0) for c in ("red", "green", "blue")]
    return x * torch.stack(gains, dim=1).view(-1, 3, 1, 1)


def _haze(x: torch.Tensor, params: Mapping[str, Any], draw: _Draw) -> torch.Tensor:
    """Blend toward a veiling light: x (1 - t) + veil t, t falling from the top row."""
    chosen = draw.chosen(params["p"])
    strength = draw.value(params["strength"], chosen, 0.0)
    gradient = draw.value(params["gradient"], chosen, 0.0)
    weight = draw.value(params["mean_weight"], chosen, 0.0).view(-1, 1)
    base = torch.tensor(params["colour"], dtype=x.dtype, device=x.device)
    veil = (1.0 - weight) * base + weight * x.mean(dim=(2, 3))
    rows = torch.linspace(0.0, 1.0, x.shape[2], device=x.device).view(1, 1, -1, 1)
    t = _per_image(strength) * (1.0 - _per_image(gradient) * rows)
    return torch.lerp(x, veil.view(-1, 3, 1, 1), t)


def _blur(x: torch.Tensor, params: Mapping[str, Any], draw: _Draw) -> torch.Tensor:
    """Separable Gaussian, per-image sigma, edges replicated; only the blurred images."""
    chosen = draw.chosen(params["p"])
    sigma = draw.value(params["sigma"], chosen, 0.0)
    radius = math.ceil(3.0 * params["sigma"].high)
    which = torch.nonzero(sigma > 0).flatten()
    if radius == 0 or which.numel() == 0:
        return x
    taps = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (taps / sigma[which].view(-1, 1)) ** 2)
    kernel = (kernel / kernel.sum(dim=1, keepdim=True)).repeat_interleave(3, dim=0)
    n, _, h, w = shape = (which.numel(), *x.shape[1:])
    # One depthwise convolution per direction over the (image, channel) planes.
    part = F.pad(x[which], (radius,) * 4, mode="replicate").view(1, n * 3, h + 2 * radius, -1)
    part = F.conv2d(part, kernel.view(n * 3, 1, 1, -1), groups=n * 3)
    part = F.conv2d(part, kernel.view(n * 3, 1, -1, 1), groups=n * 3)
    out = x.clone()
    out[which] = part.view(shape)
    return out


def _brightness(x: torch.Tensor, params: Mapping[str, Any], draw: _Draw) -> torch.Tensor:
    return x * _per_image(draw.value(params["factor"], draw.chosen(params["p"]), 1.0))


def _contrast(x: torch.Tensor, params: Mapping[str, Any], draw: _Draw) -> torch.Tensor:
    """Scale the deviation from the image's grey mean."""
    factor = _per_image(draw.value(params["factor"], draw.chosen(params["p"]), 1.0))
    mean = x.mean(dim=(1, 2, 3), keepdim=True).expand_as(x)
    return torch.lerp(mean, x, factor)  # mean + factor (x - mean)


def _noise(x: torch.Tensor, params: Mapping[str, Any], draw: _Draw) -> torch.Tensor:
    """Additive Gaussian sensor noise, sigma on the [0, 1] scale; only the noisy images."""
    sigma = draw.value(params["sigma"], draw.chosen(params["p"]), 0.0)
    which = torch.nonzero(sigma > 0).flatten()
    if which.numel() == 0:
        return x
    shape = (which.numel(), *x.shape[1:])
    noise = torch.randn(shape, generator=draw.generator, device=x.device)
    out = x.clone()
    out[which] += _per_image(sigma[which]) * noise
    return out


OPS: dict[str, Callable[[torch.Tensor, Mapping[str, Any], _Draw], torch.Tensor]] = {
    "colour": _colour,
    "haze": _haze,
    "blur": _blur,
    "brightness": _brightness,
    "contrast": _contrast,
    "noise": _noise,
}
