"""`uwpose report`: Table 1 layout, baselines, learning check, missing cells."""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path

import numpy as np
import pytest

from uwpose import metrics, report
from uwpose.atomic import read_json, write_json


def _block(position_m: float, orientation_deg: float) -> dict:
    n = 5
    errors = metrics.PoseErrors(
        position_m=np.full(n, position_m),
        orientation_deg=np.full(n, orientation_deg),
        axis_m=np.full((n, 3), position_m / 2),
        rpy_deg=np.full((n, 3), orientation_deg / 2),
    )
    return metrics.error_report(errors, [[0.01, 1.0], [0.05, 5.0]])


def _write_eval(eval_dir: Path, model: str, dataset: str, position_m: float) -> None:
    out = eval_dir / f"{model}-{dataset}"
    out.mkdir(parents=True)
    result = {
        "model": model,
        "dataset": dataset,
        "split": "test",
        **_block(position_m, 1.5),
        "checkpoint": f"models/{model}-{dataset}/best.ckpt",
        "mlflow_run_id": f"run-{model}-{dataset}",
        "dataset_fingerprint": f"fp-{dataset}",
        "inference_ms_per_image": 3.25,
        "baselines": {
            "mean_pose": _block(0.3, 20.0),
            "nearest_neighbour": _block(0.08, 4.0),
            "densevlad": _block(0.07, 3.0),
        },
    }
    write_json(out / "metrics.json", result)
    for figure in report.FIGURES:
        (out / figure).write_bytes(b"\x89PNG")


@pytest.fixture()
def evals(tmp_path: Path) -> Path:
    eval_dir = tmp_path / "reports" / "eval"
    _write_eval(eval_dir, "posenet_googlenet", "tank1", 0.05)  # below 0.3 / 3
    _write_eval(eval_dir, "posenet_resnet50", "tank1", 0.2)  # not below
    _write_eval(eval_dir, "poselstm_resnet50", "simulator", 0.02)
    normalised = tmp_path / "data" / "normalised"
    for dataset, fingerprint in (("tank1", "fp-tank1"), ("simulator", "fp-new")):
        write_json(normalised / dataset / "stats.json", {"source_fingerprint": fingerprint})
    return eval_dir


