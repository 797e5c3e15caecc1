"""Training throughput per preset: the real Trainer + DataModule against a bare loop.

For each preset this prints images per second of
  - ``trainer``: ``uwpose.train.prepare`` + Lightning ``fit`` on a normalised
    directory (the real data path, callbacks, checkpoints, logging to a scratch SQLite
    MLflow). Timed from the start of the first step after warm-up to the end of the
    last timed step, so the per-epoch work between them counts (epoch metrics,
    learning-rate monitor; last.ckpt only where ``min_interval_s`` of
    conf/callbacks/default.yaml has passed, which the timed steps do not reach: pass
    ``--override callbacks.last_checkpoint.min_interval_s=0`` to write it every
    epoch): at 256 random frames and batch 32 an epoch is 8 steps (tank1 at the demo
    settings: about 20). Validation is switched off (``limit_val_batches=0``) and so
    is the progress bar (it writes to stdout, once every 10 steps);
  - ``bare``: forward, loss, backward, gradient clipping and optimiser step of the same
    model, batch and precision, with the optimiser the config builds
    (``PoseRegressor.build_optimizer``: groups, ``fused``) and the trainer's
    ``gradient_clip_val``, on batches already in memory (the ceiling the loop can
    approach; its learning-rate schedule step, under 0.1 ms, is left out);
  - ``bare fp32``: the same loop without bf16 autocast,
all measured in the same process after warm-up steps, back to back, in ``--repeats``
rounds (default 3) of which each column prints the median, so the ratios hold on a
noisy shared machine (its speed drifts by 20-30 % within a minute). ``ratio``
compares wall time, ``cpu ratio`` process CPU time (work done, background threads
included): on a loaded 2-core machine run ``--threads 1``, where two torch threads
would spin-wait on each other and the CPU-time ratio hardly moves with the load.
bf16 against fp32 depends on the processor: about 2x with AMX tiles
(shared/notes/machine.md), 1.7-1.9x at 224 px and 1.2-1.6x at the demo's 56 px with
AVX-512-BF16 alone (AMD Zen 4). The paper's resolution: ``--crop 224 --batch 16``.

    .venv/bin/python benchmarks/bench_train.py --steps 24
    .venv/bin/python benchmarks/bench_train.py --data data/normalised/tank1 \
        --presets posenet_googlenet
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
PRESETS = ("posenet_googlenet", "posenet_resnet50", "poselstm_resnet50", "poselstm_googlenet")


def make_normalised(root: Path, size: int, frames: int) -> Path:
    """A normalised directory of random images through the real writers."""
    from uwpose.dataset import Manifest, base_metadata, write_dataset
    from uwpose.geometry import canonical_quat
    from uwpose.normalise import normalise_dataset

    rng = np.random.default_rng(0)
    counts = {"train": frames, "val": max(frames // 8, 4)}
    ids, images, splits = [], [], []
    for split, n in counts.items():
        for i in range(n):
            rel = f"images/left/{split}/{i:05d}.png"
            (root / "ds" / rel).parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / "ds" / rel), rng.integers(0, 256, (size, size, 3), np.uint8))
            ids.append(f"{split}_{i}")
            images.append(rel)
            splits.append(split)
    n = len(ids)
    manifest = Manifest(
        ids=np.array(ids, dtype=object),
        timestamps=np.arange(n) * 0.1,
        cameras=np.full(n, "left", dtype=object),
        images=np.array(images, dtype=object),
        positions=rng.uniform(-0.3, 0.3, (n, 3)),
        quaternions=canonical_quat(rng.normal(size=(n, 4))),
        splits=np.array(splits, dtype=object),
        sequences=np.array(splits, dtype=object),
    )
    write_dataset(root / "ds", manifest, base_metadata("bench", provenance={"source": "bench"}))
    return normalise_dataset(root / "ds", root / "normalised", size=size).root


class Clock:
    """Wall and process CPU time between ``start`` and the last ``stop``. With one torch
    thread the CPU-time rate hardly moves when other processes load the machine."""

    def __init__(self) -> None:
        self.wall = self.cpu = (0.0, 0.0)

    def start(self) -> None:
        self.wall = (time.perf_counter(), 0.0)
        self.cpu = (time.process_time(), 0.0)

    def stop(self) -> None:
        self.wall = (self.wall[0], time.perf_counter())
        self.cpu = (self.cpu[0], time.process_time())

    def rates(self, images: int) -> tuple[float, float]:
        """Images per second of wall time and per second of CPU time."""
        return tuple(images / max(end - begin, 1e-9) for begin, end in (self.wall, self.cpu))


class StepTimer:
    """Lightning callback: the clock over the training steps after ``warmup`` steps."""

    def __init__(self, warmup: int):
        import lightning.pytorch as pl

        outer = self

        class _Callback(pl.Callback):
            def on_train_batch_start(self, trainer, module, batch, batch_idx):
                if trainer.global_step == outer.warmup:
                    outer.clock.start()
                    outer.images = 0

            def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
                outer.images += len(batch["image"])
                outer.clock.stop()

        self.warmup = warmup
        self.clock = Clock()
        self.images = 0
        self.callback = _Callback()

    @property
    def rates(self) -> tuple[float, float]:
        return self.clock.rates(self.images)


def compose_cfg(
    preset: str, data: Path, args: argparse.Namespace, scratch: Path, extra: list[str]
) -> DictConfig:
    """The train app's config for one preset; the bare loop reads model, optimiser and
    clipping from the same config."""
    from hydra import compose, initialize_config_dir

    from uwpose.config import config_dir, register_resolvers

    register_resolvers()
    overrides = [
        "experiment=demo",
        f"model={preset}",
        f"data.root={data}",
        f"data.crop={args.crop}",
        f"data.batch_size={args.batch}",
        f"run_dir={scratch / preset}",
        f"logger.tracking_uri=sqlite:///{scratch / 'mlflow.db'}",
        "logger.log_checkpoint=false",
        f"+trainer.max_steps={args.warmup + args.steps}",
        "+trainer.limit_val_batches=0",
        "+trainer.enable_progress_bar=false",
        "callbacks.progress_bar=null",
        *extra,
    ]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose("train", overrides=overrides)


def trainer_rates(cfg: DictConfig, warmup: int) -> tuple[float, float]:
    from uwpose.train import prepare

    prep = prepare(cfg)
    timer = StepTimer(warmup)
    prep.trainer.callbacks.append(timer.callback)
    prep.trainer.fit(prep.model, datamodule=prep.datamodule)
    return timer.rates


def bare_rates(cfg: DictConfig, steps: int, warmup: int, bf16: bool) -> tuple[float, float]:
    from uwpose.data import PoseDataModule
    from uwpose.models import PoseRegressor

    def plain(node):
        return OmegaConf.to_container(node, resolve=True)

    dm = PoseDataModule(cfg.data.root, crop=cfg.data.crop, batch_size=cfg.data.batch_size)
    model = PoseRegressor(
        model=plain(cfg.model),
        normalisation=dm.normalisation(),
        loss=plain(cfg.loss),
        optimizer=plain(cfg.optimizer),
    ).train()
    optimizer = model.build_optimizer()
    clip = float(cfg.trainer.get("gradient_clip_val") or 0.0)
    batches = [
        b for _, b in zip(range(4), dm.split_dataloader("train", shuffle=True), strict=False)
    ]
    autocast = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
    clock = Clock()
    for step in range(warmup + steps):
        if step == warmup:
            clock.start()
        b = batches[step % len(batches)]
        with autocast:
            loss = model._loss(model._outputs(b["image"], with_aux=True), b)["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        optimizer.step()
    clock.stop()
    return clock.rates(steps * len(batches[0]["image"]))


def measure(cfg: DictConfig, args: argparse.Namespace) -> tuple[float, ...]:
    """One round: trainer, bare bf16 and bare fp32 back to back, and their ratios."""
    real, real_cpu = trainer_rates(cfg, args.warmup)
    bare, bare_cpu = bare_rates(cfg, args.steps, args.warmup, bf16=True)
    fp32 = float("nan")
    if not args.no_fp32:
        fp32 = bare_rates(cfg, args.steps, args.warmup, bf16=False)[0]
    return real, bare, real / bare, real_cpu / bare_cpu, fp32, bare / fp32


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", type=Path, help="normalised directory (default: random images)")
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    train = OmegaConf.load(PARAMS).train  # the DVC pipeline's training settings
    parser.add_argument(
        "--crop", type=int, default=train.crop, help="%(default)s: params.yaml train.crop"
    )
    parser.add_argument(
        "--batch",
        type=int,
        default=train.batch_size,
        help="%(default)s: params.yaml train.batch_size",
    )
    parser.add_argument("--steps", type=int, default=20, help="timed steps per measurement")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument(
        "--repeats", type=int, default=3, help="rounds per preset; the median is printed"
    )
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    parser.add_argument("--no-fp32", action="store_true", help="skip the fp32 bare loop")
    parser.add_argument(
        "--override", nargs="*", default=[], help="extra Hydra overrides for the trainer run"
    )
    args = parser.parse_args()
    torch.manual_seed(0)
    extra = list(args.override)
    if args.threads:
        torch.set_num_threads(args.threads)
        extra.append(f"threads={args.threads}")
    with tempfile.TemporaryDirectory(prefix="uwpose-bench-") as tmp:
        scratch = Path(tmp)
        data = args.data or make_normalised(scratch / "data", size=args.crop + 8, frames=256)
        print(
            f"threads {torch.get_num_threads()}, crop {args.crop}, batch {args.batch}, "
            f"{args.steps} timed steps after {args.warmup} warm-up, data {data}"
        )
        columns = ("trainer", "bare", "ratio", "cpu ratio", "bare fp32", "bf16/fp32")
        print(f"{'preset':22s} " + " ".join(f"{c:>10s}" for c in columns) + "   (images/s)")
        for preset in args.presets:
            cfg = compose_cfg(preset, data, args, scratch, extra)
            row = np.median([measure(cfg, args) for _ in range(args.repeats)], axis=0)
            print(f"{preset:22s} " + " ".join(f"{v:10.2f}" for v in row), flush=True)


if __name__ == "__main__":
    main()
