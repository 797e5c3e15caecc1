"""uwpose outside its clone: where the configs come from, and the built wheel.

- Config resolution (uwpose.config): UWPOSE_CONFIG_DIR, then the project's own conf/
  (a DVC stage's repository's, UWPOSE_ROOT's, or the clone's), then the conf/ shipped in
  the installed package; in a DVC stage the project root is the repository the stage
  runs in (a queued experiment's copy), the MLflow store the workspace's.
- make setup's venv holds the training stack's .pyc files (compiled after pip), and make
  setup stops, saying so, where a new venv would not fit on the disk.
- The wheel holds every module and every file of conf/ (as uwpose/conf).
- Slow: the wheel installed (not editable, --no-deps) into a fresh venv that sees this
  environment's dependencies through a .pth file, run from a folder outside the clone:
  generate -> ingest -> normalise -> a one-epoch train -> evaluate -> report.
- Slow: the vehicle install, ``pip install 'WHEEL[runtime]'`` from the package index into
  a venv that sees nothing of this one: no torch there, and ``uwpose predict`` on an ONNX
  export made here writes the poses this environment's predict writes. It needs the
  index (PyPI, or a mirror pip is configured for); pip's cache from ``make setup`` makes
  it quick. Offline it fails at the install, saying so.

The wheel is built from a copy of the sources, without build isolation (offline: the
build backend is this environment's setuptools, a dev dependency).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from uwpose import config

ROOT = Path(__file__).resolve().parents[1]
# What building the wheel reads (pyproject.toml's readme included).
BUILD_INPUTS = ("pyproject.toml", "setup.py", "README.md", "src", "conf")
TINY_TRAIN = (
    "trainer.max_epochs=1", "data.crop=32", "logger=none", "data.batch_size=16",
    "model.backbone=resnet18", "model.head=lstm", "model.lstm_hidden=8", "model.lstm_grid=[4,8]",
    "+trainer.enable_progress_bar=false", "callbacks.progress_bar=null",
)  # fmt: skip


# -- config resolution ------------------------------------------------------------------


@pytest.fixture
def no_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    names = (config.ENV_ROOT, config.ENV_CONFIG_DIR, config.ENV_DVC_STAGE, config.ENV_DVC_ROOT)
    for name in (*names, "MLFLOW_TRACKING_URI"):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def _conf_copy(where: Path) -> Path:
    shutil.copytree(ROOT / "conf", where)
    return where


def test_inside_the_clone_its_own_conf_and_root_win(no_env, tmp_path: Path) -> None:
    no_env.chdir(tmp_path)  # the working directory plays no part inside a clone
    assert config.clone_root() == ROOT
    assert config.config_source() == (ROOT / "conf", "clone")
    assert config.project_root() == ROOT


def test_uwpose_config_dir_overrides_everything(no_env, tmp_path: Path) -> None:
    mine = _conf_copy(tmp_path / "my_conf")
    no_env.setenv(config.ENV_ROOT, str(_conf_copy(tmp_path / "project" / "conf").parent))
    no_env.setenv(config.ENV_CONFIG_DIR, str(mine))
    assert config.config_source() == (mine, config.ENV_CONFIG_DIR)
    no_env.setenv(config.ENV_CONFIG_DIR, str(tmp_path))
    with pytest.raises(
        FileNotFoundError, match=f"{config.ENV_CONFIG_DIR}=.*has no train/train.yaml"
    ):
        config.config_dir()


def test_uwpose_root_uses_its_conf_when_it_has_one(no_env, tmp_path: Path) -> None:
    project = _conf_copy(tmp_path / "project" / "conf").parent
    no_env.setenv(config.ENV_ROOT, str(project))
    assert config.config_source() == (project / "conf", config.ENV_ROOT)
    assert config.project_root() == project
    bare = tmp_path / "bare"
    bare.mkdir()
    no_env.setenv(config.ENV_ROOT, str(bare))  # outputs there, configs still the clone's
    assert config.config_source() == (ROOT / "conf", "clone")
    assert config.project_root() == bare


def test_a_dvc_stage_writes_into_the_repository_it_runs_in(no_env, tmp_path: Path) -> None:
    """A queued or --temp experiment runs its stages in a copy under .dvc/tmp/exps; DVC
    sets DVC_STAGE and DVC_ROOT (the workspace). Outputs and configs are the copy's,
    whatever UWPOSE_ROOT or the editable install's clone say; MLflow stays with the
    workspace, which outlives the copy."""
    from uwpose import tracking

    workspace = _conf_copy(tmp_path / "ws" / "conf").parent
    copy = _conf_copy(workspace / ".dvc" / "tmp" / "exps" / "standalone" / "tmp1" / "conf").parent
    (copy / ".dvc").mkdir()
    (copy / "reports").mkdir()
    no_env.setenv(config.ENV_ROOT, str(workspace))
    no_env.setenv(config.ENV_DVC_STAGE, "evaluate@posenet_googlenet-tank1")
    no_env.setenv(config.ENV_DVC_ROOT, str(workspace))
    for cwd in (copy, copy / "reports"):  # a stage's wdir may be a folder of the repository
        no_env.chdir(cwd)
        assert config.project_root() == copy
        assert config.config_source() == (copy / "conf", config.DVC_STAGE_SOURCE)
        assert config.workspace_root() == workspace
        assert tracking.tracking_uri() == f"sqlite:///{workspace / 'mlflow.db'}"
    no_env.delenv(config.ENV_DVC_STAGE)
    no_env.delenv(config.ENV_DVC_ROOT)  # not a stage: UWPOSE_ROOT again
    assert config.project_root() == config.workspace_root() == workspace
    assert config.config_source() == (workspace / "conf", config.ENV_ROOT)


def test_outside_a_clone_the_root_is_the_working_directory(no_env, tmp_path: Path) -> None:
    site = tmp_path / "site-packages" / "uwpose"
    site.mkdir(parents=True)
    no_env.setattr(config, "_PACKAGE_DIR", site)
    no_env.chdir(tmp_path)
    assert config.clone_root() is None
    assert config.project_root() == tmp_path.resolve()
    # This checkout's package folder (src/uwpose) ships no conf/: nothing left to find.
    with pytest.raises(
        FileNotFoundError, match=f"no uwpose configs found.*{config.ENV_CONFIG_DIR}"
    ):
        config.config_dir()


# -- the development install (make setup) ------------------------------------------------


@pytest.mark.parametrize("package", ["torch", "torchvision", "lightning", "mlflow", "scipy"])
def test_the_training_stack_is_byte_compiled(package: str) -> None:
    """make setup installs with pip --no-compile and compiles on every core afterwards:
    the .pyc files must be there, or a machine that sets PYTHONDONTWRITEBYTECODE (this
    project's does) compiles the stack from source in every process (23-26 s of imports
    instead of about 10)."""
    import importlib.util

    module = pytest.importorskip(package)
    if not sys.prefix.startswith(str(ROOT)):
        pytest.skip(f"{sys.prefix} is not this clone's make setup venv")
    cached = Path(importlib.util.cache_from_source(module.__file__))
    assert cached.is_file(), f"{cached}: not compiled (run make setup again)"


def test_make_setup_stops_before_creating_an_environment_it_has_no_room_for(
    tmp_path: Path,
) -> None:
    """A new environment needs about 7 GB: with less free, make setup says so, naming the
    folder, and leaves no half-made venv (pip would stop mid-install with ENOSPC)."""
    if shutil.which("make") is None:
        pytest.skip("no make on this machine")
    for name in ("Makefile", "pyproject.toml", "constraints.txt"):
        shutil.copy(ROOT / name, tmp_path / name)
    result = subprocess.run(
        ["make", "setup", "INSTALL_FREE_GB=100000000"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode != 0
    assert f"GB free in {tmp_path}; a new environment needs about 7 GB" in result.stderr
    assert not (tmp_path / ".venv").exists()


# -- the wheel ----------------------------------------------------------------------------


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, f"{' '.join(cmd)} failed:\n{result.stdout}\n{result.stderr}"
    return result.stdout


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("setuptools", minversion="77")
    source = tmp_path_factory.mktemp("source")
    for name in BUILD_INPUTS:
        if (ROOT / name).is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
            shutil.copytree(ROOT / name, source / name, ignore=ignore)
        else:
            shutil.copy2(ROOT / name, source / name)
    out = tmp_path_factory.mktemp("wheel")
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index"]
        + ["--disable-pip-version-check", "--quiet", "-w", str(out), str(source)],
        source,
    )
    (built,) = out.glob("uwpose-*.whl")
    return built


def test_the_wheel_ships_every_module_and_every_config_file(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    package = ROOT / "src" / "uwpose"
    modules = {f"uwpose/{p.relative_to(package).as_posix()}" for p in package.rglob("*.py")}
    configs = {
        f"uwpose/conf/{p.relative_to(ROOT / 'conf').as_posix()}"
        for p in (ROOT / "conf").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert modules - names == set()
    assert configs - names == set()
    assert {n for n in names if n.startswith("uwpose/conf/")} == configs  # nothing else there
    assert not [n for n in names if n.startswith(("conf/", "tests/", "src/"))]


def _fresh_venv(where: Path) -> tuple[Path, Path]:
    """A venv without pip whose imports fall back on this environment's site-packages."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True)
    python = where / "bin" / "python"
    query = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    purelib = Path(_run([str(python), "-c", query], where).strip())
    ours = sysconfig.get_paths()
    deps = dict.fromkeys([ours["purelib"], ours["platlib"]])
    # Lines of a .pth file are appended to sys.path; the .pth files inside those folders
    # (this environment's editable install of uwpose among them) are not read.
    (purelib / "uwpose-deps.pth").write_text("".join(f"{d}\n" for d in deps))
    return python, purelib


