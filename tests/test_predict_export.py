"""Predict, export and the Python API on a real tiny checkpoint of the built-in tank.

One module fixture generates tank1 (50 stereo pairs at 80 x 60), ingests and
normalises it (40 px, crop 32) and trains a small ResNet-18 + LSTM head for one epoch
with the train app; a second exports it to ONNX and TorchScript with `uwpose export`.
The parity test runs the three on the raw test-split images.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import uwpose
from test_runtime import ROOT, SITECUSTOMIZE
from uwpose.calibration import STD_COLUMNS, std_to_columns
from uwpose.cli import main as cli
from uwpose.dataset import load_dataset
from uwpose.evaluate import predict_split
from uwpose.export import build_pipeline, int8_settings, scoped_nodes
from uwpose.geometry import orientation_error_deg
from uwpose.inference import Pose, model_crop
from uwpose.normalise import normalise_dataset
from uwpose.normalised import load_normalised

LEFT_TOPIC = "/stereo/left/image_raw/compressed"


def _train(normalised: Path, run_dir: Path) -> Path:
    from conftest import train_tiny

    extra = ("data.batch_size=8", "experiment=demo", "model.dropout=0.1")
    return train_tiny(normalised, "tank1", run_dir, *extra)


@pytest.fixture(scope="module")
def tank(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    work = tmp_path_factory.mktemp("tank")
    raw, dataset, normalised = work / "raw", work / "tank1", work / "normalised" / "tank1"
    args = ["--frames", "50", "--size", "80x60", "--no-preview", "--quiet", "--workers", "1"]
    assert cli(["generate", "tank1", "--out", str(raw), *args]) == 0
    assert cli(["ingest", str(raw), "--out", str(dataset)]) == 0
    normalise_dataset(dataset, normalised, size=40)
    checkpoint = _train(normalised, work / "models")
    return {"work": work, "raw": raw, "dataset": dataset, "normalised": normalised,
            "checkpoint": checkpoint}  # fmt: skip


@pytest.fixture(scope="module")
def exports(tank: dict[str, Path]) -> dict[str, Path]:
    paths = {"onnx": tank["work"] / "pose.onnx", "torchscript": tank["work"] / "pose.pt"}
    for fmt, path in paths.items():
        argv = ["export", "--checkpoint", str(tank["checkpoint"]), "--format", fmt]
        assert cli([*argv, "--out", str(path)]) == 0
    return paths


def _test_images(tank: dict[str, Path]) -> tuple[list[Path], list[np.ndarray]]:
    dataset = load_dataset(tank["dataset"])
    paths = [dataset.image_path(rel) for rel in dataset.split("test").images]
    return paths, [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in paths]


# What predict_split reads of evaluate's config.
EVALUATION = {"data": {"batch_size": 4, "num_workers": 0}, "timing": {"warmup_batches": 0}}


def _vectors(poses: list[Pose]) -> np.ndarray:
    return np.array([p.as_vector() for p in poses])


def _assert_same_poses(actual: np.ndarray, expected: np.ndarray) -> None:
    """Equal up to batch-size-dependent float rounding: 1e-5 m, 0.005 degrees."""
    assert actual.shape == expected.shape
    assert np.max(np.linalg.norm(actual[:, :3] - expected[:, :3], axis=1)) < 1e-5
    assert np.max(orientation_error_deg(expected[:, 3:], actual[:, 3:])) < 0.005


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _csv_poses(path: Path) -> np.ndarray:
    keys = ("px", "py", "pz", "qw", "qx", "qy", "qz")
    return np.array([[float(r[k]) for k in keys] for r in _read_csv(path)])


def _run(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    """`uwpose ARGS` in this process: (exit status, stderr)."""
    capsys.readouterr()
    status = cli(list(args))
    return status, capsys.readouterr().err


# -- exactness and parity ---------------------------------------------------------------


def test_checkpoint_predictions_equal_evaluation(tank: dict[str, Path]) -> None:
    predictor = uwpose.load(tank["checkpoint"])
    _, images = _test_images(tank)
    poses = _vectors(predictor.predict_batch(images))
    cfg = OmegaConf.create(EVALUATION)
    data = load_normalised(tank["normalised"])
    expected, _, std = predict_split(predictor.model, data, "test", 6, cfg, torch.device("cpu"))
    np.testing.assert_allclose(poses[:, :3], expected[:, :3], rtol=0, atol=1e-6)
    # The presets predict uncertainty: the same calibrated std through both paths.
    assert predictor.model.calibration["split"] == "val"
    got = np.stack([p.std for p in predictor.predict_batch(images)])
    np.testing.assert_allclose(got, std, rtol=1e-5, atol=1e-9)
    assert np.all(orientation_error_deg(expected[:, 3:], poses[:, 3:]) < 1e-3)
    assert np.all(poses[:, 3] >= 0) and np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1)


def test_exports_match_the_checkpoint_on_the_test_split(tank, exports) -> None:
    _, images = _test_images(tank)
    reference = _vectors(uwpose.load(tank["checkpoint"]).predict_batch(images))
    for fmt, path in exports.items():
        predictor = uwpose.load(path)
        assert predictor.metadata["model_format"] == fmt
        predicted = [predictor.predict(image) for image in images]
        assert all(p.std is None for p in predicted), fmt  # exports carry the pose only
        poses = _vectors(predicted)
        position_m = np.linalg.norm(poses[:, :3] - reference[:, :3], axis=1)
        orientation = orientation_error_deg(reference[:, 3:], poses[:, 3:])
        assert position_m.max() < 1e-4, fmt
        assert orientation.max() < 0.01, fmt


def test_export_metadata_describes_the_model(tank, exports) -> None:
    hparams = uwpose.load(tank["checkpoint"]).model.hparams
    for fmt, path in exports.items():
        meta = uwpose.load(path).metadata
        assert meta["format"] == "uwpose-export" and meta["format_version"] == 1
        assert meta["model"] == "poselstm_resnet18" and meta["model_format"] == fmt
        assert meta["uwpose_version"] == uwpose.__version__
        assert meta["normalisation"] == dict(hparams["normalisation"])
        assert meta["input"]["shape"] == ["H", "W", 3]


def test_in_graph_resize_matches_cv2_inter_area(tank: dict[str, Path]) -> None:
    pipeline = build_pipeline(uwpose.load(tank["checkpoint"]).model)
    rng = np.random.default_rng(1)
    for height, width in ((40, 40), (60, 80), (97, 131), (480, 640), (30, 20)):
        image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        with torch.no_grad():
            graph = pipeline.crop_image(torch.from_numpy(image))[0].permute(1, 2, 0).numpy()
        difference = np.abs(graph.astype(int) - model_crop(image, 40, 32).astype(int))
        # One grey level where the exact value is k + 0.5 and float error decides.
        assert difference.max() <= (0 if height == 40 else 1), (height, width)
        if height > 40:  # downscaling, the camera case (upscaling has more such ties)
            assert np.mean(difference > 0) < 0.03, (height, width)


def test_raw_camera_frames_in_the_onnx_graph_stay_close(tank, exports) -> None:
    import onnxruntime

    _, images = _test_images(tank)  # 80 x 60 frames: resized inside the graph
    reference = _vectors(uwpose.load(tank["checkpoint"]).predict_batch(images))
    session = onnxruntime.InferenceSession(str(exports["onnx"]))
    outputs = [session.run(None, {"image": image}) for image in images]
    position = np.array([o[0] for o in outputs])
    assert position.dtype == np.float64 and position.shape == (6, 3)
    quaternion = np.array([o[1] for o in outputs])
    assert np.all(quaternion[:, 0] >= 0)
    assert np.max(np.linalg.norm(position - reference[:, :3], axis=1)) < 1e-3
    assert np.max(orientation_error_deg(reference[:, 3:], quaternion)) < 0.1


def test_int8_export_accuracy_cost_on_the_test_split(tank, tmp_path: Path) -> None:
    """int8 against the fp32 checkpoint, not under the 1e-4 m parity tolerance.

    Bound: 5 mm and 0.5 degrees on every test frame, half the finest accuracy threshold
    evaluation reports (1 cm and 1 degree, conf/evaluate/evaluate.yaml), so int8 cannot move a
    frame across it by more than half its width.
    """
    out = tmp_path / "pose.int8.onnx"
    argv = [
        "export",
        "--checkpoint",
        str(tank["checkpoint"]),
        "--format",
        "onnx",
        "--out",
        str(out),
        "--quantize",
        "int8",
        "--calibration",
        str(tank["normalised"]),
    ]
    assert cli([*argv, "--calibration-frames", "16"]) == 0  # fmt: skip
    _, images = _test_images(tank)
    reference = _vectors(uwpose.load(tank["checkpoint"]).predict_batch(images))
    predictor = uwpose.load(out)
    assert predictor.metadata["quantize"] == "int8"
    assert predictor.metadata["quantize_settings"] == int8_settings()
    poses = _vectors(predictor.predict_batch(images))
    position_m = np.linalg.norm(poses[:, :3] - reference[:, :3], axis=1)
    orientation = orientation_error_deg(reference[:, 3:], poses[:, 3:])
    print(f"int8 vs fp32: position max {position_m.max():.2e} m, "
          f"orientation max {orientation.max():.3f} deg")  # fmt: skip
    assert position_m.max() < 0.005 and orientation.max() < 0.5
    assert np.all(poses[:, 3] >= 0)


def test_int8_quantises_the_network_and_not_the_pre_and_post_processing(tank, exports) -> None:
    import onnx

    proto = onnx.load(str(exports["onnx"]))
    selected = set(scoped_nodes(proto, int8_settings()["scopes"]))
    by_type: dict[str, int] = {}
    for node in proto.graph.node:
        if node.name in selected:
            by_type[node.op_type] = by_type.get(node.op_type, 0) + 1
    # ResNet-18: 20 convolutions, 8 residual adds, 17 ReLUs, max pool, mean pool; the FC.
    convs = sum(node.op_type == "Conv" for node in proto.graph.node)
    assert convs == 20 and by_type["Conv"] == convs
    assert by_type["Add"] == 8 and by_type["Relu"] == 17 and by_type["MaxPool"] == 1
    assert by_type["Gemm"] == 1  # head.fc; the FC 3 / FC 4 outputs stay fp32
    # The resize (If, MatMul), normalisation (Div, Sub) and LSTMs are not selected.
    assert not {"If", "MatMul", "Div", "Sub", "LSTM", "Where"} & set(by_type)


def test_int8_settings_reject_unknown_keys(tmp_path: Path) -> None:
    from uwpose.export import export_model

    assert int8_settings(["lstm=fp32"])["lstm"] == "fp32"
    with pytest.raises(ValueError, match=r"--set: unknown or invalid int8 setting 'lstmm'; see "):
        int8_settings(["lstmm=fp32"])
    with pytest.raises(ValueError, match=r"int8.yaml, field 'lstm': expected one of \('dynamic'"):
        int8_settings(["lstm=int4"])
    out = tmp_path / "x.onnx"
    with pytest.raises(ValueError, match="--quantize int8 needs --calibration NORMALISED_DIR"):
        export_model(tmp_path / "x.ckpt", "onnx", out, quantize="int8")
    with pytest.raises(ValueError, match="--set: int8 settings need --quantize int8"):
        export_model(tmp_path / "x.ckpt", "onnx", out, overrides=["lstm=fp32"])
    assert not out.exists()


# -- the predict verb -------------------------------------------------------------------


def test_predict_folder_and_image_write_csv_and_tum(tank, tmp_path: Path) -> None:
    paths, images = _test_images(tank)
    expected = _vectors(uwpose.load(tank["checkpoint"]).predict_batch(images))
    folder = paths[0].parent
    out = tmp_path / "folder.csv"
    assert cli(["predict", "--checkpoint", str(tank["checkpoint"]), str(folder),
                "--out", str(out)]) == 0  # fmt: skip
    rows = _read_csv(out)
    assert [r["id"] for r in rows] == [p.stem for p in paths]
    assert all(r["timestamp"] == "" for r in rows)
    np.testing.assert_allclose(_csv_poses(out), expected, rtol=0, atol=1e-6)
    # The calibrated standard deviations, in evaluate's columns (m, deg).
    stds = np.stack([p.std for p in uwpose.load(tank["checkpoint"]).predict_batch(images)])
    table = np.array([[float(r[c]) for c in STD_COLUMNS] for r in rows])
    np.testing.assert_allclose(table, std_to_columns(stds), rtol=1e-6)
    tum = np.loadtxt(out.with_suffix(".tum"))  # t tx ty tz qx qy qz qw
    np.testing.assert_allclose(tum[:, 0], np.arange(6))
    np.testing.assert_allclose(tum[:, 1:4], expected[:, :3], atol=1e-6)
    np.testing.assert_allclose(tum[:, [7, 4, 5, 6]], expected[:, 3:], atol=1e-6)
    single = tmp_path / "one.csv"
    assert cli(["predict", "--checkpoint", str(tank["checkpoint"]), str(paths[2]),
                "--out", str(single)]) == 0  # fmt: skip
    _assert_same_poses(_csv_poses(single), expected[2:3])


def test_predict_bag_uses_header_stamps(tank, exports, tmp_path: Path, capsys) -> None:
    bag = tank["raw"] / "bags" / "test"
    _, images = _test_images(tank)
    expected = _vectors(uwpose.load(tank["checkpoint"]).predict_batch(images))
    out = tmp_path / "bag.csv"
    model = str(exports["onnx"])
    assert cli(["predict", "--checkpoint", model, str(bag), "--topic", LEFT_TOPIC,
                "--out", str(out)]) == 0  # fmt: skip
    rows = _read_csv(out)
    stamps = load_dataset(tank["dataset"]).split("test").timestamps
    np.testing.assert_allclose([float(r["timestamp"]) for r in rows], stamps, atol=1e-6)
    poses = _csv_poses(out)
    assert np.max(np.linalg.norm(poses[:, :3] - expected[:, :3], axis=1)) < 1e-4
    status, err = _run(capsys, "predict", "--checkpoint", model, str(bag), "--out", str(out))
    assert status == 2
    assert f"{bag}: several image topics; pass --topic, one of: " in err and LEFT_TOPIC in err


def test_predict_a_bayer_bag_into_an_mcap_bag(tank, tmp_path: Path) -> None:
    """The tank's test pass as a bayer_rggb8 topic: predict demosaics it as OpenCV does and
    writes PoseStamped at the images' header stamps, the poses of its CSV."""
    from rosbags.highlevel import AnyReader

    from test_ingest import TS2, Msgs, write_items2
    from test_rosbag_io import mosaic
    from uwpose.rosbag_io import bgr_from_message, header_stamp, messages, open_bag

    source = tank["raw"] / "bags" / "test"
    items, stamps, demosaiced, msgs = [], [], [], Msgs(TS2, ros1=False)
    with open_bag(source) as reader:
        connections = [c for c in reader.connections if c.topic == LEFT_TOPIC]
        for _, msg in messages(reader, connections, source):
            raw = mosaic(bgr_from_message(msg, "jpeg"), "rggb")
            stamps.append(header_stamp(msg))
            image = TS2.types["sensor_msgs/msg/Image"](
                header=msg.header, height=raw.shape[0], width=raw.shape[1],
                encoding="bayer_rggb8", is_bigendian=0, step=raw.shape[1], data=raw.ravel(),
            )  # fmt: skip
            items.append((stamps[-1], "/cam/image_raw", "sensor_msgs/msg/Image", image))
            rgb = cv2.cvtColor(cv2.cvtColor(raw, cv2.COLOR_BayerRGGB2BGR), cv2.COLOR_BGR2RGB)
            demosaiced.append(rgb)
    bag = write_items2(tmp_path / "bayer", items)
    expected = _vectors(uwpose.load(tank["checkpoint"]).predict_batch(demosaiced))
    out = tmp_path / "poses.mcap"
    assert cli(["predict", "--checkpoint", str(tank["checkpoint"]), str(bag), "--out",
                str(out), "--frame-id", "tank"]) == 0  # fmt: skip
    poses = _csv_poses(tmp_path / "poses.csv")
    _assert_same_poses(poses, expected)
    with AnyReader([tmp_path / "poses"], default_typestore=msgs.ts) as reader:
        assert {t: i.msgcount for t, i in reader.topics.items()} == {
            "/uwpose/pose": len(stamps), "/uwpose/path": 1}  # fmt: skip
        rows = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    pose_msgs = [(t, m) for t, m in rows if hasattr(m, "pose")]
    assert [t for t, _ in pose_msgs] == stamps
    assert [header_stamp(m) for _, m in pose_msgs] == stamps
    assert {m.header.frame_id for _, m in pose_msgs} == {"tank"}
    vectors = [[m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.w,
                m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z]
               for _, m in pose_msgs]  # fmt: skip
    np.testing.assert_allclose(vectors, poses, rtol=0, atol=1e-8)
    (path,) = [m for _, m in rows if hasattr(m, "poses")]
    assert [header_stamp(p) for p in path.poses] == stamps


