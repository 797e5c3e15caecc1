"""The report stage: every evaluation's metrics.json -> reports/results.md.

``uwpose report --eval-dir reports/eval --unexplored-dir reports/eval-unexplored
--normalised-dir data/normalised --out reports/results.md`` reads
``<eval-dir>/<model>-<dataset>/metrics.json`` (the test pass, inside the training
envelope) and the same under ``--unexplored-dir`` (the pass outside it), and writes,
atomically, the seed paper's Table 1 layout for each pass (datasets x models, plus the
mean-pose, thumbnail and DenseVLAD retrieval baselines), the learning check (position against the
mean-position baseline; orientation against the mean orientation where the dataset
rotates), whether the best model beats retrieval, what the loss's beta means, the
paper's own Table 1 as a reference, details
(percentiles, accuracy, inference time), the figures, the MLflow run ids, the
dataset fingerprints and the git commit. A missing or unreadable evaluation is a
"not run" cell, never a crash.

Models trained with further seeds (params.yaml ``train.seeds``) are evaluated into
``<eval-dir>/<model>-<dataset>-seed<seed>/``; the report shows their spread beside the
main table's seed (``train.seed``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median
from typing import Any

from uwpose.atomic import atomic_file, read_json, read_yaml, write_json
from uwpose.calibration import CALIBRATED_2SIGMA, is_calibrated
from uwpose.calibration import GROUPS as CALIBRATION_GROUPS
from uwpose.config import project_root
from uwpose.errors import ConfigError
from uwpose.geometry import metre_equivalent_deg
from uwpose.markdown import NOT_RUN, relative_link, table
from uwpose.tracking import git_commit

logger = logging.getLogger(__name__)

# Table 1 of Peng et al. 2024: row and column keys and labels, in the paper's order.
DATASETS = {
    "simulator": "Simulator",
    "tank1": "Tank 1",
    "tank2": "Tank 2",
    "tank1_aug": "Tank 1 (Augmented)",
}
MODELS = {
    "posenet_googlenet": "Baseline model (GoogLeNet)",
    "posenet_resnet50": "with ResNet-50",
    "poselstm_resnet50": "with LSTM",
}
BASELINES = {
    "mean_pose": "Mean pose (train)",
    "nearest_neighbour": "Nearest neighbour (thumbnail)",
    "densevlad": "DenseVLAD retrieval",
}
RETRIEVALS = {"nearest_neighbour": "thumbnail", "densevlad": "DenseVLAD"}  # image retrieval
# The paper's Table 1 (mean position m, mean orientation deg), transcribed from
# the paper's results table; None = "NA" there.
PAPER_TABLE1: dict[str, dict[str, tuple[float, float] | None]] = {
    "simulator": {
        "posenet_googlenet": (0.0891, 2.91),
        "posenet_resnet50": (0.0657, 2.15),
        "poselstm_resnet50": (0.0624, 2.06),
    },
    "tank1": {
        "posenet_googlenet": (0.0427, 1.29),
        "posenet_resnet50": (0.0507, 1.17),
        "poselstm_resnet50": (0.0340, 0.786),
    },
    "tank2": {
        "posenet_googlenet": (0.0464, 1.42),
        "posenet_resnet50": (0.107, 2.18),
        "poselstm_resnet50": (0.0649, 1.45),
    },
    "tank1_aug": {
        "posenet_googlenet": None,
        "posenet_resnet50": (0.0234, 4.71),
        "poselstm_resnet50": (0.0406, 0.568),
    },
}
# A model has learned its position when its median is below a third of the mean-position
# baseline's, and its orientation when below half of the mean orientation's, checked where
# the dataset rotates: where the mean orientation is already within a few degrees (the
# tracker's noise in a translation-only pass), there is little rotation to learn.
LEARNING_FRACTION = 1.0 / 3.0
ORIENTATION_FRACTION = 0.5
ROTATING_MIN_DEG = 5.0  # mean-orientation baseline median from which a dataset rotates
FIGURES = ("trajectory.png", "error_cdf.png", "error_time.png")


@dataclass
class Results:
    """What the report is made of: metrics per (model, dataset) and what was missing."""

    eval_dir: Path
    datasets: list[str]
    models: list[str]
    metrics: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    labels: dict[str, str] = field(default_factory=lambda: dict(DATASETS))
    unexplored: Results | None = None  # the same models on the unexplored pass
    seed: int | None = None  # the main table's training seed (params.yaml train.seed)
    extra_seeds: list[int] = field(default_factory=list)  # train.seeds
    by_seed: dict[tuple[str, str, int], dict[str, Any]] = field(default_factory=dict)

    def label(self, dataset: str) -> str:
        return self.labels.get(dataset, dataset)

    def get(self, model: str, dataset: str) -> dict[str, Any] | None:
        return self.metrics.get((model, dataset))

    def baselines(self, dataset: str) -> dict[str, Any]:
        """The dataset's baselines (identical in every model's evaluation): the first found."""
        for model in self.models:
            found = (self.get(model, dataset) or {}).get("baselines")
            if found:
                return found
        return {}


def _valid_metrics(data: Any) -> bool:
    try:
        return all(
            isinstance(data[k]["mean"], float | int) and isinstance(data[k]["median"], float | int)
            for k in ("position_error_m", "orientation_error_deg")
        )
    except (KeyError, TypeError):
        return False


def seed_run_name(model: str, dataset: str, seed: int) -> str:
    """The folder of a further-seed run under models/ and the eval dir (as in dvc.yaml)."""
    return f"{model}-{dataset}-seed{seed}"


def _read_metrics(path: Path, problems: list[str]) -> dict[str, Any] | None:
    """One evaluation's metrics, or None (missing, skipped, or unreadable: said in problems)."""
    if not path.is_file():
        return None
    try:
        data = read_json(path)
    except (OSError, ValueError) as exc:
        problems.append(f"{path}: unreadable ({exc}); shown as {NOT_RUN}")
        return None
    if data.get("skipped"):  # the dataset has no such pass (evaluate said so)
        return None
    if not _valid_metrics(data):
        problems.append(
            f"{path}: no numeric position_error_m / orientation_error_deg mean and "
            f"median; shown as {NOT_RUN}"
        )
        return None
    return data


