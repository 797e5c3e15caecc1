"""Training throughput per preset: the real Trainer + DataModule against a bare loop.

For each preset this prints images per second of
  - ``trainer``: ``uwpose.train.prepare`` + Lightning ``fit`` on a normalised
    directory (the real data path, callbacks, logging to a scratch SQLite MLflow);
  - ``bare``: forward, loss, backward and optimiser step of the same model, batch and
    precision on batches already in memory (the ceiling the loop can approach);
  - ``bare fp32``: the same loop without bf16 autocast,
all measured in the same process after warm-up steps, so the ratios hold on a noisy
shared machine. Reference figures: shared/notes/machine.md.

    .venv/bin/python benchmarks/bench_train.py --crop 64 --steps 30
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


class StepTimer:
    """Lightning callback: wall time of the training steps after ``warmup`` steps."""

    def __init__(self, warmup: int):
        import lightning.pytorch as pl

        outer = self

        class _Callback(pl.Callback):
            def on_train_batch_start(self, trainer, module, batch, batch_idx):
                if trainer.global_step == outer.warmup:
                    outer.start = time.perf_counter()
                    outer.images = 0

            def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
                outer.images += len(batch["image"])
                outer.end = time.perf_counter()

        self.warmup = warmup
        self.start = self.end = 0.0
        self.images = 0
        self.callback = _Callback()

    @property
    def rate(self) -> float:
        return self.images / max(self.end - self.start, 1e-9)


def trainer_rate(
    preset: str,
    data: Path,
    crop: int,
    batch: int,
    steps: int,
    warmup: int,
    scratch: Path,
    extra: list[str],
) -> float:
    from hydra import compose, initialize_config_dir

    from uwpose.config import config_dir, register_resolvers
    from uwpose.train import prepare

    register_resolvers()
    overrides = [
        "experiment=demo",
        f"model={preset}",
        f"data.root={data}",
        f"data.crop={crop}",
        f"data.batch_size={batch}",
        f"run_dir={scratch / preset}",
        f"logger.tracking_uri=sqlite:///{scratch / 'mlflow.db'}",
        "logger.log_checkpoint=false",
        f"+trainer.max_steps={warmup + steps}",
        "+trainer.limit_val_batches=0",
        "+trainer.enable_progress_bar=false",
        "callbacks.progress_bar=null",
        *extra,
    ]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    prep = prepare(cfg)
    timer = StepTimer(warmup)
    prep.trainer.callbacks.append(timer.callback)
    prep.trainer.fit(prep.model, datamodule=prep.datamodule)
    return timer.rate


def bare_rate(
    preset: str, data: Path, crop: int, batch: int, steps: int, warmup: int, bf16: bool
) -> float:
    from hydra import compose, initialize_config_dir

    from uwpose.config import config_dir, register_resolvers
    from uwpose.data import PoseDataModule
    from uwpose.models import PoseRegressor

    register_resolvers()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["experiment=demo", f"model={preset}", "run_dir=unused"])
    from omegaconf import OmegaConf

    dm = PoseDataModule(data, crop=crop, batch_size=batch)
    model = PoseRegressor(
        model=OmegaConf.to_container(cfg.model, resolve=True),
        normalisation=dm.normalisation(),
        loss=OmegaConf.to_container(cfg.loss, resolve=True),
    ).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    batches = [
        b for _, b in zip(range(4), dm.split_dataloader("train", shuffle=True), strict=False)
    ]
    autocast = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
    start = 0.0
    for step in range(warmup + steps):
        if step == warmup:
            start = time.perf_counter()
        b = batches[step % len(batches)]
        with autocast:
            loss = model._loss(model._outputs(b["image"], with_aux=True), b)["loss"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return steps * batch / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", type=Path, help="normalised directory (default: random images)")
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    parser.add_argument("--crop", type=int, default=64)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, default=20, help="timed steps per measurement")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--no-fp32", action="store_true", help="skip the fp32 bare loop")
    parser.add_argument(
        "--override", nargs="*", default=[], help="extra Hydra overrides for the trainer run"
    )
    args = parser.parse_args()
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory(prefix="uwpose-bench-") as tmp:
        scratch = Path(tmp)
        data = args.data or make_normalised(scratch / "data", size=args.crop + 8, frames=256)
        print(
            f"threads {torch.get_num_threads()}, crop {args.crop}, batch {args.batch}, "
            f"{args.steps} timed steps after {args.warmup} warm-up, data {data}"
        )
        columns = ("trainer", "bare", "ratio", "bare fp32", "bf16/fp32")
        print(f"{'preset':22s} " + " ".join(f"{c:>10s}" for c in columns) + "   (images/s)")
        for preset in args.presets:
            common = (preset, data, args.crop, args.batch, args.steps, args.warmup)
            real = trainer_rate(*common, scratch, args.override)
            bare = bare_rate(*common, bf16=True)
            fp32 = float("nan") if args.no_fp32 else bare_rate(*common, bf16=False)
            row = (real, bare, real / bare, fp32, bare / fp32)
            print(f"{preset:22s} " + " ".join(f"{v:10.2f}" for v in row), flush=True)


if __name__ == "__main__":
    main()
