"""What progressive resizing (``data.progressive``) saves: training step time per side.

A schedule trains its first epochs on the crop scaled down (uwpose.data.progressive). A
step's time does not fall with the pixels alone (the head, the optimiser and the
per-layer overheads stay), so this measures it: bench_parallel's optimiser steps (a
torchvision backbone with a 7-output layer, the pose vector; Adam, fused; channels-last;
fp32; a random batch held in memory; one untimed step first) at every side the schedule
visits and at the full crop. The sides take turns for ``--rounds`` rounds so that the
machine's drift (10-30 % within minutes on a shared host) hits them alike. Printed:
images per second per side (median over rounds), and the schedule's training time
against every epoch at the crop, from those rates (epochs of equal step counts), beside
its pixel fraction.

    .venv/bin/python benchmarks/bench_progressive.py
    .venv/bin/python benchmarks/bench_progressive.py --backbone googlenet --scale 0.5 --epochs 6
"""

from __future__ import annotations

import argparse
import os
import statistics

import torch
from bench_parallel import BACKBONES, timed_steps  # the same model, batch and step

from uwpose.data.progressive import ProgressiveResize
from uwpose.machine import describe


def schedule_time(schedule: ProgressiveResize, rates: dict[int, float], max_epochs: int,
                  crop: int) -> float:  # fmt: skip
    """The schedule's step time over ``max_epochs`` relative to every epoch at ``crop``."""
    seconds = sum(1.0 / rates[schedule.side(epoch, crop)] for epoch in range(max_epochs))
    return seconds / (max_epochs / rates[crop])


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--backbone", choices=sorted(BACKBONES), default="resnet50")
    parser.add_argument("--crop", type=int, default=56, help="full training side (demo: 56)")
    parser.add_argument("--scale", type=float, default=4 / 7, help="data.progressive.scale")
    parser.add_argument("--epochs", type=int, default=6, help="data.progressive.epochs")
    parser.add_argument("--max-epochs", type=int, default=10, help="trainer.max_epochs")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--steps", type=int, default=10, help="timed steps per side and round")
    parser.add_argument("--rounds", type=int, default=3)
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    schedule = ProgressiveResize(scale=args.scale, epochs=args.epochs)
    sides = sorted({schedule.side(epoch, args.crop) for epoch in range(args.max_epochs)}
                   | {args.crop})  # fmt: skip
    print(describe())
    print(
        f"{args.backbone}, fp32, batch {args.batch}, {torch.get_num_threads()} threads, "
        f"{args.steps} timed steps per side and round; load average {os.getloadavg()[0]:.1f}"
    )
    torch.manual_seed(0)
    model = BACKBONES[args.backbone]()
    samples: dict[int, list[float]] = {side: [] for side in sides}
    for _ in range(args.rounds):
        for side in sides:
            rate = timed_steps(
                model, args.batch, side, warmup=1, steps=args.steps, ready=lambda: None
            )
            samples[side].append(rate)
    rates = {side: statistics.median(values) for side, values in samples.items()}
    print(f"{'side':>5} {'img/s':>8} {'pixels':>7} {'time':>6}  (relative to {args.crop} px)")
    for side in sides:
        pixels = side * side / (args.crop * args.crop)
        print(f"{side:5d} {rates[side]:8.1f} {pixels:7.2f} {rates[args.crop] / rates[side]:6.2f}")
    relative = schedule_time(schedule, rates, args.max_epochs, args.crop)
    fraction = schedule.pixel_fraction(args.max_epochs, args.crop)
    print(
        f"schedule from {schedule.side(0, args.crop)} px (scale {args.scale:.2f}), growing "
        f"over {args.epochs} of {args.max_epochs} epochs: training step time {relative:.2f} "
        f"of every epoch at {args.crop} px (pixel fraction {fraction:.2f})"
    )


if __name__ == "__main__":
    main()
