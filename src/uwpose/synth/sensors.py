"""The vehicle's navigation sensors: IMU, pressure (depth) and DVL, from the true motion.

Frames (docs/sensors.md): world W = the scene's frame, z up, gravity ``g_W = (0, 0, -g)``;
body B = the IMU's frame, rigidly on the camera rig, with the left camera optical frame at
``T_BC`` (scenario key ``sensors.T_body_camera``). The true body pose is
``T_WB = T_WC * T_BC^-1``, with ``T_WC`` the pass's camera motion
(``uwpose.synth.trajectory.PassMotion``: a C2 spline plan plus sinusoidal wobble), which is
evaluated directly at each sensor stamp: no resampling of the per-image poses.

- IMU: gyro ``w_B`` (rad/s) and specific force ``f_B = R_WB^T (a_W - g_W)`` (m/s^2).
  Velocity, acceleration and turn rate come from central differences of the motion over
  50 us (``DIFF_NS``). The spline's third derivative jumps at its knots, where the
  difference errs by about the step times the jump (1 ms steps erred by up to 0.07 m/s^2
  at tank1's lane changes and 0.25 m/s^2 at tank2's sharpest turns); at 50 us, against
  20 us steps, the accelerations of all three scenarios agree to 5e-4 m/s^2 and the rates
  to 1e-5 rad/s, while float rounding (~1e-15 m / h^2) stays below 1e-4 m/s^2: far below
  the accelerometer's noise of 0.01 m/s^2 per sample.
  Noise: white noise of density ``sigma`` (per-sample std ``sigma * sqrt(rate)``) plus a
  bias that starts at a random turn-on value and random-walks with density
  ``sigma_b`` (per-sample step ``sigma_b / sqrt(rate)``), the discrete model of Kalibr
  and of the EuRoC ``sensor.yaml`` keys.
- Depth: absolute pressure ``P = P_surface + rho g (z_surface - z)`` of the pressure port
  at ``sensors.depth.position`` in B, plus white noise of ``noise_m`` metres of water.
- DVL: velocity of the DVL's origin relative to the world, in the DVL frame ``D`` at
  ``T_BD``: ``v_D = R_BD^T (R_WB^T v_W + w_B x p_BD)``, plus white noise per axis; runs
  of missing pings (lost bottom lock) start with a fixed probability per ping and have
  a geometric length.

Each stream draws from its own seeded generator, so a recording's bytes depend on its
seed only, and a change to one sensor leaves the others' noise as it was.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwpose.geometry import Pose
from uwpose.synth.camera import R_BODY_OPTICAL
from uwpose.synth.schema import DepthSpec, DvlSpec, Extrinsic, ImuSpec, SensorsSpec
from uwpose.synth.trajectory import PassMotion

DIFF_NS = 50_000  # central-difference step (50 us) of velocities, accelerations, rates


def extrinsic_pose(value: Extrinsic) -> Pose:
    """A scenario extrinsic ({position, quaternion w-first}) as a Pose."""
    return Pose(np.asarray(value.position, float), np.asarray(value.quaternion, float))


def sample_stamps(first_ns: int, last_ns: int, rate_hz: float) -> np.ndarray:
    """Stamps at ``rate_hz`` from ``first_ns`` up to ``last_ns`` (whole nanoseconds)."""
    count = int((last_ns - first_ns) * rate_hz / 1e9) + 1
    return first_ns + np.round(np.arange(count) * (1e9 / rate_hz)).astype(np.int64)


@dataclass(frozen=True)
class BodyMotion:
    """True state of the body (IMU) frame at ``stamps_ns``."""

    stamps_ns: np.ndarray
    position: np.ndarray  # (N, 3) p_WB, m
    rotation: np.ndarray  # (N, 3, 3) R_WB
    velocity: np.ndarray  # (N, 3) v_W, m/s
    acceleration: np.ndarray  # (N, 3) a_W, m/s^2
    rate: np.ndarray  # (N, 3) w_B, rad/s


def camera_matrices(angles_deg: np.ndarray) -> np.ndarray:
    """R_WC (N, 3, 3) of ``uwpose.synth.camera.camera_rotation`` for (yaw, pitch, roll).

    The same rotation (intrinsic z-y'-x'', then the optical axes), written out in numpy
    because the IMU needs it at 3 x 200 samples per second of every pass, and SciPy's
    Rotation composes and converts that many 5-10 times slower; tests/test_sensors.py checks
    it against camera_rotation."""
    yaw, pitch, roll = np.radians(angles_deg).T
    cy, sy, cp, sp, cr, sr = (
        np.cos(yaw),
        np.sin(yaw),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(roll),
        np.sin(roll),
    )
    body = np.empty((len(yaw), 3, 3))
    body[:, 0] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1)
    body[:, 1] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1)
    body[:, 2] = np.stack([-sp, cp * sr, cp * cr], -1)
    return body @ R_BODY_OPTICAL


def _body_poses(
    motion: PassMotion, t_bc: Pose, stamps_ns: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """p_WB (N, 3) and R_WB (N, 3, 3) at the stamps."""
    t_cb = t_bc.inverse()
    positions, angles = motion.angles_at(stamps_ns)
    r_wc = camera_matrices(angles)
    return positions + r_wc @ t_cb.position, r_wc @ t_cb.rotation.as_matrix()


def _log_small(m: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices (N, 3, 3) of angles well below pi."""
    v = 0.5 * np.stack(
        [m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]], -1
    )
    sin = np.linalg.norm(v, axis=-1, keepdims=True)
    scale = np.where(sin > 1e-12, np.arcsin(np.clip(sin, 0.0, 1.0)) / np.maximum(sin, 1e-300), 1.0)
    return v * scale


