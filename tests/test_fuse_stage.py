"""`uwpose fuse`: a split's predictions fused with the dataset's sensor tables.

The dataset is a toy one (conftest) with sensor tables sampled from the analytic helix
of tests/fusion_truth.py (IMU 100 Hz, depth and DVL 10 Hz, as the built-in recordings),
and the predictions.csv files are written here: the true camera poses of the helix plus
seeded noise and gross outliers, with and without the pred_std_* columns.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import write_toy_dataset
from fusion_truth import EXTRINSICS, Helix, Noise, record
from uwpose import cli
from uwpose.atomic import read_json, write_json
from uwpose.dataset import SensorTable, load_dataset, write_dataset
from uwpose.errors import DatasetError, InputNotFoundError, RecordingError
from uwpose.fuse_stage import (
    STD_COLUMNS,
    pose_residuals,
    read_predictions,
    residual_covariance,
    run_fuse,
)
from uwpose.trajectory_io import read_tum

T0_NS = 1_700_000_000_000_000_000  # a bag's clock: seconds since 1970
HELIX = Helix()
POSE = ("px", "py", "pz", "qw", "qx", "qy", "qz")


def _table(kind: str, t: np.ndarray, values: np.ndarray) -> SensorTable:
    return SensorTable(kind, T0_NS + np.round(t * 1e9).astype(np.int64), values)


def _sensor_tables(duration: float, seed: int) -> tuple[dict[str, SensorTable], np.ndarray]:
    rec = record(HELIX, duration, Noise(seed=seed, dvl=0.002), imu_rate=100.0,
                 depth_rate=10.0, dvl_rate=10.0, camera_rate=10.0)  # fmt: skip
    tables = {
        "imu": _table("imu", rec.imu.t, np.concatenate([rec.imu.gyro, rec.imu.accel], axis=1)),
        "depth": _table("depth", rec.depth.t, rec.depth.z[:, None]),
        "dvl": _table("dvl", rec.dvl.t, rec.dvl.velocity),
    }
    return tables, rec.poses.t


def _extrinsic(position: np.ndarray, quaternion: np.ndarray) -> dict[str, list[float]]:
    return {"position": [float(v) for v in position], "quaternion": [float(v) for v in quaternion]}


@pytest.fixture(scope="module")
def helix(tmp_path_factory) -> dict[str, object]:
    """A dataset whose test (20 s) and val (10 s) sequences carry helix sensor tables."""
    root = write_toy_dataset(tmp_path_factory.mktemp("fuse") / "helix")
    dataset = load_dataset(root)
    test, t_test = _sensor_tables(20.0, seed=1)
    val, t_val = _sensor_tables(10.0, seed=2)
    extrinsics = {
        "T_body_camera": _extrinsic(EXTRINSICS.camera_position, EXTRINSICS.camera_quaternion),
        "T_body_depth": _extrinsic(EXTRINSICS.depth_lever_arm, np.array([1.0, 0, 0, 0])),
        "T_body_dvl": _extrinsic(EXTRINSICS.dvl_lever_arm, EXTRINSICS.dvl_quaternion),
    }
    metadata = dict(dataset.metadata, sensors={"body_frame": "helix", "extrinsics": extrinsics})
    write_dataset(root, dataset.manifest, metadata, {"test": test, "val": val})
    return {"root": root, "t_test": t_test, "t_val": t_val}


def _truth(t: np.ndarray) -> np.ndarray:
    centres, r_wc = HELIX.camera(t)
    q = Rotation.from_matrix(r_wc).as_quat(scalar_first=True)
    return np.concatenate([centres, np.where(q[:, :1] < 0, -q, q)], axis=1)


def _noisy(truth: np.ndarray, seed: int, outliers: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Truth with 3 cm and 1 deg of noise (left perturbation) and a fraction of 0.5 m,
    15 deg outliers; returns the poses and the outlier mask."""
    rng = np.random.default_rng(seed)
    n = len(truth)
    bad = rng.random(n) < outliers
    dp = 0.03 * rng.standard_normal((n, 3))
    eps = math.radians(1.0) * rng.standard_normal((n, 3))
    dp[bad] += 0.5 * rng.choice([-1, 1], size=(int(bad.sum()), 3))
    eps[bad] += math.radians(15.0)
    r = Rotation.from_rotvec(eps) * Rotation.from_quat(truth[:, 3:], scalar_first=True)
    return np.concatenate([truth[:, :3] + dp, r.as_quat(scalar_first=True)], axis=1), bad


