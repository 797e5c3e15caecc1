"""The synthetic generator (`uwpose generate`): geometry, image formation, output formats.

Recordings are generated at tiny sizes once per module; the tests read them back the
way a user would (rosbags, the EuRoC files, the ground truth CSV, scenario.json).
"""

from __future__ import annotations

import csv
import json
import platform
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from uwpose.cli import main
from uwpose.geometry import Pose
from uwpose.synth import build, generate, pipeline, writers
from uwpose.synth import textures as tex
from uwpose.synth.camera import Intrinsics, camera_rotation
from uwpose.synth.schema import TrainWater
from uwpose.synth.settings import PASSES, Settings, load_water, resolve
from uwpose.synth.water import mix_turbidity, with_particle_load

SPEC_TOPICS = {
    "/stereo/left/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    "/stereo/right/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    "/stereo/left/camera_info": "sensor_msgs/msg/CameraInfo",
    "/stereo/right/camera_info": "sensor_msgs/msg/CameraInfo",
    "/tracking/camera_pose": "geometry_msgs/msg/PoseStamped",
    "/imu/data": "sensor_msgs/msg/Imu",
    "/pressure": "sensor_msgs/msg/FluidPressure",
    "/dvl/twist": "geometry_msgs/msg/TwistWithCovarianceStamped",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}
TANK_ARGS = {"frames": 20, "seed": 3, "size": "240x180"}
SIM_ARGS = {"frames": 40, "seed": 1, "size": "240x180"}