def load_results(
    eval_dir: Path,
    datasets: Sequence[str],
    models: Sequence[str],
    labels: dict[str, str] | None = None,
    unexplored_dir: Path | None = None,
    seed: int | None = None,
    extra_seeds: Sequence[int] = (),
) -> Results:
    results = Results(Path(eval_dir), list(datasets), list(models), seed=seed)
    results.extra_seeds = [s for s in dict.fromkeys(extra_seeds) if s != seed]
    results.labels.update(labels or {})
    for dataset in datasets:
        for model in models:
            path = results.eval_dir / f"{model}-{dataset}" / "metrics.json"
            if (data := _read_metrics(path, results.problems)) is not None:
                results.metrics[(model, dataset)] = data
            for extra in results.extra_seeds:
                path = results.eval_dir / seed_run_name(model, dataset, extra) / "metrics.json"
                if (data := _read_metrics(path, results.problems)) is not None:
                    results.by_seed[(model, dataset, extra)] = data
    if unexplored_dir is not None:
        results.unexplored = load_results(unexplored_dir, datasets, models, labels)
        results.problems += results.unexplored.problems
    return results


def fmt(value: float | None, unit: str) -> str:
    if value is None:
        return "?"
    return f"{value:.3g}{'°' if unit == 'deg' else ' ' + unit}"


def cell(block: dict[str, Any] | None) -> str:
    """'mean m, mean deg (median m, median deg)' of a metrics or baseline block."""
    if not block:
        return NOT_RUN
    pos, ori = block["position_error_m"], block["orientation_error_deg"]
    return (
        f"{fmt(pos['mean'], 'm')}, {fmt(ori['mean'], 'deg')} "
        f"(median {fmt(pos['median'], 'm')}, {fmt(ori['median'], 'deg')})"
    )


def _label(key: str, labels: dict[str, str]) -> str:
    return labels.get(key, key)


def unexplored_lines(results: Results) -> list[str]:
    """The unexplored pass's table, or why there is none."""
    extra = results.unexplored
    if extra is None or not extra.metrics:
        return ["_No unexplored-pass evaluation found._"]
    return main_table(extra)


def main_table(results: Results) -> list[str]:
    header = ["Dataset", *(_label(m, MODELS) for m in results.models), *BASELINES.values()]
    rows = []
    for dataset in results.datasets:
        base = results.baselines(dataset)
        row = [results.label(dataset)]
        row += [cell(results.get(m, dataset)) for m in results.models]
        row += [cell(base.get(b)) for b in BASELINES]
        rows.append(row)
    return table(header, rows)


def _verdicts(results: Results, dataset: str, key: str, limit: float, unit: str) -> str:
    parts = []
    for model in results.models:
        block = results.get(model, dataset)
        if block is None:
            parts.append(f"{model} {NOT_RUN}")
            continue
        median = block[key]["median"]
        parts.append(f"{model} {fmt(median, unit)} {'below' if median < limit else 'NOT below'}")
    return "; ".join(parts)