def body_motion(motion: PassMotion, t_bc: Pose, stamps_ns: np.ndarray) -> BodyMotion:
    stamps = np.asarray(stamps_ns, np.int64)
    p0, r0 = _body_poses(motion, t_bc, stamps)
    ahead, r_ahead = _body_poses(motion, t_bc, stamps + DIFF_NS)
    behind, r_behind = _body_poses(motion, t_bc, stamps - DIFF_NS)
    h = DIFF_NS / 1e9
    velocity = (ahead - behind) / (2 * h)
    acceleration = (ahead - 2 * p0 + behind) / (h * h)
    # log(R0^T R(t+h)) - log(R0^T R(t-h)) = 2 h w_B + O(h^3): the rate in the body frame.
    r0_t = np.swapaxes(r0, 1, 2)
    rate = (_log_small(r0_t @ r_ahead) - _log_small(r0_t @ r_behind)) / (2 * h)
    return BodyMotion(stamps, p0, r0, velocity, acceleration, rate)


def specific_force(state: BodyMotion, gravity: float) -> np.ndarray:
    """f_B = R_WB^T (a_W - g_W) with g_W = (0, 0, -g): +g up when the IMU is at rest."""
    return _transposed(state.rotation, state.acceleration + np.array([0.0, 0.0, gravity]))


