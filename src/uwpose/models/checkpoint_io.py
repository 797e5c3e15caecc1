"""``AtomicCheckpointIO``: Lightning checkpoints written in one pass, atomically.

Lightning's default ``TorchCheckpointIO`` serialises the whole checkpoint into memory,
copies that buffer and writes it through a temporary file in the system temp
directory (a second full copy when that is another file system). ``last.ckpt`` holds
the optimiser state, three times the weights (150 MB for posenet_googlenet, 330 MB
for posenet_resnet50); written after every short demo epoch (8 to 20 steps) it was
the largest cost of the training loop outside forward and backward (now it is written
at most once a minute: ``uwpose.models.callbacks.LastCheckpoint``).
This plugin has ``torch.save`` stream into a temporary sibling of the target that
replaces it only once complete (``uwpose.atomic``), at about half the CPU time, and
an interrupted save still leaves the previous checkpoint. Before writing, the file
system must have room for the checkpoint's tensors (``uwpose.atomic.require_space``), so
a full disk stops training with the checkpoint's path and the sizes, not a traceback
from the middle of ``torch.save``. Loading is unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from lightning.fabric.utilities.types import _PATH
from lightning.pytorch.plugins.io import TorchCheckpointIO

from uwpose.atomic import atomic_file, require_space


class AtomicCheckpointIO(TorchCheckpointIO):
    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: _PATH, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None or "://" in str(path):
            # Remote stores (s3://...) keep Lightning's fsspec path.
            super().save_checkpoint(checkpoint, path, storage_options)
            return
        require_space(path, tensor_bytes(checkpoint))
        with atomic_file(path, "wb") as handle:
            torch.save(checkpoint, handle)


def tensor_bytes(value: Any) -> int:
    """Bytes of the tensors in a checkpoint (weights, optimiser moments): about its size."""
    if isinstance(value, torch.Tensor):
        return value.nelement() * value.element_size()
    if isinstance(value, Mapping):
        return sum(tensor_bytes(item) for item in value.values())
    if isinstance(value, (list, tuple)):
        return sum(tensor_bytes(item) for item in value)
    return 0
