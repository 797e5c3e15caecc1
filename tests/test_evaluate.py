"""`uwpose evaluate` on a tiny real checkpoint and normalised dataset; the plots."""

from __future__ import annotations

import csv
import json
import logging
import shutil
from pathlib import Path

import cv2
import lightning.pytorch
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from scipy.spatial.transform import Rotation

from uwpose import cli, plots
from uwpose.atomic import read_json, write_json
from uwpose.checkpoint import load_model
from uwpose.config import app_config_dir, register_resolvers
from uwpose.data import PoseDataModule
from uwpose.errors import DatasetError
from uwpose.evaluate import run_evaluate
from uwpose.geometry import quat_from_rotation
from uwpose.models import PoseRegressor
from uwpose.normalise import normalise_dataset

CROP = 32
TINY_MODEL = {"backbone": "resnet18", "head": "affine", "feature_dim": 16, "dropout": 0.5}


def _trajectory(n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 10, n)
    positions = np.stack([0.2 * np.cos(t), 0.3 * np.sin(t), 0.05 * t], axis=1)
    # Yaw sweeping through +-180 deg: the plot must unwrap it.
    rotation = Rotation.from_euler("xyz", np.stack([0 * t, 5 * np.sin(t), 40 * t], 1), degrees=True)
    return t, np.concatenate([positions, quat_from_rotation(rotation)], axis=1)


def test_rpy_for_plot_has_no_wrap_jumps():
    _, true = _trajectory(200)
    pred = true.copy()
    pred[:, 3:7] *= -1.0  # same rotations, other hemisphere
    rpy_true, rpy_pred = plots.rpy_for_plot(true[:, 3:7], pred[:, 3:7])
    assert np.max(np.abs(np.diff(rpy_true[:, 2]))) < 5.0
    assert rpy_true[-1, 2] > 360.0  # unwrapped past a full turn
    np.testing.assert_allclose(rpy_pred, rpy_true, atol=1e-6)


def test_write_all_writes_images_and_cdf_csv(tmp_path: Path):
    t, true = _trajectory(60)
    pred = true.copy()
    pred[:, :3] += np.random.default_rng(0).normal(0, 0.01, size=(60, 3))
    errors = np.linalg.norm(pred[:, :3] - true[:, :3], axis=1)
    curves = {"model": (errors, errors * 10), "mean pose": (errors * 3, errors * 30)}
    paths = plots.write_all(tmp_path, t, true, pred, curves, "test", dpi=40)
    for path in paths:
        image = cv2.imread(str(path))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 100
    with open(tmp_path / "error_cdf.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 120
    model_rows = [r for r in rows if r["predictor"] == "model"]
    assert float(model_rows[-1]["fraction"]) == 1.0
    assert float(model_rows[-1]["position_error_m"]) == pytest.approx(errors.max(), rel=1e-5)


# -- evaluate on a real (tiny, untrained) checkpoint ---------------------------------


def _checkpoint(path: Path, normalised: Path, name: str) -> None:
    """A real Lightning checkpoint (Trainer.save_checkpoint) after one training step."""
    torch.manual_seed(0)
    module = PoseDataModule(str(normalised), crop=CROP, batch_size=4, name=name)
    model = PoseRegressor(model=TINY_MODEL, normalisation=module.normalisation())
    trainer = lightning.pytorch.Trainer(
        max_epochs=1,
        limit_train_batches=1,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=str(path.parent),
    )
    trainer.fit(model, datamodule=module)
    trainer.save_checkpoint(str(path))


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> dict[str, Path]:
    from conftest import write_toy_dataset

    work = tmp_path_factory.mktemp("evaluate")
    dataset = write_toy_dataset(
        work / "toy", counts={"train": 10, "val": 3, "test": 7}, size=(48, 40)
    )
    normalised = work / "normalised" / "toy"
    normalise_dataset(dataset, normalised, size=40)
    models = work / "models" / "posenet_resnet18-toy"
    models.mkdir(parents=True)
    _checkpoint(models / "best.ckpt", normalised, "toy")
    summary = models / "train_summary.json"
    write_json(summary, _summary_of(models / "best.ckpt"))
    return {"work": work, "normalised": normalised, "checkpoint": models / "best.ckpt",
            "summary": summary}  # fmt: skip


def _summary_of(checkpoint: Path, **fields) -> dict:
    """What `uwpose train` writes beside a best.ckpt, as far as evaluate checks it."""
    saved = torch.load(checkpoint, weights_only=False)
    return {
        "mlflow_run_id": None,
        "model": "posenet_resnet18",
        "best_epoch": saved["epoch"],
        "dataset_fingerprint": saved["hyper_parameters"]["normalisation"]["source_fingerprint"],
        **fields,
    }


def _cfg(setup: dict[str, Path], out: Path, *extra: str) -> DictConfig:
    register_resolvers()
    overrides = [
        f"checkpoint={setup['checkpoint']}",
        "data.name=toy",
        f"data.root={setup['normalised']}",
        f"out_dir={out}",
        "data.batch_size=3",
        "plots.dpi=30",
        "device=cpu",
        *extra,
    ]
    with initialize_config_dir(str(app_config_dir("evaluate")), version_base="1.3"):
        return compose("evaluate", overrides=overrides)


def test_evaluate_writes_every_output_with_metrics(setup, tmp_path: Path):
    out = tmp_path / "eval"
    result = run_evaluate(_cfg(setup, out))
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        ["metrics.json", "predictions.csv", "true.tum", "pred.tum", "trajectory.png"]
        + ["error_cdf.png", "error_time.png", "error_cdf.csv"]
    )
    saved = read_json(out / "metrics.json")
    assert saved == json.loads(json.dumps(result))
    assert saved["n"] == 7 and saved["model"] == "posenet_resnet18" and saved["split"] == "test"
    assert saved["backbone"] == "resnet18" and saved["mlflow_run_id"] is None
    assert set(saved["position_error_m"]) == {"mean", "median", "rmse", "p75", "p90", "p95", "max"}
    assert set(saved["rpy_error_deg"]) == {"roll", "pitch", "yaw"}
    assert list(saved["accuracy"]) == ["1cm_1deg", "2.5cm_2deg", "5cm_5deg"]
    assert saved["inference_ms_per_image"] > 0
    for baseline in ("mean_pose", "nearest_neighbour"):
        assert saved["baselines"][baseline]["n"] == 7
    stats = read_json(setup["normalised"] / "stats.json")
    assert saved["dataset_fingerprint"] == stats["source_fingerprint"]
    for name in ("trajectory.png", "error_cdf.png", "error_time.png"):
        assert cv2.imread(str(out / name)) is not None


