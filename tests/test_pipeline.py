"""The real DVC pipeline, end to end, on tiny data in a scratch git + DVC copy of the project.

One module fixture runs the tiny `dvc repro` once (built-in tank1, its augmented copy and an
own recording: a small MCAP bag written by the generator and added as the README says), then
commits it; the tests reuse it for the second repro, plots, a remote round trip and an
experiment.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DVC = str(BIN / "dvc")
# What a clone of the project holds that the pipeline needs (data and outputs come from DVC).
PROJECT_FILES = ("dvc.yaml", ".gitignore", ".dvcignore", "conf", "src")

OWN_RECORDING = {
    "path": "data/raw/my_dive",
    "format": "rosbag",
    "config": "data/raw/my_dive/ingest.yaml",
    "label": "My dive",
}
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
        "seeds": [],
        "experiment": "demo",
    },
    "evaluate": {"batch_size": 32},
    "models": ["posenet_googlenet"],
    "recordings": {"my_dive": OWN_RECORDING},
    "datasets": ["tank1", "tank1_aug", "my_dive"],
}
CELLS = [f"posenet_googlenet-{d}" for d in TINY_PARAMS["datasets"]]


def run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{result.stdout}\n{result.stderr}"
    return result


def project_env(work: Path) -> dict[str, str]:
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
    return env


def scratch_project(work: Path, params: dict) -> dict[str, str]:
    """A git + DVC project at ``work`` holding this repository's pipeline and ``params``."""
    for name in PROJECT_FILES:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, work / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(source, work / name)
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    env = project_env(work)
    run(["git", "init", "-q"], work, env)
    run([DVC, "init", "-q"], work, env)
    shutil.copytree(ROOT / ".dvc" / "plots", work / ".dvc" / "plots")  # plot templates
    shutil.copy2(ROOT / ".dvc" / "config", work / ".dvc" / "config")  # the offline page
    return env


def commit(work: Path, env: dict[str, str], message: str) -> None:
    run(["git", "add", "-A"], work, env)
    run(["git", "commit", "-q", "-m", message], work, env)


def add_own_recording(work: Path, env: dict[str, str]) -> None:
    """A small ROS 2 MCAP bag per pass in data/raw/my_dive, its ingest config, `dvc add`."""
    made = work / ".scratch" / "dive"
    run(
        [str(BIN / "uwpose"), "generate", "tank2", "--out", str(made), "--frames", "60"]
        + ["--size", "64x48", "--seed", "5", "--no-preview", "--quiet"],
        work,
        env,
    )
    recording = work / OWN_RECORDING["path"]
    recording.parent.mkdir(parents=True)
    shutil.copytree(made / "bags", recording / "bags")  # only the bags, as a ROV records them
    shutil.rmtree(work / ".scratch")
    config = {
        "format": "rosbag",
        "world_frame": {"description": "test tank, origin at the floor centre, z up"},
        "stereo": {"require": True},
    }
    (work / OWN_RECORDING["config"]).write_text(yaml.safe_dump(config))
    run([DVC, "add", OWN_RECORDING["path"]], work, env)


