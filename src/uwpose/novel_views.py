"""The novel-view study's report: does training on extra views lower the unexplored error?

``studies/novel_views/dvc.yaml`` records each scenario of params.yaml ``novel_views``
once, builds four training sets from it (``none``; ``right_camera``: uwpose augment;
``stereo_views``: uwpose synthesize; ``oracle_views``: the same views with the renderer's
exact images), trains each with each seed for the same number of optimisation steps and
evaluates it on the test pass (inside the training envelope) and the unexplored pass
(outside it). ``uwpose novel_views`` then reads
``<eval-dir>/seed<N>/<model>-<scenario>_<variant>/metrics.json`` (test),
the same under ``--unexplored-dir``, the runs' ``train_summary.json`` under
``--models-dir`` and the datasets' manifests under ``--datasets-dir``, and writes,
atomically:

- ``novel_views.md``: per model and scenario a row per variant: the median over seeds
  (and the min-max over seeds) of the unexplored and test median position and
  orientation errors, the change of the position median against the first variant in %,
  whether the target (params.yaml ``novel_views.target``) is met on the unexplored pass,
  and the epochs each run's step budget amounted to; then per scenario the distance of
  each held-out frame to the nearest training position of each variant (what a variant
  adds where the unexplored pass flies);
- the figure: histograms of those unexplored distances per variant;
- ``metrics.json``: the same numbers (``dvc metrics show``).

Medians over seeds, because a model trained from scratch on a few hundred images varies
from seed to seed; every variant is compared on the same recording and seeds.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_file, read_json, read_yaml, write_json
from uwpose.config import project_root
from uwpose.dataset import MANIFEST_NAME, read_manifest
from uwpose.errors import ConfigError
from uwpose.markdown import NOT_RUN, relative_link, table
from uwpose.tracking import TRIAL_SUMMARY_NAME, git_commit

logger = logging.getLogger(__name__)

PASSES = ("unexplored", "test")  # the held-out passes, the study's own first
QUANTITIES = ("position_m", "orientation_deg")
# Distances to the nearest training position counted as "covered", metres: about the
# tank's lane spacing and the synthesis envelope's lateral reach (conf/synthesize).
NEAR_M = (0.02, 0.05)

Run = tuple[str, str, str, int]  # (model, scenario, variant, seed)


@dataclass(frozen=True)
class Study:
    """What params.yaml's ``novel_views`` block asks for."""

    scenarios: list[str]
    variants: list[str]
    models: list[str]
    seeds: list[int]
    steps: int
    target: float

    def runs(self) -> list[Run]:
        return list(itertools.product(self.models, self.scenarios, self.variants, self.seeds))


def run_folder(run: Run) -> str:
    """The run's folder under models/novel_views."""
    model, scenario, variant, seed = run
    return f"{model}-{scenario}-{variant}-seed{seed}"


def eval_folder(run: Run) -> str:
    """The run's folder under each pass's eval dir: seed<N>/<model>-<dataset name>."""
    model, scenario, variant, seed = run
    return f"seed{seed}/{model}-{scenario}_{variant}"


def _names(block: dict[str, Any], key: str, path: Path) -> list[str]:
    value = block.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ConfigError(f"{path}, field 'novel_views.{key}': expected a non-empty list of names")
    if len(set(value)) < len(value):
        raise ConfigError(f"{path}, field 'novel_views.{key}': a name twice in {value!r}")
    return value


def _number(block: dict[str, Any], key: str, path: Path, kind: type) -> Any:
    value = block.get(key)
    if isinstance(value, bool) or not isinstance(value, kind) or not value > 0:
        raise ConfigError(
            f"{path}, field 'novel_views.{key}': expected a number > 0, got {value!r}"
        )
    return value


def read_study(path: Path) -> Study:
    """The ``novel_views`` block of a DVC params file, checked field by field."""
    params = read_yaml(path) or {}
    block = params.get("novel_views") if isinstance(params, dict) else None
    if not isinstance(block, dict):
        raise ConfigError(f"{path}, field 'novel_views': expected a mapping (docs/novel_views.md)")
    names = _names(block, "scenario_names", path)
    recorded = block.get("scenarios")
    if not isinstance(recorded, dict) or sorted(recorded) != sorted(names):
        raise ConfigError(
            f"{path}, field 'novel_views.scenario_names': expected the keys of "
            f"novel_views.scenarios ({sorted(recorded or {})}), got {names}"
        )
    seeds = block.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(type(s) is int for s in seeds):
        raise ConfigError(f"{path}, field 'novel_views.seeds': expected integers, got {seeds!r}")
    target = _number(block, "target", path, float | int)
    if not target < 1:
        raise ConfigError(f"{path}, field 'novel_views.target': expected a fraction below 1")
    return Study(
        names,
        _names(block, "variants", path),
        _names(block, "models", path),
        seeds,
        int(_number(block, "steps", path, int)),
        float(target),
    )