def test_baselines_fitted_once_per_dataset_are_what_evaluate_computes(setup, tmp_path: Path):
    folder = tmp_path / "baselines" / "toy"
    assert cli.main(["baselines", str(setup["normalised"]), "--out", str(folder)]) == 0
    index = read_json(folder / "baselines.json")
    assert index["format"] == "uwpose-baselines" and sorted(index["splits"]) == ["test", "val"]
    assert list(index["splits"]["test"]) == ["mean_pose", "nearest_neighbour", "densevlad"]
    assert index["splits"]["test"]["densevlad"]["inference_ms_per_image"] > 0
    stats = read_json(setup["normalised"] / "stats.json")
    assert index["source_fingerprint"] == stats["source_fingerprint"]
    read = run_evaluate(_cfg(setup, tmp_path / "read", f"baselines.dir={folder}"))["baselines"]
    here = run_evaluate(_cfg(setup, tmp_path / "here"))["baselines"]
    assert list(read) == list(here) == ["mean_pose", "nearest_neighbour", "densevlad"]
    for method in here:  # the same answers, whichever process computed them
        for key in ("position_error_m", "orientation_error_deg"):
            assert read[method][key] == pytest.approx(here[method][key], rel=1e-9)
    with open(tmp_path / "read" / "predictions.csv", newline="") as handle:
        matched = {r["nn_train_id"] for r in csv.DictReader(handle)}
    assert matched and all(m.startswith("train_") for m in matched)


def test_evaluate_refuses_baselines_of_other_data(setup, tmp_path: Path):
    folder = tmp_path / "baselines"
    assert cli.main(["baselines", str(setup["normalised"]), "--out", str(folder)]) == 0
    index = read_json(folder / "baselines.json")
    write_json(folder / "baselines.json", {**index, "source_fingerprint": "other"})
    with pytest.raises(DatasetError, match="field 'source_fingerprint': 'other'.*rerun"):
        run_evaluate(_cfg(setup, tmp_path / "eval", f"baselines.dir={folder}"))
    write_json(folder / "baselines.json", index)
    lines = (folder / "test.csv").read_text().splitlines()
    (folder / "test.csv").write_text("\n".join(lines[:-1]) + "\n")  # one frame short
    with pytest.raises(DatasetError, match=r"test.csv, method 'densevlad': its frame ids"):
        run_evaluate(_cfg(setup, tmp_path / "eval", f"baselines.dir={folder}"))
    assert not (tmp_path / "eval").exists()  # nothing half-written


