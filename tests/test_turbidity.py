"""`uwpose turbidity`: the study's table, figure and metrics from its evaluations."""

from __future__ import annotations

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
# position medians (m) per (water, seed): the report takes the median over seeds
ERRORS = {
    ("clear", 1): 0.02,
    ("clear", 2): 0.04,
    ("turbid", 1): 0.05,
    ("turbid", 2): 0.07,
    ("very_turbid", 1): 0.2,
}


@pytest.fixture()
def study(tmp_path: Path) -> Path:
    params = {
        "turbidity": {
            "scenario": "tank1",
            "frames": 90,
            "models": ["posenet_googlenet"],
            "waters": WATERS,
            "seeds": SEEDS,
        }
    }
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    for (water, seed), error in ERRORS.items():
        metrics_json = {**_block(error, 10 * error), "baselines": {"mean_pose": _block(0.25, 9)}}
        write_json(
            tmp_path / "eval" / f"posenet_googlenet-{water}-seed{seed}" / "metrics.json",
            metrics_json,
        )
    for i, water in enumerate(WATERS[:2]):
        images = np.full((2, 8, 8, 3), 60 * (i + 1), np.uint8)
        (tmp_path / "norm" / f"{water}-seed1" / "test").mkdir(parents=True)
        np.save(tmp_path / "norm" / f"{water}-seed1" / "test" / "images.npy", images)
    return tmp_path


def _row(text: str, water: str) -> list[str]:
    line = next(ln for ln in text.splitlines() if ln.startswith(f"| `{water}` |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_table_medians_over_seeds_ratio_to_clear_and_missing_runs(study: Path):
    out = study / "reports" / "turbidity.md"
    code = main(
        [
            "turbidity", "--params", str(study / "params.yaml"), "--eval-dir",
            str(study / "eval"), "--normalised-dir", str(study / "norm"), "--out", str(out),
            "--figure", str(study / "reports" / "fig.png"),
            "--metrics-out", str(study / "reports" / "metrics.json"),
        ]
    )  # fmt: skip
    assert code == 0
    text = out.read_text()
    clear, turbid, very = (_row(text, w) for w in WATERS)
    # water, c, direct left, seed 1, seed 2, median, x clear, orientation, baseline
    assert clear[3:7] == ["2.0", "4.0", "3.0", "1.00"]
    assert turbid[3:7] == ["5.0", "7.0", "6.0", "2.00"]
    assert very[3:7] == ["20.0", "not run", "20.0", "6.67"]
    assert turbid[7] == "0.60" and clear[8] == "25.0"
    # beam attenuation of conf/water/turbid.yaml: c = a + b (R/G/B) and exp(-c_G * 1 m)
    assert turbid[1] == "1.45/1.38/1.58" and turbid[2] == "25%"
    assert "posenet_googlenet-very_turbid-seed2/metrics.json: missing; shown as not run" in text
    assert "![error against turbidity](fig.png)" in text
    summary = read_json(study / "reports" / "metrics.json")
    assert summary["posenet_googlenet"]["turbid"]["position_median_m"] == pytest.approx(0.06)
    assert summary["baseline"]["clear"]["position_median_m"] == pytest.approx(0.25)
    assert "## posenet_googlenet" in text
    figure = cv2.imread(str(study / "reports" / "fig.png"))
    assert figure is not None and figure.shape[1] > 800  # two panels and a row of frames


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


@pytest.mark.slow
def test_study_pipeline_end_to_end_on_tiny_data(tmp_path: Path):
    """`dvc repro studies/turbidity/dvc.yaml` in a scratch project: a table row per water,
    the figure, one MLflow run per water x seed in its own experiment."""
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
            "water_variation": 0.25,
        },
    }
    env = scratch_project(tmp_path, params)
    shutil.copytree(ROOT / "studies", tmp_path / "studies")
    out = run([DVC, "repro", "studies/turbidity/dvc.yaml"], tmp_path, env).stdout
    cells = [f"{w}-{s}" for w in ("clear", "very_turbid") for s in (1, 2)]
    stages = {f"{verb}@{c}" for verb in ("generate", "ingest", "normalise") for c in cells}
    stages |= {f"{verb}@posenet_googlenet-{c}" for verb in ("train", "evaluate") for c in cells}
    stages |= {"report"}
    assert {s.split(":")[-1] for s in ran_stages(out)} == stages
    assert not (tmp_path / "models" / "posenet_googlenet-tank1").exists()  # main pipeline idle
    report = tmp_path / "reports" / "turbidity"
    text = (report / "turbidity.md").read_text()
    for water in ("clear", "very_turbid"):
        row = _row(text, water)
        assert re.fullmatch(r"\d+\.\d", row[5]), row  # the median over the two seeds, cm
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
    assert len(runs) == 4 and all("test_position_error_m_median" in r.data.metrics for r in runs)
