"""`uwpose turbidity`: the study's table, figure and metrics from its evaluations."""

from __future__ import annotations

import itertools
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from test_report import _block
from uwpose import turbidity
from uwpose.atomic import read_json, write_json
from uwpose.cli import main

WATERS = ["clear", "turbid", "very_turbid"]
SEEDS = [1, 2]
AUGMENTATIONS = ["none", "photometric"]
MODEL = "posenet_googlenet"
# test position medians (m) per (augmentation, water, seed): the report takes the
# median over seeds; very_turbid seed 2 never ran without augmentation
ERRORS = {
    ("none", "clear", 1): 0.02,
    ("none", "clear", 2): 0.04,
    ("none", "turbid", 1): 0.05,
    ("none", "turbid", 2): 0.07,
    ("none", "very_turbid", 1): 0.2,
    ("photometric", "clear", 1): 0.03,
    ("photometric", "clear", 2): 0.03,
    ("photometric", "turbid", 1): 0.04,
    ("photometric", "turbid", 2): 0.02,
    ("photometric", "very_turbid", 1): 0.1,
    ("photometric", "very_turbid", 2): 0.06,
}
# validation medians (m) of the same runs (train_summary.json): 1.5 x the test error
# without augmentation, 2 x with it, so the two tables disagree on what helps
VAL_FACTOR = {"none": 1.5, "photometric": 2.0}


def _params(tmp_path: Path, **extra) -> Path:
    block = {"scenario": "tank1", "frames": 90, "models": [MODEL], "waters": WATERS}
    (tmp_path / "params.yaml").write_text(
        yaml.safe_dump({"turbidity": {**block, "seeds": SEEDS, **extra}})
    )
    return tmp_path / "params.yaml"


@pytest.fixture()
def study(tmp_path: Path) -> Path:
    _params(tmp_path, augmentations=AUGMENTATIONS)
    for (augmentation, water, seed), error in ERRORS.items():
        name = f"{MODEL}-{augmentation}-{water}-seed{seed}"
        metrics_json = {**_block(error, 10 * error), "baselines": {"mean_pose": _block(0.25, 9)}}
        write_json(tmp_path / "eval" / name / "metrics.json", metrics_json)
        val = VAL_FACTOR[augmentation] * error
        write_json(
            tmp_path / "models" / name / "train_summary.json", {"best_val_position_median_m": val}
        )
    for i, water in enumerate(WATERS[:2]):
        images = np.full((2, 8, 8, 3), 60 * (i + 1), np.uint8)
        (tmp_path / "norm" / f"{water}-seed1" / "test").mkdir(parents=True)
        np.save(tmp_path / "norm" / f"{water}-seed1" / "test" / "images.npy", images)
    return tmp_path


def _table(text: str, heading: str) -> dict[str, dict[str, str]]:
    """The Markdown table under ``heading``: water -> column header -> cell."""
    lines = text.split(f"{heading}\n", 1)[1].splitlines()
    start = itertools.dropwhile(lambda ln: not ln.startswith("|"), lines)
    rows = list(itertools.takewhile(lambda ln: ln.startswith("|"), start))
    header, *body = ([c.strip() for c in ln.strip("|").split("|")] for ln in rows)
    return {row[0].strip("`"): dict(zip(header, row, strict=True)) for row in body[1:]}


def _report(study: Path, *extra: str) -> str:
    out = study / "reports" / "turbidity.md"
    code = main(
        [
            "turbidity", "--params", str(study / "params.yaml"), "--eval-dir",
            str(study / "eval"), "--out", str(out), *extra,
        ]
    )  # fmt: skip
    assert code == 0
    return out.read_text()