def test_baselines_verb_names_a_misspelt_setting(setup, tmp_path: Path, capsys):
    out = tmp_path / "baselines"
    args = ["baselines", str(setup["normalised"]), "--out", str(out)]
    assert cli.main([*args, "--set", "densevlad.vocab=8"]) == 2
    assert "densevlad.vocab" in capsys.readouterr().err and not out.exists()


def test_predictions_are_denormalised_with_saved_statistics(setup, tmp_path: Path):
    out = tmp_path / "eval"
    run_evaluate(_cfg(setup, out, "baselines.enabled=false"))
    with open(out / "predictions.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    predicted = np.array([[float(r[f"pred_{c}"]) for c in ("px", "py", "pz")] for r in rows])
    # The same images through the model's forward (normalised output), inverted by hand.
    model = load_model(setup["checkpoint"], torch.device("cpu"))
    module = PoseDataModule(str(setup["normalised"]), crop=CROP)
    images = torch.cat([b["image"] for b in module.split_dataloader("test")])
    with torch.inference_mode():
        normalised = model(images)[0].double().numpy()
    stats = read_json(setup["normalised"] / "stats.json")
    p_min, p_max = np.array(stats["position_min"]), np.array(stats["position_max"])
    np.testing.assert_allclose(predicted, (normalised + 1) * (p_max - p_min) / 2 + p_min, atol=1e-7)
    assert not model.training and stats["counts"]["test"] == len(rows)
    tum = np.loadtxt(out / "pred.tum")
    np.testing.assert_allclose(tum[:, 1:4], predicted, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(tum[:, 4:], axis=1), 1.0, atol=1e-8)


def test_same_numbers_twice_with_dropout_off(setup, tmp_path: Path):
    first = run_evaluate(_cfg(setup, tmp_path / "a", "baselines.enabled=false"))
    second = run_evaluate(_cfg(setup, tmp_path / "b", "baselines.enabled=false"))
    for result in (first, second):
        result.pop("inference_ms_per_image")
    assert first == second
    assert (tmp_path / "a" / "predictions.csv").read_bytes() == (
        tmp_path / "b" / "predictions.csv"
    ).read_bytes()


def test_checkpoint_from_other_statistics_is_refused(setup, tmp_path: Path):
    other = tmp_path / "toy"
    shutil.copytree(setup["normalised"], other)
    stats = read_json(other / "stats.json")
    stats["position_max"] = [v + 0.1 for v in stats["position_max"]]
    write_json(other / "stats.json", stats)
    out = tmp_path / "eval"
    with pytest.raises(ValueError, match=r"normalisation.position_max .* differs from .*stats"):
        run_evaluate(_cfg(setup, out, f"data.root={other}"))
    stats["source_fingerprint"] = "0000"
    write_json(other / "stats.json", stats)
    with pytest.raises(ValueError, match="normalisation.source_fingerprint"):
        run_evaluate(_cfg(setup, out, f"data.root={other}"))
    with pytest.raises(ValueError, match="trained on dataset 'toy', but data.name='tank1'"):
        run_evaluate(_cfg(setup, out, "data.name=tank1", f"data.root={setup['normalised']}"))
    assert not out.exists()


def test_corrupt_checkpoint_is_a_clear_error(setup, tmp_path: Path):
    broken = tmp_path / "best.ckpt"
    broken.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=f"checkpoint {broken}: cannot load it"):
        run_evaluate(_cfg(setup, tmp_path / "eval", f"checkpoint={broken}"))


def test_nan_prediction_is_an_error_and_leaves_no_output(setup, tmp_path: Path):
    checkpoint = torch.load(setup["checkpoint"], weights_only=False)
    weight = next(k for k in checkpoint["state_dict"] if k.endswith("position.weight"))
    checkpoint["state_dict"][weight][0, 0] = float("nan")
    broken = tmp_path / "broken.ckpt"
    torch.save(checkpoint, broken)
    out = tmp_path / "eval"
    with pytest.raises(ValueError, match=r"7 of 7 predictions are not finite \(first at id test_"):
        run_evaluate(_cfg(setup, out, f"checkpoint={broken}", f"train_summary={setup['summary']}"))
    assert not out.exists()