def test_predict_on_onnx_runs_without_the_training_stack(tank, exports, tmp_path: Path) -> None:
    """The vehicle install: with torch, Lightning, Hydra, MLflow... blocked from import
    (tests/test_runtime.py), predict on the ONNX export writes the poses this
    environment's run writes, from an image folder and from a bag."""
    from test_runtime import run_blocked

    model = str(exports["onnx"])
    folder = _test_images(tank)[0][0].parent
    bag = tank["raw"] / "bags" / "test"
    for name, source, extra in (("folder", folder, []), ("bag", bag, ["--topic", LEFT_TOPIC])):
        argv = ["predict", "--checkpoint", model, str(source), *extra, "--out"]
        expected, blocked = tmp_path / f"{name}.csv", tmp_path / f"{name}.blocked.csv"
        assert cli([*argv, str(expected)]) == 0
        result = run_blocked([*argv, str(blocked)], tmp_path)
        assert result.returncode == 0, result.stderr
        rows, reference = _read_csv(blocked), _read_csv(expected)
        assert len(rows) == 6 and [r["id"] for r in rows] == [r["id"] for r in reference]
        assert [r["timestamp"] for r in rows] == [r["timestamp"] for r in reference]
        np.testing.assert_allclose(_csv_poses(blocked), _csv_poses(expected), rtol=0, atol=1e-8)
        assert blocked.with_suffix(".tum").read_text() == expected.with_suffix(".tum").read_text()


