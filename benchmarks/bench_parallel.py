"""Two trainings at once, one thread each, against one training on all the cores.

A training step on 2 threads runs well under twice as fast as on one, so a 2-core machine
might do more work running two trainings side by side (two DVC stages at once, two
processes of a data-parallel training) than one after the other. This measures it, in
images per second summed over the processes:

- ``one``: one process with all ``--processes`` threads, batch ``--batch``;
- ``side by side``: ``--processes`` independent processes of one thread each, batch
  ``--batch / --processes`` each, stepping at the same time (two trainings at once);
- ``ddp``: the same processes as one data-parallel training (torch
  DistributedDataParallel over gloo: the gradients all-reduced every step), the batch of
  ``one`` split between them.

Each process trains a torchvision backbone with a 7-output layer (the pose vector), Adam
(fused), channels-last, fp32, on a random batch held in memory, so the figures are the
optimiser steps alone. The three take turns for ``--rounds`` rounds so that the
machine's drift (10-30 % within minutes on a shared host) hits them alike; the table
prints each round and the ratios to ``one`` measured in the same round.

    .venv/bin/python benchmarks/bench_parallel.py
    .venv/bin/python benchmarks/bench_parallel.py --backbone googlenet --crop 56
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import time
import warnings
from collections.abc import Callable

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
import torchvision

from uwpose.machine import describe

BACKBONES: dict[str, Callable[[], torch.nn.Module]] = {
    "resnet50": lambda: torchvision.models.resnet50(num_classes=7),
    "googlenet": lambda: torchvision.models.googlenet(
        num_classes=7, aux_logits=False, init_weights=False
    ),
}


def timed_steps(
    model: torch.nn.Module, batch: int, crop: int, warmup: int, steps: int, ready: Callable
) -> float:
    """Images per second of ``steps`` optimiser steps after ``warmup`` (``ready``: the
    barrier every process passes before the timed steps, so that they overlap)."""
    model = model.to(memory_format=torch.channels_last)
    images = torch.randn(batch, 3, crop, crop).to(memory_format=torch.channels_last)
    poses = torch.randn(batch, 7)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-4, fused=True)

    def step() -> None:
        optimiser.zero_grad(set_to_none=True)
        torch.nn.functional.mse_loss(model(images), poses).backward()
        optimiser.step()

    for _ in range(warmup):
        step()
    ready()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * batch / (time.perf_counter() - start)


def one_process(args: argparse.Namespace) -> float:
    torch.set_num_threads(args.processes)
    torch.manual_seed(0)
    model = BACKBONES[args.backbone]()
    return timed_steps(model, args.batch, args.crop, args.warmup, args.steps, lambda: None)


def _worker(rank: int, args: argparse.Namespace, ddp: bool, port: int, barrier, rates) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = BACKBONES[args.backbone]()
    # channels-last 1x1 convolutions: the reducer copies their gradients into its buckets
    # and says so on every step; the copy is part of what ddp costs here
    warnings.filterwarnings("ignore", message="Grad strides do not match bucket view")
    if ddp:
        dist.init_process_group(
            "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=args.processes
        )
        model = torch.nn.parallel.DistributedDataParallel(model)
    batch = args.batch // args.processes
    try:
        rates[rank] = timed_steps(model, batch, args.crop, args.warmup, args.steps, barrier.wait)
    finally:
        if ddp:
            dist.destroy_process_group()


def several_processes(args: argparse.Namespace, ddp: bool) -> float:
    context = mp.get_context("spawn")
    barrier = context.Barrier(args.processes)
    rates = context.Array("d", args.processes)
    port = free_port()
    workers = [
        context.Process(target=_worker, args=(rank, args, ddp, port, barrier, rates))
        for rank in range(args.processes)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    failed = [w.exitcode for w in workers if w.exitcode]
    if failed:
        raise SystemExit(f"a worker process failed (exit codes {failed})")
    return sum(rates)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backbone", choices=sorted(BACKBONES), default="resnet50")
    parser.add_argument("--crop", type=int, default=56, help="square input size (demo: 56)")
    parser.add_argument("--batch", type=int, default=32, help="batch of 'one', split for the rest")
    parser.add_argument("--processes", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--steps", type=int, default=20, help="timed steps per measurement")
    parser.add_argument("--warmup", type=int, default=3, help="untimed steps first")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    if args.processes < 2 or args.batch % args.processes:
        parser.error("--processes must be 2 or more and divide --batch")
    return args


def main() -> None:
    args = parse_args()
    print(describe())
    print(
        f"{args.backbone} at {args.crop} px, fp32, batch {args.batch} in one process or "
        f"{args.batch // args.processes} in each of {args.processes}; {args.steps} timed steps; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    print(f"{'round':>5} {'one':>8} {'side by side':>13} {'ddp':>8} {'ratio':>7} {'ratio':>7}")
    ratios: dict[str, list[float]] = {"side": [], "ddp": []}
    for index in range(1, args.rounds + 1):
        one = one_process(args)
        side = several_processes(args, ddp=False)
        ddp = several_processes(args, ddp=True)
        ratios["side"].append(side / one)
        ratios["ddp"].append(ddp / one)
        print(
            f"{index:5d} {one:8.1f} {side:13.1f} {ddp:8.1f} {side / one:7.2f} {ddp / one:7.2f}",
            flush=True,
        )
    print(
        f"(images/s summed over processes; ratios to 'one' in the same round, median: "
        f"side by side {statistics.median(ratios['side']):.2f}, "
        f"ddp {statistics.median(ratios['ddp']):.2f})"
    )


if __name__ == "__main__":
    main()