def test_table_per_augmentation_medians_ratio_and_missing_runs(study: Path):
    text = _report(
        study, "--models-dir", str(study / "models"), "--normalised-dir", str(study / "norm"),
        "--figure", str(study / "reports" / "fig.png"),
        "--metrics-out", str(study / "reports" / "metrics.json"),
    )  # fmt: skip
    rows = _table(text, f"## {MODEL}")
    clear, turbid, very = (rows[w] for w in WATERS)
    assert clear["`none` median (cm)"] == "3.0" and clear["`photometric` median (cm)"] == "3.0"
    assert turbid["`none` median (cm)"] == "6.0" and turbid["`photometric` median (cm)"] == "3.0"
    # the ratio of the medians over seeds: photometric's over the first augmentation's
    assert [r["photometric / none"] for r in (clear, turbid, very)] == ["1.00", "0.50", "0.40"]
    assert very["`none` seeds 1, 2 (cm)"] == "20.0, not run"
    assert very["`photometric` seeds 1, 2 (cm)"] == "10.0, 6.0"
    assert [r["`none` x clear"] for r in (clear, turbid, very)] == ["1.00", "2.00", "6.67"]
    assert turbid["`photometric` x clear"] == "1.00"
    assert turbid["`none` orientation median (°)"] == "0.60"
    assert clear["mean-position baseline (cm)"] == "25.0"
    # beam attenuation of conf/water/turbid.yaml: c = a + b (R/G/B) and exp(-c_G * 1 m)
    assert turbid["c R/G/B (1/m)"] == "1.45/1.38/1.58"
    assert turbid["direct signal left after 1 m (G)"] == "25%"
    # validation: where a default is chosen; here it disagrees with the test pass
    val = _table(text, f"### {MODEL}: validation")
    assert val["clear"]["`none` val median (cm)"] == "4.5"
    assert val["clear"]["`photometric` val median (cm)"] == "6.0"
    assert [val[w]["photometric / none"] for w in WATERS] == ["1.33", "0.67", "0.53"]
    missing = f"{MODEL}-none-very_turbid-seed2"
    assert f"{missing}/metrics.json: missing; shown as not run" in text
    assert f"{missing}/train_summary.json: missing; its validation shown as not run" in text
    assert "'photometric / none' divides" in text
    assert "![error against turbidity](fig.png)" in text
    summary = read_json(study / "reports" / "metrics.json")
    turbid_runs = summary[MODEL]["photometric"]["turbid"]
    assert turbid_runs["position_median_m"] == pytest.approx(0.03)
    assert turbid_runs["val_position_median_m"] == pytest.approx(0.06)
    assert summary[MODEL]["none"]["turbid"]["position_median_m"] == pytest.approx(0.06)
    assert summary["baseline"]["clear"]["position_median_m"] == pytest.approx(0.25)
    figure = cv2.imread(str(study / "reports" / "fig.png"))
    assert figure is not None and figure.shape[1] > 800  # two panels and a row of frames


def test_figure_has_a_curve_per_model_and_augmentation(study: Path):
    results = turbidity.load_study(study / "eval", turbidity.read_study(study / "params.yaml"))
    curves = turbidity._curves(results.study)
    assert [(c.model, c.augmentation) for c in curves] == [(MODEL, a) for a in AUGMENTATIONS]
    assert len({(c.colour, c.style) for c in curves}) == len(curves)


def test_bad_validation_summaries_are_problems_not_crashes(study: Path):
    broken = study / "models" / f"{MODEL}-photometric-clear-seed1" / "train_summary.json"
    write_json(broken, {"best_val_position_median_m": None})  # no validation epoch ran
    text = _report(study, "--models-dir", str(study / "models"))
    assert "best_val_position_median_m is None" in text
    val = _table(text, f"### {MODEL}: validation")
    assert val["clear"]["`photometric` val median (cm)"] == "6.0"  # seed 2 alone
    results = turbidity.load_study(study / "eval", turbidity.read_study(study / "params.yaml"))
    text = turbidity.render(results, None, study / "t.md", "abc")
    assert "_Not read: pass --models-dir" in text  # no models dir, no table


def test_params_without_augmentations_mean_none(study: Path):
    params = _params(study)  # the block as it was before the augmentation axis
    read = turbidity.read_study(params)
    assert read.augmentations == ["none"]
    text = _report(study)
    rows = _table(text, f"## {MODEL}")
    assert rows["turbid"]["`none` median (cm)"] == "6.0"
    assert not any("/ none" in column for column in rows["turbid"])  # nothing to compare
    _params(study, augmentations=["none", "none"])
    with pytest.raises(ValueError, match="'turbidity.augmentations': a name twice"):
        turbidity.read_study(params)
    _params(study, augmentations=[])
    with pytest.raises(ValueError, match="'turbidity.augmentations': expected a non-empty"):
        turbidity.read_study(params)


