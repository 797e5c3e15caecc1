"""Raw recordings as a real vehicle writes them (docs/architecture.md, "Raw recordings").

- tank: one ROS 2 bag (MCAP storage) per pass under ``bags/<pass>/``, written with
  rosbags: JPEG left/right images with one shared stamp, CameraInfo for both cameras,
  the tracker's *measured* PoseStamped at its own rate, and the vehicle's sensors
  (sensor_msgs/Imu, sensor_msgs/FluidPressure, geometry_msgs/TwistWithCovarianceStamped
  from the DVL) with their extrinsics on /tf_static; ``ground_truth/<pass>.csv`` holds
  the exact left-camera pose at every image stamp.
- simulator: one EuRoC/ASL folder per pass, ``<pass>/mav0/{cam0,cam1}`` (PNG, data.csv,
  sensor.yaml with T_BS), ``state_groundtruth_estimate0/data.csv`` (body = left camera
  optical frame, exact poses at the image stamps, the IMU's true biases), ``imu0``
  (EuRoC's CSV and sensor.yaml), ``depth0`` and ``dvl0`` (CSV with units in the header,
  sensor.yaml with T_BS); ``calibration/camchain-imucam.yaml`` at the recording root is
  the rig as Kalibr writes it (``T_cam_imu``).

Bag contents depend only on the messages: rosbags writes no wall-clock time (the
metadata's start and duration come from the message stamps), so the same seed gives
byte-identical bags.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from uwpose.geometry import Pose
from uwpose.synth.camera import StereoRig
from uwpose.synth.schema import SensorsSpec
from uwpose.synth.sensors import PassSensors, extrinsic_pose

TOPICS = {
    "left_image": "/stereo/left/image_raw/compressed",
    "right_image": "/stereo/right/image_raw/compressed",
    "left_info": "/stereo/left/camera_info",
    "right_info": "/stereo/right/camera_info",
    "pose": "/tracking/camera_pose",
    "imu": "/imu/data",
    "depth": "/pressure",
    "dvl": "/dvl/twist",
}
TF_STATIC = "/tf_static"  # the sensors' extrinsics, parent sensors.body_frame
MSGTYPES = {
    "left_image": "sensor_msgs/msg/CompressedImage",
    "right_image": "sensor_msgs/msg/CompressedImage",
    "left_info": "sensor_msgs/msg/CameraInfo",
    "right_info": "sensor_msgs/msg/CameraInfo",
    "pose": "geometry_msgs/msg/PoseStamped",
    "imu": "sensor_msgs/msg/Imu",
    "depth": "sensor_msgs/msg/FluidPressure",
    "dvl": "geometry_msgs/msg/TwistWithCovarianceStamped",
    "tf_static": "tf2_msgs/msg/TFMessage",
}
MARKER = 1.2345678901234567e-200  # marker floats of the batch serialiser (x 1, 2, ...)
UNKNOWN_VARIANCE = 1e6  # covariance entries of what a sensor does not measure (DVL turn rate)
LEFT_FRAME = "left_camera_optical_frame"
RIGHT_FRAME = "right_camera_optical_frame"
GROUND_TRUTH_HEADER = "timestamp,px,py,pz,qw,qx,qy,qz"


def format_pose_rows(stamps_ns: np.ndarray, positions: np.ndarray, quats: np.ndarray) -> list[str]:
    """CSV rows: seconds (ns exact), position to 1e-9 m, quaternion to 1e-12."""
    rows = []
    for t, p, q in zip(stamps_ns.tolist(), positions.tolist(), quats.tolist(), strict=True):
        rows.append(
            f"{t // 1_000_000_000}.{t % 1_000_000_000:09d},"
            + ",".join(f"{x:.9f}" for x in p)
            + ","
            + ",".join(f"{x:.12f}" for x in q)
        )
    return rows


def write_ground_truth(
    path: Path, stamps_ns: np.ndarray, positions: np.ndarray, quats: np.ndarray
) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "\n".join([GROUND_TRUTH_HEADER, *format_pose_rows(stamps_ns, positions, quats)]) + "\n"
    )


class BagWriter:
    """One pass as a ROS 2 MCAP bag; messages go in stamp order across topics."""

    def __init__(self, path: Path, rig: StereoRig, world_frame: str = "tank") -> None:
        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.types = self.store.types
        self.rig = rig
        self.world_frame = world_frame  # frame_id of the tracker's poses
        self.writer = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        topics = {**TOPICS, "tf_static": TF_STATIC}
        self.conns = {
            key: self.writer.add_connection(topics[key], MSGTYPES[key], typestore=self.store)
            for key in topics
        }
        # Messages not yet written, (stamp, queue order, connection key, CDR bytes): the
        # tracker's and the sensors', merged with the images in stamp order.
        self._pending: list[tuple[int, int, str, bytes]] = []
        self._next = 0

    def _header(self, stamp_ns: int, frame: str) -> Any:
        t = self.types
        stamp = t["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def _write(self, key: str, stamp_ns: int, msg: Any) -> None:
        self.writer.write(self.conns[key], stamp_ns, self.store.serialize_cdr(msg, MSGTYPES[key]))

    def camera_info(self, stamp_ns: int, right: bool) -> Any:
        t, k = self.types, self.rig.intrinsics
        roi = t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return t["sensor_msgs/msg/CameraInfo"](
            header=self._header(stamp_ns, RIGHT_FRAME if right else LEFT_FRAME),
            height=k.height,
            width=k.width,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=k.K.ravel(),
            r=np.eye(3).ravel(),
            p=self.rig.projection_matrix(right).ravel(),
            binning_x=0,
            binning_y=0,
            roi=roi,
        )

    def _queue(self, key: str, stamps_ns: Any, messages: list[Any]) -> None:
        base = len(self._pending)
        for k, (stamp, msg) in enumerate(zip(stamps_ns, messages, strict=True)):
            data = self.store.serialize_cdr(msg, MSGTYPES[key])
            self._pending.append((int(stamp), base + k, key, data))
        self._pending.sort(key=lambda item: item[:2])

    def queue_poses(self, stamps_ns: np.ndarray, positions: np.ndarray, quats: np.ndarray) -> None:
        """Measured poses of the left camera optical frame in the tank frame (PoseStamped)."""
        t = self.types
        messages = []
        for stamp, p, q in zip(stamps_ns.tolist(), positions.tolist(), quats.tolist(), strict=True):
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                orientation=t["geometry_msgs/msg/Quaternion"](
                    x=q[1], y=q[2], z=q[3], w=q[0]
                ),  # ROS: x, y, z, w
            )
            messages.append(
                t["geometry_msgs/msg/PoseStamped"](
                    header=self._header(stamp, self.world_frame), pose=pose
                )
            )
        self._queue("pose", stamps_ns.tolist(), messages)

    def _vector(self, v: list[float]) -> Any:
        return self.types["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])

    def _transform(self, stamp_ns: int, parent: str, child: str, pose: Pose) -> Any:
        t, q = self.types, pose.quaternion
        return t["geometry_msgs/msg/TransformStamped"](
            header=self._header(stamp_ns, parent),
            child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=self._vector(pose.position.tolist()),
                rotation=t["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
            ),
        )

    def _queue_batch(
        self, key: str, make: Any, stamps_ns: np.ndarray, columns: dict[str, np.ndarray]
    ) -> None:
        """Queue one message per stamp, each ``make(stamp_ns, values)`` with the rows of
        ``columns`` (name -> (N, k) floats) as ``values``.

        The IMU alone gives 200 messages per second of a pass, and rosbags serialises one
        in ~50 us; messages of one type and frame_id differ only in their stamp and floats,
        so one message is serialised with marker values, the markers' byte offsets found,
        and every message written by numpy into copies of it. The bytes are those
        serialize_cdr gives (tests/test_sensors.py compares them)."""
        sec, nanosec = 0x5EEDF00D, 0x2BADF00D  # markers no other field holds
        markers, k = {}, 1
        for name, values in columns.items():
            markers[name] = [MARKER * (k + i) for i in range(values.shape[1])]
            k += values.shape[1]
        template = bytes(
            self.store.serialize_cdr(make(sec * 1_000_000_000 + nanosec, markers), MSGTYPES[key])
        )

        def offset(pattern: bytes, what: str) -> int:
            at = template.find(pattern)
            if at < 0 or template.find(pattern, at + 1) >= 0:
                raise AssertionError(f"{MSGTYPES[key]}: {what} not found once in the template")
            return at

        n = len(stamps_ns)
        rows = np.tile(np.frombuffer(template, np.uint8), (n, 1))
        stamps = np.asarray(stamps_ns, np.int64)
        for value, dtype, what in (
            (sec, "<i4", stamps // 1_000_000_000),
            (nanosec, "<u4", stamps % 1_000_000_000),
        ):
            at = offset(np.array(value, dtype).tobytes(), "the stamp")
            rows[:, at : at + 4] = what.astype(dtype).view(np.uint8).reshape(n, 4)
        for name, values in columns.items():
            at = offset(np.array(markers[name][0], "<f8").tobytes(), name)
            width = 8 * values.shape[1]
            data = np.ascontiguousarray(values, "<f8").view(np.uint8).reshape(n, width)
            rows[:, at : at + width] = data
        base = len(self._pending)
        self._pending.extend(
            (stamp, base + i, key, rows[i].tobytes()) for i, stamp in enumerate(stamps.tolist())
        )
        self._pending.sort(key=lambda item: item[:2])

    def queue_sensors(self, sensors: PassSensors, spec: SensorsSpec) -> None:
        """The IMU, pressure and DVL messages of a pass, and their extrinsics on /tf_static
        (once, at the first IMU stamp: parent ``spec.body_frame``)."""
        t, body = self.types, spec.body_frame
        first = int(sensors.imu.stamps_ns[0])
        depth_pose = Pose(np.asarray(spec.depth.position, float), [1.0, 0.0, 0.0, 0.0])
        transforms = [
            self._transform(first, body, LEFT_FRAME, extrinsic_pose(spec.T_body_camera)),
            self._transform(first, body, spec.depth.frame_id, depth_pose),
            self._transform(first, body, spec.dvl.frame_id, extrinsic_pose(spec.dvl.T_body_dvl)),
        ]
        self._queue("tf_static", [first], [t["tf2_msgs/msg/TFMessage"](transforms=transforms)])
        rate = spec.imu.rate_hz
        gyro_var = (spec.imu.gyro_noise_density**2 * rate) * np.eye(3).ravel()
        accel_var = (spec.imu.accel_noise_density**2 * rate) * np.eye(3).ravel()
        no_orientation = np.zeros(9)
        no_orientation[0] = -1.0  # ROS: -1 = no orientation estimate

        def imu(stamp: int, v: dict[str, list[float]]) -> Any:
            return t["sensor_msgs/msg/Imu"](
                header=self._header(stamp, body),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=no_orientation,
                angular_velocity=self._vector(v["gyro"]),
                angular_velocity_covariance=gyro_var,
                linear_acceleration=self._vector(v["accel"]),
                linear_acceleration_covariance=accel_var,
            )

        data = sensors.imu
        self._queue_batch("imu", imu, data.stamps_ns, {"gyro": data.gyro, "accel": data.accel})
        variance = (spec.depth.noise_m * spec.depth.water_density * spec.gravity_mps2) ** 2

        def pressure(stamp: int, v: dict[str, list[float]]) -> Any:
            return t["sensor_msgs/msg/FluidPressure"](
                header=self._header(stamp, spec.depth.frame_id),
                fluid_pressure=v["pressure"][0],
                variance=variance,
            )

        depth = sensors.depth
        self._queue_batch(
            "depth", pressure, depth.stamps_ns, {"pressure": depth.pressure_pa[:, None]}
        )
        covariance = np.diag([spec.dvl.noise_mps**2] * 3 + [UNKNOWN_VARIANCE] * 3).ravel()

        def twist(stamp: int, v: dict[str, list[float]]) -> Any:
            return t["geometry_msgs/msg/TwistWithCovarianceStamped"](
                header=self._header(stamp, spec.dvl.frame_id),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=t["geometry_msgs/msg/Twist"](
                        linear=self._vector(v["velocity"]), angular=self._vector([0.0] * 3)
                    ),
                    covariance=covariance,
                ),
            )

        dvl = sensors.dvl
        self._queue_batch("dvl", twist, dvl.stamps_ns, {"velocity": dvl.velocity})

    def _flush(self, until_ns: int) -> None:
        pending = self._pending
        while self._next < len(pending) and pending[self._next][0] <= until_ns:
            stamp, _, key, data = pending[self._next]
            self.writer.write(self.conns[key], stamp, data)
            self._next += 1

    def write_frame(self, stamp_ns: int, left_jpeg: bytes, right_jpeg: bytes) -> None:
        self._flush(stamp_ns)
        image = self.types["sensor_msgs/msg/CompressedImage"]
        for key, frame, data in (
            ("left_image", LEFT_FRAME, left_jpeg),
            ("right_image", RIGHT_FRAME, right_jpeg),
        ):
            msg = image(
                header=self._header(stamp_ns, frame),
                format="jpeg",
                data=np.frombuffer(data, np.uint8),
            )
            self._write(key, stamp_ns, msg)
        self._write("left_info", stamp_ns, self.camera_info(stamp_ns, right=False))
        self._write("right_info", stamp_ns, self.camera_info(stamp_ns, right=True))

    def close(self) -> None:
        self._flush(2**63 - 1)
        self.writer.close()


class EurocWriter:
    """One pass as an EuRoC/ASL folder: ``<pass>/mav0/cam0``, ``cam1``, ground truth."""

    def __init__(self, root: Path, rig: StereoRig, rate_hz: float) -> None:
        self.mav0 = root / "mav0"
        self.rig = rig
        self.rows: dict[str, list[str]] = {"cam0": [], "cam1": []}
        for cam, right in (("cam0", False), ("cam1", True)):
            (self.mav0 / cam / "data").mkdir(parents=True)
            (self.mav0 / cam / "sensor.yaml").write_text(self._sensor_yaml(cam, right, rate_hz))

    def _sensor_yaml(self, cam: str, right: bool, rate_hz: float) -> str:
        k = self.rig.intrinsics
        t_bs = self.rig.T_lr.as_matrix() if right else np.eye(4)  # body = left camera
        body = {
            "sensor_type": "camera",
            "comment": f"uwpose synthetic {'right' if right else 'left'} camera ({cam}), "
            "rectified pinhole",
            "T_BS": {"cols": 4, "rows": 4, "data": [float(x) for x in t_bs.ravel()]},
            "rate_hz": float(rate_hz),
            "resolution": [k.width, k.height],
            "camera_model": "pinhole",
            "intrinsics": [k.fx, k.fy, k.cx, k.cy],
            "distortion_model": "radial-tangential",
            "distortion_coefficients": [0.0, 0.0, 0.0, 0.0],
        }
        head = "# Sensor definitions (EuRoC/ASL). T_BS: sensor to body, row-major; body = cam0.\n"
        return head + yaml.safe_dump(body, sort_keys=False, default_flow_style=None)

    def write_frame(self, stamp_ns: int, left_png: bytes, right_png: bytes) -> None:
        for cam, data in (("cam0", left_png), ("cam1", right_png)):
            (self.mav0 / cam / "data" / f"{stamp_ns}.png").write_bytes(data)
            self.rows[cam].append(f"{stamp_ns},{stamp_ns}.png")

    def _sensor_folder(self, name: str, yaml_body: dict[str, Any], header: str, rows: list[str]):
        folder = self.mav0 / name
        folder.mkdir(parents=True)
        (folder / "data.csv").write_text("\n".join([header, *rows]) + "\n")
        head = "# Sensor definitions (EuRoC/ASL). T_BS: sensor to body, row-major; body = cam0.\n"
        (folder / "sensor.yaml").write_text(
            head + yaml.safe_dump(yaml_body, sort_keys=False, default_flow_style=None)
        )

    def write_sensors(self, sensors: PassSensors, spec: SensorsSpec) -> None:
        """``imu0`` as EuRoC/ASL has it, ``depth0`` and ``dvl0`` in the same layout; each
        sensor.yaml's T_BS places the sensor in this folder's body frame, the left camera
        (so imu0's T_BS is T_BC^-1, Kalibr's cam0 T_cam_imu)."""
        t_cb = extrinsic_pose(spec.T_body_camera).inverse()
        imu, rate = sensors.imu, spec.imu.rate_hz
        self._sensor_folder(
            "imu0",
            {
                "sensor_type": "imu",
                "comment": "uwpose synthetic IMU (ICM-20602 class); IMU frame = vehicle body "
                "frame, x forward, y left, z up",
                "T_BS": _matrix_entry(t_cb),
                "rate_hz": float(rate),
                "gyroscope_noise_density": spec.imu.gyro_noise_density,
                "gyroscope_random_walk": spec.imu.gyro_random_walk,
                "accelerometer_noise_density": spec.imu.accel_noise_density,
                "accelerometer_random_walk": spec.imu.accel_random_walk,
            },
            IMU_HEADER,
            _csv_rows(imu.stamps_ns, np.concatenate([imu.gyro, imu.accel], axis=1), "%.9f"),
        )
        depth = sensors.depth
        port = Pose(np.asarray(spec.depth.position, float), [1.0, 0.0, 0.0, 0.0])
        per_metre = spec.depth.water_density * spec.gravity_mps2
        self._sensor_folder(
            "depth0",
            {
                "sensor_type": "pressure",
                "comment": "uwpose synthetic absolute pressure sensor (Bar30 class) at the "
                "pressure port; depth conversion parameters in the recording's ingest.yaml",
                "T_BS": _matrix_entry(t_cb * port),
                "rate_hz": float(spec.depth.rate_hz),
                "noise_std_pa": spec.depth.noise_m * per_metre,
            },
            DEPTH_HEADER,
            _csv_rows(depth.stamps_ns, depth.pressure_pa[:, None], "%.3f"),
        )
        dvl = sensors.dvl
        self._sensor_folder(
            "dvl0",
            {
                "sensor_type": "dvl",
                "comment": "uwpose synthetic DVL (DVL A50 class): velocity over ground of the "
                "DVL origin in the DVL frame; pings without bottom lock are missing",
                "T_BS": _matrix_entry(t_cb * extrinsic_pose(spec.dvl.T_body_dvl)),
                "rate_hz": float(spec.dvl.rate_hz),
                "noise_std_mps": spec.dvl.noise_mps,
            },
            DVL_HEADER,
            _csv_rows(dvl.stamps_ns, dvl.velocity, "%.9f"),
        )

    def close(
        self,
        stamps_ns: np.ndarray,
        positions: np.ndarray,
        quats: np.ndarray,
        velocities: np.ndarray,
        biases: np.ndarray | None = None,
    ) -> None:
        """Image lists and the ground truth; ``biases`` (N, 6): the IMU's gyro and
        accelerometer biases at the image stamps (zeros when None)."""
        for cam, rows in self.rows.items():
            (self.mav0 / cam / "data.csv").write_text(
                "\n".join(["#timestamp [ns],filename", *rows]) + "\n"
            )
        header = ", ".join(
            ["#timestamp", "p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]"]
            + [f"q_RS_{c} []" for c in "wxyz"]
            + [f"v_RS_R_{c} [m s^-1]" for c in "xyz"]
            + [f"b_w_RS_S_{c} [rad s^-1]" for c in "xyz"]
            + [f"b_a_RS_S_{c} [m s^-2]" for c in "xyz"]
        )
        if biases is None:
            biases = np.zeros((len(stamps_ns), 6))
        rows = []
        for t, p, q, v, b in zip(
            stamps_ns.tolist(),
            positions.tolist(),
            quats.tolist(),
            velocities.tolist(),
            biases.tolist(),
            strict=True,
        ):
            values = (
                [f"{x:.9f}" for x in p]
                + [f"{x:.12f}" for x in q]
                + [f"{x:.9f}" for x in v]
                + [f"{x:.9f}" for x in b]
            )
            rows.append(",".join([str(t), *values]))
        gt = self.mav0 / "state_groundtruth_estimate0"
        gt.mkdir(parents=True)
        (gt / "data.csv").write_text("\n".join([header, *rows]) + "\n")


IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
DEPTH_HEADER = "#timestamp [ns],p [Pa]"
DVL_HEADER = "#timestamp [ns],v_x [m s^-1],v_y [m s^-1],v_z [m s^-1]"


def _csv_rows(stamps_ns: np.ndarray, values: np.ndarray, number: str) -> list[str]:
    """``stamp,v1,v2,...`` rows: integer nanoseconds, then each value in ``number``."""
    fmt = ",".join(["%d"] + [number] * values.shape[1])
    return [fmt % row for row in zip(stamps_ns.tolist(), *values.T.tolist(), strict=True)]


def _matrix_entry(pose: Pose) -> dict[str, Any]:
    return {"cols": 4, "rows": 4, "data": [float(x) for x in pose.as_matrix().ravel()]}


def write_kalibr_imucam(path: Path, rig: StereoRig, spec: SensorsSpec) -> None:
    """The rig as Kalibr's camchain-imucam.yaml: per camera T_cam_imu (IMU coordinates into
    the camera's), cam1 T_cn_cnm1 = T_lr^-1, intrinsics, no time shift."""
    k = rig.intrinsics
    t_cb = extrinsic_pose(spec.T_body_camera).inverse()
    t_rl = rig.T_lr.inverse()
    out: dict[str, Any] = {}
    for index, t_cam_imu in enumerate((t_cb, t_rl * t_cb)):
        entry: dict[str, Any] = {
            "T_cam_imu": t_cam_imu.as_matrix().tolist(),
            "camera_model": "pinhole",
            "intrinsics": [k.fx, k.fy, k.cx, k.cy],
            "distortion_model": "radtan",
            "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
            "resolution": [k.width, k.height],
            "timeshift_cam_imu": 0.0,
        }
        if index == 1:
            entry["T_cn_cnm1"] = t_rl.as_matrix().tolist()
        out[f"cam{index}"] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    head = (
        "# Kalibr camchain-imucam: cam0 = left, cam1 = right camera (optical frames);\n"
        f"# imu = the vehicle body frame {spec.body_frame!r} (x forward, y left, z up).\n"
    )
    path.write_text(head + yaml.safe_dump(out, sort_keys=False, default_flow_style=None))


