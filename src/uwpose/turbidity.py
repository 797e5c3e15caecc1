"""The turbidity study's report: test error against turbidity, with and without
photometric training augmentation, as tables and a figure.

``studies/turbidity/dvc.yaml`` records one scenario (params.yaml ``turbidity``) in each
water preset with each seed (a seed: textures, motion, noise, each pass's particle load,
and the training run), trains each model once per augmentation (conf/train/augmentation
options, ``turbidity.augmentations``) and evaluates it on the test pass of the same
recording; ``uwpose turbidity`` then reads
``<eval-dir>/<model>-<augmentation>-<water>-seed<seed>/metrics.json`` (and the
``train_summary.json`` of the same run under ``--models-dir``) and writes, atomically:

- ``turbidity.md``: per model a table, per water its beam attenuation c (R/G/B, 1/m),
  the share of the direct signal left after 1 m (green), and per augmentation the
  median over seeds of the test median position error, each seed's value, that median
  over the clear water's and the orientation median; each later augmentation's median
  over the first's (``photometric / none``: below 1, the augmentation helped); the
  mean-position baseline. A second table gives the validation medians the same way:
  a default augmentation is chosen on those, not on the test pass;
- ``error_vs_turbidity.png``: those errors against c (green), one dot per seed, the
  median over seeds as a line per model and augmentation, the baseline dashed, one
  test frame per water;
- ``metrics.json``: the medians over seeds per model, augmentation and water (``dvc
  metrics show``).

Seeds matter: a model trained from scratch on a few hundred images varies from seed to
seed, and so does the particle load each pass draws, so the study compares medians over
seeds. An augmentation is compared on the same recordings and seeds as the reference.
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
from uwpose.errors import ConfigError
from uwpose.markdown import NOT_RUN, relative_link, table
from uwpose.tracking import TRIAL_SUMMARY_NAME, git_commit

logger = logging.getLogger(__name__)

GREEN = 1  # channel index of 525 nm, where the notes' Jerlov table is most complete
# A params file from before the augmentation axis: every run trained without one.
DEFAULT_AUGMENTATIONS = ("none",)
VAL_KEY = "best_val_position_median_m"  # the validation median at best.ckpt's epoch
LINE_STYLES = ("-", "-.", ":")  # per augmentation; "--" is the baseline's


Run = tuple[str, str, str, int]  # (model, augmentation, water, seed)


@dataclass(frozen=True)
class Study:
    """What params.yaml's ``turbidity`` block asks for."""

    scenario: str
    models: list[str]
    waters: list[str]
    seeds: list[int]
    augmentations: list[str] = field(default_factory=lambda: list(DEFAULT_AUGMENTATIONS))

    def runs(self) -> list[Run]:
        return list(itertools.product(self.models, self.augmentations, self.waters, self.seeds))


def run_name(run: Run) -> str:
    """The folder of a run under models/turbidity and reports/turbidity/eval."""
    model, augmentation, water, seed = run
    return f"{model}-{augmentation}-{water}-seed{seed}"


@dataclass
class Cell:
    """Test errors of one run (medians over the test frames)."""

    position_m: float
    orientation_deg: float
    baseline_position_m: float | None


@dataclass
class StudyResults:
    study: Study
    attenuation: dict[str, np.ndarray]  # water -> beam attenuation c (R, G, B), 1/m
    cells: dict[Run, Cell] = field(default_factory=dict)
    val_position_m: dict[Run, float] = field(default_factory=dict)  # from train_summary.json
    validation_read: bool = False  # whether a models dir was given
    problems: list[str] = field(default_factory=list)

    def seed_errors(self, model: str, augmentation: str, water: str, key: str) -> list[float]:
        found = (self.cells.get((model, augmentation, water, s)) for s in self.study.seeds)
        return [getattr(c, key) for c in found if c is not None]

    def median(self, model: str, augmentation: str, water: str, key: str) -> float | None:
        return _median(self.seed_errors(model, augmentation, water, key))

    def val_median(self, model: str, augmentation: str, water: str) -> float | None:
        found = (self.val_position_m.get((model, augmentation, water, s)) for s in self.study.seeds)
        return _median([v for v in found if v is not None])

    def baseline(self, water: str) -> float | None:
        """The mean-position baseline's test median (the same for every model and
        augmentation: it never sees the training batches), median over the seeds."""
        found = {
            s: c.baseline_position_m
            for (_, _, w, s), c in self.cells.items()
            if w == water and c.baseline_position_m is not None
        }
        return _median(list(found.values()))


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _ratio(value: float | None, reference: float | None) -> str:
    return f"{value / reference:.2f}" if value is not None and reference else NOT_RUN