def _write_video(path: Path, images: list[np.ndarray]) -> None:
    height, width = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (width, height))
    for image in images:
        writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    writer.release()


def _video_frames(path: Path) -> list[np.ndarray]:
    capture, frames = cv2.VideoCapture(str(path)), []
    while True:
        ok, frame = capture.read()
        if not ok:
            return frames
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))


def test_predict_video_and_a_video_that_ends_early(tank, tmp_path: Path, capsys) -> None:
    _, images = _test_images(tank)
    video = tmp_path / "dive.avi"
    _write_video(video, images * 3)
    predictor = uwpose.load(tank["checkpoint"])
    expected = _vectors(predictor.predict_batch(_video_frames(video)))
    out = tmp_path / "video.csv"
    ckpt = str(tank["checkpoint"])
    assert cli(["predict", "--checkpoint", ckpt, str(video), "--out", str(out)]) == 0
    rows = _read_csv(out)
    assert len(rows) == 18
    np.testing.assert_allclose([float(r["timestamp"]) for r in rows], np.arange(18) / 10.0)
    _assert_same_poses(_csv_poses(out), expected)
    truncated = tmp_path / "cut.avi"
    truncated.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    cut_out = tmp_path / "cut.csv"
    status, err = _run(capsys, "predict", "--checkpoint", ckpt, str(truncated), "--out",
                       str(cut_out))  # fmt: skip
    assert status == 2
    partial = tmp_path / "cut.partial.csv"
    kept = len(_read_csv(partial))
    assert 0 < kept < 18 and not cut_out.exists()
    assert f"{truncated}: video ended early at frame {kept} of 18 in its header" in err
    assert f"the {kept} poses before it are in {partial} and {partial.with_suffix('.tum')}" in err
    _assert_same_poses(_csv_poses(partial), expected[:kept])


