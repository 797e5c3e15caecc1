"""The ingest configuration: conf/ingest/default.yaml, merged with the user's YAML.

Order, later wins: the defaults, then ``--config FILE`` (or, without it, the
recording's own ``ingest.yaml``), then ``KEY=VALUE`` overrides. The defaults are
a struct config, so a misspelt key is an error naming it instead of being ignored.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from uwpose.config import config_dir
from uwpose.errors import ConfigError

RECORDING_CONFIG = "ingest.yaml"


def default_config_path() -> Path:
    return config_dir() / "ingest" / "default.yaml"


def _load_yaml(path: Path) -> DictConfig:
    try:
        loaded = OmegaConf.load(path)
    except FileNotFoundError:
        raise ConfigError(f"{path}: ingest config file not found") from None
    except (OmegaConfBaseException, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: not a valid YAML ingest config ({exc})") from None
    if not isinstance(loaded, DictConfig):
        raise ConfigError(f"{path}: expected a mapping of ingest settings at the top level")
    return loaded


def _merge(base: DictConfig, other: Any, origin: str) -> DictConfig:
    try:
        return OmegaConf.merge(base, other)  # type: ignore[return-value]
    except OmegaConfBaseException as exc:
        key = getattr(exc, "full_key", "") or ""
        raise ConfigError(
            f"{origin}: invalid ingest setting {key!r}: {str(exc).splitlines()[0]}; "
            f"see {default_config_path()} for the known keys"
        ) from None


def load_config(
    source: Path,
    config: str | Path | Mapping[str, Any] | None = None,
    overrides: Sequence[str] = (),
) -> DictConfig:
    """The merged configuration for ingesting ``source``."""
    cfg = _load_yaml(default_config_path())
    OmegaConf.set_struct(cfg, True)
    if config is None and (source / RECORDING_CONFIG).is_file():
        config = source / RECORDING_CONFIG
    if isinstance(config, str | Path):
        cfg = _merge(cfg, _load_yaml(Path(config)), str(config))
    elif config is not None:
        cfg = _merge(cfg, OmegaConf.create(dict(config)), "config")
    if overrides:
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise ConfigError(f"ingest overrides: expected KEY=VALUE, got {bad}")
        cfg = _merge(cfg, OmegaConf.from_dotlist(list(overrides)), "command-line override")
    return cfg


def plain(value: Any) -> Any:
    """A config node as plain Python (dict / list / scalar)."""
    if isinstance(value, DictConfig) or OmegaConf.is_list(value):
        return OmegaConf.to_container(value, resolve=True)
    return value


def config_path(source: Path, value: str | None) -> Path | None:
    """A path from the config, relative to the recording when not absolute."""
    if not value:
        return None
    path = Path(value).expanduser()
    base = source if source.is_dir() else source.parent
    return path if path.is_absolute() else base / path
