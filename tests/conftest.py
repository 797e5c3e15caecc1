"""Shared fixtures: small dataset directories written through the real contract."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest

from uwpose.dataset import Manifest, base_metadata, write_dataset
from uwpose.geometry import canonical_quat

BASELINE_M = 0.08


def random_pose_manifest(rows: dict[str, list], rng: np.random.Generator) -> Manifest:
    """Left-camera rows (``ids``, ``images``, ``stereo``, ``splits``; one sequence per
    split) at random poses drawn from ``rng``, 0.1 s apart."""
    n = len(rows["ids"])
    return Manifest(
        ids=np.array(rows["ids"], dtype=object),
        timestamps=np.arange(n) * 0.1,
        cameras=np.full(n, "left", dtype=object),
        images=np.array(rows["images"], dtype=object),
        positions=rng.uniform(-0.3, 0.3, size=(n, 3)),
        quaternions=canonical_quat(rng.normal(size=(n, 4))),
        splits=np.array(rows["splits"], dtype=object),
        sequences=np.array(rows["splits"], dtype=object),
        stereo_images=np.array(rows["stereo"], dtype=object),
    )


def write_toy_dataset(
    root: Path,
    counts: dict[str, int] | None = None,
    size: tuple[int, int] = (32, 24),
    stereo: bool = True,
    seed: int = 0,
) -> Path:
    """A valid dataset of random images and poses (for contract tests, not learning)."""
    counts = counts or {"train": 6, "val": 3, "test": 3}
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list] = {k: [] for k in ("ids", "images", "stereo", "splits")}
    for split, n in counts.items():
        for i in range(n):
            ident = f"{split}_{i:04d}"
            for camera in ("left", "right") if stereo else ("left",):
                rel = f"images/{camera}/{split}/{ident}.png"
                (root / rel).parent.mkdir(parents=True, exist_ok=True)
                image = rng.integers(0, 256, size=(size[1], size[0], 3), dtype=np.uint8)
                cv2.imwrite(str(root / rel), image)
            rows["ids"].append(ident)
            rows["images"].append(f"images/left/{split}/{ident}.png")
            rows["stereo"].append(f"images/right/{split}/{ident}.png" if stereo else "")
            rows["splits"].append(split)
    manifest = random_pose_manifest(rows, rng)
    metadata = base_metadata(
        root.name,
        world_frame="toy world, z up",
        T_lr={"position": [BASELINE_M, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0]},
        provenance={"source": "tests/conftest.py"},
    )
    write_dataset(root, manifest, metadata)
    return root


@pytest.fixture
def toy_dataset(tmp_path: Path) -> Callable[..., Path]:
    def make(name: str = "toy", **kwargs) -> Path:
        return write_toy_dataset(tmp_path / name, **kwargs)

    return make


# A ResNet-18 with a tiny LSTM head: trains one epoch on 32 px crops in seconds.
TINY_LSTM = ("model.backbone=resnet18", "model.head=lstm", "model.lstm_hidden=8",
             "model.lstm_grid=[4,8]")  # fmt: skip


def tiny_cfg(normalised: Path, name: str, run_dir: Path, *overrides: str):
    """The train app's config for one quiet epoch of the tiny model (no MLflow)."""
    from hydra import compose, initialize_config_dir

    from uwpose.config import app_config_dir, register_resolvers

    register_resolvers()
    base = [f"data.root={normalised}", f"data.name={name}", "data.crop=32",
            f"run_dir={run_dir}", "trainer.max_epochs=1", "logger=none",
            "+trainer.enable_progress_bar=false", "callbacks.progress_bar=null",
            *TINY_LSTM]  # fmt: skip
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        return compose("train", overrides=[*base, *overrides])


def train_tiny(normalised: Path, name: str, run_dir: Path, *overrides: str) -> Path:
    """One quiet epoch of the train app (no MLflow) on a normalised directory; best.ckpt."""
    from uwpose.train import fit, prepare

    fit(prepare(tiny_cfg(normalised, name, run_dir, *overrides)))
    return run_dir / "best.ckpt"


@contextmanager
def mlflow_on_loopback(verb: str, *args: str, cwd: Path):
    """``mlflow VERB ARGS`` (``server`` or ``ui``) on a free loopback port, up and healthy;
    yields its base URL and stops it afterwards."""
    import socket
    import subprocess
    import sys
    import time
    import urllib.request

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [str(Path(sys.executable).parent / "mlflow"), verb, *args]
    command += ["--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    log = Path(cwd) / f"mlflow-{verb}-{port}.log"  # its output, quoted when it fails
    with log.open("wb") as sink:
        server = subprocess.Popen(command, cwd=cwd, stdout=sink, stderr=subprocess.STDOUT)
    uri = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                urllib.request.urlopen(f"{uri}/health", timeout=2)
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    tail = log.read_text(errors="replace")[-3000:]
                    raise RuntimeError(f"mlflow {verb} did not start:\n{tail}") from None
                time.sleep(0.5)
        yield uri
    finally:
        server.terminate()
        server.wait(timeout=30)