# -- bad input --------------------------------------------------------------------------


def test_bad_images_stop_the_run_and_keep_the_poses_before(tank, tmp_path: Path, capsys) -> None:
    paths, images = _test_images(tank)
    grey = cv2.cvtColor(images[0], cv2.COLOR_RGB2GRAY)
    rgba = cv2.cvtColor(images[0], cv2.COLOR_RGB2BGRA)
    cases = {
        "c_broken.png": (b"not a png", "cannot decode image (empty, corrupt or not an image)"),
        "c_grey.png": (grey, "grayscale image (60, 80); expected a colour RGB image (H, W, 3)"),
        "c_rgba.png": (rgba, "4-channel image (60, 80, 4); expected RGB (H, W, 3)"),
    }
    for name, (content, message) in cases.items():
        folder = tmp_path / name
        folder.mkdir()
        for i in range(2):
            cv2.imwrite(str(folder / f"a{i}.png"), cv2.cvtColor(images[i], cv2.COLOR_RGB2BGR))
        if isinstance(content, bytes):
            (folder / name).write_bytes(content)
        else:
            cv2.imwrite(str(folder / name), content)
        out = tmp_path / f"{name}.csv"
        status, err = _run(capsys, "predict", "--checkpoint", str(tank["checkpoint"]),
                           str(folder), "--out", str(out), "--batch-size", "1")  # fmt: skip
        assert status == 2
        assert f"uwpose predict: error: {folder / name}: {message}" in err
        assert [r["id"] for r in _read_csv(tmp_path / f"{name}.partial.csv")] == ["a0", "a1"]
        assert f"; {out} not written" in err and not out.exists()