def ran_stages(output: str) -> set[str]:
    return set(re.findall(r"Running stage '([^']+)'", output))


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The tiny pipeline reproduced once and committed."""
    work = tmp_path_factory.mktemp("project")
    env = scratch_project(work, TINY_PARAMS)
    add_own_recording(work, env)
    run([DVC, "repro"], work, env)
    commit(work, env, "tiny repro")
    return work, env


def test_repro_writes_results_table_metrics_and_plots(project):
    work, _ = project
    results = (work / "reports" / "results.md").read_text()
    assert "Tank 1" in results and "Tank 1 (Augmented)" in results
    for cell in CELLS:
        metrics = json.loads((work / "reports" / "eval" / cell / "metrics.json").read_text())
        assert metrics["n"] > 0
        for key in ("mean", "median"):
            assert metrics["position_error_m"][key] >= 0
            assert 0 <= metrics["orientation_error_deg"][key] <= 180
        png = work / "reports" / "eval" / cell / "trajectory.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_own_recording_from_params_to_a_row_of_the_results(project):
    work, _ = project
    metadata = json.loads((work / "data" / "datasets" / "my_dive" / "metadata.json").read_text())
    assert metadata["world_frame"]["description"].startswith("test tank")
    results = (work / "reports" / "results.md").read_text()
    row = next(line for line in results.splitlines() if line.startswith("| My dive |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cells) == 5  # dataset, the one model, three baselines
    assert all(re.match(r"\d[\d.e-]* m, \d[\d.e-]*° \(median ", c) for c in cells[1:]), row
    summary = json.loads((work / "reports" / "metrics.json").read_text())
    # Each dataset's test pass, and its unexplored pass (outside the training envelope).
    datasets = {"tank1", "tank1_aug", "my_dive"}
    assert set(summary) == datasets | {f"{d}_unexplored" for d in datasets}
    assert summary["my_dive"]["posenet_googlenet"]["position_median_m"] >= 0


def test_mlflow_store_holds_one_run_per_model_and_dataset(project):
    work, _ = project
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{work / 'mlflow.db'}")
    runs = [r for e in client.search_experiments() for r in client.search_runs([e.experiment_id])]
    # Only the runs of the fixture's repro: an experiment test may add its own later.
    names = sorted(r.info.run_name for r in runs if r.data.tags.get("beta") == "30.0")
    assert names == sorted(CELLS)
    assert all("test_position_error_m_median" in r.data.metrics for r in runs)


@pytest.mark.server
def test_the_mlflow_ui_lists_every_run_of_the_pipeline(project):
    """`mlflow ui` on the pipeline's store, as the README says to start it, answers its
    page and, through the REST API its page reads, every model x dataset run with its
    test metrics and MLflow's source tags."""
    import urllib.request

    from conftest import mlflow_on_loopback

    work, _ = project

    def post(uri: str, path: str, body: dict) -> dict:
        request = urllib.request.Request(
            f"{uri}/api/2.0/mlflow/{path}",
            data=json.dumps(body).encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())

    store = f"sqlite:///{work / 'mlflow.db'}"
    with mlflow_on_loopback("ui", "--backend-store-uri", store, cwd=work) as uri:
        with urllib.request.urlopen(uri, timeout=30) as response:
            assert "<title>MLflow</title>" in response.read().decode()
        experiments = post(uri, "experiments/search", {"max_results": 100})["experiments"]
        ids = [e["experiment_id"] for e in experiments]
        runs = post(uri, "runs/search", {"experiment_ids": ids, "max_results": 1000})["runs"]
    tags = [{t["key"]: t["value"] for t in r["data"].get("tags", [])} for r in runs]
    metrics = [{m["key"] for m in r["data"].get("metrics", [])} for r in runs]
    ours = [i for i, t in enumerate(tags) if t.get("beta") == "30.0"]  # the fixture's repro
    assert sorted(tags[i]["mlflow.runName"] for i in ours) == sorted(CELLS)
    for i in ours:
        assert "test_position_error_m_median" in metrics[i]
        cell = tags[i]["mlflow.runName"]
        unexplored = json.loads(
            (work / "reports/eval-unexplored" / cell / "metrics.json").read_text()
        )
        # A dataset without an unexplored pass: its metrics.json says so, nothing is logged.
        assert (unexplored["n"] > 0) == ("unexplored_position_error_m_median" in metrics[i])
        assert tags[i]["mlflow.source.name"] == "uwpose train"


