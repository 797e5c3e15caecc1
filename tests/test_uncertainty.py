"""Predicted uncertainty: the variance layer, its loss, the validation scaling, the
calibration metrics, and evaluate's columns and files on a tiny real checkpoint."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import lightning.pytorch
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from scipy.spatial.transform import Rotation
from scipy.stats import multivariate_normal

from uwpose import calibration
from uwpose.atomic import read_json, write_json
from uwpose.config import app_config_dir, register_resolvers
from uwpose.data import PoseDataModule
from uwpose.errors import ConfigError
from uwpose.evaluate import mlflow_metrics, run_evaluate
from uwpose.models import PoseRegressor
from uwpose.models.heads import HEADS
from uwpose.models.network import ModelConfig
from uwpose.models.uncertainty import (
    LOG_VARIANCE_RANGE,
    VarianceHead,
    calibrated_log_variance,
    fit_log_affine,
    fit_variance_scales,
    log_affine_vectors,
    pose_residuals,
    rotation_residual,
    uncertainty_settings,
    variance_nll,
)
from uwpose.normalise import normalise_dataset
from uwpose.report import calibration_lines, load_results

NORM = {
    "position_min": [0.0, -1.0, 0.0],
    "position_max": [1.0, 1.0, 0.4],
    "image_mean": [0.5, 0.5, 0.5],
    "image_std": [0.2, 0.2, 0.2],
    "crop": 32,
    "image_size": 32,
    "dataset": "toy",
    "source_fingerprint": "f",
}
# The setup checkpoint's constant-std baseline (m^2, rad^2), as training would store it.
CONSTANT_VARIANCE = {"position": 0.04, "rotation": 0.0025}
SMALL = {"backbone": "resnet18", "feature_dim": 16, "lstm_hidden": 8, "lstm_grid": [4, 4]}
LOSS = {"kind": "fixed", "beta": 0.5, "position_units": "metric"}


def _model(head: str, uncertainty: bool = True, seed: int = 0) -> PoseRegressor:
    torch.manual_seed(seed)
    config = {**SMALL, "head": head, "uncertainty": uncertainty}
    return PoseRegressor(model=config, normalisation=NORM, loss=LOSS)


def _images(n: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(1)
    return torch.randint(0, 256, (n, 3, 32, 32), dtype=torch.uint8, generator=generator)


def _batch(n: int) -> dict[str, torch.Tensor]:
    q = torch.from_numpy(Rotation.random(n, random_state=2).as_quat(scalar_first=True)).float()
    return {"image": _images(n), "position": torch.rand(n, 3) * 2 - 1, "quaternion": q}


@pytest.mark.parametrize("head", HEADS)
def test_every_head_gets_six_clamped_log_variances(head: str) -> None:
    model = _model(head).eval()
    assert model.has_uncertainty
    assert model.variance.linear.in_features == model.head.embed_dim
    assert sum(p.numel() for p in model.variance.parameters()) == 6 * model.head.embed_dim + 6
    position, quaternion, log_variance = model.predict_log_variance(_images(3))
    assert position.shape == (3, 3) and quaternion.shape == (3, 4)
    assert log_variance.shape == (3, 6) and log_variance.dtype == torch.float32
    low, high = LOG_VARIANCE_RANGE
    assert torch.all((log_variance >= low) & (log_variance <= high))
    # The pose is the model's forward, unchanged by the variance layer.
    p, q = model(_images(3))
    torch.testing.assert_close(position, p)
    torch.testing.assert_close(quaternion, q)
    with torch.no_grad():  # the clamp holds for any weights
        model.variance.linear.bias.fill_(1e3)
    assert torch.all(model.predict_log_variance(_images(2))[2] == high)


@pytest.mark.parametrize("head", HEADS)
def test_no_variance_layer_without_the_setting(head: str) -> None:
    model = _model(head, uncertainty=False).eval()
    assert model.variance is None and not model.has_uncertainty
    assert model.predict_metric_std(_images(2))[2] is None


@pytest.mark.parametrize("head", HEADS)
def test_the_nll_gradient_reaches_the_variance_layer_only(head: str) -> None:
    model = _model(head).train()
    batch = _batch(4)
    outputs, log_variance = model._forward_all(batch["image"], with_aux=True)
    nll = model._variance_loss(outputs[0], log_variance, batch)
    nll.backward()
    for name, param in model.named_parameters():
        if name.startswith("variance."):
            assert param.grad is not None and param.grad.abs().sum() > 0, name
        else:
            assert param.grad is None or param.grad.abs().sum() == 0, name


def test_the_standardised_variance_layer_ignores_the_scale_of_the_embedding() -> None:
    """With ``uncertainty_layer_norm`` the layer sees each frame's embedding standardised:
    a backbone whose features grow 100-fold (as around the learning-rate peak from
    scratch) leaves the log-variances where they were; the raw layer's move with it."""
    embedding = torch.rand(5, 16) + 0.1
    for layer_norm in (True, False):
        torch.manual_seed(0)
        layer = VarianceHead(16, layer_norm=layer_norm)
        same = torch.allclose(layer(embedding), layer(100.0 * embedding), atol=1e-3)
        assert same == layer_norm