@pytest.mark.slow
def test_installed_wheel_runs_the_pipeline_outside_the_clone(wheel: Path, tmp_path: Path) -> None:
    python, purelib = _fresh_venv(tmp_path / "venv")
    _run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index"]
        + ["--disable-pip-version-check", "--quiet", str(wheel)],
        tmp_path,
    )
    work = tmp_path / "outside"
    work.mkdir()
    assert ROOT not in work.parents
    env = {k: v for k, v in os.environ.items() if not k.startswith(("UWPOSE_", "PYTHON"))}
    env.pop("MLFLOW_TRACKING_URI", None)
    env["PATH"] = f"{python.parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONNOUSERSITE"] = "1"

    probe = (
        "import json, uwpose\n"
        "from uwpose.config import config_source, project_root\n"
        "from uwpose.export import int8_settings\n"
        "from uwpose.synth.settings import available\n"
        "directory, source = config_source()\n"
        "print(json.dumps({'module': uwpose.__file__, 'conf': str(directory), 'source': source,\n"
        "  'root': str(project_root()), 'int8': sorted(int8_settings()),\n"
        "  'waters': available('water'), 'scenarios': available('scenarios')}))\n"
    )
    found = json.loads(_run([str(python), "-c", probe], work, env))
    assert Path(found["module"]).is_relative_to(purelib), found  # the wheel's, not the clone's
    assert found["source"] == "package" and Path(found["conf"]) == purelib / "uwpose" / "conf"
    assert Path(found["root"]) == work.resolve()
    assert found["int8"] and {"clear", "turbid"} <= set(found["waters"])
    assert {"tank1", "tank2", "simulator"} <= set(found["scenarios"])
    mine = shutil.copytree(purelib / "uwpose" / "conf", tmp_path / "my_conf")
    override_env = {**env, "UWPOSE_CONFIG_DIR": str(mine)}
    override = json.loads(_run([str(python), "-c", probe], work, override_env))
    assert (override["source"], Path(override["conf"])) == ("UWPOSE_CONFIG_DIR", mine)

    uwpose = str(python.parent / "uwpose")
    _run(
        [uwpose, "generate", "tank1", "--frames", "60", "--size", "64x48", "--seed", "3"]
        + ["--no-preview", "--quiet", "--out", "raw"],
        work,
        env,
    )
    _run([uwpose, "ingest", "raw", "--out", "datasets/tank1"], work, env)
    normalise = ["normalise", "datasets/tank1", "--out", "normalised/tank1", "--size", "40"]
    _run([uwpose, *normalise], work, env)
    _run(
        [uwpose, "train", "data.root=normalised/tank1", "data.name=tank1", "run_dir=models/tiny"]
        + list(TINY_TRAIN),
        work,
        env,
    )
    _run(
        [uwpose, "evaluate", "checkpoint=models/tiny/best.ckpt", "data.name=tank1"]
        + ["data.root=normalised/tank1", "out_dir=reports/eval/tiny-tank1"],
        work,
        env,
    )
    _run([uwpose, "report", "--datasets", "tank1", "--models", "tiny"], work, env)

    assert sorted(p.name for p in (work / "raw" / "bags").iterdir()) == [
        "test", "train", "unexplored", "val",
    ]  # fmt: skip
    assert (work / "datasets" / "tank1" / "manifest.csv").is_file()
    assert (work / "normalised" / "tank1" / "stats.json").is_file()
    assert (work / "models" / "tiny" / "best.ckpt").is_file()
    assert json.loads((work / "models" / "tiny" / "train_summary.json").read_text())["epochs"] == 1
    metrics = json.loads((work / "reports" / "eval" / "tiny-tank1" / "metrics.json").read_text())
    assert metrics["n"] > 0
    assert (work / "reports" / "eval" / "tiny-tank1" / "predictions.csv").is_file()
    assert "Tank 1" in (work / "reports" / "results.md").read_text()
    assert (work / "logs" / "train").is_dir()  # Hydra's run folders: under the working directory


