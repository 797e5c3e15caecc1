"""Assign train / val / test to frames: whole sequences, time ranges or time blocks.

Never a shuffle: neighbouring frames are near duplicates, so a split is always a set
of whole sequences (by name or the format's own lists) or contiguous time spans of a
sequence, and the fraction method drops a guard band at each boundary.
"""

from __future__ import annotations

import fnmatch
from typing import Any

import numpy as np

from uwpose.dataset import SPLITS

SPLIT_GUARD = "split_guard"
NO_SPLIT = "no_split"
METHODS = ("auto", "names", "native", "time", "fraction")


def split_by_name(name: str, patterns: dict[str, list[str]]) -> list[str]:
    """Splits whose glob patterns match a sequence name."""
    return [
        s for s, pats in patterns.items() if any(fnmatch.fnmatchcase(name, p) for p in pats or [])
    ]


def resolve_method(cfg: Any, names: list[str], has_native: bool) -> str:
    method = cfg.method
    if method not in METHODS:
        raise ValueError(f"splits.method: expected one of {METHODS}, got {method!r}")
    if method != "auto":
        return method
    if all(len(split_by_name(n, cfg.names)) == 1 for n in names):
        return "names"
    return "native" if has_native else "fraction"


def assign(
    method: str,
    cfg: Any,
    name: str,
    stamps_s: np.ndarray,
    native: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(split per frame, drop reason per frame ('' = kept)) for one sequence."""
    n = len(stamps_s)
    if method == "names":
        matches = split_by_name(name, cfg.names)
        if len(matches) != 1:
            raise ValueError(
                f"splits.names: sequence {name!r} matches {len(matches) or 'no'} split(s) "
                f"{matches or ''}; patterns are {dict(cfg.names)}"
            )
        return np.full(n, matches[0], dtype=object), np.full(n, "", dtype=object)
    if method == "native":
        if native is None:
            raise ValueError(f"splits.method native: the format gives sequence {name!r} no split")
        return np.asarray(native, dtype=object), np.full(n, "", dtype=object)
    relative = stamps_s - stamps_s[0] if n else stamps_s
    if method == "time":
        return _by_time(cfg.time, relative, name)
    return _by_fraction(dict(cfg.fractions), float(cfg.guard), relative)


def _by_time(ranges: Any, relative: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    if not ranges:
        raise ValueError("splits.time: expected {split: [[t0, t1], ...]} for splits.method time")
    split = np.full(len(relative), "", dtype=object)
    for s, spans in ranges.items():
        if s not in SPLITS:
            raise ValueError(f"splits.time: unknown split {s!r}, expected one of {SPLITS}")
        for span in spans:
            t0, t1 = (float(v) for v in span)
            inside = (relative >= t0) & (relative < t1)
            if np.any(inside & (split != "") & (split != s)):
                raise ValueError(f"splits.time: ranges of different splits overlap in {name!r}")
            split[inside] = s
    return split, np.where(split == "", NO_SPLIT, "").astype(object)


def _by_fraction(
    fractions: dict, guard: float, relative: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    values = [float(fractions.get(s, 0.0)) for s in SPLITS]
    if min(values) < 0 or abs(sum(values) - 1.0) > 1e-6:
        raise ValueError(
            f"splits.fractions: expected non-negative fractions summing to 1, got {fractions}"
        )
    duration = float(relative[-1]) if len(relative) else 0.0
    # Nudge the last edge past the end so the final frame falls in the last split.
    edges = np.cumsum([0.0, *values]) * duration
    edges[-1] = np.nextafter(duration, np.inf)
    index = np.clip(np.searchsorted(edges, relative, side="right") - 1, 0, len(SPLITS) - 1)
    split = np.array(SPLITS, dtype=object)[index]
    inner = edges[1:-1]
    inner = inner[(inner > 0) & (inner < duration)]
    near = np.zeros(len(relative), dtype=bool)
    for edge in inner:
        near |= np.abs(relative - edge) < guard / 2
    return split, np.where(near, SPLIT_GUARD, "").astype(object)