def _limits(results: Results, dataset: str) -> tuple[float, float | None] | None:
    """(position limit m, orientation limit deg or None where the dataset hardly rotates)."""
    base = results.baselines(dataset).get("mean_pose")
    if not base:
        return None
    ori_base = base["orientation_error_deg"]["median"]
    ori_limit = ori_base * ORIENTATION_FRACTION if ori_base >= ROTATING_MIN_DEG else None
    return base["position_error_m"]["median"] * LEARNING_FRACTION, ori_limit


def learning_lines(results: Results) -> list[str]:
    """Per dataset: the position and orientation checks, and each model's verdict."""
    lines = []
    for dataset in results.datasets:
        limits = _limits(results, dataset)
        label = results.label(dataset)
        if limits is None:
            lines.append(f"- **{label}**: mean-pose baseline {NOT_RUN}.")
            continue
        pos_limit, ori_limit = limits
        base = results.baselines(dataset)["mean_pose"]
        pos_base = base["position_error_m"]["median"]
        ori_base = base["orientation_error_deg"]["median"]
        lines.append(
            f"- **{label}**, position: mean-position baseline median {fmt(pos_base, 'm')}, a "
            f"third is {fmt(pos_limit, 'm')}; "
            + _verdicts(results, dataset, "position_error_m", pos_limit, "m")
            + "."
        )
        if ori_limit is not None:  # the dataset rotates
            lines.append(
                f"  Orientation: mean-orientation baseline median {fmt(ori_base, 'deg')}, half "
                f"is {fmt(ori_limit, 'deg')}; "
                + _verdicts(results, dataset, "orientation_error_deg", ori_limit, "deg")
                + "."
            )
        else:
            lines.append(
                f"  Orientation: not checked, the dataset hardly rotates (mean-orientation "
                f"baseline median {fmt(ori_base, 'deg')}, under {ROTATING_MIN_DEG:g}°)."
            )
    return lines


def _learned(block: dict[str, Any], limits: tuple[float, float | None]) -> bool:
    pos_limit, ori_limit = limits
    if block["position_error_m"]["median"] >= pos_limit:
        return False
    return ori_limit is None or block["orientation_error_deg"]["median"] < ori_limit


def _spread_cell(blocks: list[dict[str, Any]], limits: tuple[float, float | None] | None) -> str:
    """'median pos (lowest-highest), median ori (lowest-highest); learned k/n' over seeds."""
    if not blocks:
        return NOT_RUN
    pos = [b["position_error_m"]["median"] for b in blocks]
    ori = [b["orientation_error_deg"]["median"] for b in blocks]
    text = (
        f"{fmt(median(pos), 'm')} ({fmt(min(pos), 'm')} to {fmt(max(pos), 'm')}), "
        f"{fmt(median(ori), 'deg')} ({fmt(min(ori), 'deg')} to {fmt(max(ori), 'deg')})"
    )
    if limits is not None:
        text += f"; learned {sum(_learned(b, limits) for b in blocks)}/{len(blocks)}"
    return text


def spread_lines(results: Results) -> list[str]:
    """Per model and dataset: the test medians over every training seed (main + further)."""
    if not results.extra_seeds:
        main = "the main table's" if results.seed is None else f"seed {results.seed}"
        return [
            f"_One training seed ({main}); list further seeds under `train.seeds` in "
            "params.yaml to see the spread._"
        ]
    header = ["Dataset", *(_label(m, MODELS) for m in results.models)]
    rows = []
    for dataset in results.datasets:
        limits = _limits(results, dataset)
        row = [results.label(dataset)]
        for model in results.models:
            blocks = [b for b in [results.get(model, dataset)] if b]
            blocks += [
                b for s in results.extra_seeds if (b := results.by_seed.get((model, dataset, s)))
            ]
            row.append(_spread_cell(blocks, limits))
        rows.append(row)
    return table(header, rows)


def _seed_names(results: Results) -> str:
    names = ["the main table's"] if results.seed is None else [str(results.seed)]
    return ", ".join(names + [str(s) for s in results.extra_seeds])


def retrieval_lines(results: Results) -> list[str]:
    """Per dataset: does the best model (lowest median position) beat the best retrieval?"""
    lines = []
    for dataset in results.datasets:
        found = {k: b for k, b in results.baselines(dataset).items() if k in RETRIEVALS}
        ran = [(m, b) for m in results.models if (b := results.get(m, dataset))]
        if not found or not ran:
            continue
        model, block = min(ran, key=lambda mb: mb[1]["position_error_m"]["median"])
        best = min(found, key=lambda k: found[k]["position_error_m"]["median"])
        ours = block["position_error_m"]["median"]
        theirs = found[best]["position_error_m"]["median"]
        verdict = f"beats it by {theirs / ours:.2f}x" if ours < theirs else "does NOT beat it"
        each = ", ".join(
            f"{RETRIEVALS[k]} {fmt(b['position_error_m']['median'], 'm')}" for k, b in found.items()
        )
        lines.append(
            f"- **{results.label(dataset)}**: best model {model} {fmt(ours, 'm')} against the "
            f"best retrieval's {fmt(theirs, 'm')} ({each}; median position): {verdict}."
        )
    return lines


