"""Does turbid water make pose regression harder? tank1 through the whole pipeline per water.

For each water preset: ``uwpose generate tank1`` at the demo size, ``ingest``,
``normalise`` (64 px), ``train`` posenet_googlenet with the demo experiment (no MLflow)
and ``evaluate`` on the test pass; then one table row: the preset, its direct-signal
attenuation over 1 m (R/G/B), the test position errors, the mean-position baseline and
the ratios baseline / model (median and mean). Every run uses the same seeds, so rows
differ by the water only.

    nice -n 19 .venv/bin/python benchmarks/study_turbidity.py
    nice -n 19 .venv/bin/python benchmarks/study_turbidity.py --waters clear turbid --epochs 6
    nice -n 19 .venv/bin/python benchmarks/study_turbidity.py --train-seeds 42 43 --work /tmp/t

Several minutes per preset and seed on a 2-core CPU (training dominates). Training from
scratch on a few hundred images varies from seed to seed: compare waters over seeds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from uwpose.synth.settings import load_water

ROOT = Path(__file__).resolve().parents[1]
UWPOSE = [sys.executable, "-c", "import sys; from uwpose.cli import main; sys.exit(main())"]


def demo_params() -> dict:
    return yaml.safe_load((ROOT / "params.yaml").read_text())


def run(args: list[str], log: Path) -> None:
    """One uwpose verb; its output goes to ``log``; a failure stops the study."""
    with log.open("a") as out:
        out.write(f"$ uwpose {' '.join(args)}\n")
        out.flush()
        done = subprocess.run([*UWPOSE, *args], stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    if done.returncode:
        raise SystemExit(f"uwpose {args[0]} failed (rc {done.returncode}); see {log}")


def prepare(water: str, work: Path, args: argparse.Namespace) -> Path:
    """Generate, ingest and normalise tank1 in one water (kept if already there)."""
    base, log = work / water, work / f"{water}.log"
    raw, ds, norm = (base / k for k in ("raw", "ds", "norm"))
    if (norm / "stats.json").is_file():
        return norm
    run(
        [
            "generate", "tank1", "--out", str(raw), "--frames", str(args.frames),
            "--size", args.size, "--seed", str(args.seed), "--water", water,
            "--no-preview", "--quiet",
        ],
        log,
    )  # fmt: skip
    run(["ingest", str(raw), "--out", str(ds)], log)
    run(["normalise", str(ds), "--out", str(norm), "--size", str(args.norm_size)], log)
    return norm


def train_and_evaluate(
    water: str, norm: Path, seed: int, work: Path, args: argparse.Namespace, params: dict
) -> dict:
    """posenet_googlenet (demo) with one training seed; its test metrics.json (kept)."""
    base, log = work / water / f"seed{seed}", work / f"{water}.log"
    model, ev = base / "model", base / "eval"
    if (ev / "metrics.json").is_file():
        return json.loads((ev / "metrics.json").read_text())
    train = params["train"]
    run(
        [
            "train", "model=posenet_googlenet", "data.name=tank1", f"data.root={norm}",
            f"experiment={train['experiment']}", f"data.crop={args.crop}",
            f"data.batch_size={train['batch_size']}", f"trainer.max_epochs={args.epochs}",
            f"loss.beta={train['beta']}", f"seed={seed}", f"run_dir={model}",
            "logger=none", "+trainer.enable_progress_bar=false", "callbacks.progress_bar=null",
        ],
        log,
    )  # fmt: skip
    run(
        [
            "evaluate", f"checkpoint={model / 'best.ckpt'}", "data.name=tank1",
            f"data.root={norm}", f"out_dir={ev}", "mlflow.enabled=false",
        ],
        log,
    )  # fmt: skip
    return json.loads((ev / "metrics.json").read_text())


def row(water: str, seed: int, metrics: dict, seconds: float) -> str:
    c = load_water(water).c
    att = "/".join(f"{v:.2f}" for v in np.exp(-c))
    pos = metrics["position_error_m"]
    base = metrics["baselines"]["mean_pose"]["position_error_m"]
    ratios = [base[k] / max(pos[k], 1e-9) for k in ("median", "mean")]
    return (
        f"{water:<12} {seed:>4} {att:>15} {pos['median']:8.4f} {pos['mean']:8.4f} "
        f"{base['median']:8.4f} {base['mean']:8.4f} {ratios[0]:6.2f} {ratios[1]:6.2f} "
        f"{seconds:7.0f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    params = demo_params()
    gen = params["generate"]
    parser.add_argument(
        "--waters", nargs="+", default=["clear", "coastal", "turbid", "very_turbid"]
    )
    parser.add_argument("--frames", type=int, default=gen["scenarios"]["tank1"]["frames"])
    parser.add_argument("--size", default=gen["size"])
    parser.add_argument("--seed", type=int, default=gen["seed"])
    parser.add_argument("--norm-size", type=int, default=params["normalise"]["size"])
    parser.add_argument("--crop", type=int, default=params["train"]["crop"])
    parser.add_argument("--epochs", type=int, default=params["train"]["max_epochs"])
    parser.add_argument(
        "--train-seeds", nargs="+", type=int, help="training seeds (default: params.yaml's)"
    )
    parser.add_argument(
        "--work", type=Path, help="keep the runs here and reuse what is there (default: temporary)"
    )
    args = parser.parse_args()
    print(
        f"tank1, {args.frames} pairs at {args.size} -> {args.norm_size} px (crop {args.crop}), "
        f"posenet_googlenet demo, {args.epochs} epochs, seed {args.seed}; test pass errors (m)"
    )
    print(
        f"{'':<33} {'model':>17} {'mean-position':>17} {'baseline/model':>13}\n"
        f"{'water':<12} {'seed':>4} {'exp(-c 1m) RGB':>15} {'median':>8} {'mean':>8} {'median':>8} "
        f"{'mean':>8} {'median':>6} {'mean':>6} {'time s':>7}"
    )
    with tempfile.TemporaryDirectory(prefix="uwpose-turbidity-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for water in args.waters:
            started = time.perf_counter()
            norm = prepare(water, work, args)
            for seed in args.train_seeds or [params["train"]["seed"]]:
                metrics = train_and_evaluate(water, norm, seed, work, args, params)
                print(row(water, seed, metrics, time.perf_counter() - started), flush=True)
                started = time.perf_counter()
    print("baseline/model: the mean-position baseline's error over the model's (higher: better)")


if __name__ == "__main__":
    main()
