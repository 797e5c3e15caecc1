"""The turbidity study's report: test error against turbidity, as a table and a figure.

``studies/turbidity/dvc.yaml`` records one scenario (params.yaml ``turbidity``) in each
water preset with each seed (a seed: textures, motion, noise, each pass's particle load,
and the training run), trains each model and evaluates it on the test pass of the same
recording; ``uwpose turbidity`` then reads
``<eval-dir>/<model>-<water>-seed<seed>/metrics.json`` and writes, atomically:

- ``turbidity.md``: per model a table, per water its beam attenuation c (R/G/B, 1/m),
  the share of the direct signal left after 1 m (green), the test median position error
  of every seed, their median over seeds, that median over the clear water's, the
  orientation median and the mean-position baseline;
- ``error_vs_turbidity.png``: those errors against c (green), one dot per seed, the
  median over seeds as a line per model, the baseline dashed, one test frame per water;
- ``metrics.json``: the medians over seeds per model and water (``dvc metrics show``).

Seeds matter: a model trained from scratch on a few hundred images varies from seed to
seed, and so does the particle load each pass draws, so the study compares medians over
seeds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_file, read_json, write_json
from uwpose.config import project_root
from uwpose.markdown import NOT_RUN, relative_link, table
from uwpose.tracking import git_commit

GREEN = 1  # channel index of 525 nm, where the notes' Jerlov table is most complete


@dataclass(frozen=True)
class Study:
    """What params.yaml's ``turbidity`` block asks for."""

    scenario: str
    models: list[str]
    waters: list[str]
    seeds: list[int]


@dataclass
class Cell:
    """Test errors of one (model, water, seed) run (medians over the test frames)."""

    position_m: float
    orientation_deg: float
    baseline_position_m: float | None


@dataclass
class StudyResults:
    study: Study
    attenuation: dict[str, np.ndarray]  # water -> beam attenuation c (R, G, B), 1/m
    cells: dict[tuple[str, str, int], Cell] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def seed_errors(self, model: str, water: str, key: str) -> list[float]:
        found = (self.cells.get((model, water, s)) for s in self.study.seeds)
        return [getattr(c, key) for c in found if c is not None]

    def median(self, model: str, water: str, key: str) -> float | None:
        values = self.seed_errors(model, water, key)
        return float(np.median(values)) if values else None

    def baseline(self, water: str) -> float | None:
        """The mean-position baseline's test median (the same for every model), median
        over the seeds."""
        found = {
            s: c.baseline_position_m
            for (_, w, s), c in self.cells.items()
            if w == water and c.baseline_position_m is not None
        }
        return float(np.median(list(found.values()))) if found else None


def _field(block: dict[str, Any], key: str, kind: type, path: Path) -> Any:
    value = block.get(key)
    if kind is list:
        if not isinstance(value, list) or not value:
            raise ValueError(f"{path}, field 'turbidity.{key}': expected a non-empty list")
    elif not isinstance(value, str) or not value:
        raise ValueError(f"{path}, field 'turbidity.{key}': expected a name, got {value!r}")
    return value


def read_study(path: Path) -> Study:
    """The ``turbidity`` block of a DVC params file, checked field by field."""
    import yaml

    params = yaml.safe_load(Path(path).read_text()) or {}
    block = params.get("turbidity") if isinstance(params, dict) else None
    if not isinstance(block, dict):
        raise ValueError(f"{path}, field 'turbidity': expected a mapping (README, Turbidity)")
    models = _field(block, "models", list, path)
    waters = _field(block, "waters", list, path)
    seeds = _field(block, "seeds", list, path)
    for key, names in (("models", models), ("waters", waters)):
        if not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"{path}, field 'turbidity.{key}': expected names, got {names!r}")
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ValueError(f"{path}, field 'turbidity.seeds': expected integers, got {seeds!r}")
    return Study(_field(block, "scenario", str, path), models, waters, seeds)


def _median_of(metrics: dict[str, Any], key: str) -> float:
    value = metrics[key]["median"]
    if not isinstance(value, float | int):
        raise TypeError(key)
    return float(value)


def _cell(metrics: dict[str, Any]) -> Cell:
    baseline = (metrics.get("baselines") or {}).get("mean_pose")
    return Cell(
        _median_of(metrics, "position_error_m"),
        _median_of(metrics, "orientation_error_deg"),
        _median_of(baseline, "position_error_m") if baseline else None,
    )


