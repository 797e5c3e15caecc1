"""Hydra multiruns of ``uwpose train``: MLflow parent and nested trial runs, the sweep
summary table, and the submitit local launcher. Trials train a few batches of a tiny
toy floor (tests/test_train.py) through the real CLI."""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from test_train import run_cli, write_floor_dataset
from uwpose.config import app_config_dir, register_resolvers
from uwpose.normalise import normalise_dataset
from uwpose.tracking import SWEEP_SUMMARY_NAME, sweep_table, sweep_trials


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A normalised toy floor: 32 train, 8 val, 4 test frames at 40 px."""
    base = tmp_path_factory.mktemp("tiny")
    source = write_floor_dataset(base / "floor", {"train": 32, "val": 8, "test": 4})
    return normalise_dataset(source, base / "normalised" / "floor", size=40).root


def sweep_args(data: Path, sweep: Path, *overrides: str, uri: str | None = None) -> list[str]:
    """One epoch of two batches per trial, one thread, no progress bar; MLflow at ``uri``."""
    tracking = [f"logger.tracking_uri={uri}", "logger.log_checkpoint=false"] if uri else []
    return [
        "train",
        "-m",
        *overrides,
        f"data.root={data}",
        "data.name=floor",
        "data.crop=32",
        "data.batch_size=8",
        "trainer.max_epochs=1",
        "+trainer.limit_train_batches=2",
        "threads=1",
        *(tracking or ["logger=none"]),
        f"hydra.sweep.dir={sweep}",
        "callbacks.progress_bar=null",
        "+trainer.enable_progress_bar=false",
    ]


def child_runs(uri: str, sweep: Path) -> tuple[object, list]:
    """The sweep's parent run and the runs nested under it."""
    from mlflow import MlflowClient

    parent_id = json.loads((sweep / "mlflow_parent_run.json").read_text())["run_id"]
    client = MlflowClient(tracking_uri=uri)
    parent = client.get_run(parent_id)
    children = client.search_runs(
        [parent.info.experiment_id], filter_string=f"tags.mlflow.parentRunId = '{parent_id}'"
    )
    return parent, children


def test_multirun_nests_each_trial_under_a_parent_run(tiny: Path, tmp_path: Path) -> None:
    from mlflow import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    sweep = tmp_path / "sweep"
    args = sweep_args(tiny, sweep, "loss.beta=10,30", uri=uri)
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    parent, children = child_runs(uri, sweep)
    assert parent.info.status == "FINISHED"
    assert parent.data.tags["uwpose.sweep_dir"] == str(sweep)
    assert sorted(run.data.tags["beta"] for run in children) == ["10.0", "30.0"]
    for run in children:
        assert "val/position_median_m" in run.data.metrics
    summaries = [json.loads((sweep / t / "train_summary.json").read_text()) for t in "01"]
    assert {s["mlflow_run_id"] for s in summaries} == {run.info.run_id for run in children}
    assert all((sweep / t / "best.ckpt").is_file() for t in "01")
    # The summary table: printed, written beside the trials, logged to the parent run.
    table = (sweep / SWEEP_SUMMARY_NAME).read_text()
    assert table in result.stdout
    rows = table.splitlines()[2:]
    for trial, (row, summary) in enumerate(zip(rows, summaries, strict=True)):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[:2] == [str(trial), f"loss.beta={(10, 30)[trial]}"]
        assert cells[2] == f"{summary['best_val_position_median_m']:.4f}"
        assert cells[3] == f"{summary['best_val_orientation_median_deg']:.2f}"
        assert cells[6] == f"{summary['best_val_score']:.4f}"
    artifacts = MlflowClient(tracking_uri=uri).list_artifacts(parent.info.run_id)
    assert SWEEP_SUMMARY_NAME in {a.path for a in artifacts}


@pytest.mark.slow  # 55 s on a loaded 2-core CPU: one trial's process start and epoch
def test_multirun_with_the_corner_lstm_preset(tiny: Path, tmp_path: Path) -> None:
    # The corner-scanning head is a preset like the others: a sweep may choose it.
    sweep = tmp_path / "sweep"
    args = sweep_args(tiny, sweep, "model=poselstm_corners_resnet50")
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((sweep / "0" / "train_summary.json").read_text())
    assert summary["model"] == "poselstm_corners_resnet50" and summary["head"] == "lstm_corners"
    assert (sweep / "0" / "best.ckpt").is_file() and summary["failure"] is None


