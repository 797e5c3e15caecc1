"""Views per second of `uwpose synthesize` (novel views from stereo depth) at 320 x 240.

    PYTHONPATH=src python benchmarks/bench_synthesize.py [--pairs 16] [--size 320x240]

Renders ``--pairs`` stereo pairs of the tank1 scenario's training pass (the renderer of
`uwpose generate`, sensor noise included), then times, per pair, what the stage does:
SGBM disparity with the left-right check once, then ``views_per_pair`` views (forward
warp, inpainting), with and without encoding each view and mask as PNG, in one process,
then in one worker process per core as the stage runs by default. For reference,
in the same run: cv2.remap (bilinear) of as many images of that size, the cheapest
possible per-view warp. Target on the 2-core development machine: >= 20 views/s.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time

import cv2
import numpy as np

from uwpose.geometry import matrix_from_quat
from uwpose.machine import describe
from uwpose.synth.build import make_renderer, make_rig, make_scene, plan_passes, with_exposure
from uwpose.synth.settings import resolve
from uwpose.synthesize import PNG_PARAMS, StereoRig, offsets_for, settings, synthesize_pair


def render_pairs(size: str, count: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], StereoRig]:
    s = resolve("tank1", size=size, seed=1)
    scene, rig = make_scene(s), make_rig(s)
    renderer = make_renderer(s, scene, rig, s.water)
    passes = plan_passes(s)
    with_exposure(s, renderer, passes)
    motion, stamps = passes["train"]
    picks = stamps[np.linspace(0, len(stamps) - 1, count).round().astype(int)]
    positions, quats = motion.poses_at(picks)
    pairs = []
    for k, (p, q) in enumerate(zip(positions, quats, strict=True)):
        r_wl = matrix_from_quat(q)
        images = []
        for right in (False, True):
            c = p + r_wl @ np.array([rig.baseline, 0.0, 0.0]) if right else p
            noise = np.random.default_rng([k, int(right)])
            rgb = renderer.render(r_wl, c, 0.0, right, noise)
            images.append(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        pairs.append((images[0], images[1]))
    k = rig.intrinsics
    return pairs, StereoRig(k.K, k.width, k.height, rig.baseline)


_JOBS: dict = {}  # pairs, offsets, rig, cfg: inherited by the forked workers


def _job(i: int) -> int:
    """One pair as the stage's workers do it: synthesise, PNG-encode; views kept."""
    left, right = _JOBS["pairs"][i]
    views = synthesize_pair(left, right, _JOBS["rig"], _JOBS["offsets"][i], _JOBS["cfg"]).views
    for view in views:
        if view is not None:
            cv2.imencode(".png", view.image, PNG_PARAMS)
            cv2.imencode(".png", view.mask, PNG_PARAMS)
    return sum(v is not None for v in views)


def pooled(workers: int, repeat: int) -> float:
    """Best wall time for all pairs in ``workers`` forked processes (one OpenCV thread each)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        best = np.inf
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            for _ in range(repeat):
                start = time.perf_counter()
                sum(pool.imap(_job, range(len(_JOBS["pairs"])), chunksize=2))
                best = min(best, time.perf_counter() - start)
        return best
    finally:
        cv2.setNumThreads(threads)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=16)
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--repeat", type=int, default=3, help="best of N timings")
    args = parser.parse_args()
    cfg = settings()
    k = int(cfg["views_per_pair"])
    print(f"{describe()}; OpenCV threads: {cv2.getNumThreads()}")
    pairs, rig = render_pairs(args.size, args.pairs)
    offsets = [offsets_for(f"bench{i}", k, cfg) for i in range(len(pairs))]

    def run(encode: bool) -> tuple[float, float, int, int]:
        best, cpu, made, rejected = np.inf, np.inf, 0, 0
        for _ in range(args.repeat):
            made = rejected = 0
            start, start_cpu = time.perf_counter(), time.process_time()
            for (left, right), offs in zip(pairs, offsets, strict=True):
                for view in synthesize_pair(left, right, rig, offs, cfg).views:
                    if view is None:
                        rejected += 1
                        continue
                    made += 1
                    if encode:
                        cv2.imencode(".png", view.image, PNG_PARAMS)
                        cv2.imencode(".png", view.mask, PNG_PARAMS)
            best = min(best, time.perf_counter() - start)
            cpu = min(cpu, time.process_time() - start_cpu)
        return best, cpu, made, rejected

    views = len(pairs) * k
    for encode in (False, True):
        seconds, cpu, made, rejected = run(encode)
        label = "with PNG encoding" if encode else "in memory"
        print(
            f"synthesize {args.size}, {k} views/pair, {label}: {views / seconds:.1f} views/s "
            f"({made} kept, {rejected} rejected for holes; {seconds / views * 1e3:.1f} ms/view; "
            f"CPU time {cpu / views * 1e3:.1f} ms/view, all threads)"
        )
    workers = len(os.sched_getaffinity(0))
    _JOBS.update(pairs=pairs, offsets=offsets, rig=rig, cfg=cfg)
    seconds = pooled(workers, args.repeat)
    print(
        f"synthesize {args.size}, {k} views/pair, with PNG encoding, {workers} worker "
        f"processes (the stage's default): {views / seconds:.1f} views/s"
    )
    rng = np.random.default_rng(0)
    h, w = pairs[0][0].shape[:2]
    map_x = (np.arange(w)[None, :] + rng.uniform(-2, 2, (h, w))).astype(np.float32)
    map_y = (np.arange(h)[:, None] + rng.uniform(-2, 2, (h, w))).astype(np.float32)
    best, cpu = np.inf, np.inf
    for _ in range(args.repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        for left, _ in pairs:
            for _ in range(k):
                cv2.remap(left, map_x, map_y, cv2.INTER_LINEAR)
        best = min(best, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    print(
        f"reference cv2.remap {args.size}: {views / best:.1f} images/s "
        f"(CPU time {cpu / views * 1e3:.2f} ms/image)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