def test_a_failed_run_leaves_a_complete_output_untouched(tank, tmp_path: Path, capsys) -> None:
    paths, images = _test_images(tank)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"a{i}.png"), cv2.cvtColor(images[i], cv2.COLOR_RGB2BGR))
    out = tmp_path / "poses.csv"
    argv = ["predict", "--checkpoint", str(tank["checkpoint"]), str(folder), "--out", str(out)]
    assert cli(argv) == 0
    complete = {p: p.read_bytes() for p in (out, out.with_suffix(".tum"))}
    (folder / "a1.png").write_bytes(b"truncated")  # the second frame is now bad
    status, err = _run(capsys, *argv, "--batch-size", "1")
    assert status == 2
    partial = tmp_path / "poses.partial.csv"
    assert err.strip().endswith(
        f"the 1 poses before it are in {partial} and {partial.with_suffix('.tum')}; "
        f"{out} left as it was"
    )
    assert {p: p.read_bytes() for p in complete} == complete
    assert [r["id"] for r in _read_csv(partial)] == ["a0"]
    cv2.imwrite(str(folder / "a1.png"), cv2.cvtColor(images[1], cv2.COLOR_RGB2BGR))
    assert cli(argv) == 0  # a complete run again: the stale partial result goes
    assert not partial.exists() and not partial.with_suffix(".tum").exists()


