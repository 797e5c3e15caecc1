"""Camera trajectories: one pass per split, planned paths plus smooth vehicle wobble.

A path kind turns its config into a dense plan of (position, yaw, pitch, roll) over a
pass's normalised time s in [0, 1]; the pass duration is frames / camera rate, so
``--frames`` changes the vehicle speed, not the route. Angles follow
``uwpose.synth.camera.camera_rotation`` (yaw about world z with 0 = +x, pitch positive
looking down, roll positive right side down). Splits never share a pass:

- ``lawnmower`` (tank1): lanes along one axis of a box region at a few heights,
  constant heading. Validation and test fly their own lanes, offset between the
  training lanes and at other heights, so no split holds near-duplicates of another.
- ``sweeps`` (tank2): the vehicle visits 5 points and sweeps its yaw there while pitch
  and roll oscillate; each pass has its own yaw span, pitch/roll ranges and phases, and
  may visit its own points (``points`` in the pass).
- ``spiral`` (simulator): an elliptical spiral around the pipe axis, the camera facing
  the axis; passes differ in direction, phase, number of turns and radius.

A pass lasts frames / camera rate, but never less than its route needs to stay within
the vehicle's limits, as peaks: speed, acceleration, turn rate and angular acceleration
(``max_speed_mps``, ``max_accel_mps2``, ``max_turn_rate_dps``, ``max_angular_accel_dps2``;
``Plan.min_duration`` reads them off the plan's derivatives). A short recording of a long
route is taken at a lower frame rate instead of at an impossible speed (the pose topic and
the IMU keep their own rates, so they still sample the motion finely). The limits shape the
plans too: each waypoint leg gets the time its length and turn need under them (a 5 cm
lane change is not flown in a tenth of a long lane's time), and every ease and envelope
has zero slope at its ends, so the IMU sees no step in velocity or turn rate.

The true pose at any time comes from the plan plus a wobble (a sum of a few sinusoids
with random frequencies and phases per degree of freedom, seeded): the recorded
ground truth is exact; the tank's pose topic adds tracking noise on top.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from uwpose.errors import TrajectoryError  # re-exported
from uwpose.synth.camera import camera_rotation, quaternions
from uwpose.synth.schema import (
    Lawnmower,
    LawnmowerPass,
    Spiral,
    SpiralPass,
    SweepPass,
    Sweeps,
    Trajectory,
)

PLAN_SAMPLES = 4000  # dense plan points per pass, joined by a cubic spline (Plan.at)


@dataclass(frozen=True)
class Plan:
    """Dense plan of one pass: s in [0, 1] -> position (m) and yaw/pitch/roll (deg)."""

    s: np.ndarray  # (K,)
    position: np.ndarray  # (K, 3)
    angles: np.ndarray  # (K, 3) yaw, pitch, roll (unwrapped)

    def min_duration(self, limits: Limits) -> float:
        """Shortest duration (s) at which the plan's peak speed, acceleration, turn rate and
        angular acceleration stay within ``limits``: with t = s D, a d-th derivative in s
        divided by D^d is the one in time. Turn rates are read as the rates of the three
        angles (their norm): the body rate to first order at the tanks' small pitch and roll.
        """
        s = np.linspace(0.0, 1.0, 4 * len(self.s))
        peak = [
            float(np.linalg.norm(self._spline(s, nu)[:, cols], axis=1).max())
            for nu, cols in ((1, slice(0, 3)), (2, slice(0, 3)), (1, slice(3, 6)), (2, slice(3, 6)))
        ]
        return max(
            peak[0] / limits.speed,
            np.sqrt(peak[1] / limits.accel),
            peak[2] / limits.turn_rate,
            np.sqrt(peak[3] / limits.angular_accel),
        )

    @cached_property
    def _spline(self) -> CubicSpline:
        return CubicSpline(self.s, np.concatenate([self.position, self.angles], axis=1))

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and angles at ``s``: a C2 cubic spline through the plan points.

        Twice differentiable, so the IMU's accelerations and turn rates (second and first
        derivatives, uwpose.synth.sensors) are those of the very poses the images show;
        a linear interpolation would put a velocity kink at every plan point. Within one
        plan step beyond either end the end pieces extend the spline (the IMU's central
        differences reach a millisecond past the first and last image); further out the
        vehicle holds the end pose.
        """
        margin = 1.0 / max(len(self.s) - 1, 1)
        values = self._spline(np.clip(np.asarray(s, np.float64), -margin, 1.0 + margin))
        return values[..., :3], values[..., 3:]


@dataclass(frozen=True)
class Limits:
    """The vehicle's peak speed (m/s), acceleration (m/s^2), turn rate (deg/s) and angular
    acceleration (deg/s^2), from the trajectory config."""

    speed: float
    accel: float
    turn_rate: float
    angular_accel: float

    @classmethod
    def of(cls, cfg: Trajectory) -> Limits:
        return cls(
            cfg.max_speed_mps, cfg.max_accel_mps2, cfg.max_turn_rate_dps, cfg.max_angular_accel_dps2
        )