def _field(block: dict[str, Any], key: str, kind: type, path: Path) -> Any:
    value = block.get(key)
    if kind is list:
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{path}, field 'turbidity.{key}': expected a non-empty list")
    elif not isinstance(value, str) or not value:
        raise ConfigError(f"{path}, field 'turbidity.{key}': expected a name, got {value!r}")
    return value


def read_study(path: Path) -> Study:
    """The ``turbidity`` block of a DVC params file, checked field by field."""
    params = read_yaml(path) or {}
    block = params.get("turbidity") if isinstance(params, dict) else None
    if not isinstance(block, dict):
        raise ConfigError(f"{path}, field 'turbidity': expected a mapping (docs/turbidity.md)")
    models = _field(block, "models", list, path)
    waters = _field(block, "waters", list, path)
    seeds = _field(block, "seeds", list, path)
    augmentations = (
        _field(block, "augmentations", list, path)
        if "augmentations" in block
        else list(DEFAULT_AUGMENTATIONS)
    )
    for key, names in (("models", models), ("waters", waters), ("augmentations", augmentations)):
        if not all(isinstance(n, str) and n for n in names):
            raise ConfigError(f"{path}, field 'turbidity.{key}': expected names, got {names!r}")
    if len(set(augmentations)) < len(augmentations):
        # DVC would name two matrix stages alike, and the ratio would compare a run with itself.
        raise ConfigError(
            f"{path}, field 'turbidity.augmentations': a name twice in {augmentations!r}"
        )
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ConfigError(f"{path}, field 'turbidity.seeds': expected integers, got {seeds!r}")
    return Study(_field(block, "scenario", str, path), models, waters, seeds, augmentations)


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


def _load_test(results: StudyResults, eval_dir: Path, run: Run) -> None:
    path = Path(eval_dir) / run_name(run) / "metrics.json"
    if not path.is_file():
        results.problems.append(f"{path}: missing; shown as {NOT_RUN}")
        return
    try:
        results.cells[run] = _cell(read_json(path))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        results.problems.append(
            f"{path}: unreadable or without test medians ({exc!r}); shown as {NOT_RUN}"
        )


def _load_val(results: StudyResults, models_dir: Path, run: Run) -> None:
    path = Path(models_dir) / run_name(run) / TRIAL_SUMMARY_NAME  # train_summary.json
    if not path.is_file():
        results.problems.append(f"{path}: missing; its validation shown as {NOT_RUN}")
        return
    try:
        value = read_json(path)[VAL_KEY]
        if isinstance(value, bool) or not isinstance(value, float | int):
            raise TypeError(f"{VAL_KEY} is {value!r}")  # null: no validation epoch ran
    except (OSError, ValueError, KeyError, TypeError) as exc:
        results.problems.append(
            f"{path}: unreadable or without {VAL_KEY} ({exc!r}); its validation shown as {NOT_RUN}"
        )
        return
    results.val_position_m[run] = float(value)


def load_study(eval_dir: Path, study: Study, models_dir: Path | None = None) -> StudyResults:
    """Every run's evaluation found (and its validation median, with ``models_dir``); a
    missing or bad one is a problem, not a crash."""
    from uwpose.synth.settings import load_water

    results = StudyResults(study, {w: load_water(w).c for w in study.waters})
    results.validation_read = models_dir is not None
    for run in study.runs():
        _load_test(results, eval_dir, run)
        if models_dir is not None:
            _load_val(results, models_dir, run)
    return results


def _cm(value: float | None) -> str:
    return NOT_RUN if value is None else f"{100 * value:.1f}"


def _name(augmentation: str) -> str:
    return f"`{augmentation}`"


def _ratio_header(augmentation: str, reference: str) -> str:
    return f"{augmentation} / {reference}"


