"""Kill -9 every stage at seeded random moments, rerun it, and get what an uninterrupted
run gives: generate, ingest, augment, normalise, train and evaluate on tiny data.

A module fixture runs the chain once without interruption (the reference, and each
stage's duration). Each test then starts its stage as a subprocess into a fresh
location with the same folder name (outputs record their own name), SIGKILLs its process
group after delays drawn from a seeded generator within that duration, checks after
each kill that the output is absent or complete, reruns it to completion and compares:
no temporary sibling or lock file anywhere under the output's parent, the same bytes
(train: the same tensors in best.ckpt, which resume=auto gives).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

import uwpose
from conftest import TINY_LSTM

pytestmark = pytest.mark.slow

SRC = Path(uwpose.__file__).resolve().parents[1]
KILLS = 3  # kill points per stage
LEFTOVER = re.compile(r"^\..+\.((tmp|old)-.+|lock)$")  # uwpose.atomic's siblings
DATASET = "sim_aug"  # augment names its output after its source: <ingest name>_aug


def environment() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("UWPOSE_DEBUG", "MLFLOW_TRACKING_URI")}
    path = os.pathsep.join(p for p in (str(SRC), env.get("PYTHONPATH")) if p)
    return {**env, "PYTHONPATH": path, "OMP_NUM_THREADS": "1"}


def uwpose_cmd(*args: object) -> list[str]:
    return [sys.executable, "-m", "uwpose.cli", *map(str, args)]


def run_to_end(cmd: list[str]) -> float:
    """Run ``cmd`` to completion; its wall time in seconds."""
    start = time.monotonic()
    done = subprocess.run(cmd, env=environment(), capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{' '.join(cmd)}:\n{done.stdout}\n{done.stderr}"
    return time.monotonic() - start


def kill_after(cmd: list[str], delay: float) -> bool:
    """Start ``cmd`` and SIGKILL its process group after ``delay`` s; False if it ended first."""
    child = subprocess.Popen(
        cmd,
        env=environment(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own group: worker processes die with it
    )
    try:
        child.wait(timeout=delay)
        return False
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
        return True


# Measured, not computed: the fields of an output that differ between two runs, at any
# depth (metrics.json times the model and, under "baselines", each baseline's fit).
TIMINGS = {"metrics.json": ("inference_ms_per_image", "fit_s")}


def _without(content: object, keys: tuple[str, ...]) -> object:
    if isinstance(content, dict):
        return {k: _without(v, keys) for k, v in content.items() if k not in keys}
    return content


def checksums(path: Path) -> dict[str, str]:
    """Every file under ``path`` (hidden ones too) -> sha256, less the TIMINGS fields."""
    found = {}
    for file in sorted(p for p in path.rglob("*") if p.is_file()):
        data = file.read_bytes()
        if file.name in TIMINGS:
            content = _without(json.loads(data), TIMINGS[file.name])
            data = json.dumps(content, sort_keys=True).encode()
        found[str(file.relative_to(path))] = hashlib.sha256(data).hexdigest()
    return found


def leftovers(parent: Path) -> list[str]:
    return sorted(str(p.relative_to(parent)) for p in parent.rglob("*") if LEFTOVER.match(p.name))


def best_weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "best.ckpt", map_location="cpu", weights_only=False)["state_dict"]


@dataclass
class Stage:
    command: Callable[[Path], list[str]]  # output location -> argv
    output: Path  # the uninterrupted run's output
    seconds: float  # its wall time, start-up included


def _stage(stages: dict, name: str, command: Callable[[Path], list[str]], output: Path) -> Path:
    stages[name] = Stage(command, output, run_to_end(command(output)))
    return output


@pytest.fixture(scope="module")
def chain(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Stage]:
    """Each stage run once, uninterrupted, on the previous one's output."""
    base = tmp_path_factory.mktemp("chain")
    stages: dict[str, Stage] = {}
    raw = _stage(
        stages,
        "generate",
        lambda out: (
            uwpose_cmd("generate", "simulator", "--out", out, "--frames", 40)
            + ["--size", "64x48", "--workers", "1", "--quiet"]
        ),
        base / "raw" / "sim_raw",
    )
    dataset = _stage(
        stages, "ingest", lambda out: uwpose_cmd("ingest", raw, "--out", out), base / "ds" / "sim"
    )
    augmented = _stage(
        stages,
        "augment",
        lambda out: uwpose_cmd("augment", dataset, "--out", out),
        base / "aug" / DATASET,
    )
    normalised = _stage(
        stages,
        "normalise",
        lambda out: uwpose_cmd("normalise", augmented, "--out", out, "--size", 40),
        base / "norm" / DATASET,
    )
    hydra = base / "hydra"
    run_dir = _stage(
        stages,
        "train",
        lambda out: uwpose_cmd(
            "train",
            f"data.root={normalised}",
            f"data.name={DATASET}",
            "data.crop=32",
            "data.batch_size=16",
            f"run_dir={out}",
            "trainer.max_epochs=2",
            "resume=auto",
            "callbacks.last_checkpoint.min_interval_s=0",
            "logger=none",
            "threads=1",
            "+trainer.enable_progress_bar=false",
            "callbacks.progress_bar=null",
            *TINY_LSTM,
            f"hydra.run.dir={hydra / out.parent.name}",
        ),  # fmt: skip
        base / "models" / "run",
    )
    _stage(
        stages,
        "evaluate",
        lambda out: uwpose_cmd(
            "evaluate",
            f"checkpoint={run_dir / 'best.ckpt'}",
            f"data.name={DATASET}",
            f"data.root={normalised}",
            f"out_dir={out}",
            "plots.dpi=30",
            "device=cpu",
            f"hydra.run.dir={hydra / ('eval-' + out.parent.name)}",
        ),  # fmt: skip
        base / "eval" / "run",
    )
    return stages


@pytest.mark.parametrize(
    "verb", ["generate", "ingest", "augment", "normalise", "train", "evaluate"]
)
def test_a_stage_killed_at_random_moments_reruns_to_the_uninterrupted_output(
    verb: str, chain: dict[str, Stage], tmp_path: Path
) -> None:
    stage = chain[verb]
    out = tmp_path / "work" / stage.output.name
    command = stage.command(out)
    if verb == "train":
        reference = best_weights(stage.output)

        def complete(path: Path) -> bool:
            return set(best_weights(path)) == set(reference) and all(
                torch.equal(best_weights(path)[k], v) for k, v in reference.items()
            )
    else:
        reference = checksums(stage.output)

        def complete(path: Path) -> bool:
            return checksums(path) == reference

    rng = random.Random(f"{verb}-kill")  # reproducible kill points
    delays = sorted(rng.uniform(0.3, stage.seconds) for _ in range(KILLS))
    for delay in delays:
        kill_after(command, delay)
        if verb != "train":  # an output is absent or whole, never half-written
            assert not out.exists() or complete(out), f"killed after {delay:.1f} s"
    run_to_end(command)
    assert leftovers(out.parent) == []
    assert complete(out)
    if verb == "train":
        assert sorted(p.name for p in out.iterdir()) == sorted(
            p.name for p in stage.output.iterdir()
        )
    shutil.rmtree(tmp_path / "work")
