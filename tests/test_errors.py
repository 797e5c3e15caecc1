"""One error policy for every entry point (uwpose.entry; docs/failures.md "Error policy").

An input error (uwpose.errors.InputError, Hydra's override and config errors, a `???`
setting left unset) prints one line, `uwpose VERB: error: MESSAGE`, and exits 2; any
other exception keeps its traceback and exits 1; UWPOSE_DEBUG=1 shows the traceback of
an input error too.
"""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from uwpose import cli, entry
from uwpose.errors import (
    CheckpointError,
    ConfigError,
    DatasetError,
    InputError,
    InputNotFoundError,
    OutputError,
)

ARGPARSE_VERBS = [verb for verb in cli.VERBS if verb not in cli.HYDRA_VERBS]
# MLflow's own log lines (`compare` opens a fresh tracking store), not uwpose's output.
MLFLOW_LOG = re.compile(r"^\d{4}/\d\d/\d\d \d\d:\d\d:\d\d INFO mlflow\.")


def plain_state_dict(path: Path) -> Path:
    torch.save({"backbone.conv.weight": torch.zeros(2, 2)}, path)
    return path


def input_error(verb: str, tmp: Path) -> tuple[list[str], str]:
    """argv of an input error of each argparse verb, and the message it must print."""
    missing = tmp / "missing"
    params = tmp / "params.yaml"
    params.write_text("datasets: 3\nturbidity: 5\nnovel_views: 7\n", encoding="utf-8")
    state_dict = plain_state_dict(tmp / "weights.pt")
    foreign = (
        f"checkpoint {state_dict}: a plain state dict (1 tensors, e.g. 'backbone.conv.weight'), "
        "not a Lightning checkpoint; expected a checkpoint written by `uwpose train` "
        "(best.ckpt: keys state_dict, hyper_parameters, pytorch-lightning_version)"
    )
    image = tmp / "frame.png"
    image.write_bytes(b"")
    cases = {
        "generate": (
            ["no_such_scenario", "--out", tmp / "raw"],
            "unknown scenario 'no_such_scenario'; known: simulator, tank1, tank2",
        ),
        "ingest": ([missing, "--out", tmp / "ds"], f"{missing}: source not found"),
        "augment": ([missing, "--out", tmp / "aug"], f"{missing}: dataset directory not found"),
        "synthesize": ([missing, "--out", tmp / "nvs"], f"{missing}: dataset directory not found"),
        "normalise": ([missing, "--out", tmp / "n"], f"{missing}: dataset directory not found"),
        "baselines": (
            [missing, "--out", tmp / "b"],
            f"{missing}/stats.json: file not found "
            f"(is {missing} the output of `uwpose normalise`?)",
        ),
        "report": (
            ["--params", params, "--out", tmp / "r.md"],
            f"{params}, field 'datasets': expected a list of names, got 3",
        ),
        "compare": (
            ["no-such-run", "--tracking-uri", f"sqlite:///{tmp / 'mlflow.db'}"],
            "MLflow run 'no-such-run': no run with that id or run name",
        ),
        "fuse": (
            [tmp, "--predictions", missing, "--out", tmp / "fused"],
            f"{missing}: predictions not found",
        ),
        "novel_views": (
            ["--params", params, "--out", tmp / "nv.md"],
            f"{params}, field 'novel_views': expected a mapping (docs/novel_views.md)",
        ),
        "turbidity": (
            ["--params", params, "--out", tmp / "t.md"],
            f"{params}, field 'turbidity': expected a mapping (docs/turbidity.md)",
        ),
        "predict": (["--checkpoint", state_dict, image, "--out", tmp / "p.csv"], foreign),
        "export": (
            ["--checkpoint", state_dict, "--format", "onnx", "--out", tmp / "m.onnx"],
            foreign,
        ),
    }
    args, message = cases[verb]
    return [verb, *map(str, args)], message


def uwpose_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.strip() and not MLFLOW_LOG.match(line)]


def test_every_argparse_verb_has_a_case(tmp_path: Path) -> None:
    for verb in ARGPARSE_VERBS:
        input_error(verb, tmp_path)  # a KeyError names a verb without one


