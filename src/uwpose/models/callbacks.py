"""``LastCheckpoint``: the resume checkpoint, written at most once per interval.

``last.ckpt`` holds the full training state (weights, optimiser moments, loop and RNG
state: 150 MB for posenet_googlenet, 330 MB for posenet_resnet50). Written after every
epoch, as Lightning's ``ModelCheckpoint`` does, it cost 0.2 s per 8-20 step demo epoch
(posenet_googlenet at 56 px: about 15 % of the training time). This callback writes it
at the end of an epoch only once ``min_interval_s`` of training have passed since the
last write, and always at the end of the last epoch. Checkpoints stay end-of-epoch,
so a resumed run replays the same batches and ends with the same weights as an
uninterrupted one; a run killed without warning loses at most ``min_interval_s`` plus
one epoch of work. ``min_interval_s: 0`` writes after every epoch.

It overrides ``ModelCheckpoint._save_topk_checkpoint``, private but the one call every
end-of-epoch save passes through (Lightning 2.4-2.6); tests/test_train.py checks the
behaviour, so a Lightning release that moves it fails there.
"""

from __future__ import annotations

import time
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.callbacks import ModelCheckpoint
from torch import Tensor

from uwpose.errors import ConfigError


class LastCheckpoint(ModelCheckpoint):
    def __init__(self, *, min_interval_s: float = 60.0, **kwargs: Any):
        if kwargs.get("monitor") is not None:
            raise ConfigError(
                "callbacks.last_checkpoint.monitor: expected null (the latest epoch), "
                f"got {kwargs['monitor']!r}"
            )
        if not min_interval_s >= 0:
            raise ConfigError(
                "callbacks.last_checkpoint.min_interval_s: expected seconds >= 0, "
                f"got {min_interval_s!r}"
            )
        super().__init__(**kwargs)
        self.min_interval_s = float(min_interval_s)
        self._written_at = time.monotonic()

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._written_at = time.monotonic()  # a resumed run counts from its restart

    def _save_topk_checkpoint(
        self, trainer: pl.Trainer, monitor_candidates: dict[str, Tensor]
    ) -> None:
        due = time.monotonic() - self._written_at >= self.min_interval_s
        # Saving is collective under DDP (barriers): every rank follows rank 0's clock,
        # as ModelCheckpoint's train_time_interval does.
        due = trainer.strategy.broadcast(due)
        if due or _last_epoch(trainer):
            self._write(trainer, monitor_candidates)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        # A stop _last_epoch cannot foresee (max_time, a callback's should_stop in
        # on_train_epoch_end) still leaves the final state, one epoch count later.
        if not self._should_skip_saving_checkpoint(trainer):
            self._write(trainer, self._monitor_candidates(trainer))

    def _write(self, trainer: pl.Trainer, monitor_candidates: dict[str, Tensor]) -> None:
        super()._save_topk_checkpoint(trainer, monitor_candidates)
        self._written_at = time.monotonic()


def _last_epoch(trainer: pl.Trainer) -> bool:
    """At an epoch's end (validation end, or train epoch end without validation):
    training stops after this epoch. EarlyStopping runs before (Lightning orders
    checkpoint callbacks last), so its ``should_stop`` is already set."""
    max_epochs, max_steps = trainer.max_epochs, trainer.max_steps
    return (
        trainer.should_stop
        or (max_epochs is not None and max_epochs >= 0 and trainer.current_epoch + 1 >= max_epochs)
        or (max_steps >= 0 and trainer.global_step >= max_steps)
    )
