"""Where uwpose's messages and progress bars go.

Every module logs through ``logging.getLogger(__name__)``, under the ``uwpose`` logger.
What a verb prints because the user asked for it (``uwpose compare``'s table,
``--help``, ``--version``) stays on stdout, and the one-line error of uwpose.entry stays
on stderr; everything else (what was written where, summaries, warnings) is logged.

``uwpose -q`` (warnings and errors only, no progress bars), ``uwpose -v`` (debug) or
else ``UWPOSE_LOG_LEVEL`` choose the console level; cli.main applies it with
``configured``:

- argparse verbs: one stderr handler on the ``uwpose`` logger (``message`` for info,
  ``LEVEL: message`` otherwise), not propagated, so a library that configures the root
  logger does not print each message twice.
- Hydra apps (train, evaluate): Hydra's job logging puts a console and a file handler
  (``<run dir>/<job>.log``) on the root logger; uwpose's records propagate to both. The
  run log keeps info even under ``-q``: ``hydra_console`` raises only the console
  handlers, once Hydra has set them up.

``progress`` makes every bar by one rule: on stderr, shown only where stderr is a
terminal (a DVC or CI log gets none) and the console shows info.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from uwpose.errors import ConfigError

LOGGER = "uwpose"
LEVEL_ENV = "UWPOSE_LOG_LEVEL"
LEVELS = {"DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARNING": logging.WARNING,
          "ERROR": logging.ERROR}  # fmt: skip

# The console level cli.main chose; None outside the CLI (the logger's level decides).
_console_level: int | None = None


def requested_level(quiet: bool = False, verbose: bool = False) -> int:
    """The console level: -q, -v, else UWPOSE_LOG_LEVEL, else INFO."""
    if quiet:
        return logging.WARNING
    if verbose:
        return logging.DEBUG
    value = os.environ.get(LEVEL_ENV, "")
    name = value.strip().upper()
    if not name:
        return logging.INFO
    if name not in LEVELS:
        raise ConfigError(
            f"environment variable {LEVEL_ENV}: expected one of {', '.join(LEVELS)}, got {value!r}"
        )
    return LEVELS[name]


class _Stderr(logging.StreamHandler):
    """A handler on whatever sys.stderr is at each message (redirected or captured)."""

    def __init__(self) -> None:
        super().__init__()

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass  # always the current sys.stderr


class _Plain(logging.Formatter):
    """``message`` for info, ``LEVEL: message`` for every other level."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return text if record.levelno == logging.INFO else f"{record.levelname}: {text}"


@contextmanager
def configured(console_level: int, *, hydra: bool = False) -> Iterator[None]:
    """uwpose's logging for one verb (module docstring); restored afterwards, and the
    root handlers a Hydra app set up closed (its run log complete), for callers that
    run more than one verb in a process."""
    global _console_level
    logger, root = logging.getLogger(LOGGER), logging.getLogger()
    saved = (logger.level, logger.propagate, list(logger.handlers), _console_level)
    saved_root = (root.level, list(root.handlers))
    _console_level = console_level
    if hydra:  # the run log keeps info: hydra_console quietens the console only
        logger.setLevel(min(console_level, logging.INFO))
        logger.propagate = True
    else:
        handler = _Stderr()
        handler.setFormatter(_Plain("%(message)s"))
        logger.handlers = [handler]
        logger.setLevel(console_level)
        logger.propagate = False
    try:
        yield
    finally:
        logger.setLevel(saved[0])
        logger.propagate = saved[1]
        logger.handlers = saved[2]
        _console_level = saved[3]
        if hydra:
            for handler in root.handlers:
                if handler not in saved_root[1]:
                    handler.close()
            root.setLevel(saved_root[0])
            root.handlers = saved_root[1]


def hydra_console() -> None:
    """Raise the root logger's console handlers (Hydra's) to the chosen console level;
    its file handlers keep what they had."""
    if _console_level is None or _console_level <= logging.INFO:
        return
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.StreamHandler) and not isinstance(
            handler, logging.FileHandler
        ):
            handler.setLevel(max(handler.level, _console_level))


def console_level() -> int:
    """The level the console shows: the CLI's choice, else the uwpose logger's."""
    if _console_level is not None:
        return _console_level
    return logging.getLogger(LOGGER).getEffectiveLevel()


def progress(iterable: Iterable[Any] | None = None, *, enabled: bool = True, **kwargs: Any):
    """A tqdm bar on stderr: off under -q (console above info) or where stderr is not a
    terminal (tqdm's ``disable=None``); ``kwargs`` go to tqdm (desc, total, unit)."""
    from tqdm import tqdm

    off = not enabled or console_level() > logging.INFO
    return tqdm(iterable, disable=True if off else None, file=sys.stderr, **kwargs)