def test_an_export_logged_as_an_mlflow_model_answers_mlflow_models_serve(
    project, tmp_path, monkeypatch
):
    """`uwpose export --mlflow` logs the export into the training run as a pyfunc with a
    signature; `mlflow models serve` on loopback answers a request with the pose that
    uwpose.load gives for the same image file."""
    import base64
    import urllib.request

    import uwpose
    from conftest import mlflow_on_loopback
    from uwpose.dataset import load_dataset
    from uwpose.inference import read_image

    work, env = project
    checkpoint = work / "models" / CELLS[0] / "best.ckpt"
    export = tmp_path / "pose.onnx"
    argv = ["--checkpoint", str(checkpoint), "--format", "onnx", "--out", str(export)]
    run([str(BIN / "uwpose"), "export", *argv, "--mlflow"], work, env)
    summary = json.loads((checkpoint.parent / "train_summary.json").read_text())
    dataset = load_dataset(work / "data" / "datasets" / "tank1")
    image = dataset.image_path(dataset.split("test").images[0])
    expected = uwpose.load(export).predict(read_image(image)).as_vector()

    monkeypatch.setenv("MLFLOW_TRACKING_URI", summary["tracking_uri"])
    # `mlflow models serve` execs uvicorn by name: the venv's bin must be on PATH, as it is
    # in an activated environment.
    monkeypatch.setenv("PATH", f"{BIN}{os.pathsep}{os.environ['PATH']}")
    model = f"runs:/{summary['mlflow_run_id']}/model"
    serve = ("serve", "-m", model, "--env-manager", "local")
    with mlflow_on_loopback("models", *serve, cwd=tmp_path) as uri:
        encoded = base64.b64encode(image.read_bytes()).decode()
        body = {"dataframe_split": {"columns": ["image"], "data": [[encoded]]}}
        request = urllib.request.Request(
            f"{uri}/invocations",
            data=json.dumps(body).encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=60) as response:
            answer = json.loads(response.read())["predictions"][0]
    served = [answer[k] for k in ("px", "py", "pz", "qw", "qx", "qy", "qz")]
    np.testing.assert_allclose(served, expected, atol=1e-6)


def test_second_repro_runs_nothing(project):
    work, env = project
    status = run([DVC, "status"], work, env).stdout
    assert "Data and pipelines are up to date" in status
    out = run([DVC, "repro"], work, env).stdout
    assert "Running stage" not in out


def test_plots_show_renders_vega_and_png_files(project, tmp_path):
    work, env = project
    out = tmp_path / "plots"
    run([DVC, "plots", "show", "--out", str(out)], work, env)
    html = (out / "index.html").read_text()
    # Offline: the Vega scripts are inline (.dvc/plots/offline.html), nothing is fetched.
    assert not re.search(r"<script[^>]+src=", html) and "cdn.jsdelivr" not in html
    assert "<!-- vega-embed 6." in html and html.count("vegaEmbed(") >= len(CELLS)
    images = re.findall(r'<img src="([^"]+\.png)"', html)
    for cell in CELLS:
        for figure in ("trajectory", "error_cdf", "error_time"):
            assert any(cell in src and figure in src for src in images), (cell, figure)
    # The images are local copies beside the HTML, readable without a network.
    for src in images:
        assert (out / src).read_bytes()[:4] == b"\x89PNG"
    shown = run([DVC, "plots", "show", "--json", "--out", str(tmp_path / "json")], work, env)
    cdf = json.loads(shown.stdout)["data"][f"reports/eval/{CELLS[0]}/error_cdf.csv"][0]
    assert cdf["content"]["encoding"]["color"]["field"] == "predictor"
    predictors = {row["predictor"] for row in cdf["content"]["data"]["values"]}
    assert predictors == {"posenet_googlenet", "mean pose", "nearest neighbour", "DenseVLAD"}


BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def headless_browser() -> str:
    """A Chromium on PATH, or skip: CI installs one (.ci/run), elsewhere apt's `chromium`."""
    found = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
    if found is None:
        pytest.skip("no Chromium on PATH (apt-get install chromium): the page is not opened")
    return found


def browse(browser: str, page: Path, *action: str) -> subprocess.CompletedProcess:
    """Chromium headless on a file, with 20 s of virtual time for its scripts to run."""
    argv = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
            "--window-size=1400,2000", "--virtual-time-budget=20000", *action,
            page.as_uri()]  # fmt: skip
    return subprocess.run(argv, capture_output=True, text=True, timeout=180, check=True)


