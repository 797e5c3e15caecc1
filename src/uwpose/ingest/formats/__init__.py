"""Format readers, chosen by name (like hloc's extractors) or detected from the source.

Each reader module exposes::

    NAME: str
    DESCRIPTION: str
    def detect(source: Path, cfg: DictConfig) -> bool   # a look at names, never a full read
    def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording

and is imported only when used, so one reader's dependencies never slow another.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from uwpose.errors import ConfigError, RecordingError

if TYPE_CHECKING:
    from omegaconf import DictConfig

READERS = {
    "rosbag": "uwpose.ingest.formats.rosbag",
    "euroc": "uwpose.ingest.formats.euroc",
    "tum": "uwpose.ingest.formats.tum",
    "cambridge": "uwpose.ingest.formats.cambridge",
    "sevenscenes": "uwpose.ingest.formats.sevenscenes",
    "csv": "uwpose.ingest.formats.csvfolder",
}


def load_reader(name: str) -> ModuleType:
    if name not in READERS:
        raise ConfigError(f"unknown ingest format {name!r}; known formats: {', '.join(READERS)}")
    return importlib.import_module(READERS[name])


def detect_format(source: Path, cfg: DictConfig) -> str:
    """The one format that recognises ``source``; an error when none or several do."""
    if not source.exists():
        raise RecordingError(f"{source}: source not found")
    found = [name for name in READERS if load_reader(name).detect(source, cfg)]
    if len(found) == 1:
        return found[0]
    if not found:
        raise RecordingError(
            f"{source}: unknown format: not recognised as any of {', '.join(READERS)}; "
            "pass --format or set 'format' in the ingest config"
        )
    raise RecordingError(
        f"{source}: ambiguous format, it looks like each of {found}; pass --format"
    )
