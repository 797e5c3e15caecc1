"""Training checkpoints: loading one safely, and its normalisation record (a contract module).

A checkpoint carries, under ``hparams["normalisation"]``, what preprocessing and
de-normalisation need (docs/architecture.md, "Checkpoints are self-describing"). Its
field names are spelled here once; the statistics keep the names they have in the
normalised directory's stats.json (uwpose.normalised), which ``check_normalisation``
compares field by field. ``load_model`` reads a checkpoint with ``weights_only``
safety and rebuilds its network (uwpose.models.PoseNetwork, no Lightning). Evaluation,
export and inference (``uwpose.load``, ``uwpose predict``) share this module; none of
them imports another stage for it.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.errors import CheckpointError, InputNotFoundError

# The normalisation record's fields.
POSITION_MIN = "position_min"  # (3,) training split, metres (stats.json)
POSITION_MAX = "position_max"  # (3,) training split, metres (stats.json)
IMAGE_MEAN = "image_mean"  # (3,) RGB, pixel / 255, training split (stats.json)
IMAGE_STD = "image_std"  # (3,) RGB, pixel / 255, training split (stats.json)
CROP = "crop"  # centre crop of the network input, pixels
IMAGE_SIZE = "image_size"  # the normalised size S (stats.json)
DATASET = "dataset"  # the dataset's name
SOURCE_FINGERPRINT = "source_fingerprint"  # the dataset fingerprint (stats.json)
NORMALISATION_FIELDS = (
    POSITION_MIN,
    POSITION_MAX,
    IMAGE_MEAN,
    IMAGE_STD,
    CROP,
    IMAGE_SIZE,
    DATASET,
    SOURCE_FINGERPRINT,
)
# Checkpoint normalisation fields that must equal the normalised directory's stats.json.
EXACT_FIELDS = (SOURCE_FINGERPRINT, IMAGE_SIZE)
CLOSE_FIELDS = (POSITION_MIN, POSITION_MAX, IMAGE_MEAN, IMAGE_STD)


def normalisation_record(stats: dict[str, Any], crop: int, dataset: str) -> dict[str, Any]:
    """The record a checkpoint saves, from a normalised directory's stats.json."""
    return {
        POSITION_MIN: list(stats[POSITION_MIN]),
        POSITION_MAX: list(stats[POSITION_MAX]),
        IMAGE_MEAN: list(stats[IMAGE_MEAN]),
        IMAGE_STD: list(stats[IMAGE_STD]),
        CROP: crop,
        IMAGE_SIZE: int(stats[IMAGE_SIZE]),
        DATASET: dataset,
        SOURCE_FINGERPRINT: stats.get(SOURCE_FINGERPRINT),
    }


def missing_fields(normalisation: dict[str, Any]) -> list[str]:
    """The record's fields that ``normalisation`` lacks, in their order."""
    return [k for k in NORMALISATION_FIELDS if k not in normalisation]


def check_normalisation(norm: dict[str, Any], stats: dict[str, Any], where: str, stats_path: Path):
    """Raise CheckpointError unless the checkpoint was trained on these statistics."""
    for key in EXACT_FIELDS + CLOSE_FIELDS:
        if key not in norm:
            raise CheckpointError(f"{where}: hparams.normalisation has no field {key!r}")
    for key in EXACT_FIELDS:
        if norm[key] != stats.get(key):
            raise CheckpointError(
                f"{where}: normalisation.{key} is {norm[key]!r} but {stats_path} has "
                f"{stats.get(key)!r}; evaluate the checkpoint on the data it was trained on "
                "(retrain after re-normalising)"
            )
    for key in CLOSE_FIELDS:
        if not np.allclose(norm[key], stats[key], rtol=0.0, atol=1e-9):
            raise CheckpointError(
                f"{where}: normalisation.{key} {norm[key]} differs from {stats_path} "
                f"{stats[key]}; de-normalised positions would be wrong"
            )


def _numpy_safe_globals() -> list:
    core = np._core if hasattr(np, "_core") else np.core  # numpy 2 renamed core to _core
    dtypes = [getattr(np.dtypes, name) for name in np.dtypes.__all__]
    return [core.multiarray._reconstruct, np.ndarray, np.dtype, *dtypes]


def _foreign(data: Any) -> str | None:
    """What a loaded file holds instead of a checkpoint `uwpose train` wrote; None if one."""
    import torch

    if not isinstance(data, dict):
        return f"holds a {type(data).__name__}, not a Lightning checkpoint"
    if "state_dict" not in data:
        tensors = [k for k, v in data.items() if isinstance(v, torch.Tensor)]
        if tensors:
            return (
                f"a plain state dict ({len(tensors)} tensors, e.g. {tensors[0]!r}), not a "
                "Lightning checkpoint"
            )
        return f"a mapping of {sorted(map(str, data))[:5]}, not a Lightning checkpoint"
    missing = [k for k in ("hyper_parameters", "pytorch-lightning_version") if k not in data]
    if missing:
        return f"a checkpoint without {' and '.join(missing)}"
    for key in ("state_dict", "hyper_parameters"):
        if not isinstance(data[key], dict):
            return f"a checkpoint whose {key} is a {type(data[key]).__name__}, not a mapping"
    return None


def _reason(exc: Exception) -> str:
    """The line of a loading error that says what is wrong, at most 300 characters."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()] or [type(exc).__name__]
    return next((ln for ln in lines if "Unsupported global" in ln), lines[0])[:300]


# The training module's own parameters, which the network does not hold (the learned
# loss weights of loss=learned): a checkpoint's state_dict keys that start with these.
TRAINING_ONLY_PREFIXES = ("criterion.",)


def load_model(checkpoint: Path, device):
    """An eval-mode ``uwpose.models.PoseNetwork`` on ``device`` from a checkpoint that
    `uwpose train` wrote: the network rebuilt from its hyper-parameters, its weights
    loaded, with no Lightning import."""
    import torch

    from uwpose.models.network import PoseNetwork

    if not checkpoint.is_file():
        raise InputNotFoundError(f"checkpoint {checkpoint}: file not found")
    try:
        # weights_only loading (torch's default): a checkpoint is data, never code to run.
        # numpy arrays (e.g. an RNG state saved for resuming) are data too: allow them.
        with torch.serialization.safe_globals(_numpy_safe_globals()):
            data = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError) as exc:
        raise CheckpointError(f"checkpoint {checkpoint}: cannot load it ({_reason(exc)})") from None
    if foreign := _foreign(data):
        raise CheckpointError(
            f"checkpoint {checkpoint}: {foreign}; expected a checkpoint written by "
            "`uwpose train` (best.ckpt: keys state_dict, hyper_parameters, "
            "pytorch-lightning_version)"
        )
    try:
        model = PoseNetwork(data["hyper_parameters"])
    except CheckpointError as exc:  # a record field missing: name the file
        raise CheckpointError(f"checkpoint {checkpoint}: {exc}") from None
    weights = {
        k: v for k, v in data["state_dict"].items() if not k.startswith(TRAINING_ONLY_PREFIXES)
    }
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {checkpoint}: cannot load it ({_reason(exc)})") from None
    state = data.get("uwpose", {})
    model.best_val = dict(state.get("best_val", {}))
    model.run_identity = dict(state.get("run") or {})
    model.checkpoint_epoch = data.get("epoch")
    return model.to(device).eval()