def _row(text: str, label: str) -> list[str]:
    line = next(ln for ln in text.splitlines() if ln.startswith(f"| {label} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_table_has_paper_layout_and_not_run_cells(evals: Path, tmp_path: Path):
    out = tmp_path / "reports" / "results.md"
    results = report.write_report(evals, out, tmp_path / "data" / "normalised")
    text = out.read_text()
    assert len(results.metrics) == 3
    header = next(ln for ln in text.splitlines() if ln.startswith("| Dataset |"))
    assert "Baseline model (GoogLeNet) | with ResNet-50 | with LSTM" in header
    assert "Mean pose (train) | Nearest neighbour (thumbnail) | DenseVLAD retrieval" in header
    tank1 = _row(text, "Tank 1")
    assert tank1[1] == "0.05 m, 1.5° (median 0.05 m, 1.5°)"
    assert tank1[2].startswith("0.2 m")
    assert tank1[3] == "not run"
    assert tank1[4] == "0.3 m, 20° (median 0.3 m, 20°)"
    assert tank1[5].startswith("0.08 m, 4°")
    assert tank1[6].startswith("0.07 m, 3°")
    assert _row(text, "Tank 2")[1:] == ["not run"] * 6
    assert _row(text, "Tank 1 (Augmented)")[1:] == ["not run"] * 6


def test_learning_check_line_per_dataset(evals: Path, tmp_path: Path):
    out = tmp_path / "results.md"
    report.write_report(evals, out)
    line = next(ln for ln in out.read_text().splitlines() if ln.startswith("- **Tank 1**"))
    assert "baseline median 0.3 m, a third is 0.1 m" in line
    assert "posenet_googlenet 0.05 m below" in line
    assert "posenet_resnet50 0.2 m NOT below" in line
    assert "poselstm_resnet50 not run" in line


def test_paper_reference_table_figures_and_provenance(evals: Path, tmp_path: Path):
    out = tmp_path / "reports" / "results.md"
    report.write_report(evals, out, tmp_path / "data" / "normalised")
    text = out.read_text()
    reference = text.split("## Seed paper, Table 1 (reference)")[1].split("## Details")[0]
    assert "real ROV" in reference and "not a like-for-like" in reference
    assert _row(reference, "Tank 1")[1:] == [
        "0.0427 m, 1.29°",
        "0.0507 m, 1.17°",
        "0.034 m, 0.786°",
    ]
    assert _row(reference, "Tank 1 (Augmented)")[1] == "NA"
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert "eval/posenet_googlenet-tank1/trajectory.png" in links
    assert all((out.parent / link).is_file() for link in links)
    assert "`run-posenet_resnet50-tank1`" in text
    assert "fp-simulator (STALE: normalised data now fp-new)" in text
    assert re.search(r"git commit: `([0-9a-f]{40}|unknown)", text)
    assert "100.0%" in text and "3.25" in text  # accuracy within 5cm/5deg, ms per image


def test_missing_and_corrupt_evaluations_never_crash(tmp_path: Path):
    eval_dir = tmp_path / "eval"
    (eval_dir / "posenet_googlenet-tank2").mkdir(parents=True)
    (eval_dir / "posenet_googlenet-tank2" / "metrics.json").write_text("{not json")
    (eval_dir / "posenet_resnet50-tank2").mkdir()
    write_json(eval_dir / "posenet_resnet50-tank2" / "metrics.json", {"model": "x"})
    out = tmp_path / "results.md"
    results = report.write_report(eval_dir, out, tmp_path / "missing")
    text = out.read_text()
    assert results.metrics == {}
    assert len(results.problems) == 2
    assert _row(text, "Tank 2")[1:] == ["not run"] * 6
    assert "not valid JSON" in text and "## Problems" in text


def test_cli_report_with_chosen_datasets_and_models(evals: Path, tmp_path: Path, caplog):
    out = tmp_path / "custom.md"
    argv = ["report", "--eval-dir", str(evals), "--out", str(out)]
    argv += ["--datasets", "tank1", "--models", "posenet_googlenet", "my_model"]
    argv += ["--metrics-out", str(tmp_path / "metrics.json")]
    parser = argparse.ArgumentParser()
    report.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    with caplog.at_level(logging.INFO, logger="uwpose"):
        assert args.func(args) == 0
    assert f"wrote {out}: 1 of 2 cells" in caplog.messages
    text = out.read_text()
    assert "| Dataset | Baseline model (GoogLeNet) | my_model |" in text
    assert "Simulator" not in text.split("## Learning check")[0]
    summary = read_json(tmp_path / "metrics.json")
    assert list(summary) == ["tank1"]
    assert list(summary["tank1"]) == [
        "posenet_googlenet",
        "baseline_mean_pose",
        "baseline_nearest_neighbour",
        "baseline_densevlad",
    ]
    assert summary["tank1"]["posenet_googlenet"]["position_median_m"] == pytest.approx(0.05)


def test_compare_prints_runs_side_by_side_by_id_or_name(tmp_path: Path):
    import mlflow

    from uwpose import compare

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = mlflow.tracking.MlflowClient(uri)
    experiment = client.create_experiment("cmp", artifact_location=str(tmp_path / "artifacts"))
    ids = []
    for name, median in (("posenet_googlenet-tank1", 0.0123), ("poselstm_resnet50-tank1", 0.5)):
        run = client.create_run(experiment, run_name=name)
        client.log_param(run.info.run_id, "model", name.split("-")[0])
        client.log_metric(run.info.run_id, "test_position_error_m_median", median)
        client.log_metric(run.info.run_id, "test_accuracy_5cm_5deg", 0.75)
        ids.append(run.info.run_id)
    text = compare.compare([ids[0], "poselstm_resnet50-tank1"], uri, ["test_position_*", "nope"])
    lines = text.splitlines()
    assert lines[0].split("|")[2].strip() == ids[0][:12]
    assert [c.strip() for c in lines[2].split("|")[1:-1]] == [
        "run name",
        "posenet_googlenet-tank1",
        "poselstm_resnet50-tank1",
    ]
    row = next(ln for ln in lines if "test_position_error_m_median" in ln)
    assert [c.strip() for c in row.split("|")[2:4]] == ["0.0123", "0.5"]
    assert "test_accuracy" not in text
    with pytest.raises(ValueError, match="no run with that id or run name"):
        compare.compare(["missing-run"], uri, ["*"])


def _write_unexplored(eval_dir: Path, model: str, dataset: str, position_m: float) -> None:
    _write_eval(eval_dir, model, dataset, position_m)
    path = eval_dir / f"{model}-{dataset}" / "metrics.json"
    write_json(path, {**read_json(path), "split": "unexplored"})


def test_unexplored_pass_gets_its_own_table_and_metrics(evals: Path, tmp_path: Path):
    unexplored = tmp_path / "reports" / "eval-unexplored"
    _write_unexplored(unexplored, "posenet_googlenet", "tank1", 0.15)
    skipped = unexplored / "posenet_resnet50-tank1"
    skipped.mkdir(parents=True)
    write_json(skipped / "metrics.json", {"split": "unexplored", "n": 0, "skipped": "no rows"})
    out = tmp_path / "reports" / "results.md"
    report.write_report(evals, out, metrics_out=tmp_path / "m.json", unexplored_dir=unexplored)
    text = out.read_text()
    section = text.split("## Unexplored pass")[1].split("## Learning check")[0]
    row = _row(section, "Tank 1")
    assert row[1].startswith("0.15 m") and row[2] == "not run"  # a skipped pass is no cell
    assert _row(text, "Tank 1")[1].startswith("0.05 m")  # the test table is unchanged
    summary = read_json(tmp_path / "m.json")
    assert summary["tank1_unexplored"]["posenet_googlenet"]["position_median_m"] == 0.15


def test_orientation_check_retrieval_and_beta_in_words(evals: Path, tmp_path: Path):
    path = evals / "posenet_googlenet-tank1" / "metrics.json"
    write_json(path, {**read_json(path), "beta": 3.0, "position_units": "metric"})
    out = tmp_path / "results.md"
    report.write_report(evals, out)
    text = out.read_text()
    lines = text.splitlines()
    at = lines.index(next(ln for ln in lines if ln.startswith("- **Tank 1**, position")))
    # mean orientation 20 deg: a rotating dataset, half is 10; the models' 1.5 deg is below
    assert "half is 10°" in lines[at + 1] and "posenet_googlenet 1.5° below" in lines[at + 1]
    retrieval = text.split("## Against retrieval")[1].split("## Loss weight")[0]
    assert (
        "best model posenet_googlenet 0.05 m against the best retrieval's 0.07 m (thumbnail "
        "0.08 m, DenseVLAD 0.07 m; median position): beats it by 1.40x." in retrieval
    )
    assert "- **Simulator**: best model poselstm_resnet50 0.02 m" in retrieval
    assert (
        "beta 3 on metres: 1 cm of position error costs as much as 0.382° of orientation "
        "error, 1 m as much as 38.4°." in text
    )
    details = text.split("## Details")[1].splitlines()
    assert details[2].startswith("| Dataset | Model | n | RMSE position | p90 position |")
    assert "| Tank 1 | Baseline model (GoogLeNet) | 5 | 0.05 m | 0.05 m |" in text
    assert report.beta_in_words(0.5) == (
        "- beta 0.5 on metres: 1 cm of position error costs as much as 2.29° of orientation "
        "error, 1 m more than any rotation (180° costs as much as 0.71 m)."
    )


def test_orientation_is_not_checked_where_the_dataset_hardly_rotates(tmp_path: Path):
    eval_dir = tmp_path / "eval"
    _write_eval(eval_dir, "posenet_googlenet", "tank1", 0.05)
    path = eval_dir / "posenet_googlenet-tank1" / "metrics.json"
    data = read_json(path)
    data["baselines"]["mean_pose"] = _block(0.3, 0.8)  # translation only: tracker noise
    data["baselines"]["nearest_neighbour"] = _block(0.01, 0.5)
    del data["baselines"]["densevlad"]  # evaluations from before DenseVLAD: thumbnail only
    write_json(path, data)
    out = tmp_path / "results.md"
    report.write_report(eval_dir, out, datasets=["tank1"])
    text = out.read_text()
    assert "Orientation: not checked, the dataset hardly rotates" in text
    assert "does NOT beat it" in text


def test_seed_spread_over_the_main_and_further_seeds(evals: Path, tmp_path: Path):
    # Further seeds of posenet_googlenet on tank 1: 0.03 m and 0.12 m (the limit is 0.1 m).
    for seed, position in ((7, 0.03), (8, 0.12)):
        _write_eval(evals, "posenet_googlenet", f"tank1-seed{seed}", position)
    out = tmp_path / "results.md"
    results = report.write_report(evals, out, seed=42, extra_seeds=[7, 8, 42])
    assert results.extra_seeds == [7, 8]  # the main seed is not counted twice
    section = out.read_text().split("## Seed spread")[1].split("\n## ")[0]
    assert "training seeds (42, 7, 8)" in section
    row = _row(section, "Tank 1")
    # median of 0.05 (seed 42), 0.03 and 0.12; one seed misses the position check
    assert row[1] == "0.05 m (0.03 m to 0.12 m), 1.5° (1.5° to 1.5°); learned 2/3"
    assert row[2] == "0.2 m (0.2 m to 0.2 m), 1.5° (1.5° to 1.5°); learned 0/1"
    assert _row(out.read_text(), "Tank 1")[1].startswith("0.05 m")  # main table: seed 42


def test_one_seed_says_how_to_get_a_spread(evals: Path, tmp_path: Path):
    out = tmp_path / "results.md"
    report.write_report(evals, out, seed=42)
    section = out.read_text().split("## Seed spread")[1].split("\n## ")[0]
    assert "One training seed (seed 42)" in section and "`train.seeds`" in section


def test_params_seeds_are_read_and_checked(tmp_path: Path):
    params = tmp_path / "params.yaml"
    params.write_text("train:\n  seed: 42\n  seeds: [1, 2]\n")
    assert report.read_seeds(params) == (42, [1, 2])
    params.write_text("train:\n  seed: 42\n  seeds: one\n")
    with pytest.raises(ValueError, match=r"params.yaml, field 'train.seeds': expected a list"):
        report.read_seeds(params)