def load_study(eval_dir: Path, study: Study) -> StudyResults:
    """Every (water, seed) evaluation found; a missing or bad one is a problem, not a crash."""
    from uwpose.synth.settings import load_water

    results = StudyResults(study, {w: load_water(w).c for w in study.waters})
    for model, water, seed in itertools.product(study.models, study.waters, study.seeds):
        path = Path(eval_dir) / f"{model}-{water}-seed{seed}" / "metrics.json"
        if not path.is_file():
            results.problems.append(f"{path}: missing; shown as {NOT_RUN}")
            continue
        try:
            results.cells[(model, water, seed)] = _cell(read_json(path))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            results.problems.append(
                f"{path}: unreadable or without test medians ({exc!r}); shown as {NOT_RUN}"
            )
    return results


def _cm(value: float | None) -> str:
    return NOT_RUN if value is None else f"{100 * value:.1f}"


def table_lines(results: StudyResults, model: str) -> list[str]:
    seeds = results.study.seeds
    header = [
        "water",
        "c R/G/B (1/m)",
        "direct signal left after 1 m (G)",
        *(f"seed {s} (cm)" for s in seeds),
        "median (cm)",
        "x clear",
        "orientation median (°)",
        "mean-position baseline (cm)",
    ]
    clear = results.median(model, results.study.waters[0], "position_m")
    rows = []
    for water in results.study.waters:
        c = results.attenuation[water]
        median = results.median(model, water, "position_m")
        ratio = f"{median / clear:.2f}" if median is not None and clear else NOT_RUN
        orientation = results.median(model, water, "orientation_deg")
        runs = (results.cells.get((model, water, s)) for s in seeds)
        rows.append(
            [
                f"`{water}`",
                "/".join(f"{v:.2f}" for v in c),
                f"{np.exp(-c[GREEN]):.0%}",
                *(_cm(getattr(run, "position_m", None)) for run in runs),
                _cm(median),
                ratio,
                NOT_RUN if orientation is None else f"{orientation:.2f}",
                _cm(results.baseline(water)),
            ]
        )
    return table(header, rows)


def render(results: StudyResults, figure: Path | None, out: Path, commit: str) -> str:
    s = results.study
    lines = [
        "# uwpose turbidity study",
        "",
        f"{', '.join(f'`{m}`' for m in s.models)} trained on `{s.scenario}` recorded in "
        "each water and tested on the "
        f"test pass of the same recording; seeds {', '.join(map(str, s.seeds))} (each "
        "seed is a recording, the same route and textures in every water, and a training "
        "run). Errors are "
        "test-split medians over the frames; 'median' is over the seeds and 'x clear' "
        f"divides it by the first water's (`{s.waters[0]}`); the baseline is the "
        "mean-position baseline's, median over the seeds. c is the beam attenuation of the "
        "preset (conf/water): the direct signal falls as exp(-c z) over range z.",
    ]
    for model in s.models:
        lines += ["", f"## {model}", "", *table_lines(results, model)]
    lines += ["", "## Figure"]
    if figure is not None:
        lines += ["", f"![error against turbidity]({relative_link(figure, out)})"]
    lines += ["", "## Provenance", "", f"- git commit: `{commit}`"]
    if results.problems:
        lines += ["", "## Problems", "", *(f"- {p}" for p in results.problems)]
    return "\n".join(lines) + "\n"


def _example_frames(normalised_dir: Path | None, study: Study) -> list[np.ndarray | None]:
    """The first test image of each water's first-seed normalised dataset, if there."""
    frames = []
    for water in study.waters:
        name = f"{water}-seed{study.seeds[0]}"
        path = None if normalised_dir is None else normalised_dir / name / "test" / "images.npy"
        frames.append(np.load(path, mmap_mode="r")[0] if path and path.is_file() else None)
    return frames


def _model_curve(ax, results: StudyResults, model: str, key: str, scale: float, c, colour):
    """One model: a dot per seed, a line through the medians over seeds."""
    waters = results.study.waters
    for x, water in zip(c, waters, strict=True):
        values = np.asarray(results.seed_errors(model, water, key)) * scale
        ax.plot(np.full(values.size, x), values, "o", color=colour, alpha=0.5, ms=5)
    medians = [results.median(model, w, key) for w in waters]
    have = [i for i, m in enumerate(medians) if m is not None]
    values = [medians[i] * scale for i in have]
    ax.plot(c[have], values, "-", color=colour, label=f"{model} (median over seeds)")


