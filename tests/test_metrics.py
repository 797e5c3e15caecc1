"""Error statistics and baselines on constructed cases with known answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uwpose import baselines, metrics
from uwpose.errors import ConfigError
from uwpose.geometry import quat_from_rotation

IDENTITY = np.array([[1.0, 0.0, 0.0, 0.0]])


def quat_about(axis: str, degrees: float) -> np.ndarray:
    return quat_from_rotation(Rotation.from_euler(axis, degrees, degrees=True))[None, :]


def errors_of(q_true, q_pred, p_true=None, p_pred=None, ids=None) -> metrics.PoseErrors:
    n = len(q_true)
    p_true = np.zeros((n, 3)) if p_true is None else p_true
    p_pred = np.zeros((n, 3)) if p_pred is None else p_pred
    return metrics.pose_errors(p_true, q_true, p_pred, q_pred, ids)


def test_ninety_degree_rotation_reads_ninety():
    errors = errors_of(IDENTITY, quat_about("y", 90.0))
    assert errors.orientation_deg[0] == pytest.approx(90.0, abs=1e-9)


def test_q_and_minus_q_read_zero():
    q = quat_about("x", 37.0)
    assert errors_of(q, -q).orientation_deg[0] == pytest.approx(0.0, abs=1e-6)


def test_prediction_of_norm_two_is_normalised_first():
    q = quat_about("z", 20.0)
    assert errors_of(q, 2.0 * q).orientation_deg[0] == pytest.approx(0.0, abs=1e-6)
    assert errors_of(IDENTITY, 2.0 * quat_about("z", 20.0)).orientation_deg[0] == pytest.approx(
        20.0
    )


def test_position_error_is_euclidean_in_metres():
    p_true = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    p_pred = np.array([[0.03, 0.04, 0.0], [1.0, 1.0, 0.9]])
    errors = errors_of(np.repeat(IDENTITY, 2, 0), np.repeat(IDENTITY, 2, 0), p_true, p_pred)
    np.testing.assert_allclose(errors.position_m, [0.05, 0.1])
    np.testing.assert_allclose(errors.axis_m, [[0.03, 0.04, 0.0], [0.0, 0.0, 0.1]], atol=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_prediction_is_an_error_naming_the_frame(bad):
    q_pred = np.repeat(IDENTITY, 3, 0)
    q_pred[1, 2] = bad
    with pytest.raises(ValueError, match=r"1 of 3 predictions are not finite \(first at id f1\)"):
        errors_of(np.repeat(IDENTITY, 3, 0), q_pred, ids=["f0", "f1", "f2"])
    p_pred = np.zeros((3, 3))
    p_pred[2, 0] = bad
    with pytest.raises(ValueError, match="predicted position.*first at row 2"):
        errors_of(np.repeat(IDENTITY, 3, 0), np.repeat(IDENTITY, 3, 0), p_pred=p_pred)


def test_zero_quaternion_prediction_is_an_error():
    with pytest.raises(ValueError, match="zero norm"):
        errors_of(IDENTITY, np.zeros((1, 4)))


def test_length_mismatch_and_empty_are_errors():
    with pytest.raises(ValueError, match="disagree in length"):
        errors_of(np.repeat(IDENTITY, 2, 0), IDENTITY)
    with pytest.raises(ValueError, match="no poses"):
        errors_of(np.zeros((0, 4)), np.zeros((0, 4)))


def test_roll_pitch_yaw_error_in_degrees_and_wrapped():
    errors = errors_of(quat_about("z", 179.0), quat_about("z", -179.0))
    np.testing.assert_allclose(errors.rpy_deg[0], [0.0, 0.0, 2.0], atol=1e-6)
    errors = errors_of(IDENTITY, quat_about("x", 5.0))
    np.testing.assert_allclose(errors.rpy_deg[0], [5.0, 0.0, 0.0], atol=1e-9)


def test_summary_statistics_of_known_array():
    stats = metrics.summary(np.arange(1, 101, dtype=float))
    rmse = (101 * 201 / 6) ** 0.5  # sqrt of the mean of k^2 over 1..100
    assert stats == pytest.approx(
        {"mean": 50.5, "median": 50.5, "rmse": rmse, "p75": 75.25, "p90": 90.1, "p95": 95.05,
         "max": 100.0}
    )  # fmt: skip
    with pytest.raises(ValueError, match="finite"):
        metrics.summary(np.array([1.0, np.nan]))


def test_accuracy_needs_both_thresholds():
    p_pred = np.array([[0.005, 0, 0], [0.005, 0, 0], [0.03, 0, 0]])
    q_pred = np.concatenate([IDENTITY, quat_about("z", 3.0), IDENTITY])
    errors = errors_of(np.repeat(IDENTITY, 3, 0), q_pred, np.zeros((3, 3)), p_pred)
    acc = metrics.accuracy(errors, [[0.01, 1.0], [0.05, 5.0]])
    assert list(acc) == ["1cm_1deg", "5cm_5deg"]
    assert acc["1cm_1deg"]["fraction"] == pytest.approx(1 / 3)
    assert acc["5cm_5deg"]["fraction"] == pytest.approx(1.0)
    assert metrics.threshold_key(0.025, 2.0) == "2.5cm_2deg"
    with pytest.raises(ValueError, match=r"\[metres, degrees\]"):
        metrics.accuracy(errors, [[0.01]])


def test_error_report_and_flatten():
    errors = errors_of(IDENTITY, quat_about("x", 10.0), np.zeros((1, 3)), np.ones((1, 3)))
    report = metrics.error_report(errors, [[0.01, 1.0]])
    assert report["n"] == 1
    assert report["position_error_m"]["median"] == pytest.approx(np.sqrt(3))
    assert report["rpy_error_deg"]["roll"]["max"] == pytest.approx(10.0)
    flat = metrics.flatten(report, "test_")
    assert flat["test_position_axis_error_m_x_mean"] == pytest.approx(1.0)
    assert flat["test_accuracy_1cm_1deg_fraction"] == 0.0
    assert flat["test_n"] == 1.0


def test_mean_pose_is_chordal_mean_whatever_the_hemisphere():
    angles = [-10.0, 10.0, -20.0, 20.0]
    quats = np.concatenate([quat_about("z", a) for a in angles])
    quats[1] *= -1.0  # same rotation on the other hemisphere must not bias the mean
    poses = np.concatenate([np.array([[0, 0, 0], [2, 0, 0], [0, 4, 0], [2, 4, 8.0]]), quats], 1)
    position, quaternion = baselines.mean_pose(poses)
    np.testing.assert_allclose(position, [1.0, 2.0, 2.0])
    np.testing.assert_allclose(quaternion, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    pred = baselines.mean_pose_predict(poses, 3)
    assert pred.position.shape == (3, 3) and pred.quaternion.shape == (3, 4)
    with pytest.raises(ValueError, match="non-empty training split"):
        baselines.mean_pose(np.zeros((0, 7)))


def _pattern_images(n: int, size: int = 24, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, size=(n, 6, 6, 3)).astype(np.uint8)
    return np.stack([np.kron(c, np.ones((4, 4, 1), dtype=np.uint8)) for c in coarse])


@pytest.mark.parametrize("descriptor", baselines.DESCRIPTORS)
def test_nearest_neighbour_finds_the_same_scene_under_a_colour_shift(descriptor):
    train = _pattern_images(12)
    poses = np.concatenate([np.arange(36.0).reshape(12, 3), np.repeat(IDENTITY, 12, 0)], 1)
    query_index = np.array([7, 2, 11])
    # Darker, bluer water over the same view: the descriptor must ignore it.
    query = np.clip(train[query_index].astype(int) * 0.8 + [0, 10, 30], 0, 255).astype(np.uint8)
    found = baselines.nearest_neighbour_predict(
        train, poses, query, descriptor=descriptor, thumbnail_size=6, hog_size=24
    )
    np.testing.assert_array_equal(found.neighbours, query_index)
    np.testing.assert_allclose(found.prediction.position, poses[query_index, :3])
    assert found.fit_s >= 0 and found.ms_per_query > 0


VLAD = {"vocabulary": 8, "step": 4, "bins": [4, 6], "sample": 3000, "iterations": 10,
        "pca_dim": 16, "max_size": 64, "seed": 0}  # fmt: skip


def _textures(n: int, size: int = 48, seed: int = 1) -> np.ndarray:
    """Smooth random colour textures: the edges SIFT sees differ from image to image."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, size=(n, 12, 12, 3)).astype(np.uint8)
    return np.stack([cv2.resize(c, (size, size), interpolation=cv2.INTER_CUBIC) for c in coarse])