def beta_in_words(beta: float) -> str:
    """What a metric-loss beta trades: per centimetre, and per metre where a turn can."""
    per_cm = f"{metre_equivalent_deg(beta, 0.01):.3g}°"
    per_m = metre_equivalent_deg(beta)
    metre = (
        f"1 m as much as {per_m:.3g}°"
        if per_m < 180.0
        else f"1 m more than any rotation (180° costs as much as {beta * math.sqrt(2):.2g} m)"
    )
    return (
        f"- beta {beta:g} on metres: 1 cm of position error costs as much as {per_cm} of "
        f"orientation error, {metre}."
    )


def beta_lines(results: Results) -> list[str]:
    """What the loss weight meant for the models in the table."""
    seen = sorted({(str(b.get("position_units", "normalised")), b.get("beta"))
                   for b in results.metrics.values()}, key=str)  # fmt: skip
    lines = []
    for units, beta in seen:
        if beta is None:
            lines.append("- learned weights (Kendall and Cipolla): no fixed beta.")
        elif units == "metric":
            lines.append(beta_in_words(float(beta)))
        else:
            lines.append(
                f"- beta {float(beta):g} on normalised positions (`loss=paper`): one unit is "
                f"half of each axis's training range, so 1 m means a different angle on every "
                f"dataset and axis."
            )
    return lines


def paper_table(models: Sequence[str]) -> list[str]:
    header = ["Dataset", *(_label(m, MODELS) for m in models)]
    rows = []
    for dataset, label in DATASETS.items():
        values = [PAPER_TABLE1[dataset].get(m) for m in models]
        rows.append([label, *(f"{v[0]:g} m, {v[1]:g}°" if v else "NA" for v in values)])
    return table(header, rows)


def details_table(results: Results) -> list[str]:
    thresholds: list[str] = []
    for block in results.metrics.values():
        thresholds += [k for k in block.get("accuracy", {}) if k not in thresholds]
    header = ["Dataset", "Model", "n", "RMSE position", "p90 position", "p90 orientation"]
    header += [f"within {t.replace('_', ' / ')}" for t in thresholds] + ["ms / image"]
    rows = []
    for dataset in results.datasets:
        entries = [(m, results.get(m, dataset)) for m in results.models]
        entries += [(BASELINES[b], blk) for b, blk in results.baselines(dataset).items()]
        for name, block in entries:
            if block is None:
                continue
            accuracy = block.get("accuracy", {})
            ms = block.get("inference_ms_per_image")
            rows.append(
                [results.label(dataset), _label(name, MODELS), str(block.get("n", "?"))]
                + [fmt(block["position_error_m"].get("rmse"), "m")]  # evo's APE figure
                + [fmt(block["position_error_m"].get("p90"), "m")]
                + [fmt(block["orientation_error_deg"].get("p90"), "deg")]
                + [f"{accuracy[t]['fraction']:.1%}" if t in accuracy else "-" for t in thresholds]
                + [f"{ms:.2f}" if isinstance(ms, float | int) else "-"]
            )
    return table(header, rows) if rows else [f"_No evaluation found in {results.eval_dir}._"]


def figure_lines(results: Results, out: Path) -> list[str]:
    lines = []
    for dataset in results.datasets:
        models = [m for m in results.models if results.get(m, dataset) is not None]
        if not models:
            continue
        lines += [f"### {results.label(dataset)}", ""]
        rows = []
        for figure in FIGURES:
            row = [figure.removesuffix(".png").replace("_", " ")]
            for model in models:
                path = results.eval_dir / f"{model}-{dataset}" / figure
                link = f"![{model} {figure}]({relative_link(path, out)})"
                row.append(link if path.is_file() else NOT_RUN)
            rows.append(row)
        lines += table(["", *(_label(m, MODELS) for m in models)], rows) + [""]
    return lines or ["_No figures: no evaluation found._"]


def provenance_lines(results: Results, normalised_dir: Path | None) -> list[str]:
    header = ["Dataset", "Model", "MLflow run id", "checkpoint", "dataset fingerprint"]
    rows = []
    for dataset in results.datasets:
        expected = _fingerprint(normalised_dir, dataset) if normalised_dir else None
        for model in results.models:
            block = results.get(model, dataset)
            if block is None:
                continue
            found = block.get("dataset_fingerprint") or "?"
            if expected and found != expected:
                found += f" (STALE: normalised data now {expected})"
            rows.append(
                [dataset, model, f"`{block.get('mlflow_run_id') or '-'}`"]
                + [f"`{block.get('checkpoint', '?')}`", f"`{found}`"]
            )
    lines = table(header, rows) if rows else []
    if normalised_dir:
        lines += ["", "Normalised datasets:", ""]
        for dataset in results.datasets:
            lines.append(
                f"- {dataset}: fingerprint `{_fingerprint(normalised_dir, dataset) or 'missing'}`"
            )
    return lines


