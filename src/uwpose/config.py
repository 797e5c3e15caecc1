"""Where the project lives: the project root and the config directory.

The config directory (``conf/``) holds one folder per reader (docs/architecture.md,
"Configuration"):

- ``train/``, ``evaluate/``: the Hydra apps ``uwpose train`` and ``uwpose evaluate``,
  each its primary config (``train/train.yaml``) beside the config groups only it
  composes; Hydra is pointed at that folder, so an app sees (and ``--help`` lists) its
  own groups alone;
- ``shared/``: the groups both apps compose (``paths``, ``hydra/launcher``), added to
  each app's search path by its primary config (``hydra.searchpath``, through the
  ``${uwpose_config_dir:}`` resolver): one copy, whichever config directory is in use;
- ``scenarios/``, ``scenes/``, ``water/`` (``uwpose generate``), ``ingest/``,
  ``export/``: plain YAML, read by those verbs, not by Hydra.

It comes from the first of:

1. ``UWPOSE_CONFIG_DIR``, when set: a folder laid out like ``conf/`` (with
   ``train/train.yaml``, ``evaluate/evaluate.yaml`` and ``shared/``);
2. the project's own ``conf/``: in a DVC stage, the ``conf/`` of the DVC repository the
   stage runs in; else ``UWPOSE_ROOT/conf`` when UWPOSE_ROOT is set and holds one, else
   the repository's top-level ``conf/`` when this code runs from a clone (an editable
   install, or ``PYTHONPATH=src``);
3. the copy shipped in the installed package (``uwpose/conf`` in the wheel, built from
   the repository's ``conf/``), read through ``importlib.resources``.

The project root, where ``data/``, ``models/``, ``reports/`` and ``logs/`` go unless told
otherwise, is, in a DVC stage, the DVC repository the stage runs in; else ``UWPOSE_ROOT``
when set, else the clone, else the working directory (an installed package has no
project of its own). Inside a clone nothing depends on the working directory.

Why a DVC stage comes first: a queued or ``--temp`` experiment (``dvc queue start``,
``dvc exp run --temp``) runs its stages in a copy of the workspace under
``.dvc/tmp/exps``, while the editable install's code, and ``UWPOSE_ROOT`` where set,
still name the workspace. Outputs and configs must be the copy's: DVC hashed the copy's
``conf/`` as the stage's deps and collects the outputs from the copy, and writing them to
the workspace overwrote its results with the experiment's. ``DVC_ROOT`` names the
workspace, where the MLflow store stays (``uwpose.tracking``): the copy is deleted.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from uwpose.errors import ConfigError, InputNotFoundError

ENV_ROOT = "UWPOSE_ROOT"
# Set by DVC for every stage command it runs: the stage's name, the workspace's root.
ENV_DVC_STAGE, ENV_DVC_ROOT = "DVC_STAGE", "DVC_ROOT"
DVC_STAGE_SOURCE = "DVC stage"  # config_source()'s name for the stage's repository
ENV_CONFIG_DIR = "UWPOSE_CONFIG_DIR"
PACKAGE_CONF = "conf"  # uwpose/conf inside an installed package
HYDRA_APPS = ("train", "evaluate")  # conf/<app>/<app>.yaml: `uwpose <app>`'s primary config
SHARED = "shared"  # conf/shared/: the config groups on every Hydra app's search path

_PACKAGE_DIR = Path(__file__).resolve().parent  # .../src/uwpose in a clone


def _missing_layout(directory: Path) -> list[str]:
    """What ``directory`` lacks of conf/'s layout (empty: it is laid out like conf/)."""
    missing = [f"{a}/{a}.yaml" for a in HYDRA_APPS if not (directory / a / f"{a}.yaml").is_file()]
    return missing + ([f"{SHARED}/"] if not (directory / SHARED).is_dir() else [])


def _is_conf(directory: Path) -> bool:
    return not _missing_layout(directory)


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


def dvc_stage_root() -> Path | None:
    """The DVC repository this process runs in as a stage command (the nearest folder at
    or above the working directory holding ``.dvc/``: a copy under ``.dvc/tmp/exps`` for a
    queued or ``--temp`` experiment); None outside a DVC stage."""
    if not (os.environ.get(ENV_DVC_STAGE) or os.environ.get(ENV_DVC_ROOT)):
        return None
    here = Path.cwd().resolve()
    return next((folder for folder in (here, *here.parents) if (folder / ".dvc").is_dir()), None)


def project_root() -> Path:
    stage = dvc_stage_root()
    if stage is not None:
        return stage
    explicit = os.environ.get(ENV_ROOT)
    if explicit:
        return Path(explicit).resolve()
    return clone_root() or Path.cwd().resolve()