# -- the vehicle install: the runtime group from the index, no training stack -------------


@pytest.fixture(scope="module")
def onnx_export(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny model's ONNX export and frames to run it on, made by this environment."""
    from conftest import train_tiny
    from uwpose.cli import main as cli
    from uwpose.normalise import normalise_dataset

    work = tmp_path_factory.mktemp("vehicle")
    args = ["--frames", "30", "--size", "64x48", "--no-preview", "--quiet", "--workers", "1"]
    assert cli(["generate", "tank1", "--out", str(work / "raw"), *args]) == 0
    assert cli(["ingest", str(work / "raw"), "--out", str(work / "tank1")]) == 0
    normalise_dataset(work / "tank1", work / "normalised", size=40)
    checkpoint = train_tiny(work / "normalised", "tank1", work / "model")
    model = work / "pose.onnx"
    argv = ["export", "--checkpoint", str(checkpoint), "--format", "onnx", "--out", str(model)]
    assert cli(argv) == 0
    frames = work / "tank1" / "images" / "left" / "test"
    expected = work / "expected.csv"
    assert cli(["predict", "--checkpoint", str(model), str(frames), "--out", str(expected)]) == 0
    return {"model": model, "frames": frames, "expected": expected}


def _pose_rows(path: Path) -> np.ndarray:
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return np.array(
        [[float(r[k]) for k in ("px", "py", "pz", "qw", "qx", "qy", "qz")] for r in rows]
    )


def _interpreter(version: str) -> str:
    """``pythonX.Y`` for the vehicle venv: this one for 3.11, else one on PATH (ROS 2
    Humble's 3.10, Jazzy's 3.12), or a skip where there is none."""
    if sys.version_info[:2] == tuple(map(int, version.split("."))):
        return sys.executable
    found = shutil.which(f"python{version}")
    if found is None or subprocess.run([found, "-c", "pass"], capture_output=True).returncode:
        pytest.skip(f"no python{version} on PATH")
    return found


@pytest.mark.slow
@pytest.mark.parametrize("version", ["3.10", "3.11", "3.12"])
def test_runtime_install_from_the_index_predicts_without_torch(
    version: str, wheel: Path, onnx_export: dict[str, Path], tmp_path: Path
) -> None:
    venv = tmp_path / "vehicle"
    subprocess.run([_interpreter(version), "-m", "venv", str(venv)], check=True)  # its own pip
    python, uwpose = venv / "bin" / "python", str(venv / "bin" / "uwpose")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("UWPOSE_", "PYTHON"))}
    env["PYTHONNOUSERSITE"] = "1"
    start = time.monotonic()
    install = [str(python), "-m", "pip", "install", "--disable-pip-version-check", "--quiet"]
    result = subprocess.run(
        [*install, f"{wheel}[runtime]"], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=1800,
    )  # fmt: skip
    assert result.returncode == 0, (
        f"pip install {wheel.name}[runtime] failed (it needs the package index):\n"
        f"{result.stdout}\n{result.stderr}"
    )
    seconds = time.monotonic() - start
    print(f"python {version}: pip install {wheel.name}[runtime]: {seconds:.0f} s")  # reported
    assert _run([str(python), "-c", "import sys; print(sys.version)"], tmp_path, env).startswith(
        version
    )

    probe = (
        "import importlib.util, json\n"
        "names = ['torch', 'torchvision', 'lightning', 'hydra', 'omegaconf', 'mlflow', 'dvc',\n"
        "         'matplotlib', 'onnx', 'onnxruntime', 'cv2', 'uwpose']\n"
        "print(json.dumps({n: importlib.util.find_spec(n) is not None for n in names}))\n"
    )
    found = json.loads(_run([str(python), "-c", probe], tmp_path, env))
    assert found == {**dict.fromkeys(found, False), "onnxruntime": True, "cv2": True,
                     "uwpose": True}, found  # fmt: skip
    failed = subprocess.run([str(python), "-c", "import torch"], env=env, capture_output=True)
    assert failed.returncode == 1 and b"No module named 'torch'" in failed.stderr

    assert "usage: uwpose" in _run([uwpose, "--help"], tmp_path, env)
    out = tmp_path / "poses.csv"
    model, frames = onnx_export["model"], onnx_export["frames"]
    _run([uwpose, "predict", "--checkpoint", str(model), str(frames), "--out", str(out)],
         tmp_path, env)  # fmt: skip
    poses, expected = _pose_rows(out), _pose_rows(onnx_export["expected"])
    assert poses.shape == expected.shape and len(poses) > 0
    # Other numpy / onnxruntime releases may round differently in the last digits.
    np.testing.assert_allclose(poses, expected, rtol=0, atol=1e-6)
    train = subprocess.run([uwpose, "train"], cwd=tmp_path, env=env, capture_output=True,
                           text=True)  # fmt: skip
    assert train.returncode == 2 and "pip install 'uwpose[train]'" in train.stderr, train.stderr