def _fingerprint(normalised_dir: Path, dataset: str) -> str | None:
    try:
        return read_json(normalised_dir / dataset / "stats.json").get("source_fingerprint")
    except (OSError, ValueError, AttributeError):
        return None


def _tracking_lines(results: Results) -> list[str]:
    uris = sorted({str(b["mlflow_tracking_uri"]) for b in results.metrics.values()
                   if b.get("mlflow_tracking_uri")})  # fmt: skip
    return [
        f"- MLflow tracking URI: `{uri}` (`mlflow ui --backend-store-uri {uri}`)" for uri in uris
    ]


# --- fusion with the vehicle's sensors (uwpose fuse: reports/fuse, reports/fuse-unexplored)

FUSION_INTRO = (
    "Each model's poses fused with the vehicle's IMU, depth sensor and DVL by `uwpose fuse` "
    "(docs/fusion.md): causal, as on the vehicle, each pose under its predicted covariance or "
    "that of the validation residuals, outliers gated by chi-square. Median position and "
    "orientation error of the raw and the fused poses over the same frames, and the change "
    "of the 90th percentile (position / orientation; negative: fusion lowered it)."
)


def read_fusion(folder: Path | None, name: str) -> dict[str, Any] | str | None:
    """One fusion's metrics.json; the reason where fusion was skipped; None if absent or
    unreadable."""
    if folder is None:
        return None
    path = Path(folder) / name / "metrics.json"
    try:
        data = read_json(path)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    if data.get("skipped"):
        return "skipped"
    try:
        for block in ("raw", "fused"):
            for key in ("position_error_m", "orientation_error_deg"):
                float(data[block][key]["median"])
        return data
    except (KeyError, TypeError, ValueError):
        return None


def _medians(block: dict[str, Any]) -> str:
    pos, ori = block["position_error_m"]["median"], block["orientation_error_deg"]["median"]
    return f"{fmt(pos, 'm')}, {fmt(ori, 'deg')}"


def _p90_change(data: dict[str, Any]) -> str:
    change = data.get("change_percent") or {}
    try:
        pos, ori = (change[k]["p90"] for k in ("position_error_m", "orientation_error_deg"))
        return f"{pos:+.0f} % / {ori:+.0f} %"
    except (KeyError, TypeError):
        return "?"


def fusion_cells(data: dict[str, Any] | str | None) -> list[str]:
    """Raw median, fused median, p90 change of one fusion (or why there is none)."""
    if data is None:
        return [NOT_RUN] * 3
    if isinstance(data, str):
        return ["no sensors or no such pass (fusion skipped)", "", ""]
    return [_medians(data["raw"]), _medians(data["fused"]), _p90_change(data)]


def fusion_lines(results: Results, fuse_dir: Path | None, unexplored_dir: Path | None) -> list[str]:
    """The fusion table: per dataset and model, test and unexplored pass side by side."""
    header = ["Dataset", "Model", "test raw", "test fused", "test p90 change"]
    header += ["unexplored raw", "unexplored fused", "unexplored p90 change"]
    rows = []
    for dataset in results.datasets:
        for model in results.models:
            name = f"{model}-{dataset}"
            test, extra = read_fusion(fuse_dir, name), read_fusion(unexplored_dir, name)
            if test is None and extra is None:
                continue
            row = [results.label(dataset), _label(model, MODELS)]
            rows.append(row + fusion_cells(test) + fusion_cells(extra))
    return table(header, rows) if rows else ["_No fusion found._"]


