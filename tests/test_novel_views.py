"""The novel-view study's report (uwpose.novel_views): medians over seeds, their spread,
the change against the reference variant, the target, and the distances of the held-out
frames to each variant's training positions, from folders laid out as the study's DVC
stages write them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import random_pose_manifest
from uwpose.cli import main
from uwpose.dataset import base_metadata, write_dataset
from uwpose.errors import ConfigError
from uwpose.novel_views import (
    eval_folder,
    nearest_distances,
    read_study,
    run_folder,
    write_study_report,
)

STUDY = {
    "scenarios": {"tank1": {"frames": 900}},
    "scenario_names": ["tank1"],
    "variants": ["none", "stereo_views"],
    "models": ["posenet_googlenet"],
    "seeds": [1, 2, 3],
    "steps": 200,
    "val_every": 20,
    "target": 0.25,
}
# (variant, seed) -> (unexplored, test) median position errors, m; orientation = 10 x that
ERRORS = {
    ("none", 1): (0.10, 0.02),
    ("none", 2): (0.12, 0.03),
    ("none", 3): (0.20, 0.02),
    ("stereo_views", 1): (0.08, 0.02),
    ("stereo_views", 2): (0.06, 0.03),
    ("stereo_views", 3): (0.11, 0.04),
}


def write_params(path: Path, **change) -> Path:
    path.write_text(yaml.safe_dump({"novel_views": {**STUDY, **change}}))
    return path


def write_metrics(path: Path, position: float, orientation: float) -> None:
    path.mkdir(parents=True)
    metrics = {
        "position_error_m": {"median": position, "mean": position},
        "orientation_error_deg": {"median": orientation, "mean": orientation},
    }
    (path / "metrics.json").write_text(json.dumps(metrics))


def write_runs(root: Path, skip: tuple = ()) -> None:
    for (variant, seed), (unexplored, test) in ERRORS.items():
        run = ("posenet_googlenet", "tank1", variant, seed)
        if (variant, seed) in skip:
            continue
        write_metrics(root / "unexplored" / eval_folder(run), unexplored, 10 * unexplored)
        write_metrics(root / "test" / eval_folder(run), test, 10 * test)
        (root / "models" / run_folder(run)).mkdir(parents=True)
        epochs = 11 if variant == "none" else 3
        summary = {"epochs": epochs}
        (root / "models" / run_folder(run) / "train_summary.json").write_text(json.dumps(summary))


def write_manifest(root: Path, train: np.ndarray, held_out: dict[str, np.ndarray]) -> None:
    rows = {"ids": [], "images": [], "stereo": [], "splits": []}
    positions = []
    for split, points in (("train", train), *held_out.items()):
        for i, p in enumerate(points):
            rows["ids"].append(f"{split}_{i:03d}")
            rows["images"].append(f"images/{split}_{i:03d}.png")
            rows["stereo"].append("")
            rows["splits"].append(split)
            positions.append(p)
    manifest = random_pose_manifest(rows, np.random.default_rng(0))
    manifest.positions[:] = np.array(positions)
    root.mkdir(parents=True)
    for rel in rows["images"]:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(b"")
    write_dataset(root, manifest, base_metadata(root.name))


def test_table_medians_spread_change_target_and_coverage(tmp_path):
    write_runs(tmp_path)
    held = {
        "val": np.zeros((1, 3)),
        "test": np.array([[0.0, 0, 0]]),
        "unexplored": np.array([[0.1, 0, 0], [0.0, 0.1, 0]]),
    }
    train = np.array([[0.0, 0, 0], [0.0, 0.01, 0]])
    write_manifest(tmp_path / "datasets" / "tank1-none", train, held)
    views = np.vstack([train, [[0.09, 0, 0]]])  # a view 1 cm from the first unexplored frame
    write_manifest(tmp_path / "datasets" / "tank1-stereo_views", views, held)
    out, figure, metrics_out = tmp_path / "r.md", tmp_path / "f.png", tmp_path / "m.json"
    results = write_study_report(
        write_params(tmp_path / "params.yaml"),
        tmp_path / "test",
        tmp_path / "unexplored",
        out,
        figure,
        metrics_out,
        tmp_path / "models",
        tmp_path / "datasets",
    )
    assert not results.problems
    metrics = json.loads(metrics_out.read_text())["posenet_googlenet"]["tank1"]
    none, views_ = metrics["none"], metrics["stereo_views"]
    assert none["unexplored"]["position_m_median"] == pytest.approx(0.12)
    assert none["unexplored"]["position_m_min"] == pytest.approx(0.10)
    assert none["unexplored"]["position_m_max"] == pytest.approx(0.20)
    assert views_["unexplored"]["position_m_median"] == pytest.approx(0.08)
    assert views_["unexplored"]["position_change"] == pytest.approx(0.08 / 0.12 - 1)  # -33 %
    assert views_["target_met"] is True
    assert views_["test"]["position_change"] == pytest.approx(0.5)  # 3 cm against 2 cm
    assert views_["unexplored"]["orientation_deg_median"] == pytest.approx(0.8)
    # nearest training positions of the two unexplored frames: 9 and 10 cm without views,
    # 1 and 9 cm (the second's nearest is the frame at y = 1 cm) with them
    assert none["unexplored_nearest_train_median_m"] == pytest.approx(0.095)
    assert views_["unexplored_nearest_train_median_m"] == pytest.approx(0.05)
    text = out.read_text()
    assert "| `stereo_views` | 8.0 | 6.0-11.0 | -33 % | 0.80 | 0.60-1.10 |" in text
    assert "| yes | 3, 3, 3 | 3 |" in text
    assert "every run trained 200 optimisation steps" in text
    assert figure.is_file() and "(f.png)" in text


def test_missing_runs_are_named_and_the_target_is_not_claimed_without_data(tmp_path):
    write_runs(tmp_path, skip=tuple(("stereo_views", s) for s in (1, 2, 3)))
    out = tmp_path / "r.md"
    code = main(
        [
            "novel_views",
            "--params",
            str(write_params(tmp_path / "params.yaml")),
            "--eval-dir",
            str(tmp_path / "test"),
            "--unexplored-dir",
            str(tmp_path / "unexplored"),
            "--out",
            str(out),
            "--metrics-out",
            str(tmp_path / "m.json"),
        ]
    )
    assert code == 0
    text = out.read_text()
    assert "seed1/posenet_googlenet-tank1_stereo_views/metrics.json: missing" in text
    metrics = json.loads((tmp_path / "m.json").read_text())["posenet_googlenet"]["tank1"]
    assert metrics["stereo_views"]["target_met"] is None
    assert metrics["none"]["unexplored"]["position_m_median"] == pytest.approx(0.12)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"scenario_names": ["tank1", "simulator"]}, "expected the keys of novel_views.scenarios"),
        ({"variants": ["none", "none"]}, "a name twice"),
        ({"seeds": [1, "2"]}, "novel_views.seeds"),
        ({"steps": 0}, "novel_views.steps"),
        ({"target": 1.5}, "a fraction below 1"),
    ],
)
def test_bad_study_blocks_name_the_field(tmp_path, change, match):
    with pytest.raises(ConfigError, match=match):
        read_study(write_params(tmp_path / "params.yaml", **change))


def test_nearest_distances_agree_with_brute_force():
    rng = np.random.default_rng(3)
    train, frames = rng.normal(size=(200, 3)), rng.normal(size=(50, 3))
    brute = np.linalg.norm(frames[:, None] - train[None], axis=-1).min(axis=1)
    np.testing.assert_allclose(nearest_distances(train, frames), brute, rtol=1e-12)