def write_figure(
    results: StudyResults, path: Path, normalised_dir: Path | None, dpi: int = 120
) -> None:
    from uwpose.plots import _pyplot, _save

    plt = _pyplot()
    waters = results.study.waters
    frames = _example_frames(normalised_dir, results.study)
    show_frames = any(f is not None for f in frames)
    fig = plt.figure(figsize=(11, 6.5 if show_frames else 4), layout="constrained")
    grid = fig.add_gridspec(2 if show_frames else 1, 2 * len(waters))
    axes = [fig.add_subplot(grid[0, : len(waters)]), fig.add_subplot(grid[0, len(waters) :])]
    c = np.array([results.attenuation[w][GREEN] for w in waters])
    for ax, key, scale, unit in (
        (axes[0], "position_m", 100.0, "median position error (cm)"),
        (axes[1], "orientation_deg", 1.0, "median orientation error (°)"),
    ):
        for i, model in enumerate(results.study.models):  # matplotlib's colour cycle
            _model_curve(ax, results, model, key, scale, c, f"C{i % 10}")
        if key == "position_m":
            base = [results.baseline(w) for w in waters]
            keep = [i for i, b in enumerate(base) if b is not None]
            ax.plot(
                c[keep],
                [base[i] * scale for i in keep],
                "--",
                color="gray",
                label="mean-position baseline",
            )
        ax.set(xlabel="beam attenuation c at 525 nm (1/m)", ylabel=unit)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        for x, water in zip(c, waters, strict=True):
            ax.annotate(
                water,
                (x, 0),
                xytext=(0, 4),
                textcoords="offset points",
                fontsize="x-small",
                rotation=90,
                color="gray",
            )
    axes[0].legend(fontsize="small")
    if show_frames:
        for i, (water, frame) in enumerate(zip(waters, frames, strict=True)):
            ax = fig.add_subplot(grid[1, 2 * i : 2 * i + 2])
            ax.set_axis_off()
            if frame is not None:
                ax.imshow(frame)
            ax.set_title(f"{water} (test frame)", fontsize="small")
    fig.suptitle(f"{results.study.scenario}: test error against turbidity")
    _save(fig, path, dpi)
    plt.close(fig)


def summary_metrics(results: StudyResults) -> dict[str, dict[str, dict[str, float | None]]]:
    """{model or "baseline": {water: medians over seeds}}."""
    summary: dict[str, dict[str, dict[str, float | None]]] = {
        model: {
            w: {
                "position_median_m": results.median(model, w, "position_m"),
                "orientation_median_deg": results.median(model, w, "orientation_deg"),
            }
            for w in results.study.waters
        }
        for model in results.study.models
    }
    summary["baseline"] = {
        w: {
            "position_median_m": results.baseline(w),
            "beam_attenuation_green_per_m": float(results.attenuation[w][GREEN]),
        }
        for w in results.study.waters
    }
    return summary


def write_study_report(
    params: Path,
    eval_dir: Path,
    out: Path,
    figure: Path | None = None,
    normalised_dir: Path | None = None,
    metrics_out: Path | None = None,
) -> StudyResults:
    results = load_study(eval_dir, read_study(params))
    if figure is not None:
        write_figure(results, figure, normalised_dir)
    if metrics_out is not None:
        write_json(metrics_out, summary_metrics(results))
    with atomic_file(out) as handle:
        handle.write(render(results, figure, out, git_commit(project_root())))
    return results


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "turbidity",
        help="report the turbidity study: test error against turbidity",
        description="Collect the turbidity study's evaluations (studies/turbidity/dvc.yaml) "
        "into a table and a figure of test error against the water's beam attenuation, "
        "per seed and as the median over seeds.",
    )
    root = project_root()
    parser.add_argument(
        "--params",
        type=Path,
        default=root / "params.yaml",
        help="DVC params file with the 'turbidity' block",
    )
    parser.add_argument("--eval-dir", type=Path, default=root / "reports" / "turbidity" / "eval")
    parser.add_argument(
        "--normalised-dir",
        type=Path,
        default=None,
        help="the study's normalised datasets (for one example frame each)",
    )
    parser.add_argument("--out", type=Path, default=root / "reports" / "turbidity" / "turbidity.md")
    parser.add_argument("--figure", type=Path, default=None, help="PNG of error against turbidity")
    parser.add_argument(
        "--metrics-out",
        type=Path,
        default=None,
        help="medians over seeds per water as JSON (dvc metrics show)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    results = write_study_report(
        args.params, args.eval_dir, args.out, args.figure, args.normalised_dir, args.metrics_out
    )
    s = results.study
    cells = len(s.models) * len(s.waters) * len(s.seeds)
    print(f"wrote {args.out}: {len(results.cells)} of {cells} runs")
    for problem in results.problems:
        print(f"uwpose turbidity: warning: {problem}")
    return 0
