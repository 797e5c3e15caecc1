"""Assign train / val / test to frames: whole sequences, time ranges or time blocks.

Never a shuffle: neighbouring frames are near duplicates, so a split is always a set
of whole sequences (by name or the format's own lists) or contiguous time spans of a
sequence, and the fraction method drops a guard band at each boundary. Where the
splits leave no val rows, ``carve_val`` moves time blocks interleaved along each
training sequence to val, dropping the train frames next to them.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np

from uwpose.dataset import SPLITS
from uwpose.errors import ConfigError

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
        raise ConfigError(f"splits.method: expected one of {METHODS}, got {method!r}")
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
            raise ConfigError(
                f"splits.names: sequence {name!r} matches {len(matches) or 'no'} split(s) "
                f"{matches or ''}; patterns are {dict(cfg.names)}"
            )
        return np.full(n, matches[0], dtype=object), np.full(n, "", dtype=object)
    if method == "native":
        if native is None:
            raise ConfigError(f"splits.method native: the format gives sequence {name!r} no split")
        return np.asarray(native, dtype=object), np.full(n, "", dtype=object)
    relative = stamps_s - stamps_s[0] if n else stamps_s
    if method == "time":
        return _by_time(cfg.time, relative, name)
    return _by_fraction(dict(cfg.fractions), float(cfg.guard), relative)


def _by_time(ranges: Any, relative: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    if not ranges:
        raise ConfigError("splits.time: expected {split: [[t0, t1], ...]} for splits.method time")
    split = np.full(len(relative), "", dtype=object)
    for s, spans in ranges.items():
        if s not in SPLITS:
            raise ConfigError(f"splits.time: unknown split {s!r}, expected one of {SPLITS}")
        for span in spans:
            t0, t1 = (float(v) for v in span)
            inside = (relative >= t0) & (relative < t1)
            if np.any(inside & (split != "") & (split != s)):
                raise ConfigError(f"splits.time: ranges of different splits overlap in {name!r}")
            split[inside] = s
    return split, np.where(split == "", NO_SPLIT, "").astype(object)


def _by_fraction(
    fractions: dict, guard: float, relative: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    values = [float(fractions.get(s, 0.0)) for s in SPLITS]
    if min(values) < 0 or abs(sum(values) - 1.0) > 1e-6:
        raise ConfigError(
            f"splits.fractions: expected non-negative fractions summing to 1, got {fractions}"
        )
    # Only splits with a share get a block: a zero-width last block would take the final frame.
    names = [s for s, v in zip(SPLITS, values, strict=True) if v > 0]
    shares = [v for v in values if v > 0]
    duration = float(relative[-1]) if len(relative) else 0.0
    # Nudge the last edge past the end so the final frame falls in the last split.
    edges = np.cumsum([0.0, *shares]) * duration
    edges[-1] = np.nextafter(duration, np.inf)
    index = np.clip(np.searchsorted(edges, relative, side="right") - 1, 0, len(names) - 1)
    split = np.array(names, dtype=object)[index]
    inner = edges[1:-1]
    inner = inner[(inner > 0) & (inner < duration)]
    near = np.zeros(len(relative), dtype=bool)
    for edge in inner:
        near |= np.abs(relative - edge) < guard / 2
    return split, np.where(near, SPLIT_GUARD, "").astype(object)


# --- validation carved from the training sequences (splits.val_from_train) ------------------

VAL_KEY = "splits.val_from_train"
MIN_FRAMES_PER_BLOCK = 3  # fewer train frames than this x blocks: the sequence stays all train
# A carve that would keep less of a sequence in train is not made: the guard around the
# blocks costs too much of a short sequence (then lower guard or blocks).
MIN_TRAIN_KEPT = 1 / 3
# Frame order (no usable time): a positive guard drops the one neighbour each side of val.
ORDER_GUARD = 1.5


@dataclass(frozen=True)
class ValCarving:
    """splits.val_from_train, checked."""

    enabled: str | bool
    fraction: float
    blocks: int
    guard: float

    def wanted(self, has_val: bool) -> bool:
        return self.enabled is True or (self.enabled == "auto" and not has_val)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class Carve(NamedTuple):
    """One sequence's carve, per train frame given to carve_val."""

    val: np.ndarray  # moved to val
    guard: np.ndarray  # train frames dropped: closer than guard to a val frame
    axis: str  # "time" or "frame order"
    skipped: str  # why the sequence stays all train; "" when carved


