"""The filter's settings: conf/fuse/default.yaml (every default lives there), read strictly.

``FusionSettings.from_dict`` takes the whole mapping; a key it does not know, a missing
key or a value of the wrong kind is a ``ConfigError`` naming the key's dotted path.
``load`` reads conf/fuse/default.yaml (or another file) and applies ``KEY=VALUE`` overrides.
Noise figures are the datasheet's densities (docs/fusion.md, "Noise parameters").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, get_type_hints

import numpy as np
import yaml

from uwpose.config import config_dir
from uwpose.errors import ConfigError

FILE = "fuse/default.yaml"  # under the config directory
WHAT = "fusion settings"  # how messages name them (a dict may come from elsewhere)


@dataclass(frozen=True)
class ImuNoise:
    gyro_noise_density: float  # white gyro noise density, rad/s/sqrt(Hz)
    accel_noise_density: float  # white accelerometer noise density, m/s^2/sqrt(Hz)
    gyro_random_walk: float  # gyro bias random walk density, rad/s^2/sqrt(Hz)
    accel_random_walk: float  # accelerometer bias random walk density, m/s^3/sqrt(Hz)
    max_gap: float  # s: a longer propagation step (an IMU dropout) is an error


@dataclass(frozen=True)
class InitialSpread:
    """The prior's standard deviations where the first pose does not give them."""

    position_std: float  # m, only for an initial state given without covariance
    orientation_std_deg: float  # deg, likewise
    velocity_std: float  # m/s: the first pose says nothing about velocity
    gyro_bias_std: float  # rad/s
    accel_bias_std: float  # m/s^2


@dataclass(frozen=True)
class PoseUpdate:
    position_std: float  # m, for a pose stream without covariance
    orientation_std_deg: float  # deg, likewise (isotropic)
    gate_probability: float | None  # chi-square gate (6 dof); None: every pose is used
    max_rejected_run: int  # after this many rejected in a row, the next is used ungated; 0: never
    start_check: int  # poses after a candidate start that must mostly pass the gate; 0: off


@dataclass(frozen=True)
class Gate:
    std: float  # the reading's standard deviation where the stream gives none (m, m/s)
    gate_probability: float | None  # chi-square gate; None: every reading is used
    max_rejected_run: int  # after this many rejected in a row, the next is used ungated; 0: never


@dataclass(frozen=True)
class FusionSettings:
    gravity: tuple[float, float, float]  # g_W, m/s^2
    imu: ImuNoise
    initial: InitialSpread
    pose: PoseUpdate
    depth: Gate
    dvl: Gate
    smooth: bool  # also run the RTS smoother over the causal pass (offline use)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> FusionSettings:
        return _build(cls, values, "")

    @property
    def gravity_vector(self) -> np.ndarray:
        return np.array(self.gravity, dtype=np.float64)


def _check_keys(cls: type, values: Any, where: str) -> None:
    if not isinstance(values, Mapping):
        raise ConfigError(f"{WHAT}: {where or 'the top'}: expected a mapping, got {values!r}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        key = f"{where}.{unknown[0]}" if where else unknown[0]
        raise ConfigError(f"{WHAT}: {key}: unknown key; expected one of {sorted(names)}")
    missing = sorted(names - set(values))
    if missing:
        key = f"{where}.{missing[0]}" if where else missing[0]
        raise ConfigError(f"{WHAT}: {key}: missing (every default is in conf/{FILE})")


def _number(value: Any, key: str, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{WHAT}: {key}: expected a finite number, got {value!r}")
    return float(value)


def _build(cls: type, values: Mapping[str, Any], where: str) -> Any:
    _check_keys(cls, values, where)
    hints = get_type_hints(cls)
    out: dict[str, Any] = {}
    for f in fields(cls):
        key, value, hint = f"{where}.{f.name}" if where else f.name, values[f.name], hints[f.name]
        if is_dataclass(hint):
            out[f.name] = _build(hint, value, key)
        elif f.name == "gravity":
            if not isinstance(value, (list, tuple)) or len(value) != 3:
                raise ConfigError(f"{WHAT}: {key}: expected 3 numbers (m/s^2), got {value!r}")
            out[f.name] = tuple(_number(v, key) for v in value)
        elif hint is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{WHAT}: {key}: expected true or false, got {value!r}")
            out[f.name] = value
        elif hint is int:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{WHAT}: {key}: expected a whole number >= 0, got {value!r}")
            out[f.name] = value
        elif f.name == "gate_probability":
            out[f.name] = _number(value, key, optional=True)
            if out[f.name] is not None and not 0.0 < out[f.name] < 1.0:
                raise ConfigError(f"{WHAT}: {key}: expected a probability in (0, 1) or null")
        else:
            out[f.name] = _number(value, key)
            if out[f.name] <= 0:
                raise ConfigError(f"{WHAT}: {key}: expected a value > 0, got {value!r}")
    return cls(**out)


def _set(tree: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node = tree
    for i, part in enumerate(parents):
        if not isinstance(node.get(part), dict):
            raise ConfigError(f"--set {dotted}: {'.'.join(parents[: i + 1])}: unknown key")
        node = node[part]
    if last not in node:
        raise ConfigError(f"--set {dotted}: unknown key; see conf/{FILE} for the known keys")
    node[last] = value


def load(overrides: Sequence[str] = (), path: Path | None = None) -> FusionSettings:
    """conf/fuse/default.yaml (or ``path``) with ``KEY=VALUE`` overrides (values read as YAML)."""
    path = path or config_dir() / FILE
    try:
        tree = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the fusion settings: {exc}") from None
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set: expected KEY=VALUE, got {item!r}")
        _set(tree, key.strip(), yaml.safe_load(text))
    try:
        return FusionSettings.from_dict(tree)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
