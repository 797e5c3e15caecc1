"""Training: the data module, the Hydra app, MLflow runs, checkpoints, learning and errors.

The data is a learnable toy written through the real contract: a camera looking down
at a smoothly coloured, textured floor, rendered by a plane homography, so the image
depends smoothly on the pose. Train and val are different passes over the floor.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import urllib.error
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
import pytest
import torch
import torchvision
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from lightning.pytorch import Callback
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from uwpose.config import app_config_dir, register_resolvers
from uwpose.data import EpochShuffleSampler, PoseDataModule
from uwpose.data.module import EPOCHS, frame_groups
from uwpose.dataset import DatasetError, Manifest, base_metadata, write_dataset
from uwpose.errors import ConfigError
from uwpose.geometry import canonical_quat
from uwpose.models import PoseRegressor, WeightsError
from uwpose.models.checkpoint_io import AtomicCheckpointIO
from uwpose.normalise import normalise_dataset
from uwpose.normalised import load_normalised
from uwpose.train import Prepared, fit, prepare

IMAGE = 48  # rendered size; normalised to 40, cropped to 32
FLOOR_PX_PER_M = 250.0
SUMMARY_KEYS = {
    "mlflow_run_id",
    "tracking_uri",
    "experiment",
    "model",
    "dataset",
    "backbone",
    "head",
    "beta",
    "epochs",
    "best_val_position_median_m",
    "best_val_orientation_median_deg",
    "val_mean_baseline_position_median_m",
    "dataset_fingerprint",
    "checkpoint",
}


def _floor_texture(rng: np.random.Generator) -> np.ndarray:
    """1.6 x 1.0 m floor: a smooth colour field plus blobs, so every view is distinct."""
    h, w = int(1.0 * FLOOR_PX_PER_M), int(1.6 * FLOOR_PX_PER_M)
    field = rng.integers(30, 230, size=(5, 8, 3)).astype(np.uint8)
    texture = cv2.resize(field, (w, h), interpolation=cv2.INTER_CUBIC)
    for _ in range(120):
        colour = tuple(int(c) for c in rng.integers(0, 255, 3))
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        cv2.circle(texture, centre, int(rng.integers(4, 14)), colour, -1)
    return cv2.GaussianBlur(texture, (3, 3), 0)


def _render(texture: np.ndarray, position: np.ndarray, rotation: Rotation) -> np.ndarray:
    s = FLOOR_PX_PER_M
    floor_from_px = np.array([[1 / s, 0, -0.8], [0, -1 / s, 0.5], [0, 0, 1]])
    r_cw = rotation.as_matrix().T
    k = np.array([[0.9 * IMAGE, 0, IMAGE / 2], [0, 0.9 * IMAGE, IMAGE / 2], [0, 0, 1]])
    h = k @ np.column_stack([r_cw[:, 0], r_cw[:, 1], -r_cw @ position]) @ floor_from_px
    return cv2.warpPerspective(texture, h, (IMAGE, IMAGE), flags=cv2.INTER_AREA)


def _pass(n: int, phase: float) -> tuple[np.ndarray, list[Rotation]]:
    """A lawnmower pass over 0.4 x 0.6 x 0.1 m with a little yaw; phase shifts the lanes."""
    t = np.linspace(0.0, 1.0, n)
    positions = np.stack(
        [
            0.2 * np.sin(2 * np.pi * 4 * t + phase),
            -0.3 + 0.6 * t,
            0.45 + 0.05 * np.sin(2 * np.pi * t + phase),
        ],
        axis=1,
    )
    yaw = 5.0 * np.sin(2 * np.pi * 2 * t + phase)
    return positions, [Rotation.from_euler("xyz", [170.0, 0.0, a], degrees=True) for a in yaw]


def write_floor_dataset(root: Path, counts: dict[str, int], seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    texture = _floor_texture(rng)
    rows: dict[str, list] = {k: [] for k in ("ids", "images", "positions", "quats", "splits")}
    for split, phase in (("train", 0.0), ("val", 0.8), ("test", 2.0)):
        positions, rotations = _pass(counts.get(split, 0), phase)
        for i, (position, rotation) in enumerate(zip(positions, rotations, strict=True)):
            rel = f"images/left/{split}/{i:05d}.png"
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / rel), _render(texture, position, rotation))
            rows["ids"].append(f"{split}_{i:05d}")
            rows["images"].append(rel)
            rows["positions"].append(position)
            rows["quats"].append(rotation.as_quat(scalar_first=True))
            rows["splits"].append(split)
    n = len(rows["ids"])
    manifest = Manifest(
        ids=np.array(rows["ids"], dtype=object),
        timestamps=np.arange(n) * 0.1,
        cameras=np.full(n, "left", dtype=object),
        images=np.array(rows["images"], dtype=object),
        positions=np.array(rows["positions"]),
        quaternions=canonical_quat(np.array(rows["quats"])),
        splits=np.array(rows["splits"], dtype=object),
        sequences=np.array(rows["splits"], dtype=object),
    )
    metadata = base_metadata(
        root.name, world_frame="toy floor, z up", provenance={"source": "tests/test_train.py"}
    )
    write_dataset(root, manifest, metadata)
    return root


@pytest.fixture(scope="module")
def floor(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Normalised toy floor: 192 train, 48 val, 32 test frames at 40 px."""
    base = tmp_path_factory.mktemp("floor")
    source = write_floor_dataset(base / "floor", {"train": 192, "val": 48, "test": 32})
    normalise_dataset(source, base / "normalised" / "floor", size=40)
    return base / "normalised" / "floor"