def test_api_rejects_grey_and_four_channel_arrays(tank) -> None:
    predictor = uwpose.load(tank["checkpoint"])
    with pytest.raises(ValueError, match=r"image 0: grayscale image \(60, 80\); expected a col"):
        predictor.predict(np.zeros((60, 80), np.uint8))
    with pytest.raises(ValueError, match=r"image 0: 4-channel image \(6, 8, 4\); expected RGB"):
        predictor.predict(np.zeros((6, 8, 4), np.uint8))
    with pytest.raises(ValueError, match="image 0: image of dtype float32; expected uint8"):
        predictor.predict(np.zeros((6, 8, 3), np.float32))


# Loads a checkpoint, predicts one image, runs evaluation's pass over the test split and
# builds the export pipeline, in a process where Lightning cannot be imported; prints the
# Lightning modules that got imported all the same (none expected) and the test poses.
WITHOUT_LIGHTNING = """\
import json, sys
import numpy as np, torch
from omegaconf import OmegaConf
import uwpose
from uwpose.evaluate import predict_split
from uwpose.export import build_pipeline
from uwpose.normalised import load_normalised
predictor = uwpose.load(sys.argv[1])
predictor.predict(np.zeros((40, 40, 3), np.uint8))
cfg = OmegaConf.create(json.loads(sys.argv[3]))
data = load_normalised(sys.argv[2])
pred, _, _ = predict_split(predictor.model, data, "test", 6, cfg, torch.device("cpu"))
build_pipeline(predictor.model)
loaded = sorted(m for m in sys.modules if m.partition(".")[0] in {"lightning", "torchmetrics"})
print(json.dumps({"loaded": loaded, "pred": pred.tolist()}))
"""


