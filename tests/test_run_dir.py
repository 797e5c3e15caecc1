"""A run directory belongs to one run; a training that cannot stop or learn fails clearly.

Trains the tiny model of conftest (one epoch, a few toy frames) into scratch run
directories, then tries what a user might: train again into the same folder, resume
with another seed, dataset or setting, resume where nothing was saved, train for zero
or endless epochs, train a model that diverges.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from conftest import tiny_cfg, write_toy_dataset
from uwpose import entry
from uwpose.normalise import normalise_dataset
from uwpose.train import _task, fit, prepare

ONE_THREAD = "threads=1"  # a loaded 2-core machine: two threads spin-wait


def _normalised(base: Path, seed: int) -> Path:
    source = write_toy_dataset(base / f"toy{seed}" / "toy", seed=seed)
    return normalise_dataset(source, base / f"normalised{seed}" / "toy", size=40).root


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _normalised(tmp_path_factory.mktemp("toy"), seed=0)


@pytest.fixture(scope="module")
def other_toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Another dataset under the same name: other poses, other fingerprint."""
    return _normalised(tmp_path_factory.mktemp("other"), seed=1)


@pytest.fixture(scope="module")
def finished(toy: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A completed run that kept its last.ckpt."""
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    fit(prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD)))
    return run_dir


def checksums(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir() if p.is_file()
    }


def exactly(message: str) -> str:
    return f"^{re.escape(message)}$"


def test_a_fresh_run_into_a_finished_run_dir_is_refused(finished: Path, toy: Path) -> None:
    before = checksums(finished)
    assert set(before) == {"best.ckpt", "last.ckpt", "train_summary.json"}
    with pytest.raises(ValueError) as info:
        prepare(tiny_cfg(toy, "toy", finished, ONE_THREAD, "seed=7"))
    assert str(info.value) == (
        f"run_dir {finished}: holds a previous run (best.ckpt, last.ckpt, train_summary.json); "
        "pass resume=auto to continue it, or choose another run_dir (or delete this one)"
    )
    assert checksums(finished) == before


def test_cli_refuses_a_used_run_dir_with_exit_2(finished: Path, toy: Path, tmp_path) -> None:
    before = checksums(finished)
    args = [f"data.root={toy}", "data.name=toy", f"run_dir={finished}", "logger=none",
            f"hydra.run.dir={tmp_path / 'hydra'}"]  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "uwpose.cli", "train", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={k: v for k, v in os.environ.items() if k != "UWPOSE_DEBUG"},
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == (
        f"uwpose train: error: run_dir {finished}: holds a previous run (best.ckpt, last.ckpt, "
        "train_summary.json); pass resume=auto to continue it, or choose another run_dir "
        "(or delete this one)"
    )
    assert checksums(finished) == before


def test_each_run_file_alone_makes_the_run_dir_used(toy: Path, tmp_path: Path) -> None:
    for name in ("best.ckpt", "last.ckpt", "train_summary.json"):
        run_dir = tmp_path / name
        run_dir.mkdir()
        (run_dir / name).write_bytes(b"x")
        (run_dir / ".hydra").mkdir()  # Hydra's own files do not count
        with pytest.raises(ValueError, match=f"holds a previous run \\({re.escape(name)}\\)"):
            prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("seed=7", "was trained with seed 42, this run has seed 7"),
        ("loss.beta=10", "was trained with loss.beta=0.5, this run has loss.beta=10"),
        ("data.name=tank1", 'was trained with data.name="toy", this run has data.name="tank1"'),
        (
            "+optimizer.amsgrad=true",
            "was trained with optimizer.amsgrad=(unset), this run has optimizer.amsgrad=true",
        ),
    ],  # fmt: skip
    ids=["seed", "loss", "dataset-name", "added-key"],
)
def test_resume_refuses_another_seed_or_setting_naming_it(
    finished: Path, toy: Path, override: str, message: str
) -> None:
    last = finished / "last.ckpt"
    with pytest.raises(ValueError) as info:
        prepare(tiny_cfg(toy, "toy", finished, ONE_THREAD, "resume=auto", override))
    assert str(info.value) == (
        f"resume: {last} {message}; resume with the settings it was trained with, or start "
        "afresh in another run_dir"
    )


def test_resume_refuses_another_dataset(finished: Path, other_toy: Path) -> None:
    from uwpose.normalise import load_normalised

    old = torch.load(finished / "last.ckpt", weights_only=False)["uwpose"]["run"]
    new = load_normalised(other_toy).stats["source_fingerprint"]
    with pytest.raises(ValueError) as info:
        prepare(tiny_cfg(other_toy, "toy", finished, ONE_THREAD, "resume=auto"))
    assert str(info.value).startswith(
        f"resume: {finished / 'last.ckpt'} was trained with dataset fingerprint "
        f"{old['dataset_fingerprint']}, this run has dataset fingerprint {new};"
    )


def test_resume_accepts_its_own_run_and_removes_dead_writers_temporaries(
    finished: Path, toy: Path
) -> None:
    host = socket.gethostname().replace("-", "_")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = finished / f".last.ckpt.tmp-{host}-{dead.pid}-k2j4h5g6"
    stale.write_bytes(b"\0" * 1024)
    # Only where files go and how often may change: threads, logging, the data's path.
    prep = prepare(
        tiny_cfg(toy, "toy", finished, "threads=2", "resume=auto", f"data.root={toy}/../toy")
    )
    assert prep.ckpt_path == str(finished / "last.ckpt")
    assert not stale.exists()


def test_checkpoints_and_summary_record_the_run(finished: Path) -> None:
    import json

    summary = json.loads((finished / "train_summary.json").read_text())
    for name in ("best.ckpt", "last.ckpt"):
        run = torch.load(finished / name, weights_only=False)["uwpose"]["run"]
        assert run["seed"] == 42 and summary["seed"] == 42
        assert run["dataset_fingerprint"] == summary["dataset_fingerprint"]
        assert run["config_sha256"] == summary["config_sha256"]
        assert "run_dir" not in run["config"] and run["config"]["loss.beta"] == 0.5
    best = torch.load(finished / "best.ckpt", weights_only=False)
    assert best["epoch"] == summary["best_epoch"] == 0


def test_resume_auto_without_last_checkpoint_says_it_starts_from_epoch_0(
    toy: Path, tmp_path: Path, caplog
) -> None:
    run_dir = tmp_path / "run"
    with caplog.at_level(logging.INFO, logger="uwpose"):
        prep = prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD, "resume=auto"))
    assert prep.ckpt_path is None
    said = [r.getMessage() for r in caplog.records if r.name == "uwpose.train"]
    assert f"resume=auto: no {run_dir / 'last.ckpt'}; starting from epoch 0" in said


def test_resume_auto_of_a_completed_run_without_last_checkpoint_is_refused(
    toy: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    fit(prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD, "keep_last_checkpoint=false")))
    with pytest.raises(ValueError) as info:
        prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD, "resume=auto"))
    assert str(info.value) == (
        f"run_dir {run_dir}: holds a completed run (train_summary.json) and no last.ckpt to "
        "resume; choose another run_dir (or delete this one) to train again"
    )


def test_a_truncated_last_checkpoint_is_named(finished: Path, toy: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    data = (finished / "last.ckpt").read_bytes()
    (run_dir / "last.ckpt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=f"^{re.escape(str(run_dir / 'last.ckpt'))}: cannot read"):
        prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD, "resume=auto"))


# -- runs that cannot stop or produce no model ------------------------------------------


@pytest.mark.parametrize("epochs", [0, -1])
def test_max_epochs_must_be_positive_without_another_stopping_rule(
    epochs: int, toy: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    with pytest.raises(ValueError, match=r"^trainer\.max_epochs"):
        prepare(tiny_cfg(toy, "toy", run_dir, ONE_THREAD, f"trainer.max_epochs={epochs}"))
    assert not run_dir.exists()


def test_endless_epochs_with_a_step_limit_train_that_many_steps(toy: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    summary = fit(
        prepare(
            tiny_cfg(
                toy, "toy", run_dir, ONE_THREAD, "trainer.max_epochs=-1", "+trainer.max_steps=2",
                "data.batch_size=4",
            )
        )
    )  # fmt: skip
    assert summary["epochs"] == 2 and summary["failure"] is None


def test_a_diverged_run_exits_2_saying_why(toy: Path, tmp_path: Path, capsys) -> None:
    run_dir = tmp_path / "run"
    cfg = tiny_cfg(toy, "toy", run_dir, ONE_THREAD, "optimizer.lr=1e30")
    with pytest.raises(SystemExit) as info:
        _task(cfg)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"uwpose train: error: {run_dir}: no finite validation error in 1 epochs" in err
    import json

    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert summary["best_val_score"] is None and summary["failure"].startswith("no finite")


class SigtermAfterFirstEpoch(pl.Callback):
    """Sends this process SIGTERM as the first training epoch ends, as a scheduler or
    `kill` would (Lightning's own handler catches it)."""

    def on_train_epoch_end(self, trainer, module) -> None:
        if trainer.current_epoch == 0:
            os.kill(os.getpid(), signal.SIGTERM)


def test_a_run_stopped_by_sigterm_fails_and_keeps_last_ckpt(toy: Path, tmp_path: Path, capsys):
    """Lightning stops gracefully on SIGTERM and fit() returns as if done: such a run
    must not pass for a result (DVC would record it), and keeps what resumes it."""
    run_dir = tmp_path / "run"
    target = f"{__name__}.{SigtermAfterFirstEpoch.__name__}"
    cfg = tiny_cfg(toy, "toy", run_dir, ONE_THREAD, "trainer.max_epochs=3",
                   f"+callbacks.sigterm._target_={target}", "keep_last_checkpoint=false",
                   "callbacks.last_checkpoint.min_interval_s=0")  # fmt: skip
    with pytest.raises(SystemExit) as info:
        _task(cfg)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"uwpose train: error: {run_dir}: stopped by SIGTERM after 1 of 3 epochs" in err
    import json

    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert summary["failure"].startswith("stopped by SIGTERM") and summary["epochs"] == 1
    assert (run_dir / "last.ckpt").is_file()  # kept although keep_last_checkpoint=false


def test_nan_statistics_stop_training_before_it_starts(toy: Path, tmp_path: Path) -> None:
    import shutil

    from uwpose.atomic import read_json, write_json
    from uwpose.dataset import DatasetError

    data = tmp_path / "toy"
    shutil.copytree(toy, data)
    stats = read_json(data / "stats.json")
    stats["image_std"] = [float("nan")] * 3
    write_json(data / "stats.json", stats)
    with pytest.raises(
        DatasetError, match=r"stats\.json, field 'image_std': expected three finite"
    ):
        prepare(tiny_cfg(data, "toy", tmp_path / "run", ONE_THREAD))
    assert not (tmp_path / "run").exists()


def test_an_unwritable_run_dir_is_refused_before_any_work(toy: Path, tmp_path: Path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    run_dir = blocker / "run"
    cfg = tiny_cfg(toy, "toy", run_dir, ONE_THREAD)
    assert entry.run("train", lambda: _task(cfg)) == 2  # the wrapper of uwpose train
    assert capsys.readouterr().err == (
        f"uwpose train: error: run_dir {run_dir}: cannot create it, {blocker} is not a writable "
        "directory\n"
    )
