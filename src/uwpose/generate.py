"""The generate stage: ``uwpose generate SCENARIO --out DIR`` writes a raw recording.

Scenarios (``conf/scenarios``): ``simulator`` (pipe inspection spiral, EuRoC folders,
exact poses), ``tank1`` (lawnmower, translations only) and ``tank2`` (yaw sweeps at 5
points), both as ROS 2 MCAP bags with a noisy tracker pose topic. The work is done by
``uwpose.synth``; this module only parses arguments.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "generate",
        help="render a synthetic underwater stereo recording (simulator, tank1, tank2)",
        description="Render a built-in scenario into a raw recording directory: ROS 2 MCAP bags "
        "(tank1, tank2) or EuRoC folders (simulator) with one pass per split (train, val, test), "
        "plus ingest.yaml, scenario.json, preview.png and trajectory.png. Deterministic: the same "
        "arguments give identical bytes.",
    )
    parser.add_argument(
        "scenario",
        help="scenario name (conf/scenarios): simulator, tank1, tank2; or the path of a "
        "scenario file (.yaml; `inherit: _base` takes conf/scenarios/_base.yaml)",
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="recording directory (replaced atomically)"
    )
    parser.add_argument(
        "--frames",
        type=int,
        help="stereo pairs over all passes (split 70/15/15); default: the scenario's",
    )
    parser.add_argument("--seed", type=int, help="seed of textures, motion and noise (default 0)")
    parser.add_argument(
        "--water", help="water preset (conf/water): clear, ib, coastal, turbid, very_turbid"
    )
    parser.add_argument(
        "--turbidity",
        type=float,
        help="instead of --water: 0 (clear) .. 1 (very turbid), log-linear",
    )
    parser.add_argument(
        "--water-variation",
        type=float,
        help="spread (lognormal sd) of the particle load between the passes, which are "
        "separate recordings; 0: the same water in every pass (default: the scenario's)",
    )
    parser.add_argument("--size", help="image size WxH (default 640x480)")
    parser.add_argument("--baseline", type=float, help="stereo baseline in metres (default 0.08)")
    parser.add_argument(
        "--caustics", type=float, help="strength of floor caustics, 0 .. 2 (default: the scene's)"
    )
    parser.add_argument(
        "--workers", type=int, default=0, help="render processes (default: all cores)"
    )
    parser.add_argument(
        "--no-preview", action="store_true", help="skip preview.png and trajectory.png"
    )
    parser.add_argument("--quiet", action="store_true", help="print only the summary line")
    parser.add_argument(
        "--poses",
        type=Path,
        help="instead of the scenario's passes: render the left camera exactly at these "
        "poses (CSV with px,py,pz,qw,qx,qy,qz and optional id,timestamp, or TUM) into "
        "OUT/images/<id>.png and OUT/poses.csv, noise-free, in the water of the recorded "
        "frame whose stamp a pose carries (oracle views for `uwpose synthesize --oracle`)",
    )
    parser.set_defaults(func=_run)


def _render_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The recording's settings both a recording and oracle renders of it take."""
    keys = ("frames", "seed", "water", "turbidity", "water_variation", "size", "baseline",
            "caustics")  # fmt: skip
    # This verb's --quiet keeps the summary line; `uwpose -q generate` hides it too.
    log = (lambda message: None) if args.quiet else logger.info
    return {**{key: getattr(args, key) for key in keys}, "log": log}


def _run(args: argparse.Namespace) -> int:
    if args.poses is not None:
        return _run_poses(args)
    from uwpose.synth import generate

    workers = args.workers if args.workers > 0 else len(os.sched_getaffinity(0))
    summary = generate(
        args.scenario, args.out, workers=workers, preview=not args.no_preview,
        **_render_settings(args),
    )  # fmt: skip
    w, h = summary.size
    logger.info(
        f"generated {summary.scenario} -> {summary.out}: {summary.frames} stereo pairs at {w}x{h}, "
        f"water {summary.water}, {summary.seconds:.1f} s "
        f"({summary.pairs_per_second:.1f} pairs/s rendered)"
    )
    return 0


def _run_poses(args: argparse.Namespace) -> int:
    from uwpose.synth.oracle import render_poses

    count = render_poses(args.scenario, args.poses, args.out, **_render_settings(args))
    logger.info(f"rendered {count} poses of {args.poses} ({args.scenario}) -> {args.out}")
    return 0