@pytest.mark.parametrize("verb", ARGPARSE_VERBS)
def test_an_input_error_is_one_line_and_exit_2(verb, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.delenv(entry.DEBUG_ENV, raising=False)
    argv, message = input_error(verb, tmp_path)
    capsys.readouterr()
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = uwpose_lines(err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"uwpose {verb}: error: {message}"), err
    assert "Traceback" not in err


@pytest.mark.parametrize("verb", ARGPARSE_VERBS)
def test_an_internal_error_keeps_its_traceback_and_exits_1(
    verb, tmp_path, monkeypatch, capsys
) -> None:
    module = importlib.import_module(cli.VERBS[verb])

    def broken(args):  # a bug in the verb, not in the user's input
        return 1 / 0

    monkeypatch.setattr(module, "_run", broken)  # register() binds it in cli.main
    argv, _ = input_error(verb, tmp_path)
    capsys.readouterr()
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last):" in err
    assert err.strip().splitlines()[-1] == "ZeroDivisionError: division by zero"
    assert f"uwpose {verb}: error:" not in err


def test_uwpose_debug_shows_the_traceback_of_an_input_error(tmp_path, monkeypatch, capsys):
    argv, message = input_error("normalise", tmp_path)
    monkeypatch.setenv(entry.DEBUG_ENV, "1")
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last):" in err
    assert err.strip().splitlines()[-1] == f"uwpose.errors.DatasetError: {message}"
    monkeypatch.setenv(entry.DEBUG_ENV, "0")  # 0 is off
    assert cli.main(argv) == 2
    assert capsys.readouterr().err == f"uwpose normalise: error: {message}\n"


def test_the_uwpose_command_is_console_which_exits_with_mains_status(tmp_path, monkeypatch):
    """console() (the installed script, python -m uwpose.cli) freezes the garbage
    collector's objects before the exit; main(), which tests and other in-process callers
    use, leaves them alone."""
    import gc
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "uwpose"]
    assert script.value == "uwpose.cli:console"
    argv, _ = input_error("normalise", tmp_path)
    frozen = gc.get_freeze_count()
    assert cli.main(argv) == 2
    assert gc.get_freeze_count() == frozen
    monkeypatch.setattr(sys, "argv", ["uwpose", *argv])
    try:
        with pytest.raises(SystemExit) as exited:
            cli.console()
        assert exited.value.code == 2
        assert gc.get_freeze_count() > frozen
    finally:
        gc.unfreeze()


# ----------------------------------------------------------------------- Hydra apps


def run_cli(*args: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("UWPOSE_DEBUG", "HYDRA_FULL_ERROR")}
    return subprocess.run(
        [sys.executable, "-m", "uwpose.cli", *args],
        cwd=cwd,
        env={**environ, **env},
        capture_output=True,
        text=True,
        timeout=600,
    )


def hydra_dir(tmp: Path) -> str:
    return f"hydra.run.dir={tmp / 'hydra'}"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        # uwpose's own input error, inside the job
        (
            ["train", "data.root={tmp}/nowhere"],
            "{tmp}/nowhere/stats.json: file not found (is {tmp}/nowhere the output of "
            "`uwpose normalise`?)",
        ),
        # Hydra's override error, before the job
        (
            ["train", "model.bakbone=resnet50"],
            "Could not override 'model.bakbone'. To append to your config use "
            "+model.bakbone=resnet50 Key 'bakbone' is not in struct",
        ),
        # a train group given to evaluate, which composes none of them (conf/evaluate)
        (
            ["evaluate", "model=nothing", "checkpoint=x"],
            "Could not override 'model'. To append to your config use +model=nothing Key "
            "'model' is not in struct",
        ),
        # a mandatory setting left unset
        (["evaluate"], "missing required setting checkpoint (pass checkpoint=...)"),
    ],
    ids=["train-input", "train-override", "evaluate-override", "evaluate-missing"],
)
def test_hydra_apps_print_one_line_and_exit_2(args, message, tmp_path: Path) -> None:
    argv = [arg.format(tmp=tmp_path) for arg in args]
    result = run_cli(*argv, hydra_dir(tmp_path), cwd=tmp_path)
    verb = argv[0]
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"uwpose {verb}: error: {message.format(tmp=tmp_path)}"
    ], result.stderr