def render(
    results: Results,
    out: Path,
    normalised_dir: Path | None,
    commit: str,
    fusion: list[str] | None = None,
) -> str:
    lines = [
        "# uwpose results",
        "",
        "Test-split errors of each model and baseline: mean position error (m) and mean "
        "orientation error (°), medians in brackets (docs/architecture.md, Errors). Layout of "
        "Table 1 of Peng et al. 2024. Baselines use the training split only: the mean pose, "
        "and the pose of the nearest training image by image retrieval: a colour thumbnail, and "
        "DenseVLAD (dense RootSIFT, a vocabulary and PCA whitening learned on the training "
        "split).",
        "",
        *main_table(results),
        "",
        "## Unexplored pass",
        "",
        "The same models on each scenario's `unexplored` pass: flown outside the training "
        "envelope (other heights in tank 1, stations never trained on in tank 2, a 20 % "
        "larger radius around the pipe). Read by evaluation only, like the test pass.",
        "",
        *unexplored_lines(results),
        "",
        *(
            ["## Fusion with the vehicle's sensors", "", FUSION_INTRO, "", *fusion, ""]
            if fusion
            else []
        ),
        "## Learning check (test pass)",
        "",
        "A model has learned its position when its median position error is below a "
        f"third of the mean-position baseline's median, and its orientation when its median "
        f"is below half of the mean orientation's (checked where the dataset rotates: a "
        f"mean-orientation median of {ROTATING_MIN_DEG:g}° or more).",
        "",
        *learning_lines(results),
        "",
        "## Against retrieval",
        "",
        "A regressor that does not beat image retrieval has learned a lookup table of its "
        "training images, not more (Sattler et al., CVPR 2019, who compared with DenseVLAD). "
        "The best model against the better of the two retrieval baselines:",
        "",
        *(retrieval_lines(results) or ["_No model and baseline to compare._"]),
        "",
        "## Seed spread (test pass)",
        "",
        f"Median errors over the training seeds ({_seed_names(results)}): the median over "
        "seeds, the lowest and highest in brackets, and how many seeds pass the learning "
        "check above.",
        "",
        *spread_lines(results),
        "",
        "## Loss weight",
        "",
        "L = ||p - p_hat|| + beta ||q - q_hat||; for unit quaternions ||q - q_hat|| = "
        "2 sin(theta / 4), theta the angle between them.",
        "",
        *(beta_lines(results) or ["_No evaluation found._"]),
        "",
        *calibration_lines(results),
        "",
        "## Seed paper, Table 1 (reference)",
        "",
        "Mean errors as published by Peng et al. 2024, measured on the paper's own data "
        "(a real ROV in a real tank; its simulator). A reference, not a like-for-like "
        "comparison: the rows above come from uwpose's built-in synthetic recordings.",
        "",
        *paper_table(results.models),
        "",
        "## Details",
        "",
        *details_table(results),
        "",
        "## Figures",
        "",
        *figure_lines(results, out),
        "",
        "## Provenance",
        "",
        f"- git commit: `{commit}`",
        f"- evaluations: `{relative_link(results.eval_dir, out)}/` (relative to this file)",
        *_tracking_lines(results),
        "",
        *provenance_lines(results, normalised_dir),
    ]
    if results.problems:
        lines += ["", "## Problems", "", *(f"- {p}" for p in results.problems)]
    return "\n".join(lines) + "\n"


def _headline(block: dict[str, Any]) -> dict[str, float]:
    pos, ori = block["position_error_m"], block["orientation_error_deg"]
    return {
        "position_mean_m": pos["mean"],
        "position_median_m": pos["median"],
        "orientation_mean_deg": ori["mean"],
        "orientation_median_deg": ori["median"],
    }


def summary_metrics(results: Results) -> dict[str, dict[str, dict[str, float]]]:
    """{dataset: {model or baseline: headline errors}} of the cells that ran (DVC metrics);
    the unexplored pass under ``<dataset>_unexplored``."""
    summary: dict[str, dict[str, dict[str, float]]] = {}
    for dataset in results.datasets:
        cells = {m: _headline(b) for m in results.models if (b := results.get(m, dataset))}
        cells |= {f"baseline_{k}": _headline(b) for k, b in results.baselines(dataset).items()}
        if cells:
            summary[dataset] = cells
    if results.unexplored is not None:
        extra = summary_metrics(results.unexplored)
        summary |= {f"{dataset}_unexplored": cells for dataset, cells in extra.items()}
    return summary


def write_report(
    eval_dir: Path,
    out: Path,
    normalised_dir: Path | None = None,
    datasets: Sequence[str] = tuple(DATASETS),
    models: Sequence[str] = tuple(MODELS),
    metrics_out: Path | None = None,
    labels: dict[str, str] | None = None,
    unexplored_dir: Path | None = None,
    seed: int | None = None,
    extra_seeds: Sequence[int] = (),
    fuse_dirs: tuple[Path | None, Path | None] = (None, None),
) -> Results:
    """Write results.md (and, if asked, the headline numbers as JSON for `dvc metrics`);
    ``fuse_dirs``: the fusions of the test and the unexplored pass (uwpose fuse)."""
    results = load_results(
        eval_dir, datasets, models, labels, unexplored_dir, seed=seed, extra_seeds=extra_seeds
    )
    fusion = fusion_lines(results, *fuse_dirs) if any(fuse_dirs) else None
    text = render(results, out, normalised_dir, git_commit(project_root()), fusion)
    if metrics_out is not None:
        write_json(metrics_out, summary_metrics(results))
    with atomic_file(out) as handle:
        handle.write(text)
    return results


