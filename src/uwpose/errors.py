"""Errors in what the user gave: one hierarchy, one way to report them.

An ``InputError`` is a problem in the user's input (a config file or setting, a
dataset, a recording, an image, a checkpoint, weights, a scene, an output folder that
cannot be written, a verb run on an install without its dependency group), never in
uwpose itself. Its message names the place and what was
expected, ``PATH: field: what was expected``, and every entry point
(``uwpose.entry``) prints it as one line, ``uwpose VERB: error: MESSAGE``, and exits 2;
any other exception is a bug and keeps its traceback (exit 1).

Each class also derives from the built-in exception a caller would have caught before
(``ValueError``, ``FileNotFoundError``, ``OSError``, ``ImportError``), so ``except
ValueError`` and ``pytest.raises(ValueError)`` still see them. This module imports
nothing: every layer may raise these classes (docs/architecture.md, "Import rules").
"""

from __future__ import annotations

__all__ = [
    "CheckpointError",
    "ConfigError",
    "DatasetError",
    "ImageError",
    "InputError",
    "InputNotFoundError",
    "MissingDependencyError",
    "OutputError",
    "RecordingError",
    "SceneError",
    "TextureError",
    "TrajectoryError",
    "WaterError",
    "WeightsError",
]


class InputError(Exception):
    """A problem in what the user gave; the message names the file or setting."""


class ConfigError(InputError, ValueError):
    """A config file or setting is invalid: ``PATH: KEY.PATH: reason`` or ``KEY: reason``."""


class DatasetError(InputError, ValueError):
    """A dataset or normalised directory violates its contract; names file and field."""


class RecordingError(InputError, ValueError):
    """A raw recording (bag, EuRoC folder, CSV, calibration) cannot be ingested as given."""


class ImageError(InputError, ValueError):
    """An image, video or image topic cannot be read as a colour image."""


class CheckpointError(InputError, ValueError):
    """A checkpoint or export cannot be used: unreadable, not uwpose's, or another run's."""


class WeightsError(InputError, ValueError):
    """Pretrained weights cannot be found, read or fitted to the backbone."""


class SceneError(ConfigError):
    """A scene file is invalid; the message names the object and field."""


class TextureError(ConfigError):
    """A texture description in a scene file is invalid."""


class TrajectoryError(ConfigError):
    """A trajectory config is invalid."""


class WaterError(ConfigError):
    """A water preset or turbidity setting is invalid."""


class InputNotFoundError(InputError, FileNotFoundError):
    """A file or folder the user named does not exist."""


class OutputError(InputError, OSError):
    """An output location cannot be written (read-only, under a file, full, locked)."""


class MissingDependencyError(InputError, ImportError):
    """What was asked needs an optional dependency group that is not installed (a base
    install has no training stack: uwpose.extras)."""
