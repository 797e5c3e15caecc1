"""uwpose without the training stack: the base install, ``pip install 'uwpose[runtime]'``.

A subprocess runs with an import blocker: a ``sitecustomize.py`` put first on
PYTHONPATH installs a meta-path finder that makes torch, torchvision, lightning, Hydra,
omegaconf, MLflow, DVC, matplotlib, onnx and onnxscript (uwpose.extras.TRAIN_MODULES)
raise ModuleNotFoundError, as on an install without ``uwpose[train]``. Under it:

- ``uwpose --help`` and every argparse verb's ``--help`` run;
- a verb that needs the training stack, and a checkpoint or TorchScript file given to
  predict, fail with one line naming ``pip install 'uwpose[train]'`` and exit 2.

``uwpose predict`` on an ONNX export under the blocker: tests/test_predict_export.py
(it has the export). A real install from the package index into a venv that sees none
of this one: tests/test_install.py (slow). Python 3.10: vermin on src/.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from uwpose import cli, entry, extras
from uwpose.errors import InputError, MissingDependencyError

ROOT = Path(__file__).resolve().parents[1]
# What the runtime install must do without (the brief of the vehicle install), and every
# other module that only the [train] group brings.
BLOCKED = sorted(
    {"torch", "torchvision", "lightning", "mlflow", "dvc", "hydra", "matplotlib"}
    | extras.TRAIN_MODULES
)
ARGPARSE_VERBS = [verb for verb in cli.VERBS if verb not in cli.HYDRA_VERBS]
SITECUSTOMIZE = """\
import sys
from importlib.abc import MetaPathFinder

BLOCKED = frozenset({blocked!r})


class _Blocker(MetaPathFinder):
    # Not installed: importing it, or any of its submodules, fails as pip would leave it.
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        return None


sys.meta_path.insert(0, _Blocker())
"""
# Runs `uwpose ARGV` for each ARGV of the JSON list in sys.argv[1], in this process, as
# the console script does; prints one JSON line per run: exit status and stdout.
HELP_RUNNER = """\
import contextlib, io, json, sys
from uwpose.cli import main
for argv in json.loads(sys.argv[1]):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            status = main(argv)
        except SystemExit as exc:
            status = exc.code
    print(json.dumps({"argv": argv, "status": status, "stdout": out.getvalue()}))