def test_metrics_and_artifacts_go_into_the_training_run(setup, tmp_path: Path, monkeypatch):
    import mlflow

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    mlflow.set_tracking_uri(uri)
    # Artifacts in tmp_path: MLflow's default artifact root is ./mlruns of the cwd.
    mlflow.create_experiment("evaluate-test", artifact_location=str(tmp_path / "artifacts"))
    mlflow.set_experiment("evaluate-test")
    with mlflow.start_run(run_name="posenet_resnet18-toy") as run:
        mlflow.log_metric("val_position_median_m", 0.5)
    models = tmp_path / "models" / "posenet_resnet18-toy"
    models.mkdir(parents=True)
    shutil.copy2(setup["checkpoint"], models / "best.ckpt")
    summary = _summary_of(models / "best.ckpt", mlflow_run_id=run.info.run_id, tracking_uri=uri)
    write_json(models / "train_summary.json", {**summary, "dataset": "toy", "beta": 30})
    out = tmp_path / "eval"
    result = run_evaluate(_cfg(setup, out, f"checkpoint={models / 'best.ckpt'}"))
    assert result["mlflow_run_id"] == run.info.run_id and result["beta"] == 30
    logged = mlflow.tracking.MlflowClient(uri).get_run(run.info.run_id)
    metrics = logged.data.metrics
    assert metrics["test_position_error_m_median"] == pytest.approx(
        result["position_error_m"]["median"]
    )
    assert "test_baseline_nearest_neighbour_position_error_m_median" in metrics
    assert "test_accuracy_5cm_5deg" in metrics and metrics["val_position_median_m"] == 0.5
    artifacts = {
        a.path
        for a in mlflow.tracking.MlflowClient(uri).list_artifacts(run.info.run_id, "evaluate/test")
    }
    assert "evaluate/test/trajectory.png" in artifacts and "evaluate/test/metrics.json" in artifacts
    assert read_json(out / "metrics.json")["mlflow_tracking_uri"] == uri
    assert (tmp_path / "artifacts" / run.info.run_id / "artifacts" / "evaluate" / "test").is_dir()
    write_json(models / "train_summary.json", {**summary, "mlflow_run_id": "0" * 32})
    with pytest.raises(ValueError, match="field 'mlflow_run_id': run '0+' not found"):
        run_evaluate(_cfg(setup, tmp_path / "eval2", f"checkpoint={models / 'best.ckpt'}"))
    assert not (tmp_path / "eval2").exists()


def test_a_checkpoint_without_its_summary_is_refused_unless_allowed(setup, tmp_path, caplog):
    alone = tmp_path / "killed" / "best.ckpt"  # what a run killed before its end leaves
    alone.parent.mkdir()
    shutil.copy2(setup["checkpoint"], alone)
    out = tmp_path / "eval"
    with pytest.raises(ValueError) as info:
        run_evaluate(_cfg(setup, out, f"checkpoint={alone}"))
    assert str(info.value) == (
        f"{alone.parent / 'train_summary.json'}: file not found; {alone} has no training summary "
        "(a run stopped before it finished leaves none): finish it with `uwpose train ... "
        "resume=auto`, or pass allow_missing_summary=true to evaluate it anyway (not logged to "
        "MLflow)"
    )
    assert not out.exists()
    result = run_evaluate(_cfg(setup, out, f"checkpoint={alone}", "allow_missing_summary=true"))
    assert result["n"] == 7 and result["mlflow_run_id"] is None
    warnings = [r.getMessage() for r in caplog.records
                if r.name == "uwpose.evaluate" and r.levelno == logging.WARNING]  # fmt: skip
    assert len(warnings) == 2 and warnings[0].startswith("allow_missing_summary: ")
    assert warnings[1].endswith("metrics not logged to MLflow")


