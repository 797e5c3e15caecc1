"""The real DVC pipeline, end to end, on tiny built-in data in a scratch copy of the project."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

TINY_PARAMS = {
    "profile": "tiny",
    "generate": {
        "seed": 3,
        "water": "clear",
        "size": "64x48",
        "scenarios": {"tank1": {"frames": 90}},
    },
    "normalise": {"size": 40},
    "train": {
        "crop": 32,
        "batch_size": 16,
        "max_epochs": 1,
        "beta": 30,
        "seed": 1,
        "experiment": "demo",
    },
    "evaluate": {"batch_size": 32},
    "models": ["posenet_googlenet"],
    "datasets": ["tank1", "tank1_aug"],
}


def run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A scratch git + DVC project holding this repository's pipeline and configs."""
    work = tmp_path_factory.mktemp("project")
    for name in ("dvc.yaml", "conf", "src"):
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, work / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(source, work / name)
    (work / "params.yaml").write_text(yaml.safe_dump(TINY_PARAMS))
    env = {
        **os.environ,
        "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
        "UWPOSE_ROOT": str(work),
        "GIT_AUTHOR_NAME": "t",
        "GIT_AUTHOR_EMAIL": "t@example.org",
        "GIT_COMMITTER_NAME": "t",
        "GIT_COMMITTER_EMAIL": "t@example.org",
    }
    env.pop("MLFLOW_TRACKING_URI", None)
    run(["git", "init", "-q"], work, env)
    run([str(BIN / "dvc"), "init", "-q"], work, env)
    run([str(BIN / "dvc"), "repro"], work, env)
    return work, env


def test_repro_writes_results_table_metrics_and_plots(project):
    work, _ = project
    results = (work / "reports" / "results.md").read_text()
    assert "Tank 1" in results and "Tank 1 (Augmented)" in results
    for dataset in ("tank1", "tank1_aug"):
        metrics = json.loads(
            (
                work / "reports" / "eval" / f"posenet_googlenet-{dataset}" / "metrics.json"
            ).read_text()
        )
        assert metrics["n"] > 0
        for key in ("mean", "median"):
            assert metrics["position_error_m"][key] >= 0
            assert 0 <= metrics["orientation_error_deg"][key] <= 180
        png = work / "reports" / "eval" / f"posenet_googlenet-{dataset}" / "trajectory.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_mlflow_store_holds_one_run_per_model_and_dataset(project):
    work, _ = project
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{work / 'mlflow.db'}")
    runs = [r for e in client.search_experiments() for r in client.search_runs([e.experiment_id])]
    names = sorted(r.info.run_name for r in runs)
    assert names == ["posenet_googlenet-tank1", "posenet_googlenet-tank1_aug"]
    assert all("test_position_error_m_median" in r.data.metrics for r in runs)


def test_second_repro_runs_nothing(project):
    work, env = project
    status = run([str(BIN / "dvc"), "status"], work, env).stdout
    assert "Data and pipelines are up to date" in status
    out = run([str(BIN / "dvc"), "repro"], work, env).stdout
    assert "Running stage" not in out