def test_checkpoints_load_evaluate_and_export_without_lightning(tank, tmp_path: Path) -> None:
    """The network is a plain nn.Module (uwpose.models.PoseNetwork): evaluation, export
    and uwpose.load of a checkpoint need no Lightning, and give the poses they give with
    it importable."""
    folder = tmp_path / "blocker"
    folder.mkdir()
    blocked = ["lightning", "lightning_fabric", "pytorch_lightning", "torchmetrics"]
    (folder / "sitecustomize.py").write_text(SITECUSTOMIZE.format(blocked=blocked))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), str(ROOT / "src")])}
    args = [str(tank["checkpoint"]), str(tank["normalised"]), json.dumps(EVALUATION)]
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_LIGHTNING, *args], env=env, capture_output=True,
        text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["loaded"] == []
    cfg = OmegaConf.create(EVALUATION)
    # The LightningModule that trained it, restored by Lightning: the same poses.
    from uwpose.models import PoseRegressor

    trained = PoseRegressor.load_from_checkpoint(
        str(tank["checkpoint"]), map_location="cpu", weights_only=False
    )
    data = load_normalised(tank["normalised"])
    here, _, _ = predict_split(trained, data, "test", 6, cfg, torch.device("cpu"))
    np.testing.assert_array_equal(np.array(result["pred"]), here)


class Executable:
    """A pickled object that is not data: weights_only loading must refuse it."""


def test_files_that_are_not_compatible_checkpoints(tank, exports, tmp_path: Path) -> None:
    import onnx

    text = tmp_path / "notes.ckpt"
    text.write_text("not a checkpoint")
    with pytest.raises(ValueError, match=rf"checkpoint {text}: cannot load it"):
        uwpose.load(text)
    pickled = tmp_path / "code.ckpt"
    torch.save({"state_dict": Executable()}, pickled)
    with pytest.raises(ValueError, match=r"cannot load it \(.*Unsupported global"):
        uwpose.load(pickled)
    checkpoint = torch.load(tank["checkpoint"], weights_only=False)
    old = {
        **checkpoint,
        "state_dict": {
            k.replace("head.", "regressor."): v for k, v in checkpoint["state_dict"].items()
        },
    }
    renamed = tmp_path / "old_layers.ckpt"
    torch.save(old, renamed)
    with pytest.raises(ValueError, match=r"cannot load it \(Error\(s\) in loading state_dict"):
        uwpose.load(renamed)
    params = checkpoint["hyper_parameters"]
    newer = {
        **checkpoint,
        "hyper_parameters": {**params, "model": {**params["model"], "attention": True}},
    }
    unknown = tmp_path / "newer.ckpt"
    torch.save(newer, unknown)
    with pytest.raises(ValueError, match=rf"checkpoint {unknown}: incompatible with this uwpose "
                       r"\(model: unknown setting\(s\) \['attention'\]"):  # fmt: skip
        uwpose.load(unknown)
    proto = onnx.load(str(exports["onnx"]))
    meta = json.loads(proto.metadata_props[0].value)
    proto.metadata_props[0].value = json.dumps({**meta, "format_version": 99})
    future = tmp_path / "future.onnx"
    onnx.save(proto, str(future))
    with pytest.raises(ValueError, match=r"metadata field 'format_version': 99; this uwpose "
                       r"reads version 1"):  # fmt: skip
        uwpose.load(future)


