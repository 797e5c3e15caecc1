"""Vehicle sensors: simulated IMU, pressure and DVL, their recording, ingest and tables.

The simulation is checked against the true motion (a strap-down integration of the
noise-free IMU, the noise statistics against the configured densities), the recordings
are read back the way a user would (bags with rosbags, the EuRoC CSVs), and the dataset
tables after `uwpose ingest` against the truth. Recordings are tiny (32 x 24 pixels).
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from conftest import write_toy_dataset
from uwpose.dataset import (
    SENSOR_COLUMNS,
    DatasetError,
    SensorTable,
    dataset_fingerprint,
    file_sha256,
    load_dataset,
    write_dataset,
)
from uwpose.errors import RecordingError
from uwpose.geometry import Pose
from uwpose.ingest import ingest
from uwpose.ingest.model import SensorStream
from uwpose.synth import build, generate, sensors
from uwpose.synth.camera import camera_rotation
from uwpose.synth.settings import resolve

TANK_ARGS = {"frames": 20, "seed": 3, "size": "32x24"}
SIM_ARGS = {"frames": 40, "seed": 1, "size": "32x24"}
G = 9.81


@pytest.fixture(scope="module")
def tank(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tank") / "tank1"
    generate("tank1", out, workers=1, preview=False, **TANK_ARGS)
    return out


@pytest.fixture(scope="module")
def simulator(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "simulator"
    generate("simulator", out, workers=1, preview=False, **SIM_ARGS)
    return out


def _pass(scenario: str, args: dict, name: str = "train"):
    settings = resolve(scenario, **args)
    motion, stamps = build.plan_passes(settings)[name]
    return settings, motion, stamps


def _quiet(spec, **imu):
    """The scenario's sensor spec with IMU terms replaced (e.g. noise off)."""
    return replace(spec, imu=replace(spec.imu, **imu))


NO_IMU_NOISE = {
    "gyro_noise_density": 0.0,
    "gyro_random_walk": 0.0,
    "gyro_bias_std": 0.0,
    "accel_noise_density": 0.0,
    "accel_random_walk": 0.0,
    "accel_bias_std": 0.0,
}


def _imu(spec, motion, stamps, seed: int = 0) -> sensors.ImuData:
    t_bc = sensors.extrinsic_pose(spec.T_body_camera)
    rngs = [np.random.default_rng([seed, k]) for k in range(2)]
    return sensors.simulate_imu(spec.imu, spec.gravity_mps2, motion, t_bc, stamps, *rngs)


# ----------------------------------------------------------------------------- simulation


def test_camera_matrices_equal_camera_rotation() -> None:
    angles = np.random.default_rng(0).uniform(-180.0, 180.0, (200, 3))
    reference = camera_rotation(angles[:, 0], angles[:, 1], angles[:, 2]).as_matrix()
    assert np.allclose(sensors.camera_matrices(angles), reference, atol=1e-14)


def _exp(rotvec: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rotvec).as_matrix()


@pytest.mark.parametrize(("scenario", "args"), [("tank1", TANK_ARGS), ("simulator", SIM_ARGS)])
def test_strapdown_integration_reproduces_the_true_motion(scenario: str, args: dict) -> None:
    """Noise-free gyro and specific force, integrated from the true state at the start of
    a 3 s window (second order: mean rate per step, trapezoidal acceleration), give back the
    true camera poses T_WC = T_WB T_BC: the readings are the motion's derivatives in the
    conventions of the brief (f_B = R_WB^T (a_W - g_W), w_B in the body frame)."""
    settings, motion, stamps = _pass(scenario, args)
    # At 1 kHz the integration's own error stays far below the tolerance even where tank1's
    # route changes lanes (legs of 5 cm in 0.2 s: up to 7 m/s^2, docs/sensors.md).
    spec = _quiet(settings.spec.sensors, rate_hz=1000.0, **NO_IMU_NOISE)
    t_bc = sensors.extrinsic_pose(spec.T_body_camera)
    start = int(stamps[0]) + int(0.4 * motion.duration_s * 1e9)
    window = sensors.sample_stamps(start, start + 3_000_000_000, spec.imu.rate_hz)
    imu = _imu(spec, motion, window)
    truth = sensors.body_motion(motion, t_bc, window[:1])
    r, p, v = truth.rotation[0], truth.position[0], truth.velocity[0]
    g_w = np.array([0.0, 0.0, -G])
    dt = np.diff(window) / 1e9
    for k in range(len(window) - 1):
        a0 = r @ imu.accel[k] + g_w
        r_next = r @ _exp(0.5 * (imu.gyro[k] + imu.gyro[k + 1]) * dt[k])
        a1 = r_next @ imu.accel[k + 1] + g_w
        p = p + v * dt[k] + (2 * a0 + a1) / 6 * dt[k] ** 2
        v = v + 0.5 * (a0 + a1) * dt[k]
        r = r_next
    camera = Pose(p, Rotation.from_matrix(r).as_quat(scalar_first=True)) * t_bc
    true_p, true_q = motion.poses_at(window[-1:])
    assert np.linalg.norm(camera.position - true_p[0]) < 1e-3  # 1 mm after 3 s
    angle = Rotation.from_quat(true_q[0], scalar_first=True).inv() * camera.rotation
    assert np.degrees(angle.magnitude()) < 0.01
    # The vehicle moves: this is not a comparison of a standing still IMU.
    start_p, _ = motion.poses_at(window[:1])
    assert np.linalg.norm(true_p[0] - start_p[0]) > 0.05