def test_plots_show_page_draws_every_plot_offline_in_headless_chromium(project, tmp_path):
    """`dvc plots show` opened in a browser with no network: every Vega plot draws (its
    canvas gets a size, which vega-embed gives it only once the view ran on a non-empty
    spec) and the page is not blank; a screenshot is kept in the test's folder."""
    browser = headless_browser()
    work, env = project
    out = tmp_path / "plots"
    run([DVC, "plots", "show", "--out", str(out)], work, env)
    page = out / "index.html"
    plots = re.findall(r"vegaEmbed\('#([^']+)'", page.read_text())
    assert len(plots) >= len(CELLS)
    dom = browse(browser, page, "--dump-dom").stdout
    for plot in plots:
        start = dom.index(f'<div id="{plot}"')
        block = dom[start : dom.find('<div id="', start + 1)]
        assert 'class="vega-embed' in block, f"{plot}: vega-embed did not run"
        size = re.search(r'<canvas width="(\d+)" height="(\d+)"', block)
        assert size and min(map(int, size.groups())) > 0, f"{plot}: nothing drawn"
    shot = tmp_path / "plots.png"
    browse(browser, page, f"--screenshot={shot}")
    import cv2

    pixels = cv2.imread(str(shot))
    assert pixels is not None and (pixels.min(axis=2) < 200).mean() > 0.01  # not blank


@pytest.mark.slow
def test_remote_push_then_fresh_clone_pulls_and_reproduces_nothing(project, tmp_path):
    work, env = project
    run([DVC, "remote", "add", "-d", "-f", "shared", str(tmp_path / "remote")], work, env)
    commit(work, env, "remote")
    assert re.search(r"\d+ files pushed", run([DVC, "push"], work, env).stdout)
    clone = tmp_path / "clone"
    run(["git", "clone", "-q", str(work), str(clone)], tmp_path, env)
    clone_env = project_env(clone)
    run([DVC, "pull"], clone, clone_env)
    for cell in CELLS:
        assert (clone / "models" / cell / "best.ckpt").is_file()
    assert (clone / "data" / "raw" / "my_dive" / "bags").is_dir()
    status = run([DVC, "status"], clone, clone_env).stdout
    assert "Data and pipelines are up to date" in status
    assert "Running stage" not in run([DVC, "repro"], clone, clone_env).stdout


@pytest.mark.slow
def test_exp_run_with_new_beta_reruns_only_train_evaluate_fuse_report(project):
    work, env = project
    out = run([DVC, "exp", "run", "--temp", "-n", "beta10", "-S", "train.beta=10"], work, env)
    expected = {f"{stage}@{c}" for stage in ("train", "evaluate", "fuse") for c in CELLS}
    expected |= {"report"}
    assert ran_stages(out.stdout) == expected
    rows = json.loads(run([DVC, "exp", "show", "--json"], work, env).stdout)
    exps = [e for row in rows for e in row.get("experiments") or []]
    beta10 = next(e for e in exps if e["name"] == "beta10")["revs"][0]["data"]
    assert beta10["params"]["params.yaml"]["data"]["train"]["beta"] == 10
    metrics = beta10["metrics"]["reports/metrics.json"]["data"]
    assert metrics["my_dive"]["posenet_googlenet"]["position_median_m"] >= 0
    table = run([DVC, "exp", "show", "--csv"], work, env).stdout
    assert "beta10" in table and "tank1.posenet_googlenet.position_median_m" in table


@pytest.mark.slow
def test_further_seeds_train_evaluate_and_show_their_spread(project):
    work, env = project
    out = run([DVC, "exp", "run", "--temp", "-n", "seeds", "-S", "train.seeds=[7]"], work, env)
    expected = {f"train_seed@{c}-7" for c in CELLS} | {f"evaluate_seed@{c}-7" for c in CELLS}
    assert ran_stages(out.stdout) == expected | {"report"}  # the seed-1 models stay
    rows = json.loads(run([DVC, "exp", "show", "--json"], work, env).stdout)
    exps = [e for row in rows for e in row.get("experiments") or []]
    revision = next(e for e in exps if e["name"] == "seeds")["revs"][0]["rev"]
    results = run(["git", "show", f"{revision}:reports/results.md"], work, env).stdout
    section = results.split("## Seed spread")[1].split("\n## ")[0]
    assert "training seeds (1, 7)" in section
    assert re.search(r"\| Tank 1 \| [\d.]+ m \([\d.]+ m to [\d.]+ m\)", section), section
