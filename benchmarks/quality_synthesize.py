"""Median PSNR / SSIM of synthesised views against oracle renders, per water preset.

For each water: generate the scenario (demo size), ingest it, synthesize novel views,
render the oracle at the TRUE poses of those views (the recording's ground truth of the
source frame composed with each view's offset: the ingested poses carry the tracker's
noise, which would blur the comparison) and at the source frames' true poses (the floor:
recorded image against a noise-free render of the same pose), and measure
(uwpose.synthesize.measure_quality). Writes one JSON per water and prints a table.

    PYTHONPATH=src python benchmarks/quality_synthesize.py --work /tmp/nvs-quality \\
        --waters clear coastal --every 4
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
from _uwpose_cli import run_uwpose

from uwpose.dataset import load_dataset
from uwpose.geometry import Pose
from uwpose.machine import describe, processor
from uwpose.synthesize import measure_quality


def oracle_poses(raw: Path, nvs: Path, out: Path, every: int) -> None:
    """Oracle pose list: true source pose * offset for every ``every``-th view, and the
    true source poses themselves (ids of the source rows)."""
    with open(raw / "ground_truth" / "train.csv", newline="") as handle:
        table = list(csv.DictReader(handle))
    stamps = np.array([float(row["timestamp"]) for row in table])
    truth = [
        Pose(
            [float(row[c]) for c in ("px", "py", "pz")],
            [float(row[c]) for c in ("qw", "qx", "qy", "qz")],
        )
        for row in table
    ]
    data = load_dataset(nvs)
    index = {ident: i for i, ident in enumerate(data.manifest.ids)}
    rows, sources = [], {}
    views = data.views
    for k in range(0, len(views), every):
        src = index[views.source_ids[k]]
        stamp = data.manifest.timestamps[src]
        nearest = int(np.argmin(np.abs(stamps - stamp)))
        if abs(stamps[nearest] - stamp) > 1e-6:
            raise SystemExit(f"{views.source_ids[k]}: no ground-truth pose at {stamp:.9f} s")
        true = truth[nearest]
        pose = true * Pose(views.positions[k], views.quaternions[k])
        rows.append((views.ids[k], stamp, pose))
        sources[views.source_ids[k]] = (stamp, true)
    rows += [(ident, stamp, pose) for ident, (stamp, pose) in sources.items()]
    with open(out, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "timestamp", "px", "py", "pz", "qw", "qx", "qy", "qz"])
        for ident, stamp, pose in rows:
            writer.writerow([ident, f"{stamp:.9f}", *map(repr, pose.as_vector().tolist())])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--scenario", default="tank1")
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--size", default="160x120")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--waters", nargs="+", default=["clear"])
    parser.add_argument("--every", type=int, default=4, help="measure every N-th view")
    args = parser.parse_args()
    args.work = args.work.resolve()  # the uwpose commands run in the repository root
    print(describe())
    results = {}
    for water in args.waters:
        started = time.perf_counter()
        base = args.work / water
        raw, ds, nvs = base / "raw", base / "dataset", base / "nvs"
        gen = [
            "--frames",
            str(args.frames),
            "--size",
            args.size,
            "--seed",
            str(args.seed),
            "--water",
            water,
        ]
        if not (raw / "scenario.json").is_file():
            run_uwpose("-q", "generate", args.scenario, "--out", str(raw), *gen, "--no-preview")
        if not (ds / "manifest.csv").is_file():
            run_uwpose("-q", "ingest", str(raw), "--out", str(ds))
        if not (nvs / "views.csv").is_file():
            run_uwpose("-q", "synthesize", str(ds), "--out", str(nvs))
        poses = base / "oracle_poses.csv"
        oracle_poses(raw, nvs, poses, args.every)
        run_uwpose(
            "-q",
            "generate",
            args.scenario,
            "--out",
            str(base / "oracle"),
            *gen,
            "--poses",
            str(poses),
        )
        quality = measure_quality(load_dataset(nvs), base / "oracle")
        summary = json.loads((nvs / "synthesize.json").read_text())
        results[water] = {
            "views": quality["views"],
            "median": quality["median"],
            "counts": summary["counts"],
            "seconds": round(time.perf_counter() - started, 1),
        }
        (base / "quality.json").write_text(json.dumps(results[water], indent=2) + "\n")
    keys = [
        "psnr_valid",
        "psnr_image",
        "ssim_valid",
        "ssim_image",
        "unwarped_psnr_image",
        "floor_psnr_image",
        "valid_fraction",
    ]
    print("water | views | " + " | ".join(keys) + " | made / rejected")
    for water, r in results.items():
        cells = " | ".join(f"{r['median'][k]:.3f}" for k in keys)
        c = r["counts"]
        print(f"{water} | {r['views']} | {cells} | {c['views_made']} / {c['views_rejected_holes']}")
    print(json.dumps({"cpu": processor().describe(), "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
