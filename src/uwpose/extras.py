"""The optional dependency groups: which imports the training stack provides, and the
error when a command needs it on an install without it (a contract module).

pyproject.toml's groups (docs/architecture.md, "Install groups and runtime modules"):

- the base install, ``pip install uwpose`` (``uwpose[runtime]`` names the same set):
  ``uwpose predict`` and ``uwpose.load`` on ONNX exports, and every verb's ``--help``;
- ``uwpose[train]``: the training stack, for every other verb and for training
  checkpoints and TorchScript exports.

Modules that need the training stack import it inside their functions. When it is
missing, the ``ModuleNotFoundError`` names one of ``TRAIN_MODULES``; the entry points
(uwpose.entry) report it as one line and exit 2, and ``needs_training`` turns it into a
``MissingDependencyError`` for library callers.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from uwpose.errors import MissingDependencyError

INSTALL_TRAIN = "pip install 'uwpose[train]'"
# Top-level import names that only the [train] group installs, directly or as the
# dependencies of what it lists (omegaconf and antlr4 come with hydra-core).
TRAIN_MODULES = frozenset(
    {
        "antlr4",
        "dvc",
        "hydra",
        "hydra_plugins",
        "lightning",
        "lightning_fabric",
        "lightning_utilities",
        "matplotlib",
        "mlflow",
        "omegaconf",
        "onnx",
        "onnxscript",
        "pytorch_lightning",
        "submitit",
        "torch",
        "torchmetrics",
        "torchvision",
    }
)


def is_training_module(name: str | None) -> bool:
    """True when ``name`` (a module, dotted or not) belongs to the training stack."""
    return bool(name) and name.partition(".")[0] in TRAIN_MODULES


def missing_message(exc: BaseException, what: str) -> str | None:
    """The one-line message when ``exc`` is a training module that is not installed."""
    if not isinstance(exc, ModuleNotFoundError) or not is_training_module(exc.name):
        return None
    return (
        f"{what} needs the training dependencies, which are not installed here (no module "
        f"named {exc.name!r}): {INSTALL_TRAIN}"
    )


@contextmanager
def needs_training(what: str, advice: str = "") -> Iterator[None]:
    """Imports of the training stack for ``what``; a missing one raises
    ``MissingDependencyError`` with ``advice`` appended, other import errors pass."""
    try:
        yield
    except ModuleNotFoundError as exc:
        message = missing_message(exc, what)
        if message is None:
            raise
        raise MissingDependencyError(message + advice) from None