def _transposed(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v for stacks of matrices (N, 3, 3) and vectors (N, 3)."""
    return np.einsum("nji,nj->ni", r, v)


def noise_and_bias(
    rng: np.random.Generator, n: int, rate_hz: float, density: float, walk: float, bias_std: float
) -> tuple[np.ndarray, np.ndarray]:
    """(white noise, bias) of ``n`` samples of a 3-axis sensor at ``rate_hz``."""
    white = rng.normal(0.0, density * np.sqrt(rate_hz), (n, 3))
    start = rng.normal(0.0, bias_std, 3)
    steps = rng.normal(0.0, walk / np.sqrt(rate_hz), (n, 3))
    steps[0] = 0.0
    return white, start + np.cumsum(steps, axis=0)


@dataclass(frozen=True)
class ImuData:
    stamps_ns: np.ndarray
    gyro: np.ndarray  # (N, 3) rad/s, measured
    accel: np.ndarray  # (N, 3) m/s^2, measured specific force
    gyro_bias: np.ndarray  # (N, 3) the true biases in the measurements
    accel_bias: np.ndarray


def simulate_imu(
    spec: ImuSpec,
    gravity: float,
    motion: PassMotion,
    t_bc: Pose,
    stamps_ns: np.ndarray,
    gyro_rng: np.random.Generator,
    accel_rng: np.random.Generator,
) -> ImuData:
    state = body_motion(motion, t_bc, stamps_ns)
    n = len(stamps_ns)
    g_white, g_bias = noise_and_bias(
        gyro_rng,
        n,
        spec.rate_hz,
        spec.gyro_noise_density,
        spec.gyro_random_walk,
        spec.gyro_bias_std,
    )
    a_white, a_bias = noise_and_bias(
        accel_rng,
        n,
        spec.rate_hz,
        spec.accel_noise_density,
        spec.accel_random_walk,
        spec.accel_bias_std,
    )
    gyro = state.rate + g_bias + g_white
    accel = specific_force(state, gravity) + a_bias + a_white
    return ImuData(state.stamps_ns, gyro, accel, g_bias, a_bias)


def sensor_height(motion: PassMotion, t_bc: Pose, position_b: np.ndarray, stamps_ns) -> np.ndarray:
    """World height z_W of a point fixed in the body frame (the pressure port)."""
    p_wb, r_wb = _body_poses(motion, t_bc, np.asarray(stamps_ns, np.int64))
    return (p_wb + r_wb @ np.asarray(position_b, float))[:, 2]


@dataclass(frozen=True)
class DepthData:
    stamps_ns: np.ndarray
    pressure_pa: np.ndarray  # (N,) absolute pressure


def simulate_depth(
    spec: DepthSpec,
    gravity: float,
    surface_z: float,
    motion: PassMotion,
    t_bc: Pose,
    stamps_ns: np.ndarray,
    rng: np.random.Generator,
) -> DepthData:
    z = sensor_height(motion, t_bc, np.asarray(spec.position), stamps_ns)
    per_metre = spec.water_density * gravity
    noise = rng.normal(0.0, spec.noise_m * per_metre, len(z))
    return DepthData(
        np.asarray(stamps_ns, np.int64),
        spec.surface_pressure_pa + per_metre * (surface_z - z) + noise,
    )


def dvl_velocity(state: BodyMotion, t_bd: Pose) -> np.ndarray:
    """True v_D of the DVL origin: R_BD^T (R_WB^T v_W + w_B x p_BD)."""
    v_b = _transposed(state.rotation, state.velocity) + np.cross(state.rate, t_bd.position)
    return v_b @ t_bd.rotation.as_matrix()  # R_BD^T v_b, row by row


def dropout_mask(rng: np.random.Generator, n: int, start: float, mean_pings: float) -> np.ndarray:
    """True where a ping is lost: runs that start with probability ``start`` per ping and
    end with probability 1 / ``mean_pings`` per further ping."""
    starts = rng.random(n) < start
    ends = rng.random(n) < 1.0 / max(mean_pings, 1.0)
    lost = np.zeros(n, dtype=bool)
    inside = False
    for k in range(n):
        inside = (not ends[k]) if inside else bool(starts[k])
        lost[k] = inside
    return lost


@dataclass(frozen=True)
class DvlData:
    stamps_ns: np.ndarray  # pings received (dropouts removed)
    velocity: np.ndarray  # (N, 3) m/s in the DVL frame
    lost: int  # pings dropped


def simulate_dvl(
    spec: DvlSpec,
    motion: PassMotion,
    t_bc: Pose,
    stamps_ns: np.ndarray,
    rng: np.random.Generator,
) -> DvlData:
    state = body_motion(motion, t_bc, stamps_ns)
    t_bd = extrinsic_pose(spec.T_body_dvl)
    n = len(stamps_ns)
    velocity = dvl_velocity(state, t_bd) + rng.normal(0.0, spec.noise_mps, (n, 3))
    lost = dropout_mask(rng, n, spec.dropouts.start_probability, spec.dropouts.mean_pings)
    return DvlData(state.stamps_ns[~lost], velocity[~lost], int(lost.sum()))


@dataclass(frozen=True)
class PassSensors:
    """Every sensor stream of one pass."""

    imu: ImuData
    depth: DepthData
    dvl: DvlData


def simulate_pass(
    spec: SensorsSpec,
    surface_z: float,
    motion: PassMotion,
    image_stamps: np.ndarray,
    rngs: dict[str, np.random.Generator],
) -> PassSensors:
    """All streams over the pass's images, first to last image stamp, each at its rate.

    ``rngs``: one generator per stream (``gyro``, ``accel``, ``depth``, ``dvl``)."""
    first, last = int(image_stamps[0]), int(image_stamps[-1])
    t_bc = extrinsic_pose(spec.T_body_camera)
    g = spec.gravity_mps2
    imu = simulate_imu(
        spec.imu,
        g,
        motion,
        t_bc,
        sample_stamps(first, last, spec.imu.rate_hz),
        rngs["gyro"],
        rngs["accel"],
    )
    depth = simulate_depth(
        spec.depth,
        g,
        surface_z,
        motion,
        t_bc,
        sample_stamps(first, last, spec.depth.rate_hz),
        rngs["depth"],
    )
    dvl = simulate_dvl(
        spec.dvl, motion, t_bc, sample_stamps(first, last, spec.dvl.rate_hz), rngs["dvl"]
    )
    return PassSensors(imu, depth, dvl)
