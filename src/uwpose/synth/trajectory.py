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

A pass lasts frames / camera rate, but never less than its route allows at the
vehicle's top speed and turn rate (``max_speed_mps``, ``max_turn_rate_dps``): a short
recording of a long route is taken at a lower frame rate instead of at an impossible
speed (the pose topic keeps its own rate, so it still samples the motion finely).

The true pose at any time comes from the plan plus a wobble (a sum of a few sinusoids
with random frequencies and phases per degree of freedom, seeded): the recorded
ground truth is exact; the tank's pose topic adds tracking noise on top.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from uwpose.synth.camera import camera_rotation, quaternions

PLAN_SAMPLES = 4000  # dense plan points per pass, interpolated linearly


class TrajectoryError(ValueError):
    """A trajectory config is invalid."""


@dataclass(frozen=True)
class Plan:
    """Dense plan of one pass: s in [0, 1] -> position (m) and yaw/pitch/roll (deg)."""

    s: np.ndarray  # (K,)
    position: np.ndarray  # (K, 3)
    angles: np.ndarray  # (K, 3) yaw, pitch, roll (unwrapped)

    def extent(self) -> tuple[float, float]:
        """Path length (m) and total turning (deg, largest axis per step) of the plan."""
        length = float(np.sum(np.linalg.norm(np.diff(self.position, axis=0), axis=1)))
        turning = float(np.sum(np.max(np.abs(np.diff(self.angles, axis=0)), axis=1)))
        return length, turning

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, 1.0)
        pos = np.stack([np.interp(s, self.s, self.position[:, i]) for i in range(3)], -1)
        ang = np.stack([np.interp(s, self.s, self.angles[:, i]) for i in range(3)], -1)
        return pos, ang


def _ease(x: np.ndarray) -> np.ndarray:
    """Smoothstep: the vehicle slows into and out of every waypoint."""
    return x * x * (3.0 - 2.0 * x)


def waypoint_plan(
    points: np.ndarray, angles: np.ndarray, lin_speed: float, ang_speed: float
) -> Plan:
    """Plan through waypoints (M, 3) with angles (M, 3); time per leg ~ its length."""
    if len(points) < 2:
        raise TrajectoryError("a path needs at least two waypoints")
    leg = np.linalg.norm(np.diff(points, axis=0), axis=1) / lin_speed
    turn = np.max(np.abs(np.diff(angles, axis=0)), axis=1) / ang_speed
    cost = np.maximum(np.maximum(leg, turn), 1e-6)
    bounds = np.concatenate([[0.0], np.cumsum(cost)]) / np.sum(cost)
    s = np.linspace(0.0, 1.0, PLAN_SAMPLES)
    seg = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(points) - 2)
    local = _ease(np.clip((s - bounds[seg]) / (bounds[seg + 1] - bounds[seg]), 0.0, 1.0))[:, None]
    pos = points[seg] * (1 - local) + points[seg + 1] * local
    ang = angles[seg] * (1 - local) + angles[seg + 1] * local
    return Plan(s, pos, ang)


def _interval(spec: dict[str, Any], key: str, where: str) -> tuple[float, float]:
    value = spec.get(key)
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{where}.{key}: expected [min, max], got {value!r}") from None
    return lo, hi


# ----------------------------------------------------------------------------- kinds


def lawnmower_plan(cfg: dict[str, Any], pass_cfg: dict[str, Any], where: str) -> Plan:
    region = cfg.get("region", {})
    box = {ax: _interval(region, ax, f"{where}.region") for ax in "xyz"}
    along = cfg.get("lane_axis", "y")
    if along not in ("x", "y"):
        raise TrajectoryError(f"{where}.lane_axis must be 'x' or 'y', got {along!r}")
    across = "x" if along == "y" else "y"
    n = int(pass_cfg.get("lanes", 5))
    offset = float(pass_cfg.get("lane_offset", 0.0))
    layers = [float(f) for f in pass_cfg.get("layers", [0.5])]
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
    heading = [
        float(cfg.get("heading_deg", 0.0)),
        float(cfg.get("pitch_deg", 0.0)),
        float(cfg.get("roll_deg", 0.0)),
    ]
    angles = np.tile(heading, (len(points), 1))
    return waypoint_plan(points, angles, 1.0, 1.0)


def sweeps_plan(cfg: dict[str, Any], pass_cfg: dict[str, Any], where: str) -> Plan:
    # A pass may visit its own stations (e.g. ones no training pass visits).
    stations = np.asarray(pass_cfg.get("points", cfg.get("points")), float)
    if stations.ndim != 2 or stations.shape[1] != 3 or len(stations) < 1:
        raise TrajectoryError(f"{where}.points: expected a list of [x, y, z]")
    heading = float(cfg.get("heading_deg", 0.0))
    yaw_lo, yaw_hi = _interval(pass_cfg, "yaw", where)
    pitch_lo, pitch_hi = _interval(pass_cfg, "pitch", where)
    roll_lo, roll_hi = _interval(pass_cfg, "roll", where)
    cycles = float(pass_cfg.get("cycles", 1.0))
    phase = float(pass_cfg.get("phase", 0.0))
    transit = float(cfg.get("transit_fraction", 0.15))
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
        envelope = np.sin(np.pi * sweep) ** 0.5  # start and end each sweep at the rest pose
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


def spiral_plan(cfg: dict[str, Any], pass_cfg: dict[str, Any], where: str) -> Plan:
    cx, cy = (float(v) for v in cfg.get("centre", [0.0, 0.0]))
    rx, ry = (float(v) for v in cfg.get("radii", [1.0, 1.0]))
    z0, z1 = _interval(pass_cfg, "z", where)
    turns = float(pass_cfg.get("turns", 1.0))
    scale = float(pass_cfg.get("radius_scale", 1.0))
    phase = np.radians(float(pass_cfg.get("phase_deg", 0.0)))
    direction = -1.0 if pass_cfg.get("clockwise", False) else 1.0
    s = np.linspace(0.0, 1.0, PLAN_SAMPLES)
    phi = phase + direction * 2 * np.pi * turns * s
    x = cx + scale * rx * np.cos(phi)
    y = cy + scale * ry * np.sin(phi)
    z = z0 + (z1 - z0) * s
    yaw = np.degrees(np.unwrap(np.arctan2(cy - y, cx - x)))  # face the pipe axis
    pitch = np.full_like(s, float(cfg.get("pitch_deg", 0.0)))
    roll = np.zeros_like(s)
    return Plan(s, np.stack([x, y, z], -1), np.stack([yaw, pitch, roll], -1))


KINDS = {"lawnmower": lawnmower_plan, "sweeps": sweeps_plan, "spiral": spiral_plan}


def make_plan(cfg: dict[str, Any], pass_name: str) -> Plan:
    where = "trajectory"
    kind = cfg.get("kind")
    if kind not in KINDS:
        raise TrajectoryError(f"{where}.kind: unknown {kind!r}; known: {sorted(KINDS)}")
    passes = cfg.get("passes", {})
    if pass_name not in passes:
        raise TrajectoryError(f"{where}.passes: no pass {pass_name!r}")
    return KINDS[kind](cfg, passes[pass_name], f"{where}.passes.{pass_name}")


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