def test_hydra_usage_still_works(tmp_path: Path) -> None:
    helped = run_cli("train", "--help", cwd=tmp_path)
    assert helped.returncode == 0, helped.stderr
    assert "== Configuration groups ==" in helped.stdout
    shown = run_cli("evaluate", "--cfg", "job", "checkpoint=x.ckpt", cwd=tmp_path)
    assert shown.returncode == 0, shown.stderr
    assert "checkpoint: x.ckpt" in shown.stdout


def _in_process(monkeypatch, tmp_path: Path, verb: str) -> int:
    monkeypatch.setattr("sys.argv", ["uwpose"])  # cli.main rewrites it for Hydra
    mandatory = ["checkpoint=x.ckpt"] if verb == "evaluate" else []
    return cli.main([verb, hydra_dir(tmp_path), *mandatory])


@pytest.mark.parametrize(("verb", "target"), [("train", "prepare"), ("evaluate", "run_evaluate")])
def test_hydra_apps_keep_the_traceback_of_an_internal_error(
    verb, target, tmp_path, monkeypatch, capsys
) -> None:
    module = importlib.import_module(cli.VERBS[verb])
    monkeypatch.setattr(module, target, lambda cfg: 1 / 0)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    code = _in_process(monkeypatch, tmp_path, verb)
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback (most recent call last):" in err
    assert err.strip().splitlines()[-1] == "ZeroDivisionError: division by zero"
    assert f"uwpose {verb}: error:" not in err
    assert "HYDRA_FULL_ERROR" not in os.environ  # the wrapper's setting is undone


@pytest.mark.parametrize("verb", ["train", "evaluate"])
def test_hydra_apps_report_input_errors_in_process_and_debug_shows_them(
    verb, tmp_path, monkeypatch, capsys
) -> None:
    module = importlib.import_module(cli.VERBS[verb])
    target = {"train": "prepare", "evaluate": "run_evaluate"}[verb]

    def bad_setting(cfg):
        raise ConfigError("data.crop: expected 1 to the stored image size 64, got 300")

    monkeypatch.setattr(module, target, bad_setting)
    monkeypatch.delenv(entry.DEBUG_ENV, raising=False)
    assert _in_process(monkeypatch, tmp_path, verb) == 2
    err = capsys.readouterr().err
    message = "data.crop: expected 1 to the stored image size 64, got 300"
    assert err == f"uwpose {verb}: error: {message}\n"
    monkeypatch.setenv(entry.DEBUG_ENV, "1")
    assert _in_process(monkeypatch, tmp_path, verb) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last):" in err
    assert err.strip().splitlines()[-1] == f"uwpose.errors.ConfigError: {message}"


# ------------------------------------------------------------------- the hierarchy


def test_the_classes_keep_their_old_bases_and_import_paths() -> None:
    from uwpose.atomic import OutputError as AtomicOutputError
    from uwpose.dataset import DatasetError as DatasetDatasetError
    from uwpose.models import WeightsError
    from uwpose.synth.scene import SceneError
    from uwpose.synth.strict import ConfigError as StrictConfigError
    from uwpose.synth.textures import TextureError
    from uwpose.synth.trajectory import TrajectoryError
    from uwpose.synth.water import WaterError

    assert AtomicOutputError is OutputError and issubclass(OutputError, OSError)
    assert DatasetDatasetError is DatasetError and StrictConfigError is ConfigError
    assert issubclass(InputNotFoundError, FileNotFoundError)
    for cls in (DatasetError, ConfigError, CheckpointError, WeightsError, SceneError,
                TextureError, TrajectoryError, WaterError):  # fmt: skip
        assert issubclass(cls, InputError) and issubclass(cls, ValueError), cls


def test_the_cli_module_has_no_user_error_class() -> None:
    assert not hasattr(cli, "UserError")  # uwpose.errors.InputError replaces it


# ------------------------------------------------------------ messages (item 3)


@pytest.fixture
def normalised(toy_dataset, tmp_path: Path) -> Path:
    from uwpose.normalise import normalise_dataset

    out = tmp_path / "normalised"
    normalise_dataset(toy_dataset("toy"), out, size=16, workers=1)
    return out


