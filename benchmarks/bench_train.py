"""Training throughput per preset: the real Trainer + DataModule against a bare loop.

For each preset this prints images per second of
  - ``trainer``: ``uwpose.train.prepare`` + Lightning ``fit`` on a normalised
    directory (the real data path, callbacks, checkpoints, logging to a scratch SQLite
    MLflow), from the first step after warm-up to the end of the last step, so the
    per-epoch work between steps counts (epoch metrics, learning-rate monitor;
    last.ckpt only once ``min_interval_s`` of conf/train/callbacks/default.yaml has passed,
    which the timed steps do not reach: pass
    ``--override callbacks.last_checkpoint.min_interval_s=0`` to write it every
    epoch). At 256 random frames and batch 32 an epoch is 8 steps (tank1 at the demo
    settings: about 20). Validation is switched off (``limit_val_batches=0``) and so
    is the progress bar (it writes to stdout, once every 10 steps);
  - ``bare``: forward, loss, backward, gradient clipping and optimiser step of an own
    copy of the model, same batch size and precision, with the optimiser the config
    builds (``PoseRegressor.build_optimizer``: groups, ``fused``) and the trainer's
    ``gradient_clip_val``, on batches already in memory (the ceiling the loop can
    approach; its learning-rate schedule step, under 0.1 ms, is left out);
  - ``bare fp32``: the same loop without bf16 autocast.
  - ``GFLOP/img``: the matrix-product work of one bare step per image (convolutions, linear
    layers and LSTMs, forward and backward; torch's FLOP counter), ``GEMM GF/s`` a 2048^3
    matrix product in the training precision, measured before and after the run, and
    ``% of GEMM`` the bare loop's rate of that work against it: how near the step runs to
    what the processor does on its best-shaped work.
The loops take turns step by step in one process (after each trainer step, one bare
step of each precision, timed apart), so the ratios hold on a shared machine whose
speed drifts by 10-30 % within a minute: run to run they vary by about 0.03, where
timing each loop on its own varied by 0.25. ``--repeats N`` prints the median of N
runs. ``ratio`` compares wall time, ``cpu ratio`` process CPU time (work done,
background threads included). bf16 against fp32 depends on the processor: about 2x
with AMX tiles (Intel Xeon); with AVX-512-BF16 alone (AMD Zen 4)
1.8-2.1x at 224 px and 1.2-1.5x at the demo's 56 px, whose small convolutions leave
more of the step to memory-bound work. The paper's resolution:
``--crop 224 --batch 16``.

    .venv/bin/python benchmarks/bench_train.py
    .venv/bin/python benchmarks/bench_train.py --data data/normalised/tank1 \
        --presets posenet_googlenet
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from uwpose.machine import describe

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


class Stopwatch:
    """Wall and process CPU time summed over the segments between ``resume`` and
    ``pause``. With one torch thread the CPU-time rate hardly moves when other
    processes load the machine."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0
        self._since: tuple[float, float] | None = None

    @property
    def running(self) -> bool:
        return self._since is not None

    def resume(self) -> None:
        self._since = (time.perf_counter(), time.process_time())

    def pause(self) -> None:
        wall, cpu = self._since
        self.wall += time.perf_counter() - wall
        self.cpu += time.process_time() - cpu
        self._since = None

    def rates(self, images: int) -> tuple[float, float]:
        """Images per second of wall time and per second of CPU time."""
        return images / max(self.wall, 1e-9), images / max(self.cpu, 1e-9)


class BareLoop:
    """Forward, loss, backward, clipping and optimiser step of an own copy of the
    model, on four batches of the training split already in memory."""

    def __init__(self, cfg: DictConfig):
        from uwpose.data import PoseDataModule
        from uwpose.models import PoseRegressor

        def plain(node):
            return OmegaConf.to_container(node, resolve=True)

        dm = PoseDataModule(cfg.data.root, crop=cfg.data.crop, batch_size=cfg.data.batch_size)
        self.model = PoseRegressor(
            model=plain(cfg.model),
            normalisation=dm.normalisation(),
            loss=plain(cfg.loss),
            optimizer=plain(cfg.optimizer),
        ).train()
        self.optimizer = self.model.build_optimizer()
        self.clip = float(cfg.trainer.get("gradient_clip_val") or 0.0)
        loader = dm.split_dataloader("train", shuffle=True)
        self.batches = [b for _, b in zip(range(4), loader, strict=False)]
        self.steps = 0

    def step(self, bf16: bool) -> None:
        """One step, on the next of the four batches."""
        batch = self.batches[self.steps % len(self.batches)]
        self.steps += 1
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            outputs = self.model._outputs(batch["image"], with_aux=True)
            loss = self.model._loss(outputs, batch)["loss"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.clip)
        self.optimizer.step()


def step_gflop_per_image(bare: BareLoop, bf16: bool) -> float:
    """Matrix-product GFLOP (convolutions, linear layers, LSTMs; forward and backward) of
    one bare training step per image, as torch's FLOP counter sees them."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        bare.step(bf16)
    return counter.get_total_flops() / 1e9 / len(bare.batches[0]["image"])


def gemm_gflops(bf16: bool, n: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of an n^3 matrix product in the training precision (median of repeats):
    the ceiling the step's convolutions are compared with."""
    dtype = torch.bfloat16 if bf16 else torch.float32
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b  # warm-up: oneDNN / BLAS kernel selection
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * n**3 / float(np.median(times)) / 1e9


