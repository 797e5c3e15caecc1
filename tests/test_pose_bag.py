"""uwpose.pose_bag and ``uwpose predict --out X.mcap``: the bag read back with rosbags'
AnyReader (topics, types, counts, stamps, poses, the Path, metadata.yaml), and predict on a
bag of Bayer images, with a stand-in model whose pose is a function of the pixels."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

import uwpose.inference
from test_ingest import TS2, Msgs, write_items2
from test_rosbag_io import mosaic
from uwpose.cli import main as cli
from uwpose.geometry import quat_from_rotation
from uwpose.pose_bag import PATH_TOPIC, POSE_TOPIC, write_pose_bag

T0 = 1_700_000_000 * 10**9


def _poses(n: int) -> np.ndarray:
    rotations = Rotation.from_euler("xyz", np.linspace([0, 10, 20], [170, -60, 300], n), True)
    positions = np.linspace([0.1, -0.2, 0.3], [1.5, 0.7, -0.4], n)
    return np.hstack([positions, quat_from_rotation(rotations)])


def read_bag(bag: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(log time ns, message)], with the bag's topics and types checked."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([bag], default_typestore=store) as reader:
        out: dict[str, list] = {t: [] for t in reader.topics}
        for conn, t, raw in reader.messages():
            out[conn.topic].append((t, reader.deserialize(raw, conn.msgtype)))
        types = {t: info.msgtype for t, info in reader.topics.items()}
    return out, types


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _vector(msg) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z, q.w, q.x, q.y, q.z])


def test_the_bag_holds_a_pose_per_frame_and_the_whole_path(tmp_path: Path) -> None:
    poses = _poses(7)
    stamps = [T0 + i * 100_000_123 for i in range(7)]  # ns a float second cannot hold
    bag = tmp_path / "poses"
    mcap = write_pose_bag(bag, stamps, poses, frame_id="tank")
    assert mcap == bag / "poses.mcap" and sorted(p.name for p in bag.iterdir()) == [
        "metadata.yaml", "poses.mcap"]  # fmt: skip
    messages, types = read_bag(bag)
    assert types == {POSE_TOPIC: "geometry_msgs/msg/PoseStamped", PATH_TOPIC: "nav_msgs/msg/Path"}
    assert [t for t, _ in messages[POSE_TOPIC]] == stamps  # log time = header stamp
    assert [_stamp(m) for _, m in messages[POSE_TOPIC]] == stamps
    assert {m.header.frame_id for _, m in messages[POSE_TOPIC]} == {"tank"}
    np.testing.assert_allclose([_vector(m) for _, m in messages[POSE_TOPIC]], poses, atol=1e-15)
    ((t, path),) = messages[PATH_TOPIC]
    assert t == stamps[-1] == _stamp(path) and path.header.frame_id == "tank"
    assert [_stamp(p) for p in path.poses] == stamps
    np.testing.assert_allclose([_vector(p) for p in path.poses], poses, atol=1e-15)
    # ROS orientation x, y, z, w: the first pose's (w-first) quaternion, field by field
    q = messages[POSE_TOPIC][0][1].pose.orientation
    assert (q.x, q.y, q.z, q.w) == tuple(poses[0, [4, 5, 6, 3]])
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["relative_file_paths"] == ["poses.mcap"]
    assert info["message_count"] == 8
    assert info["starting_time"]["nanoseconds_since_epoch"] == stamps[0]
    assert info["duration"]["nanoseconds"] == stamps[-1] - stamps[0]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}  # fmt: skip
    assert counts == {POSE_TOPIC: 7, PATH_TOPIC: 1}
    alone, _ = read_bag(mcap)  # the MCAP file alone is a complete bag too
    assert len(alone[POSE_TOPIC]) == 7


def test_a_failed_write_leaves_the_previous_bag(tmp_path: Path) -> None:
    bag = tmp_path / "poses"
    write_pose_bag(bag, [T0, T0 + 1], _poses(2))
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(ValueError):
        write_pose_bag(bag, [T0, T0 + 1, T0 + 2], _poses(2))  # one stamp too many
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")) == [
        "poses"]  # fmt: skip
    with pytest.raises(ValueError, match=r"--pose-topic: expected an absolute ROS topic name"):
        write_pose_bag(bag, [T0], _poses(1), pose_topic="uwpose/pose")
    with pytest.raises(ValueError, match=r"--frame-id: expected a tf frame name"):
        write_pose_bag(bag, [T0], _poses(1), frame_id="/world")


# --- predict with a stand-in model --------------------------------------------------------


class PixelModel(uwpose.inference.Predictor):
    """Position = the image's mean R, G, B / 255; the rotation turns with mean R about z."""

    def _infer(self, images):
        means = np.array([im.reshape(-1, 3).mean(axis=0) / 255.0 for im in images])
        angles = means[:, 0] * 3.0
        quats = np.stack([np.cos(angles), 0 * angles, 0 * angles, np.sin(angles)], axis=1)
        return means, quats, None  # no standard deviations

    @staticmethod
    def expected(rgb: np.ndarray) -> np.ndarray:
        mean = rgb.reshape(-1, 3).mean(axis=0) / 255.0
        q = np.array([np.cos(mean[0] * 3), 0.0, 0.0, np.sin(mean[0] * 3)])
        return np.concatenate([mean, q * np.sign(q[0])])


