"""`uwpose predict --fuse`: a bag's poses fused with its own IMU, pressure and DVL topics.

The bag is the built-in tank1 recording's test pass (tiny images); the model is a
stand-in that answers each frame with the recording's exact pose at its stamp plus
seeded noise (3 cm, 1 deg; the network is not what is tested here), so the fused poses
can be measured against the ground truth, and compared with `uwpose fuse` on the
ingested dataset: both paths read the same sensors and must give the same poses.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import uwpose.inference
from uwpose import cli
from uwpose.fuse_stage import run_fuse
from uwpose.ingest import ingest
from uwpose.synth import generate
from uwpose.trajectory_io import read_tum

POSE = ("px", "py", "pz", "qw", "qx", "qy", "qz")
LEFT = "/stereo/left/image_raw/compressed"
TANK_WATER = ["pressure.water_density=997", "pressure.surface_z=0.92"]  # its ingest.yaml's


@pytest.fixture(scope="module")
def tank(tmp_path_factory) -> dict[str, Path]:
    work = tmp_path_factory.mktemp("predict_fuse")
    raw = work / "raw"
    generate("tank1", raw, workers=1, preview=False, frames=150, seed=3, size="32x24")
    ingest(raw, work / "tank1")
    return {"raw": raw, "dataset": work / "tank1", "work": work}


def _truth(raw: Path) -> dict[int, np.ndarray]:
    """Exact left-camera poses of the test pass by stamp (ns)."""
    rows = list(csv.DictReader((raw / "ground_truth" / "test.csv").open()))
    whole = [r["timestamp"].split(".") for r in rows]
    stamps = [int(s) * 1_000_000_000 + int((f + "000000000")[:9]) for s, f in whole]
    return {t: np.array([float(r[c]) for c in POSE]) for t, r in zip(stamps, rows, strict=True)}


class NoisyTruth:
    """Stands in for a model: the true pose at each frame's stamp, 3 cm and 1 deg off."""

    def __init__(self, truth: dict[int, np.ndarray]) -> None:
        self.truth, self.rng = truth, np.random.default_rng(11)

    def predict_batch(self, images, timestamps):
        poses = []
        for t in timestamps:
            true = self.truth[round(t * 1e9 / 1000) * 1000]  # ground_truth: whole us
            eps = math.radians(1.0) * self.rng.standard_normal(3)
            r = Rotation.from_rotvec(eps) * Rotation.from_quat(true[3:], scalar_first=True)
            p = true[:3] + 0.03 * self.rng.standard_normal(3)
            poses.append(uwpose.inference.Pose(p, r.as_quat(scalar_first=True), timestamp=t))
        return poses


@pytest.fixture
def fake_model(tank, monkeypatch) -> NoisyTruth:
    model = NoisyTruth(_truth(tank["raw"]))
    monkeypatch.setattr(uwpose.inference, "load", lambda path: model)
    return model


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open()))


def _poses(rows: list[dict[str, str]]) -> np.ndarray:
    return np.array([[float(r[c]) for c in POSE] for r in rows])


def test_predict_fuse_writes_fused_poses_beside_the_raw(tank, fake_model, tmp_path) -> None:
    out = tmp_path / "poses.csv"
    argv = ["predict", "--checkpoint", "model.onnx", str(tank["raw"] / "bags" / "test"),
            "--topic", LEFT, "--out", str(out), "--fuse"]  # fmt: skip
    argv += [a for s in TANK_WATER for a in ("--sensor-set", s)]
    assert cli.main(argv) == 0
    raw, fused = _rows(out), _rows(tmp_path / "poses.fused.csv")
    assert [r["id"] for r in fused] == [r["id"] for r in raw] and len(raw) > 15
    assert [r["timestamp"] for r in fused] == [r["timestamp"] for r in raw]
    assert {r["gate"] for r in fused} <= {"accepted", "rejected"}
    truth = np.array([fake_model.truth[round(float(r["timestamp"]) * 1e6) * 1000] for r in raw])
    raw_error = np.linalg.norm(_poses(raw)[:, :3] - truth[:, :3], axis=1)
    fused_error = np.linalg.norm(_poses(fused)[:, :3] - truth[:, :3], axis=1)
    # The first frame starts the filter from its own pose; from then on the IMU, depth and
    # DVL carry the estimate between the frames (about 2 s apart here).
    assert np.median(fused_error[1:]) < 0.6 * np.median(raw_error[1:])
    std = np.array([float(r["std_z_m"]) for r in fused])
    assert np.all(std[1:] < 0.02)  # the depth sensor pins the height to about a centimetre
    t, tum = read_tum(tmp_path / "poses.fused.tum")
    assert np.allclose(tum, _poses(fused), atol=1e-8) and len(t) == len(fused)


