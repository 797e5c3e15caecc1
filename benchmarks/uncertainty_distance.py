"""Does the distance to the training data say when a pose regressor leaves its envelope?

The validation-scaled standard deviations (docs/uncertainty.md) hold on the test pass and
not on the unexplored one, where the errors grow and the predicted std does not. A common
remedy inflates the std with the distance from a query to the training set. This study
measures, per trained cell (models/<model>-<dataset>/best.ckpt with model.uncertainty, its
data/normalised/<dataset>), whether a distance or a spread could carry that:

- ``embedding``: Euclidean distance from the head's embedding of the query to the nearest
  training frame's embedding (the features the pose is read from);
- ``thumbnail``: the nearest-neighbour baseline's descriptor distance (a 32 x 32 colour
  thumbnail, unit norm: uwpose.baselines), independent of the network;
- ``dropout``: not a distance but the other common novelty signal, Monte Carlo dropout:
  the spread (norm of the per-axis std, metres) of the metric position over
  ``DROPOUT_SAMPLES`` passes of the head with its dropout on, the backbone's feature
  computed once (the demo's heads drop 10 % of the embedding; the backbones have none);
- ``ensemble``: where the project trained further seeds (``train.seeds``: the folders
  models/<model>-<dataset>-seed<N>), the disagreement of the cell's models: the norm of
  the per-axis std (metres) of their metric positions, the table's seed included. With
  seeds the cell also gets a ``mixture`` line: the seed ensemble as one model (Lakshminarayanan
  et al. 2017: the members' mean position, variance the mean of their calibrated variances
  plus the variance of their means, nothing fitted), its 2-sigma position coverage of
  validation / test / unexplored beside the table's model's, the same after refitting the
  mixture's variance scale on validation (as training scales a single model's), and the
  median position error of the table's model -> the ensemble mean on test and unexplored.

Columns, per cell and distance: the median distance of the test and unexplored frames
over that of validation (how much farther they lie); the rank correlation (Spearman)
between the distance and the position error over test and unexplored together (the
information is there); the slope of log(Mahalanobis radius of the position error) on
log(distance) over validation (what a calibration fitted on validation can learn); and the
2-sigma position coverage of validation / test / unexplored with the std as trained and
after inflating it by max(1, (d / median validation d) ^ slope) (nominal 95.45 %).

    python benchmarks/uncertainty_distance.py [--root .] [--cells posenet_googlenet-tank1]

Data-bound (it needs a reproduced project): run by hand, not in the test suite.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr

from uwpose import baselines, calibration
from uwpose.checkpoint import CROP, load_model
from uwpose.data import split_loader
from uwpose.machine import describe
from uwpose.normalised import load_normalised

PASSES = ("val", "test", "unexplored")
TWO_SIGMA = calibration.SIGMA_LEVELS["2sigma"]
DROPOUT_SAMPLES = 30
BATCH = 64
SEED_RUN = re.compile(r"-seed\d+$")  # a further seed's run folder (dvc.yaml train_seed)


@torch.no_grad()
def infer(model, data, split: str, crop: int) -> dict[str, np.ndarray]:
    """Metric position, quaternion, calibrated std, head embedding and the backbone's
    feature (float32, what the head reads) of each row of ``split``, in row order
    (evaluation's loader)."""
    parts: dict[str, list[np.ndarray]] = {"p": [], "q": [], "std": [], "embedding": []}
    features = []
    for batch in split_loader(data, split, crop, batch_size=BATCH):
        x = batch["image"]
        feature, _ = model.backbone(model._prepare(x), with_taps=False, spatial=model.head.spatial)
        position, quaternion, std = model.predict_metric_std(x)
        values = (position, quaternion, std, model.head.embed(feature))
        for key, value in zip(parts, values, strict=True):
            parts[key].append(value.double().numpy())
        features.append(feature.float().numpy())
    out = {key: np.concatenate(value) for key, value in parts.items()}
    return {**out, "feature": np.concatenate(features)}


@torch.no_grad()
def dropout_spread(model, features: np.ndarray) -> np.ndarray:
    """Per row of ``features`` (``infer``'s): the norm of the per-axis std (m) of the
    metric position over DROPOUT_SAMPLES head passes with dropout on."""
    torch.manual_seed(0)
    spreads = []
    for start in range(0, len(features), BATCH):
        feature = torch.from_numpy(features[start : start + BATCH])
        model.head.dropout.train()
        try:
            samples = torch.stack(
                [
                    model.denormalise(model.head.out(model.head.embed(feature))[0].float())
                    for _ in range(DROPOUT_SAMPLES)
                ]
            )
        finally:
            model.head.dropout.eval()
        spreads.append(samples.std(dim=0).norm(dim=1).numpy())
    return np.concatenate(spreads)


def nearest_distance(queries: np.ndarray, bank: np.ndarray) -> np.ndarray:
    """Euclidean distance from each query row to its nearest bank row."""
    squared = (queries**2).sum(1)[:, None] + (bank**2).sum(1)[None] - 2.0 * queries @ bank.T
    return np.sqrt(np.maximum(squared.min(axis=1), 0.0))


def position_m2(residual: np.ndarray, std: np.ndarray) -> np.ndarray:
    """The position group's Mahalanobis^2 of (N, 6) residuals under (N, 6) std."""
    return calibration.mahalanobis_sq(residual, std)["position"]


def coverage(residual: np.ndarray, std: np.ndarray) -> float:
    """The position group's 2-sigma coverage, as the report counts it."""
    return calibration.coverage(position_m2(residual, std), [TWO_SIGMA])[0]


def ensemble_spread(outputs: list[dict]) -> dict[str, np.ndarray]:
    """Per pass and row: the norm of the per-axis std (m) of the models' positions
    (``outputs``: per model its ``infer`` output per pass)."""
    return {
        split: np.linalg.norm(
            np.stack([o[split]["p"] for o in outputs]).std(axis=0, ddof=1), axis=1
        )
        for split in PASSES
    }


def mixture_line(outputs: list[dict], residual: dict, truth: dict) -> str:
    """The seed ensemble as one Gaussian per frame against the table's model (position).

    ``outputs``: per model (the table's first) its ``infer`` output per pass; ``residual``
    the table's model's (N, 6) residuals, ``truth`` the (N, 3) true positions per pass."""
    single, mixed, errors = [], [], []
    m2 = {}
    for split in PASSES:
        positions = np.stack([o[split]["p"] for o in outputs])
        variances = np.stack([o[split]["std"][:, :3] ** 2 for o in outputs])
        mean_error = positions.mean(axis=0) - truth[split]
        variance = variances.mean(axis=0) + positions.var(axis=0, ddof=1)
        m2[split] = (mean_error**2 / variance).sum(axis=1)
        single.append(coverage(residual[split], outputs[0][split]["std"]))
        mixed.append(calibration.coverage(m2[split], [TWO_SIGMA])[0])
        if split != "val":
            one = np.median(np.linalg.norm(residual[split][:, :3], axis=1))
            errors.append(
                f"{100 * one:.2f}->{100 * np.median(np.linalg.norm(mean_error, axis=1)):.2f}"
            )
    # refitted as training scales a single model's: mean Mahalanobis^2 per dof on val = 1
    scale = float(np.mean(m2["val"]) / 3)
    refit = "/".join(
        f"{100 * calibration.coverage(m2[s] / scale, [TWO_SIGMA])[0]:.0f}" for s in PASSES
    )
    cover = " ".join(f"{100 * a:3.0f}->{100 * b:3.0f}" for a, b in zip(single, mixed, strict=True))
    return (
        f"mixture   2-sigma % {cover}  refitted (x{scale:.2f}) {refit}"
        f"  median cm test, unexplored {', '.join(errors)}"
    )


def study_cell(model, data, distance_of: dict, members: list) -> list[str]:
    """One line per distance kind for one trained cell (``members``: its further seeds'
    models, for the ensemble row)."""
    crop = int(model.hparams["normalisation"][CROP])
    out = {split: infer(model, data, split, crop) for split in PASSES}
    residual, std = {}, {}
    for split in PASSES:
        truth = data.split(split).poses
        p, q = out[split]["p"], out[split]["q"]
        residual[split] = calibration.residuals(truth[:, :3], truth[:, 3:7], p, q)
        std[split] = out[split]["std"]
    bank = infer(model, data, "train", crop)["embedding"]
    distances = {"embedding": {s: nearest_distance(out[s]["embedding"], bank) for s in PASSES}}
    distances.update(distance_of)
    if model.head.dropout.p > 0:  # without dropout every pass gives the same pose
        distances["dropout"] = {s: dropout_spread(model, out[s]["feature"]) for s in PASSES}
    outputs = [out] + [{s: infer(m, data, s, crop) for s in PASSES} for m in members]
    if members:
        distances["ensemble"] = ensemble_spread(outputs)
    lines = []
    for kind, d in distances.items():
        ref = float(np.median(d["val"]))
        radius = np.sqrt(position_m2(residual["val"], std["val"]))
        slope = float(np.polyfit(np.log(d["val"]), np.log(radius), 1)[0])
        far = np.r_[d["test"], d["unexplored"]]
        error = np.concatenate([np.linalg.norm(residual[s][:, :3], axis=1) for s in PASSES[1:]])
        rho = float(spearmanr(far, error)[0])
        covered = []
        for split in PASSES:
            # The position std only: the rotation columns keep their own.
            inflate = np.ones_like(std[split])
            inflate[:, :3] = np.maximum(1.0, (d[split] / ref) ** max(slope, 0.0))[:, None]
            before, after = (
                coverage(residual[split], std[split]),
                coverage(residual[split], std[split] * inflate),
            )
            covered.append(f"{100 * before:3.0f}->{100 * after:3.0f}")
        ratios = f"{np.median(d['test']) / ref:5.2f} {np.median(d['unexplored']) / ref:5.2f}"
        lines.append(f"{kind:9s} {ratios} {rho:5.2f} {slope:6.2f}  {' '.join(covered)}")
    if members:
        truth = {s: data.split(s).poses[:, :3] for s in PASSES}
        lines.append(mixture_line(outputs, residual, truth))
    return lines


def thumbnail_distances(data) -> dict[str, np.ndarray]:
    describe_images, database = baselines.thumbnail_fit()(np.asarray(data.split("train").images))
    out = {}
    for split in PASSES:
        similarity = (describe_images(np.asarray(data.split(split).images)) @ database.T).max(1)
        out[split] = np.sqrt(np.maximum(2.0 - 2.0 * similarity, 0.0))  # unit rows: chord
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=Path("."), help="a reproduced project")
    parser.add_argument("--cells", nargs="*", help="model-dataset folders (default: all)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(describe())
    found = sorted((args.root / "models").glob("*/best.ckpt"))
    checkpoints = [c for c in found if not SEED_RUN.search(c.parent.name)]
    if args.cells:
        checkpoints = [c for c in checkpoints if c.parent.name in args.cells]
    if not checkpoints:
        print(f"no models/*/best.ckpt under {args.root}: run `make repro` first", file=sys.stderr)
        return 2
    print("cell / distance     test/val unexp/val rho slope  2-sigma % val test unexplored")
    thumbnails: dict[str, dict] = {}
    for checkpoint in checkpoints:
        dataset = checkpoint.parent.name.rsplit("-", 1)[1]
        model = load_model(checkpoint, torch.device("cpu")).eval()
        if not model.has_uncertainty:
            print(f"{checkpoint.parent.name}: no variance layer (model.uncertainty), skipped")
            continue
        data = load_normalised(args.root / "data/normalised" / dataset)
        if not data.has_split("unexplored"):
            print(f"{checkpoint.parent.name}: no unexplored pass, skipped")
            continue
        if dataset not in thumbnails:
            thumbnails[dataset] = thumbnail_distances(data)
        seeds = [c for c in found if c.parent.name.startswith(f"{checkpoint.parent.name}-seed")]
        members = [load_model(c, torch.device("cpu")).eval() for c in seeds]
        print(f"{checkpoint.parent.name}" + (f" (+{len(members)} seeds)" if members else ""))
        for line in study_cell(model, data, {"thumbnail": thumbnails[dataset]}, members):
            print(f"  {line}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
