"""Throughput of `uwpose generate`: stereo pairs per second for each scenario.

    nice -n 19 .venv/bin/python benchmarks/bench_generate.py [--size 640x480] [--frames 60]
    # beside the previous implementation, measured in the same run:
    git archive HEAD src conf | tar -x -C /tmp/prev
    nice -n 19 .venv/bin/python benchmarks/bench_generate.py --previous /tmp/prev

Per scenario (rendering, encoding and writing the passes; set-up excluded):
- ``pairs/s``: wall clock, as measured now (depends on what else the machine runs);
- ``cpu ms/pair``: CPU time of the generating processes per stereo pair, which the
  load of other processes hardly changes;
- ``idle min``: the scenario's full-size frame count at that CPU cost spread over the
  workers, i.e. the time on an otherwise idle machine with that many cores;
- ``ref``: a fixed reference kernel (numpy and OpenCV work like a frame's) run just
  before, in wall-clock images/s: when it drops, the machine is busier.
The last line sums the full-size estimates of all scenarios.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

SIZE_HELP = "W x H of the rendered images"


def reference_kernel(size: tuple[int, int], repeats: int = 6) -> float:
    """Images per second of a fixed frame-like workload (wall clock, this process)."""
    w, h = size
    rng = np.random.default_rng(0)
    atlas = rng.random((512, 512, 3), dtype=np.float32)
    mx, my = (rng.random((h, w), dtype=np.float32) * 511 for _ in range(2))
    planes = [rng.random((h, w), dtype=np.float32) for _ in range(3)]
    start = time.perf_counter()
    for _ in range(repeats):
        img = cv2.remap(atlas, mx, my, cv2.INTER_LINEAR)
        out = [img[..., c] * cv2.exp(planes[c] * -0.5) + np.sqrt(planes[c]) for c in range(3)]
        order = np.argsort((planes[0] * 16).astype(np.int16).ravel(), kind="stable")
        out[0].ravel()[order] += 0.01
        rgb = np.clip(cv2.merge(out) * 200, 0, 255).astype(np.uint8)
        cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_QUALITY, 92])
    return repeats / (time.perf_counter() - start)


def cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def measure(name: str, out: Path, frames: int, size: str, workers: int) -> dict:
    """Wall and CPU time of one scenario's passes (from the start of the first pass)."""
    from uwpose.synth import generate
    from uwpose.synth.settings import load_scenario

    mark: dict[str, float] = {}

    def log(message: str) -> None:
        if message.startswith("generate ") and "cpu" not in mark:  # the passes start now
            mark["cpu"] = cpu_seconds()

    summary = generate(name, out, frames=frames, size=size, workers=workers, preview=False, log=log)
    cpu = cpu_seconds() - mark["cpu"]
    pairs = sum(summary.frames.values())
    return {
        "pairs_per_s": summary.pairs_per_second,
        "cpu_ms_per_pair": 1000 * cpu / pairs,
        "full_frames": int(_scenario_mapping(load_scenario(name))["frames"]),
    }


def _scenario_mapping(loaded) -> dict:
    """load_scenario's merged mapping: it returns (mapping, typed view) since the typed
    scenario settings, a bare mapping in a tree before them (``--previous``)."""
    return loaded[0] if isinstance(loaded, tuple) else loaded


def run_all(args: argparse.Namespace) -> dict[str, dict]:
    size = tuple(int(v) for v in args.size.lower().split("x"))
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios:
            ref = reference_kernel(size)
            results[name] = {
                **measure(name, Path(tmp) / name, args.frames, args.size, args.workers),
                "ref": ref,
            }
    return results


def previous(args: argparse.Namespace) -> dict[str, dict]:
    """The same measurement by another source tree (``--previous``: holds src/ and conf/)."""
    env = {
        **os.environ,
        "PYTHONPATH": str(args.previous / "src"),
        "UWPOSE_ROOT": str(args.previous),
    }
    cmd = [sys.executable, __file__, "--json", "--size", args.size, "--frames", str(args.frames)]
    cmd += ["--workers", str(args.workers), "--scenarios", *args.scenarios]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"--previous {args.previous} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def print_table(label: str, results: dict[str, dict], workers: int) -> None:
    print(f"{label}:")
    print(
        f"  {'scenario':<10} {'pairs/s':>8} {'cpu ms/pair':>12} {'ref img/s':>10} "
        f"{'full pairs':>11} {'idle min':>9}"
    )
    total = 0.0
    for name, r in results.items():
        idle = r["full_frames"] * r["cpu_ms_per_pair"] / 1000 / workers / 60
        total += idle
        print(
            f"  {name:<10} {r['pairs_per_s']:8.1f} {r['cpu_ms_per_pair']:12.1f} {r['ref']:10.1f} "
            f"{r['full_frames']:11d} {idle:9.1f}"
        )
    print(f"  all scenarios at full size on {workers} idle core(s): {total:.1f} min", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    from uwpose.synth import available

    parser.add_argument("--size", default="640x480", help=SIZE_HELP)
    parser.add_argument("--frames", type=int, default=60, help="stereo pairs per scenario")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--scenarios", nargs="*", default=available("scenarios"))
    parser.add_argument(
        "--previous", type=Path, help="source tree of the implementation to compare"
    )
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.json:  # the --previous child: one JSON line
        print(json.dumps(run_all(args)))
        return
    from uwpose.machine import describe  # here: a --previous tree may predate it

    print(describe())
    print(
        f"uwpose generate at {args.size}, {args.frames} pairs per scenario, "
        f"{args.workers} worker(s), load average {os.getloadavg()[0]:.1f}"
    )
    if args.previous:
        print_table(f"previous ({args.previous})", previous(args), args.workers)
    print_table("this tree", run_all(args), args.workers)


if __name__ == "__main__":
    main()