class Interleaved:
    """Lightning callback: after each trainer step, one bare step in each precision,
    each timed on its own stopwatch. The loops take turns step by step, so a machine
    whose speed drifts slows them alike; the trainer's stopwatch runs from the first
    step after ``warmup`` to the end of the last step, less the bare steps."""

    def __init__(self, bare: BareLoop, warmup: int, precisions: dict[str, bool]):
        import lightning.pytorch as pl

        outer = self

        class _Callback(pl.Callback):
            def on_train_batch_start(self, trainer, module, batch, batch_idx):
                if trainer.global_step == outer.warmup and not outer.trainer.running:
                    outer.trainer.resume()

            def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
                outer.after_step(trainer, len(batch["image"]))

        self.bare = bare
        self.warmup = warmup
        self.precisions = precisions
        self.trainer = Stopwatch()
        self.clocks = {name: Stopwatch() for name in precisions}
        self.images = 0
        self.callback = _Callback()

    def after_step(self, trainer, images: int) -> None:
        timed = self.trainer.running
        if timed:
            self.trainer.pause()
            self.images += images
        for name, bf16 in self.precisions.items():
            if timed:
                self.clocks[name].resume()
            self.bare.step(bf16)
            if timed:
                self.clocks[name].pause()
        if timed and trainer.global_step < trainer.max_steps:
            self.trainer.resume()  # per-epoch work up to the next step counts


def compose_cfg(
    preset: str,
    data: Path,
    args: argparse.Namespace,
    scratch: Path,
    extra: list[str],
    repeat: int = 0,
) -> DictConfig:
    """The train app's config for one preset; the bare loop reads model, optimiser and
    clipping from the same config."""
    from hydra import compose, initialize_config_dir

    from uwpose.config import app_config_dir, register_resolvers

    register_resolvers()
    overrides = [
        "experiment=demo",
        f"model={preset}",
        f"data.root={data}",
        f"data.crop={args.crop}",
        f"data.batch_size={args.batch}",
        f"run_dir={scratch / preset / str(repeat)}",  # a run_dir holds one run
        f"logger.tracking_uri=sqlite:///{scratch / 'mlflow.db'}",
        "logger.log_checkpoint=false",
        f"+trainer.max_steps={args.warmup + args.steps}",
        "+trainer.limit_val_batches=0",
        "+trainer.enable_progress_bar=false",
        "callbacks.progress_bar=null",
        *extra,
    ]
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        return compose("train", overrides=overrides)


def measure(cfg: DictConfig, args: argparse.Namespace) -> tuple[float, ...]:
    """One training run with the bare loops interleaved: the rates and their ratios."""
    from uwpose.train import prepare

    prep = prepare(cfg)
    bf16 = str(prep.trainer.precision).startswith("bf16")
    precisions = {"bare": bf16} if args.no_fp32 or not bf16 else {"bare": True, "fp32": False}
    bare_loop = BareLoop(cfg)
    gflop = step_gflop_per_image(bare_loop, bf16)
    timer = Interleaved(bare_loop, args.warmup, precisions)
    prep.trainer.callbacks.append(timer.callback)
    gemm_before = gemm_gflops(bf16)
    prep.trainer.fit(prep.model, datamodule=prep.datamodule)
    gemm = (gemm_before + gemm_gflops(bf16)) / 2  # around the run: the machine drifts
    real, real_cpu = timer.trainer.rates(timer.images)
    bare, bare_cpu = timer.clocks["bare"].rates(timer.images)
    fp32 = timer.clocks["fp32"].rates(timer.images)[0] if "fp32" in timer.clocks else float("nan")
    share = 100 * gflop * bare / gemm
    return real, bare, real / bare, real_cpu / bare_cpu, fp32, bare / fp32, gflop, gemm, share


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
    parser.add_argument("--steps", type=int, default=24, help="timed steps per run")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument(
        "--repeats", type=int, default=1, help="runs per preset; the median is printed"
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
        print(describe())
        print(
            f"threads {torch.get_num_threads()}, crop {args.crop}, batch {args.batch}, "
            f"{args.steps} timed steps after {args.warmup} warm-up, data {data}"
        )
        columns = ("trainer", "bare", "ratio", "cpu ratio", "bare fp32", "bf16/fp32")
        columns += ("GFLOP/img", "GEMM GF/s", "% of GEMM")
        print(f"{'preset':22s} " + " ".join(f"{c:>10s}" for c in columns) + "   (images/s)")
        for preset in args.presets:
            runs = [
                measure(compose_cfg(preset, data, args, scratch, extra, repeat), args)
                for repeat in range(args.repeats)
            ]
            row = np.median(runs, axis=0)
            print(f"{preset:22s} " + " ".join(f"{v:10.2f}" for v in row), flush=True)


if __name__ == "__main__":
    main()
