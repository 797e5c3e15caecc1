"""The run directory contract: which files a training run owns, and whose they are.

A run directory (``run_dir`` of ``uwpose train``) belongs to one run: ``best.ckpt``,
``last.ckpt`` and ``train_summary.json`` (docs/architecture.md, "Run directory and
resume"). Every checkpoint of a run records the run's identity: its seed, the dataset
fingerprint and image size of the normalised data, and the resolved configuration less
the keys listed in ``resume_ignore`` (conf/train/train.yaml), with a hash of it. ``train``
compares the identity of a checkpoint it resumes with its own, ``evaluate`` the
checkpoint's with its training summary, so files of two runs never mix unnoticed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from uwpose.errors import CheckpointError, ConfigError

BEST_NAME = "best.ckpt"
LAST_NAME = "last.ckpt"
SUMMARY_NAME = "train_summary.json"
RUN_FILES = (BEST_NAME, LAST_NAME, SUMMARY_NAME)
# Identity fields checked one by one before the configuration, in this order.
IDENTITY_FIELDS = ("seed", "dataset_fingerprint", "image_size")


def run_files(run_dir: Path) -> list[str]:
    """The run files already in ``run_dir`` (none when it does not exist)."""
    return [name for name in RUN_FILES if (run_dir / name).exists()]


def check_fresh(run_dir: Path) -> None:
    """A fresh run (no ``resume``) needs a run directory without another run's files."""
    found = run_files(run_dir)
    if found:
        raise ConfigError(
            f"run_dir {run_dir}: holds a previous run ({', '.join(found)}); pass resume=auto "
            "to continue it, or choose another run_dir (or delete this one)"
        )


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted keys; lists and scalars are values."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def _ignored(key: str, ignore: Iterable[str]) -> bool:
    return any(key == name or key.startswith(f"{name}.") for name in ignore)


def config_digest(config: Mapping[str, Any]) -> str:
    text = json.dumps(config, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_identity(
    resolved: Mapping[str, Any], ignore: Iterable[str], stats: Mapping[str, Any]
) -> dict[str, Any]:
    """What makes two trainings the same run: seed, data and the checked configuration.

    ``resolved``: the resolved train config as plain containers; ``stats``: the
    normalised directory's stats.json.
    """
    ignore = list(ignore)
    config = {k: v for k, v in flatten(resolved).items() if not _ignored(k, ignore)}
    return {
        "seed": resolved.get("seed"),
        "dataset_fingerprint": stats.get("source_fingerprint"),
        "image_size": stats.get("image_size"),
        "config_sha256": config_digest(config),
        "config": config,
    }


_UNSET = object()  # a key one configuration has and the other has not


def _shown(value: Any) -> str:
    return "(unset)" if value is _UNSET else json.dumps(value, default=str)


def identity_mismatch(saved: Mapping[str, Any], current: Mapping[str, Any]) -> str | None:
    """The first difference between two run identities, as a sentence; None if the same."""
    for field in IDENTITY_FIELDS:
        if saved.get(field) != current.get(field):
            what = field.replace("_", " ")
            return (
                f"was trained with {what} {saved.get(field)}, this run has {what} "
                f"{current.get(field)}"
            )
    old, new = saved.get("config") or {}, current.get("config") or {}
    differing = [k for k in sorted(set(old) | set(new)) if old.get(k, _UNSET) != new.get(k, _UNSET)]
    if not differing:
        return None
    key = differing[0]
    more = f" (and {len(differing) - 1} more keys differ)" if len(differing) > 1 else ""
    return (
        f"was trained with {key}={_shown(old.get(key, _UNSET))}, this run has "
        f"{key}={_shown(new.get(key, _UNSET))}{more}"
    )


def read_checkpoint(path: Path) -> dict[str, Any]:
    """A training checkpoint's top-level content, tensors memory-mapped (cheap to open)."""
    import pickle

    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=False, mmap=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError) as exc:
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise CheckpointError(
            f"{path}: cannot read the checkpoint ({reason}); a kill while it was written "
            "can leave it truncated: delete it to start afresh"
        ) from None


def checkpoint_identity(checkpoint: Mapping[str, Any]) -> dict[str, Any] | None:
    return (checkpoint.get("uwpose") or {}).get("run")


def check_resume(path: Path, current: Mapping[str, Any]) -> None:
    """Refuse to resume ``path`` unless it is a checkpoint of the run described by ``current``."""
    saved = checkpoint_identity(read_checkpoint(path))
    if not saved:
        raise CheckpointError(
            f"resume: {path} records no seed, dataset or configuration (written by an older "
            "uwpose), so it cannot be checked against this run; resume it with the release "
            "that wrote it, or start afresh in another run_dir"
        )
    problem = identity_mismatch(saved, current)
    if problem:
        raise CheckpointError(
            f"resume: {path} {problem}; resume with the settings it was trained with, or "
            "start afresh in another run_dir"
        )


def summary_mismatch(
    summary: Mapping[str, Any], epoch: int | None, fingerprint: Any, identity: Mapping | None
) -> str | None:
    """Why a train summary does not describe a checkpoint saved at ``epoch``; None if it does.

    ``fingerprint``: the dataset fingerprint in the checkpoint's normalisation;
    ``identity``: its run identity (None in checkpoints of older releases).
    """
    if summary.get("best_epoch") != epoch:
        return (
            f"best_epoch is {summary.get('best_epoch')} but the checkpoint was saved at epoch "
            f"{epoch}: they come from different runs"
        )
    if summary.get("dataset_fingerprint") != fingerprint:
        return (
            f"dataset_fingerprint is {summary.get('dataset_fingerprint')} but the checkpoint "
            f"was trained on {fingerprint}"
        )
    digest = (identity or {}).get("config_sha256")
    if digest and summary.get("config_sha256") and summary["config_sha256"] != digest:
        return (
            f"config_sha256 is {summary['config_sha256']} but the checkpoint was trained "
            f"with configuration {digest}"
        )
    return None
