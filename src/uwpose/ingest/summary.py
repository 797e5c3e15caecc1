"""What an ingestion did: frames read, matched, dropped by reason, per split, offsets."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.dataset import SPLITS


def offset_stats(offsets_s: np.ndarray | None) -> dict[str, float] | None:
    """min / median / max of image stamp - nearest pose stamp (s); None without a track."""
    if offsets_s is None or not len(offsets_s):
        return None
    return {
        "min": float(np.min(offsets_s)),
        "median": float(np.median(offsets_s)),
        "max": float(np.max(offsets_s)),
    }


def _shown(counts: dict[str, int]) -> dict[str, int]:
    """Rows per split: train, val and test always, any other split only where it has rows."""
    return {sp: n for sp, n in counts.items() if n or sp in ("train", "val", "test")}


@dataclass
class SequenceSummary:
    name: str
    source: str
    sync: str
    read: int
    matched: int
    kept: int
    dropped: dict[str, int]
    splits: dict[str, int]
    offsets_s: np.ndarray | None = None
    right_read: int = 0
    paired: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "source": self.source,
            "sync": self.sync,
            "read": self.read,
            "matched": self.matched,
            "kept": self.kept,
            "dropped": dict(self.dropped),
            "splits": _shown(self.splits),
            "offsets_s": offset_stats(self.offsets_s),
            "right_read": self.right_read,
            "stereo_paired": self.paired,
        }


@dataclass
class IngestSummary:
    out: Path
    format: str
    sequences: list[SequenceSummary]
    warnings: list[str] = field(default_factory=list)
    # splits.val_from_train: its settings, whether val was carved, per sequence what.
    val_from_train: dict[str, Any] | None = None
    # Sensor table rows per sequence and kind (imu, depth, dvl); empty without sensors.
    sensors: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def read(self) -> int:
        return sum(s.read for s in self.sequences)

    @property
    def matched(self) -> int:
        return sum(s.matched for s in self.sequences)

    @property
    def kept(self) -> int:
        return sum(s.kept for s in self.sequences)

    @property
    def dropped(self) -> dict[str, int]:
        total: Counter[str] = Counter()
        for s in self.sequences:
            total.update(s.dropped)
        return dict(total)

    @property
    def per_split(self) -> dict[str, int]:
        return _shown({sp: sum(s.splits.get(sp, 0) for s in self.sequences) for sp in SPLITS})

    @property
    def offsets(self) -> dict[str, float] | None:
        parts = [s.offsets_s for s in self.sequences if s.offsets_s is not None]
        return offset_stats(np.concatenate(parts)) if parts else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "read": self.read,
            "matched": self.matched,
            "kept": self.kept,
            "dropped": self.dropped,
            "splits": self.per_split,
            "offsets_s": self.offsets,
            "sequences": [s.as_dict() for s in self.sequences],
            "warnings": list(self.warnings),
            "val_from_train": self.val_from_train,
            "sensors": {seq: dict(kinds) for seq, kinds in self.sensors.items()},
        }

    def format_text(self) -> str:
        lines = [f"ingested {len(self.sequences)} sequence(s) ({self.format}) -> {self.out}"]
        lines.append(
            f"  {'sequence':<16} {'read':>6} {'matched':>7} {'kept':>6}  split(s)  dropped"
        )
        for s in self.sequences:
            splits = ",".join(k for k, v in s.splits.items() if v) or "-"
            dropped = ", ".join(f"{k} {v}" for k, v in s.dropped.items()) or "-"
            lines.append(
                f"  {s.name:<16} {s.read:>6} {s.matched:>7} {s.kept:>6}  {splits:<8}  {dropped}"
            )
        splits = ", ".join(f"{k} {v}" for k, v in self.per_split.items())
        dropped = ", ".join(f"{k} {v}" for k, v in self.dropped.items()) or "none"
        lines.append(
            f"  total: read {self.read}, matched {self.matched}, kept {self.kept} ({splits}); "
            f"dropped: {dropped}"
        )
        if (o := self.offsets) is not None:
            lines.append(
                "  image - nearest pose stamp: "
                f"min {o['min'] * 1e3:+.2f} ms, median {o['median'] * 1e3:+.2f} ms, "
                f"max {o['max'] * 1e3:+.2f} ms"
            )
        if (carved := self._carved_text()) is not None:
            lines.append(carved)
        if self.sensors:
            rows: Counter[str] = Counter()
            for kinds in self.sensors.values():
                rows.update(kinds)
            listed = ", ".join(f"{kind} {n}" for kind, n in sorted(rows.items()))
            lines.append(f"  sensor tables: {listed} rows over {len(self.sensors)} sequence(s)")
        return "\n".join(lines)  # the warnings are logged as warnings

    def _carved_text(self) -> str | None:
        record = self.val_from_train
        if not record or not record.get("applied"):
            return None
        done = ", ".join(
            f"{name} stays train ({s['skipped']})" if "skipped" in s else f"{name} {s['val']} val"
            for name, s in record["sequences"].items()
        )
        return (
            f"  val carved from train ({record['blocks']} blocks, {record['fraction']:g} of "
            f"each sequence, guard {record['guard']:g} s): {done or 'no train frames'}"
        )
