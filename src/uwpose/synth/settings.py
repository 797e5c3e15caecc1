"""Scenario, scene and water configs from ``conf/`` and the resolved generator settings.

``conf/scenarios/<name>.yaml`` (``inherit: _base`` pulls in the shared defaults),
``conf/scenes/<name>.yaml`` and ``conf/water/<name>.yaml`` are plain YAML; names
starting with ``_`` are not listed as scenarios. Command-line values override the
scenario's; every problem raises ``ValueError`` naming the argument or file and key.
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
from uwpose.synth.water import Water, WaterError, mix_turbidity, water_from_config

# One pass per split. ``test`` re-inspects the trained route (offset lanes, phase or
# radius inside the training envelope); ``unexplored`` flies beyond it (other heights,
# radius or stations), to measure how a model does where the vehicle never trained.
PASSES = ("train", "val", "test", "unexplored")


def conf_dir(kind: str) -> Path:
    return config_dir() / kind


def available(kind: str) -> list[str]:
    return sorted(p.stem for p in conf_dir(kind).glob("*.yaml") if not p.stem.startswith("_"))


def load_yaml(kind: str, name: str, what: str) -> dict[str, Any]:
    path = conf_dir(kind) / f"{name}.yaml"
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name or "") or not path.is_file():
        raise ValueError(
            f"unknown {what} {name!r}; known: {', '.join(available(kind)) or 'none'} "
            f"(in {conf_dir(kind)})"
        )
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: invalid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    return data


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_scenario(name: str) -> dict[str, Any]:
    data = load_yaml("scenarios", name, "scenario") if not name.startswith("_") else {}
    if not data:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(available('scenarios'))}")
    parent = data.pop("inherit", None)
    if parent:
        data = deep_merge(load_yaml("scenarios", parent, "base scenario"), data)
    return data


def load_water(name: str) -> Water:
    spec = load_yaml("water", name, "water preset")
    try:
        return water_from_config(
            str(spec.get("name", name)), spec, str(conf_dir("water") / f"{name}.yaml")
        )
    except WaterError as exc:
        raise ValueError(str(exc)) from None


def parse_size(value: str | tuple[int, int] | list[int]) -> tuple[int, int]:
    if isinstance(value, str):
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
        if not match:
            raise ValueError(f"--size must be WIDTHxHEIGHT, e.g. 640x480, got {value!r}")
        w, h = int(match[1]), int(match[2])
    else:
        try:
            w, h = (int(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"size must be [width, height], got {value!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"--size must be between 16x16 and 4096x4096 pixels, got {w}x{h}")
    return w, h


def split_frames(total: int, fractions: dict[str, float], minimum: int) -> dict[str, int]:
    """Frames per pass: the held-out passes by fraction (rounded, at least ``minimum``),
    train the rest."""
    if total <= 0:
        raise ValueError(f"--frames must be a positive number of stereo pairs, got {total}")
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
        raise ValueError(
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
    config: dict[str, Any]  # the merged scenario config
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
    cfg = load_scenario(scenario)
    fmt = cfg.get("format")
    if fmt not in ("rosbag", "euroc"):
        raise ValueError(f"scenario {scenario!r}: format must be rosbag or euroc, got {fmt!r}")
    total = int(cfg.get("frames", 1000) if frames is None else frames)
    counts = split_frames(total, cfg.get("splits", {}), int(cfg.get("min_frames_per_pass", 3)))
    if water is not None and turbidity is not None:
        raise ValueError("give --water PRESET or --turbidity T, not both")
    if turbidity is not None:
        clear_name, turbid_name = cfg.get("turbidity_range", ["clear", "very_turbid"])
        try:
            body = mix_turbidity(load_water(clear_name), load_water(turbid_name), float(turbidity))
        except WaterError as exc:
            raise ValueError(str(exc)) from None
        label = f"turbidity {float(turbidity):g} ({clear_name} -> {turbid_name})"
    else:
        label = str(water or cfg.get("water", "clear"))
        body = load_water(label)
    b = float(cfg.get("rig", {}).get("baseline_m", 0.08) if baseline is None else baseline)
    if not np.isfinite(b) or not 0.0 < b <= 1.0:
        raise ValueError(f"--baseline must be in (0, 1] metres, got {b}")
    if caustics is not None and not (np.isfinite(caustics) and 0.0 <= caustics <= 2.0):
        raise ValueError(f"--caustics must be in [0, 2], got {caustics}")
    variation = float(
        cfg.get("water_variation", 0.0) if water_variation is None else water_variation
    )
    if not np.isfinite(variation) or not 0.0 <= variation <= 1.0:
        raise ValueError(f"--water-variation must be in [0, 1], got {variation}")
    seed_value = int(cfg.get("seed", 0) if seed is None else seed)
    if seed_value < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {seed_value}")
    return Settings(
        scenario=scenario,
        config=cfg,
        scene=str(cfg.get("scene")),
        format=fmt,
        frames=counts,
        size=parse_size(cfg.get("size", [640, 480]) if size is None else size),
        seed=seed_value,
        water=body,
        water_label=label,
        turbidity=None if turbidity is None else float(turbidity),
        water_variation=variation,
        baseline=b,
        caustics=caustics,
    )
