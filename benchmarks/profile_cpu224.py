"""The `experiment=cpu224` profile end to end: does the paper's 224 px crop learn on a CPU
within its time target, and by how much does it beat retrieval?

Records tank 1 at 320 x 240 (`uwpose generate`), ingests and normalises it to 256 px,
computes the baselines, trains `experiment=cpu224` from random initialisation and
evaluates the test pass (inside the training envelope) and the unexplored one, all
through the real CLI (Hydra, Lightning, the data module; MLflow off) in a work folder of
its own. Prints the regressor's medians beside the mean pose, nearest-neighbour retrieval
and DenseVLAD on the same frames, the training seconds, and whether the profile's two
targets hold (training within --target-minutes; test median position at least
--target-ratio times better than the better retrieval).

    .venv/bin/python benchmarks/profile_cpu224.py                      # the profile as documented
    .venv/bin/python benchmarks/profile_cpu224.py --model posenet_resnet50 --seed 1
    .venv/bin/python benchmarks/profile_cpu224.py --frames 90 --size 64x48 --image-size 40 \\
        --crop 32 --epochs 1                                           # smallest run (tests)
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from _uwpose_cli import ROOT, run_uwpose

from uwpose.atomic import write_json
from uwpose.machine import describe
from uwpose.report import RETRIEVALS
from uwpose.tracking import git_commit

DATASET = "tank1_320"


def prepare(args: argparse.Namespace) -> Path:
    """Record, ingest, normalise and compute the baselines; the normalised folder."""
    raw, datasets = args.work / "raw", args.work / "datasets"
    normalised, baselines = args.work / "normalised", args.work / "baselines"
    for folder in (raw, datasets, normalised, baselines):
        shutil.rmtree(folder, ignore_errors=True)  # a rerun replaces its earlier trial
    steps = {
        "generate": ("generate", "tank1", "--out", str(raw), "--size", args.size,
                     "--frames", str(args.frames), "--seed", "1", "--water", args.water,
                     "--no-preview", "--quiet"),
        "ingest": ("ingest", str(raw), "--out", str(datasets)),
        "normalise": ("normalise", str(datasets), "--out", str(normalised),
                      "--size", str(args.image_size)),
        "baselines": ("baselines", str(normalised), "--out", str(baselines)),
    }  # fmt: skip
    for name, command in steps.items():
        print(f"{name}: {run_uwpose(*command):.1f} s", flush=True)
    return normalised


def train(args: argparse.Namespace, normalised: Path) -> dict:
    run_dir = args.work / "run"
    shutil.rmtree(run_dir, ignore_errors=True)
    overrides = [f"data.crop={args.crop}"] if args.crop else []
    overrides += [f"trainer.max_epochs={args.epochs}"] if args.epochs else []
    wall = run_uwpose(
        "train", "experiment=cpu224", f"model={args.model}", f"data.name={DATASET}",
        f"data.root={normalised}", f"run_dir={run_dir}", f"seed={args.seed}",
        f"paths.log_dir={args.work / 'logs'}", "logger=none", "keep_last_checkpoint=false",
        *overrides,
    )  # fmt: skip
    summary = json.loads((run_dir / "train_summary.json").read_text())
    print(f"train: {wall:.1f} s ({summary['train_seconds']:.0f} s of training)", flush=True)
    return summary


def evaluate(args: argparse.Namespace, normalised: Path) -> dict[str, dict]:
    reports = args.work / "reports"
    shutil.rmtree(reports, ignore_errors=True)
    run_uwpose(
        "evaluate", "-m", f"checkpoint={args.work / 'run' / 'best.ckpt'}",
        f"data.name={DATASET}", f"data.root={normalised}", f"paths.reports_dir={reports}",
        f"paths.log_dir={args.work / 'logs'}", f"baselines.dir={args.work / 'baselines'}",
        "mlflow.enabled=false",
        "split=test,unexplored",
    )  # fmt: skip
    return {
        split: json.loads(next((reports / folder).glob("*/metrics.json")).read_text())
        for split, folder in (("test", "eval"), ("unexplored", "eval-unexplored"))
    }


def medians(block: dict) -> tuple[float, float]:
    return block["position_error_m"]["median"], block["orientation_error_deg"]["median"]


def retrieval_ratio(result: dict) -> float:
    """The better retrieval's median position error over the model's (above 1: it wins)."""
    found = result["baselines"]
    best = min(medians(found[name])[0] for name in RETRIEVALS if name in found)
    return best / medians(result)[0]


def table(results: dict[str, dict], model: str) -> str:
    head = ["pass", model, *RETRIEVALS.values(), "mean pose", "retrieval / model"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for split, result in results.items():
        pos, ori = medians(result)
        found = result["baselines"]
        cells = [split, f"{100 * pos:.2f} cm / {ori:.2f}°"]
        for name in (*RETRIEVALS, "mean_pose"):
            cells.append(f"{100 * medians(found[name])[0]:.2f} cm" if name in found else "-")
        cells.append(f"{retrieval_ratio(result):.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def verdict(results: dict[str, dict], summary: dict, args: argparse.Namespace) -> list[str]:
    ratio = retrieval_ratio(results["test"])
    minutes = summary["train_seconds"] / 60.0
    return [
        f"training {minutes:.1f} min (target {args.target_minutes:g}): "
        + ("met" if minutes <= args.target_minutes else "missed"),
        f"test median: the better retrieval's is {ratio:.2f}x the model's "
        f"(target {args.target_ratio:g}x): " + ("met" if ratio >= args.target_ratio else "missed"),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=ROOT / "outputs" / "cpu224")
    parser.add_argument("--model", default="posenet_googlenet", help="conf/train/model preset")
    parser.add_argument("--seed", type=int, default=42, help="training seed")
    parser.add_argument("--frames", type=int, default=1600, help="frames of the recording")
    parser.add_argument("--size", default="320x240", help="rendered image size WxH")
    parser.add_argument("--water", default="clear", help="conf/water preset")
    parser.add_argument("--image-size", type=int, default=256, help="normalised side (px)")
    parser.add_argument("--crop", type=int, default=None, help="default: the profile's (224)")
    parser.add_argument("--epochs", type=int, default=None, help="default: the profile's")
    parser.add_argument("--target-minutes", type=float, default=10.0)
    parser.add_argument("--target-ratio", type=float, default=1.5)
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args(argv)
    args.work = args.work.resolve()
    header = f"{describe()}\ncommit {git_commit(ROOT)}, seed {args.seed}"
    print(header, flush=True)
    normalised = prepare(args)
    summary = train(args, normalised)
    results = evaluate(args, normalised)
    print(f"\n{table(results, args.model)}\n", flush=True)
    for line in verdict(results, summary, args):
        print(line)
    if args.json:
        figures = {"header": header, "train_summary": summary, "results": results}
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
