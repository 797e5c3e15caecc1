"""uwpose ingest: recordings built here with known poses, ingested, checked exactly."""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

import uwpose.ingest
from uwpose.dataset import load_dataset
from uwpose.geometry import Pose, quat_from_rotation
from uwpose.ingest import ingest
from uwpose.ingest.calib import read_camchain, write_camchain
from uwpose.ingest.model import PoseTrack
from uwpose.ingest.sync import pair_stereo, synchronise

T0 = 1_700_000_000  # epoch-sized stamps: float seconds would lose nanoseconds
FX, FY, CX, CY, BASELINE = 40.0, 41.0, 16.0, 12.0, 0.08
W, H = 32, 24


# --- a trajectory whose linear / SLERP interpolation is exact -----------------------------

R0 = Rotation.from_euler("xyz", [100.0, 10.0, -30.0], degrees=True)
OMEGA = np.array([0.05, -0.2, 0.3])  # rad/s, constant: SLERP between samples is exact
V = np.array([0.05, -0.03, 0.02])
P0 = np.array([0.2, -0.1, 0.5])


def truth(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T_wc at seconds since T0: linear position, constant angular velocity."""
    t_s = np.asarray(t_s, dtype=np.float64)
    rotation = R0 * Rotation.from_rotvec(OMEGA[None] * t_s[:, None])
    return P0 + V * t_s[:, None], quat_from_rotation(rotation)


def jpeg(seed: int, size: tuple[int, int] = (W, H)) -> bytes:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    return cv2.imencode(".jpg", image)[1].tobytes()


# --- ROS bags ------------------------------------------------------------------------------

TS2 = get_typestore(Stores.ROS2_HUMBLE)
TS1 = get_typestore(Stores.ROS1_NOETIC)
TS1.register(
    get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
)


@dataclass
class BagSpec:
    """What a test bag holds; stamps are ns since the epoch."""

    image_ns: np.ndarray
    pose_ns: np.ndarray
    right_shift_ns: int = 0  # right image stamp - left image stamp
    pose_type: str = "geometry_msgs/msg/PoseStamped"
    raw_images: bool = False
    seed: int = 0
    body: Pose | None = None  # pose topic carries T_w_body = T_wc * body^-1
    images: dict = field(default_factory=dict)  # (camera, stamp_ns) -> bytes or pixels


def image_stamps(n: int, rate: float = 10.0, start: float = 0.0) -> np.ndarray:
    return T0 * 1_000_000_000 + np.round((start + np.arange(n) / rate) * 1e9).astype(np.int64)


def pose_stamps(
    first: float, last: float, rate: float = 30.0, offset: float = 0.0047
) -> np.ndarray:
    t = np.arange(first - 0.05 + offset, last + 0.05, 1.0 / rate)
    return T0 * 1_000_000_000 + np.round(t * 1e9).astype(np.int64)


def rel_s(stamps_ns: np.ndarray) -> np.ndarray:
    return (np.asarray(stamps_ns) - T0 * 1_000_000_000) * 1e-9


class Msgs:
    """Builds messages for either typestore."""

    def __init__(self, ts, ros1: bool) -> None:
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types

    def header(self, stamp: int, frame: str):
        t = self.T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=t, frame_id=frame)

    def info(self, stamp: int, right: bool):
        P = np.array([FX, 0, CX, -FX * BASELINE if right else 0.0, 0, FY, CY, 0, 0, 0, 1, 0])
        K = np.array([FX, 0, CX, 0, FY, CY, 0, 0, 1.0])
        R = np.eye(3).ravel()
        D = np.array([0.01, -0.02, 0.0, 0.0, 0.0])
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        fields = dict(
            header=self.header(stamp, "cam"),
            height=H,
            width=W,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
        )
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        fields.update(zip(names, (D, K, R, P), strict=True))
        return self.T["sensor_msgs/msg/CameraInfo"](**fields)

    def compressed(self, stamp: int, data: bytes):
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(stamp, "left_camera_optical_frame"),
            format="jpeg",
            data=np.frombuffer(data, dtype=np.uint8),
        )

    def raw(self, stamp: int, pixels: np.ndarray):
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(stamp, "left_camera_optical_frame"),
            height=pixels.shape[0],
            width=pixels.shape[1],
            encoding="rgb8",
            is_bigendian=0,
            step=pixels.shape[1] * 3,
            data=pixels.ravel(),
        )

    def _pose(self, p, q):  # q w-first -> ROS x, y, z, w
        g = self.T
        return g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=g["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
        )

    def transform(self, stamp: int, parent: str, child: str, p, q):
        g = self.T
        tf = g["geometry_msgs/msg/Transform"](
            translation=g["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
            rotation=g["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
        )
        return g["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp, parent), child_frame_id=child, transform=tf
        )

    def pose(self, kind: str, stamp: int, p, q):
        g = self.T
        cov = np.zeros(36)
        if kind.endswith("/PoseStamped"):
            return g[kind](header=self.header(stamp, "tank"), pose=self._pose(p, q))
        if kind.endswith("PoseWithCovarianceStamped"):
            pose = g["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(p, q), covariance=cov)
            return g[kind](header=self.header(stamp, "tank"), pose=pose)
        if kind.endswith("TransformStamped"):
            return self.transform(stamp, "tank", "base_link", p, q)
        if kind.endswith("Odometry"):
            twist = g["geometry_msgs/msg/TwistWithCovariance"](
                twist=g["geometry_msgs/msg/Twist"](
                    linear=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    angular=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=cov,
            )
            return g[kind](
                header=self.header(stamp, "tank"),
                child_frame_id="base_link",
                pose=g["geometry_msgs/msg/PoseWithCovariance"](
                    pose=self._pose(p, q), covariance=cov
                ),
                twist=twist,
            )
        raise AssertionError(kind)


def bag_messages(spec: BagSpec, msgs: Msgs) -> list[tuple[int, str, str, object]]:
    """(log time, topic, type, message) in time order, with known truth."""
    rng = np.random.default_rng(spec.seed)
    out = []
    first = int(spec.image_ns[0])
    for right in (False, True):
        topic = f"/stereo/{'right' if right else 'left'}/camera_info"
        out.append((first - 1, topic, "sensor_msgs/msg/CameraInfo", msgs.info(first, right)))
    receive = np.sort(spec.image_ns)  # receive order = list order, even if stamps are not
    for i, stamp in enumerate(spec.image_ns):
        for cam, shift in (("left", 0), ("right", spec.right_shift_ns)):
            s = int(stamp) + shift
            if spec.raw_images:
                pixels = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
                spec.images[(cam, s)] = pixels
                msg, kind, topic = (
                    msgs.raw(s, pixels),
                    "sensor_msgs/msg/Image",
                    f"/stereo/{cam}/image_raw",
                )
            else:
                data = jpeg(spec.seed * 100_000 + 2 * i + (cam == "right"))
                spec.images[(cam, s)] = data
                msg, kind = msgs.compressed(s, data), "sensor_msgs/msg/CompressedImage"
                topic = f"/stereo/{cam}/image_raw/compressed"
            out.append((int(receive[i]) + shift + 1000, topic, kind, msg))
    positions, quats = truth(rel_s(spec.pose_ns))
    if spec.body is not None:  # T_wb = T_wc * T_bc^-1
        inv = spec.body.inverse()
        poses = [Pose(p, q) * inv for p, q in zip(positions, quats, strict=True)]
        positions = np.array([p.position for p in poses])
        quats = np.array([p.quaternion for p in poses])
    for stamp, p, q in zip(spec.pose_ns, positions, quats, strict=True):
        out.append(
            (
                int(stamp) + 500,
                "/tracking/camera_pose",
                spec.pose_type,
                msgs.pose(spec.pose_type, int(stamp), p, q),
            )
        )
    return sorted(out, key=lambda m: m[0])


def write_items2(path: Path, items: list, storage: str = "mcap") -> Path:
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        conns = {}
        for t, topic, kind, msg in sorted(items, key=lambda m: m[0]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, kind, typestore=TS2)
            writer.write(conns[topic], t, TS2.serialize_cdr(msg, kind))
    return path


def write_bag2(path: Path, spec: BagSpec, storage: str = "mcap", extra=()) -> Path:
    return write_items2(path, [*bag_messages(spec, Msgs(TS2, ros1=False)), *extra], storage)


def write_bag1(path: Path, items: list) -> Path:
    with Writer1(path) as writer:
        conns = {}
        for t, topic, kind, msg in sorted(items, key=lambda m: m[0]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, kind, typestore=TS1)
            writer.write(conns[topic], t, TS1.serialize_ros1(msg, kind))
    return path


TANK_CONFIG = {
    "format": "rosbag",
    "world_frame": {"name": "tank", "description": "z up, origin at the tank floor centre"},
    "sync": {"method": "interpolate"},
    "stereo": {"pairing": "exact"},
    "splits": {"method": "names", "names": {"train": ["train"], "val": ["val"], "test": ["test"]}},
}


def tank_recording(root: Path, frames: dict[str, int] | None = None) -> dict[str, BagSpec]:
    """The generator's tank layout: bags/<pass>/ MCAP + ingest.yaml."""
    frames = frames or {"train": 12, "val": 6, "test": 6}
    specs = {}
    start = 0.0
    for seed, (name, n) in enumerate(frames.items()):
        img = image_stamps(n, start=start)
        spec = BagSpec(img, pose_stamps(start, start + (n - 1) / 10), seed=seed)
        write_bag2(root / "bags" / name, spec)
        specs[name] = spec
        start += n / 10 + 5.0
    (root / "ingest.yaml").write_text(yaml.safe_dump(TANK_CONFIG))
    return specs


def run_cli(argv: list[str]) -> int:
    """`uwpose ingest ...` through the verb's own argparse registration."""
    parser = argparse.ArgumentParser(prog="uwpose")
    uwpose.ingest.register(parser.add_subparsers(dest="verb", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def exact_stamps(manifest, specs: dict[str, BagSpec]) -> np.ndarray:
    """The source's integer-ns stamp of each manifest row (the manifest holds float seconds)."""
    out = []
    for t, seq in zip(manifest.timestamps, manifest.sequences, strict=True):
        stamps = specs[seq].image_ns
        out.append(int(stamps[np.argmin(np.abs(stamps * 1e-9 - t))]))
        assert abs(out[-1] * 1e-9 - t) < 1e-6
    return np.array(out, dtype=np.int64)


def assert_truth(dataset, specs: dict[str, BagSpec], tol: float = 1e-9) -> None:
    m = dataset.manifest
    positions, quats = truth(rel_s(exact_stamps(m, specs)))
    assert np.abs(m.positions - positions).max() < tol
    assert np.abs(m.quaternions - quats).max() < tol  # same hemisphere (w >= 0) too
    assert np.all(m.quaternions[:, 0] >= 0)


def assert_images(dataset, spec_by_seq: dict[str, BagSpec]) -> None:
    m = dataset.manifest
    for i in range(len(m)):
        spec = spec_by_seq[m.sequences[i]]
        stamp = int(round(m.timestamps[i] * 1e9))
        stamp = min((s for c, s in spec.images if c == "left"), key=lambda s: abs(s - stamp))
        left = (dataset.root / m.images[i]).read_bytes()
        assert left == spec.images[("left", stamp)]
        assert m.stereo_images[i] == m.images[i].replace("images/left/", "images/right/")
        right = (dataset.root / m.stereo_images[i]).read_bytes()
        assert right == spec.images[("right", stamp + spec.right_shift_ns)]


# --- the generator's tank layout, end to end ---------------------------------------------------


def test_tank_mcap_recording_round_trip(tmp_path: Path, caplog) -> None:
    specs = tank_recording(tmp_path / "raw")
    out = tmp_path / "datasets" / "tank"
    with caplog.at_level(logging.INFO, logger="uwpose"):
        assert run_cli(["ingest", str(tmp_path / "raw"), "--out", str(out)]) == 0
    printed = caplog.text
    assert "read 24, matched 24, kept 24 (train 12, val 6, test 6)" in printed
    assert "image - nearest pose stamp" in printed
    dataset = load_dataset(out)
    m = dataset.manifest
    assert len(m) == 24 and set(m.cameras) == {"left"}
    for name, spec in specs.items():
        sel = m.sequences == name
        assert set(m.splits[sel]) == {name}
        # float seconds in the manifest: ~0.2 us resolution at epoch-sized stamps
        np.testing.assert_allclose(m.timestamps[sel], spec.image_ns * 1e-9, rtol=0, atol=1e-6)
    assert_truth(dataset, specs)
    assert_images(dataset, specs)
    meta = dataset.metadata
    assert meta["world_frame"]["name"] == "tank"
    assert meta["cameras"]["left"]["K"] == [[FX, 0, CX], [0, FY, CY], [0, 0, 1]]
    assert meta["cameras"]["left"]["width"] == W and meta["cameras"]["right"]["height"] == H
    np.testing.assert_allclose(meta["T_lr"]["position"], [BASELINE, 0, 0], atol=1e-12)
    np.testing.assert_allclose(meta["T_lr"]["quaternion"], [1, 0, 0, 0], atol=1e-12)
    prov = meta["provenance"]
    assert prov["format"] == "rosbag" and prov["topics"]["pose"] == "/tracking/camera_pose"
    assert prov["summary"]["splits"] == {"train": 12, "val": 6, "test": 6}
    assert sorted(p.name for p in out.parent.iterdir()) == ["tank"]  # no temporary left


def one_bag(root: Path, spec: BagSpec, storage: str = "mcap", **kw) -> Path:
    return write_bag2(root / "bags" / "train", spec, storage, **kw)


def simple_spec(n: int = 10, **kw) -> BagSpec:
    return BagSpec(image_stamps(n), pose_stamps(0.0, (n - 1) / 10), **kw)


def test_sqlite3_nearest_sync_uses_the_nearest_pose(tmp_path: Path) -> None:
    spec = simple_spec(10)
    one_bag(tmp_path / "raw", spec, storage="sqlite3")
    out = tmp_path / "ds"
    summary = ingest(
        tmp_path / "raw", out, config={"sync": {"method": "nearest", "tolerance": 0.02}}
    )
    m = load_dataset(out).manifest
    assert len(m) == 10 and summary.matched == 10
    stamps = exact_stamps(m, {"train": spec})
    nearest = spec.pose_ns[np.argmin(np.abs(spec.pose_ns[None] - stamps[:, None]), axis=1)]
    positions, quats = truth(rel_s(nearest))
    np.testing.assert_allclose(m.positions, positions, atol=1e-12)
    np.testing.assert_allclose(m.quaternions, quats, atol=1e-12)
    offsets = (stamps - nearest) * 1e-9
    assert summary.offsets["median"] == pytest.approx(np.median(offsets), abs=1e-9)
    assert summary.offsets["min"] == pytest.approx(offsets.min(), abs=1e-9)


def test_frames_outside_the_pose_range_or_across_a_gap_are_dropped_and_counted(
    tmp_path: Path,
) -> None:
    n = 30
    img = image_stamps(n)
    poses = pose_stamps(0.45, 2.9)[:-3]  # starts after 4 images, ends before the last one
    t = rel_s(poses)
    poses = poses[(t < 1.2) | (t > 1.6)]  # a 0.4 s hole (12 pose periods)
    spec = BagSpec(img, poses)
    one_bag(tmp_path / "raw", spec)
    summary = ingest(tmp_path / "raw", tmp_path / "ds")
    t_img = rel_s(img)
    t_pose = rel_s(poses)
    outside = (t_img < t_pose[0]) | (t_img > t_pose[-1])
    k = np.searchsorted(t_pose, t_img, side="right") - 1
    gap = ~outside & (
        t_pose[np.clip(k + 1, 0, len(t_pose) - 1)] - t_pose[np.clip(k, 0, None)] > 0.1
    )
    assert summary.dropped == {"outside_pose_range": int(outside.sum()), "pose_gap": int(gap.sum())}
    assert outside.sum() >= 5 and gap.sum() >= 3
    dataset = load_dataset(tmp_path / "ds")
    assert len(dataset.manifest) == n - outside.sum() - gap.sum()
    assert_truth(dataset, {"train": spec})
    # dropped frames leave no image behind, left or right
    assert len(list((tmp_path / "ds" / "images").rglob("*.jpg"))) == 2 * len(dataset.manifest)


def tf_items(msgs: Msgs, spec: BagSpec, body: Pose, camera_frame: str) -> list:
    """/tf tank -> base_link at the pose stamps, /tf_static base_link -> camera."""
    items = []
    positions, quats = truth(rel_s(spec.pose_ns))
    inv = body.inverse()
    tfm = msgs.T["tf2_msgs/msg/TFMessage"]
    for stamp, p, q in zip(spec.pose_ns, positions, quats, strict=True):
        wb = Pose(p, q) * inv
        tf = msgs.transform(int(stamp), "tank", "base_link", wb.position, wb.quaternion)
        items.append((int(stamp) + 300, "/tf", "tf2_msgs/msg/TFMessage", tfm(transforms=[tf])))
    first = int(spec.pose_ns[0])
    # the static chain has two hops, the second one written child -> parent to test inversion
    mid = Pose([0.01, 0.02, 0.03], quat_from_rotation(Rotation.from_euler("z", 20, degrees=True)))
    rest = mid.inverse() * body
    s1 = msgs.transform(first, "base_link", "mount", mid.position, mid.quaternion)
    s2 = msgs.transform(
        first, camera_frame, "mount", *(lambda p: (p.position, p.quaternion))(rest.inverse())
    )
    items.append((first, "/tf_static", "tf2_msgs/msg/TFMessage", tfm(transforms=[s1, s2])))
    return items


BODY = Pose(
    [0.1, -0.05, 0.2], quat_from_rotation(Rotation.from_euler("xyz", [-90, 0, -90], degrees=True))
)


@pytest.mark.parametrize("child", ["base_link", "left_camera_optical_frame"])
def test_ros1_bag_raw_images_and_tf_chain(tmp_path: Path, child: str) -> None:
    msgs = Msgs(TS1, ros1=True)
    spec = simple_spec(8, raw_images=True)
    items = [m for m in bag_messages(spec, msgs) if m[1] != "/tracking/camera_pose"]
    items += tf_items(msgs, spec, BODY, "left_camera_optical_frame")
    bag = write_bag1(tmp_path / "dive1.bag", items)
    config = {
        "topics": {
            "left_image": "/stereo/left/image_raw",
            "right_image": "/stereo/right/image_raw",
            "pose": "/tf",
        },
        "pose": {
            "tf_parent": "tank",
            "tf_child": child,
            "of": "body" if child == "base_link" else "camera",
        },
        "splits": {"method": "names", "names": {"train": ["dive*"]}},
    }
    ingest(bag, tmp_path / "ds", config=config)
    dataset = load_dataset(tmp_path / "ds")
    assert len(dataset.manifest) == 8 and set(dataset.manifest.sequences) == {"dive1"}
    assert_truth(dataset, {"dive1": spec})
    m = dataset.manifest
    for i, stamp in enumerate(exact_stamps(m, {"dive1": spec})):
        png = cv2.imread(str(dataset.root / m.images[i]), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(
            png, spec.images[("left", int(stamp))][..., ::-1]
        )  # rgb8 -> BGR
        assert m.images[i].endswith(".png")
    assert dataset.metadata["cameras"]["left"]["K"][0] == [FX, 0, CX]  # ROS 1 upper-case K


def _as_bayer(msgs: Msgs, item: tuple, encoding: str) -> tuple[tuple, np.ndarray]:
    """An rgb8 image item of bag_messages as a Bayer mosaic of ``encoding`` (16-bit: the 8-bit
    values in the high byte), and the 8-bit BGR image OpenCV demosaics it into."""
    from test_rosbag_io import mosaic

    t, topic, _, msg = item
    rgb = np.asarray(msg.data).reshape(msg.height, msg.width, 3)
    pattern = encoding.removeprefix("bayer_").rstrip("0123456789")
    raw = mosaic(rgb[..., ::-1], pattern)
    code = getattr(cv2, f"COLOR_Bayer{pattern.upper()}2BGR")
    if encoding.endswith("16"):
        raw = raw.astype(np.uint16) * 256 + 77
        expected = (cv2.cvtColor(raw, code) >> 8).astype(np.uint8)
        data = np.frombuffer(raw.astype("<u2").tobytes(), np.uint8)
    else:
        expected, data = cv2.cvtColor(raw, code), raw.reshape(-1)
    bayer = msgs.T["sensor_msgs/msg/Image"](
        header=msg.header, height=msg.height, width=msg.width, encoding=encoding,
        is_bigendian=0, step=data.size // msg.height, data=data,
    )  # fmt: skip
    return (t, topic, "sensor_msgs/msg/Image", bayer), expected


@pytest.mark.parametrize("encoding", ["bayer_grbg8", "bayer_bggr16"])
def test_a_bayer_topic_is_demosaiced_into_8_bit_pngs(tmp_path: Path, encoding: str) -> None:
    msgs = Msgs(TS2, ros1=False)
    spec = simple_spec(6, raw_images=True)
    items, expected = [], {}
    for item in bag_messages(spec, msgs):
        if item[2] == "sensor_msgs/msg/Image":
            item, expected[(item[1], header_ns(item[3]))] = _as_bayer(msgs, item, encoding)
        items.append(item)
    write_items2(tmp_path / "raw" / "bags" / "train", items)
    topics = {"left_image": "/stereo/left/image_raw", "right_image": "/stereo/right/image_raw"}
    ingest(tmp_path / "raw", tmp_path / "ds", config={"topics": topics})
    dataset = load_dataset(tmp_path / "ds")
    m = dataset.manifest
    assert len(m) == 6
    assert dataset.metadata["cameras"]["left"]["width"] == W
    for i, stamp in enumerate(exact_stamps(m, {"train": spec})):
        for side, rel in (("left", m.images[i]), ("right", m.stereo_images[i])):
            png = cv2.imread(str(dataset.root / rel), cv2.IMREAD_UNCHANGED)
            assert rel.endswith(".png") and png.dtype == np.uint8 and png.shape == (H, W, 3)
            np.testing.assert_array_equal(png, expected[(f"/stereo/{side}/image_raw", stamp)])


def header_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)


@pytest.mark.parametrize(
    "kind",
    [
        "nav_msgs/msg/Odometry",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/TransformStamped",
    ],
)
def test_body_pose_types_with_configured_extrinsic(tmp_path: Path, kind: str) -> None:
    spec = simple_spec(10, pose_type=kind, body=BODY)
    one_bag(tmp_path / "raw", spec)
    body = {"position": BODY.position.tolist(), "quaternion": BODY.quaternion.tolist()}
    ingest(
        tmp_path / "raw", tmp_path / "ds", config={"pose": {"of": "body", "T_body_camera": body}}
    )
    assert_truth(load_dataset(tmp_path / "ds"), {"train": spec})


def test_stereo_pairing_exact_or_within_half_a_frame(tmp_path: Path) -> None:
    spec = simple_spec(10, right_shift_ns=30_000_000)  # right 30 ms late: 0.3 frame periods
    one_bag(tmp_path / "raw", spec)
    s = ingest(tmp_path / "raw", tmp_path / "ds", config={"stereo": {"pairing": "nearest"}})
    dataset = load_dataset(tmp_path / "ds")
    assert s.sequences[0].paired == 10
    assert_images(dataset, {"train": spec})
    s = ingest(tmp_path / "raw", tmp_path / "ds2", overrides=["stereo.pairing=exact"])
    assert s.sequences[0].paired == 0 and s.kept == 10
    assert set(load_dataset(tmp_path / "ds2").manifest.stereo_images) == {""}
    assert not (tmp_path / "ds2" / "images" / "right" / "train").exists() or not any(
        (tmp_path / "ds2" / "images" / "right" / "train").iterdir()
    )
    s = ingest(
        tmp_path / "raw",
        tmp_path / "ds3",
        overrides=["stereo.pairing=nearest", "stereo.tolerance=0.02"],
    )
    assert s.sequences[0].paired == 0


def test_pair_stereo_is_one_to_one() -> None:
    left = np.array([0, 100, 200, 300])
    right = np.array([10, 95, 290])
    np.testing.assert_array_equal(pair_stereo(left, right, "nearest"), [0, 1, -1, 2])
    np.testing.assert_array_equal(pair_stereo(left, np.array([100, 300]), "exact"), [-1, 0, -1, 1])
    # two left images nearest to the same right image: the closer one gets it
    np.testing.assert_array_equal(
        pair_stereo(np.array([0, 40]), np.array([30]), "nearest", 1e-7), [-1, 0]
    )


def test_synchronise_interpolates_linearly_and_slerps() -> None:
    track = PoseTrack.build(
        [0, 1_000_000_000],
        [[0, 0, 0], [1, 2, 3]],
        [[1, 0, 0, 0], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]],  # 90 deg about z
        "test",
    )
    result = synchronise(np.array([250_000_000, 1_500_000_000]), track, "interpolate")
    np.testing.assert_allclose(result.positions[0], [0.25, 0.5, 0.75])
    half = np.radians(22.5 / 2)
    np.testing.assert_allclose(
        result.quaternions[0], [np.cos(half), 0, 0, np.sin(half)], atol=1e-12
    )
    assert list(result.reasons) == ["", "outside_pose_range"]
    nearest = synchronise(np.array([250_000_000, 990_000_000]), track, "nearest", tolerance_s=0.02)
    assert list(nearest.keep) == [False, True]
    np.testing.assert_allclose(nearest.offsets_s, [0.25, -0.01])


# --- splits ---------------------------------------------------------------------------------


def test_default_split_of_an_unnamed_sequence_is_contiguous_with_guard(tmp_path: Path) -> None:
    n = 100
    spec = BagSpec(image_stamps(n), pose_stamps(0.0, (n - 1) / 10))
    write_bag2(tmp_path / "raw" / "dive", spec)
    summary = ingest(tmp_path / "raw", tmp_path / "ds")  # auto: 'dive' matches no name -> fraction
    m = load_dataset(tmp_path / "ds").manifest
    t = m.timestamps - m.timestamps.min()
    for earlier, later in (("train", "val"), ("val", "test")):
        assert t[m.splits == earlier].max() + 0.9 < t[m.splits == later].min()  # guard 1 s
    # 9.9 s span, edges at 6.93 s and 8.415 s, 0.5 s dropped on each side of each edge
    assert summary.per_split == {"train": 65, "val": 5, "test": 10}
    assert summary.dropped == {"split_guard": 20}


def test_time_range_splits(tmp_path: Path) -> None:
    spec = simple_spec(40)
    one_bag(tmp_path / "raw", spec)
    time = {"train": [[0.0, 2.0]], "val": [[2.5, 3.0]], "test": [[3.0, 10.0]]}
    summary = ingest(
        tmp_path / "raw", tmp_path / "ds", config={"splits": {"method": "time", "time": time}}
    )
    assert summary.per_split == {"train": 20, "val": 5, "test": 10}
    assert summary.dropped == {"no_split": 5}


# --- bad input: a clear message, nothing left in --out ------------------------------------------


def assert_fails(tmp_path: Path, source: Path, match: str, **kw) -> None:
    out = tmp_path / "out" / "ds"
    with pytest.raises(ValueError, match=match):
        ingest(source, out, **kw)
    assert not out.exists()
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_missing_topic_lists_the_topics_present(tmp_path: Path) -> None:
    one_bag(tmp_path / "raw", simple_spec(5))
    assert_fails(
        tmp_path,
        tmp_path / "raw",
        r"topic '/nav/pose' \(config topics.pose\) not in the bag; topics present: "
        r".*/tracking/camera_pose \(geometry_msgs/msg/PoseStamped, \d+ msgs\)",
        overrides=["topics.pose=/nav/pose"],
    )


def test_most_frames_without_a_pose_within_tolerance(tmp_path: Path) -> None:
    spec = BagSpec(image_stamps(10), pose_stamps(0.0, 0.9, rate=10.0, offset=0.1))
    one_bag(tmp_path / "raw", spec)
    assert_fails(
        tmp_path,
        tmp_path / "raw",
        r"topic /tracking/camera_pose: only 0 of 10 images have a pose "
        r"\(nearest, tolerance 0.02 s\)",
        overrides=["sync.method=nearest"],
    )


def test_image_timestamps_going_backwards(tmp_path: Path) -> None:
    img = image_stamps(10)
    img[[4, 5]] = img[[5, 4]]
    one_bag(tmp_path / "raw", BagSpec(img, pose_stamps(0.0, 0.9)))
    assert_fails(
        tmp_path,
        tmp_path / "raw",
        r"topic /stereo/left/image_raw/compressed: timestamps go backwards or repeat at message 5: "
        r"1700000000.400000000 s after 1700000000.500000000 s",
    )


def test_corrupt_compressed_image_names_topic_and_stamp(tmp_path: Path) -> None:
    spec = simple_spec(6)
    msgs = Msgs(TS2, ros1=False)
    items = bag_messages(spec, msgs)
    stamp = int(spec.image_ns[3])
    bad = msgs.compressed(stamp, spec.images[("right", stamp)][:200])
    items = [
        (t, tp, k, bad if (tp.startswith("/stereo/right/image") and t == stamp + 1000) else m)
        for t, tp, k, m in items
    ]
    write_items2(tmp_path / "raw" / "train", items)
    assert_fails(
        tmp_path,
        tmp_path / "raw",
        r"topic /stereo/right/image_raw/compressed, stamp 1700000000.300000000 s: corrupt",
    )


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
def test_truncated_bag(tmp_path: Path, kind: str) -> None:
    if kind == "mcap":
        bag = next(one_bag(tmp_path / "raw", simple_spec(10)).glob("*.mcap"))
    else:
        items = bag_messages(simple_spec(10), Msgs(TS1, ros1=True))
        (tmp_path / "raw").mkdir()
        bag = write_bag1(tmp_path / "raw" / "train.bag", items)
    bag.write_bytes(bag.read_bytes()[: bag.stat().st_size * 2 // 3])
    assert_fails(
        tmp_path, tmp_path / "raw", r"train(\.bag)?: cannot (open|read) the bag.* truncated"
    )


def test_non_finite_pose(tmp_path: Path) -> None:
    spec = simple_spec(6)
    msgs = Msgs(TS2, ros1=False)
    items = bag_messages(spec, msgs)
    index = [i for i, it in enumerate(items) if it[1] == "/tracking/camera_pose"][7]
    t, topic, kind, _ = items[index]
    items[index] = (t, topic, kind, msgs.pose(kind, t - 500, [0.1, np.nan, 0.2], [1, 0, 0, 0]))
    write_items2(tmp_path / "raw" / "train", items)
    assert_fails(
        tmp_path,
        tmp_path / "raw",
        r"topic /tracking/camera_pose: pose at 17000000\d\d\.\d+ s is not finite",
    )


def test_unknown_format(tmp_path: Path) -> None:
    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / "notes.txt").write_text("hello")
    assert_fails(
        tmp_path, tmp_path / "raw", r"raw: unknown format: not recognised as any of rosbag, euroc"
    )
    assert_fails(
        tmp_path, tmp_path / "raw", r"unknown ingest format 'zed'; known formats: rosbag", fmt="zed"
    )


def test_unknown_config_key_and_out_guard(tmp_path: Path) -> None:
    one_bag(tmp_path / "raw", simple_spec(5))
    assert_fails(
        tmp_path,
        tmp_path / "raw",
        r"invalid ingest setting 'sync.tolerence'",
        overrides=["sync.tolerence=1"],
    )
    keep = tmp_path / "out" / "ds"
    keep.mkdir(parents=True)
    (keep / "thesis.tex").write_text("precious")
    with pytest.raises(ValueError, match="exists and is not a dataset directory"):
        ingest(tmp_path / "raw", keep)
    assert (keep / "thesis.tex").read_text() == "precious"
    with pytest.raises(ValueError, match="would replace the source"):
        ingest(tmp_path / "raw" / "bags" / "train", tmp_path / "raw")


def test_failed_ingest_keeps_the_previous_dataset(tmp_path: Path) -> None:
    one_bag(tmp_path / "raw", simple_spec(5))
    out = tmp_path / "ds"
    ingest(tmp_path / "raw", out)
    before = (out / "manifest.csv").read_bytes()
    with pytest.raises(ValueError, match="only 0 of 5"):
        ingest(tmp_path / "raw", out, overrides=["sync.time_offset=100"])
    assert (out / "manifest.csv").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "raw"]


# --- EuRoC (the simulator's layout) -------------------------------------------------------------

T_BS0 = Pose([0.02, 0.0, -0.01], quat_from_rotation(Rotation.from_euler("y", 5, degrees=True)))
T_LR = Pose([BASELINE, 0.001, 0.0], quat_from_rotation(Rotation.from_euler("x", 1.0, degrees=True)))


def png(seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    return cv2.imencode(".png", rng.integers(0, 255, (H, W, 3), dtype=np.uint8))[1].tobytes()


def sensor_yaml(t_bs: Pose) -> str:
    return (
        "%YAML:1.0\n# General sensor definitions.\nsensor_type: camera\n"
        f"T_BS:\n  cols: 4\n  rows: 4\n  data: {t_bs.as_matrix().ravel().tolist()}\n"
        f"rate_hz: 10\nresolution: [{W}, {H}]\ncamera_model: pinhole\n"
        f"intrinsics: [{FX}, {FY}, {CX}, {CY}]\ndistortion_model: radial-tangential\n"
        "distortion_coefficients: [0.01, -0.02, 0.0, 0.0]\n"
    )


def write_euroc(folder: Path, image_ns: np.ndarray, seed: int) -> dict:
    """A pass with cam0/cam1 PNGs and 200 Hz body ground truth; returns the image bytes."""
    mav0 = folder / "mav0"
    images = {}
    for cam, t_bs in (("cam0", T_BS0), ("cam1", T_BS0 * T_LR)):
        (mav0 / cam / "data").mkdir(parents=True)
        rows = ["#timestamp [ns],filename"]
        for i, stamp in enumerate(image_ns):
            data = png(seed * 1000 + 2 * i + (cam == "cam1"))
            (mav0 / cam / "data" / f"{stamp}.png").write_bytes(data)
            images[(cam, int(stamp))] = data
            rows.append(f"{stamp},{stamp}.png")
        (mav0 / cam / "data.csv").write_text("\n".join(rows) + "\n")
        (mav0 / cam / "sensor.yaml").write_text(sensor_yaml(t_bs))
    gt_ns = np.arange(image_ns[0] - 10**8, image_ns[-1] + 10**8, 5_000_000)
    positions, quats = truth(rel_s(gt_ns))
    rows = [
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], "
        "q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x"
    ]
    inv = T_BS0.inverse()
    for stamp, p, q in zip(gt_ns, positions, quats, strict=True):
        wb = Pose(p, q) * inv  # T_wb = T_wc * T_bc^-1
        rows.append(",".join([str(stamp), *(repr(float(v)) for v in wb.as_vector()), "0.0"]))
    (mav0 / "state_groundtruth_estimate0").mkdir()
    (mav0 / "state_groundtruth_estimate0" / "data.csv").write_text("\n".join(rows) + "\n")
    return images


SIM_CONFIG = {
    "format": "euroc",
    "world_frame": {"name": "world", "description": "origin at the foot of the pipe, z up"},
    "euroc": {"left": "cam0", "right": "cam1", "pose": "state_groundtruth_estimate0"},
    "sync": {"method": "interpolate"},
    "stereo": {"pairing": "exact"},
    "splits": {"method": "names", "names": {"train": ["train"], "val": ["val"], "test": ["test"]}},
}


def test_euroc_passes_round_trip(tmp_path: Path) -> None:
    raw = tmp_path / "simulator"
    specs, images = {}, {}
    for seed, name in enumerate(("train", "val")):
        img = image_stamps(8, start=20.0 * seed)
        specs[name] = BagSpec(img, img)
        images[name] = write_euroc(raw / name, img, seed)
    (raw / "ingest.yaml").write_text(yaml.safe_dump(SIM_CONFIG))
    summary = ingest(raw, tmp_path / "ds")
    assert summary.per_split == {"train": 8, "val": 8, "test": 0}
    dataset = load_dataset(tmp_path / "ds")
    assert_truth(dataset, specs)
    m = dataset.manifest
    for i, stamp in enumerate(exact_stamps(m, specs)):
        seq = m.sequences[i]
        assert (dataset.root / m.images[i]).read_bytes() == images[seq][("cam0", stamp)]
        assert (dataset.root / m.stereo_images[i]).read_bytes() == images[seq][("cam1", stamp)]
    meta = dataset.metadata
    np.testing.assert_allclose(meta["T_lr"]["position"], T_LR.position, atol=1e-12)
    np.testing.assert_allclose(meta["T_lr"]["quaternion"], T_LR.quaternion, atol=1e-12)
    assert meta["cameras"]["right"]["K"] == [[FX, 0, CX], [0, FY, CY], [0, 0, 1]]
    assert meta["world_frame"]["name"] == "world" and meta["provenance"]["format"] == "euroc"
    # one pass given directly (its mav0 folder) is detected too
    assert ingest(raw / "val" / "mav0", tmp_path / "one", config=SIM_CONFIG).kept == 8


# --- Kalibr camchain ------------------------------------------------------------------------------


def test_kalibr_camchain_round_trip_and_override(tmp_path: Path) -> None:
    cameras = {
        side: {
            "width": W,
            "height": H,
            "K": [[FX, 0, CX], [0, FY, CY], [0, 0, 1]],
            "distortion": [0.1, 0, 0, 0],
        }
        for side in ("left", "right")
    }
    path = tmp_path / "camchain.yaml"
    write_camchain(path, cameras, T_LR)
    raw = yaml.safe_load(path.read_text())
    # Kalibr's T_cn_cnm1 maps cam0 coordinates into cam1: the inverse of T_lr
    np.testing.assert_allclose(
        np.array(raw["cam1"]["T_cn_cnm1"]) @ T_LR.as_matrix(), np.eye(4), atol=1e-12
    )
    calib = read_camchain(path)
    np.testing.assert_allclose(calib.T_lr.as_vector(), T_LR.as_vector(), atol=1e-12)
    assert calib.cameras["left"]["K"] == cameras["left"]["K"]
    # a camchain in the config overrides the bag's CameraInfo
    one_bag(tmp_path / "raw", simple_spec(5))
    ingest(tmp_path / "raw", tmp_path / "ds", overrides=[f"calibration={path}"])
    meta = load_dataset(tmp_path / "ds").metadata
    np.testing.assert_allclose(meta["T_lr"]["position"], T_LR.position, atol=1e-12)
    assert meta["provenance"]["calibration_source"] == str(path)


# --- folder formats -------------------------------------------------------------------------------


def sec(ns: int) -> str:
    return f"{ns // 10**9}.{ns % 10**9:09d}"


def write_tum_folder(folder: Path) -> tuple[dict[int, bytes], np.ndarray, np.ndarray]:
    """A TUM RGB-D folder of 30 images: its image bytes by stamp, image and pose stamps."""
    (folder / "rgb").mkdir(parents=True)
    img = image_stamps(30)
    lines, images = ["# color images", "# timestamp filename"], {}
    for i, stamp in enumerate(img):
        images[int(stamp)] = png(i)
        (folder / "rgb" / f"{sec(stamp)}.png").write_bytes(images[int(stamp)])
        lines.append(f"{sec(stamp)} rgb/{sec(stamp)}.png")
    (folder / "rgb.txt").write_text("\n".join(lines) + "\n")
    gt = pose_stamps(0.0, 2.9, rate=100.0)
    positions, quats = truth(rel_s(gt))
    rows = ["# timestamp tx ty tz qx qy qz qw"]
    for stamp, p, q in zip(gt, positions, quats, strict=True):
        rows.append(
            " ".join([sec(stamp), *map(repr, p.tolist()), *map(repr, q[[1, 2, 3, 0]].tolist())])
        )
    (folder / "groundtruth.txt").write_text("\n".join(rows) + "\n")
    return images, img, gt


def test_tum_folder(tmp_path: Path) -> None:
    folder = tmp_path / "rgbd_dataset_freiburg1_xyz"
    images, img, gt = write_tum_folder(folder)
    summary = ingest(folder, tmp_path / "ds", overrides=["splits.guard=0.3"])
    dataset = load_dataset(tmp_path / "ds")
    name = folder.name
    assert_truth(dataset, {name: BagSpec(img, gt)})
    m = dataset.manifest
    for i, stamp in enumerate(exact_stamps(m, {name: BagSpec(img, gt)})):
        assert (dataset.root / m.images[i]).read_bytes() == images[int(stamp)]
    assert summary.format == "tum" and set(m.splits) == {"train", "val", "test"}
    assert m.timestamps[m.splits == "train"].max() < m.timestamps[m.splits == "val"].min()


def test_the_same_recording_ingests_to_the_same_bytes_in_any_clone(
    tmp_path: Path, monkeypatch
) -> None:
    # metadata.json records the source relative to the project: two clones at different
    # paths write identical datasets (and normalised stats), so DVC's run cache and a
    # shared remote serve one clone's outputs to the other.
    metadata = {}
    for clone in ("one", "two"):
        root = tmp_path / clone / "project"
        write_tum_folder(root / "data" / "raw" / "rec")
        monkeypatch.setenv("UWPOSE_ROOT", str(root))
        monkeypatch.chdir(root)
        ingest(Path("data/raw/rec"), Path("data/datasets/rec"), overrides=["splits.guard=0.3"])
        metadata[clone] = (root / "data" / "datasets" / "rec" / "metadata.json").read_bytes()
    assert metadata["one"] == metadata["two"]
    assert load_dataset(Path("data/datasets/rec")).metadata["provenance"]["source"] == (
        "data/raw/rec"
    )
    outside = tmp_path / "elsewhere" / "rec"  # outside the project: the absolute path
    write_tum_folder(outside)
    ingest(outside, Path("data/datasets/outside"), overrides=["splits.guard=0.3"])
    provenance = load_dataset(Path("data/datasets/outside")).metadata["provenance"]
    assert provenance["source"] == str(outside.resolve())


def quat_to_matrix_reference(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Hand-written Hamilton unit quaternion -> rotation matrix (no library)."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_cambridge_matches_hand_written_reference(tmp_path: Path) -> None:
    scene = tmp_path / "KingsCollege"
    rng = np.random.default_rng(3)
    header = (
        "Visual Landmark Dataset V1\n"
        "ImageFile, Camera Position [X Y Z], Camera Orientation [W P Q R]\n\n"
    )
    lists = {"train": header, "test": header}
    rows = {}
    for seq, split in (("seq1", "train"), ("seq2", "train"), ("seq3", "test")):
        (scene / seq).mkdir(parents=True)
        for frame in (7, 1, 4):  # out of order in the list
            c = rng.normal(size=3) * 10
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)  # world-to-camera, either hemisphere
            image = f"{seq}/frame{frame:05d}.png"
            (scene / image).write_bytes(png(frame + 100 * int(seq[-1])))
            lists[split] += f"{image} {' '.join(f'{v:.9f}' for v in [*c, *q])}\n"
            rows[f"{seq}_{frame:06d}"] = (c, q, split)
    for split, text in lists.items():
        (scene / f"dataset_{split}.txt").write_text(text)
    ingest(scene, tmp_path / "ds")
    dataset = load_dataset(tmp_path / "ds")
    m = dataset.manifest
    assert sorted(m.ids) == sorted(rows)
    for i, ident in enumerate(m.ids):
        c, q, split = rows[ident]
        text_c = np.array([float(f"{v:.9f}") for v in c])
        text_q = [float(f"{v:.9f}") for v in q]
        R_cw = quat_to_matrix_reference(*text_q)
        # reference: T_cw = [R | -R c] (dsacstar setup_cambridge.py); T_wc = T_cw^-1
        T_cw = np.eye(4)
        T_cw[:3, :3], T_cw[:3, 3] = R_cw, -R_cw @ text_c
        T_wc = np.linalg.inv(T_cw)
        np.testing.assert_allclose(m.positions[i], T_wc[:3, 3], atol=1e-9)
        np.testing.assert_allclose(
            quat_to_matrix_reference(*m.quaternions[i]), T_wc[:3, :3], atol=1e-9
        )
        assert m.splits[i] == split and m.quaternions[i][0] >= 0
        assert (dataset.root / m.images[i]).read_bytes() == (
            scene / f"{ident[:4]}/frame{int(ident[5:]):05d}.png"
        ).read_bytes()
    # frames of a sequence are in frame order, with timestamps frame / fps
    seq1 = m.sequences == "seq1"
    np.testing.assert_allclose(m.timestamps[seq1], np.array([1, 4, 7]) / 2.0)


def test_sevenscenes_folder(tmp_path: Path) -> None:
    scene = tmp_path / "chess"
    scene.mkdir()
    (scene / "TrainSplit.txt").write_text("sequence1\n")
    (scene / "TestSplit.txt").write_text("sequence2\n")
    expected = {}
    for s in (1, 2):
        folder = scene / f"seq-{s:02d}"
        folder.mkdir(parents=True)
        positions, quats = truth(np.arange(5) * 0.3 + s)
        for f in range(5):
            (folder / f"frame-{f:06d}.color.png").write_bytes(png(10 * s + f))
            (folder / f"frame-{f:06d}.depth.png").write_bytes(png(0))
            np.savetxt(folder / f"frame-{f:06d}.pose.txt", Pose(positions[f], quats[f]).as_matrix())
            expected[f"seq-{s:02d}_{f:06d}"] = (positions[f], quats[f])
    ingest(scene, tmp_path / "ds")
    dataset = load_dataset(tmp_path / "ds")
    m = dataset.manifest
    assert len(m) == 10 and set(m.splits[m.sequences == "seq-01"]) == {"train"}
    assert set(m.splits[m.sequences == "seq-02"]) == {"test"}
    for i, ident in enumerate(m.ids):
        np.testing.assert_allclose(m.positions[i], expected[ident][0], atol=1e-9)
        np.testing.assert_allclose(m.quaternions[i], expected[ident][1], atol=1e-9)
    assert dataset.metadata["cameras"]["left"]["K"] == [
        [585.0, 0, 320.0],
        [0, 585.0, 240.0],
        [0, 0, 1],
    ]
    assert not list((tmp_path / "ds").rglob("*depth*"))


def test_csv_folder_world_to_camera_with_split_column(tmp_path: Path) -> None:
    folder = tmp_path / "survey"
    (folder / "img").mkdir(parents=True)
    t = np.arange(9) * 0.5
    positions, quats = truth(t)
    lines = ["file,right,time,tx,ty,tz,qw,qx,qy,qz,part"]
    for i in range(9):
        cw = Pose(positions[i], quats[i]).inverse()  # T_cw
        for side in ("l", "r"):
            (folder / "img" / f"{side}{i}.jpg").write_bytes(jpeg(i + (side == "r") * 50))
        part = ("train", "val", "test")[i // 3]
        lines.append(
            ",".join(
                [
                    f"img/l{i}.jpg",
                    f"img/r{i}.jpg",
                    str(t[i]),
                    *map(repr, cw.as_vector().tolist()),
                    part,
                ]
            )
        )
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")
    config = {
        "csv": {
            "image": "file",
            "right_image": "right",
            "timestamp": "time",
            "position": ["tx", "ty", "tz"],
            "quaternion": ["qw", "qx", "qy", "qz"],
            "direction": "world_to_camera",
            "split": "part",
        }
    }
    summary = ingest(folder, tmp_path / "ds", config=config)
    assert summary.per_split == {"train": 3, "val": 3, "test": 3}
    dataset = load_dataset(tmp_path / "ds")
    m = dataset.manifest
    np.testing.assert_allclose(m.positions, positions, atol=1e-12)
    np.testing.assert_allclose(m.quaternions, quats, atol=1e-12)
    assert (dataset.root / m.stereo_images[4]).read_bytes() == (
        folder / "img" / "r4.jpg"
    ).read_bytes()


# --- detection, configuration, command line -------------------------------------------------------


def test_format_detection_of_each_layout(tmp_path: Path) -> None:
    from uwpose.ingest.config import load_config
    from uwpose.ingest.formats import detect_format

    cfg = load_config(tmp_path, {})
    bag = write_bag2(tmp_path / "bags_only" / "dive", simple_spec(3))
    assert detect_format(bag, cfg) == "rosbag"  # a ROS 2 bag directory
    assert detect_format(bag.parent, cfg) == "rosbag"  # a folder of bags
    assert detect_format(next(bag.glob("*.mcap")), cfg) == "rosbag"  # a bare MCAP file
    write_euroc(tmp_path / "euroc" / "MH_01", image_stamps(2), 0)
    assert detect_format(tmp_path / "euroc", cfg) == "euroc"
    assert detect_format(tmp_path / "euroc" / "MH_01" / "mav0", cfg) == "euroc"
    with pytest.raises(ValueError, match="source not found"):
        detect_format(tmp_path / "nothing", cfg)


def test_every_shipped_config_is_valid() -> None:
    from uwpose.config import project_root
    from uwpose.ingest.config import load_config

    files = sorted((project_root() / "conf" / "ingest").glob("*.yaml"))
    assert len(files) >= 2
    for path in files:
        cfg = load_config(path.parent, path)
        assert cfg.sync.method in ("auto", "interpolate", "nearest")


def test_cli_overrides_and_summary(tmp_path: Path, caplog) -> None:
    one_bag(tmp_path / "raw", simple_spec(6))
    out = tmp_path / "ds"
    bag = str(tmp_path / "raw" / "bags" / "train")
    argv = ["ingest", bag, "--set", "name=tank_demo", "--out", str(out), "--format", "rosbag"]
    with caplog.at_level(logging.INFO, logger="uwpose"):
        code = run_cli([*argv, "--set", "sync.method=nearest"])
    assert code == 0
    meta = load_dataset(out).metadata
    assert meta["name"] == "tank_demo"
    assert meta["provenance"]["settings"]["sync"]["method"] == "nearest"
    assert "ingested 1 sequence(s) (rosbag)" in caplog.text


def test_t_lr_from_unrectified_camera_infos() -> None:
    """Raw (unrectified) rig: R maps each raw frame into the common rectified frame."""
    from types import SimpleNamespace

    from uwpose.ingest.calib import stereo_from_infos

    t = np.array([0.1, 0.004, -0.003])  # right camera centre in the raw left frame
    r_right = Rotation.from_euler("xyz", [1.0, -2.0, 0.5], degrees=True).as_matrix()
    x = t / np.linalg.norm(t)
    y = np.cross([0, 0, 1.0], x)
    y /= np.linalg.norm(y)
    rect = np.stack([x, y, np.cross(x, y)], axis=1)  # rectified axes in the raw left frame
    b = np.linalg.norm(t)

    def info(R: np.ndarray, tx: float) -> SimpleNamespace:
        return SimpleNamespace(r=R.ravel(), p=[FX, 0, CX, tx, 0, FX, CY, 0, 0, 0, 1, 0])

    t_lr = stereo_from_infos(info(rect.T, 0.0), info(rect.T @ r_right, -FX * b), "test")
    np.testing.assert_allclose(t_lr.position, t, atol=1e-12)
    np.testing.assert_allclose(t_lr.rotation.as_matrix(), r_right, atol=1e-12)