def table_lines(results: StudyResults, model: str) -> list[str]:
    """The test table: one row per water, the augmentations side by side per quantity."""
    s = results.study
    first, *others = s.augmentations
    seeds = ", ".join(map(str, s.seeds))
    header = [
        "water",
        "c R/G/B (1/m)",
        "direct signal left after 1 m (G)",
        *(f"{_name(a)} median (cm)" for a in s.augmentations),
        *(_ratio_header(a, first) for a in others),
        *(f"{_name(a)} seeds {seeds} (cm)" for a in s.augmentations),
        *(f"{_name(a)} x clear" for a in s.augmentations),
        *(f"{_name(a)} orientation median (°)" for a in s.augmentations),
        "mean-position baseline (cm)",
    ]
    return table(header, [_test_row(results, model, water) for water in s.waters])


def _test_row(results: StudyResults, model: str, water: str) -> list[str]:
    s = results.study
    c = results.attenuation[water]
    medians = {a: results.median(model, a, water, "position_m") for a in s.augmentations}
    clear = {a: results.median(model, a, s.waters[0], "position_m") for a in s.augmentations}

    def per_seed(augmentation: str) -> str:
        runs = (results.cells.get((model, augmentation, water, seed)) for seed in s.seeds)
        return ", ".join(_cm(getattr(run, "position_m", None)) for run in runs)

    def orientation(augmentation: str) -> str:
        value = results.median(model, augmentation, water, "orientation_deg")
        return NOT_RUN if value is None else f"{value:.2f}"

    first = s.augmentations[0]
    return [
        f"`{water}`",
        "/".join(f"{v:.2f}" for v in c),
        f"{np.exp(-c[GREEN]):.0%}",
        *(_cm(medians[a]) for a in s.augmentations),
        *(_ratio(medians[a], medians[first]) for a in s.augmentations[1:]),
        *(per_seed(a) for a in s.augmentations),
        *(_ratio(medians[a], clear[a]) for a in s.augmentations),
        *(orientation(a) for a in s.augmentations),
        _cm(results.baseline(water)),
    ]


def val_table_lines(results: StudyResults, model: str) -> list[str]:
    """The validation medians (train_summary.json), median over seeds, per water."""
    s = results.study
    first, *others = s.augmentations
    header = [
        "water",
        *(f"{_name(a)} val median (cm)" for a in s.augmentations),
        *(_ratio_header(a, first) for a in others),
    ]
    rows = []
    for water in s.waters:
        medians = {a: results.val_median(model, a, water) for a in s.augmentations}
        rows.append(
            [
                f"`{water}`",
                *(_cm(medians[a]) for a in s.augmentations),
                *(_ratio(medians[a], medians[first]) for a in others),
            ]
        )
    return table(header, rows)


def _intro(s: Study) -> str:
    first, *others = s.augmentations
    ratios = ", ".join(f"'{_ratio_header(a, first)}'" for a in others)
    compare = (
        f"Each model is trained once per augmentation ({', '.join(map(_name, s.augmentations))}; "
        f"conf/train/augmentation) on the same recordings and seeds; {ratios} divides that "
        f"augmentation's median by `{first}`'s (below 1: lower error with it). "
        if others
        else f"Training augmentation: {_name(first)} (conf/train/augmentation). "
    )
    return (
        f"{', '.join(f'`{m}`' for m in s.models)} trained on `{s.scenario}` recorded in "
        "each water and tested on the "
        f"test pass of the same recording; seeds {', '.join(map(str, s.seeds))} (each "
        "seed is a recording, the same route and textures in every water, and a training "
        f"run). {compare}Errors are "
        "test-split medians over the frames; 'median' is over the seeds and 'x clear' "
        f"divides it by the first water's (`{s.waters[0]}`); the baseline is the "
        "mean-position baseline's, median over the seeds. c is the beam attenuation of the "
        "preset (conf/water): the direct signal falls as exp(-c z) over range z."
    )


def _validation_lines(results: StudyResults, model: str) -> list[str]:
    lines = ["", f"### {model}: validation", ""]
    if not results.validation_read:
        return [*lines, "_Not read: pass --models-dir (the runs' train_summary.json)._"]
    return [
        *lines,
        "The validation pass's median position error at best.ckpt's epoch "
        f"(train_summary.json `{VAL_KEY}`), median over the seeds. Choose a default "
        "augmentation on these, not on the test table above.",
        "",
        *val_table_lines(results, model),
    ]