def workspace_root() -> Path:
    """Where what must outlive a DVC experiment's copy goes (the MLflow store): in a DVC
    stage the workspace DVC was started in (``DVC_ROOT``), else ``project_root()``."""
    dvc_root = os.environ.get(ENV_DVC_ROOT)
    if dvc_root and dvc_stage_root() is not None:
        return Path(dvc_root).resolve()
    return project_root()


def portable_path(path: str | os.PathLike) -> str:
    """``path`` relative to the project root when inside it, else absolute: what outputs
    record, so that the same inputs give byte-identical outputs in any clone (and DVC's
    run cache and remotes can share them) and no output names the machine."""
    resolved = Path(path).resolve()
    try:
        return str(resolved.relative_to(project_root()))
    except ValueError:
        return str(resolved)


def packaged_config_dir() -> Path | None:
    """The conf/ shipped inside the installed package, if it is a folder on disk."""
    shipped = resources.files("uwpose").joinpath(PACKAGE_CONF)
    return Path(shipped) if isinstance(shipped, Path) and _is_conf(shipped) else None


def config_source() -> tuple[Path, str]:
    """(config directory, where it came from: 'UWPOSE_CONFIG_DIR', 'DVC stage',
    'UWPOSE_ROOT', 'clone' or 'package')."""
    explicit = os.environ.get(ENV_CONFIG_DIR)
    if explicit:
        directory = Path(explicit).resolve()
        missing = _missing_layout(directory)
        if missing:
            old = (directory / "train.yaml").is_file()  # the layout before conf/train/
            raise InputNotFoundError(
                f"{ENV_CONFIG_DIR}={explicit}: {directory} has no {', '.join(missing)}; point "
                "it at a folder laid out like uwpose's conf/"
                + (
                    " (this one has the older flat layout: move train.yaml and its groups "
                    "into train/, evaluate.yaml into evaluate/, paths and hydra into shared/)"
                    if old
                    else ""
                )
            )
        return directory, ENV_CONFIG_DIR
    stage = dvc_stage_root()
    if stage is not None and _is_conf(stage / "conf"):
        return stage / "conf", DVC_STAGE_SOURCE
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
        f"{_PACKAGE_DIR} has no {PACKAGE_CONF}/train/train.yaml; set {ENV_CONFIG_DIR} to a folder "
        "laid out like the repository's conf/"
    )


def config_dir() -> Path:
    return config_source()[0]


def app_config_dir(app: str) -> Path:
    """The folder Hydra composes ``uwpose <app>`` from: conf/<app>/, its primary config
    and its own groups (conf/shared joins through the primary's ``hydra.searchpath``)."""
    if app not in HYDRA_APPS:
        raise ValueError(f"{app!r} is not a Hydra app of uwpose ({', '.join(HYDRA_APPS)})")
    return config_dir() / app


def shared_groups() -> str:
    """conf/shared's groups and options, one ``group: a, b`` line each, as Hydra's help
    lists an app's own (it leaves out what hydra.searchpath adds); hydra/help, the help
    itself, is no choice."""
    shared = config_dir() / SHARED
    folders = sorted({p.parent for p in shared.rglob("*.yaml")} - {shared / "hydra" / "help"})
    return "\n".join(
        f"{f.relative_to(shared).as_posix()}: {', '.join(sorted(p.stem for p in f.glob('*.yaml')))}"
        for f in folders
    )


RESOLVERS = {
    "uwpose_root": lambda: str(project_root()),
    "uwpose_config_dir": lambda: str(config_dir()),
    "uwpose_shared_groups": shared_groups,
}


def register_resolvers() -> None:
    """OmegaConf resolvers used in conf/: ${uwpose_root:} is the project root,
    ${uwpose_config_dir:} the config directory in use (config_dir()), and
    ${uwpose_shared_groups:} lists conf/shared's groups for the apps' --help."""
    from omegaconf import OmegaConf  # training dependency: this module is a runtime one

    for name, resolver in RESOLVERS.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, resolver)


def settings_with_overrides(path: Path, overrides: Sequence[str], what: str) -> dict[str, Any]:
    """The plain YAML file ``path`` with ``--set KEY=VALUE`` overrides, resolved; a key
    the file does not hold is an error naming ``what`` settings and the file."""
    from omegaconf import OmegaConf  # training dependency: this module is a runtime one
    from omegaconf.errors import OmegaConfBaseException

    cfg = OmegaConf.load(path)
    OmegaConf.set_struct(cfg, True)
    bad = [o for o in overrides if "=" not in o]
    if bad:
        raise ConfigError(f"--set: expected KEY=VALUE, got {bad}")
    try:
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides)))
    except OmegaConfBaseException as exc:
        raise ConfigError(
            f"--set: unknown or invalid {what} setting {getattr(exc, 'full_key', '')!r}; "
            f"see {path} for the known keys"
        ) from None
    return OmegaConf.to_container(cfg, resolve=True)