def train_cfg(normalised: Path, run_dir: Path, *overrides: str, tracking: str | None = "sqlite"):
    """The train app's config as Hydra composes it, on the toy data, quiet.

    ``tracking``: "sqlite" (a store beside run_dir), a tracking URI, or None (logger=none).
    """
    if tracking is None:
        tracking_overrides = ["logger=none"]
    else:
        uri = f"sqlite:///{run_dir.parent / 'mlflow.db'}" if tracking == "sqlite" else tracking
        tracking_overrides = [f"logger.tracking_uri={uri}"]
    register_resolvers()
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        return compose(
            "train",
            overrides=[
                f"data.root={normalised}",
                "data.name=floor",
                "data.crop=32",
                f"run_dir={run_dir}",
                # One thread: on a loaded 2-core machine two threads spin-wait (~10x slower).
                "threads=1",
                "+trainer.enable_progress_bar=false",
                "callbacks.progress_bar=null",
                *tracking_overrides,
                *overrides,
            ],
        )


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    return subprocess.run(
        [sys.executable, "-m", "uwpose.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.fixture(autouse=True)
def _restore_torch_threads() -> Iterator[None]:
    """prepare() sets torch's process-wide thread count; later tests get theirs back."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


_RECORDERS: list[list[str]] = []
_HOOKED: list[bool] = []


def _audit(event: str, args: tuple) -> None:
    # "open" is raised by builtins.open, io.open and os.open: np.load and memmaps included.
    if event == "open" and _RECORDERS and isinstance(args[0], (str, bytes, os.PathLike)):
        for opened in _RECORDERS:
            opened.append(os.fsdecode(args[0]))


@contextmanager
def recording_opens() -> Iterator[list[str]]:
    """Every path this process opens inside the block (audit hooks cannot be removed:
    one hook per process, recording only while some block is active)."""
    if not _HOOKED:
        sys.addaudithook(_audit)
        _HOOKED.append(True)
    opened: list[str] = []
    _RECORDERS.append(opened)
    try:
        yield opened
    finally:
        _RECORDERS.remove(opened)


def checksums(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_data_module_items_are_centre_crops_with_normalised_poses(floor: Path) -> None:
    dm = PoseDataModule(floor, crop=32, batch_size=8)
    data = load_normalised(floor)
    train = data.split("train")
    item = dm.split_dataset("train")[5]
    assert item["image"].dtype == torch.uint8 and item["image"].shape == (3, 32, 32)
    expected = np.asarray(train.images[5, 4:36, 4:36]).transpose(2, 0, 1)
    np.testing.assert_array_equal(item["image"].numpy(), expected)
    assert item["position"].dtype == torch.float32 and item["quaternion"].dtype == torch.float32
    np.testing.assert_allclose(
        item["position"].numpy(), data.scaler.transform(train.poses[5, :3]), atol=1e-6
    )
    np.testing.assert_allclose(item["quaternion"].numpy(), train.poses[5, 3:], atol=1e-7)
    assert item["index"] == 5
    batch = next(iter(dm.split_dataloader("val")))
    assert batch["image"].shape == (8, 3, 32, 32) and batch["position"].shape == (8, 3)
    assert dm.normalisation()["crop"] == 32 and dm.normalisation()["dataset"] == "floor"
    assert "test" not in dm._datasets  # nothing opened the test split


def test_shuffling_depends_only_on_seed_and_epoch() -> None:
    sampler = EpochShuffleSampler(50, seed=3)
    first = list(sampler)
    assert list(EpochShuffleSampler(50, seed=3)) == first and sorted(first) == list(range(50))
    sampler.set_epoch(1)
    assert list(sampler) != first


def test_a_frames_epoch_visits_each_frame_once_through_one_of_its_views() -> None:
    # Rows 0-9 left views, 10-19 their right views (the augment stage's layout).
    groups = np.concatenate([np.arange(10), np.arange(10)])
    sampler = EpochShuffleSampler(20, seed=3, groups=groups)
    epochs = []
    for epoch in range(6):
        sampler.set_epoch(epoch)
        rows = list(sampler)
        assert len(rows) == len(sampler) == 10
        assert sorted(groups[rows]) == list(range(10))  # every frame once
        epochs.append(rows)
    assert len({row for rows in epochs for row in rows}) > 15  # both views get drawn
    sampler.set_epoch(2)
    assert list(sampler) == epochs[2]  # reproducible from (seed, epoch)
    singletons = EpochShuffleSampler(20, seed=3, groups=np.arange(20))
    assert list(singletons) == list(EpochShuffleSampler(20, seed=3))


def test_frame_groups_pair_views_and_give_up_on_repeated_stamps() -> None:
    frames = [
        {"sequence": "a", "timestamp": "1.0", "camera": "left"},
        {"sequence": "a", "timestamp": "2.0", "camera": "left"},
        {"sequence": "a", "timestamp": "1.0", "camera": "right"},
        {"sequence": "b", "timestamp": "1.0", "camera": "left"},
    ]
    groups = frame_groups(frames)
    assert groups is not None and groups[0] == groups[2] and len(set(groups)) == 3
    frames[1]["timestamp"] = "1.0"  # two left images at one stamp: stamps are not frames
    assert frame_groups(frames) is None


def test_a_stereo_augmented_dataset_trains_as_many_steps_per_epoch_as_its_source(
    floor: Path, tmp_path: Path
) -> None:
    augmented = tmp_path / "floor_aug"
    shutil.copytree(floor, augmented)
    train = augmented / "train"
    with open(train / "frames.csv", newline="", encoding="utf-8") as handle:
        frames = list(csv.DictReader(handle))
    for name in ("images.npy", "poses.npy"):
        array = np.load(train / name)
        np.save(train / name, np.concatenate([array, array]))
    right = [{**f, "id": f["id"] + "_right", "camera": "right"} for f in frames]
    with open(train / "frames.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(frames[0]))
        writer.writeheader()
        writer.writerows(frames + right)
    stats = json.loads((augmented / "stats.json").read_text())
    stats["counts"]["train"] *= 2
    (augmented / "stats.json").write_text(json.dumps(stats))
    steps = {
        epoch: len(PoseDataModule(augmented, crop=32, batch_size=8, epoch=epoch).train_dataloader())
        for epoch in EPOCHS
    }
    source = len(PoseDataModule(floor, crop=32, batch_size=8).train_dataloader())
    assert steps == {"frames": source, "images": 2 * source}
    with pytest.raises(ValueError, match="data.epoch: expected one of frames, images"):
        PoseDataModule(floor, crop=32, epoch="pairs")


def test_mean_position_baseline(floor: Path) -> None:
    dm = PoseDataModule(floor, crop=32)
    data = load_normalised(floor)
    mean = data.split("train").poses[:, :3].mean(axis=0)
    val = data.split("val").poses[:, :3]
    expected = np.median(np.linalg.norm(val - mean, axis=1))
    assert dm.mean_position_baseline("val") == pytest.approx(expected)


# Learning checks: the demo profile (random initialisation, one-cycle schedule, lr 1e-3)
# for 14 epochs. Measured on this floor (val median / baseline): 14 epochs 1/5.2 and
# 1/4.4 (seeds 42, 1); 10 epochs 1/3.5, 12 epochs 1/3.4, lr 3e-3 for 8 epochs 1/1.5,
# batch 8 1/1.9, 128 frames 1/3.3: shorter runs fail the honest 1/3 bar.
LEARNING_EPOCHS = 14
LEARNING = ("experiment=demo", f"trainer.max_epochs={LEARNING_EPOCHS}")
PRESETS = (
    "posenet_googlenet",
    "posenet_resnet50",
    "poselstm_resnet50",
    "poselstm_googlenet",
    "poselstm_corners_resnet50",
)


class Trained(NamedTuple):
    prep: Prepared
    summary: dict
    opened: list[str]  # every path the process opened during prepare + fit
    test_checksums: dict[str, str]  # of <normalised>/test before training


@pytest.fixture(scope="module")
def trained(floor: Path, tmp_path_factory: pytest.TempPathFactory) -> Trained:
    """posenet_googlenet trained briefly, recording what the training process opened."""
    before = checksums(floor / "test")
    cfg = train_cfg(floor, tmp_path_factory.mktemp("trained") / "run", *LEARNING)
    with recording_opens() as opened:
        prep = prepare(cfg)
        summary = fit(prep)
    return Trained(prep, summary, list(opened), before)


def test_posenet_googlenet_learns_below_a_third_of_the_mean_baseline(trained: Trained) -> None:
    summary = trained.summary
    assert (
        summary["best_val_position_median_m"] < summary["val_mean_baseline_position_median_m"] / 3
    )


def test_training_never_opens_the_test_split(trained: Trained, floor: Path) -> None:
    root = os.path.realpath(floor)
    opened = {os.path.realpath(p) for p in trained.opened}

    def under(split: str) -> set[str]:
        return {p for p in opened if p.startswith(os.path.join(root, split) + os.sep)}

    arrays = ("images.npy", "poses.npy")
    for split in ("train", "val"):  # the recording sees the real reads
        assert {os.path.join(root, split, n) for n in arrays} <= under(split)
    assert under("test") == set()
    with recording_opens() as probe:  # and would see a read of the test split
        load_normalised(floor).split("test")
    assert {os.path.join(root, "test", n) for n in arrays} <= {os.path.realpath(p) for p in probe}
    assert checksums(floor / "test") == trained.test_checksums


@pytest.mark.slow
@pytest.mark.parametrize("preset", PRESETS)
def test_each_preset_learns_below_a_third_of_the_mean_baseline(
    preset: str, floor: Path, tmp_path: Path
) -> None:
    cfg = train_cfg(floor, tmp_path / "run", f"model={preset}", *LEARNING, tracking=None)
    summary = fit(prepare(cfg))
    assert (
        summary["best_val_position_median_m"] < summary["val_mean_baseline_position_median_m"] / 3
    )


def test_training_writes_the_contract_outputs(trained: Trained) -> None:
    prep, summary = trained.prep, trained.summary
    run_dir = prep.run_dir
    assert (run_dir / "best.ckpt").is_file() and (run_dir / "last.ckpt").is_file()
    on_disk = json.loads((run_dir / "train_summary.json").read_text())
    assert on_disk == summary
    assert set(on_disk) >= SUMMARY_KEYS
    assert on_disk["model"] == "posenet_googlenet" and on_disk["dataset"] == "floor"
    assert on_disk["backbone"] == "googlenet" and on_disk["head"] == "affine"
    # The default loss: metres and quaternion distance (conf/train/loss/metric.yaml).
    assert prep.cfg.loss.position_units == "metric"
    assert on_disk["beta"] == prep.cfg.loss.beta and on_disk["epochs"] == LEARNING_EPOCHS
    assert on_disk["checkpoint"] == "best.ckpt"
    assert isinstance(prep.trainer.strategy.checkpoint_io, AtomicCheckpointIO)  # conf/train/trainer
    assert (
        on_disk["dataset_fingerprint"]
        == load_normalised(prep.datamodule.root).stats["source_fingerprint"]
    )


def test_best_checkpoint_holds_the_validation_variance_scales(trained: Trained) -> None:
    """The presets predict uncertainty; after training, best.ckpt carries the scales fitted
    on validation (test_training_never_opens_the_test_split covers that pass too)."""
    from uwpose.checkpoint import load_model
    from uwpose.models.uncertainty import (
        fit_log_affine,
        fit_variance_scales,
        log_affine_vectors,
        pose_residuals,
    )

    prep, summary = trained.prep, trained.summary
    assert prep.cfg.model.uncertainty is True
    record = summary["uncertainty_calibration"]
    assert record["split"] == "val" and record["n"] == len(
        load_normalised(prep.datamodule.root).split("val")
    )
    model = load_model(prep.run_dir / "best.ckpt", torch.device("cpu"))
    assert model.calibration == record
    # The scales are those of the stored model's own validation residuals.
    residuals, variances = [], []
    for batch in prep.datamodule.split_dataloader("val"):
        p, q, log_variance = model.predict_log_variance(batch["image"])
        residuals.append(pose_residuals(p, q, batch["position"], batch["quaternion"],
                                        model.position_scale).double().numpy())  # fmt: skip
        variances.append(torch.exp(log_variance.double()).numpy())
    residual = np.concatenate(residuals)
    expected = fit_variance_scales(residual, np.concatenate(variances))
    for group, scale in expected.items():
        assert record["variance_scale"][group] == pytest.approx(scale, rel=1e-5)
        assert record["variance_scale"][group] > 0
    for group, fitted in fit_log_affine(residual, np.concatenate(variances)).items():
        assert record["log_affine"][group]["slope"] == pytest.approx(fitted["slope"], abs=1e-4)
        assert record["log_affine"][group]["slope"] >= 0
        assert record["log_affine"][group]["shift"] == pytest.approx(fitted["shift"], abs=1e-3)
    # The constant-std baseline: the same residuals' mean square per group.
    for k, group in enumerate(("position", "rotation")):
        mean_square = np.mean(residual[:, 3 * k : 3 * k + 3] ** 2)
        assert record["constant_variance"][group] == pytest.approx(mean_square, rel=1e-5)
    std = model.predict_metric_std(batch["image"])[2]
    assert std is not None and std.shape == (len(batch["image"]), 6)
    # The std evaluate and predict write are the log-affine fit applied to the raw ones.
    shift, slope = (torch.tensor(v) for v in log_affine_vectors(record))
    expected_std = torch.exp(0.5 * (shift + slope * log_variance.double()))
    torch.testing.assert_close(std, expected_std)


def test_scale_calibration_keeps_the_per_frame_variation_whole(
    trained: Trained, tmp_path: Path
) -> None:
    """uncertainty_calibration=scale: the record holds no log-affine fit, its method says
    so, and the std are the raw ones times the scales' roots (slope 1)."""
    import dataclasses
    import shutil

    from uwpose.checkpoint import load_model
    from uwpose.models.uncertainty import CALIBRATION_METHODS
    from uwpose.train import calibrate_uncertainty

    run_dir = tmp_path / "run"
    shutil.copytree(trained.prep.run_dir, run_dir)
    cfg = trained.prep.cfg.copy()
    OmegaConf.update(cfg, "uncertainty_calibration", "scale")
    record = calibrate_uncertainty(dataclasses.replace(trained.prep, cfg=cfg, run_dir=run_dir))
    assert record is not None and record["log_affine"] is None
    assert record["method"] == CALIBRATION_METHODS["scale"]
    assert record["variance_scale"] == trained.summary["uncertainty_calibration"]["variance_scale"]
    model = load_model(run_dir / "best.ckpt", torch.device("cpu"))
    batch = next(iter(trained.prep.datamodule.split_dataloader("val")))
    log_variance = model.predict_log_variance(batch["image"])[2].double()
    scales = torch.tensor([record["variance_scale"][g] for g in ("position", "rotation")])
    expected = torch.sqrt(torch.exp(log_variance) * scales.double().repeat_interleave(3))
    torch.testing.assert_close(model.predict_metric_std(batch["image"])[2], expected)


def test_an_unknown_calibration_method_is_refused_before_training() -> None:
    from uwpose.train import calibration_method

    assert calibration_method(OmegaConf.create({})) == "log_affine"
    with pytest.raises(
        ConfigError,
        match="uncertainty_calibration: expected one of log_affine, scale, got 'temperature'",
    ):
        calibration_method(OmegaConf.create({"uncertainty_calibration": "temperature"}))


def test_mlflow_run_has_tags_params_metrics_and_artifacts(trained: Trained) -> None:
    from mlflow import MlflowClient

    prep, summary = trained.prep, trained.summary
    client = MlflowClient(tracking_uri=summary["tracking_uri"])
    run = client.get_run(summary["mlflow_run_id"])
    tags = run.data.tags
    assert run.info.run_name == "posenet_googlenet-floor"
    assert tags["model"] == "posenet_googlenet" and tags["backbone"] == "googlenet"
    assert tags["head"] == "affine" and tags["dataset"] == "floor"
    assert tags["beta"] == str(float(prep.cfg.loss.beta)) and tags["position_units"] == "metric"
    assert tags["dataset_fingerprint"] == summary["dataset_fingerprint"] and tags["git_commit"]
    # MLflow's own source tags, which its UI shows beside the run.
    assert tags["mlflow.source.name"] == "uwpose train"
    assert tags["mlflow.source.git.commit"] == tags["git_commit"].removesuffix("-dirty")
    # The experiment opens as model training in MLflow 3's UI, not as a GenAI one.
    experiment = client.get_experiment(run.info.experiment_id)
    assert experiment.tags["mlflow.experimentKind"] == "custom_model_development"
    assert run.data.params["model.backbone"] == "googlenet"
    assert run.data.params["loss.beta"] == str(float(prep.cfg.loss.beta))
    assert all(len(v) <= 250 for v in run.data.params.values())
    history = client.get_metric_history(run.info.run_id, "val/position_median_m")
    assert len(history) == LEARNING_EPOCHS
    assert min(m.value for m in history) == pytest.approx(summary["best_val_position_median_m"])
    assert run.data.metrics["val_mean_baseline_position_median_m"] == pytest.approx(
        summary["val_mean_baseline_position_median_m"]
    )
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"config", "train_summary.json", "checkpoints"} <= artifacts
    # Artifacts of a SQLite store live beside it, never in the project.
    assert run.info.artifact_uri.startswith(str(prep.run_dir.parent / "mlartifacts"))


class Unpicklable:
    def __reduce__(self):
        raise RuntimeError("cannot serialise")


def test_checkpoints_are_replaced_whole_or_not_at_all(tmp_path: Path) -> None:
    io = AtomicCheckpointIO()
    path = tmp_path / "run" / "last.ckpt"
    weights = torch.arange(24.0).view(1, 2, 3, 4).contiguous(memory_format=torch.channels_last)
    io.save_checkpoint({"epoch": 1, "state_dict": {"w": weights}}, path)
    loaded = io.load_checkpoint(path)
    assert loaded["epoch"] == 1 and torch.equal(loaded["state_dict"]["w"], weights)
    with pytest.raises(RuntimeError, match="^cannot serialise$"):
        io.save_checkpoint({"epoch": 2, "state_dict": {"w": weights}, "x": Unpicklable()}, path)
    assert io.load_checkpoint(path)["epoch"] == 1  # the previous checkpoint stays
    assert [p.name for p in path.parent.iterdir()] == ["last.ckpt"]  # no temporary left


def test_checkpoints_rebuild_the_model_with_no_other_input(trained: Trained) -> None:
    prep, summary = trained.prep, trained.summary
    images = torch.stack([prep.datamodule.split_dataset("val")[i]["image"] for i in range(16)])
    last = PoseRegressor.load_from_checkpoint(prep.run_dir / "last.ckpt", map_location="cpu")
    model = prep.model.eval()
    with torch.no_grad():
        for a, b in zip(last.eval()(images), model(images), strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
    best = PoseRegressor.load_from_checkpoint(prep.run_dir / "best.ckpt", map_location="cpu")
    assert best.hparams.normalisation == prep.datamodule.normalisation()
    # best.ckpt is the best epoch: its validation error reproduces the summary's.
    errors = []
    loader = prep.datamodule.split_dataloader("val")
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        for batch in loader:
            position_m, _ = best.eval().predict_metric(batch["image"])
            truth = best.denormalise(batch["position"])
            errors.append((position_m - truth).norm(dim=1))
    # numpy median (mean of the two middle values), as the training metric computes it
    median = float(np.median(torch.cat(errors).float().numpy()))
    assert median == pytest.approx(summary["best_val_position_median_m"], rel=2e-2)


def exactly(message: str) -> str:
    """A pytest.raises pattern matching the whole message and nothing else."""
    return f"^{re.escape(message)}$"


def test_a_config_typo_stops_composition(floor: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigCompositionException) as info:
        train_cfg(floor, tmp_path / "run", "model.bakbone=resnet50")
    assert str(info.value) == (
        "Could not override 'model.bakbone'.\nTo append to your config use +model.bakbone=resnet50"
    )


def test_input_errors_stop_before_training(floor: Path, tmp_path: Path, toy_dataset) -> None:
    run_dir = tmp_path / "run"
    with pytest.raises(DatasetError, match=r"stats.json.*uwpose normalise"):
        prepare(train_cfg(tmp_path / "missing", run_dir))
    no_val = normalise_dataset(
        toy_dataset("noval", counts={"train": 6, "test": 2}), tmp_path / "noval", size=40
    ).root
    with pytest.raises(DatasetError) as info:
        prepare(train_cfg(no_val, run_dir))
    assert str(info.value) == (
        f"{no_val / 'stats.json'}, field 'counts': the 'val' split is empty; training needs "
        "'train' and 'val' rows (model selection uses val)"
    )
    known = "googlenet, resnet18, resnet34, resnet50, mobilenet_v3_large, efficientnet_b0"
    with pytest.raises(ValueError, match=exactly(f"model.backbone: unknown backbone 'resnet5'; "
                       f"known backbones: {known}")):  # fmt: skip
        prepare(train_cfg(floor, run_dir, "model.backbone=resnet5"))
    with pytest.raises(ValueError, match=exactly(
            "data.crop: expected 1 to the stored image size 40 of "
            f"{floor / 'stats.json'}, got 64")):  # fmt: skip
        prepare(train_cfg(floor, run_dir, "data.crop=64"))
    assert not run_dir.exists()  # nothing trained, nothing written


def test_a_one_step_one_cycle_warm_up_is_a_clear_error(floor: Path, tmp_path: Path) -> None:
    # 192 frames in batches of 48: 4 steps, a quarter of which is 1 warm-up step, where
    # torch's OneCycleLR divides by zero.
    cfg = train_cfg(floor, tmp_path / "run", "data.batch_size=48", "trainer.max_epochs=1",
                    "scheduler=onecycle", "scheduler.pct_start=0.25", tracking=None)  # fmt: skip
    with pytest.raises(ValueError, match=r"^scheduler.pct_start 0.25 of 4 training steps is a "):
        fit(prepare(cfg))


def test_unreadable_weights_stop_before_training(floor: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    imagenet = "model.pretrained=imagenet"
    garbage = tmp_path / "weights.pth"
    garbage.write_bytes(b"\x00" * 64)
    with pytest.raises(
        WeightsError, match=f"^{re.escape(f'model.weights_path: cannot read {garbage} as a')}"
    ):
        prepare(train_cfg(floor, run_dir, imagenet, f"model.weights_path={garbage}"))
    missing = tmp_path / "missing.pth"
    with pytest.raises(
        WeightsError, match=exactly(f"model.weights_path: weights file {missing} not found")
    ):
        prepare(train_cfg(floor, run_dir, imagenet, f"model.weights_path={missing}"))
    assert not run_dir.exists()


def test_imagenet_weights_not_cached_say_where_to_put_the_file(
    floor: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))

    def offline(*args, **kwargs):
        raise urllib.error.URLError("no network")

    # The download cannot run in a test; the network is what is replaced.
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    url = torchvision.models.GoogLeNet_Weights.DEFAULT.url
    name = url.rsplit("/", 1)[1]
    target = tmp_path / "torch" / "hub" / "checkpoints" / name
    with pytest.raises(WeightsError) as info:
        prepare(train_cfg(floor, tmp_path / "run", "model.pretrained=imagenet"))
    assert str(info.value) == (
        "model.pretrained=imagenet: ImageNet weights for backbone 'googlenet' are not in the "
        "torch hub cache and cannot be downloaded (<urlopen error no network>). Put the file "
        f"{name} (from {url}) at {target}, or set model.weights_path to a local copy, or use "
        "model.pretrained=none."
    )
    assert not (tmp_path / "run").exists()


class Crash(Callback):
    """Kills training (an exception out of fit) once ``step`` optimiser steps are done."""

    def __init__(self, step: int):
        self.step = step

    def on_train_batch_end(self, trainer, *args) -> None:
        if trainer.global_step >= self.step:
            raise RuntimeError("killed")


def test_a_run_killed_mid_epoch_resumes_to_the_same_weights(floor: Path, tmp_path: Path) -> None:
    common = (
        "model=poselstm_googlenet",  # dropout in three heads and an LSTM: RNG matters
        "experiment=demo",
        "trainer.max_epochs=2",
        "+trainer.limit_train_batches=6",
        "trainer.deterministic=true",
        "callbacks.last_checkpoint.min_interval_s=0",  # written after every epoch
    )
    whole = prepare(train_cfg(floor, tmp_path / "whole", *common, tracking=None))
    whole_summary = fit(whole)
    crashed = prepare(train_cfg(floor, tmp_path / "crashed", *common, tracking=None))
    crashed.trainer.callbacks.append(Crash(6 + 3))  # inside the second epoch
    with pytest.raises(RuntimeError, match="killed"):
        fit(crashed)
    assert not (tmp_path / "crashed" / "train_summary.json").exists()
    resumed = prepare(
        train_cfg(
            floor,
            tmp_path / "crashed",
            *common,
            "resume=auto",
            "keep_last_checkpoint=false",  # as the DVC stage: last.ckpt goes once complete
            tracking=None,
        )
    )
    assert resumed.ckpt_path == str(tmp_path / "crashed" / "last.ckpt")
    summary = fit(resumed)
    assert (tmp_path / "whole" / "last.ckpt").is_file()
    assert not (tmp_path / "crashed" / "last.ckpt").exists()
    assert (tmp_path / "crashed" / "best.ckpt").is_file()
    for (name, a), (_, b) in zip(
        whole.model.state_dict().items(), resumed.model.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name
    for key in ("best_val_position_median_m", "best_val_orientation_median_deg", "best_epoch"):
        assert summary[key] == whole_summary[key]


class LastCheckpointSeen(Callback):
    """Records, as each epoch starts, when last.ckpt was last written (None: absent)."""

    def __init__(self, path: Path):
        self.path = path
        self.seen: list[int | None] = []

    def on_train_epoch_start(self, trainer, *args) -> None:
        self.seen.append(self.path.stat().st_mtime_ns if self.path.exists() else None)


EARLY_STOP_AFTER_EPOCH_1 = (
    "callbacks=early_stopping",
    "callbacks.early_stopping.patience=1",
    "callbacks.early_stopping.min_delta=1000",  # no epoch after the first one improves
)


@pytest.mark.parametrize(
    ("interval", "overrides", "last_epoch"),
    [(0, (), 2), (3600, (), 2), (3600, EARLY_STOP_AFTER_EPOCH_1, 1)],
    ids=["every-epoch", "interval", "early-stopping"],
)
def test_last_checkpoint_waits_its_interval_and_holds_the_final_epoch(
    interval: int, overrides: tuple[str, ...], last_epoch: int, floor: Path, tmp_path: Path
) -> None:
    prep = prepare(
        train_cfg(
            floor,
            tmp_path / "run",
            "experiment=demo",
            "trainer.max_epochs=3",
            "+trainer.limit_train_batches=2",
            f"callbacks.last_checkpoint.min_interval_s={interval}",
            *overrides,
            tracking=None,
        )
    )
    seen = LastCheckpointSeen(prep.run_dir / "last.ckpt")
    prep.trainer.callbacks.append(seen)
    summary = fit(prep)
    if interval:
        assert seen.seen == [None] * (last_epoch + 1)
    else:
        first, after_one, after_two = seen.seen
        assert first is None and after_one is not None and after_two > after_one
    state = torch.load(prep.run_dir / "last.ckpt", map_location="cpu", weights_only=False)
    # Written at the last epoch's end, as an every-epoch checkpoint would be.
    assert state["epoch"] == last_epoch and state["global_step"] == 2 * (last_epoch + 1)
    assert summary["epochs"] == last_epoch + 1
    for name, value in prep.model.state_dict().items():
        assert torch.equal(state["state_dict"][name], value), name


def test_lightnings_checkpoint_dir_not_empty_warning_is_silenced(
    floor: Path, tmp_path: Path
) -> None:
    """Hydra's files are in every run_dir and a resume's checkpoints in its own; another
    run's checkpoints are refused before Lightning could warn (tests/test_run_dir.py)."""
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)  # what Hydra writes before training starts
    once = ("trainer.max_epochs=1", "+trainer.limit_train_batches=1")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit(prepare(train_cfg(floor, run_dir, *once, tracking=None)))
        assert (run_dir / "best.ckpt").is_file()
        fit(prepare(train_cfg(floor, run_dir, *once, "resume=auto", tracking=None)))
    assert not [w for w in caught if "is not empty" in str(w.message)]


def test_last_checkpoint_rejects_a_negative_interval(floor: Path, tmp_path: Path) -> None:
    cfg = train_cfg(floor, tmp_path / "run", "callbacks.last_checkpoint.min_interval_s=-1")
    with pytest.raises(
        ValueError,
        match=exactly("callbacks.last_checkpoint.min_interval_s: expected seconds >= 0, got -1"),
    ):
        prepare(cfg)
    assert not (tmp_path / "run").exists()


def test_cli_reports_config_typos_and_input_errors(tmp_path: Path) -> None:
    typo = run_cli("train", "model.bakbone=resnet50", cwd=tmp_path)
    assert typo.returncode == 2  # a Hydra usage error is an input error (uwpose.entry)
    assert "Could not override 'model.bakbone'" in typo.stderr
    missing = run_cli(
        "train",
        f"data.root={tmp_path / 'nowhere'}",
        f"hydra.run.dir={tmp_path / 'hydra'}",
        f"logger.tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}",
        cwd=tmp_path,
    )
    assert missing.returncode == 2
    assert f"uwpose train: error: {tmp_path / 'nowhere' / 'stats.json'}" in missing.stderr
    assert not (tmp_path / "hydra" / "best.ckpt").exists()


@pytest.mark.slow
def test_ddp_on_two_cpu_processes(floor: Path, tmp_path: Path) -> None:
    cfg = train_cfg(
        floor,
        tmp_path / "ddp",
        "trainer.devices=2",
        "trainer.strategy=ddp_spawn",  # gloo on CPU
        "trainer.max_epochs=2",
        "+trainer.limit_train_batches=3",
        "callbacks.last_checkpoint.min_interval_s=0",  # a collective write every epoch
        tracking=None,
    )
    summary = fit(prepare(cfg))
    assert summary["epochs"] == 2  # read from last.ckpt: training ran in child processes
    assert np.isfinite(summary["best_val_position_median_m"])
    model = PoseRegressor.load_from_checkpoint(tmp_path / "ddp" / "best.ckpt")
    assert model.hparams.normalisation["dataset"] == "floor"


@pytest.mark.server
def test_training_logs_to_a_real_mlflow_server(floor: Path, tmp_path: Path) -> None:
    from mlflow import MlflowClient

    from conftest import mlflow_on_loopback

    store = ["--backend-store-uri", f"sqlite:///{tmp_path / 'server.db'}"]
    store += ["--artifacts-destination", str(tmp_path / "server-artifacts")]
    with mlflow_on_loopback("server", *store, cwd=tmp_path) as uri:
        cfg = train_cfg(
            floor,
            tmp_path / "run",
            "trainer.max_epochs=1",
            "+trainer.limit_train_batches=2",
            f"logger.tracking_uri={uri}",
        )
        summary = fit(prepare(cfg))
        run = MlflowClient(tracking_uri=uri).get_run(summary["mlflow_run_id"])
        assert run.data.tags["model"] == "posenet_googlenet"
        assert "val/position_median_m" in run.data.metrics
        assert (tmp_path / "server-artifacts").is_dir()  # artifacts went through the server