# -- the Python API ---------------------------------------------------------------------


def test_python_api_round_trip(tank, exports) -> None:
    _, images = _test_images(tank)
    for path in (tank["checkpoint"], exports["torchscript"]):
        predictor = uwpose.load(path)
        pose = predictor.predict(images[0], timestamp=12.5)
        assert isinstance(pose, Pose) and pose.timestamp == 12.5
        assert pose.position.shape == (3,) and pose.quaternion[0] >= 0
        assert np.linalg.norm(pose.quaternion) == pytest.approx(1.0)
        batch = predictor.predict_batch(images[:3])
        _assert_same_poses(_vectors(batch[:1]), pose.as_vector()[None])
        assert len(batch) == 3 and batch[1].timestamp is None


def test_package_import_stays_light() -> None:
    code = "import sys, uwpose; assert 'torch' not in sys.modules; print(uwpose.load.__module__)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "uwpose.inference"


# -- the corner-scanning LSTM head ---------------------------------------------------


@pytest.mark.slow  # two exports of a ResNet-18: 86 s on a loaded 2-core CPU
def test_corner_lstm_head_exports_to_onnx_and_torchscript(tmp_path: Path) -> None:
    """The lstm_corners head (four LSTMs over the 3 x 3 map of a 96 px crop) through both
    export formats: the same poses as the torch pipeline, for a square and a resized
    image. An untrained model suffices: parity is about the graph, not the weights."""
    import onnx
    import onnxruntime

    from uwpose.export import export_metadata, export_onnx, export_torchscript
    from uwpose.export_format import INPUT_NAME
    from uwpose.models.network import PoseNetwork

    torch.manual_seed(0)
    normalisation = {
        "position_min": [-0.2, -0.3, 0.1], "position_max": [0.2, 0.3, 0.5],
        "image_mean": [0.3, 0.5, 0.4], "image_std": [0.2, 0.25, 0.2],
        "crop": 96, "image_size": 100, "dataset": "unit", "source_fingerprint": "0" * 16,
    }  # fmt: skip
    config = {"backbone": "resnet18", "head": "lstm_corners", "lstm_hidden": 16,
              "corner_channels": 32, "dropout": 0.1}  # fmt: skip
    # The network `uwpose export` exports (checkpoint.load_model's PoseNetwork).
    model = PoseNetwork({"model": config, "normalisation": normalisation}).eval()
    onnx_path, script_path = tmp_path / "corners.onnx", tmp_path / "corners.pt"
    export_onnx(model, onnx_path, export_metadata(model, "onnx"))
    export_torchscript(model, script_path, export_metadata(model, "torchscript"))
    graph = onnx.load(str(onnx_path)).graph
    # Each nn.LSTM is one ONNX LSTM node (what int8's dynamic LSTM quantisation finds).
    assert sum(node.op_type == "LSTM" for node in graph.node) == 4
    rng = np.random.default_rng(1)
    raw = [rng.integers(0, 256, shape, dtype=np.uint8) for shape in
           ((100, 100, 3), (100, 100, 3), (120, 90, 3))]  # fmt: skip
    session = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    scripted = torch.jit.load(str(script_path))
    pipeline = build_pipeline(model)
    reference = []
    for image in raw:
        with torch.no_grad():
            position, quaternion = pipeline(torch.from_numpy(image))
        reference.append(np.concatenate([position.numpy(), quaternion.double().numpy()]))
        onnx_position, onnx_quaternion = session.run(None, {INPUT_NAME: image})
        with torch.no_grad():
            script_position, script_quaternion = scripted(torch.from_numpy(image))
        for p, q in ((onnx_position, onnx_quaternion),
                     (script_position.numpy(), script_quaternion.numpy())):  # fmt: skip
            assert p.dtype == np.float64 and q.shape == (4,) and q[0] >= 0
            _assert_same_poses(np.concatenate([p, q.astype(np.float64)])[None], reference[-1][None])
    # Different images give different poses: the parity above is not of a constant.
    assert np.linalg.norm(reference[0][:3] - reference[1][:3]) > 1e-6