@pytest.mark.parametrize(
    ("fields", "problem"),
    [
        (
            {"best_epoch": 7},
            "best_epoch is 7 but the checkpoint was saved at epoch 1: they come "
            "from different runs",
        ),
        (
            {"dataset_fingerprint": "0123456789abcdef"},
            "dataset_fingerprint is 0123456789abcdef but the checkpoint was trained on ",
        ),
    ],  # fmt: skip
    ids=["epoch", "dataset"],
)
def test_a_summary_of_another_run_is_refused(setup, tmp_path, fields, problem):
    models = tmp_path / "models"
    models.mkdir()
    shutil.copy2(setup["checkpoint"], models / "best.ckpt")
    write_json(models / "train_summary.json", _summary_of(models / "best.ckpt", **fields))
    out = tmp_path / "eval"
    with pytest.raises(ValueError) as info:
        run_evaluate(_cfg(setup, out, f"checkpoint={models / 'best.ckpt'}"))
    assert str(info.value).startswith(f"{models / 'train_summary.json'}: {problem}")
    assert "allow_missing_summary=true" in str(info.value) and not out.exists()


def test_an_unwritable_out_dir_is_refused_before_any_metric(setup, tmp_path, monkeypatch):
    import uwpose.evaluate

    def never(*args, **kwargs):
        raise AssertionError("predicted before checking out_dir")

    monkeypatch.setattr(uwpose.evaluate, "predict_split", never)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(OSError) as info:
        run_evaluate(_cfg(setup, blocker / "eval"))
    assert str(info.value) == (
        f"out_dir {blocker / 'eval'}: cannot create it, {blocker} is not a writable directory"
    )


def test_cli_evaluate_is_a_hydra_app_with_one_line_errors(setup, tmp_path, monkeypatch, capsys):
    from uwpose.cli import main

    monkeypatch.setattr("sys.argv", ["uwpose"])  # cli.main rewrites it for Hydra
    common = [
        "data.name=toy",
        f"data.root={setup['normalised']}",
        "data.batch_size=4",
        "plots.dpi=30",
        f"hydra.run.dir={tmp_path / 'hydra'}",
    ]
    out = tmp_path / "eval"
    assert main(["evaluate", f"checkpoint={setup['checkpoint']}", f"out_dir={out}", *common]) == 0
    summary = "posenet_resnet18 on toy/test (n=7): position mean"
    assert summary in (tmp_path / "hydra" / "evaluate.log").read_text()  # Hydra's run log
    assert summary in capsys.readouterr().out  # and Hydra's console
    assert (out / "metrics.json").is_file()
    missing = tmp_path / "nothing.ckpt"
    code = main(["evaluate", f"checkpoint={missing}", f"out_dir={tmp_path / 'x'}", *common])
    assert code == 2
    assert capsys.readouterr().err.strip() == (
        f"uwpose evaluate: error: checkpoint {missing}: file not found"
    )
    assert not (tmp_path / "x").exists()
    assert main(["evaluate", *common]) == 2
    assert capsys.readouterr().err.strip() == (
        "uwpose evaluate: error: missing required setting checkpoint (pass checkpoint=...)"
    )