def _names(value: Any, path: Path, key: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{path}, field '{key}': expected a list of names, got {value!r}")
    return value


def read_params(path: Path) -> tuple[list[str], list[str], dict[str, str]]:
    """Datasets, models and own-recording labels (``recordings.<name>.label``) of params.yaml."""
    params = read_yaml(path) or {}
    if not isinstance(params, dict):
        raise ConfigError(f"{path}: expected a mapping of parameters, got {params!r}")
    recordings = params.get("recordings") or {}
    if not isinstance(recordings, dict):
        raise ConfigError(f"{path}, field 'recordings': expected a mapping, got {recordings!r}")
    labels = {}
    for name, entry in recordings.items():
        label = entry.get("label") if isinstance(entry, dict) else None
        if label is not None and not isinstance(label, str):
            raise ConfigError(
                f"{path}, field 'recordings.{name}.label': expected text, got {label!r}"
            )
        labels[str(name)] = label or str(name)
    datasets = _names(params.get("datasets"), path, "datasets")
    return datasets, _names(params.get("models"), path, "models"), labels


def read_seeds(path: Path) -> tuple[int | None, list[int]]:
    """params.yaml's ``train.seed`` (the main table's) and ``train.seeds`` (further ones)."""
    train = (read_yaml(path) or {}).get("train") or {}
    seed, extra = train.get("seed"), train.get("seeds") or []
    if seed is not None and not isinstance(seed, int):
        raise ConfigError(f"{path}, field 'train.seed': expected an integer, got {seed!r}")
    if not isinstance(extra, list) or not all(isinstance(s, int) for s in extra):
        raise ConfigError(
            f"{path}, field 'train.seeds': expected a list of integers, got {extra!r}"
        )
    return seed, extra


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "report",
        help="collect evaluations into reports/results.md",
        description="Write the results report: the seed paper's Table 1 layout (datasets x "
        "models, plus mean-pose and two retrieval baselines), the learning check, the "
        "paper's published numbers as a reference, figures, MLflow run ids, dataset "
        "fingerprints and the git commit. Missing evaluations are shown as 'not run'.",
    )
    root = project_root()
    parser.add_argument("--eval-dir", type=Path, default=root / "reports" / "eval")
    parser.add_argument(
        "--unexplored-dir",
        type=Path,
        default=None,
        help="evaluations of the unexplored pass (dvc.yaml: reports/eval-unexplored)",
    )
    parser.add_argument(
        "--fuse-dir",
        type=Path,
        default=None,
        help="fusions of the test pass (uwpose fuse; dvc.yaml: reports/fuse)",
    )
    parser.add_argument(
        "--fuse-unexplored-dir",
        type=Path,
        default=None,
        help="fusions of the unexplored pass (dvc.yaml: reports/fuse-unexplored)",
    )
    parser.add_argument("--normalised-dir", type=Path, default=root / "data" / "normalised")
    parser.add_argument("--out", type=Path, default=root / "reports" / "results.md")
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS), metavar="DATASET")
    parser.add_argument("--models", nargs="+", default=list(MODELS), metavar="MODEL")
    parser.add_argument(
        "--params",
        type=Path,
        default=None,
        help="take the datasets, models, own recordings' labels (recordings.<name>.label) "
        "and training seeds (train.seed, train.seeds) from this DVC params file instead of "
        "--datasets / --models",
    )
    parser.add_argument(
        "--metrics-out",
        type=Path,
        default=None,
        help="also write the table's mean/median errors as JSON (for `dvc metrics show`)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    labels: dict[str, str] = {}
    seed, extra_seeds = None, []
    if args.params is not None:
        args.datasets, args.models, labels = read_params(args.params)
        seed, extra_seeds = read_seeds(args.params)
    results = write_report(
        args.eval_dir,
        args.out,
        args.normalised_dir,
        args.datasets,
        args.models,
        args.metrics_out,
        labels,
        args.unexplored_dir,
        seed,
        extra_seeds,
        (args.fuse_dir, args.fuse_unexplored_dir),
    )
    cells = len(results.datasets) * len(results.models)
    logger.info(f"wrote {args.out}: {len(results.metrics)} of {cells} cells")
    for problem in results.problems:
        logger.warning(problem)
    return 0


def _calibration_cell(block: dict[str, Any]) -> list[str]:
    """2-sigma coverage (%) and mean NLL of one group of metrics.json's calibration, the
    constant-std baseline's NLL in brackets where the evaluation has it."""
    nll = f"{block['nll_mean']:.2f}"
    if block.get("constant"):
        nll += f" ({block['constant']['nll_mean']:.2f})"
    return [f"{100 * block['coverage']['2sigma']:.1f} %", nll]


def _slopes_cell(report: dict[str, Any]) -> str:
    """The validation slopes on the log variances, position / rotation ("-" for a
    checkpoint calibrated by a scale alone)."""
    affine = report.get("log_affine")
    if not affine:
        return "-"
    return " / ".join(f"{affine[g]['slope']:.2f}" for g in CALIBRATION_GROUPS)


# An NLL within this of the constant baseline's is a tie (the table prints two decimals):
# a validation slope of 0 gives the constant itself, up to the fit's tolerance.
NLL_TIE = 0.005


def constant_baseline_counts(results: Results) -> dict[str, tuple[int, int, int]]:
    """Per group, (test rows whose per-frame std have a lower NLL than the constant
    baseline's by more than ``NLL_TIE``, rows within it, test rows with the baseline)."""
    counts = {g: [0, 0, 0] for g in CALIBRATION_GROUPS}
    for dataset in results.datasets:
        for model in results.models:
            report = (results.get(model, dataset) or {}).get("calibration") or {}
            for g in CALIBRATION_GROUPS:
                constant = (report.get(g) or {}).get("constant")
                if constant:
                    lead = constant["nll_mean"] - report[g]["nll_mean"]
                    counts[g][0] += int(lead > NLL_TIE)
                    counts[g][1] += int(abs(lead) <= NLL_TIE)
                    counts[g][2] += 1
    return {g: (better, tied, n) for g, (better, tied, n) in counts.items()}


def _calibration_verdict(report: dict[str, Any]) -> str:
    low, high = CALIBRATED_2SIGMA
    bad = [g for g in CALIBRATION_GROUPS if not is_calibrated(report[g]["coverage"]["2sigma"])]
    if not bad:
        return "calibrated"
    return (
        f"not calibrated ({' and '.join(bad)}: 2-sigma coverage outside "
        f"{100 * low:g}-{100 * high:g} %)"
    )


def calibration_rows(results: Results, pass_name: str) -> list[list[str]]:
    """One row per dataset x model whose evaluation reports predicted uncertainty."""
    rows = []
    for dataset in results.datasets:
        for model in results.models:
            report = (results.get(model, dataset) or {}).get("calibration")
            if not report:
                continue
            cells = [results.label(dataset), model, pass_name]
            for group in CALIBRATION_GROUPS:
                cells += _calibration_cell(report[group])
            rows.append([*cells, _slopes_cell(report), _calibration_verdict(report)])
    return rows


def calibration_lines(results: Results) -> list[str]:
    """The "Predicted uncertainty" section: 2-sigma coverage and NLL per dataset x model,
    test and unexplored passes, with the verdict of uwpose.calibration.CALIBRATED_2SIGMA."""
    low, high = CALIBRATED_2SIGMA
    lines = [
        "## Predicted uncertainty",
        "",
        "Each model's predicted standard deviations (calibrated on the validation split) "
        "against its errors: the fraction of frames inside the predicted 2-sigma region "
        "(Mahalanobis^2 below the chi-square(3) quantile of 0.9545; nominal 95.45 %) and the "
        "mean Gaussian negative log-likelihood per frame (3 dof, metres and radians), for "
        f"position and rotation. Outside {100 * low:g}-{100 * high:g} % the uncertainty is "
        "not calibrated there (docs/uncertainty.md). In brackets, the NLL of the honest "
        "baseline: one constant std per group, fitted on the same validation frames; a "
        "per-frame std whose NLL is not below it tells a filter nothing a fixed covariance "
        "would not. The slopes (position / rotation) are how much of the per-frame "
        "variation the validation fit kept: calibrated log variance = shift + slope x "
        "raw log variance, 1 keeping it all, 0 leaving the constant.",
        "",
    ]
    rows = calibration_rows(results, "test")
    if results.unexplored is not None:
        rows += calibration_rows(results.unexplored, "unexplored")
    if not rows:
        return [*lines, "_No evaluation reports predicted uncertainty._"]
    counts = constant_baseline_counts(results)
    if any(n for *_, n in counts.values()):
        lines += [
            "On the test pass the per-frame std beat the constant baseline's NLL for "
            + " and for ".join(
                f"{g} in {b} of {n}" + (f" ({t} tied)" if t else "")
                for g, (b, t, n) in counts.items()
            )
            + f" rows (tied: within {NLL_TIE:g}).",
            "",
        ]
    header = ["dataset", "model", "pass", "position 2σ", "position NLL", "rotation 2σ"]
    header += ["rotation NLL", "slopes", "verdict"]
    return [*lines, *table(header, rows)]