@dataclass
class Results:
    study: Study
    # (run, pass) -> {"position_m": median, "orientation_deg": median}
    cells: dict[tuple[Run, str], dict[str, float]] = field(default_factory=dict)
    epochs: dict[Run, int] = field(default_factory=dict)  # from train_summary.json
    # scenario -> variant -> pass -> distances (m) of the held-out frames to the nearest
    # training position of that variant
    nearest: dict[str, dict[str, dict[str, np.ndarray]]] = field(default_factory=dict)
    train_rows: dict[tuple[str, str], int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def seed_values(self, model: str, scenario: str, variant: str, split: str, key: str):
        found = (self.cells.get(((model, scenario, variant, s), split)) for s in self.study.seeds)
        return [c[key] for c in found if c is not None]

    def median(self, model: str, scenario: str, variant: str, split: str, key: str):
        values = self.seed_values(model, scenario, variant, split, key)
        return float(np.median(values)) if values else None

    def change(self, model: str, scenario: str, variant: str, split: str) -> float | None:
        """Relative change of the position median (over seeds) against the first variant."""
        reference = self.median(model, scenario, self.study.variants[0], split, "position_m")
        value = self.median(model, scenario, variant, split, "position_m")
        if value is None or not reference:
            return None
        return value / reference - 1.0

    def target_met(self, model: str, scenario: str, variant: str) -> bool | None:
        change = self.change(model, scenario, variant, "unexplored")
        return None if change is None else bool(change <= -self.study.target)


def _cell(path: Path) -> dict[str, float]:
    metrics = read_json(path)
    out = {}
    for key, name in (
        ("position_m", "position_error_m"),
        ("orientation_deg", "orientation_error_deg"),
    ):
        value = metrics[name]["median"]
        if isinstance(value, bool) or not isinstance(value, float | int):
            raise TypeError(f"{name}.median is {value!r}")
        out[key] = float(value)
    return out


def _load_run(results: Results, run: Run, dirs: dict[str, Path], models_dir: Path | None) -> None:
    for split, root in dirs.items():
        path = root / eval_folder(run) / "metrics.json"
        if not path.is_file():
            results.problems.append(f"{path}: missing; shown as {NOT_RUN}")
            continue
        try:
            results.cells[(run, split)] = _cell(path)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            results.problems.append(f"{path}: unreadable or without medians ({exc!r})")
    if models_dir is None:
        return
    path = models_dir / run_folder(run) / TRIAL_SUMMARY_NAME
    try:
        results.epochs[run] = int(read_json(path)["epochs"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        results.problems.append(f"{path}: no epoch count ({exc!r})")


def nearest_distances(train: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Distance (m) of each of ``frames`` (N, 3) to its nearest point of ``train`` (M, 3)."""
    from scipy.spatial import cKDTree

    return cKDTree(train).query(frames, k=1)[0]


def _load_coverage(results: Results, datasets_dir: Path) -> None:
    """Per scenario and variant: the held-out frames' distances to the variant's nearest
    training position (the held-out passes are the same in every variant: the first's)."""
    for scenario in results.study.scenarios:
        per_variant: dict[str, dict[str, np.ndarray]] = {}
        held_out = None
        for variant in results.study.variants:
            path = datasets_dir / f"{scenario}-{variant}" / MANIFEST_NAME
            if not path.is_file():
                results.problems.append(f"{path}: missing; no distances for {variant}")
                continue
            manifest = read_manifest(path)
            if held_out is None:
                held_out = {s: manifest.positions[manifest.splits == s] for s in PASSES}
            train = manifest.positions[manifest.splits == "train"]
            results.train_rows[(scenario, variant)] = len(train)
            per_variant[variant] = {
                s: nearest_distances(train, frames) for s, frames in held_out.items() if len(frames)
            }
        results.nearest[scenario] = per_variant


def load_results(
    study: Study,
    eval_dir: Path,
    unexplored_dir: Path,
    models_dir: Path | None = None,
    datasets_dir: Path | None = None,
) -> Results:
    """Every run's evaluations found; a missing or bad one is a problem, not a crash."""
    results = Results(study)
    dirs = {"unexplored": Path(unexplored_dir), "test": Path(eval_dir)}
    for run in study.runs():
        _load_run(results, run, dirs, None if models_dir is None else Path(models_dir))
    if datasets_dir is not None:
        _load_coverage(results, Path(datasets_dir))
    return results


# ----------------------------------------------------------------------------- tables


def _cm(value: float | None) -> str:
    return NOT_RUN if value is None else f"{100 * value:.1f}"


def _deg(value: float | None) -> str:
    return NOT_RUN if value is None else f"{value:.2f}"


def _spread(values: list[float], scale: float, digits: int) -> str:
    if not values:
        return NOT_RUN
    return f"{min(values) * scale:.{digits}f}-{max(values) * scale:.{digits}f}"


def _percent(value: float | None) -> str:
    return NOT_RUN if value is None else f"{100 * value:+.0f} %"


def _row(results: Results, model: str, scenario: str, variant: str) -> list[str]:
    cells = [f"`{variant}`"]
    for split in PASSES:
        pos = results.seed_values(model, scenario, variant, split, "position_m")
        ori = results.seed_values(model, scenario, variant, split, "orientation_deg")
        cells += [
            _cm(results.median(model, scenario, variant, split, "position_m")),
            _spread(pos, 100.0, 1),
            _percent(results.change(model, scenario, variant, split)),
            _deg(results.median(model, scenario, variant, split, "orientation_deg")),
            _spread(ori, 1.0, 2),
        ]
    met = results.target_met(model, scenario, variant)
    first = variant == results.study.variants[0]
    cells.append("(reference)" if first else NOT_RUN if met is None else "yes" if met else "no")
    epochs = [results.epochs.get((model, scenario, variant, s)) for s in results.study.seeds]
    cells.append(", ".join(NOT_RUN if e is None else str(e) for e in epochs))
    rows = results.train_rows.get((scenario, variant))
    cells.append(NOT_RUN if rows is None else str(rows))
    return cells


def table_lines(results: Results, model: str, scenario: str) -> list[str]:
    seeds = ", ".join(map(str, results.study.seeds))
    header = ["variant"]
    for split in PASSES:
        header += [
            f"{split} position median (cm)",
            "min-max over seeds",
            f"vs `{results.study.variants[0]}`",
            f"{split} orientation median (°)",
            "min-max",
        ]
    header += [
        f"target: unexplored -{results.study.target:.0%}",
        f"epochs (seeds {seeds})",
        "training rows",
    ]
    return table(header, [_row(results, model, scenario, v) for v in results.study.variants])


def coverage_lines(results: Results, scenario: str) -> list[str]:
    """Per variant: how far the held-out frames lie from the nearest training position."""
    header = ["variant", "training rows"]
    for split in PASSES:
        header += [f"{split}: median distance (cm)"]
        header += [f"{split}: within {100 * r:.0f} cm" for r in NEAR_M]
    rows = []
    for variant, found in results.nearest.get(scenario, {}).items():
        row = [f"`{variant}`", str(results.train_rows.get((scenario, variant), NOT_RUN))]
        for split in PASSES:
            d = found.get(split)
            if d is None or not len(d):
                row += [NOT_RUN] * (1 + len(NEAR_M))
                continue
            row += [f"{100 * float(np.median(d)):.1f}", *(f"{np.mean(d <= r):.0%}" for r in NEAR_M)]
        rows.append(row)
    return table(header, rows)


def render(results: Results, figure: Path | None, out: Path, commit: str | None) -> str:
    s = results.study
    lines = [
        "# Novel-view study: extra training views against the unexplored pass",
        "",
        f"Commit {commit or 'unknown'}; scenarios {', '.join(s.scenarios)}; seeds "
        f"{', '.join(map(str, s.seeds))}; every run trained {s.steps} optimisation steps "
        "(the same budget for every variant: the epochs column says how many passes over "
        "its training rows that was). Errors are each run's median over the pass; the "
        "table gives their median over seeds and the min-max over seeds; the change is "
        f"that of the position median against `{s.variants[0]}`. Target: the unexplored "
        f"median position error {s.target:.0%} lower than `{s.variants[0]}`'s.",
        "",
    ]
    for model in s.models:
        for scenario in s.scenarios:
            lines += [f"## {scenario}, {model}", "", *table_lines(results, model, scenario), ""]
    lines += [
        "## Where the training poses are",
        "",
        "Distance of each held-out frame's camera centre to the nearest training row's "
        "(the recorded frames, and with a variant its extra rows: the right camera, "
        "or the views' offset poses).",
        "",
    ]
    for scenario in s.scenarios:
        lines += [f"### {scenario}", "", *coverage_lines(results, scenario), ""]
    if figure is not None:
        lines += [f"![unexplored distances]({relative_link(figure, out)})", ""]
    if results.problems:
        lines += ["## Problems", "", *(f"- {p}" for p in results.problems), ""]
    return "\n".join(lines)


def write_figure(results: Results, path: Path, dpi: int = 120) -> None:
    from uwpose.plots import pyplot, save_figure

    plt = pyplot()
    scenarios = results.study.scenarios
    fig, axes = plt.subplots(1, len(scenarios), figsize=(5 * len(scenarios), 3.6), squeeze=False)
    for ax, scenario in zip(axes[0], scenarios, strict=True):
        found = results.nearest.get(scenario, {})
        values = [100 * d["unexplored"] for d in found.values() if "unexplored" in d]
        top = max((float(v.max()) for v in values if len(v)), default=1.0)
        bins = np.linspace(0.0, top, 31)
        for variant, d in found.items():
            if "unexplored" in d:
                ax.hist(100 * d["unexplored"], bins=bins, histtype="step", label=variant)
        ax.set(
            xlabel="distance to the nearest training position (cm)",
            ylabel="unexplored frames",
            title=scenario,
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.tight_layout()
    save_figure(fig, path, dpi)
    plt.close(fig)


def summary_metrics(results: Results) -> dict[str, Any]:
    """{model: {scenario: {variant: {pass: medians over seeds, min, max, change}}}}."""
    s = results.study
    out: dict[str, Any] = {}
    for model, scenario, variant in itertools.product(s.models, s.scenarios, s.variants):
        entry: dict[str, Any] = {}
        for split in PASSES:
            block: dict[str, Any] = {}
            for key in QUANTITIES:
                values = results.seed_values(model, scenario, variant, split, key)
                block[f"{key}_median"] = results.median(model, scenario, variant, split, key)
                block[f"{key}_min"] = min(values) if values else None
                block[f"{key}_max"] = max(values) if values else None
            block["position_change"] = results.change(model, scenario, variant, split)
            entry[split] = block
        entry["target_met"] = results.target_met(model, scenario, variant)
        d = results.nearest.get(scenario, {}).get(variant, {}).get("unexplored")
        entry["unexplored_nearest_train_median_m"] = None if d is None else float(np.median(d))
        out.setdefault(model, {}).setdefault(scenario, {})[variant] = entry
    return out


def write_study_report(
    params: Path,
    eval_dir: Path,
    unexplored_dir: Path,
    out: Path,
    figure: Path | None = None,
    metrics_out: Path | None = None,
    models_dir: Path | None = None,
    datasets_dir: Path | None = None,
) -> Results:
    study = read_study(params)
    results = load_results(study, eval_dir, unexplored_dir, models_dir, datasets_dir)
    if figure is not None:
        write_figure(results, figure)
    if metrics_out is not None:
        write_json(metrics_out, summary_metrics(results))
    with atomic_file(out) as handle:
        handle.write(render(results, figure, out, git_commit(project_root())))
    return results


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "novel_views",
        help="report the novel-view study: unexplored error per training set",
        description="Collect the novel-view study's evaluations (studies/novel_views/dvc.yaml) "
        "into a table per scenario: per training set (none, right camera, stereo-depth views, "
        "oracle views) the median over seeds of the unexplored and test median errors, their "
        "spread, the change against the first and whether the target is met; and the "
        "held-out frames' distances to the nearest training pose.",
    )
    root = project_root()
    reports = root / "reports" / "novel_views"
    parser.add_argument(
        "--params", type=Path, default=root / "params.yaml", help="with the 'novel_views' block"
    )
    parser.add_argument("--eval-dir", type=Path, default=reports / "eval")
    parser.add_argument("--unexplored-dir", type=Path, default=reports / "eval-unexplored")
    parser.add_argument(
        "--models-dir", type=Path, default=None, help="run folders (train_summary.json: epochs)"
    )
    parser.add_argument(
        "--datasets-dir", type=Path, default=None, help="<scenario>-<variant> datasets"
    )
    parser.add_argument("--out", type=Path, default=reports / "novel_views.md")
    parser.add_argument("--figure", type=Path, default=None, help="PNG of unexplored distances")
    parser.add_argument("--metrics-out", type=Path, default=None, help="JSON for dvc metrics")
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    results = write_study_report(
        args.params,
        args.eval_dir,
        args.unexplored_dir,
        args.out,
        args.figure,
        args.metrics_out,
        args.models_dir,
        args.datasets_dir,
    )
    found = len({run for run, _ in results.cells})
    logger.info(f"wrote {args.out}: {found} of {len(results.study.runs())} runs")
    for problem in results.problems:
        logger.warning(problem)
    return 0
