"""The error policy of every entry point: ``uwpose VERB`` and the Hydra apps.

- An input error (``uwpose.errors.InputError``; Hydra's own override, config-group and
  composition errors; an omegaconf ``MissingMandatoryValue``, a ``???`` setting left
  unset; a training dependency that this install lacks, uwpose.extras) prints one
  line, ``uwpose VERB: error: MESSAGE``, on stderr and exits 2.
- Any other exception is a bug: it keeps its Python traceback and exits 1.
- ``UWPOSE_DEBUG=1`` prints the traceback for input errors too (still exit 2).

``cli.main`` runs each argparse verb through ``run``; ``train`` and ``evaluate`` start
their Hydra apps through ``run_hydra``, which applies ``uwpose -q`` to the console
handlers Hydra sets up for each job (uwpose.log). Stage modules import this module, never
``uwpose.cli`` (the command line sits above the stages). Hydra and omegaconf are
imported only when an exception is classified or an app starts.
"""

from __future__ import annotations

import functools
import os
import sys
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from uwpose import log
from uwpose.errors import InputError
from uwpose.extras import missing_message

DEBUG_ENV = "UWPOSE_DEBUG"
# Lines of omegaconf's error text that describe its internals, not the user's setting.
_NOISE = ("full_key:", "object_type=", "reference_type=", "Config search path:", "provider=")


def debug() -> bool:
    """True when UWPOSE_DEBUG asks for tracebacks of input errors."""
    return os.environ.get(DEBUG_ENV, "") not in ("", "0")


def _one_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return " ".join(ln for ln in lines if not ln.startswith(_NOISE))


def input_error_message(exc: BaseException, verb: str | None = None) -> str | None:
    """The one-line message of an input error; None for any other exception (a bug)."""
    if isinstance(exc, InputError):
        return _one_line(str(exc)) or type(exc).__name__
    # A verb whose lazy import of torch, Hydra, MLflow... fails on a base install.
    if (missing := missing_message(exc, f"uwpose {verb}" if verb else "this verb")) is not None:
        return missing
    if "omegaconf" in sys.modules:
        from omegaconf.errors import MissingMandatoryValue

        if isinstance(exc, MissingMandatoryValue):
            key = exc.full_key or exc.key
            return f"missing required setting {key} (pass {key}=...)"
    if "hydra" in sys.modules:
        from hydra.errors import CompactHydraException, InstantiationException

        # An instantiation error wraps a constructor's exception (uwpose's, or a bug),
        # except a `_target_` that names no class: a typo in the user's config.
        if isinstance(exc, InstantiationException):
            lines = str(exc).splitlines()
            if not lines or not lines[0].startswith("Error locating target"):
                return None
            what = lines[0].split(", set env var HYDRA_FULL_ERROR")[0]
            keys = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("full_key:")]
            return f"{keys[0]}._target_: {what}" if keys else what
        if isinstance(exc, CompactHydraException):
            cause = exc.__cause__
            parts = [str(exc), str(cause) if cause is not None else ""]
            return _one_line("\n".join(parts)) or type(exc).__name__
    return None


def report(verb: str, exc: BaseException) -> int:
    """Print ``exc`` by the policy above and return the exit status (2 or 1)."""
    message = input_error_message(exc, verb)
    if message is None or debug():
        traceback.print_exception(exc)
        return 1 if message is None else 2
    # A print, not a log record: the verb's last word, on stderr under any level.
    print(f"uwpose {verb}: error: {message}", file=sys.stderr)
    return 2


class _Reported(BaseException):
    """An input error already reported inside a Hydra job, on its way out of Hydra
    (a BaseException: Hydra's handlers catch Exception only)."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


def run(verb: str, func: Callable[[], Any]) -> int:
    """Run ``func()`` (a verb's work) and return its exit status: its own int result
    (0 for None), 2 after an input error, 1 after any other exception."""
    try:
        return int(func() or 0)
    except _Reported as reported:
        return reported.code
    except Exception as exc:  # noqa: BLE001 - the policy: every exception is reported
        return report(verb, exc)


@contextmanager
def _hydra_raises() -> Iterator[None]:
    """Hydra prints its own errors and exits 1; HYDRA_FULL_ERROR makes it raise them."""
    previous = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = previous


def run_hydra(verb: str, task: Callable[[Any], Any], *, config_name: str) -> int:
    """Run the Hydra app ``task`` on conf/``config_name``/``config_name``.yaml with
    sys.argv's overrides. Hydra sees that folder (the app's own groups) and conf/shared,
    which the primary config adds to its search path.

    An input error inside the task is reported there, before Hydra adds its own "Error
    executing job with overrides" line, and leaves Hydra as ``_Reported`` (exit 2; in a
    sweep the first one stops it); Hydra's usage and composition errors come out of Hydra
    and are reported by ``run``.
    """

    @functools.wraps(task)  # Hydra names the job after the task's module
    def guarded(cfg: Any) -> Any:
        log.hydra_console()  # Hydra has just set up this job's logging
        try:
            return task(cfg)
        except Exception as exc:
            if input_error_message(exc, verb) is None:
                raise
            raise _Reported(report(verb, exc)) from None

    def app() -> None:
        import hydra

        from uwpose.config import app_config_dir, register_resolvers

        register_resolvers()
        main = hydra.main(
            version_base="1.3",
            config_path=str(app_config_dir(config_name)),
            config_name=config_name,
        )(guarded)
        with _hydra_raises():
            main()

    return run(verb, app)