def render(results: StudyResults, figure: Path | None, out: Path, commit: str) -> str:
    s = results.study
    lines = ["# uwpose turbidity study", "", _intro(s)]
    for model in s.models:
        lines += ["", f"## {model}", "", *table_lines(results, model)]
        lines += _validation_lines(results, model)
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


@dataclass(frozen=True)
class Curve:
    """One (model, augmentation) in the figure."""

    model: str
    augmentation: str
    colour: str
    style: str


def _curves(study: Study) -> list[Curve]:
    pairs = itertools.product(study.models, enumerate(study.augmentations))
    return [
        Curve(model, augmentation, f"C{i % 10}", LINE_STYLES[j % len(LINE_STYLES)])
        for i, (model, (j, augmentation)) in enumerate(pairs)  # matplotlib's colour cycle
    ]


def _model_curve(ax, results: StudyResults, curve: Curve, key: str, scale: float, c) -> None:
    """One model and augmentation: a dot per seed, a line through the medians over seeds."""
    waters = results.study.waters
    for x, water in zip(c, waters, strict=True):
        values = np.asarray(results.seed_errors(curve.model, curve.augmentation, water, key))
        ax.plot(np.full(values.size, x), values * scale, "o", color=curve.colour, alpha=0.5, ms=5)
    medians = [results.median(curve.model, curve.augmentation, w, key) for w in waters]
    have = [i for i, m in enumerate(medians) if m is not None]
    ax.plot(
        c[have],
        [medians[i] * scale for i in have],
        curve.style,
        color=curve.colour,
        label=f"{curve.model}, {curve.augmentation} (median over seeds)",
    )


def _baseline_curve(ax, results: StudyResults, c, scale: float) -> None:
    base = [results.baseline(w) for w in results.study.waters]
    keep = [i for i, b in enumerate(base) if b is not None]
    ax.plot(
        c[keep],
        [base[i] * scale for i in keep],
        "--",
        color="gray",
        label="mean-position baseline",
    )


def write_figure(
    results: StudyResults, path: Path, normalised_dir: Path | None, dpi: int = 120
) -> None:
    from uwpose.plots import pyplot, save_figure

    plt = pyplot()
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
        for curve in _curves(results.study):
            _model_curve(ax, results, curve, key, scale, c)
        if key == "position_m":
            _baseline_curve(ax, results, c, scale)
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
    save_figure(fig, path, dpi)
    plt.close(fig)


def summary_metrics(results: StudyResults) -> dict[str, Any]:
    """{model: {augmentation: {water: medians over seeds}}, "baseline": {water: ...}}."""
    s = results.study
    summary: dict[str, Any] = {
        model: {
            a: {
                w: {
                    "position_median_m": results.median(model, a, w, "position_m"),
                    "orientation_median_deg": results.median(model, a, w, "orientation_deg"),
                    "val_position_median_m": results.val_median(model, a, w),
                }
                for w in s.waters
            }
            for a in s.augmentations
        }
        for model in s.models
    }
    summary["baseline"] = {
        w: {
            "position_median_m": results.baseline(w),
            "beam_attenuation_green_per_m": float(results.attenuation[w][GREEN]),
        }
        for w in s.waters
    }
    return summary


def write_study_report(
    params: Path,
    eval_dir: Path,
    out: Path,
    figure: Path | None = None,
    normalised_dir: Path | None = None,
    metrics_out: Path | None = None,
    models_dir: Path | None = None,
) -> StudyResults:
    results = load_study(eval_dir, read_study(params), models_dir)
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
        "into tables and a figure of test error against the water's beam attenuation, "
        "per seed and as the median over seeds, per model and training augmentation.",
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
        "--models-dir",
        type=Path,
        default=root / "models" / "turbidity",
        help="the study's run folders (each run's train_summary.json: validation medians)",
    )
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
        help="medians over seeds per model, augmentation and water as JSON (dvc metrics show)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    results = write_study_report(
        args.params,
        args.eval_dir,
        args.out,
        args.figure,
        args.normalised_dir,
        args.metrics_out,
        args.models_dir,
    )
    logger.info(f"wrote {args.out}: {len(results.cells)} of {len(results.study.runs())} runs")
    for problem in results.problems:
        logger.warning(problem)
    return 0
