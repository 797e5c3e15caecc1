"""Training-recipe ablation: which settings make a pose regressor learn from scratch.

Each variant is a list of `uwpose train` overrides applied on top of a base (by default
the `experiment=demo` profile at the pipeline's demo sizes). Every variant is trained on
every dataset through the real CLI (Hydra, Lightning, the data module; logger off), and
the table compares the VALIDATION medians of the selected checkpoint: recipes are chosen
on validation, never on a test pass. Beside them: the mean-pose baseline and nearest-
neighbour retrieval (thumbnail + HOG) on the same validation frames, so a row reads as
"how far below the trivial and the retrieval answers".

    .venv/bin/python benchmarks/ablate_recipe.py                       # demo variants
    .venv/bin/python benchmarks/ablate_recipe.py --datasets tank2 \\
        --variant 'beta1=loss.beta=1' --variant 'beta10=loss.beta=10'
    .venv/bin/python benchmarks/ablate_recipe.py --out docs/ablation.md --json ablation.json
    .venv/bin/python benchmarks/ablate_recipe.py --datasets simulator tank1 tank2 tank1_aug \\
        --models posenet_googlenet posenet_resnet50 poselstm_resnet50 --seeds 42 1 2 \\
        --variant 'demo=' --variant 'p6=data.progressive={scale:0.57,epochs:6}'

A change chosen on one dataset or model must be checked on all of them before it becomes
a default (progressive resizing helped tank 2's ResNets and broke GoogLeNet there:
docs/recipe.md): ``--models`` trains every variant with each, and ``NAME=`` (no
overrides) is the base recipe itself, trained in the same run as the reference.

Each variant's overrides are written out in full below. Runs are sequential (2 cores:
two trainings at once would halve both, and the seconds column would mean nothing).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
from _uwpose_cli import ROOT, run_uwpose

from uwpose.machine import processor
from uwpose.tracking import git_commit

DEFAULT_DATASETS = ("simulator", "tank1", "tank2")
# The pipeline's demo settings (params.yaml train.*) that the base reproduces.
BASE = ("experiment=demo", "data.crop=56", "trainer.max_epochs=10", "logger=none")
# The recipe before the ablation (conf/train/experiment/demo.yaml then) and the candidate.
OLD = ("loss=paper", "data.batch_size=16", "trainer.gradient_clip_val=5", "model.aux_heads=true")
NEW = ("loss.beta=3", "data.batch_size=32", "trainer.gradient_clip_val=null",
       "model.aux_heads=false")  # fmt: skip
# name -> overrides on top of BASE: the old recipe, the candidate, the candidate with one
# old setting added back, and the candidate at other betas or lengths (docs/recipe.md).
VARIANTS: dict[str, tuple[str, ...]] = {
    "old_demo": OLD,
    "new": NEW,
    "new+paper_loss": (*NEW, "loss=paper"),
    "new+clip5": (*NEW, "trainer.gradient_clip_val=5"),
    "new+bs16": (*NEW, "data.batch_size=16"),
    "new+aux": (*NEW, "model.aux_heads=true"),
    "new_beta1": (*NEW, "loss.beta=1"),
    "new_beta10": (*NEW, "loss.beta=10"),
    "new_20ep": (*NEW, "trainer.max_epochs=20"),
}


def val_baselines(normalised: Path) -> dict[str, float]:
    """Mean-pose and nearest-neighbour medians on the validation split (m, deg)."""
    from uwpose import baselines
    from uwpose.geometry import orientation_error_deg, position_error
    from uwpose.normalised import load_normalised

    data = load_normalised(normalised)
    train, val = data.split("train"), data.split("val")
    mean = baselines.mean_pose_predict(train.poses, len(val))
    nearest = baselines.nearest_neighbour_predict(train.images, train.poses, val.images).prediction
    out = {}
    for name, pred in (("mean", mean), ("nn", nearest)):
        out[f"{name}_pos_m"] = float(np.median(position_error(val.poses[:, :3], pred.position)))
        out[f"{name}_ori_deg"] = float(
            np.median(orientation_error_deg(val.poses[:, 3:7], pred.quaternion))
        )
    return out


def train_once(
    model: str,
    dataset: str,
    normalised: Path,
    overrides: tuple[str, ...],
    run_dir: Path,
    seed: int,
    base: tuple[str, ...] = BASE,
) -> dict:
    # The work folder is the script's own: a rerun replaces its earlier trial (train
    # refuses a run_dir that holds another run).
    shutil.rmtree(run_dir, ignore_errors=True)
    wall = run_uwpose(
        "train", f"model={model}", f"data.name={dataset}", f"data.root={normalised}",
        f"run_dir={run_dir}", f"seed={seed}", "keep_last_checkpoint=false", *base, *overrides,
    )  # fmt: skip
    summary = json.loads((run_dir / "train_summary.json").read_text())
    summary["wall_s"] = round(wall, 1)
    return summary


def table(rows: list[dict], datasets: list[str], refs: dict[str, dict]) -> str:
    head = ["variant"] + [f"{d} pos (m) / ori (deg)" for d in datasets] + ["train s (sum)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in dict.fromkeys(r["variant"] for r in rows):
        cells, seconds = [name], 0.0
        for d in datasets:
            hit = [r for r in rows if r["variant"] == name and r["dataset"] == d]
            if not hit:
                cells.append("-")
                continue
            pos = float(np.median([r["best_val_position_median_m"] for r in hit]))
            ori = float(np.median([r["best_val_orientation_median_deg"] for r in hit]))
            seconds += sum(r["train_seconds"] for r in hit)
            cells.append(f"{pos:.3f} / {ori:.2f}")
        cells.append(f"{seconds:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    for key, label in (("mean", "mean pose (baseline)"), ("nn", "nearest neighbour (baseline)")):
        cells = [label] + [
            f"{refs[d][f'{key}_pos_m']:.3f} / {refs[d][f'{key}_ori_deg']:.2f}" for d in datasets
        ]
        lines.append("| " + " | ".join(cells + [""]) + " |")
    return "\n".join(lines)


def parse_variant(text: str) -> tuple[str, tuple[str, ...]]:
    name, _, rest = text.partition("=")
    if not name or "=" not in text:
        raise argparse.ArgumentTypeError(
            f"--variant: expected NAME=OVERRIDE[;OVERRIDE...] (NAME= for the base alone), "
            f"got {text!r}"
        )
    return name, tuple(o for o in rest.split(";") if o)


def ablate(
    model: str, variants: dict[str, tuple[str, ...]], args: argparse.Namespace,
    base: tuple[str, ...],
) -> list[dict]:  # fmt: skip
    """Every variant x dataset x seed of one model, trained in turn; one row each."""
    rows = []
    for name, overrides in variants.items():
        for dataset in args.datasets:
            for seed in args.seeds:
                run_dir = args.work / f"{model}-{name}-{dataset}-{seed}"
                summary = train_once(
                    model, dataset, args.normalised_dir / dataset, overrides, run_dir, seed, base
                )
                rows.append({"variant": name, "dataset": dataset, "seed": seed,
                             "overrides": list(overrides), **summary})  # fmt: skip
                pos = summary["best_val_position_median_m"]
                ori = summary["best_val_orientation_median_deg"]
                print(
                    f"{model} {name:24s} {dataset:10s} seed {seed}: val {pos:.4f} m / "
                    f"{ori:.2f} deg, epoch {summary['best_epoch']}, "
                    f"{summary['train_seconds']:.0f} s",
                    flush=True,
                )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="+", default=list(DEFAULT_DATASETS))
    parser.add_argument(
        "--models", "--model", nargs="+", default=["posenet_googlenet"],
        help="conf/train/model presets; every variant is trained with each",
    )  # fmt: skip
    parser.add_argument("--normalised-dir", type=Path, default=ROOT / "data" / "normalised")
    parser.add_argument("--seeds", type=int, nargs="+", default=[42])
    parser.add_argument(
        "--variant", action="append", type=parse_variant, default=[],
        help="NAME=OVERRIDE;OVERRIDE... instead of the built-in variants (repeatable)",
    )  # fmt: skip
    parser.add_argument("--base", nargs="*", default=None, help="replace the base overrides")
    parser.add_argument("--work", type=Path, default=ROOT / "outputs" / "ablation")
    parser.add_argument("--out", type=Path, default=None, help="write the Markdown table here")
    parser.add_argument("--json", type=Path, default=None, help="write every run's summary here")
    args = parser.parse_args(argv)
    # The trainings run in the repository root: folders given relative to here, made absolute.
    args.work, args.normalised_dir = args.work.resolve(), args.normalised_dir.resolve()
    base = BASE if args.base is None else tuple(args.base)
    variants = dict(args.variant) or VARIANTS
    refs = {d: val_baselines(args.normalised_dir / d) for d in args.datasets}
    # The same for every model's table: the recipe, the code and the processor.
    context = f"base `{' '.join(base)}`; commit {git_commit(ROOT)}; {processor().describe()}"
    rows, text = [], ""
    for model in args.models:
        model_rows = ablate(model, variants, args, base)
        rows += model_rows
        header = (
            f"{model}, validation medians of the selected checkpoint (median over seeds "
            f"{args.seeds}); {context}"
        )
        text += header + "\n\n" + table(model_rows, args.datasets, refs) + "\n\n"
    text = text.rstrip("\n") + "\n"
    print("\n" + text)
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    if args.json:
        args.json.write_text(json.dumps({"refs": refs, "rows": rows}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
