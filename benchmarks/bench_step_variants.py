"""Ways to run a bf16 training step faster on a CPU, against uwpose's own step.

uwpose trains under bf16 autocast with fp32 weights (``precision: auto`` where the CPU
has fast bf16). This times that step beside candidates that could run it faster:

- ``autocast``: fp32 weights, bf16 autocast (uwpose's step; the reference, 1.00x);
- ``compiled``: the same step with the network under ``torch.compile`` (inductor's CPU
  backend; ``--compile``, off by default: it compiles for one to two minutes first);
- ``bf16 weights``: the network held in bf16 (no casts in the step), its fp32 master
  copies updated by the optimiser and copied back after every step;
- ``autocast, batch 2B``: the reference at twice the batch (larger matrix products).

Each variant trains bench_parallel's model (a torchvision backbone with a 7-output layer,
the pose vector; Adam, fused; channels-last) on a random batch held in memory, two
untimed steps first. The variants take turns for ``--rounds`` rounds so that the
machine's drift (10-30 % within minutes on a shared host) hits them alike; printed per
round and as medians beside the reference. The paper's resolution is the default.

    .venv/bin/python benchmarks/bench_step_variants.py --compile
    .venv/bin/python benchmarks/bench_step_variants.py --backbone googlenet --crop 56 --batch 32
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from bench_parallel import BACKBONES  # the same model as the other step benchmarks

from uwpose.machine import describe

Step = Callable[[], None]


def autocast_step(model: torch.nn.Module, batch: int, crop: int) -> Step:
    images = torch.randn(batch, 3, crop, crop).to(memory_format=torch.channels_last)
    poses = torch.randn(batch, 7)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-4, fused=True)

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(images)
        optimiser.zero_grad(set_to_none=True)
        torch.nn.functional.mse_loss(out.float(), poses).backward()
        optimiser.step()

    return step


def bf16_weights_step(model: torch.nn.Module, batch: int, crop: int) -> Step:
    model = model.to(torch.bfloat16)
    params = list(model.parameters())
    master = [p.detach().float().clone() for p in params]
    optimiser = torch.optim.Adam(master, lr=1e-4, fused=True)
    images = torch.randn(batch, 3, crop, crop, dtype=torch.bfloat16)
    images = images.to(memory_format=torch.channels_last)
    poses = torch.randn(batch, 7)

    def step() -> None:
        for p in params:
            p.grad = None
        torch.nn.functional.mse_loss(model(images).float(), poses).backward()
        for p, m in zip(params, master, strict=True):
            m.grad = p.grad.float()
        optimiser.step()
        with torch.no_grad():
            for p, m in zip(params, master, strict=True):
                p.copy_(m)

    return step


def variants(args: argparse.Namespace) -> dict[str, tuple[Step, int]]:
    """name -> (step, images per step), the reference first."""
    net = BACKBONES[args.backbone]

    def fresh() -> torch.nn.Module:
        return net().to(memory_format=torch.channels_last)

    found = {"autocast": (autocast_step(fresh(), args.batch, args.crop), args.batch)}
    if args.compile:
        compiled = torch.compile(fresh())
        found["compiled"] = (autocast_step(compiled, args.batch, args.crop), args.batch)
    found["bf16 weights"] = (bf16_weights_step(fresh(), args.batch, args.crop), args.batch)
    double = 2 * args.batch
    found[f"autocast, batch {double}"] = (autocast_step(fresh(), double, args.crop), double)
    return found


def rate(step: Step, images: int, steps: int) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * images / (time.perf_counter() - start)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backbone", choices=sorted(BACKBONES), default="resnet50")
    parser.add_argument("--crop", type=int, default=224)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--steps", type=int, default=5, help="timed steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="default: torch's")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(describe())
    print(f"{args.backbone} training step, {args.crop} px, batch {args.batch}, "
          f"{torch.get_num_threads()} threads; images/s")  # fmt: skip
    steps = variants(args)
    for name, (step, _) in steps.items():
        start = time.perf_counter()
        step()
        step()
        print(f"  warm-up {name}: {time.perf_counter() - start:.1f} s", flush=True)
    rates: dict[str, list[float]] = {name: [] for name in steps}
    for round_ in range(args.rounds):
        for name, (step, images) in steps.items():
            rates[name].append(rate(step, images, args.steps))
        cells = ", ".join(f"{name} {values[-1]:.2f}" for name, values in rates.items())
        print(f"  round {round_ + 1}: {cells}", flush=True)
    reference = statistics.median(rates["autocast"])
    print(f"{'variant':24s} {'img/s':>8s} {'x autocast':>11s}")
    for name, values in rates.items():
        median = statistics.median(values)
        print(f"{name:24s} {median:8.2f} {median / reference:10.2f}x")


if __name__ == "__main__":
    main()