def test_predict_fuse_agrees_with_the_fuse_stage(tank, fake_model, tmp_path) -> None:
    """The same poses through predict --fuse (the bag's topics and /tf_static) and
    through `uwpose fuse` (the ingested tables and metadata.json): the same result."""
    out = tmp_path / "poses.csv"
    bag = tank["raw"] / "bags" / "test"
    sets = [a for s in TANK_WATER for a in ("--sensor-set", s)]
    argv = ["predict", "--checkpoint", "m.onnx", str(bag), "--topic", LEFT, "--out", str(out)]
    assert cli.main([*argv, "--fuse", *sets]) == 0
    raw = _rows(out)
    # The stamps are the bag's, to the nanosecond (a float of the seconds is not: it once
    # put the first frame 152 ns before the IMU sample at its stamp, and the stage's
    # filter then started a frame later than predict's).
    assert all(int(r["timestamp"].replace(".", "")) in fake_model.truth for r in raw)
    truth = np.array([fake_model.truth[round(float(r["timestamp"]) * 1e6) * 1000] for r in raw])
    predictions = tmp_path / "predictions.csv"
    with predictions.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "timestamp", "sequence", *(f"true_{c}" for c in POSE),
                         *(f"pred_{c}" for c in POSE)])  # fmt: skip
        for row, true in zip(raw, truth, strict=True):
            writer.writerow([row["id"], row["timestamp"], "test", *true, *(row[c] for c in POSE)])
    run_fuse(tank["dataset"], predictions, tmp_path / "stage", figures=False)
    stage = _rows(tmp_path / "stage" / "fused.csv")
    online = _poses(_rows(tmp_path / "poses.fused.csv"))
    offline = np.array([[float(r[f"fused_{c}"]) for c in POSE] for r in stage])
    assert np.max(np.abs(online - offline)) < 1e-5
    assert [r["gate"] for r in stage] == [r["gate"] for r in _rows(tmp_path / "poses.fused.csv")]


def test_predict_fuse_refuses_before_the_model_runs(tank, tmp_path, capsys) -> None:
    image = tank["dataset"] / "images"
    argv = ["predict", "--checkpoint", str(tmp_path / "absent.onnx"), "--out",
            str(tmp_path / "p.csv")]  # fmt: skip
    bag = str(tank["raw"] / "bags" / "test")
    cases = [
        ([str(image), "--fuse"], "--fuse: .* is not a bag; fusion needs the bag's IMU topic"),
        ([bag, "--fuse", "--sensor-set", "topics.imu=/nope"], "topics.imu '/nope': no such"),
        ([bag, "--fuse", "--sensor-set", "pressure.salt=1"], "--sensor-set pressure.salt=1"),
        ([bag, "--fuse", "--fuse-set", "smooth=true"], "predict fuses causally"),
        ([bag, "--fuse-set", "smooth=true"], "only with --fuse"),
    ]
    import re

    for extra, message in cases:
        assert cli.main([*argv, *extra]) == 2
        err = capsys.readouterr().err
        assert re.search(message, err), err
        assert not (tmp_path / "p.csv").exists() and not (tmp_path / "p.fused.csv").exists()