# Peak speed and peak acceleration of a leg of length d flown in time T with _ease:
# EASE_SPEED d / T and EASE_ACCEL d / T^2 (15/8 and 10 / sqrt(3) for smootherstep).
EASE_SPEED = 1.875
EASE_ACCEL = 5.7735


def _ease(x: np.ndarray) -> np.ndarray:
    """Smootherstep: the vehicle slows into and out of every waypoint with zero velocity
    and zero acceleration at both ends (C2), so the IMU sees no step in specific force."""
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def leg_durations(lengths: np.ndarray, turns: np.ndarray, limits: Limits) -> np.ndarray:
    """Time (s) each eased leg needs for its length (m) and turn (deg) within ``limits``:
    the speed bound grows with the length, the acceleration bound with its square root."""
    return np.maximum.reduce(
        [
            EASE_SPEED * lengths / limits.speed,
            np.sqrt(EASE_ACCEL * lengths / limits.accel),
            EASE_SPEED * turns / limits.turn_rate,
            np.sqrt(EASE_ACCEL * turns / limits.angular_accel),
            np.full_like(lengths, 1e-6),
        ]
    )


def waypoint_plan(points: np.ndarray, angles: np.ndarray, limits: Limits) -> Plan:
    """Plan through waypoints (M, 3) with angles (M, 3); each leg takes the time it needs
    under the vehicle's limits (``leg_durations``)."""
    if len(points) < 2:
        raise TrajectoryError("a path needs at least two waypoints")
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    turns = np.max(np.abs(np.diff(angles, axis=0)), axis=1)
    cost = leg_durations(lengths, turns, limits)
    bounds = np.concatenate([[0.0], np.cumsum(cost)]) / np.sum(cost)
    s = np.linspace(0.0, 1.0, PLAN_SAMPLES)
    seg = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(points) - 2)
    local = _ease(np.clip((s - bounds[seg]) / (bounds[seg + 1] - bounds[seg]), 0.0, 1.0))[:, None]
    pos = points[seg] * (1 - local) + points[seg + 1] * local
    ang = angles[seg] * (1 - local) + angles[seg + 1] * local
    return Plan(s, pos, ang)


# ----------------------------------------------------------------------------- kinds


def lawnmower_plan(cfg: Lawnmower, pass_cfg: LawnmowerPass, where: str) -> Plan:
    box = {ax: getattr(cfg.region, ax) for ax in "xyz"}
    along = cfg.lane_axis
    across = "x" if along == "y" else "y"
    n, offset, layers = pass_cfg.lanes, pass_cfg.lane_offset, pass_cfg.layers
    if n < 1 or not layers:
        raise TrajectoryError(f"{where}: a pass needs lanes >= 1 and at least one layer")
    spacing = 1.0 / max(n - 1 + (offset > 0), 1)
    lanes = np.clip((np.arange(n) + offset) * spacing, 0.0, 1.0)
    points = []
    forward = True
    for k, layer in enumerate(layers):
        z = box["z"][0] + layer * (box["z"][1] - box["z"][0])
        order = lanes if k % 2 == 0 else lanes[::-1]
        for lane in order:
            c = box[across][0] + lane * (box[across][1] - box[across][0])
            ends = box[along] if forward else box[along][::-1]
            for e in ends:
                p = {along: e, across: c, "z": z}
                points.append([p["x"], p["y"], p["z"]])
            forward = not forward
    points = np.array(points)
    heading = [cfg.heading_deg, cfg.pitch_deg, cfg.roll_deg]
    angles = np.tile(heading, (len(points), 1))
    return waypoint_plan(points, angles, Limits.of(cfg))


def sweeps_plan(cfg: Sweeps, pass_cfg: SweepPass, where: str) -> Plan:
    # A pass may visit its own stations (e.g. ones no training pass visits).
    stations = np.asarray(cfg.points if pass_cfg.points is None else pass_cfg.points, float)
    if len(stations) < 1:
        raise TrajectoryError(f"{where}.points: expected a list of [x, y, z]")
    heading = cfg.heading_deg
    yaw_lo, yaw_hi = pass_cfg.yaw
    pitch_lo, pitch_hi = pass_cfg.pitch
    roll_lo, roll_hi = pass_cfg.roll
    cycles, phase, transit = pass_cfg.cycles, pass_cfg.phase, cfg.transit_fraction
    m = len(stations)
    per = PLAN_SAMPLES // m
    s_all, pos_all, ang_all = [], [], []
    rest = np.array([heading, 0.5 * (pitch_lo + pitch_hi), 0.0])
    for i, station in enumerate(stations):
        tau = np.linspace(0.0, 1.0, per, endpoint=(i == m - 1))
        s_all.append((i + tau) / m)
        previous = stations[i - 1] if i > 0 else station
        move = _ease(np.clip(tau / transit, 0, 1))[:, None]
        pos_all.append(previous * (1 - move) + station * move)
        sweep = np.clip((tau - transit) / (1 - transit), 0, 1)
        # Start and end each sweep at the rest pose with zero turn rate (a square root of
        # the sine here once gave the IMU cusps of hundreds of degrees per second).
        envelope = np.sin(np.pi * sweep) ** 2
        yaw = (
            heading
            + 0.5 * (yaw_lo + yaw_hi)
            + 0.5 * (yaw_hi - yaw_lo) * np.sin(2 * np.pi * (cycles * sweep + phase + 0.17 * i))
        )
        yaw = heading + (yaw - heading) * envelope
        pitch = (
            rest[1]
            + 0.5
            * (pitch_hi - pitch_lo)
            * np.sin(2 * np.pi * (1.7 * cycles * sweep + phase + 0.3 * i))
            * envelope
        )
        roll = 0.5 * (roll_lo + roll_hi) + 0.5 * (roll_hi - roll_lo) * np.sin(
            2 * np.pi * (1.3 * cycles * sweep + 2 * phase + 0.5 * i)
        )
        ang_all.append(np.stack([yaw, pitch, roll * envelope], -1))
    return Plan(np.concatenate(s_all), np.concatenate(pos_all), np.concatenate(ang_all))


