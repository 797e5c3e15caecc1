"""Throughput of `uwpose generate`: stereo pairs per second for each scenario.

    .venv/bin/python benchmarks/bench_generate.py [--size 640x480] [--frames 60] [--workers N]

Prints, per scenario, the steady-state rate (rendering, encoding and writing the
passes) and the end-to-end time including set-up (textures, lamp tables, previews),
and the estimated time for the scenario's full-size frame count at that rate. The
machine is shared: compare figures measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from uwpose.synth import available, generate
from uwpose.synth.settings import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--frames", type=int, default=60, help="stereo pairs per scenario")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--scenarios", nargs="*", default=available("scenarios"))
    args = parser.parse_args()
    print(f"uwpose generate at {args.size}, {args.frames} pairs, {args.workers} worker(s)")
    print(
        f"{'scenario':<10} {'pairs/s':>8} {'end-to-end s':>13} "
        f"{'full size (pairs)':>18} {'est. min':>9}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios:
            summary = generate(
                name,
                Path(tmp) / name,
                frames=args.frames,
                size=args.size,
                workers=args.workers,
                preview=False,
            )
            full = int(load_scenario(name)["frames"])
            minutes = full / summary.pairs_per_second / 60
            print(
                f"{name:<10} {summary.pairs_per_second:8.1f} {summary.seconds:13.1f} "
                f"{full:18d} {minutes:9.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
