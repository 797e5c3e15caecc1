"""splits.val_from_train: validation carved from the training sequences of scene datasets.

Cambridge Landmarks and 7-Scenes list only train and test; ingest then moves time
blocks interleaved along each training sequence to val, dropping the train frames
next to them, so that `uwpose train` runs with no split settings.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from uwpose.cli import main as cli
from uwpose.dataset import load_dataset
from uwpose.geometry import Pose, quat_from_rotation
from uwpose.ingest import ingest
from uwpose.ingest.config import load_config
from uwpose.ingest.splits import carve_val, val_carving

HEADER = (
    "Visual Landmark Dataset V1\n"
    "ImageFile, Camera Position [X Y Z], Camera Orientation [W P Q R]\n\n"
)
GUARD_S = 1.0  # the default splits.val_from_train.guard
# Cambridge: seq1 and seq2 (with a gap in its frame numbers) train, seq3 test; 2 Hz.
CAMBRIDGE = {
    "seq1": ("train", list(range(1, 61))),
    "seq2": ("train", [*range(1, 31), *range(36, 71)]),
    "seq3": ("test", list(range(1, 21))),
}


def png(seed: int, size: tuple[int, int] = (24, 20)) -> bytes:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    return cv2.imencode(".png", image)[1].tobytes()


def smooth_pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """T_wc along a slow arc."""
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_euler("xyz", [90.0, 0.0, 5.0 * t], degrees=True)
    return np.array([0.3 * t, 0.1 * np.sin(t), 1.5]), quat_from_rotation(rotation)


def write_cambridge(scene: Path, layout: dict = CAMBRIDGE) -> dict[str, str]:
    """A Cambridge scene with only dataset_train.txt / dataset_test.txt; id -> listed split."""
    lists = {"train": HEADER, "test": HEADER}
    listed = {}
    for s, (seq, (split, frames)) in enumerate(layout.items()):
        (scene / seq).mkdir(parents=True)
        for frame in frames:
            c, q = smooth_pose(frame / 2.0 + 100 * s)
            q_cw = Pose(c, q).inverse().as_vector()[3:]  # the lists give the world-to-camera w
            image = f"{seq}/frame{frame:05d}.png"
            (scene / image).write_bytes(png(1000 * s + frame))
            lists[split] += f"{image} {' '.join(f'{v:.9f}' for v in [*c, *q_cw])}\n"
            listed[f"{seq}_{frame:06d}"] = split
    for split, text in lists.items():
        (scene / f"dataset_{split}.txt").write_text(text)
    return listed


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


@pytest.fixture(scope="module")
def cambridge(tmp_path_factory: pytest.TempPathFactory) -> dict:
    work = tmp_path_factory.mktemp("cambridge")
    listed = write_cambridge(work / "KingsCollege")
    summary = ingest(work / "KingsCollege", work / "ds")  # no split settings
    return {"work": work, "listed": listed, "summary": summary, "ds": work / "ds"}


def test_cambridge_train_and_test_lists_give_interleaved_val_from_train(cambridge: dict) -> None:
    m = load_dataset(cambridge["ds"]).manifest
    listed, summary = cambridge["listed"], cambridge["summary"]
    assert set(m.splits) == {"train", "val", "test"}
    # test rows are the test list, untouched; val comes only from listed train frames
    assert sorted(m.ids[m.splits == "test"]) == sorted(i for i, s in listed.items() if s == "test")
    assert {listed[i] for i in m.ids[m.splits != "test"]} == {"train"}
    dropped = 0
    for seq in ("seq1", "seq2"):
        rows = m.sequences == seq
        t, split = m.timestamps[rows], m.splits[rows]
        val = split == "val"
        blocks = runs(val)
        assert len(blocks) == 4  # interleaved: four separate blocks with train between
        assert split[0] == "train" and split[-1] == "train"  # not the tail
        span = t.max() - t.min()
        centres = [(t[a] + t[b]) / 2 - t.min() for a, b in blocks]
        np.testing.assert_allclose(centres, (np.arange(4) + 0.5) / 4 * span, atol=0.5)
        gap = np.abs(t[~val][:, None] - t[val][None]).min()
        assert gap >= GUARD_S  # no train frame within the guard of a val frame
        dropped += len(CAMBRIDGE[seq][1]) - int(rows.sum())
    assert dropped > 0 and summary.dropped == {"split_guard": dropped}
    assert summary.per_split["val"] == int(np.sum(m.splits == "val"))


def test_carving_is_recorded_in_metadata(cambridge: dict) -> None:
    meta = json.loads((cambridge["ds"] / "metadata.json").read_text())
    record = meta["provenance"]["summary"]["val_from_train"]
    assert record["applied"] is True and "native" in record["why"]
    assert {k: record[k] for k in ("enabled", "fraction", "blocks", "guard")} == {
        "enabled": "auto",
        "fraction": 0.15,
        "blocks": 4,
        "guard": 1.0,
    }
    assert set(record["sequences"]) == {"seq1", "seq2"}  # seq3 is test only
    m = load_dataset(cambridge["ds"]).manifest
    for seq, done in record["sequences"].items():
        assert done["axis"] == "time"
        assert done["val"] == int(np.sum((m.sequences == seq) & (m.splits == "val")))
    assert record["val"] == int(np.sum(m.splits == "val"))
    assert "val carved from train" in cambridge["summary"].format_text()


def test_cambridge_with_only_train_and_test_lists_ingests_normalises_and_trains(
    cambridge: dict,
) -> None:
    """Acceptance: no split settings anywhere, from the raw lists to a checkpoint."""
    work = cambridge["work"]
    normalised = work / "normalised"
    argv = ["normalise", str(cambridge["ds"]), "--out", str(normalised), "--size", "40"]
    assert cli([*argv, "--workers", "1"]) == 0
    from conftest import train_tiny

    extra = ("data.batch_size=16", "model=poselstm_resnet50", "threads=1", "model.pretrained=none")
    assert train_tiny(normalised, "KingsCollege", work / "run", *extra).is_file()


def test_enabled_false_keeps_the_native_split_without_val(tmp_path: Path) -> None:
    listed = write_cambridge(tmp_path / "scene")
    summary = ingest(
        tmp_path / "scene", tmp_path / "ds", overrides=["splits.val_from_train.enabled=false"]
    )
    m = load_dataset(tmp_path / "ds").manifest
    assert dict(zip(m.ids, m.splits, strict=True)) == listed
    assert summary.dropped == {}
    assert any("splits.val_from_train.enabled is false" in w for w in summary.warnings)


def test_enabled_true_carves_beside_the_val_the_splits_give(tmp_path: Path) -> None:
    layout = {"seq1": ("train", list(range(1, 121)))}
    write_cambridge(tmp_path / "scene", layout)
    settings = ["splits.method=fraction", "splits.val_from_train.enabled=true"]
    ingest(tmp_path / "scene", tmp_path / "ds", overrides=settings)
    m = load_dataset(tmp_path / "ds").manifest
    t = m.timestamps - m.timestamps.min()
    val = m.splits == "val"
    # the fraction method's val block (70 % to 85 % of the span) and carved blocks in train
    assert np.any(val & (t > 0.7 * t.max()))
    assert len(runs(val[t < 0.7 * t.max()])) == 4


def test_short_sequences_stay_train_and_no_val_is_explained(tmp_path: Path) -> None:
    layout = {"seq1": ("train", list(range(1, 11))), "seq2": ("test", [1, 2, 3])}
    listed = write_cambridge(tmp_path / "scene", layout)
    summary = ingest(tmp_path / "scene", tmp_path / "ds")
    m = load_dataset(tmp_path / "ds").manifest
    assert dict(zip(m.ids, m.splits, strict=True)) == listed
    record = summary.val_from_train
    assert "fewer than 3 x blocks" in record["sequences"]["seq1"]["skipped"]
    assert any("no 'val' rows" in w and "val_from_train.blocks" in w for w in summary.warnings)


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        (
            "fraction=0",
            "splits.val_from_train.fraction: expected a number strictly between 0 and 1",
        ),
        ("fraction=1.0", "splits.val_from_train.fraction: expected a number strictly between"),
        ("fraction=abc", "splits.val_from_train.fraction: expected a number"),
        ("blocks=0", "splits.val_from_train.blocks: expected an integer >= 1, got 0"),
        ("blocks=1.5", "splits.val_from_train.blocks: expected an integer >= 1, got 1.5"),
        ("guard=-0.5", "splits.val_from_train.guard: expected a number of seconds >= 0"),
        ("enabled=sometimes", "splits.val_from_train.enabled: expected auto, true or false"),
        ("blok=2", "'splits.val_from_train.blok'"),
    ],
)
def test_bad_settings_name_the_key_and_what_was_expected(
    tmp_path: Path, setting: str, message: str
) -> None:
    write_cambridge(tmp_path / "scene", {"seq1": ("train", [1, 2]), "seq2": ("test", [1])})
    out = tmp_path / "out" / "ds"
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        ingest(tmp_path / "scene", out, overrides=[f"splits.val_from_train.{setting}"])
    assert not out.exists()


def test_sevenscenes_split_files_give_val_from_train(tmp_path: Path) -> None:
    scene = tmp_path / "stairs"
    scene.mkdir()
    (scene / "TrainSplit.txt").write_text("sequence1\nsequence3\n")
    (scene / "TestSplit.txt").write_text("sequence2\n")
    frames = {1: 500, 2: 10, 3: 8}  # 7-Scenes stairs sequences are 500 frames at 30 Hz
    for s, n in frames.items():
        folder = scene / f"seq-{s:02d}"
        folder.mkdir()
        image = png(s, (16, 12))
        for f in range(n):
            (folder / f"frame-{f:06d}.color.png").write_bytes(image)
            np.savetxt(folder / f"frame-{f:06d}.pose.txt", Pose(*smooth_pose(f / 30)).as_matrix())
    summary = ingest(scene, tmp_path / "ds")
    m = load_dataset(tmp_path / "ds").manifest
    by_seq = {s: set(m.splits[m.sequences == s]) for s in ("seq-01", "seq-02", "seq-03")}
    assert by_seq == {"seq-01": {"train", "val"}, "seq-02": {"test"}, "seq-03": {"train"}}
    assert len(runs(m.splits[m.sequences == "seq-01"] == "val")) == 4
    assert summary.dropped["split_guard"] > 0
    assert not [w for w in summary.warnings if "val" in w]


def test_carving_without_usable_time_goes_by_frame_order() -> None:
    carving = val_carving(load_config(Path("."), {}).splits.val_from_train)
    timed = carve_val(np.arange(40) / 2.0, carving)  # frame numbers / fps, as Cambridge
    untimed = carve_val(np.zeros(40), carving)  # a format without time
    assert (timed.axis, untimed.axis) == ("time", "frame order")
    np.testing.assert_array_equal(untimed.val, timed.val)
    assert len(runs(untimed.val)) == 4
    # frame order: the guard drops exactly the neighbour on each side of each block
    for first, last in runs(untimed.val):
        assert untimed.guard[first - 1] and untimed.guard[last + 1]
    assert int(untimed.guard.sum()) == 8