def test_imu_white_noise_and_bias_walk_follow_the_configured_densities() -> None:
    settings, motion, stamps = _pass("tank1", TANK_ARGS)
    spec = settings.spec.sensors
    window = sensors.sample_stamps(int(stamps[0]), int(stamps[0]) + 60_000_000_000, 100.0)
    truth = _imu(_quiet(spec, **NO_IMU_NOISE), motion, window)
    rate = spec.imu.rate_hz
    white = _imu(
        _quiet(
            spec, gyro_random_walk=0.0, gyro_bias_std=0.0, accel_random_walk=0.0, accel_bias_std=0.0
        ),
        motion,
        window,
    )
    for measured, true, density in (
        (white.gyro, truth.gyro, spec.imu.gyro_noise_density),
        (white.accel, truth.accel, spec.imu.accel_noise_density),
    ):
        std = np.std(measured - true, axis=0)
        assert np.allclose(std, density * np.sqrt(rate), rtol=0.05)
    walk = _imu(
        _quiet(
            spec,
            gyro_noise_density=0.0,
            accel_noise_density=0.0,
            gyro_bias_std=0.0,
            accel_bias_std=0.0,
        ),
        motion,
        window,
    )
    for measured, true, bias, density in (
        (walk.gyro, truth.gyro, walk.gyro_bias, spec.imu.gyro_random_walk),
        (walk.accel, truth.accel, walk.accel_bias, spec.imu.accel_random_walk),
    ):
        assert np.allclose(measured - true, bias, atol=1e-9)  # the recorded bias is the error
        steps = np.std(np.diff(bias, axis=0), axis=0)
        assert np.allclose(steps, density / np.sqrt(rate), rtol=0.05)


def test_dropouts_come_in_seeded_runs() -> None:
    a = sensors.dropout_mask(np.random.default_rng(5), 20000, 0.01, 6)
    b = sensors.dropout_mask(np.random.default_rng(5), 20000, 0.01, 6)
    assert np.array_equal(a, b)
    starts = np.flatnonzero(np.diff(a.astype(int)) == 1)
    assert 100 < len(starts) < 250  # ~ 20000 x 0.01 x (fraction not already lost)
    assert 4.5 < a.sum() / len(starts) < 7.5  # mean run length ~ 6 pings


# ----------------------------------------------------------------------------- recordings