def val_carving(cfg: Any) -> ValCarving:
    """The splits.val_from_train block; a bad value names its key and what was expected."""
    enabled = cfg.enabled
    if not (isinstance(enabled, bool) or enabled == "auto"):
        raise ConfigError(f"{VAL_KEY}.enabled: expected auto, true or false, got {enabled!r}")
    fraction = _number(cfg, "fraction", "a number strictly between 0 and 1", lambda v: 0 < v < 1)
    guard = _number(cfg, "guard", "a number of seconds >= 0", lambda v: v >= 0)
    blocks = cfg.blocks
    if isinstance(blocks, bool) or not isinstance(blocks, int) or blocks < 1:
        raise ConfigError(f"{VAL_KEY}.blocks: expected an integer >= 1, got {blocks!r}")
    return ValCarving(enabled, fraction, blocks, guard)


def _number(cfg: Any, key: str, expected: str, ok: Callable[[float], bool]) -> float:
    value = cfg[key]
    number = float("nan")
    if isinstance(value, int | float) and not isinstance(value, bool):
        number = float(value)
    if not (np.isfinite(number) and ok(number)):
        raise ConfigError(f"{VAL_KEY}.{key}: expected {expected}, got {value!r}")
    return number


def carve_val(stamps_s: np.ndarray, carving: ValCarving) -> Carve:
    """Val blocks interleaved along one sequence's train frames (given in frame order).

    Block k is centred at (k + 0.5) / blocks of the frames' time span and the blocks
    cover ``fraction`` of it, so val frames sit between trained neighbours as test
    frames do, not at the tail. Train frames closer than ``guard`` to a val frame are
    dropped: val then holds no near duplicate of a training frame.
    """
    n = len(stamps_s)
    none = np.zeros(n, dtype=bool)
    x, near, axis = _carve_axis(np.asarray(stamps_s, dtype=np.float64), carving.guard)
    if n < MIN_FRAMES_PER_BLOCK * carving.blocks:
        why = f"{n} train frames, fewer than {MIN_FRAMES_PER_BLOCK} x blocks"
        return Carve(none, none, axis, why)
    val = _blocks(x, carving.fraction, carving.blocks)
    guard = ~val & (_distance(x, x[val]) < near)
    left = n - int(val.sum()) - int(guard.sum())
    if left < MIN_TRAIN_KEPT * n:
        why = f"carving would leave {left} of {n} frames in train, under a third"
        return Carve(none, none, axis, why)
    return Carve(val, guard, axis, "")


def _carve_axis(stamps_s: np.ndarray, guard: float) -> tuple[np.ndarray, float, str]:
    """(position, guard on it, name): time when every stamp differs, else frame order."""
    if len(stamps_s) > 1 and len(np.unique(stamps_s)) == len(stamps_s):
        return stamps_s - stamps_s.min(), guard, "time"
    order_guard = ORDER_GUARD if guard > 0 else 0.0
    return np.arange(len(stamps_s), dtype=np.float64), order_guard, "frame order"


def _blocks(x: np.ndarray, fraction: float, blocks: int) -> np.ndarray:
    """Frames in the blocks; a block that falls between frames takes the one nearest its centre."""
    start, span = float(x.min()), float(x.max() - x.min())
    half = fraction * span / (2 * blocks)
    val = np.zeros(len(x), dtype=bool)
    for k in range(blocks):
        centre = start + (k + 0.5) * span / blocks
        inside = (x >= centre - half) & (x < centre + half)
        if not inside.any():
            inside[np.argmin(np.abs(x - centre))] = True
        val |= inside
    return val


def _distance(x: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Distance from each x to the nearest target."""
    t = np.sort(targets)
    i = np.searchsorted(t, x)
    below = t[np.clip(i - 1, 0, len(t) - 1)]
    above = t[np.clip(i, 0, len(t) - 1)]
    return np.minimum(np.abs(x - below), np.abs(x - above))