KALIBR_FILE = "calibration/camchain-imucam.yaml"


def ingest_config(
    fmt: str,
    world_frame: str,
    world_description: str,
    passes: list[str],
    sensors: SensorsSpec | None = None,
    surface_z: float = 0.0,
) -> dict[str, Any]:
    """The recording's ingest.yaml, in the keys of conf/ingest/default.yaml."""
    config: dict[str, Any] = {
        "format": fmt,
        "world_frame": {"name": world_frame, "description": world_description},
        "sequences": passes,
        "splits": {"method": "names", "names": {p: [p] for p in passes}},
        "stereo": {"pairing": "exact", "require": True},
    }
    if sensors is not None:
        # Pressure -> height of the sensor: the water and the surface of this scene.
        config["sensors"] = {
            "pressure": {
                "water_density": sensors.depth.water_density,
                "surface_pressure": sensors.depth.surface_pressure_pa,
                "surface_z": surface_z,
                "gravity": sensors.gravity_mps2,
            },
        }
        if fmt == "euroc":  # the IMU-camera extrinsic from the Kalibr file, as users have it
            config["sensors"]["kalibr"] = KALIBR_FILE
    if fmt == "rosbag":
        config["topics"] = dict(TOPICS)
        config["pose"] = {"of": "camera"}  # measured pose of the left camera optical frame
        # The tracker runs at 30 Hz on its own clock: interpolate between its samples.
        config["sync"] = {
            "method": "interpolate",
            "tolerance": 0.02,
            "max_gap": None,
            "time_offset": 0.0,
        }
    else:
        config["euroc"] = {"left": "cam0", "right": "cam1", "pose": "state_groundtruth_estimate0"}
        if sensors is not None:
            config["euroc"].update(imu="imu0", depth="depth0", dvl="dvl0")
        config["pose"] = {"of": "camera"}  # body = left camera optical frame (cam0 T_BS = I)
        config["sync"] = {
            "method": "nearest",
            "tolerance": 0.001,
            "time_offset": 0.0,
        }  # exact stamps
    return config


def write_ingest_yaml(path: Path, config: dict[str, Any]) -> None:
    head = (
        "# How `uwpose ingest` reads this recording (keys of conf/ingest/default.yaml).\n"
        "# Written by `uwpose generate`; splits follow the pass names.\n"
    )
    path.write_text(head + yaml.safe_dump(config, sort_keys=False))
