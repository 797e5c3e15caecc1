"""Where the project lives: the project root and the config directory.

Configs (``conf/``: the Hydra groups, scenarios, scenes, water presets, ingest and
export settings) come from the first of:

1. ``UWPOSE_CONFIG_DIR``, when set: a folder laid out like ``conf/`` (with ``train.yaml``);
2. the project's own ``conf/``: ``UWPOSE_ROOT/conf`` when UWPOSE_ROOT is set and holds
   one, else the repository's top-level ``conf/`` when this code runs from a clone
   (an editable install, or ``PYTHONPATH=src``);
3. the copy shipped in the installed package (``uwpose/conf`` in the wheel, built from
   the repository's ``conf/``), read through ``importlib.resources``.

The project root, where ``data/``, ``models/``, ``reports/``, ``logs/`` and ``mlflow.db``
go unless told otherwise, is ``UWPOSE_ROOT`` when set, else the clone, else the working
directory (an installed package has no project of its own). Inside a clone nothing
depends on the working directory.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from uwpose.errors import InputNotFoundError

ENV_ROOT = "UWPOSE_ROOT"
ENV_CONFIG_DIR = "UWPOSE_CONFIG_DIR"
PACKAGE_CONF = "conf"  # uwpose/conf inside an installed package

_PACKAGE_DIR = Path(__file__).resolve().parent  # .../src/uwpose in a clone


def _is_conf(directory: Path) -> bool:
    return (directory / "train.yaml").is_file()


def clone_root() -> Path | None:
    """The repository this code runs from (``<clone>/src/uwpose``), else None."""
    root = _PACKAGE_DIR.parents[1]
    if (
        _PACKAGE_DIR.parent.name == "src"
        and (root / "pyproject.toml").is_file()
        and _is_conf(root / "conf")
    ):
        return root
    return None


def project_root() -> Path:
    explicit = os.environ.get(ENV_ROOT)
    if explicit:
        return Path(explicit).resolve()
    return clone_root() or Path.cwd().resolve()


def packaged_config_dir() -> Path | None:
    """The conf/ shipped inside the installed package, if it is a folder on disk."""
    shipped = resources.files("uwpose").joinpath(PACKAGE_CONF)
    return Path(shipped) if isinstance(shipped, Path) and _is_conf(shipped) else None


def config_source() -> tuple[Path, str]:
    """(config directory, where it came from: 'UWPOSE_CONFIG_DIR', 'UWPOSE_ROOT', 'clone'
    or 'package')."""
    explicit = os.environ.get(ENV_CONFIG_DIR)
    if explicit:
        directory = Path(explicit).resolve()
        if not _is_conf(directory):
            raise InputNotFoundError(
                f"{ENV_CONFIG_DIR}={explicit}: {directory} has no train.yaml; point it at a "
                "folder laid out like uwpose's conf/"
            )
        return directory, ENV_CONFIG_DIR
    if os.environ.get(ENV_ROOT) and _is_conf(project_root() / "conf"):
        return project_root() / "conf", ENV_ROOT
    clone = clone_root()
    if clone is not None:
        return clone / "conf", "clone"
    shipped = packaged_config_dir()
    if shipped is not None:
        return shipped, "package"
    raise InputNotFoundError(
        f"no uwpose configs found: not in a clone, and the installed package at "
        f"{_PACKAGE_DIR} has no {PACKAGE_CONF}/train.yaml; set {ENV_CONFIG_DIR} to a folder "
        "laid out like the repository's conf/"
    )


def config_dir() -> Path:
    return config_source()[0]


def register_resolvers() -> None:
    """OmegaConf resolvers used in conf/: ${uwpose_root:} is the project root."""
    from omegaconf import OmegaConf  # training dependency: this module is a runtime one

    if not OmegaConf.has_resolver("uwpose_root"):
        OmegaConf.register_new_resolver("uwpose_root", lambda: str(project_root()))
