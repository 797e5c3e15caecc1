"""The baselines verb: the baselines a regressor must beat, once per dataset.

``uwpose baselines NORMALISED --out DIR [--set KEY=VALUE]`` fits the mean pose and the
image retrievals of conf/baselines/default.yaml (a colour thumbnail; DenseVLAD, whose vocabulary
and whitening are learned) on the training split of a normalised dataset, answers every
held-out split (val, test, unexplored where present), and writes DIR atomically
(uwpose.baseline_format). ``uwpose evaluate baselines.dir=DIR`` reads it for every model.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from uwpose import baselines
from uwpose.atomic import atomic_dir, check_output_target
from uwpose.baseline_format import write_baselines
from uwpose.dataset import SPLITS
from uwpose.normalised import load_normalised

logger = logging.getLogger(__name__)

HELD_OUT = tuple(s for s in SPLITS if s != "train")


def fit_baselines(normalised: Path, out: Path, overrides: list[str]) -> dict[str, Any]:
    """Compute and write every baseline; returns split -> method -> median position (m)."""
    settings = baselines.settings(overrides)
    check_output_target(out, "--out", directory=True)
    data = load_normalised(normalised)
    train = data.split("train")
    splits = [s for s in HELD_OUT if data.has_split(s)]
    queries = {s: data.split(s).images for s in splits}
    answers = baselines.compute(train.images, train.poses, queries, settings)
    with atomic_dir(out) as tmp:
        write_baselines(
            tmp,
            dataset=str(data.stats["dataset"]),
            fingerprint=str(data.stats["source_fingerprint"]),
            settings=settings,
            answers=answers,
            query_ids={s: [f["id"] for f in data.split(s).frames] for s in splits},
            train_ids=[f["id"] for f in train.frames],
        )
    return {s: {m: _median_m(data.split(s).poses, a.poses) for m, a in by.items()}
            for s, by in answers.items()}  # fmt: skip


def _median_m(truth: Any, pred: Any) -> float:
    import numpy as np

    return float(np.median(np.linalg.norm(truth[:, :3] - pred[:, :3], axis=1)))


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "baselines",
        help="fit the mean-pose and retrieval baselines of a normalised dataset",
        description="Fit the baselines a pose regressor must beat on the training split of "
        "a normalised dataset: the mean pose, nearest-neighbour retrieval by a colour "
        "thumbnail, and DenseVLAD (dense RootSIFT, a k-means vocabulary, intra-normalised "
        "VLAD, PCA whitening). Answers every held-out split; `uwpose evaluate "
        "baselines.dir=OUT` reads the result for each model instead of refitting.",
    )
    parser.add_argument("normalised", type=Path, help="normalised dataset (output of normalise)")
    parser.add_argument("--out", type=Path, required=True, help="output folder (replaced whole)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of conf/baselines/default.yaml, e.g. densevlad.vocabulary=128 "
        "(repeatable)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    medians = fit_baselines(args.normalised, args.out, args.set)
    logger.info(f"baselines of {args.normalised} -> {args.out}")
    for split, by_method in medians.items():
        cells = ", ".join(f"{m} {v:.4f} m" for m, v in by_method.items())
        logger.info(f"  {split}: median position {cells}")
    return 0