def test_bad_study_params_name_the_field(study: Path, capsys):
    params = yaml.safe_load((study / "params.yaml").read_text())
    params["turbidity"]["seeds"] = ["a"]
    (study / "params.yaml").write_text(yaml.safe_dump(params))
    out = study / "t.md"
    args = ["turbidity", "--params", str(study / "params.yaml"), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "params.yaml, field 'turbidity.seeds': expected integers, got ['a']" in err
    assert not out.exists()
    params["turbidity"]["waters"] = ["clear", "muddy"]
    params["turbidity"]["seeds"] = [1]
    (study / "params.yaml").write_text(yaml.safe_dump(params))
    assert main(args) == 2
    assert "muddy" in capsys.readouterr().err
    assert not out.exists()


def test_study_pipeline_is_outside_the_default_repro_and_reads_params():
    root = Path(__file__).resolve().parents[1]
    study = turbidity.read_study(root / "params.yaml")
    assert study.waters[0] == "clear" and len(study.seeds) >= 2
    stages = yaml.safe_load((root / "studies" / "turbidity" / "dvc.yaml").read_text())["stages"]
    assert {s["wdir"] if "wdir" in s else s["do"]["wdir"] for s in stages.values()} == {"../.."}
    assert "turbidity" not in (root / "dvc.yaml").read_text().split("stages:")[1]


def test_study_matrix_trains_and_evaluates_every_augmentation():
    """`dvc stage list` (DVC's own matrix expansion) from the project root: a train and an
    evaluate stage per model x augmentation x water x seed, in the folders the report reads;
    the recordings stay one per water x seed."""
    import subprocess

    from test_pipeline import DVC, ROOT

    study = turbidity.read_study(ROOT / "params.yaml")
    assert study.augmentations[:2] == ["none", "photometric"]
    listed = subprocess.run(
        [DVC, "stage", "list", "studies/turbidity/dvc.yaml"],
        cwd=ROOT, capture_output=True, text=True, check=True, timeout=120,
    ).stdout  # fmt: skip
    outputs = {}
    for line in listed.splitlines():
        name, _, out = line.split(maxsplit=2)
        outputs[name.split(":")[-1]] = out
    runs = study.runs()
    for model, augmentation, water, seed in runs:
        name = turbidity.run_name((model, augmentation, water, seed))
        stage = f"{model}-{augmentation}-{water}-{seed}"
        assert outputs[f"train@{stage}"] == f"models/turbidity/{name}"
        assert outputs[f"evaluate@{stage}"] == f"reports/turbidity/eval/{name}"
    verbs = [n.split("@")[0] for n in outputs]
    assert verbs.count("train") == verbs.count("evaluate") == len(runs)
    assert verbs.count("generate") == len(study.waters) * len(study.seeds)
    stages = yaml.safe_load((ROOT / "studies" / "turbidity" / "dvc.yaml").read_text())["stages"]
    assert "augmentation=${item.augmentation}" in stages["train"]["cmd"]
    assert "--models-dir models/turbidity" in stages["report"]["cmd"]
    assert "models/turbidity" in stages["report"]["deps"]


@pytest.mark.slow
def test_study_pipeline_end_to_end_on_tiny_data(tmp_path: Path):
    """`dvc repro studies/turbidity/dvc.yaml` in a scratch project: a table row per water,
    the figure, one MLflow run per augmentation x water x seed in its own experiment."""
    import shutil

    from test_pipeline import DVC, ROOT, TINY_PARAMS, ran_stages, run, scratch_project

    params = {
        **TINY_PARAMS,
        "recordings": {},
        "datasets": ["tank1"],
        "turbidity": {
            "scenario": "tank1",
            "frames": 60,
            "models": ["posenet_googlenet"],
            "waters": ["clear", "very_turbid"],
            "seeds": [1, 2],
            "augmentations": ["none", "photometric"],
            "water_variation": 0.25,
        },
    }
    env = scratch_project(tmp_path, params)
    # This study only: DVC parses every dvc.yaml in the project, and the novel-view
    # study's needs a `novel_views` block that these params do not have.
    shutil.copytree(ROOT / "studies" / "turbidity", tmp_path / "studies" / "turbidity")
    out = run([DVC, "repro", "studies/turbidity/dvc.yaml"], tmp_path, env).stdout
    cells = [f"{w}-{s}" for w in ("clear", "very_turbid") for s in (1, 2)]
    stages = {
        f"{verb}@{c}" for verb in ("generate", "ingest", "normalise", "baselines") for c in cells
    }
    stages |= {
        f"{verb}@posenet_googlenet-{a}-{c}"
        for verb in ("train", "evaluate")
        for a in ("none", "photometric")
        for c in cells
    }
    stages |= {"report"}
    assert {s.split(":")[-1] for s in ran_stages(out)} == stages
    assert not (tmp_path / "models" / "posenet_googlenet-tank1").exists()  # main pipeline idle
    report = tmp_path / "reports" / "turbidity"
    text = (report / "turbidity.md").read_text()
    rows, val = _table(text, f"## {MODEL}"), _table(text, f"### {MODEL}: validation")
    for water in ("clear", "very_turbid"):
        for a in ("none", "photometric"):  # the medians over the two seeds, cm
            assert re.fullmatch(r"\d+\.\d", rows[water][f"`{a}` median (cm)"]), rows
            assert re.fullmatch(r"\d+\.\d", val[water][f"`{a}` val median (cm)"]), val
        assert re.fullmatch(r"\d+\.\d\d", rows[water]["photometric / none"]), rows
    assert "## Problems" not in text
    assert cv2.imread(str(report / "error_vs_turbidity.png")) is not None
    raw = tmp_path / "data" / "turbidity" / "raw"
    loads = [
        json.loads((raw / f"clear-seed{s}" / "scenario.json").read_text())["water"]["particle_load"]
        for s in (1, 2)
    ]
    assert loads[0] != loads[1]  # each seed its own recording, particle loads included
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("uwpose-turbidity")
    runs = client.search_runs([experiment.experiment_id])
    assert len(runs) == 8 and all("test_position_error_m_median" in r.data.metrics for r in runs)