def test_one_multirun_evaluates_each_pass_into_its_folder(setup, tmp_path, monkeypatch, capsys):
    """What the DVC stage runs: both held-out passes in one process; a split the dataset
    lacks gets a metrics.json saying so where skip_missing_split lists it, else an error."""
    from uwpose.cli import main

    monkeypatch.setattr("sys.argv", ["uwpose"])
    common = [
        f"checkpoint={setup['checkpoint']}",
        "data.name=toy",
        f"data.root={setup['normalised']}",
        "plots.dpi=30",
        f"out_dirs.test={tmp_path / 'eval'}",
        f"out_dirs.unexplored={tmp_path / 'eval-unexplored'}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    args = ["evaluate", "-m", *common, "split=test,unexplored", "skip_missing_split=[unexplored]"]
    assert main(args) == 0
    test = read_json(tmp_path / "eval" / "posenet_resnet18-toy" / "metrics.json")
    unexplored = read_json(tmp_path / "eval-unexplored" / "posenet_resnet18-toy" / "metrics.json")
    assert (test["split"], test["n"]) == ("test", 7)
    assert (unexplored["split"], unexplored["n"]) == ("unexplored", 0)
    assert "has no 'unexplored' rows" in unexplored["skipped"]
    capsys.readouterr()
    code = main(["evaluate", *common, "split=unexplored", "skip_missing_split=[val]"])
    assert code == 2
    assert "split 'unexplored' is empty" in capsys.readouterr().err
    code = main(["evaluate", *common, "split=test", "skip_missing_split=maybe"])
    assert code == 2
    assert "skip_missing_split: expected true, false or a list of splits, got 'maybe'" in (
        capsys.readouterr().err
    )


def test_evos_ape_on_the_tum_files_matches_metrics_json(setup, tmp_path: Path):
    """The trajectories evaluate writes for evo, read back by evo itself: its APE (no
    alignment, the default of `evo_ape`) gives the position and rotation statistics of
    metrics.json, so uwpose's numbers and the field's tool agree."""
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.tools import file_interface

    out = tmp_path / "eval"
    result = run_evaluate(_cfg(setup, out))
    reference = file_interface.read_tum_trajectory_file(str(out / "true.tum"))
    estimate = file_interface.read_tum_trajectory_file(str(out / "pred.tum"))
    reference, estimate = sync.associate_trajectories(reference, estimate, max_diff=1e-6)
    assert reference.num_poses == estimate.num_poses == result["n"] == 7
    for relation, ours in (
        (evo_metrics.PoseRelation.translation_part, result["position_error_m"]),
        (evo_metrics.PoseRelation.rotation_angle_deg, result["orientation_error_deg"]),
    ):
        ape = evo_metrics.APE(relation)
        ape.process_data((reference, estimate))
        theirs = ape.get_all_statistics()
        for key in ("mean", "median", "rmse", "max"):
            assert ours[key] == pytest.approx(theirs[key], rel=1e-6, abs=1e-7), (relation, key)


def test_a_split_of_several_passes_gets_one_trajectory_per_pass(setup, tmp_path: Path):
    """Passes of one split may share stamps (two dives both starting at 0 s): the split's
    true.tum / pred.tum would let evo pair poses across passes, so each pass gets its own."""
    from evo.tools import file_interface

    normalised = tmp_path / "normalised" / "toy"
    shutil.copytree(setup["normalised"], normalised)
    frames_csv = normalised / "test" / "frames.csv"
    with open(frames_csv, newline="", encoding="utf-8") as handle:
        frames = list(csv.DictReader(handle))
    for i, frame in enumerate(frames):  # dive 1 (rows 0-3) and dive/2 (rows 4-6), both from 0 s
        frame["sequence"], frame["timestamp"] = ("dive 1", f"{i:.1f}") if i < 4 else (
            "dive/2", f"{i - 4:.1f}")  # fmt: skip
    with open(frames_csv, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(frames[0]))
        writer.writeheader()
        writer.writerows(frames)
    out = tmp_path / "eval"
    run_evaluate(_cfg(setup, out, f"data.root={normalised}"))
    assert sorted(p.name for p in (out / "sequences").iterdir()) == [
        "dive_1.pred.tum", "dive_1.true.tum", "dive_2.pred.tum", "dive_2.true.tum"]  # fmt: skip
    truth = np.load(normalised / "test" / "poses.npy")
    for name, rows in (("dive_1", slice(0, 4)), ("dive_2", slice(4, 7))):
        trajectory = file_interface.read_tum_trajectory_file(
            str(out / "sequences" / f"{name}.true.tum")
        )
        np.testing.assert_allclose(trajectory.positions_xyz, truth[rows, :3], atol=1e-8)
    run_evaluate(_cfg(setup, tmp_path / "one"))  # one pass: no sequences folder
    assert not (tmp_path / "one" / "sequences").exists()


def test_evaluation_loader_reads_every_row_once_in_order_leaving_the_global_rng(setup):
    from uwpose.data import split_loader
    from uwpose.errors import ConfigError
    from uwpose.normalised import load_normalised

    data = load_normalised(setup["normalised"])
    torch.manual_seed(5)
    expected_draw = torch.rand(1)
    torch.manual_seed(5)
    rows = [i for batch in split_loader(data, "test", 32, 3) for i in batch["index"].tolist()]
    assert rows == list(range(7))  # 7 test rows, batches of 3, 3, 1
    assert torch.equal(torch.rand(1), expected_draw)
    with pytest.raises(ConfigError, match="data.batch_size: expected a positive integer, got 0"):
        split_loader(data, "test", 32, 0)
    with pytest.raises(ConfigError, match="data.crop: expected 1 to the stored image size 40"):
        split_loader(data, "test", 41, 4)