def spiral_plan(cfg: Spiral, pass_cfg: SpiralPass, where: str) -> Plan:
    cx, cy = cfg.centre
    rx, ry = cfg.radii
    z0, z1 = pass_cfg.z
    turns, scale = pass_cfg.turns, pass_cfg.radius_scale
    phase = np.radians(pass_cfg.phase_deg)
    direction = -1.0 if pass_cfg.clockwise else 1.0
    s = np.linspace(0.0, 1.0, PLAN_SAMPLES)
    phi = phase + direction * 2 * np.pi * turns * s
    x = cx + scale * rx * np.cos(phi)
    y = cy + scale * ry * np.sin(phi)
    z = z0 + (z1 - z0) * s
    yaw = np.degrees(np.unwrap(np.arctan2(cy - y, cx - x)))  # face the pipe axis
    pitch = np.full_like(s, cfg.pitch_deg)
    roll = np.zeros_like(s)
    return Plan(s, np.stack([x, y, z], -1), np.stack([yaw, pitch, roll], -1))


KINDS = {"lawnmower": lawnmower_plan, "sweeps": sweeps_plan, "spiral": spiral_plan}


def make_plan(cfg: Trajectory, pass_name: str) -> Plan:
    where = "trajectory"
    if pass_name not in cfg.passes:
        raise TrajectoryError(f"{where}.passes: no pass {pass_name!r}")
    return KINDS[cfg.kind](cfg, cfg.passes[pass_name], f"{where}.passes.{pass_name}")


# ----------------------------------------------------------------------------- wobble


@dataclass(frozen=True)
class Wobble:
    """Smooth random motion around the plan: per DOF a sum of sinusoids (seeded)."""

    freqs: np.ndarray  # (6, K) Hz
    phases: np.ndarray  # (6, K)
    amps: np.ndarray  # (6, K): x, y, z in m; yaw, pitch, roll in deg

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        position_m: float,
        angle_deg: float,
        band_hz: tuple[float, float],
        k: int = 5,
    ) -> Wobble:
        freqs = rng.uniform(band_hz[0], band_hz[1], (6, k))
        phases = rng.uniform(0, 2 * np.pi, (6, k))
        scale = np.array([position_m] * 3 + [angle_deg] * 3)[:, None]
        amps = rng.normal(0.0, 1.0, (6, k)) * scale * np.sqrt(2.0 / k)  # RMS ~ scale
        return cls(freqs, phases, amps)

    def at(self, t: np.ndarray) -> np.ndarray:
        """(N, 6) offsets at times t (s)."""
        arg = 2 * np.pi * self.freqs[None] * np.asarray(t)[:, None, None] + self.phases[None]
        return np.sum(self.amps[None] * np.sin(arg), axis=-1)


@dataclass(frozen=True)
class PassMotion:
    """True left-camera pose over one pass: plan + wobble, evaluated at any stamp."""

    name: str
    plan: Plan
    wobble: Wobble
    t0_ns: int
    duration_s: float

    def angles_at(self, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = (np.asarray(stamps_ns, np.int64) - self.t0_ns) / 1e9
        pos, ang = self.plan.at(t / max(self.duration_s, 1e-9))
        offset = self.wobble.at(t)
        return pos + offset[:, :3], ang + offset[:, 3:]

    def poses_at(self, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and w-first quaternions (N, 4) of T_wc at the stamps."""
        pos, ang = self.angles_at(stamps_ns)
        return pos, quaternions(camera_rotation(ang[:, 0], ang[:, 1], ang[:, 2]))


def tracking_noise(
    positions: np.ndarray,
    quats: np.ndarray,
    rng: np.random.Generator,
    position_m: float,
    rotation_deg: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The measured pose of a camera-based tracker: white position and rotation noise."""
    n = len(positions)
    noisy_p = positions + rng.normal(0.0, position_m, (n, 3))
    delta = Rotation.from_rotvec(np.radians(rng.normal(0.0, rotation_deg, (n, 3))))
    noisy_r = Rotation.from_quat(quats, scalar_first=True) * delta
    return noisy_p, quaternions(noisy_r)
