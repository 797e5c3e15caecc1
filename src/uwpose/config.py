"""Where the project lives: the project root and the Hydra config directory.

Nothing here depends on the current working directory: the root is the folder that
holds ``conf/`` beside ``src/`` (an editable install of this repository), unless
UWPOSE_ROOT or UWPOSE_CONFIG_DIR say otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import OmegaConf

_PACKAGE_ROOT = Path(__file__).resolve().parents[2]


def project_root() -> Path:
    return Path(os.environ.get("UWPOSE_ROOT", _PACKAGE_ROOT)).resolve()


def config_dir() -> Path:
    directory = Path(os.environ.get("UWPOSE_CONFIG_DIR", project_root() / "conf")).resolve()
    if not (directory / "train.yaml").is_file():
        raise FileNotFoundError(
            f"Hydra config directory {directory} has no train.yaml; set UWPOSE_CONFIG_DIR "
            "to the project's conf/ folder (uwpose is meant to be installed with pip -e .)"
        )
    return directory


def register_resolvers() -> None:
    """OmegaConf resolvers used in conf/: ${uwpose_root:} is the project root."""
    if not OmegaConf.has_resolver("uwpose_root"):
        OmegaConf.register_new_resolver("uwpose_root", lambda: str(project_root()))
