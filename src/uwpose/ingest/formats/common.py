"""Helpers shared by the folder format readers."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uwpose.errors import ConfigError, RecordingError


def select_sequences(
    found: list[tuple[str, Path]], wanted: Sequence[str] | None, source: Path
) -> list[tuple[str, Path]]:
    """Keep the sequences named in config 'sequences' (all when null), in that order."""
    if not found:
        raise RecordingError(f"{source}: no sequences found")
    if not wanted:
        return found
    by_name = dict(found)
    missing = [w for w in wanted if w not in by_name]
    if missing:
        raise ConfigError(
            f"config 'sequences': {missing} not found in {source}; sequences present: "
            f"{[n for n, _ in found]}"
        )
    return [(w, by_name[w]) for w in wanted]


def seconds_to_ns(text: str) -> int:
    """Decimal seconds ('1305031102.175304') to integer nanoseconds without float rounding."""
    text = text.strip()
    sign = -1 if text.startswith("-") else 1
    whole, _, frac = text.lstrip("+-").partition(".")
    if not (whole or frac) or not (whole or "0").isdigit() or (frac and not frac.isdigit()):
        raise RecordingError(f"expected a time in seconds, got {text!r}")
    return sign * (int(whole or 0) * 1_000_000_000 + int((frac + "000000000")[:9]))


def read_table(
    path: Path, min_columns: int, delimiter: str | None = None
) -> list[tuple[int, list[str]]]:
    """(line number, fields) of a text table; '#' comments and blank lines skipped."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise RecordingError(f"{path}: file not found") from None
    rows = []
    for number, line in enumerate(lines, start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in (line.split(delimiter) if delimiter else line.split())]
        if len(fields) < min_columns:
            raise RecordingError(
                f"{path}: line {number}: expected at least {min_columns} columns, got {len(fields)}"
            )
        rows.append((number, fields))
    return rows


def floats(fields: list[str], columns: slice, path: Path, line: int) -> list[float]:
    try:
        return [float(v) for v in fields[columns]]
    except ValueError:
        raise RecordingError(
            f"{path}: line {line}: expected numbers, got {fields[columns]}"
        ) from None


def frame_ns(index: int, fps: float) -> int:
    """A synthetic stamp for formats without time: frame index at a nominal rate."""
    return int(round(index * 1e9 / float(fps)))


def body_camera_from_config(cfg: Any) -> Any:
    """T_body_camera when the configured poses are of a body (pose.of: body), else None."""
    from uwpose.ingest.calib import pose_from_config
    from uwpose.ingest.config import plain

    if cfg.pose.of == "camera":
        return None
    if cfg.pose.of != "body":
        raise ConfigError(f"pose.of: expected camera or body, got {cfg.pose.of!r}")
    pose = pose_from_config(plain(cfg.pose.T_body_camera), "pose.T_body_camera")
    if pose is None:
        raise ConfigError("pose.of is body: set pose.T_body_camera (the camera in the body frame)")
    return pose