def test_a_checkpoint_from_before_the_setting_keeps_the_raw_variance_layer() -> None:
    assert ModelConfig.from_dict({"uncertainty": True}).uncertainty_layer_norm is False
    model = PoseRegressor(
        model={**SMALL, "head": "affine", "uncertainty": True}, normalisation=NORM, loss=LOSS
    )
    assert model.variance.layer_norm is False
    new = PoseRegressor(
        model={**SMALL, "uncertainty": True, "uncertainty_layer_norm": True},
        normalisation=NORM, loss=LOSS,
    )  # fmt: skip
    assert new.variance.layer_norm is True
    # No parameters of its own: the state dict is the same either way.
    assert new.variance.state_dict().keys() == model.variance.state_dict().keys()


def test_the_pose_layers_start_the_same_with_or_without_the_variance_layer() -> None:
    with_it = _model("affine", True, seed=3)
    after_with = torch.rand(4)  # what dropout would draw next
    without = _model("affine", False, seed=3)
    torch.testing.assert_close(torch.rand(4), after_with, rtol=0, atol=0)
    plain = without.state_dict()
    for key, value in with_it.state_dict().items():
        if not key.startswith("variance."):
            torch.testing.assert_close(value, plain[key], rtol=0, atol=0, msg=key)


def test_training_step_adds_the_weighted_nll_to_the_pose_loss() -> None:
    model = _model("affine").train()
    batch = _batch(4)
    torch.manual_seed(5)
    outputs, log_variance = model._forward_all(batch["image"], with_aux=True)
    pose = model._loss(outputs, batch)["loss"]
    nll = model._variance_loss(outputs[0], log_variance, batch)
    model.log = lambda *args, **kwargs: None  # no trainer attached
    torch.manual_seed(5)
    total = model.training_step(batch, 0)
    torch.testing.assert_close(total, pose + model.uncertainty_weight * nll)