def _bayer_bag(path: Path, n: int) -> tuple[list[int], list[np.ndarray]]:
    """An MCAP bag with one bayer_rggb8 topic: images that differ in colour."""
    msgs, items, stamps, truth = Msgs(TS2, ros1=False), [], [], []
    for i in range(n):
        bgr = np.full((24, 32, 3), (30 + 20 * i, 100, 200 - 15 * i), np.uint8)
        raw = mosaic(bgr, "rggb")
        stamp = T0 + i * 33_333_333
        msg = TS2.types["sensor_msgs/msg/Image"](
            header=msgs.header(stamp, "left_camera_optical_frame"), height=24, width=32,
            encoding="bayer_rggb8", is_bigendian=0, step=32, data=raw.reshape(-1),
        )  # fmt: skip
        items.append((stamp + 1000, "/cam/image_raw", "sensor_msgs/msg/Image", msg))
        stamps.append(stamp)
        truth.append(cv2.cvtColor(cv2.cvtColor(raw, cv2.COLOR_BayerRGGB2BGR),
                                  cv2.COLOR_BGR2RGB))  # fmt: skip
    write_items2(path, items)
    return stamps, truth


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_predict_on_a_bayer_bag_writes_the_mcap_beside_csv_and_tum(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.setattr(uwpose.inference, "load", lambda path: PixelModel(path, {}))
    stamps, truth = _bayer_bag(tmp_path / "dive", 5)
    out = tmp_path / "out" / "poses.mcap"
    argv = ["predict", "--checkpoint", "m.onnx", str(tmp_path / "dive"), "--out", str(out)]
    assert cli([*argv, "--frame-id", "tank", "--batch-size", "2"]) == 0
    folder = tmp_path / "out"
    assert f"wrote 5 poses to {folder / 'poses.csv'}, {folder / 'poses.tum'} and " \
           f"{folder / 'poses' / 'poses.mcap'}" in capsys.readouterr().err  # fmt: skip
    rows = _csv(folder / "poses.csv")
    expected = np.array([PixelModel.expected(rgb) for rgb in truth])
    csv_poses = np.array([[float(r[k]) for k in ("px", "py", "pz", "qw", "qx", "qy", "qz")]
                          for r in rows])  # fmt: skip
    np.testing.assert_allclose(csv_poses, expected, atol=1e-8)  # the demosaiced pixels
    np.testing.assert_allclose([float(r["timestamp"]) for r in rows], np.array(stamps) / 1e9)
    messages, _ = read_bag(folder / "poses")
    assert [t for t, _ in messages[POSE_TOPIC]] == stamps  # exact header stamps
    assert [_stamp(m) for _, m in messages[POSE_TOPIC]] == stamps
    bag_poses = np.array([_vector(m) for _, m in messages[POSE_TOPIC]])
    np.testing.assert_allclose(bag_poses, csv_poses, atol=1e-8)
    ((_, path),) = messages[PATH_TOPIC]
    assert len(path.poses) == 5 and path.header.frame_id == "tank"
    tum = np.loadtxt(folder / "poses.tum")
    np.testing.assert_allclose(tum[:, 1:4], csv_poses[:, :3], atol=1e-8)


def three_frames(tmp_path: Path, monkeypatch) -> Path:
    """A folder of three 8 x 8 images, and uwpose.load answering with PixelModel."""
    monkeypatch.setattr(uwpose.inference, "load", lambda path: PixelModel(path, {}))
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"a{i}.png"), np.full((8, 8, 3), 40 * i, np.uint8))
    return folder


def test_predict_mcap_stamps_images_by_index_and_refuses_bag_options_elsewhere(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    folder = three_frames(tmp_path, monkeypatch)
    out = tmp_path / "p.mcap"
    assert cli(["predict", "--checkpoint", "m.onnx", str(folder), "--out", str(out)]) == 0
    messages, _ = read_bag(tmp_path / "p")
    assert [t for t, _ in messages[POSE_TOPIC]] == [0, 10**9, 2 * 10**9]  # as the TUM file
    assert {m.header.frame_id for _, m in messages[POSE_TOPIC]} == {"world"}
    assert (tmp_path / "p.csv").is_file() and (tmp_path / "p.tum").is_file()
    capsys.readouterr()
    status = cli(["predict", "--checkpoint", "m.onnx", str(folder), "--out",
                  str(tmp_path / "p.csv"), "--frame-id", "tank"])  # fmt: skip
    assert status == 2
    assert "--frame-id: only for a bag output (--out ending in .mcap)" in capsys.readouterr().err


def test_a_bad_frame_leaves_the_bag_and_puts_the_poses_before_it_in_partial_files(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    folder = three_frames(tmp_path, monkeypatch)
    out = tmp_path / "p.mcap"
    argv = ["predict", "--checkpoint", "m.onnx", str(folder), "--out", str(out)]
    assert cli(argv) == 0
    complete = {p: p.read_bytes() for p in (tmp_path / "p").iterdir()}
    (folder / "a1.png").write_bytes(b"truncated")
    capsys.readouterr()
    assert cli([*argv, "--batch-size", "1"]) == 2
    partial = tmp_path / "p.partial"
    assert (
        capsys.readouterr()
        .err.strip()
        .endswith(
            f"the 1 poses before it are in {partial}.csv, {partial}.tum and "
            f"{partial / 'p.partial.mcap'}; {tmp_path / 'p'} left as it was"
        )
    )
    assert {p: p.read_bytes() for p in (tmp_path / "p").iterdir()} == complete
    assert len(read_bag(partial)[0][POSE_TOPIC]) == 1
    cv2.imwrite(str(folder / "a1.png"), np.full((8, 8, 3), 40, np.uint8))
    assert cli(argv) == 0  # a complete run again: the stale partial result goes
    assert not partial.exists() and not Path(f"{partial}.csv").exists()
