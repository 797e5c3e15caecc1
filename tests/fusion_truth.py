"""An analytic vehicle trajectory and the sensors on it, for tests/test_fusion.py.

Independent of the generator: a helix (radius, turn period, climb) flown nose along the
tangent with roll and pitch oscillations, in closed form with its velocity,
acceleration and body angular rate, and sensors sampled from it with seeded noise.
Body B = FLU (x forward, y left, z up); the camera looks forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from uwpose.fusion import DepthStream, DvlStream, Extrinsics, ImuStream, PoseStream

GRAVITY = np.array([0.0, 0.0, -9.81])
# Camera optical frame in B: camera x = -y_B (right), camera y = -z_B (down), z = x_B.
R_BC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
EXTRINSICS = Extrinsics(
    camera_position=np.array([0.25, 0.0, 0.08]),
    camera_quaternion=Rotation.from_matrix(R_BC).as_quat(scalar_first=True),
    depth_lever_arm=np.array([-0.1, 0.05, 0.1]),
    dvl_quaternion=Rotation.from_euler("z", 45, degrees=True).as_quat(scalar_first=True),
    dvl_lever_arm=np.array([0.0, 0.0, -0.15]),
)


@dataclass(frozen=True)
class Helix:
    radius: float = 2.0
    period: float = 20.0  # s per turn
    climb: float = 0.05  # m/s
    height: float = 1.0  # m at t = 0
    roll: tuple[float, float, float] = (0.15, 0.9, 0.3)  # amplitude rad, rate rad/s, phase
    pitch: tuple[float, float, float] = (0.1, 0.7, 0.0)

    @property
    def rate(self) -> float:
        return 2 * math.pi / self.period

    def position(self, t: np.ndarray) -> np.ndarray:
        w = self.rate
        return np.stack(
            [
                self.radius * np.cos(w * t),
                self.radius * np.sin(w * t),
                self.height + self.climb * t,
            ],
            axis=-1,
        )

    def velocity(self, t: np.ndarray) -> np.ndarray:
        w = self.rate
        return np.stack(
            [
                -self.radius * w * np.sin(w * t),
                self.radius * w * np.cos(w * t),
                np.full_like(t, self.climb),
            ],
            axis=-1,
        )

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        w = self.rate
        return np.stack(
            [
                -self.radius * w * w * np.cos(w * t),
                -self.radius * w * w * np.sin(w * t),
                np.zeros_like(t),
            ],
            axis=-1,
        )

    def _euler(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """yaw, pitch, roll and their rates (ZYX: R = Rz(yaw) Ry(pitch) Rx(roll))."""
        (ar, wr, pr), (ap, wp, pp) = self.roll, self.pitch
        yaw, yaw_dot = self.rate * t + math.pi / 2, np.full_like(t, self.rate)
        pitch, pitch_dot = ap * np.sin(wp * t + pp), ap * wp * np.cos(wp * t + pp)
        roll, roll_dot = ar * np.sin(wr * t + pr), ar * wr * np.cos(wr * t + pr)
        return yaw, pitch, roll, yaw_dot, pitch_dot, roll_dot

    def rotation(self, t: np.ndarray) -> np.ndarray:
        yaw, pitch, roll, *_ = self._euler(t)
        return Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_matrix()

    def angular_rate(self, t: np.ndarray) -> np.ndarray:
        """omega_B of ZYX Euler angles: the rates mapped into the body frame."""
        _, pitch, roll, yd, pd, rd = self._euler(t)
        return np.stack(
            [
                rd - yd * np.sin(pitch),
                pd * np.cos(roll) + yd * np.cos(pitch) * np.sin(roll),
                -pd * np.sin(roll) + yd * np.cos(pitch) * np.cos(roll),
            ],
            axis=-1,
        )

    def specific_force(self, t: np.ndarray) -> np.ndarray:
        """f_B = R_WB^T (a_W - g_W)."""
        return np.einsum("nji,nj->ni", self.rotation(t), self.acceleration(t) - GRAVITY)

    def camera(self, t: np.ndarray, ext: Extrinsics = EXTRINSICS) -> tuple[np.ndarray, np.ndarray]:
        """Camera centres and R_WC."""
        r = self.rotation(t)
        return self.position(t) + r @ ext.camera_position, r @ R_BC


@dataclass
class Noise:
    """Sensor noise as the filter's settings describe it (densities), and its seed."""

    gyro: float = 6.98e-5  # conf/fuse/default.yaml's imu figures
    accel: float = 9.81e-4
    gyro_walk: float = 2.0e-5
    accel_walk: float = 3.0e-4
    gyro_bias: float = 0.0  # std of the initial bias draw, rad/s
    accel_bias: float = 0.0  # m/s^2
    depth: float = 0.01  # m
    dvl: float = 0.01  # m/s
    pose_position: float = 0.03  # m
    pose_orientation_deg: float = 1.0
    seed: int = 0
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def normal(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


@dataclass
class Recording:
    imu: ImuStream
    poses: PoseStream
    depth: DepthStream
    dvl: DvlStream
    gyro_bias: np.ndarray  # the true biases at the IMU stamps
    accel_bias: np.ndarray


def record(
    helix: Helix,
    duration: float,
    noise: Noise | None = None,
    *,
    imu_rate: float = 200.0,
    depth_rate: float = 20.0,
    dvl_rate: float = 10.0,
    camera_rate: float = 10.0,
    ext: Extrinsics = EXTRINSICS,
) -> Recording:
    """The sensors on ``helix`` for ``duration`` s; exact where ``noise`` is None.
    Streams are offset against each other so that stamps rarely coincide."""
    exact = noise is None
    noise = noise or Noise(seed=0)
    scale = 0.0 if exact else 1.0
    t_imu = np.arange(0.0, duration, 1.0 / imu_rate)
    dt = 1.0 / imu_rate
    n = len(t_imu)
    steps_g = np.cumsum(noise.normal(n, 3) * noise.gyro_walk * math.sqrt(dt), axis=0)
    steps_a = np.cumsum(noise.normal(n, 3) * noise.accel_walk * math.sqrt(dt), axis=0)
    b_g = scale * (noise.gyro_bias * noise.normal(3) + steps_g - steps_g[0])
    b_a = scale * (noise.accel_bias * noise.normal(3) + steps_a - steps_a[0])
    white = scale / math.sqrt(dt)
    gyro = helix.angular_rate(t_imu) + b_g + white * noise.gyro * noise.normal(n, 3)
    accel = helix.specific_force(t_imu) + b_a + white * noise.accel * noise.normal(n, 3)
    imu = ImuStream(t_imu, gyro, accel)

    t_cam = np.arange(0.0, duration, 1.0 / camera_rate) + 0.0031
    t_cam = t_cam[t_cam < duration - 0.01]
    centres, r_wc = helix.camera(t_cam, ext)
    m = len(t_cam)
    centres = centres + scale * noise.pose_position * noise.normal(m, 3)
    eps = scale * math.radians(noise.pose_orientation_deg) * noise.normal(m, 3)
    r_wc = Rotation.from_rotvec(eps).as_matrix() @ r_wc  # left perturbation, as declared
    cov = np.diag(
        [noise.pose_position**2] * 3 + [math.radians(noise.pose_orientation_deg) ** 2] * 3
    )
    poses = PoseStream(t_cam, centres, Rotation.from_matrix(r_wc).as_quat(scalar_first=True), cov)

    t_depth = np.arange(0.0, duration, 1.0 / depth_rate) + 0.0017
    r = helix.rotation(t_depth)
    z = helix.position(t_depth)[:, 2] + (r @ ext.depth_lever_arm)[:, 2]
    depth = DepthStream(t_depth, z + scale * noise.depth * noise.normal(len(t_depth)), noise.depth)

    t_dvl = np.arange(0.0, duration, 1.0 / dvl_rate) + 0.0043
    r = helix.rotation(t_dvl)
    v_body = np.einsum("nji,nj->ni", r, helix.velocity(t_dvl))
    v_body = v_body + np.cross(helix.angular_rate(t_dvl), ext.dvl_lever_arm)
    r_bd = Rotation.from_quat(ext.dvl_quaternion, scalar_first=True).as_matrix()
    v_dvl = v_body @ r_bd  # R_BD^T v per row
    v_dvl = v_dvl + scale * noise.dvl * noise.normal(len(t_dvl), 3)
    dvl = DvlStream(t_dvl, v_dvl, noise.dvl)
    return Recording(imu, poses, depth, dvl, b_g, b_a)
