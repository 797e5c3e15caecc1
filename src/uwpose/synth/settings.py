"""Scenario, scene and water configs from ``conf/`` and the resolved generator settings.

``conf/scenarios/<name>.yaml`` (``inherit: _base`` pulls in the shared defaults; a
user's scenario file may be given by its path), ``conf/scenes/<name>.yaml`` and
``conf/water/<name>.yaml`` are plain YAML, checked against ``uwpose.synth.schema``;
names starting with ``_`` are not listed. Command-line values override the scenario's;
a bad file raises ``ConfigError`` naming the file and key, a bad argument ``ValueError``.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from uwpose.config import config_dir
from uwpose.errors import ConfigError
from uwpose.synth import strict
from uwpose.synth.schema import Scenario, SceneSpec, WaterSpec
from uwpose.synth.water import Water, WaterError, mix_turbidity, water_from_spec

# One pass per split. ``test`` re-inspects the trained route (offset lanes, phase or
# radius inside the training envelope); ``unexplored`` flies beyond it (other heights,
# radius or stations), to measure how a model does where the vehicle never trained.
PASSES = ("train", "val", "test", "unexplored")


def conf_dir(kind: str) -> Path:
    return config_dir() / kind


def available(kind: str) -> list[str]:
    return sorted(p.stem for p in conf_dir(kind).glob("*.yaml") if not p.stem.startswith("_"))


def config_file(kind: str, name: str, what: str) -> Path:
    """The file of a named config (``conf/<kind>/<name>.yaml``), or a one-line error."""
    path = conf_dir(kind) / f"{name}.yaml"
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name or "") or not path.is_file():
        raise ConfigError(
            f"unknown {what} {name!r}; known: {', '.join(available(kind)) or 'none'} "
            f"(in {conf_dir(kind)})"
        )
    return path


def read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def load_yaml(kind: str, name: str, what: str) -> dict[str, Any]:
    return read_yaml(config_file(kind, name, what))


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def scenario_file(name: str) -> Path:
    """A built-in scenario's file, or a user's scenario file given by its path."""
    if name.endswith((".yaml", ".yml")) or "/" in name:
        path = Path(name).expanduser()
        if not path.is_file():
            raise ConfigError(f"{path}: no such scenario file")
        return path
    if name.startswith("_"):
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(available('scenarios'))}")
    return config_file("scenarios", name, "scenario")


def load_scenario(name: str) -> tuple[dict[str, Any], Scenario]:
    """The scenario's file merged over the ones it inherits (``inherit: _base``, or a
    built-in scenario), checked: the merged mapping (what scenario.json records) and
    its typed view."""
    path = scenario_file(name)
    data = _with_parents(path, ())
    spec = strict.load(Scenario, data, str(path))
    if set(spec.trajectory.passes) != set(PASSES):
        raise ConfigError(
            f"{path}: trajectory.passes: expected the passes {', '.join(PASSES)}, "
            f"got {', '.join(spec.trajectory.passes)}"
        )
    return data, spec


def _with_parents(path: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    """A scenario file over its ``inherit`` chain; each file's keys checked on their own,
    so an error names the file that holds the key."""
    data = read_yaml(path)
    strict.load(Scenario, data, str(path), partial=True)
    parent = data.pop("inherit", None)
    if parent is None:
        return data
    try:
        base = config_file("scenarios", parent, "base scenario")
    except ConfigError as exc:
        raise ConfigError(f"{path}: inherit: {exc}") from None
    if base in seen or base == path:
        raise ConfigError(f"{path}: inherit: {parent!r} inherits itself")
    return deep_merge(_with_parents(base, (*seen, path)), data)


def load_water(name: str) -> Water:
    path = config_file("water", name, "water preset")
    spec = strict.load(WaterSpec, read_yaml(path), str(path))
    try:
        return water_from_spec(spec, str(path))
    except WaterError as exc:
        raise ConfigError(str(exc)) from None


def load_scene(name: str) -> tuple[SceneSpec, Path]:
    """A scene file, checked, and the folder its relative mesh paths start from."""
    path = config_file("scenes", name, "scene")
    return scene_spec(read_yaml(path), str(path)), path.parent


def scene_spec(data: dict[str, Any], path: str) -> SceneSpec:
    """A scene mapping (from the file ``path``) over the defaults of its objects, faces,
    textures and layers (``conf/scenes/_base.yaml``), checked."""
    base = read_yaml(conf_dir("scenes") / "_base.yaml")

    def over(defaults: Any, value: Any) -> Any:  # what is not a mapping the check refuses
        return deep_merge(defaults, value) if isinstance(value, dict) else value

    def texture(value: Any) -> Any:
        value = over(base["texture"], value)
        if isinstance(value, dict) and isinstance(value["layers"], list):
            value["layers"] = [
                over(base["layers"].get(layer.get("kind"), {}), layer)
                if isinstance(layer, dict)
                else layer
                for layer in value["layers"]
            ]
        return value

    def item(value: Any) -> Any:
        if not isinstance(value, dict):
            return value
        value = over(base["objects"].get(value.get("type"), {}), value)
        parts = [value, *(f for f in (value.get("faces") or {}).values() if isinstance(f, dict))]
        for part in parts:
            if part.get("texture") is not None:
                part["texture"] = texture(part["texture"])
        return value

    objects = data.get("objects")
    if isinstance(objects, list):
        data = {**data, "objects": [item(o) for o in objects]}
    return strict.load(SceneSpec, data, path)


def parse_size(value: str | tuple[int, int] | list[int]) -> tuple[int, int]:
    if isinstance(value, str):
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
        if not match:
            raise ConfigError(f"--size must be WIDTHxHEIGHT, e.g. 640x480, got {value!r}")
        w, h = int(match[1]), int(match[2])
    else:
        try:
            w, h = (int(v) for v in value)
        except (TypeError, ValueError):
            raise ConfigError(f"size must be [width, height], got {value!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ConfigError(f"--size must be between 16x16 and 4096x4096 pixels, got {w}x{h}")
    return w, h


def split_frames(total: int, fractions: dict[str, float], minimum: int) -> dict[str, int]:
    """Frames per pass: the held-out passes by fraction (rounded, at least ``minimum``),
    train the rest."""
    if total <= 0:
        raise ConfigError(f"--frames must be a positive number of stereo pairs, got {total}")
    counts = split_frames_unchecked(total, fractions, minimum)
    if min(counts.values()) < minimum:
        needed = next(
            (
                n
                for n in range(total, 1000 * minimum)
                if min(split_frames_unchecked(n, fractions, minimum).values()) >= minimum
            ),
            "more",
        )
        raise ConfigError(
            f"--frames {total} is too few for {len(PASSES)} passes ("
            + ", ".join(f"{p} {n}" for p, n in counts.items())
            + f"); each pass needs at least "
            f"{minimum} frames (use --frames {needed} or more)"
        )
    return counts


def split_frames_unchecked(
    total: int, fractions: dict[str, float], minimum: int = 0
) -> dict[str, int]:
    counts = {p: max(minimum, int(round(total * float(fractions[p])))) for p in PASSES[1:]}
    return {"train": total - sum(counts.values()), **counts}


@dataclass(frozen=True)
class Settings:
    """Everything one recording depends on (written to scenario.json)."""

    scenario: str
    config: dict[str, Any]  # the merged scenario config, as scenario.json records it
    spec: Scenario  # the same, typed
    scene: str
    format: str  # rosbag | euroc
    frames: dict[str, int]  # per pass
    size: tuple[int, int]
    seed: int
    water: Water
    water_label: str
    turbidity: float | None
    water_variation: float  # lognormal sd of the particle load between passes
    baseline: float
    caustics: float | None


def resolve(
    scenario: str,
    frames: int | None = None,
    seed: int | None = None,
    water: str | None = None,
    turbidity: float | None = None,
    size: str | tuple[int, int] | None = None,
    baseline: float | None = None,
    caustics: float | None = None,
    water_variation: float | None = None,
) -> Settings:
    cfg, spec = load_scenario(scenario)
    total = int(spec.frames if frames is None else frames)
    fractions = {p: getattr(spec.splits, p) for p in PASSES}
    counts = split_frames(total, fractions, spec.min_frames_per_pass)
    if water is not None and turbidity is not None:
        raise ConfigError("give --water PRESET or --turbidity T, not both")
    if turbidity is not None:
        clear_name, turbid_name = spec.turbidity_range
        try:
            body = mix_turbidity(load_water(clear_name), load_water(turbid_name), float(turbidity))
        except WaterError as exc:
            raise ConfigError(str(exc)) from None
        label = f"turbidity {float(turbidity):g} ({clear_name} -> {turbid_name})"
    else:
        label = str(water or spec.water)
        body = load_water(label)
    b = float(spec.rig.baseline_m if baseline is None else baseline)
    if not np.isfinite(b) or not 0.0 < b <= 1.0:
        raise ConfigError(f"--baseline must be in (0, 1] metres, got {b}")
    if caustics is not None and not (np.isfinite(caustics) and 0.0 <= caustics <= 2.0):
        raise ConfigError(f"--caustics must be in [0, 2], got {caustics}")
    variation = float(spec.water_variation if water_variation is None else water_variation)
    if not np.isfinite(variation) or not 0.0 <= variation <= 1.0:
        raise ConfigError(f"--water-variation must be in [0, 1], got {variation}")
    seed_value = int(spec.seed if seed is None else seed)
    if seed_value < 0:
        raise ConfigError(f"--seed must be a non-negative integer, got {seed_value}")
    return Settings(
        scenario=scenario_file(scenario).stem,
        config=cfg,
        spec=spec,
        scene=spec.scene,
        format=spec.format,
        frames=counts,
        size=parse_size(spec.size if size is None else size),
        seed=seed_value,
        water=body,
        water_label=label,
        turbidity=None if turbidity is None else float(turbidity),
        water_variation=variation,
        baseline=b,
        caustics=caustics,
    )