def write_predictions(
    path: Path,
    t: np.ndarray,
    truth: np.ndarray,
    pred: np.ndarray,
    std: np.ndarray | None = None,
    sequence: str = "test",
) -> Path:
    """A predictions.csv as evaluate writes it (+ the uncertainty head's pred_std_*)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ["id", "timestamp", "sequence", *(f"true_{c}" for c in POSE)]
    header += [*(f"pred_{c}" for c in POSE), "position_error_m", "orientation_error_deg"]
    header += list(STD_COLUMNS) if std is not None else []
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for i in range(len(t)):
            stamp = f"{(T0_NS + round(t[i] * 1e9)) / 1e9:.9f}"
            row = [f"{sequence}_{i:06d}", stamp, sequence, *truth[i], *pred[i], 0.0, 0.0]
            writer.writerow(row + (list(std[i]) if std is not None else []))
    return path


@pytest.fixture(scope="module")
def runs(helix, tmp_path_factory) -> dict[str, object]:
    """Test predictions with 5 % outliers and validation predictions without, fused."""
    tmp = tmp_path_factory.mktemp("runs")
    truth = _truth(helix["t_test"])
    # Seed 8: a typical first pose (the filter starts from it; docs/fusion.md, Limits).
    pred, bad = _noisy(truth, seed=8, outliers=0.05)
    test = write_predictions(tmp / "eval" / "predictions.csv", helix["t_test"], truth, pred)
    write_json(tmp / "eval" / "metrics.json", {"model": "toy_model", "split": "test"})
    val_truth = _truth(helix["t_val"])
    val = write_predictions(tmp / "val.csv", helix["t_val"], val_truth,
                            _noisy(val_truth, seed=4)[0], sequence="val")  # fmt: skip
    causal = run_fuse(helix["root"], test, tmp / "causal", val_predictions=val)
    smooth = run_fuse(helix["root"], test, tmp / "smooth", val_predictions=val, smooth=True,
                      figures=False)  # fmt: skip
    return {"tmp": tmp, "test": test, "val": val, "bad": bad, "truth": truth,
            "causal": causal, "smooth": smooth}  # fmt: skip


def test_fused_poses_beat_the_raw_ones_and_gate_the_outliers(runs) -> None:
    result = runs["causal"]
    raw, fused = result["raw"], result["fused"]
    assert result["n"] == result["n_fused"] == len(runs["truth"]) and result["model"] == "toy_model"
    assert result["estimate"] == "filtered" and result["split"] == "test"
    # 3 cm, 1 deg poses at 10 Hz with a good IMU, depth and DVL: well below the raw error.
    for key in ("position_error_m", "orientation_error_deg"):
        assert fused[key]["median"] < 0.3 * raw[key]["median"]
        assert fused[key]["p90"] < 0.3 * raw[key]["p90"]
    change = result["change_percent"]["position_error_m"]
    assert change["median"] < -70 and change["p90"] < -70
    assert change["median"] == pytest.approx(
        100 * (fused["position_error_m"]["median"] / raw["position_error_m"]["median"] - 1)
    )
    # Every 0.5 m outlier is gated, and few good poses with it.
    rows = list(csv.DictReader((runs["tmp"] / "causal" / "fused.csv").open()))
    gate = np.array([row["gate"] for row in rows])
    bad = runs["bad"]
    assert np.all(gate[bad] == "rejected") and (gate[~bad] == "rejected").sum() <= 3
    assert result["gated"]["pose"] == int((gate == "rejected").sum())
    assert bad.sum() >= 4 and result["counts"]["depth"]["rejected"] <= 3
    assert result["counts"]["depth"]["used"] > 190 and result["counts"]["dvl"]["used"] > 190


def test_the_covariance_of_the_validation_residuals_is_used(runs) -> None:
    source = runs["causal"]["covariance"]
    assert source["source"] == "validation residuals" and source["n"] == 100
    # The validation noise was 3 cm and 1 deg per axis.
    assert np.allclose(source["position_std_m"], 0.03, rtol=0.25)
    assert np.allclose(source["orientation_std_deg"], 1.0, rtol=0.25)


def test_fused_csv_tum_and_figures(runs) -> None:
    out = runs["tmp"] / "causal"
    rows = list(csv.DictReader((out / "fused.csv").open()))
    assert len(rows) == len(runs["truth"])
    for key in ("fused_qw", "fused_std_x_m", "fused_position_error_m", "raw_orientation_error_deg"):
        assert key in rows[0]
    fused = np.array([[float(row[f"fused_{c}"]) for c in POSE] for row in rows])
    err = np.linalg.norm(fused[:, :3] - runs["truth"][:, :3], axis=1)
    assert np.allclose(err, [float(row["fused_position_error_m"]) for row in rows], atol=1e-8)
    assert np.median(err) == pytest.approx(runs["causal"]["fused"]["position_error_m"]["median"])
    # The fused standard deviations are those of a filter far better than 3 cm.
    assert 0.001 < np.median([float(row["fused_std_x_m"]) for row in rows]) < 0.03
    t, poses = read_tum(out / "fused.tum")
    assert np.allclose(poses, fused, atol=1e-8) and len(t) == len(rows)
    t_true, true = read_tum(out / "true.tum")
    assert np.allclose(true, runs["truth"], atol=1e-8) and np.array_equal(t, t_true)
    png = out / "trajectory-test.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert read_json(out / "metrics.json") == runs["causal"]


def test_smoothing_lowers_the_error_further(runs) -> None:
    smooth = runs["smooth"]
    assert smooth["smooth"] is True and smooth["estimate"] == "smoothed"
    assert smooth["filtered"] == runs["causal"]["fused"]  # the same causal pass inside
    # The causal filter starts from the first pose alone (6 cm, 1.5 deg off); the smoother
    # carries the later poses back to it, and each frame sees the poses after it.
    fused, filtered = smooth["fused"], smooth["filtered"]
    for key in ("position_error_m", "orientation_error_deg"):
        assert fused[key]["max"] < 0.5 * filtered[key]["max"]
        assert fused[key]["median"] < filtered[key]["median"]


def test_predicted_standard_deviations_are_used(helix, tmp_path: Path) -> None:
    """A model that flags its outliers with a large std: without any gate, the fused
    poses keep clear of the outliers only when the per-row std is read."""
    t = helix["t_test"]
    truth = _truth(t)
    pred, bad = _noisy(truth, seed=9, outliers=0.1)
    std = np.where(bad[:, None], [1.0, 1.0, 1.0, 30.0, 30.0, 30.0], [0.03] * 3 + [1.0] * 3)
    ungated = ["pose.gate_probability=null", "pose.position_std=0.03"]
    flagged = write_predictions(tmp_path / "flagged.csv", t, truth, pred, std=std)
    with_std = run_fuse(helix["root"], flagged, tmp_path / "a", overrides=ungated, figures=False)
    assert with_std["covariance"]["source"] == "predicted" and with_std["gated"]["pose"] == 0
    plain = write_predictions(tmp_path / "plain.csv", t, truth, pred)
    without = run_fuse(helix["root"], plain, tmp_path / "b", overrides=ungated, figures=False)
    assert without["covariance"]["source"] == "conf/fuse/default.yaml"
    for key in ("position_error_m", "orientation_error_deg"):
        assert with_std["fused"][key]["median"] < 0.5 * without["fused"][key]["median"]
        assert with_std["fused"][key]["p90"] < 0.5 * without["fused"][key]["p90"]


def test_without_a_covariance_source_the_settings_apply(helix, tmp_path: Path) -> None:
    t = helix["t_test"]
    truth = _truth(t)
    path = write_predictions(tmp_path / "p.csv", t, truth, _noisy(truth, seed=6)[0])
    result = run_fuse(
        helix["root"], path, tmp_path / "out", overrides=["pose.position_std=0.03"], figures=False
    )
    assert result["covariance"] == {
        "source": "conf/fuse/default.yaml",
        "position_std_m": 0.03,
        "orientation_std_deg": 1.0,
    }
    assert result["model"] is None and result["split"] is None  # no metrics.json beside it


def test_residuals_follow_the_left_perturbation_convention(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    truth = _truth(np.linspace(0, 20, 40))
    dp, eps = 0.02 * rng.standard_normal((40, 3)), 0.05 * rng.standard_normal((40, 3))
    r_pred = Rotation.from_rotvec(eps) * Rotation.from_quat(truth[:, 3:], scalar_first=True)
    pred = np.concatenate([truth[:, :3] + dp, r_pred.as_quat(scalar_first=True)], axis=1)
    r = pose_residuals(truth, pred)
    assert np.allclose(r, np.concatenate([dp, eps], axis=1), atol=1e-12)
    path = write_predictions(tmp_path / "p.csv", np.arange(40.0), truth, pred)
    cov = residual_covariance(read_predictions(path))
    reference = np.einsum("ni,nj->ij", r, r) / 40  # second moment about zero
    assert np.allclose(cov, reference, atol=1e-12)


def test_a_dataset_without_sensors_or_a_skipped_split_is_skipped(tmp_path: Path) -> None:
    plain = write_toy_dataset(tmp_path / "plain")
    truth = _truth(np.arange(0.0, 2.0, 0.1))
    path = write_predictions(tmp_path / "p.csv", np.arange(0.0, 2.0, 0.1), truth, truth)
    result = run_fuse(plain, path, tmp_path / "out")
    assert result["n"] == 0 and "has no sensor tables" in result["skipped"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["metrics.json"]
    evaluation = tmp_path / "eval-unexplored" / "m-plain"
    write_json(evaluation / "metrics.json", {"n": 0, "skipped": "no 'unexplored' rows"})
    result = run_fuse(plain, evaluation / "predictions.csv", tmp_path / "out2")
    assert "evaluate skipped this split (no 'unexplored' rows)" in result["skipped"]
    with pytest.raises(InputNotFoundError, match="predictions not found"):
        run_fuse(plain, tmp_path / "nothing" / "predictions.csv", tmp_path / "out3")


def _rewrite(path: Path, line: int, field: str, value: str) -> None:
    rows = list(csv.reader(path.open()))
    rows[line - 1][rows[0].index(field)] = value
    with path.open("w", newline="") as handle:
        csv.writer(handle).writerows(rows)


def test_bad_input_names_the_file_and_field_and_writes_nothing(helix, tmp_path: Path) -> None:
    t = helix["t_test"][:30]
    truth = _truth(t)
    out = tmp_path / "out"

    def fails(path: Path, error: type[Exception], match: str, root: Path = helix["root"]) -> None:
        with pytest.raises(error, match=match):
            run_fuse(root, path, out, figures=False)
        assert not out.exists()

    other = write_predictions(tmp_path / "other.csv", t, truth, truth, sequence="unexplored")
    fails(other, DatasetError, r"metadata.json, field 'sensors.tables': no sensor tables for "
          r"sequence 'unexplored' \(has: test, val\)")  # fmt: skip
    back = write_predictions(tmp_path / "back.csv", t, truth, truth)
    _rewrite(back, 6, "timestamp", f"{T0_NS / 1e9:.9f}")
    fails(back, DatasetError, r"back.csv: line 6, field 'timestamp': .* does not come after")
    nan = write_predictions(tmp_path / "nan.csv", t, truth, truth)
    _rewrite(nan, 4, "pred_py", "nan")
    fails(nan, DatasetError, r"nan.csv: line 4, field 'pred_py': expected a finite number")
    half = write_predictions(tmp_path / "half.csv", t, truth, truth, std=np.ones((30, 6)))
    rows = [row[:-1] for row in csv.reader(half.open())]
    with half.open("w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    fails(half, DatasetError, r"half.csv: has .* but not \['pred_std_rz_deg'\]: all six or none")
    early = write_predictions(tmp_path / "early.csv", t + 25.0, truth, truth)  # after the IMU
    fails(early, RecordingError, r"sequence 'test' of .*early.csv with the sensors of .*"
          r"sensors/test: imu.t: no IMU sample between")  # fmt: skip
    # A dataset whose IMU table is gone.
    broken = tmp_path / "broken"
    import shutil

    shutil.copytree(helix["root"], broken)
    (broken / "sensors" / "test" / "imu.csv").unlink()
    good = write_predictions(tmp_path / "good.csv", t, truth, truth)
    fails(good, DatasetError, r"sensors/test/imu.csv: sensor table not found", root=broken)


def test_the_verb_runs_from_the_command_line(helix, tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["fuse", "--help"])
    assert "--val-predictions" in capsys.readouterr().out
    t = helix["t_test"][:50]
    truth = _truth(t)
    path = write_predictions(tmp_path / "p.csv", t, truth, _noisy(truth, seed=7)[0])
    args = ["fuse", str(helix["root"]), "--predictions", str(path), "--out", str(tmp_path / "o")]
    assert cli.main([*args, "--smooth", "--set", "dvl.gate_probability=null"]) == 0
    metrics = read_json(tmp_path / "o" / "metrics.json")
    assert metrics["smooth"] is True and metrics["gate_probability"]["dvl"] is None
    assert cli.main([*args, "--set", "pose.nope=1"]) == 2
    assert "--set pose.nope: unknown key" in capsys.readouterr().err


def test_the_report_shows_fused_beside_raw(runs, tmp_path: Path) -> None:
    from uwpose.report import write_report

    fuse_dir, extra_dir = tmp_path / "fuse", tmp_path / "fuse-unexplored"
    (fuse_dir / "posenet_googlenet-tank1").mkdir(parents=True)
    write_json(fuse_dir / "posenet_googlenet-tank1" / "metrics.json", runs["causal"])
    skipped = {"n": 0, "skipped": "data/datasets/tank1/metadata.json has no sensor tables"}
    write_json(extra_dir / "posenet_googlenet-tank1" / "metrics.json", skipped)
    out = tmp_path / "results.md"
    write_report(tmp_path / "eval", out, datasets=["tank1", "tank2"],
                 models=["posenet_googlenet"], fuse_dirs=(fuse_dir, extra_dir))  # fmt: skip
    text = out.read_text()
    section = text.split("## Fusion with the vehicle's sensors")[1].split("\n## ")[0]
    row = next(line for line in section.splitlines() if line.startswith("| Tank 1 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    raw, fused = runs["causal"]["raw"], runs["causal"]["fused"]
    assert cells[2] == f"{raw['position_error_m']['median']:.3g} m, " + (
        f"{raw['orientation_error_deg']['median']:.3g}°"
    )
    assert cells[3].startswith(f"{fused['position_error_m']['median']:.3g} m")
    change = runs["causal"]["change_percent"]
    p90 = (change["position_error_m"]["p90"], change["orientation_error_deg"]["p90"])
    assert cells[4] == f"{p90[0]:+.0f} % / {p90[1]:+.0f} %" and p90[0] < 0
    assert cells[5].startswith("no sensors") and "Tank 2" not in section
    # Without fusion folders the section is left out.
    write_report(tmp_path / "eval", out, datasets=["tank1"], models=["posenet_googlenet"])
    assert "## Fusion" not in out.read_text()


def test_a_gross_first_pose_is_not_a_start(helix, tmp_path: Path) -> None:
    """The filter starts from a pose: one 0.5 m and 26 deg off would start it wrong, and
    the gate would then reject the good poses after it. pose.start_check skips it."""
    t = helix["t_test"]
    truth = _truth(t)
    pred, _ = _noisy(truth, seed=8)
    pred[0] = _noisy(truth[:1], seed=1, outliers=1.0)[0][0]
    path = write_predictions(tmp_path / "p.csv", t, truth, pred)
    checked = run_fuse(helix["root"], path, tmp_path / "a", figures=False)
    unchecked = run_fuse(helix["root"], path, tmp_path / "b", overrides=["pose.start_check=0"],
                         figures=False)  # fmt: skip
    assert checked["n_fused"] == len(t) - 1 and checked["counts"]["pose"]["skipped"] == 1
    assert unchecked["n_fused"] == len(t)
    assert checked["gated"]["pose"] <= 2 < 20 < unchecked["gated"]["pose"]
    gate = [row["gate"] for row in csv.DictReader((tmp_path / "a" / "fused.csv").open())]
    assert gate[0] == "unfused" and gate[1] == "accepted"
    for key in ("position_error_m", "orientation_error_deg"):
        assert checked["fused"][key]["p90"] < 0.3 * checked["raw"][key]["p90"]
        assert checked["fused"][key]["p90"] < 0.5 * unchecked["fused"][key]["p90"]


def test_a_run_of_rejections_does_not_lock_the_filter_out(helix, tmp_path: Path) -> None:
    """Started sure the vehicle stands still (velocity std 1 cm/s) while it moves at
    0.6 m/s, the filter rejects the DVL, drifts, then rejects the poses and the depth too:
    it never recovers. max_rejected_run forces a reading past the gate after a run of
    rejections, and the filter comes back."""
    t = helix["t_test"]
    truth = _truth(t)
    path = write_predictions(tmp_path / "p.csv", t, truth, _noisy(truth, seed=8)[0])
    wrong = ["initial.velocity_std=0.01", "pose.position_std=0.03"]
    never = [f"{s}.max_rejected_run=0" for s in ("pose", "depth", "dvl")]
    locked = run_fuse(helix["root"], path, tmp_path / "a", overrides=[*wrong, *never],
                      figures=False)  # fmt: skip
    assert locked["gated"]["pose"] > 150 and locked["forced"] == {"pose": 0, "depth": 0, "dvl": 0}
    assert locked["fused"]["position_error_m"]["median"] > 1.0  # metres: lost
    back = run_fuse(helix["root"], path, tmp_path / "b", overrides=wrong, figures=False)
    assert back["forced"]["dvl"] >= 1 and back["gated"]["pose"] < 40
    assert (
        back["fused"]["position_error_m"]["median"]
        < 0.3 * back["raw"]["position_error_m"]["median"]
    )
    gate = [row["gate"] for row in csv.DictReader((tmp_path / "b" / "fused.csv").open())]
    assert gate.count("forced") == back["forced"]["pose"] and gate[-1] == "accepted"