def test_densevlad_finds_the_same_scene_under_other_water_and_noise() -> None:
    train = _textures(20)
    poses = np.concatenate([np.arange(60.0).reshape(20, 3), np.repeat(IDENTITY, 20, 0)], 1)
    query_index = np.array([3, 17, 0, 9])
    rng = np.random.default_rng(2)
    # Darker, bluer, noisier water over the same views.
    shifted = train[query_index].astype(float) * 0.7 + [0, 15, 40]
    query = np.clip(shifted + rng.normal(0, 4, shifted.shape), 0, 255).astype(np.uint8)
    cfg = baselines.DenseVladConfig.from_dict(VLAD)
    found = baselines.densevlad_predict(train, poses, query, cfg)
    np.testing.assert_array_equal(found.neighbours, query_index)
    np.testing.assert_allclose(found.prediction.position, poses[query_index, :3])
    assert found.fit_s > 0 and found.ms_per_query > 0


def test_densevlad_is_whitened_unit_norm_and_deterministic() -> None:
    cfg = baselines.DenseVladConfig.from_dict(VLAD)
    sets = baselines.dense_root_sift(_textures(10), cfg)
    assert all(d.shape == (9 * 9 + 7 * 7, 128) for d in sets)  # 48 px: 9^2 and 7^2 windows
    # A larger image is described at max_size: the same grid, the same cost.
    small = baselines.DenseVladConfig.from_dict({**VLAD, "max_size": 24})
    assert baselines.dense_root_sift(_textures(1), small)[0].shape == (3 * 3 + 1, 128)
    first = baselines.DenseVlad.fit(sets, cfg)
    encoded = first.encode(sets)
    assert encoded.shape == (10, 9)  # pca_dim 16 capped at the training images - 1
    np.testing.assert_allclose(np.linalg.norm(encoded, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(baselines.DenseVlad.fit(sets, cfg).encode(sets), encoded)
    other = baselines.DenseVlad.fit(sets, baselines.DenseVladConfig.from_dict({**VLAD, "seed": 5}))
    assert not np.array_equal(other.words, first.words)


def test_densevlad_config_names_the_bad_key() -> None:
    with pytest.raises(ConfigError, match=r"baselines.densevlad: unknown keys \['vocab'\]"):
        baselines.DenseVladConfig.from_dict({**VLAD, "vocab": 3})
    with pytest.raises(ConfigError, match=r"missing keys \['step'\]"):
        baselines.DenseVladConfig.from_dict({k: v for k, v in VLAD.items() if k != "step"})
    with pytest.raises(ConfigError, match="bins"):
        baselines.DenseVladConfig.from_dict({**VLAD, "bins": [0]})
    with pytest.raises(ConfigError, match="no 4 x 4-bin window fits a 12x12 image"):
        baselines.dense_root_sift(_textures(3, size=12), baselines.DenseVladConfig.from_dict(VLAD))


def test_descriptors_are_unit_norm_and_unknown_kind_is_an_error():
    image = _pattern_images(1)[0]
    for kind in baselines.DESCRIPTORS:
        d = baselines.descriptor_fn(kind, 8, 16)(image)
        assert d.dtype == np.float32 and np.linalg.norm(d) == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(ValueError, match="expected one of"):
        baselines.descriptor_fn("sift")