@pytest.fixture(scope="module")
def tank(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tank") / "tank1"
    generate("tank1", out, workers=1, **TANK_ARGS)
    return out


@pytest.fixture(scope="module")
def simulator(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "simulator"
    generate("simulator", out, workers=1, preview=False, **SIM_ARGS)
    return out


def read_bag(path: Path) -> dict[str, list]:
    messages: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            messages.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return messages


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def read_ground_truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    sec_ns = [r["timestamp"].split(".") for r in rows]
    stamps = np.array([int(sec) * 1_000_000_000 + int(frac.ljust(9, "0")) for sec, frac in sec_ns])
    poses = np.array(
        [[float(r[k]) for k in ("px", "py", "pz", "qw", "qx", "qy", "qz")] for r in rows]
    )
    return stamps, poses


# ----------------------------------------------------------------------------- formats


def test_bag_holds_the_spec_topics_and_types(tank: Path) -> None:
    for name in PASSES:
        with AnyReader([tank / "bags" / name]) as reader:
            assert {c.topic: c.msgtype for c in reader.connections} == SPEC_TOPICS
    msgs = read_bag(tank / "bags" / "train")
    left, right = (
        msgs["/stereo/left/image_raw/compressed"],
        msgs["/stereo/right/image_raw/compressed"],
    )
    assert len(left) == len(right) == 11  # 20 frames less 3 per held-out pass
    assert [stamp_ns(m) for m in left] == [stamp_ns(m) for m in right]
    assert {m.header.frame_id for m in left} == {"left_camera_optical_frame"}
    assert {m.format for m in left} == {"jpeg"}
    image = cv2.imdecode(np.asarray(left[0].data), cv2.IMREAD_COLOR)
    assert image.shape == (180, 240, 3)
    info_l, info_r = msgs["/stereo/left/camera_info"][0], msgs["/stereo/right/camera_info"][0]
    assert (info_l.width, info_l.height) == (240, 180)
    fx = info_l.k[0]
    assert info_l.p[3] == 0.0
    assert info_r.p[3] == pytest.approx(-fx * 0.08)
    assert np.allclose(info_l.k.reshape(3, 3), [[fx, 0, 119.5], [0, fx, 89.5], [0, 0, 1]])
    # The tracker runs at its own rate; none of its stamps coincides with an image stamp.
    poses = msgs["/tracking/camera_pose"]
    pose_stamps = np.array([stamp_ns(m) for m in poses])
    image_stamps = np.array([stamp_ns(m) for m in left])
    assert np.all(np.diff(pose_stamps) > 0)
    assert np.median(np.diff(pose_stamps)) == pytest.approx(1e9 / 30, rel=0.05)
    assert not set(pose_stamps) & set(image_stamps)
    assert pose_stamps[0] < image_stamps[0] and pose_stamps[-1] > image_stamps[-1]
    assert {m.header.frame_id for m in poses} == {"tank"}


def test_measured_pose_is_truth_plus_tracking_noise(tank: Path) -> None:
    gt_stamps, gt = read_ground_truth(tank / "ground_truth" / "train.csv")
    msgs = read_bag(tank / "bags" / "train")
    assert list(gt_stamps) == [stamp_ns(m) for m in msgs["/stereo/left/image_raw/compressed"]]
    assert np.allclose(np.linalg.norm(gt[:, 3:], axis=1), 1.0) and np.all(gt[:, 3] >= 0)
    record = json.loads((tank / "scenario.json").read_text())
    motion_passes = build.plan_passes(resolve("tank1", **TANK_ARGS))
    motion, _ = motion_passes["train"]
    pose_msgs = msgs["/tracking/camera_pose"]
    stamps = np.array([stamp_ns(m) for m in pose_msgs])
    measured = np.array(
        [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in pose_msgs]
    )
    true_pos, _ = motion.poses_at(stamps)
    err = np.linalg.norm(measured - true_pos, axis=1)
    sigma = record["poses"]["tracking_noise"]["position_m"]
    assert 0.5 * sigma * np.sqrt(3) < np.sqrt(np.mean(err**2)) < 2.0 * sigma * np.sqrt(3)
    # The ground truth is exact: the same motion evaluated at the image stamps.
    exact, exact_q = motion.poses_at(gt_stamps)
    assert np.allclose(exact, gt[:, :3], atol=2e-9) and np.allclose(exact_q, gt[:, 3:], atol=2e-12)


def test_side_files(tank: Path) -> None:
    for name in ("ingest.yaml", "scenario.json", "preview.png", "trajectory.png"):
        assert (tank / name).stat().st_size > 0
    config = yaml.safe_load((tank / "ingest.yaml").read_text())
    assert config["format"] == "rosbag"
    assert config["topics"]["pose"] == "/tracking/camera_pose"
    assert config["splits"]["names"] == {p: [p] for p in PASSES}
    record = json.loads((tank / "scenario.json").read_text())
    assert record["seed"] == 3 and record["size"] == [240, 180] and record["baseline_m"] == 0.08
    assert record["frames"] == {"train": 11, "val": 3, "test": 3, "unexplored": 3}
    assert record["water"]["name"] == "clear" and len(record["water"]["beta_D"]) == 3
    assert record["water"]["beta_D"] != record["water"]["beta_B"]
    assert cv2.imread(str(tank / "preview.png")).shape[1] > 4 * 150


def test_euroc_layout(simulator: Path) -> None:
    for name, count in (("train", 25), ("val", 5), ("test", 5), ("unexplored", 5)):
        mav0 = simulator / name / "mav0"
        rows = (mav0 / "cam0" / "data.csv").read_text().splitlines()
        assert rows[0] == "#timestamp [ns],filename" and len(rows) == count + 1
        stamp, filename = rows[1].split(",")
        assert filename == f"{stamp}.png"
        for cam in ("cam0", "cam1"):
            assert cv2.imread(str(mav0 / cam / "data" / filename)).shape == (180, 240, 3)
        gt = np.loadtxt(
            mav0 / "state_groundtruth_estimate0" / "data.csv", delimiter=",", comments="#", ndmin=2
        )
        assert gt.shape == (count, 17)
        gt_stamps = [
            line.split(",")[0]
            for line in (mav0 / "state_groundtruth_estimate0" / "data.csv")
            .read_text()
            .splitlines()[1:]
        ]
        assert gt_stamps == [r.split(",")[0] for r in rows[1:]]  # exact poses at the image stamps
        assert np.allclose(np.linalg.norm(gt[:, 4:8], axis=1), 1.0)
        left = yaml.safe_load((mav0 / "cam0" / "sensor.yaml").read_text())
        right = yaml.safe_load((mav0 / "cam1" / "sensor.yaml").read_text())
        assert np.allclose(np.reshape(left["T_BS"]["data"], (4, 4)), np.eye(4))
        t_bs = np.reshape(right["T_BS"]["data"], (4, 4))
        assert np.allclose(t_bs[:3, 3], [0.08, 0.0, 0.0]) and np.allclose(t_bs[:3, :3], np.eye(3))
        assert left["resolution"] == [240, 180]
    assert yaml.safe_load((simulator / "ingest.yaml").read_text())["format"] == "euroc"


def test_generate_then_ingest_gives_a_valid_dataset(tank: Path, tmp_path: Path) -> None:
    from uwpose.dataset import load_dataset

    assert main(["ingest", str(tank), "--out", str(tmp_path / "ds")]) == 0
    dataset = load_dataset(tmp_path / "ds")
    assert sorted(set(dataset.manifest.splits)) == sorted(PASSES)
    _, gt = read_ground_truth(tank / "ground_truth" / "train.csv")
    train = dataset.manifest.select(
        (dataset.manifest.splits == "train") & (dataset.manifest.cameras == "left")
    )
    # Ingestion uses the measured (noisy) pose: within a few tracking sigmas of the truth.
    assert np.max(np.linalg.norm(train.positions - gt[:, :3], axis=1)) < 0.02


# ----------------------------------------------------------------------------- pose and image agree


def _marker_template(marker_id: int, px_per_cell: int = 10) -> np.ndarray:
    pattern = np.pad(tex.marker_pattern(marker_id), tex.QUIET_CELLS, constant_values=1.0)
    return np.kron(pattern, np.ones((px_per_cell, px_per_cell), np.float32))


def _outer_corners(corners: np.ndarray, size: float) -> np.ndarray:
    """Marker corners TL, TR, BR, BL (black square) -> the same of the quiet zone."""
    cell = size / tex.MARKER_CELLS
    ex = (corners[1] - corners[0]) / size  # marker image x (right)
    ey = (corners[3] - corners[0]) / size  # marker image y (down)
    tl = corners[0] - cell * (ex + ey)
    full = size + 2 * cell * tex.QUIET_CELLS
    return np.array([tl, tl + full * ex, tl + full * (ex + ey), tl + full * ey])


def _ncc_shifts(gray: np.ndarray, template: np.ndarray, mask: np.ndarray, radius: int = 3) -> dict:
    ys, xs = np.nonzero(mask)
    t = template[ys, xs]
    t = (t - t.mean()) / (t.std() + 1e-9)
    scores = {}
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            g = gray[ys + dy, xs + dx]
            scores[(dx, dy)] = float(np.mean(t * (g - g.mean()) / (g.std() + 1e-9)))
    return scores


def _marker_checks(
    image: np.ndarray, k: np.ndarray, r_wc: np.ndarray, centre: np.ndarray, markers, visible
) -> list:
    """Best NCC shift of every visible marker's template against the image."""
    h, w = image.shape[:2]
    gray = image.astype(np.float32).mean(axis=-1)
    intr = Intrinsics(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    found = []
    for marker in markers:
        outer = _outer_corners(np.asarray(marker["corners_world"]), marker["size"])
        cam = (outer - centre) @ r_wc
        if np.any(cam[:, 2] < 0.05):
            continue
        uv = intr.project(cam)
        area = cv2.contourArea(uv.astype(np.float32))
        if area < 400 or uv.min() < 6 or uv[:, 0].max() > w - 7 or uv[:, 1].max() > h - 7:
            continue
        if not visible(marker, uv):
            continue
        template = _marker_template(marker["id"])
        n = template.shape[0]
        src = np.array(
            [[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32
        )
        homography = cv2.getPerspectiveTransform(src, uv.astype(np.float32))
        warped = cv2.warpPerspective(template, homography, (w, h), flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(
            np.ones_like(template), homography, (w, h), flags=cv2.INTER_NEAREST
        )
        mask = cv2.erode(mask, np.ones((3, 3), np.uint8)) > 0.5
        scores = _ncc_shifts(gray, warped, mask)
        best = max(scores, key=scores.get)
        found.append((marker["id"], best, scores[best], scores[(0, 0)]))
    return found


def _occlusion_test(scenario: str, args: dict):
    """visible(marker, uv) for a camera pose, from the renderer's own ray cast."""
    settings = resolve(scenario, **args)
    renderer = build.make_renderer(
        settings, build.make_scene(settings), build.make_rig(settings), settings.water
    )
    part_index = {p.name: p.index for p in renderer.scene.parts}

    def for_pose(r_wc: np.ndarray, centre: np.ndarray):
        _, pid, _ = renderer.cast(r_wc, centre)

        def visible(marker, uv) -> bool:
            inner = uv.mean(axis=0) + 0.7 * (uv - uv.mean(axis=0))
            pts = np.vstack([inner, uv.mean(axis=0)]).round().astype(int)
            return bool(np.all(pid[pts[:, 1], pts[:, 0]] == part_index[marker["surface"]]))

        return visible

    return for_pose


def _assert_markers_agree(checks: dict[str, list], minimum: int) -> None:
    for side, found in checks.items():
        assert len(found) >= minimum, f"{side}: too few visible markers to test ({found})"
        for marker_id, best, peak, at_zero in found:
            assert max(abs(best[0]), abs(best[1])) <= 1, (
                f"{side} marker {marker_id}: best shift {best}"
            )
            assert at_zero > 0.6 and peak - at_zero < 0.1, (side, marker_id, peak, at_zero)
        mean_shift = np.mean([b for _, b, _, _ in found], axis=0)
        assert np.all(np.abs(mean_shift) < 0.5), f"{side}: systematic offset {mean_shift}"


def test_markers_reproject_where_the_renderer_drew_them(tank: Path) -> None:
    """Tank bags: project marker corners with the recorded pose (ground truth) and the
    CameraInfo of each camera; the drawn marker must match there, not a pixel off."""
    record = json.loads((tank / "scenario.json").read_text())
    msgs = read_bag(tank / "bags" / "train")
    _, gt = read_ground_truth(tank / "ground_truth" / "train.csv")
    k = msgs["/stereo/left/camera_info"][0].k.reshape(3, 3)
    baseline = -msgs["/stereo/right/camera_info"][0].p[3] / k[0, 0]
    visibility = _occlusion_test("tank1", TANK_ARGS)
    checks = {"left": [], "right": []}
    for i, pose in enumerate(gt):
        t_wl = Pose(pose[:3], pose[3:])
        for side, t_wc in (("left", t_wl), ("right", t_wl * Pose([baseline, 0, 0], [1, 0, 0, 0]))):
            image = cv2.imdecode(
                np.asarray(msgs[f"/stereo/{side}/image_raw/compressed"][i].data), cv2.IMREAD_COLOR
            )
            r_wc, centre = t_wc.rotation.as_matrix(), t_wc.position
            checks[side] += _marker_checks(
                image, k, r_wc, centre, record["markers"], visibility(r_wc, centre)
            )
    _assert_markers_agree(checks, minimum=5)


def test_simulator_markers_reproject_with_euroc_calibration(simulator: Path) -> None:
    """EuRoC folders: body pose from the ground truth, cameras from sensor.yaml (T_BS)."""
    record = json.loads((simulator / "scenario.json").read_text())
    visibility = _occlusion_test("simulator", SIM_ARGS)
    checks = {"cam0": [], "cam1": []}
    for split in ("train", "val", "test"):
        mav0 = simulator / split / "mav0"
        rows = [
            line.split(",")
            for line in (mav0 / "state_groundtruth_estimate0" / "data.csv")
            .read_text()
            .splitlines()[1:]
        ]
        for cam in checks:
            sensor = yaml.safe_load((mav0 / cam / "sensor.yaml").read_text())
            fu, fv, cu, cv = sensor["intrinsics"]
            k = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1]])
            t_bs = Pose.from_matrix(np.reshape(sensor["T_BS"]["data"], (4, 4)))
            for row in rows:
                pose = np.array([float(x) for x in row[1:8]])
                t_wc = Pose(pose[:3], pose[3:]) * t_bs
                image = cv2.imread(str(mav0 / cam / "data" / f"{row[0]}.png"))
                r_wc, centre = t_wc.rotation.as_matrix(), t_wc.position
                checks[cam] += _marker_checks(
                    image, k, r_wc, centre, record["markers"], visibility(r_wc, centre)
                )
    _assert_markers_agree(checks, minimum=3)


def test_the_right_camera_is_offset_by_the_baseline(tank: Path) -> None:
    """Negative control: the left pose does not explain the right image."""
    record = json.loads((tank / "scenario.json").read_text())
    msgs = read_bag(tank / "bags" / "train")
    _, gt = read_ground_truth(tank / "ground_truth" / "train.csv")
    k = msgs["/stereo/left/camera_info"][0].k.reshape(3, 3)
    zero_scores = []
    for i, pose in enumerate(gt):
        image = cv2.imdecode(
            np.asarray(msgs["/stereo/right/image_raw/compressed"][i].data), cv2.IMREAD_COLOR
        )
        wrong = Pose(pose[:3], pose[3:])
        found = _marker_checks(
            image,
            k,
            wrong.rotation.as_matrix(),
            wrong.position,
            record["markers"],
            lambda m, uv: True,
        )
        zero_scores += [at_zero for *_, at_zero in found]
    assert zero_scores and np.median(zero_scores) < 0.4


def test_ray_cast_range_and_projection_agree() -> None:
    """A camera at a known pose in the tank: range to the far wall and the part hit."""
    settings = resolve("tank1", frames=20, size="64x48")
    renderer = build.make_renderer(
        settings, build.make_scene(settings), build.make_rig(settings), settings.water
    )
    r_wc = camera_rotation(np.array([0.0]), np.array([0.0]), np.array([0.0])).as_matrix()[0]
    centre = np.array([0.0, 0.1, 0.45])
    t, pid, (dx, dy, dz) = renderer.cast(r_wc, centre)
    k = renderer.rig.intrinsics
    # The optical axis (principal point, between the four central pixels) meets x = 0.8.
    centre_px = t[23:25, 31:33]
    assert np.allclose(centre_px.mean(), 0.8 / np.mean(renderer.dirs[23:25, 31:33, 2]), rtol=1e-4)
    assert {renderer.scene.parts[i].name for i in pid[20:28, 28:36].ravel()} == {"tank.wall_xpos"}
    # Hit points re-project onto their own pixels.
    v, u = 10, 50
    point = centre + t[v, u] * np.array([dx[v, u], dy[v, u], dz[v, u]])
    uv = k.project(((point - centre) @ r_wc)[None])[0]
    assert np.allclose(uv, [u, v], atol=1e-3)


def test_renderer_memory_stays_in_the_heap_on_glibc() -> None:
    """Fixed malloc thresholds (no page faults per frame) where the C library allows it."""
    assert pipeline.keep_freed_memory() is (platform.libc_ver()[0] == "glibc")


def _png_settings(png: dict) -> Settings:
    settings = resolve("simulator", frames=40, size="64x48")
    return replace(settings, spec=replace(settings.spec, png=replace(settings.spec.png, **png)))


def test_png_settings_come_from_the_scenario_and_stay_lossless() -> None:
    ramp = np.arange(64, dtype=np.uint8)[None, :, None] * 3  # a ramp with camera-like noise
    image = ramp + np.random.default_rng(0).integers(0, 8, (48, 64, 3), dtype=np.uint8)
    sizes = {}
    for level in (0, 1):
        codec = pipeline.encoding(_png_settings({"compression": level, "filter": "none"}))
        assert codec["params"][:2] == [cv2.IMWRITE_PNG_COMPRESSION, level]
        ok, data = cv2.imencode(codec["ext"], image, codec["params"])
        assert ok and np.array_equal(cv2.imdecode(data, cv2.IMREAD_UNCHANGED), image)
        sizes[level] = data.size
    assert sizes[0] > 64 * 48 * 3 > sizes[1]  # level 0 stores the rows, level 1 codes them


@pytest.mark.parametrize(
    ("png", "message"),
    [
        ({"compression": 12}, "png.compression must be a zlib level 0..9, got 12"),
        ({"filter": "best"}, "png.filter must be one of ['adaptive', 'avg', 'none', 'paeth'"),
        ({"strategy": "zip"}, "png.strategy must be one of ['default', 'filtered', 'fixed'"),
    ],
)
def test_bad_png_settings_name_the_key(png: dict, message: str) -> None:
    with pytest.raises(ValueError, match="^scenario 'simulator': ") as info:
        pipeline.encoding(_png_settings(png))
    assert message in str(info.value)


# ----------------------------------------------------------------------------- water


def _contrast_by_range(water_name: str) -> tuple[float, float]:
    settings = resolve("tank1", frames=20, size="160x120", water=water_name)
    scene = build.make_scene(settings)
    renderer = build.make_renderer(settings, scene, build.make_rig(settings), settings.water)
    passes = build.plan_passes(settings)
    build.with_exposure(settings, renderer, passes)
    near, far = [], []
    for yaw in (0.0, 90.0, 180.0, -90.0):
        r_wc = camera_rotation(np.array([yaw]), np.array([20.0]), np.array([0.0])).as_matrix()[0]
        centre = np.array([0.0, 0.0, 0.5])
        image = renderer.render(r_wc, centre, 0.0, False, None).astype(np.float32).mean(-1)
        _, rng = renderer.radiance(r_wc, centre, 0.0, False)
        local_mean = cv2.blur(image, (7, 7))
        local_std = np.sqrt(np.maximum(cv2.blur(image**2, (7, 7)) - local_mean**2, 0))
        contrast = local_std / (local_mean + 1.0)
        near.append(contrast[rng < 0.6])
        far.append(contrast[(rng > 0.9) & (rng < 10)])
    return float(np.mean(np.concatenate(near))), float(np.mean(np.concatenate(far)))


def test_turbid_water_has_lower_contrast_at_range_than_clear() -> None:
    clear_near, clear_far = _contrast_by_range("clear")
    turbid_near, turbid_far = _contrast_by_range("turbid")
    assert turbid_far < 0.6 * clear_far
    # ... and the loss grows with range: far surfaces lose more than near ones.
    assert turbid_far / clear_far < turbid_near / clear_near


def _detail_snr(water_name: str) -> tuple[float, float]:
    """(gain, detail SNR): high-pass texture signal over sensor noise, at the normalised
    64 px size (INTER_AREA, as ``uwpose normalise``), over a few tank1 views."""
    settings = resolve("tank1", frames=20, size="160x120", water=water_name)
    scene = build.make_scene(settings)
    renderer = build.make_renderer(settings, scene, build.make_rig(settings), settings.water)
    build.with_exposure(settings, renderer, build.plan_passes(settings))

    def small(image: np.ndarray) -> np.ndarray:
        return cv2.resize(image.astype(np.float32), (64, 64), interpolation=cv2.INTER_AREA)

    detail, noise = [], []
    for yaw in (0.0, 90.0, 180.0):
        r_wc = camera_rotation(np.array([yaw]), np.array([15.0]), np.array([0.0])).as_matrix()[0]
        centre = np.array([0.0, 0.0, 0.45])
        clean = small(renderer.render(r_wc, centre, 0.0, False, None))
        noisy = [
            small(renderer.render(r_wc, centre, 0.0, False, np.random.default_rng(k)))
            for k in (1, 2)
        ]
        detail.append(np.std(clean - cv2.GaussianBlur(clean, (0, 0), 2.0)))
        noise.append(np.std(noisy[0] - noisy[1]) / np.sqrt(2))
    return renderer.sensor.gain, float(np.mean(detail) / np.mean(noise))


def test_turbid_water_leaves_less_detail_above_the_noise_at_64_px() -> None:
    """The camera is set up for clear water: darker water is brought up by gain, so its
    attenuated detail meets amplified noise (measured: SNR 37, 16, 3)."""
    clear_gain, clear = _detail_snr("clear")
    turbid_gain, turbid = _detail_snr("turbid")
    very_gain, very = _detail_snr("very_turbid")
    assert clear_gain == 1.0 and 1.3 < turbid_gain < very_gain
    assert turbid < 0.6 * clear and very < 0.25 * clear
    assert very > 1.0  # still above the noise: very turbid, not blind


def test_gain_amplifies_shot_and_read_noise() -> None:
    """Poisson-Gaussian noise at gain g: variance g * shot * x + (g * read)^2."""
    settings = resolve("tank1", frames=20, size="160x120")
    renderer = build.make_renderer(
        settings, build.make_scene(settings), build.make_rig(settings), settings.water
    )
    flat = np.full((120, 160, 3), 0.1, np.float32)
    sensor = renderer.sensor
    spreads = {}
    for gain in (1.0, 4.0):
        renderer.sensor = replace(sensor, exposure=1.0, gain=gain)
        out = renderer.expose(flat, np.random.default_rng(0)).astype(float)
        spreads[gain] = out.std()
    x, shot, read = 0.1, sensor.shot_noise, sensor.read_noise
    expected = np.sqrt((4 * shot * x + (4 * read) ** 2) / (shot * x + read**2))
    assert spreads[4.0] / spreads[1.0] == pytest.approx(expected, rel=0.1)


def test_particles_light_up_in_front_of_the_scene_only() -> None:
    settings = resolve("tank1", frames=20, size="160x120", water="turbid")
    renderer = build.make_renderer(
        settings, build.make_scene(settings), build.make_rig(settings), settings.water
    )
    r_wc = camera_rotation(np.array([0.0]), np.array([0.0]), np.array([0.0])).as_matrix()[0]
    centre = np.array([0.0, 0.0, 0.45])
    # Both on the optical axis' pixel column: one 0.3 m ahead, one behind the far wall.
    particles = (np.array([[0.3, 0.05, 0.45], [1.2, -0.05, 0.45]]), np.array([0.004, 0.004]))
    clean, _ = renderer.radiance(r_wc, centre, 0.0, False)
    specks, _ = renderer.radiance(r_wc, centre, 0.0, False, particles)
    added = (specks - clean).sum(axis=-1)
    k = renderer.rig.intrinsics
    front = k.project(((particles[0][0] - centre) @ r_wc)[None])[0]
    behind = k.project(((particles[0][1] - centre) @ r_wc)[None])[0]
    assert added.min() >= 0.0
    near = added[int(front[1]) - 1 : int(front[1]) + 2, int(front[0]) - 1 : int(front[0]) + 2]
    hidden = added[int(behind[1]) - 1 : int(behind[1]) + 2, int(behind[0]) - 1 : int(behind[0]) + 2]
    assert near.sum() > 0.05 and hidden.sum() == 0.0
    assert np.count_nonzero(added) <= 8  # a speck, not a smear


def test_turbidity_interpolates_between_presets() -> None:
    clear, very = load_water("clear"), load_water("very_turbid")
    assert np.allclose(mix_turbidity(clear, very, 0.0).b, clear.b)
    assert np.allclose(mix_turbidity(clear, very, 1.0).c, very.c)
    mid = mix_turbidity(clear, very, 0.5)
    assert np.all(clear.b < mid.b) and np.all(mid.b < very.b)


def test_particle_load_scales_scattering_not_absorption() -> None:
    turbid = load_water("turbid")
    double = with_particle_load(turbid, 2.0)
    assert np.allclose(double.a, turbid.a) and np.allclose(double.b, 2 * turbid.b)
    assert np.allclose(double.c, turbid.a + 2 * turbid.b)  # direct signal: beta_D = c
    assert np.allclose(double.beta_B - double.a, 2 * (turbid.beta_B - turbid.a))
    assert double.particles_per_m3 == 2 * turbid.particles_per_m3
    assert with_particle_load(turbid, 1.0) is turbid


def test_each_pass_is_rendered_in_its_own_particle_load(tmp_path: Path) -> None:
    """Passes are separate recordings: each draws its particle load, seeded, recorded."""
    args = {"frames": 20, "size": "48x36", "water": "turbid"}
    loads = build.particle_loads(resolve("tank1", seed=3, **args))
    held_out = [loads[name][0] for name in PASSES[1:]]
    assert len(set(held_out)) == 3 and all(0.3 < v < 3.0 for v in held_out)
    assert build.particle_loads(resolve("tank1", seed=3, **args)) == loads
    assert build.particle_loads(resolve("tank1", seed=4, **args)) != loads
    constant = resolve("tank1", seed=3, water_variation=0.0, **args)
    assert set(sum(build.particle_loads(constant).values(), [])) == {1.0}
    out = tmp_path / "rec"
    generate("tank1", out, seed=3, preview=False, **args)
    water = json.loads((out / "scenario.json").read_text())["water"]
    assert water["particle_load"] == loads and water["variation"] == 0.25
    # the test pass's renderer sees the test pass's water, with the recording's exposure
    settings = resolve("tank1", seed=3, **args)
    renderer = build.make_renderer(
        settings, build.make_scene(settings), build.make_rig(settings), settings.water
    )
    test = build.pass_renderer(settings, renderer, loads["test"][0])
    assert np.allclose(test.water.b, settings.water.b * loads["test"][0])
    assert test.sensor is renderer.sensor


def test_training_pass_cycles_through_water_levels_that_bound_val_and_test() -> None:
    """The training session is several dives: every level appears in every cycle of
    blocks, and the re-inspection passes' water lies inside the trained range."""
    for seed in range(8):
        loads = build.particle_loads(resolve("simulator", seed=seed, frames=40, size="48x36"))
        train = loads["train"]
        assert len(train) == 16 and len(set(train)) == 4
        for cycle in range(4):
            assert len(set(train[4 * cycle : 4 * cycle + 4])) == 4
        low, high = min(train), max(train)
        assert np.isclose(np.log(low), -np.log(high))  # quantiles symmetric about the preset
        for name in ("val", "test"):
            assert low <= loads[name][0] <= high
    blocks = build.water_blocks(640, 16)
    assert blocks[0] == 0 and blocks[-1] == 15 and np.all(np.bincount(blocks) == 40)


def test_train_water_levels_must_fit_the_blocks() -> None:
    settings = resolve("tank1", seed=1, frames=20, size="48x36")
    spec = replace(settings.spec, train_water=TrainWater(levels=5, blocks=4))
    with pytest.raises(ValueError, match="train_water: expected 1 <= levels <= blocks"):
        build.particle_loads(replace(settings, spec=spec))


# ----------------------------------------------------------------------------- determinism


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_same_seed_same_bytes_in_any_number_of_workers(tank: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    generate("tank1", again, workers=2, **TANK_ARGS)
    first, second = _tree_bytes(tank), _tree_bytes(again)
    assert first.keys() == second.keys()
    assert [name for name in first if first[name] != second[name]] == []


def test_other_seed_other_textures_and_motion(tmp_path: Path) -> None:
    args = {"frames": 20, "size": "64x48", "workers": 1, "preview": False}
    generate("tank1", tmp_path / "a", seed=5, **args)
    generate("tank1", tmp_path / "b", seed=6, **args)
    for split in ("train", "val", "test"):
        _, gt_a = read_ground_truth(tmp_path / "a" / "ground_truth" / f"{split}.csv")
        _, gt_b = read_ground_truth(tmp_path / "b" / "ground_truth" / f"{split}.csv")
        assert 1e-4 < np.max(np.abs(gt_a[:, :3] - gt_b[:, :3])) < 0.05  # same route, other wobble
    a = read_bag(tmp_path / "a" / "bags" / "train")["/stereo/left/image_raw/compressed"][0].data
    b = read_bag(tmp_path / "b" / "bags" / "train")["/stereo/left/image_raw/compressed"][0].data
    assert bytes(a) != bytes(b)
    tex_a = build.make_scene(resolve("tank1", seed=5, frames=20)).textures[0]
    tex_b = build.make_scene(resolve("tank1", seed=6, frames=20)).textures[0]
    assert np.mean(np.abs(tex_a - tex_b)) > 0.05


# ----------------------------------------------------------------------------- bad arguments


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["submarine"], "unknown scenario 'submarine'; known: simulator, tank1, tank2"),
        (["tank1", "--frames", "0"], "--frames must be a positive number"),
        (["tank1", "--frames", "-3"], "--frames must be a positive number"),
        (["tank1", "--frames", "8"], "too few for 4 passes"),
        (["tank1", "--water", "mud"], "unknown water preset 'mud'"),
        (["tank1", "--size", "640by480"], "--size must be WIDTHxHEIGHT"),
        (["tank1", "--size", "8x8"], "--size must be between"),
        (["tank1", "--turbidity", "1.5"], "--turbidity must lie in [0, 1]"),
        (["tank1", "--water", "clear", "--turbidity", "0.5"], "not both"),
        (["tank1", "--baseline", "0"], "--baseline must be in (0, 1]"),
        (["tank1", "--water-variation", "-1"], "--water-variation must be in [0, 1], got -1.0"),
    ],
)
def test_bad_arguments_fail_clearly_and_leave_nothing(
    args, message, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "new" / "rec"
    code = main(["generate", *args, "--out", str(out), "--quiet"])
    assert code == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_unwritable_output_fails_before_rendering(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert (
        main(["generate", "tank1", "--out", str(blocker / "rec"), "--frames", "20", "--quiet"]) == 2
    )
    assert "is not a writable directory" in capsys.readouterr().err
    assert main(["generate", "tank1", "--out", str(blocker), "--frames", "20", "--quiet"]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_failure_while_writing_leaves_nothing(tmp_path: Path, monkeypatch) -> None:
    """An error mid-way (here: the encoder) removes the partial recording and new folders."""

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(writers.BagWriter, "write_frame", broken)
    with pytest.raises(OSError, match="disk full"):
        generate("tank1", tmp_path / "a" / "b" / "rec", frames=20, size="32x24", preview=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("scenario", ["tank1", "tank2", "simulator"])
@pytest.mark.parametrize("frames", [200, 900, None])
def test_every_pass_stays_within_the_vehicles_limits(scenario: str, frames: int | None) -> None:
    """Peak speed, acceleration, turn rate and angular acceleration of the true motion (plan
    plus wobble, finely sampled) stay within the scenario's limits, at demo and full frame
    counts and for a recording far too short for its route: the IMU of a real ROV never
    saw the 7 m/s^2 lane changes and the cusped yaw sweeps the plans once had."""
    settings = resolve(scenario, frames=frames, seed=1)
    traj = settings.spec.trajectory
    dt = 0.005
    for name, (motion, stamps) in build.plan_passes(settings).items():
        t = np.arange(stamps[0], stamps[-1], int(dt * 1e9))
        position, quaternion = motion.poses_at(t)
        velocity = np.gradient(position, dt, axis=0)
        accel = np.gradient(velocity, dt, axis=0)
        rotation = Rotation.from_quat(quaternion, scalar_first=True)
        rate = np.degrees((rotation[:-1].inv() * rotation[1:]).as_rotvec()) / dt
        angular_accel = np.diff(rate, axis=0) / dt
        peaks = [
            np.linalg.norm(v, axis=1)[2:-2].max() for v in (velocity, accel, rate, angular_accel)
        ]
        limits = [
            traj.max_speed_mps,
            traj.max_accel_mps2,
            traj.max_turn_rate_dps,
            traj.max_angular_accel_dps2,
        ]
        # 10 % for the wobble on top of the plan (a few mm and tenths of a degree).
        for peak, limit, what in zip(
            peaks, limits, ["speed", "accel", "rate", "ang accel"], strict=True
        ):
            assert peak <= 1.1 * limit, f"{scenario} {name}: peak {what} {peak:.3g} > {limit}"
