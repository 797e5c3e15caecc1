"""normalise and augment: exact statistics, exact inverse, stereo geometry, no partial output."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from uwpose.atomic import read_json, write_json
from uwpose.augment import augment_stereo
from uwpose.cli import main
from uwpose.dataset import DatasetError, load_dataset
from uwpose.geometry import Pose
from uwpose.normalise import normalise_dataset
from uwpose.normalised import PositionScaler, load_normalised


def test_position_scaler_maps_training_range_to_unit_box_and_inverts_exactly():
    rng = np.random.default_rng(0)
    train = rng.uniform([-0.2, 1.0, 5.0], [0.2, 1.6, 5.0], size=(50, 3))  # z has zero range
    scaler = PositionScaler.fit(train)
    scaled = scaler.transform(train)
    np.testing.assert_allclose(scaled[:, :2].min(axis=0), -1.0)
    np.testing.assert_allclose(scaled[:, :2].max(axis=0), 1.0)
    np.testing.assert_allclose(scaled[:, 2], -1.0)  # guarded axis: shifted only
    probe = rng.normal(size=(20, 3))
    np.testing.assert_allclose(scaler.inverse(scaler.transform(probe)), probe, atol=1e-12)


def test_normalise_writes_arrays_and_training_statistics(toy_dataset, tmp_path):
    source = toy_dataset()
    data = normalise_dataset(source, tmp_path / "norm", size=16)
    assert data.stats["counts"] == {"train": 6, "val": 3, "test": 3, "unexplored": 0}
    train = data.split("train")
    assert train.images.shape == (6, 16, 16, 3) and train.images.dtype == np.uint8
    assert isinstance(train.images, np.memmap)
    # statistics are those of the resized training images, RGB order, /255 scale
    pixels = np.asarray(train.images).reshape(-1, 3) / 255.0
    np.testing.assert_allclose(data.image_mean, pixels.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(data.image_std, pixels.std(axis=0), atol=1e-9)
    # first image equals an independent resize of the source file (BGR -> RGB)
    dataset = load_dataset(source)
    bgr = cv2.imread(str(source / dataset.split("train").images[0]))
    expected = cv2.resize(bgr, (16, 16), interpolation=cv2.INTER_AREA)[:, :, ::-1]
    np.testing.assert_array_equal(train.images[0], expected)
    # metric poses kept; scaler fitted on train only
    np.testing.assert_allclose(train.poses[:, :3], dataset.split("train").positions)
    np.testing.assert_allclose(data.scaler.minimum, dataset.split("train").positions.min(axis=0))
    assert [f["id"] for f in train.frames] == list(dataset.split("train").ids)


def test_normalise_corrupt_image_names_file_and_leaves_nothing(toy_dataset, tmp_path):
    source = toy_dataset()
    bad = source / load_dataset(source).split("val").images[1]
    bad.write_bytes(b"not an image")
    out = tmp_path / "norm"
    with pytest.raises(DatasetError, match=str(bad)):
        normalise_dataset(source, out, size=16)
    assert not out.exists()
    assert not any(p.name.startswith(".norm") for p in tmp_path.iterdir())


def test_normalise_empty_training_split_is_an_error(toy_dataset, tmp_path):
    source = toy_dataset(counts={"val": 2, "test": 2})
    with pytest.raises(DatasetError, match="no 'train' rows"):
        normalise_dataset(source, tmp_path / "norm", size=16)
    assert not (tmp_path / "norm").exists()


def test_normalise_replaces_previous_output_atomically(toy_dataset, tmp_path):
    out = tmp_path / "norm"
    normalise_dataset(toy_dataset("a", seed=1), out, size=16)
    first = load_normalised(out).stats["source_fingerprint"]
    normalise_dataset(toy_dataset("b", seed=2), out, size=16)
    assert load_normalised(out).stats["source_fingerprint"] != first


def test_augment_adds_right_camera_training_rows_with_true_pose(toy_dataset, tmp_path):
    source = toy_dataset()
    out = tmp_path / "aug"
    augmented = augment_stereo(source, out)
    original = load_dataset(source)
    right = augmented.manifest.select(augmented.manifest.cameras == "right")
    assert len(right) == 6 and set(right.splits) == {"train"}
    assert len(augmented.split("val")) == 3 and set(augmented.split("val").cameras) == {"left"}
    left_train = original.split("train")
    t_lr = Pose([0.08, 0, 0], [1, 0, 0, 0])
    for i in range(len(right)):
        expected = Pose(left_train.positions[i], left_train.quaternions[i]) * t_lr
        np.testing.assert_allclose(right.positions[i], expected.position, atol=1e-9)
        np.testing.assert_allclose(right.quaternions[i], expected.quaternion, atol=1e-9)
        # the right camera is b metres along the left camera's x axis
        offset = right.positions[i] - left_train.positions[i]
        x_axis = Pose(left_train.positions[i], left_train.quaternions[i]).rotation.apply([1, 0, 0])
        np.testing.assert_allclose(offset, 0.08 * x_axis, atol=1e-12)
    assert (out / right.images[0]).is_file()
    assert augmented.name == "toy_aug"


def test_augment_without_stereo_is_an_error(toy_dataset, tmp_path):
    source = toy_dataset(stereo=False)
    with pytest.raises(DatasetError, match="stereo_image"):
        augment_stereo(source, tmp_path / "aug")
    assert not (tmp_path / "aug").exists()


def test_cli_reports_bad_input_in_one_line(toy_dataset, tmp_path, capsys):
    source = toy_dataset(counts={"val": 2})
    code = main(["normalise", str(source), "--out", str(tmp_path / "n"), "--size", "16"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("uwpose normalise: error:") and "no 'train' rows" in err


@pytest.mark.parametrize("field", ["image_mean", "image_std", "position_min", "position_max"])
def test_non_finite_statistics_are_refused_on_load(field, toy_dataset, tmp_path):
    out = normalise_dataset(toy_dataset(), tmp_path / "norm", size=16).root
    stats = read_json(out / "stats.json")
    stats[field] = [0.5, float("nan"), 0.5]
    write_json(out / "stats.json", stats)  # json writes NaN as a bare NaN, as a bug would
    with pytest.raises(DatasetError) as info:
        load_normalised(out)
    assert str(info.value) == (
        f"{out / 'stats.json'}, field {field!r}: expected three finite numbers, got "
        "[0.5, nan, 0.5]; re-run `uwpose normalise`"
    )
