"""The dataset contract: round trip, validation errors naming file and field."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from uwpose.dataset import (
    MANIFEST_COLUMNS,
    DatasetError,
    dataset_fingerprint,
    load_dataset,
)


def edit_manifest(root: Path, row: int, **values: str) -> None:
    path = root / "manifest.csv"
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    rows[row].update(values)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=MANIFEST_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def test_round_trip_keeps_every_field(toy_dataset):
    root = toy_dataset()
    dataset = load_dataset(root)
    assert len(dataset.manifest) == 12
    assert set(dataset.manifest.splits) == {"train", "val", "test"}
    np.testing.assert_allclose(np.linalg.norm(dataset.manifest.quaternions, axis=1), 1, atol=1e-12)
    assert np.all(dataset.manifest.quaternions[:, 0] >= 0)
    assert dataset.metadata["T_lr"]["position"] == [0.08, 0.0, 0.0]
    assert dataset.metadata["units"]["position"] == "m"
    # positions survive the text format exactly (repr round trip)
    again = load_dataset(root)
    np.testing.assert_array_equal(again.manifest.positions, dataset.manifest.positions)


@pytest.mark.parametrize(
    ("values", "field", "expected"),
    [
        ({"px": "nan"}, "'px'", "finite position"),
        ({"qw": "0", "qx": "0", "qy": "0", "qz": "0"}, "qw,qx,qy,qz", "non-zero quaternion"),
        ({"qw": "2"}, "qw,qx,qy,qz", "unit quaternion"),
        ({"image": "../../etc/passwd"}, "'image'", "escapes the dataset"),
        ({"image": "images/left/train/missing.png"}, "'image'", "not found"),
        ({"split": "training"}, "'split'", "expected one of"),
        ({"camera": "centre"}, "'camera'", "expected one of"),
        ({"timestamp": "soon"}, "'timestamp'", "expected a number"),
    ],
)
def test_bad_rows_name_file_line_and_field(toy_dataset, values, field, expected):
    root = toy_dataset()
    edit_manifest(root, 2, **values)
    with pytest.raises(DatasetError) as info:
        load_dataset(root)
    message = str(info.value)
    assert str(root / "manifest.csv") in message
    assert "line 4" in message
    assert field in message
    assert expected in message


def test_duplicate_id_is_rejected(toy_dataset):
    root = toy_dataset()
    edit_manifest(root, 1, id="train_0000")
    with pytest.raises(DatasetError, match="duplicate id"):
        load_dataset(root)


def test_wrong_format_metadata(toy_dataset):
    root = toy_dataset()
    meta = json.loads((root / "metadata.json").read_text())
    meta["format"] = "something-else"
    (root / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"metadata.json, field 'format'"):
        load_dataset(root)


def test_missing_directory_and_column(tmp_path, toy_dataset):
    with pytest.raises(DatasetError, match="dataset directory not found"):
        load_dataset(tmp_path / "nowhere")
    root = toy_dataset()
    text = (root / "manifest.csv").read_text().replace("qw,", "w,", 1)
    (root / "manifest.csv").write_text(text)
    with pytest.raises(DatasetError, match=r"missing column\(s\) \['qw'\]"):
        load_dataset(root)


def test_fingerprint_changes_with_content(toy_dataset):
    a = toy_dataset("a", seed=1)
    b = toy_dataset("b", seed=2)
    assert dataset_fingerprint(a) == dataset_fingerprint(a)
    assert dataset_fingerprint(a) != dataset_fingerprint(b)