def _bag(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append((raw, reader.deserialize(raw, conn.msgtype)))
    return out


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_bag_sensor_messages_and_extrinsics(tank: Path) -> None:
    settings, motion, stamps = _pass("tank1", TANK_ARGS)
    spec = settings.spec.sensors
    msgs = _bag(tank / "bags" / "train")
    imu = [m for _, m in msgs["/imu/data"]]
    assert {m.header.frame_id for m in imu} == {"imu_link"}
    imu_stamps = np.array([_stamp(m) for m in imu])
    assert imu_stamps[0] == stamps[0] and imu_stamps[-1] <= stamps[-1]
    assert np.allclose(np.diff(imu_stamps), 1e9 / spec.imu.rate_hz, atol=1)
    assert imu[0].orientation_covariance[0] == -1.0  # no orientation estimate
    # The bytes written by the batch serialiser are those rosbags writes for the message.
    store = get_typestore(Stores.ROS2_HUMBLE)
    for topic, msgtype in (
        ("/imu/data", "sensor_msgs/msg/Imu"),
        ("/pressure", "sensor_msgs/msg/FluidPressure"),
        ("/dvl/twist", "geometry_msgs/msg/TwistWithCovarianceStamped"),
    ):
        for raw, msg in msgs[topic][:3] + msgs[topic][-2:]:
            assert bytes(store.serialize_cdr(msg, msgtype)) == bytes(raw)
    ((tf_raw, tf),) = msgs["/tf_static"]
    by_child = {t.child_frame_id: t for t in tf.transforms}
    camera = by_child["left_camera_optical_frame"].transform
    assert by_child["left_camera_optical_frame"].header.frame_id == "imu_link"
    assert np.allclose(
        [camera.translation.x, camera.translation.y, camera.translation.z],
        spec.T_body_camera.position,
    )
    q = camera.rotation
    assert np.allclose([q.w, q.x, q.y, q.z], spec.T_body_camera.quaternion)
    assert set(by_child) == {"left_camera_optical_frame", "pressure_link", "dvl_link"}
    # Same seed, same messages: the sensors are simulated again identically.
    again = build.measured_sensors(settings, 0, motion, stamps, 0.92)
    assert np.array_equal(imu_stamps, again.imu.stamps_ns)
    gyro = np.array(
        [[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu]
    )
    assert np.array_equal(gyro, again.imu.gyro)


def test_euroc_sensor_folders(simulator: Path) -> None:
    mav0 = simulator / "train" / "mav0"
    lines = (mav0 / "imu0" / "data.csv").read_text().splitlines()
    assert lines[0] == (
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
        "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
    )
    imu_yaml = yaml.safe_load((mav0 / "imu0" / "sensor.yaml").read_text())
    assert imu_yaml["sensor_type"] == "imu" and imu_yaml["rate_hz"] == 100.0
    assert imu_yaml["gyroscope_noise_density"] == pytest.approx(6.98e-5)
    t_bc = sensors.extrinsic_pose(resolve("simulator", **SIM_ARGS).spec.sensors.T_body_camera)
    # body of the folder = cam0, so imu0's T_BS is T_CB, Kalibr's cam0 T_cam_imu.
    t_bs = np.reshape(imu_yaml["T_BS"]["data"], (4, 4))
    assert np.allclose(t_bs, t_bc.inverse().as_matrix())
    kalibr = yaml.safe_load((simulator / "calibration" / "camchain-imucam.yaml").read_text())
    assert np.allclose(kalibr["cam0"]["T_cam_imu"], t_bs)
    assert (mav0 / "depth0" / "data.csv").read_text().startswith("#timestamp [ns],p [Pa]\n")
    assert (
        (mav0 / "dvl0" / "data.csv")
        .read_text()
        .startswith("#timestamp [ns],v_x [m s^-1],v_y [m s^-1],v_z [m s^-1]\n")
    )
    # The ground truth carries the IMU's true biases (EuRoC's b_w, b_a columns).
    gt = np.loadtxt(mav0 / "state_groundtruth_estimate0" / "data.csv", delimiter=",", comments="#")
    assert np.all(np.abs(gt[:, 11:14]) > 0) and np.all(np.abs(gt[:, 14:17]) > 0)


def test_sensor_files_are_byte_deterministic(simulator: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    generate("simulator", again, workers=1, preview=False, **SIM_ARGS)
    for rel in (
        "train/mav0/imu0/data.csv",
        "train/mav0/depth0/data.csv",
        "unexplored/mav0/dvl0/data.csv",
        "calibration/camchain-imucam.yaml",
        "ingest.yaml",
    ):
        assert file_sha256(simulator / rel) == file_sha256(again / rel), rel


# ----------------------------------------------------------------------------- ingest


@pytest.fixture(scope="module")
def tank_dataset(tank: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "tank1"
    summary = ingest(tank, out)
    rows = summary.sensors["train"]
    assert set(rows) == {"imu", "depth", "dvl"} and rows["imu"] > 5 * rows["depth"]
    assert "sensor tables: depth " in summary.format_text()
    return out


def test_tank_round_trip_tables_equal_truth_plus_noise(tank_dataset: Path) -> None:
    settings, motion, stamps = _pass("tank1", TANK_ARGS)
    spec = settings.spec.sensors
    t_bc = sensors.extrinsic_pose(spec.T_body_camera)
    dataset = load_dataset(tank_dataset)
    assert dataset.sensor_sequences() == ["test", "train", "unexplored", "val"]
    tables = dataset.sensors("train")
    meta = dataset.metadata["sensors"]
    assert meta["units"] == {k: SENSOR_COLUMNS[k] for k in ("depth", "dvl", "imu")}
    assert meta["extrinsics"]["T_body_camera"] == {
        "position": list(spec.T_body_camera.position),
        "quaternion": list(spec.T_body_camera.quaternion),
    }
    assert meta["frame_ids"]["imu"] == "imu_link"
    # Depth: the pressure port's world height plus centimetre noise (surface of the tank).
    depth = tables["depth"]
    true_z = sensors.sensor_height(motion, t_bc, np.asarray(spec.depth.position), depth.stamps_ns)
    error = depth.column("z") - true_z
    assert abs(np.mean(error)) < 4 * spec.depth.noise_m / np.sqrt(len(error))
    assert np.std(error) == pytest.approx(spec.depth.noise_m, rel=0.15)
    # DVL: the true velocity of the DVL in its own frame, mm/s noise, some pings lost.
    dvl = tables["dvl"]
    # The truth from the DVL origin's world positions 1 ms either side, rotated into the
    # DVL frame (independent of the simulator's own velocity formula).
    t_bd = sensors.extrinsic_pose(spec.dvl.T_body_dvl)
    r_bd = t_bd.rotation.as_matrix()

    def dvl_origin(stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        state = sensors.body_motion(motion, t_bc, stamps)
        return state.position + state.rotation @ t_bd.position, state.rotation @ r_bd

    ahead, _ = dvl_origin(dvl.stamps_ns + 1_000_000)
    behind, _ = dvl_origin(dvl.stamps_ns - 1_000_000)
    _, r_wd = dvl_origin(dvl.stamps_ns)
    true_v = np.einsum("nji,nj->ni", r_wd, (ahead - behind) / 2e-3)
    assert np.std(dvl.values - true_v) == pytest.approx(spec.dvl.noise_mps, rel=0.15)
    state = sensors.body_motion(motion, t_bc, dvl.stamps_ns)
    assert np.allclose(sensors.dvl_velocity(state, t_bd), true_v, atol=1e-4)
    assert np.max(np.abs(true_v)) > 0.05  # the vehicle moves
    grid = sensors.sample_stamps(int(stamps[0]), int(stamps[-1]), spec.dvl.rate_hz)
    assert set(dvl.stamps_ns) < set(grid) and len(dvl) < len(grid)
    # IMU: the true rate and specific force plus noise and a small bias.
    imu = tables["imu"]
    truth = _imu(_quiet(spec, **NO_IMU_NOISE), motion, imu.stamps_ns)
    gyro_error = imu.values[:, :3] - truth.gyro
    white = spec.imu.gyro_noise_density * np.sqrt(spec.imu.rate_hz)
    assert np.std(gyro_error - gyro_error.mean(axis=0), axis=0) == pytest.approx(
        [white] * 3, rel=0.2
    )
    assert np.allclose(imu.values[:, 3:], truth.accel, atol=0.2)


def test_fingerprint_covers_the_sensor_tables(tank_dataset: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(tank_dataset, copy)
    before = dataset_fingerprint(copy)
    table = copy / "sensors" / "val" / "depth.csv"
    lines = table.read_text().splitlines()
    stamp, value = lines[5].split(",")
    lines[5] = f"{stamp},{float(value) + 0.001!r}"
    table.write_text("\n".join(lines) + "\n")
    assert dataset_fingerprint(copy) != before
    load_dataset(copy)  # still valid


def test_augment_keeps_the_sensor_tables(tank_dataset: Path, tmp_path: Path) -> None:
    from uwpose.augment import augment_stereo

    augmented = augment_stereo(tank_dataset, tmp_path / "aug")
    source = load_dataset(tank_dataset)
    assert augmented.sensor_sequences() == source.sensor_sequences()
    for kind, table in source.sensors("test").items():
        copy = augmented.sensors("test")[kind]
        assert np.array_equal(copy.stamps_ns, table.stamps_ns)
        assert np.array_equal(copy.values, table.values)


def test_simulator_round_trip_and_kalibr_extrinsics(simulator: Path, tmp_path: Path) -> None:
    settings = resolve("simulator", **SIM_ARGS)
    spec = settings.spec.sensors
    out = tmp_path / "sim"
    ingest(simulator, out)
    dataset = load_dataset(out)
    meta = dataset.metadata["sensors"]
    t_bc = Pose(**meta["extrinsics"]["T_body_camera"])
    assert np.allclose(t_bc.as_vector(), sensors.extrinsic_pose(spec.T_body_camera).as_vector())
    t_bd = Pose(**meta["extrinsics"]["T_body_dvl"])
    assert np.allclose(t_bd.as_matrix(), sensors.extrinsic_pose(spec.dvl.T_body_dvl).as_matrix())
    assert meta["pressure"]["water_density"] == 1025.0 and meta["pressure"]["surface_z"] == 12.0
    tables = dataset.sensors("val")
    imu_csv = simulator / "val" / "mav0" / "imu0" / "data.csv"
    rows = [line.split(",") for line in imu_csv.read_text().splitlines()[1:]]
    assert tables["imu"].stamps_ns.tolist() == [int(r[0]) for r in rows]
    assert np.allclose(tables["imu"].values, [[float(v) for v in r[1:]] for r in rows], atol=1e-9)
    pressure = np.loadtxt(
        simulator / "val" / "mav0" / "depth0" / "data.csv", delimiter=",", comments="#"
    )
    z = 12.0 - (pressure[:, 1] - 101325.0) / (1025.0 * G)
    assert np.allclose(tables["depth"].column("z"), z, atol=1e-9)
    # Without the Kalibr file the extrinsic comes from the sensor.yaml T_BS: the same.
    out2 = tmp_path / "sim2"
    ingest(simulator, out2, overrides=["sensors.kalibr=null"])
    again = load_dataset(out2).metadata["sensors"]["extrinsics"]
    assert np.allclose(Pose(**again["T_body_camera"]).as_vector(), t_bc.as_vector())
    # A configured extrinsic wins over both.
    out3 = tmp_path / "sim3"
    ingest(
        simulator,
        out3,
        overrides=[
            "sensors.T_body_camera={position: [0.2, 0, 0], quaternion: [0.5, -0.5, 0.5, -0.5]}"
        ],
    )
    given = load_dataset(out3).metadata["sensors"]["extrinsics"]["T_body_camera"]
    assert given["position"] == [0.2, 0.0, 0.0]


def test_dataset_without_sensors_is_unchanged(tmp_path: Path) -> None:
    root = write_toy_dataset(tmp_path / "toy")
    dataset = load_dataset(root)
    assert "sensors" not in dataset.metadata and not (root / "sensors").exists()
    assert dataset.sensor_sequences() == [] and dataset.sensors("train") == {}
    import hashlib

    digest = hashlib.sha256()
    for name in ("manifest.csv", "metadata.json"):
        digest.update(file_sha256(root / name).encode())
    assert dataset_fingerprint(root) == digest.hexdigest()[:16]  # as before sensors existed


def _toy_with_sensors(root: Path) -> Path:
    write_toy_dataset(root)
    dataset = load_dataset(root)
    stamps = 1_700_000_000_000_000_000 + np.arange(50, dtype=np.int64) * 10_000_001
    values = np.random.default_rng(1).normal(size=(50, 6))
    tables = {
        "train": {
            "imu": SensorTable("imu", stamps, values),
            "depth": SensorTable("depth", stamps[::10], values[::10, :1]),
        }
    }
    metadata = dict(dataset.metadata, sensors={"body_frame": "toy"})
    write_dataset(root, dataset.manifest, metadata, tables)
    return root


def test_sensor_tables_round_trip_exactly(tmp_path: Path) -> None:
    root = _toy_with_sensors(tmp_path / "toy")
    dataset = load_dataset(root)
    tables = dataset.sensors("train")
    stamps = 1_700_000_000_000_000_000 + np.arange(50, dtype=np.int64) * 10_000_001
    assert np.array_equal(tables["imu"].stamps_ns, stamps)  # nanoseconds exact
    assert np.array_equal(tables["imu"].values, np.random.default_rng(1).normal(size=(50, 6)))
    assert tables["depth"].columns == ("timestamp", "z")
    assert dataset.metadata["sensors"]["body_frame"] == "toy"
    assert dataset.metadata["sensors"]["tables"]["train"]["imu"] == "sensors/train/imu.csv"


def _edit(path: Path, line: int, text: str | None) -> None:
    lines = path.read_text().splitlines()
    if text is None:  # swap with the next line
        lines[line - 1], lines[line] = lines[line], lines[line - 1]
    else:
        lines[line - 1] = text
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ((7, None), "line 8, field 'timestamp': "),
        ((4, "1700000000.020000002,1,2,nan,4,5,6"), "line 4, field 'wz': expected a finite"),
        ((4, ",1,2,3,4,5,6"), "line 4, field 'timestamp': expected seconds"),
        ((1, "timestamp,gx,gy,gz,ax,ay,az"), "line 1: expected the columns"),
    ],
)
def test_bad_sensor_table_names_file_line_and_field(
    edit: tuple, message: str, tmp_path: Path
) -> None:
    root = _toy_with_sensors(tmp_path / "toy")
    table = root / "sensors" / "train" / "imu.csv"
    _edit(table, *edit)
    with pytest.raises(DatasetError, match=str(table)) as info:
        load_dataset(root)
    assert message in str(info.value)


def test_metadata_units_must_be_the_contracts(tmp_path: Path) -> None:
    import json

    root = _toy_with_sensors(tmp_path / "toy")
    meta = json.loads((root / "metadata.json").read_text())
    meta["sensors"]["units"]["depth"]["z"] = "ft"
    (root / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="field 'sensors.units.depth'"):
        load_dataset(root)


# ----------------------------------------------------------------------------- bad input


def _euroc_copy(simulator: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "rec"
    shutil.copytree(simulator, copy)
    return copy


@pytest.mark.parametrize(
    ("folder", "line", "text", "message"),
    [
        ("imu0", 5, None, "line 6: timestamps go backwards or repeat"),
        (
            "depth0",
            3,
            "1700000000200000000,nan",
            "line 3, stamp 1700000000.200000000 s, field 'p [Pa]'",
        ),
        ("dvl0", 2, ",0.1,0.2,0.3", "line 2: stamp missing"),
    ],
)
def test_bad_euroc_sensor_file_fails_naming_it_and_writes_nothing(
    simulator: Path, tmp_path: Path, folder: str, line: int, text: str | None, message: str
) -> None:
    source = _euroc_copy(simulator, tmp_path)
    table = source / "test" / "mav0" / folder / "data.csv"
    _edit(table, line, text)
    out = tmp_path / "out"
    with pytest.raises(RecordingError) as info:
        ingest(source, out)
    assert str(table) in str(info.value) and message in str(info.value)
    assert not out.exists()


def test_passes_with_other_extrinsics_are_refused(simulator: Path, tmp_path: Path) -> None:
    source = _euroc_copy(simulator, tmp_path)
    sensor = source / "val" / "mav0" / "imu0" / "sensor.yaml"
    data = yaml.safe_load(sensor.read_text())
    data["T_BS"]["data"][3] += 0.01  # the IMU 1 cm further along cam0's x in one pass
    sensor.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    with pytest.raises(RecordingError, match="gives another T_body_camera than"):
        ingest(source, out, overrides=["sensors.kalibr=null"])
    assert not out.exists()


def test_configured_sensor_folder_or_topic_absent(
    simulator: Path, tank: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    with pytest.raises(RecordingError, match="config euroc.dvl names the folder 'dvl9'"):
        ingest(simulator, out, overrides=["euroc.dvl=dvl9"])
    with pytest.raises(
        RecordingError, match=r"topic '/imu/missing' \(config topics.imu\) not in the bag"
    ):
        ingest(tank, out, overrides=["topics.imu=/imu/missing"])
    assert not out.exists()
    # An extrinsic the recording lacks and the config does not give is named.
    with pytest.raises(RecordingError, match="set sensors.T_body_dvl"):
        ingest(tank, out, overrides=["topics.dvl=/dvl/twist", "topics.imu=null"])
    assert not out.exists()


def test_sensor_stream_check_names_message_and_field() -> None:
    stamps = np.array([10, 20, 30, 40], dtype=np.int64)
    values = np.ones((4, 6))
    values[2, 4] = np.inf
    stream = SensorStream("imu", stamps, values, "bag: topic /imu/data")
    with pytest.raises(RecordingError, match="message 3, .* field 'linear_acceleration.y'"):
        stream.check()
    stream = SensorStream("depth", np.array([10, 0]), np.ones((2, 1)), "bag: topic /pressure")
    with pytest.raises(RecordingError, match="message 2: stamp missing"):
        stream.check()