def test_sweep_table_shows_what_varies_and_marks_missing_results(tmp_path: Path) -> None:
    for trial, beta in enumerate((10, 30)):
        (tmp_path / str(trial) / ".hydra").mkdir(parents=True)
        overrides = f"- loss.beta={beta}\n- data.name=tank1\n"
        (tmp_path / str(trial) / ".hydra" / "overrides.yaml").write_text(overrides)
    summary = {"best_val_position_median_m": 0.123456, "best_val_orientation_median_deg": 4.5}
    summary |= {"val_mean_baseline_position_median_m": 0.5, "best_epoch": 3}
    summary |= {"best_val_score": 0.2020}
    (tmp_path / "0" / "train_summary.json").write_text(json.dumps(summary))
    assert sweep_table(sweep_trials(tmp_path)).splitlines() == [
        "| trial | overrides | val position median (m) | val orientation median (deg) "
        "| mean-position baseline (m) | best epoch | val score (m) |",
        "|---|---|---|---|---|---|---|",
        "| 0 | loss.beta=10 | 0.1235 | 4.50 | 0.5000 | 3 | 0.2020 |",
        "| 1 | loss.beta=30 | - | - | - | - | - |",  # failed or unfinished
    ]


@pytest.mark.slow
def test_the_issue_sweep_runs_six_nested_trials(tiny: Path, tmp_path: Path) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    sweep = tmp_path / "sweep"
    grid = ("loss.beta=10,30,100", "model.backbone=googlenet,resnet50")
    result = run_cli(*sweep_args(tiny, sweep, *grid, uri=uri), cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    parent, children = child_runs(uri, sweep)
    assert parent.info.status == "FINISHED"
    trials = {(run.data.tags["beta"], run.data.tags["backbone"]) for run in children}
    assert len(children) == 6
    assert trials == set(itertools.product(("10.0", "30.0", "100.0"), ("googlenet", "resnet50")))
    for run in children:
        assert run.info.status == "FINISHED"
        assert {"val/position_median_m", "best_val_position_median_m"} <= set(run.data.metrics)
    table = (sweep / SWEEP_SUMMARY_NAME).read_text().splitlines()
    assert len(table) == 2 + 6 and "| 5 | loss.beta=100 model.backbone=resnet50 |" in table[-1]


def test_local_jobs_launcher_config_extends_submitit_local() -> None:
    register_resolvers()
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=local_jobs"], return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert (
        launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher"
    )
    assert launcher.cpus_per_task == 2 and launcher.gpus_per_node == 0


@pytest.mark.slow
def test_two_job_sweep_through_submitit_local(tiny: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    args = sweep_args(
        tiny, sweep, "hydra/launcher=submitit_local", "model.backbone=googlenet,resnet18"
    )
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    backbones = {
        json.loads((sweep / t / "train_summary.json").read_text())["backbone"] for t in "01"
    }
    assert backbones == {"googlenet", "resnet18"}
    assert (sweep / SWEEP_SUMMARY_NAME).read_text().count("\n") == 2 + 2


_OPEN_STORE = """
import sys, time
from pathlib import Path
from uwpose.tracking import initialise_store
from mlflow import MlflowClient
go = Path(sys.argv[2])
Path(sys.argv[3]).touch()  # imports done
while not go.exists():
    time.sleep(0.005)
initialise_store(sys.argv[1])
MlflowClient(tracking_uri=sys.argv[1]).get_experiment_by_name("uwpose")
"""


def test_processes_opening_one_new_sqlite_store_at_once_all_succeed(tmp_path: Path) -> None:
    """Two `uwpose train` runs started together on a new store (two terminals, a parallel
    launcher): without the lock one of them died with "table ... already exists"."""
    import subprocess
    import sys

    uri = f"sqlite:///{tmp_path / 'store' / 'mlflow.db'}"
    go = tmp_path / "go"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _OPEN_STORE, uri, str(go), str(tmp_path / f"ready{i}")],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(4)
    ]
    deadline = time.monotonic() + 120
    while len(list(tmp_path.glob("ready*"))) < 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    go.touch()  # all four at once
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    assert [code for code, _ in results] == [0] * 4, "\n".join(err[-800:] for _, err in results)