"""


def blocker_env(where: Path) -> dict[str, str]:
    """The environment of a subprocess in which the training stack cannot be imported."""
    folder = where / "blocker"
    folder.mkdir(exist_ok=True)
    (folder / "sitecustomize.py").write_text(SITECUSTOMIZE.format(blocked=BLOCKED))
    env = {k: v for k, v in os.environ.items() if not k.startswith("UWPOSE_")}
    paths = [str(folder), str(ROOT / "src"), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    return env


def run_blocked(args: list[str], where: Path, cwd: Path | None = None):
    """``uwpose ARGS`` in a subprocess under the blocker; the completed process."""
    command = [sys.executable, "-c", "import sys; from uwpose.cli import main; sys.exit(main())"]
    return subprocess.run(
        [*command, *args], cwd=cwd or where, env=blocker_env(where), capture_output=True,
        text=True, timeout=300,
    )  # fmt: skip


def _python_blocked(code: str, where: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=where, env=blocker_env(where),
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_the_blocker_blocks_the_training_stack_and_nothing_else(tmp_path: Path) -> None:
    for name in ("torch", "torch.nn", "lightning.pytorch", "hydra", "omegaconf", "mlflow"):
        result = _python_blocked(f"import {name}", tmp_path)
        assert result.returncode == 1 and "ModuleNotFoundError" in result.stderr, name
    result = _python_blocked("import cv2, numpy, onnxruntime, rosbags, scipy, tqdm, yaml", tmp_path)
    assert result.returncode == 0, result.stderr


def test_help_of_uwpose_and_every_argparse_verb_without_the_training_stack(tmp_path) -> None:
    runs = [["--help"], *([verb, "--help"] for verb in ARGPARSE_VERBS)]
    # ... and then the top-level modules that were imported: none of the blocked ones.
    code = HELP_RUNNER + "print(json.dumps(sorted(m for m in sys.modules if '.' not in m)))\n"
    result = _python_blocked(code, tmp_path, json.dumps(runs))
    assert result.returncode == 0, result.stderr
    *lines, modules = result.stdout.splitlines()
    outcomes = [json.loads(line) for line in lines]
    assert [o["argv"] for o in outcomes] == runs
    for outcome in outcomes:
        assert outcome["status"] == 0, outcome
        verb = " ".join(outcome["argv"][:-1])
        assert outcome["stdout"].startswith(f"usage: uwpose {verb}".rstrip()), outcome
    assert not set(json.loads(modules)) & set(BLOCKED)


@pytest.mark.parametrize(
    "args",
    [
        ["train", "trainer.max_epochs=1"],
        ["evaluate", "checkpoint=x.ckpt"],
        ["train", "--help"],  # a Hydra app: its help is Hydra's
        ["export", "--checkpoint", "x.ckpt", "--format", "onnx", "--out", "x.onnx"],
    ],
)
def test_a_verb_that_needs_training_says_how_to_install_it(args, tmp_path: Path) -> None:
    (tmp_path / "x.ckpt").write_bytes(b"not read: the imports fail first")
    result = run_blocked(args, tmp_path)
    verb = args[0]
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"uwpose {verb}: error: ")
    assert "needs the training dependencies, which are not installed here (no module named" in line
    assert line.endswith("pip install 'uwpose[train]'")
    assert not (tmp_path / "x.onnx").exists()


def test_predict_on_a_checkpoint_or_torchscript_file_without_torch(tmp_path: Path) -> None:
    (tmp_path / "model.ckpt").write_bytes(b"a checkpoint: torch is needed to read it")
    with zipfile.ZipFile(tmp_path / "model.pt", "w") as archive:  # laid out as torch.jit.save
        archive.writestr("model/extra/uwpose.json", "{}")
    (tmp_path / "frame.png").write_bytes(b"not read: the model is loaded first")
    for name, kind in (
        ("model.ckpt", "a training checkpoint"),
        ("model.pt", "a TorchScript export"),
    ):
        result = run_blocked(["predict", "--checkpoint", name, "frame.png"], tmp_path)
        assert result.returncode == 2, result.stderr
        (line,) = result.stderr.strip().splitlines()
        assert line.startswith(f"uwpose predict: error: {name}: {kind} needs the training ")
        assert (
            "(no module named 'torch'): pip install 'uwpose[train]'; or use an ONNX export" in line
        )
        assert not (tmp_path / "frame_poses.csv").exists()


def test_a_missing_training_module_is_an_input_error_and_any_other_a_bug() -> None:
    torch_missing = ModuleNotFoundError("No module named 'torch'", name="torch")
    assert entry.input_error_message(torch_missing, "train") == (
        "uwpose train needs the training dependencies, which are not installed here "
        "(no module named 'torch'): pip install 'uwpose[train]'"
    )
    assert entry.report("train", torch_missing) == 2
    submodule = ModuleNotFoundError("No module named 'lightning.pytorch'", name="lightning.pytorch")
    assert entry.input_error_message(submodule) is not None
    typo = ModuleNotFoundError("No module named 'numpyy'", name="numpyy")  # a bug in uwpose
    assert entry.input_error_message(typo) is None
    assert entry.report("predict", typo) == 1
    with pytest.raises(ModuleNotFoundError, match="numpyy"), extras.needs_training("x"):
        raise typo


def test_missing_dependency_error_is_an_input_and_an_import_error() -> None:
    with pytest.raises(MissingDependencyError) as caught, extras.needs_training("it", "; advice"):
        raise ModuleNotFoundError("No module named 'mlflow'", name="mlflow")
    assert isinstance(caught.value, InputError) and isinstance(caught.value, ImportError)
    assert str(caught.value).endswith("pip install 'uwpose[train]'; advice")


# -- Python 3.10 --------------------------------------------------------------------------

VERMIN = "import sys; from vermin import main; sys.exit(main())"  # vermin has no __main__


def _vermin(*paths: Path) -> subprocess.CompletedProcess:
    args = ["-t=3.10-", "--violations", "--no-tips", "--eval-annotations", "-p=1"]
    return subprocess.run(
        [sys.executable, "-c", VERMIN, *args, *map(str, paths)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_the_sources_need_no_python_newer_than_3_10(tmp_path: Path) -> None:
    """vermin (a dev dependency) reads src/ for features newer than requires-python."""
    result = _vermin(ROOT / "src")
    assert result.returncode == 0, result.stdout + result.stderr
    # The check itself: 3.11's tomllib and datetime.UTC are refused.
    newer = tmp_path / "newer.py"
    newer.write_text("import tomllib\nfrom datetime import UTC\n")
    result = _vermin(newer)
    assert result.returncode != 0 and "tomllib" in result.stdout, result.stdout