def test_a_truncated_images_npy_is_named_with_what_it_should_hold(normalised: Path) -> None:
    from uwpose.normalised import load_normalised

    images = normalised / "train" / "images.npy"
    data = images.read_bytes()
    images.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError) as info:
        load_normalised(normalised).split("train")
    assert str(info.value) == (
        f"{images}: not a readable uint8 (N, 16, 16, 3) array (mmap length is greater than "
        "file size); a kill or a full disk while it was written can truncate it: re-run "
        "`uwpose normalise`"
    )


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"\x00garbage\n" * 8, "not a readable float64 (N, 7) array (not in .npy format)"),
        (None, "expected float64 (N, 7), got float64 (6, 3)"),
    ],
    ids=["garbage", "wrong-shape"],
)  # fmt: skip
def test_a_garbage_poses_npy_is_named_with_what_it_should_hold(
    normalised: Path, content, reason
) -> None:
    from uwpose.normalised import load_normalised

    poses = normalised / "train" / "poses.npy"
    if content is None:
        np.save(poses, np.zeros((6, 3)))
    else:
        poses.write_bytes(content)
    with pytest.raises(DatasetError) as info:
        load_normalised(normalised).split("train")
    assert str(info.value).startswith(f"{poses}: {reason}")
    assert str(info.value).endswith("re-run `uwpose normalise`")


def test_an_oversized_crop_names_the_setting_and_the_stored_size(normalised: Path) -> None:
    from uwpose.data import PoseDataModule

    with pytest.raises(ConfigError) as info:
        PoseDataModule(str(normalised), crop=300)
    assert str(info.value) == (
        f"data.crop: expected 1 to the stored image size 16 of {normalised / 'stats.json'}, got 300"
    )


def test_a_plain_state_dict_is_not_taken_for_a_checkpoint(tmp_path: Path) -> None:
    from uwpose.checkpoint import load_model

    path = plain_state_dict(tmp_path / "weights.pt")
    with pytest.raises(CheckpointError, match=r"a plain state dict \(1 tensors, e\.g\. "):
        load_model(path, "cpu")
    with pytest.raises(InputNotFoundError, match="file not found"):
        load_model(tmp_path / "none.ckpt", "cpu")


def test_bad_json_and_yaml_inputs_are_input_errors(tmp_path: Path) -> None:
    from uwpose.atomic import read_json, read_yaml

    (tmp_path / "a.json").write_text("{", encoding="utf-8")
    with pytest.raises(DatasetError, match=r"a\.json: not valid JSON"):
        read_json(tmp_path / "a.json")
    (tmp_path / "a.yaml").write_text("a: [", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"a\.yaml: not valid YAML"):
        read_yaml(tmp_path / "a.yaml")
    with pytest.raises(InputNotFoundError, match="file not found"):
        read_yaml(tmp_path / "none.yaml")


def test_input_error_message_is_one_line() -> None:
    assert entry.input_error_message(ConfigError("a: b\n  c")) == "a: b c"
    assert entry.input_error_message(ZeroDivisionError("x")) is None
    assert entry.input_error_message(OSError("disk")) is None  # not the user's input


def test_a_target_that_names_no_class_is_an_input_error() -> None:
    from hydra.errors import InstantiationException

    typo = InstantiationException(
        "Error locating target 'torch.optim.Adamm', set env var HYDRA_FULL_ERROR=1 to see "
        "chained exception.\nfull_key: optimizer"
    )
    assert entry.input_error_message(typo) == (
        "optimizer._target_: Error locating target 'torch.optim.Adamm'"
    )
    # Any other instantiation error wraps a constructor's exception: a bug, a traceback.
    assert entry.input_error_message(InstantiationException("Error in call to target")) is None


def test_a_checkpoint_with_a_broken_record_names_the_file(tmp_path: Path) -> None:
    import torch

    from uwpose.checkpoint import load_model

    base = {"state_dict": {}, "pytorch-lightning_version": "2.6.0"}
    cases = {
        "list.ckpt": ({**base, "hyper_parameters": ["model"]}, "whose hyper_parameters is a list"),
        "norecord.ckpt": ({**base, "hyper_parameters": {"model": {}}}, "no field 'normalisation'"),
    }
    for name, (content, expected) in cases.items():
        torch.save(content, tmp_path / name)
        with pytest.raises(CheckpointError, match=f"checkpoint {tmp_path / name}: .*{expected}"):
            load_model(tmp_path / name, "cpu")