def test_rotation_residual_is_the_left_perturbation_of_scipy() -> None:
    r_true = Rotation.random(50, random_state=0)
    eps = Rotation.random(50, random_state=1).as_rotvec() * 0.3  # up to ~54 deg
    eps[:5] *= 1e-9  # the small-angle branch
    r_pred = Rotation.from_rotvec(eps) * r_true
    q_true = torch.from_numpy(r_true.as_quat(scalar_first=True))
    q_pred = torch.from_numpy(r_pred.as_quat(scalar_first=True))
    q_pred[::2] *= -1  # the other hemisphere is the same rotation
    got = rotation_residual(q_pred, q_true).numpy()
    np.testing.assert_allclose(got, eps, rtol=1e-6, atol=1e-15)
    expected = (r_pred * r_true.inv()).as_rotvec()
    np.testing.assert_allclose(got, expected, atol=1e-12)
    # The numpy side (evaluate) agrees with the torch side (training).
    residual = calibration.residuals(
        np.zeros((50, 3)), q_true.numpy(), np.ones((50, 3)), q_pred.numpy()
    )
    np.testing.assert_allclose(residual[:, 3:], eps, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(residual[:, :3], 1.0)


def test_pose_residuals_are_metres_and_detached() -> None:
    p_pred = torch.tensor([[0.5, 0.0, -1.0]], requires_grad=True)
    p_true = torch.tensor([[0.0, 0.0, 0.0]])
    q = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    half_range = torch.tensor([0.5, 1.0, 0.2], dtype=torch.float64)
    residual = pose_residuals(p_pred, q, p_true, q, half_range)
    np.testing.assert_allclose(residual.numpy(), [[0.25, 0.0, -0.2, 0, 0, 0]], atol=1e-7)
    assert not residual.requires_grad


def test_nll_matches_torch_distributions() -> None:
    generator = torch.Generator().manual_seed(0)
    residual = torch.randn(8, 6, generator=generator, dtype=torch.float64)
    log_variance = torch.randn(8, 6, generator=generator, dtype=torch.float64)
    std = torch.exp(0.5 * log_variance)
    gauss = -torch.distributions.Normal(0, std).log_prob(residual).sum(1).mean()
    torch.testing.assert_close(variance_nll(residual, log_variance, "gaussian"), gauss)
    laplace = -torch.distributions.Laplace(0, std / math.sqrt(2)).log_prob(residual).sum(1).mean()
    torch.testing.assert_close(variance_nll(residual, log_variance, "laplace"), laplace)
    with pytest.raises(ConfigError, match="uncertainty_nll"):
        variance_nll(residual, log_variance, "cauchy")


def test_loss_settings_are_checked() -> None:
    assert uncertainty_settings({}) == (1.0, "gaussian")
    assert uncertainty_settings({"uncertainty_weight": 0.5, "uncertainty_nll": "laplace"}) == (
        0.5,
        "laplace",
    )
    with pytest.raises(ConfigError, match="loss.uncertainty_weight"):
        uncertainty_settings({"uncertainty_weight": -1})
    with pytest.raises(ConfigError, match="loss.uncertainty_nll"):
        uncertainty_settings({"uncertainty_nll": "t"})


def test_scale_fit_recovers_a_known_variance() -> None:
    rng = np.random.default_rng(0)
    n = 20000
    true_std = np.concatenate(
        [rng.uniform(0.01, 0.05, (n, 3)), rng.uniform(0.005, 0.02, (n, 3))], 1
    )
    residual = rng.normal(0.0, true_std)
    # Over-confident by 3x in position (variance 1/9) and under-confident by 2x in rotation.
    predicted_var = true_std**2 * np.repeat([1 / 9, 4.0], 3)
    scales = fit_variance_scales(residual, predicted_var)
    assert scales["position"] == pytest.approx(9.0, rel=0.03)
    assert scales["rotation"] == pytest.approx(0.25, rel=0.03)
    # The factor also minimises the Gaussian NLL among single factors.
    factors = np.repeat([scales["position"], scales["rotation"]], 3)
    std = np.sqrt(predicted_var * factors)
    best = calibration.gaussian_nll(residual, std)["position"].mean()
    for other in (0.9, 1.1):
        worse = np.sqrt(predicted_var * factors * other)
        assert calibration.gaussian_nll(residual, worse)["position"].mean() > best
    with pytest.raises(ValueError, match="no frames"):
        fit_variance_scales(np.zeros((0, 6)), np.ones((0, 6)))


def _heteroscedastic(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(residual, true variance) with per-frame stds spread over a factor of 10."""
    rng = np.random.default_rng(seed)
    true_var = np.exp(rng.uniform(np.log(1e-4), np.log(1e-2), (n, 6)))
    return rng.normal(0.0, np.sqrt(true_var)), true_var


def test_log_affine_fit_recovers_a_known_shift_and_slope() -> None:
    """Raw variances that exaggerate the frame-to-frame spread (true = 3 raw^0.5 in
    position) or flatten it (true = raw^2 / 4 in rotation): the fit finds both."""
    residual, true_var = _heteroscedastic(40000, seed=1)
    raw = np.concatenate([(true_var[:, :3] / 3.0) ** 2, np.sqrt(4.0 * true_var[:, 3:])], 1)
    fit = fit_log_affine(residual, raw)
    assert fit["position"]["slope"] == pytest.approx(0.5, abs=0.02)
    assert fit["position"]["shift"] == pytest.approx(np.log(3.0), abs=0.1)
    assert fit["rotation"]["slope"] == pytest.approx(2.0, abs=0.05)
    assert fit["rotation"]["shift"] == pytest.approx(-np.log(4.0), abs=0.2)
    # Applied to the raw log variances it gives back the true ones.
    log_var = calibrated_log_variance(torch.from_numpy(np.log(raw)), {"log_affine": fit})
    np.testing.assert_allclose(log_var.numpy(), np.log(true_var), atol=0.3)


def test_log_affine_fit_falls_back_to_the_constant_where_the_std_carry_nothing() -> None:
    """Raw variances unrelated to the errors, or anti-related: slope 0 (its bound), and
    the shift is the constant baseline's variance; the validation NLL is never above
    the scale-only or the constant fit's."""
    residual, true_var = _heteroscedastic(20000, seed=2)
    rng = np.random.default_rng(3)
    unrelated = np.exp(rng.normal(-6.0, 1.0, (len(residual), 3)))
    raw = np.concatenate([unrelated, 1.0 / true_var[:, 3:]], 1)  # rotation: anti-related
    fit = fit_log_affine(residual, raw)
    constant = calibration.constant_variances(residual)
    assert fit["rotation"]["slope"] == 0.0
    assert fit["rotation"]["shift"] == pytest.approx(np.log(constant["rotation"]), rel=1e-6)
    assert fit["position"]["slope"] < 0.05
    shift, slope = log_affine_vectors({"log_affine": fit})
    nll = calibration.gaussian_nll(residual, np.sqrt(np.exp(shift + slope * np.log(raw))))
    scaled = np.sqrt(raw * np.repeat(list(fit_variance_scales(residual, raw).values()), 3))
    flat = np.sqrt(np.repeat(list(constant.values()), 3) * np.ones_like(raw))
    for other in (
        calibration.gaussian_nll(residual, scaled),
        calibration.gaussian_nll(residual, flat),
    ):
        for g in calibration.GROUPS:
            assert nll[g].mean() <= other[g].mean() + 1e-9


def test_calibration_records_before_the_slope_keep_their_scales() -> None:
    """A checkpoint holding only ``variance_scale`` (the slope-1 fit) gives the std it
    gave before; none at all gives the raw variances."""
    log_var = torch.tensor([[-8.0, -7.0, -6.0, -9.0, -10.0, -11.0]])
    old = {
        "method": "mean_mahalanobis_sq_per_dof",
        "variance_scale": {"position": 4.0, "rotation": 0.25},
    }
    expected = torch.exp(log_var.double()) * torch.tensor([4.0] * 3 + [0.25] * 3).double()
    torch.testing.assert_close(torch.exp(calibrated_log_variance(log_var, old)), expected)
    torch.testing.assert_close(calibrated_log_variance(log_var, None), log_var.double())


@pytest.mark.parametrize("level", [*calibration.SIGMA_LEVELS.values(), 0.1, 0.5, 0.9, 0.99])
def test_coverage_bounds_are_scipy_stats_chi2_quantiles_to_the_bit(level: float) -> None:
    """coverage avoids importing scipy.stats, yet its region is chi2.ppf's own float."""
    from scipy.stats import chi2

    bound = chi2.ppf(level, calibration.DOF)
    on, above = bound, np.nextafter(bound, np.inf)
    assert calibration.coverage(np.array([on, above]), [level]) == [0.5]


def test_coverage_of_samples_from_a_known_gaussian_is_nominal() -> None:
    rng = np.random.default_rng(1)
    n = 40000
    std = np.concatenate([rng.uniform(0.01, 0.1, (n, 3)), rng.uniform(0.001, 0.01, (n, 3))], 1)
    residual = rng.normal(0.0, std)
    report = calibration.calibration_report(residual, std, {"position": 1.0, "rotation": 1.0})
    for group in calibration.GROUPS:
        coverage = report[group]["coverage"]
        assert coverage["1sigma"] == pytest.approx(0.6827, abs=0.01)
        assert coverage["2sigma"] == pytest.approx(0.9545, abs=0.005)
        assert coverage["3sigma"] == pytest.approx(0.9973, abs=0.002)
        np.testing.assert_allclose(report[group]["reliability"], report["reliability_levels"],
                                   atol=0.01)  # fmt: skip
        assert report[group]["calibrated"]
        assert report[group]["mahalanobis_sq_per_dof_mean"] == pytest.approx(1.0, abs=0.02)
    # NLL per frame: scipy's multivariate normal with the diagonal covariance.
    nll = calibration.gaussian_nll(residual[:5], std[:5])
    for i in range(5):
        for k, group in enumerate(calibration.GROUPS):
            cov = np.diag(std[i, 3 * k : 3 * k + 3] ** 2)
            expected = -multivariate_normal(np.zeros(3), cov).logpdf(residual[i, 3 * k : 3 * k + 3])
            assert nll[group][i] == pytest.approx(expected, rel=1e-9)
    # Over-confident by 2x: far below nominal, reported as not calibrated.
    tight = calibration.calibration_report(residual, std / 2, None)
    assert tight["position"]["coverage"]["2sigma"] < 0.5 and not tight["position"]["calibrated"]


def test_the_constant_baseline_is_the_best_single_std_and_loses_to_the_true_per_frame_std() -> None:
    rng = np.random.default_rng(4)
    std = np.hstack([rng.uniform(0.005, 0.08, (4000, 3)), rng.uniform(0.002, 0.03, (4000, 3))])
    residual = rng.normal(0.0, std)
    variances = calibration.constant_variances(residual)
    for k, group in enumerate(calibration.GROUPS):
        assert variances[group] == pytest.approx(np.mean(residual[:, 3 * k : 3 * k + 3] ** 2))
    baseline = calibration.constant_baseline(residual, variances)
    truth = calibration.calibration_report(residual, std, None)
    for group in calibration.GROUPS:
        flat = np.sqrt(variances[group])
        for factor in (0.8, 1.25):  # the fitted constant is the best constant in NLL
            scaled = {g: factor**2 * v for g, v in variances.items()}
            other = calibration.constant_baseline(residual, scaled)
            assert other[group]["nll_mean"] > baseline[group]["nll_mean"]
        nll = calibration.gaussian_nll(residual, np.full_like(std, flat))[group]
        assert baseline[group]["nll_mean"] == pytest.approx(np.mean(nll))
        # The std that generated the residuals carry per-frame information: lower NLL.
        assert truth[group]["nll_mean"] < baseline[group]["nll_mean"] - 0.5
    # Without constant variances the report has no baseline; with them, one per group.
    assert "constant" not in truth["position"]
    report = calibration.calibration_report(residual, std, None, variances)
    assert report["rotation"]["constant"] == baseline["rotation"]
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        calibration.constant_variances(np.zeros((0, 6)))


def test_std_columns_are_metres_and_degrees() -> None:
    std = np.array([[0.01, 0.02, 0.03, np.radians(1.0), np.radians(2.0), np.radians(3.0)]])
    np.testing.assert_allclose(calibration.std_to_columns(std), [[0.01, 0.02, 0.03, 1, 2, 3]])
    np.testing.assert_allclose(calibration.columns_to_std(calibration.std_to_columns(std)), std)
    assert calibration.STD_COLUMNS == (
        "pred_std_x_m", "pred_std_y_m", "pred_std_z_m",
        "pred_std_rx_deg", "pred_std_ry_deg", "pred_std_rz_deg",
    )  # fmt: skip


# -- evaluate and the report on a tiny real checkpoint ---------------------------------


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> dict[str, Path]:
    from conftest import write_toy_dataset

    work = tmp_path_factory.mktemp("uncertainty")
    dataset = write_toy_dataset(
        work / "toy", counts={"train": 10, "val": 3, "test": 7}, size=(48, 40)
    )
    normalised = work / "normalised" / "toy"
    normalise_dataset(dataset, normalised, size=40)
    run = work / "models" / "posenet_resnet18-toy"
    run.mkdir(parents=True)
    torch.manual_seed(0)
    module = PoseDataModule(str(normalised), crop=32, batch_size=4, name="toy")
    model = PoseRegressor(
        model={**SMALL, "head": "affine", "uncertainty": True},
        normalisation=module.normalisation(),
        calibration={"method": "test", "split": "val", "n": 3,
                     "variance_scale": {"position": 4.0, "rotation": 9.0},
                     "constant_variance": CONSTANT_VARIANCE},
    )  # fmt: skip
    trainer = lightning.pytorch.Trainer(
        max_epochs=1, limit_train_batches=1, limit_val_batches=0, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        default_root_dir=str(run),
    )  # fmt: skip
    trainer.fit(model, datamodule=module)
    trainer.save_checkpoint(str(run / "best.ckpt"))
    saved = torch.load(run / "best.ckpt", weights_only=False)
    write_json(run / "train_summary.json", {
        "mlflow_run_id": None, "model": "posenet_resnet18", "best_epoch": saved["epoch"],
        "dataset_fingerprint": saved["hyper_parameters"]["normalisation"]["source_fingerprint"],
    })  # fmt: skip
    return {"work": work, "normalised": normalised, "checkpoint": run / "best.ckpt"}


def _evaluate(setup: dict[str, Path], out: Path) -> dict:
    register_resolvers()
    overrides = [
        f"checkpoint={setup['checkpoint']}", "data.name=toy", f"data.root={setup['normalised']}",
        f"out_dir={out}", "data.batch_size=3", "plots.dpi=30", "device=cpu",
        "baselines.enabled=false", "mlflow.enabled=false",
    ]  # fmt: skip
    with initialize_config_dir(str(app_config_dir("evaluate")), version_base="1.3"):
        return run_evaluate(compose("evaluate", overrides=overrides))


def test_evaluate_writes_calibrated_std_columns_and_calibration_files(setup, tmp_path) -> None:
    out = tmp_path / "reports" / "eval" / "posenet_resnet18-toy"
    result = _evaluate(setup, out)
    assert {"calibration.csv", "calibration.png"} <= {p.name for p in out.iterdir()}
    assert cv2.imread(str(out / "calibration.png")) is not None
    with open(out / "predictions.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 7 and set(calibration.STD_COLUMNS) <= set(rows[0])
    table = np.array([[float(r[c]) for c in calibration.STD_COLUMNS] for r in rows])
    # The columns are the model's raw standard deviations times the stored scales' roots.
    from uwpose.checkpoint import load_model

    model = load_model(setup["checkpoint"], torch.device("cpu"))
    data = PoseDataModule(str(setup["normalised"]), crop=32, batch_size=7, name="toy")
    batch = next(iter(data.split_dataloader("test")))
    log_variance = model.predict_log_variance(batch["image"])[2].double().numpy()
    raw = np.sqrt(np.exp(log_variance)) * np.repeat([2.0, 3.0], 3)
    np.testing.assert_allclose(table, calibration.std_to_columns(raw), rtol=1e-6)
    # metrics.json's calibration block from the residuals and those std.
    block = read_json(out / "metrics.json")["calibration"]
    assert block == result["calibration"]
    assert block["variance_scale"] == {"position": 4.0, "rotation": 9.0}
    truth = np.array([[float(r[f"true_{c}"]) for c in ("px", "py", "pz", "qw", "qx", "qy", "qz")]
                      for r in rows])  # fmt: skip
    pred = np.array([[float(r[f"pred_{c}"]) for c in ("px", "py", "pz", "qw", "qx", "qy", "qz")]
                     for r in rows])  # fmt: skip
    residual = calibration.residuals(truth[:, :3], truth[:, 3:], pred[:, :3], pred[:, 3:])
    m2 = calibration.mahalanobis_sq(residual, raw)
    for group in calibration.GROUPS:
        assert set(block[group]["coverage"]) == {"1sigma", "2sigma", "3sigma"}
        assert block[group]["coverage"]["2sigma"] == pytest.approx(
            calibration.coverage(m2[group], [0.9545])[0], abs=1e-9
        )
        assert len(block[group]["reliability"]) == len(calibration.RELIABILITY_LEVELS)
    baseline = calibration.constant_baseline(residual, CONSTANT_VARIANCE)
    for group in calibration.GROUPS:  # residuals from the CSV's rounded values: approx
        assert block[group]["constant"] == pytest.approx(baseline[group], rel=1e-6)
    with open(out / "calibration.csv", newline="") as handle:
        curve = list(csv.reader(handle))
    assert tuple(curve[0]) == calibration.CSV_HEADER and len(curve) == 11
    flat = mlflow_metrics(result, "test_")  # what evaluate logs into the training run
    assert (
        flat["test_calibration_rotation_coverage_2sigma"] == block["rotation"]["coverage"]["2sigma"]
    )
    assert flat["test_calibration_position_nll_mean"] == block["position"]["nll_mean"]


def test_evaluate_applies_the_log_affine_calibration_and_reports_its_slopes(
    setup, tmp_path
) -> None:
    """A checkpoint calibrated with a shift and a slope per group: the std columns are
    exp(0.5 (shift + slope log var_raw)), not the stored scales', metrics.json carries the
    fit, and the report prints the slopes."""
    from uwpose.checkpoint import load_model

    affine = {"position": {"shift": -3.0, "slope": 0.5}, "rotation": {"shift": -6.0, "slope": 0.0}}
    checkpoint = torch.load(setup["checkpoint"], weights_only=False)
    checkpoint["hyper_parameters"]["calibration"]["log_affine"] = affine
    run = tmp_path / "models" / "posenet_resnet18-toy"
    run.mkdir(parents=True)
    torch.save(checkpoint, run / "best.ckpt")
    (run / "train_summary.json").write_text(
        (setup["checkpoint"].parent / "train_summary.json").read_text()
    )
    out = tmp_path / "eval" / "posenet_resnet18-toy"
    _evaluate({**setup, "checkpoint": run / "best.ckpt"}, out)
    with open(out / "predictions.csv", newline="") as handle:
        table = np.array(
            [[float(r[c]) for c in calibration.STD_COLUMNS] for r in csv.DictReader(handle)]
        )
    model = load_model(run / "best.ckpt", torch.device("cpu"))
    data = PoseDataModule(str(setup["normalised"]), crop=32, batch_size=7, name="toy")
    log_variance = model.predict_log_variance(next(iter(data.split_dataloader("test")))["image"])[2]
    shift, slope = np.repeat([-3.0, -6.0], 3), np.repeat([0.5, 0.0], 3)
    expected = np.exp(0.5 * (shift + slope * log_variance.double().numpy()))
    np.testing.assert_allclose(table, calibration.std_to_columns(expected), rtol=1e-6)
    assert np.ptp(table[:, 3:], axis=0).max() < 1e-9  # slope 0: one rotation std for all frames
    assert read_json(out / "metrics.json")["calibration"]["log_affine"] == affine
    text = "\n".join(
        calibration_lines(load_results(tmp_path / "eval", ["toy"], ["posenet_resnet18"]))
    )
    assert "| 0.50 / 0.00 |" in text


def test_report_says_where_the_uncertainty_is_not_calibrated(setup, tmp_path) -> None:
    eval_dir = tmp_path / "eval"
    _evaluate(setup, eval_dir / "posenet_resnet18-toy")
    path = eval_dir / "posenet_resnet18-toy" / "metrics.json"
    data = read_json(path)
    for group, coverage in (("position", 0.95), ("rotation", 0.5)):
        data["calibration"][group]["coverage"]["2sigma"] = coverage
    write_json(path, data)
    results = load_results(eval_dir, ["toy"], ["posenet_resnet18"])
    text = "\n".join(calibration_lines(results))
    assert "95.0 %" in text and "50.0 %" in text
    assert "| - | not calibrated" in text  # a scale-only checkpoint: no slopes
    assert "not calibrated (rotation: 2-sigma coverage outside 80-99 %)" in text
    # The constant baseline's NLL beside the model's, and how often the model beat it.
    for group in ("position", "rotation"):
        block = data["calibration"][group]
        assert f"{block['nll_mean']:.2f} ({block['constant']['nll_mean']:.2f})" in text
    # Set the two groups apart from the baseline by hand: one beaten, one tied.
    data["calibration"]["position"]["nll_mean"] = (
        data["calibration"]["position"]["constant"]["nll_mean"] - 0.5
    )
    data["calibration"]["rotation"]["nll_mean"] = (
        data["calibration"]["rotation"]["constant"]["nll_mean"] - 0.004
    )
    write_json(path, data)
    text = "\n".join(calibration_lines(load_results(eval_dir, ["toy"], ["posenet_resnet18"])))
    assert (
        "per-frame std beat the constant baseline's NLL for position in 1 of 1 and for "
        "rotation in 0 of 1 (1 tied) rows (tied: within 0.005)"
    ) in text
    data["calibration"]["rotation"]["coverage"]["2sigma"] = 0.9
    write_json(path, data)
    text = "\n".join(calibration_lines(load_results(eval_dir, ["toy"], ["posenet_resnet18"])))
    assert "| calibrated |" in text and "not calibrated" not in text.split("\n", 6)[-1]
    empty = load_results(tmp_path / "none", ["toy"], ["posenet_resnet18"])
    assert "No evaluation reports predicted uncertainty" in "\n".join(calibration_lines(empty))


def test_a_model_without_uncertainty_writes_no_std_columns(setup, tmp_path) -> None:
    # The same checkpoint as a release before the setting wrote it: no key, no layer.
    model_dir = tmp_path / "plain"
    model_dir.mkdir()
    saved = torch.load(setup["checkpoint"], weights_only=False)
    saved["hyper_parameters"]["model"] = {**saved["hyper_parameters"]["model"]}
    saved["hyper_parameters"]["model"].pop("uncertainty")
    saved["hyper_parameters"].pop("calibration")
    saved["state_dict"] = {k: v for k, v in saved["state_dict"].items() if "variance" not in k}
    torch.save(saved, model_dir / "best.ckpt")
    summary = read_json(setup["checkpoint"].parent / "train_summary.json")
    write_json(model_dir / "train_summary.json", summary)
    out = tmp_path / "out"
    result = _evaluate({**setup, "checkpoint": model_dir / "best.ckpt"}, out)
    assert "calibration" not in result
    assert not (out / "calibration.csv").exists()
    with open(out / "predictions.csv", newline="") as handle:
        header = next(csv.reader(handle))
    assert not set(calibration.STD_COLUMNS) & set(header)
