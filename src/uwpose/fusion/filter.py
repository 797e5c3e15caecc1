"""Causal fusion of a recording's streams: IMU, depth, DVL and regressor poses in time
order, one fused camera pose (with covariance) per camera frame; optionally smoothed.

Order of events: by stamp; at equal stamps the IMU sample first, then depth, DVL, and
the pose last, so that a camera frame's output has seen every reading up to its stamp.
Each step to the next stamp takes the IMU interpolated at its middle between the
samples around it (the midpoint rule, ``ErrorStateEkf.propagate``): a reading between
two IMU samples uses the next one, so online its state comes one IMU period late; after
the last sample, the last is held. The filter starts at the first pose
stamped at or after the first IMU sample (or at a given initial state); readings
before the start are skipped and counted.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from uwpose.calibration import chi2_quantile
from uwpose.errors import ConfigError, RecordingError
from uwpose.fusion import so3
from uwpose.fusion.ekf import BA, BG, DIM, TH, ErrorStateEkf, Noise, NominalState, P, V
from uwpose.fusion.settings import FusionSettings
from uwpose.fusion.smoother import History, rts
from uwpose.fusion.streams import (
    DepthStream,
    DvlStream,
    Extrinsics,
    ImuStream,
    PoseStream,
    check_covariance,
)

logger = logging.getLogger(__name__)

IMU, INIT, DEPTH, DVL, POSE = range(5)
STREAMS = {IMU: "imu", DEPTH: "depth", DVL: "dvl", POSE: "pose"}


def rotation_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(q_wxyz, scalar_first=True).as_matrix()


def _quaternion(matrices: np.ndarray) -> np.ndarray:
    """w-first quaternions on w >= 0 of (N, 3, 3) rotation matrices."""
    q = Rotation.from_matrix(matrices).as_quat(scalar_first=True)
    return np.where(q[:, :1] < 0, -q, q)


@dataclass(frozen=True)
class InitialState:
    """A given start (instead of the first pose): the body state at ``t``; ``covariance``
    (15 x 15 over dp, dv, dtheta (body), db_g, db_a) or None for conf/fuse/default.yaml's
    ``initial`` spreads."""

    t: float
    position: np.ndarray
    quaternion: np.ndarray  # R_WB, w first
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    covariance: np.ndarray | None = None

    def nominal(self) -> NominalState:
        values = [self.position, self.velocity, self.gyro_bias, self.accel_bias]
        arrays = [np.array(v, dtype=np.float64) for v in values]  # copies: the filter moves them
        q = np.asarray(self.quaternion, dtype=np.float64)
        if any(a.shape != (3,) for a in arrays) or q.shape != (4,):
            raise ConfigError("initial state: expected 3-vectors and a w-first quaternion (4)")
        if not all(np.all(np.isfinite(a)) for a in [*arrays, q]) or not math.isfinite(self.t):
            raise ConfigError("initial state: every value must be finite")
        return NominalState(
            arrays[0], arrays[1], rotation_matrix(q / np.linalg.norm(q)), *arrays[2:]
        )


@dataclass(frozen=True)
class Trajectory:
    """Per fused camera frame: T_WC and its covariance (dp, left eps, both in W), and the
    body state behind it (velocity in W, biases, the 15 x 15 error covariance)."""

    t: np.ndarray  # (M,)
    position: np.ndarray  # (M, 3) camera centre in W
    quaternion: np.ndarray  # (M, 4) R_WC, w first, w >= 0
    covariance: np.ndarray  # (M, 6, 6)
    velocity: np.ndarray  # (M, 3) body origin, W
    gyro_bias: np.ndarray  # (M, 3)
    accel_bias: np.ndarray  # (M, 3)
    state_covariance: np.ndarray  # (M, 15, 15)


@dataclass(frozen=True)
class StreamCounts:
    used: int = 0  # forced ones included
    rejected: int = 0  # failed the chi-square gate
    skipped: int = 0  # before the filter started
    forced: int = 0  # used without the gate after a run of rejections (max_rejected_run)


@dataclass(frozen=True)
class FusionResult:
    frame_index: np.ndarray  # (M,) rows of the pose stream that have a fused pose
    accepted: np.ndarray  # (M,) bool: that frame's own pose passed the gate
    filtered: Trajectory  # the causal estimate
    smoothed: Trajectory | None  # the RTS estimate (settings.smooth or fuse(smooth=True))
    counts: dict[str, StreamCounts]  # per stream: imu, depth, dvl, pose
    forced: np.ndarray | None = None  # (M,) bool: that frame's pose was forced past the gate


def gate_threshold(probability: float | None, dof: int) -> float | None:
    """The chi-square bound a normalised innovation squared must not exceed: the
    ``probability`` quantile with ``dof`` degrees of freedom (None: no gate)."""
    return None if probability is None else chi2_quantile(probability, dof)


class CausalPass:
    """One causal pass: the event loop's state (filter, counters, outputs, history)."""

    def __init__(
        self,
        settings: FusionSettings,
        extrinsics: Extrinsics,
        imu: ImuStream,
        poses: PoseStream,
        depth: DepthStream | None,
        dvl: DvlStream | None,
        keep_history: bool,
    ) -> None:
        self.settings, self.imu, self.poses, self.depth, self.dvl = settings, imu, poses, depth, dvl
        self.t_bc = extrinsics.camera_position
        self.r_bc = rotation_matrix(extrinsics.camera_quaternion)
        self.depth_arm = extrinsics.depth_lever_arm
        self.r_bd = rotation_matrix(extrinsics.dvl_quaternion)
        self.dvl_arm = extrinsics.dvl_lever_arm
        self.noise = Noise(
            settings.imu.gyro_noise_density,
            settings.imu.accel_noise_density,
            settings.imu.gyro_random_walk,
            settings.imu.accel_random_walk,
            settings.gravity_vector,
        )
        self.gates = {
            POSE: gate_threshold(settings.pose.gate_probability, 6),
            DEPTH: gate_threshold(settings.depth.gate_probability, 1),
            DVL: gate_threshold(settings.dvl.gate_probability, 3),
        }
        self.default_pose_cov = np.diag(
            [settings.pose.position_std**2] * 3
            + [math.radians(settings.pose.orientation_std_deg) ** 2] * 3
        )
        self.pose_rotations = Rotation.from_quat(poses.quaternion, scalar_first=True).as_matrix()
        self.keep_history = keep_history
        self.history = History()
        self.ekf: ErrorStateEkf | None = None
        self.t = -math.inf
        self.last_imu = -1
        self.counts = {
            name: {"used": 0, "rejected": 0, "skipped": 0, "forced": 0} for name in STREAMS.values()
        }
        # A run of rejections means the filter, not the sensor, is off (a DVL that lost its
        # lock would drop out, not lie): after max_rejected_run in a row, the next reading
        # is used without the gate, so the filter cannot lock itself out for good.
        self.max_run = {
            POSE: settings.pose.max_rejected_run,
            DEPTH: settings.depth.max_rejected_run,
            DVL: settings.dvl.max_rejected_run,
        }
        self.rejected_run = {POSE: 0, DEPTH: 0, DVL: 0}
        self.forced_frames: list[bool] = []
        self.frames: list[int] = []
        self.accepted: list[bool] = []
        self.frame_epochs: list[int] = []
        self.outputs: list[tuple[NominalState, np.ndarray]] = []
        self.first_pose = 0  # the pose to start from (``confirmed_start``)

    # -- start ---------------------------------------------------------------------------

    def pose_covariance(self, i: int) -> np.ndarray:
        cov = self.poses.covariance
        return self.default_pose_cov if cov is None else cov[i]

    def start_from_pose(self, i: int) -> None:
        """Body state from T_WC and T_BC; its covariance mapped from the pose's:
        dtheta = R_WB^T eps, dp = dp_C + R_WB [t_BC]x dtheta."""
        init = self.settings.initial
        r_wb = self.pose_rotations[i] @ self.r_bc.T
        position = self.poses.position[i] - r_wb @ self.t_bc
        state = NominalState(position, np.zeros(3), r_wb, np.zeros(3), np.zeros(3))
        j = np.zeros((6, 6))
        j[3:6, 3:6] = r_wb.T
        j[0:3, 0:3] = np.eye(3)
        j[0:3, 3:6] = r_wb @ so3.skew(self.t_bc) @ r_wb.T
        pose_cov = j @ self.pose_covariance(i) @ j.T
        cov = np.zeros((DIM, DIM))
        index = np.r_[0:3, 6:9]
        cov[np.ix_(index, index)] = pose_cov
        cov[V, V] = np.eye(3) * init.velocity_std**2
        cov[BG, BG] = np.eye(3) * init.gyro_bias_std**2
        cov[BA, BA] = np.eye(3) * init.accel_bias_std**2
        self.begin(self.poses.t[i], state, cov)
        self.counts["pose"]["used"] += 1
        self.record_frame(i, True)

    def start_from_state(self, initial: InitialState) -> None:
        spread = self.settings.initial
        if initial.covariance is None:
            stds = [
                spread.position_std,
                spread.velocity_std,
                math.radians(spread.orientation_std_deg),
                spread.gyro_bias_std,
                spread.accel_bias_std,
            ]
            cov = np.diag(np.repeat(np.square(stds), 3))
        else:
            cov = np.asarray(initial.covariance, dtype=np.float64)
            if cov.shape != (DIM, DIM):
                raise ConfigError(f"initial state: covariance must be 15 x 15, got {cov.shape}")
            check_covariance("initial state", "covariance", cov[None], ConfigError)
        self.begin(initial.t, initial.nominal(), cov)

    def begin(self, t: float, state: NominalState, cov: np.ndarray) -> None:
        self.ekf = ErrorStateEkf(state, cov, self.noise, track_transition=self.keep_history)
        self.t = t
        if self.keep_history:
            self.history.start(t, state, cov)
        logger.info("fusion starts at %.3f s", t)

    # -- events --------------------------------------------------------------------------

    def propagate_to(self, t: float) -> None:
        dt = t - self.t
        if dt <= 0:
            return
        held = t - self.imu.t[self.last_imu]
        if held > self.settings.imu.max_gap:
            raise RecordingError(
                f"imu.t: no IMU sample between {float(self.imu.t[self.last_imu]):.6f} and "
                f"{t:.6f} s (a gap of {held:.3f} s, more than imu.max_gap "
                f"{self.settings.imu.max_gap} s)"
            )
        gyro, accel = self.imu_at(0.5 * (self.t + t))
        self.ekf.propagate(dt, gyro, accel)
        self.t = t

    def imu_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Gyro and specific force at ``t`` (the middle of a step): interpolated between
        the last sample and the next, held after the last one."""
        k, imu = self.last_imu, self.imu
        if k + 1 >= len(imu.t):
            return imu.gyro[k], imu.accel[k]
        w = (t - imu.t[k]) / (imu.t[k + 1] - imu.t[k])
        return (
            imu.gyro[k] + w * (imu.gyro[k + 1] - imu.gyro[k]),
            imu.accel[k] + w * (imu.accel[k + 1] - imu.accel[k]),
        )

    def measure(self, kind: int, i: int) -> tuple[bool, bool]:
        """(accepted, forced): forced when the gate was lifted after a run of rejections."""
        forced = 0 < self.max_run[kind] <= self.rejected_run[kind]
        ekf, gate = self.ekf, None if forced else self.gates[kind]
        if kind == POSE:
            outcome = ekf.update_pose(
                self.poses.position[i],
                self.pose_rotations[i],
                self.pose_covariance(i),
                self.t_bc,
                self.r_bc,
                gate,
            )
        elif kind == DEPTH:
            outcome = ekf.update_depth(self.depth.z[i], self.depth.std[i], self.depth_arm, gate)
        else:
            outcome = ekf.update_dvl(
                self.dvl.velocity[i],
                self.dvl.std[i],
                self.imu.gyro[self.last_imu],
                self.r_bd,
                self.dvl_arm,
                gate,
            )
        self.counts[STREAMS[kind]]["used" if outcome.accepted else "rejected"] += 1
        self.counts[STREAMS[kind]]["forced"] += int(forced)
        self.rejected_run[kind] = 0 if outcome.accepted else self.rejected_run[kind] + 1
        if forced:
            logger.info("%s: %d readings in a row failed the gate; the next one is used without "
                        "it", STREAMS[kind], self.max_run[kind])  # fmt: skip
        return outcome.accepted, forced

    def event(self, kind: int, i: int, t: float) -> None:
        prior = self.ekf.state.copy() if self.keep_history else None
        prior_cov = self.ekf.covariance.copy() if self.keep_history else None
        accepted, forced = self.measure(kind, i)
        if self.keep_history and (accepted or kind == POSE):
            self.history.add(
                t, prior, prior_cov, self.ekf.take_transition(), self.ekf.state, self.ekf.covariance
            )
        if kind == POSE:
            self.record_frame(i, accepted, forced)

    def record_frame(self, i: int, accepted: bool, forced: bool = False) -> None:
        self.frames.append(i)
        self.accepted.append(accepted)
        self.forced_frames.append(forced)
        self.outputs.append((self.ekf.state.copy(), self.ekf.covariance.copy()))
        self.frame_epochs.append(len(self.history) - 1)

    def run(self, initial: InitialState | None) -> None:
        for kind, i, t in _events(self.imu, self.poses, self.depth, self.dvl, initial):
            self.step(kind, i, t, initial)
        self.check_started()

    def step(self, kind: int, i: int, t: float, initial: InitialState | None = None) -> None:
        """One event, in the order of ``_events`` (the online filter's too)."""
        if kind == IMU:
            if self.ekf is not None:
                self.propagate_to(t)
            self.counts["imu"]["used" if self.ekf is not None else "skipped"] += 1
            self.last_imu = i
        elif kind == INIT:
            if self.last_imu < 0:
                raise ConfigError(f"initial state at {t!r} s: before the first IMU sample")
            self.start_from_state(initial)
        elif self.ekf is None:
            if kind == POSE and self.last_imu >= 0 and initial is None and i >= self.first_pose:
                self.start_from_pose(i)
            else:
                self.counts[STREAMS[kind]]["skipped"] += 1
        else:
            self.propagate_to(t)
            self.event(kind, i, t)

    def check_started(self) -> None:
        if self.ekf is None:
            raise RecordingError("pose.t: no pose at or after the first IMU sample to start from")

    # -- outputs -------------------------------------------------------------------------

    def trajectory(
        self, states: list[NominalState], covs: list[np.ndarray], frames: list[int] | None = None
    ) -> Trajectory:
        """The camera poses of ``states`` (at the pose rows ``frames``; default: all)."""
        frames = self.frames if frames is None else frames
        rotations = np.array([s.rotation for s in states])
        positions = np.array([s.position for s in states])
        centres = positions + rotations @ self.t_bc
        # J = [[I, 0, -R [t]x, 0, 0], [0, 0, R, 0, 0]]: the pose update's own Jacobian.
        jac = np.zeros((len(states), 6, DIM))
        jac[:, 0:3, P] = np.eye(3)
        jac[:, 0:3, TH] = -rotations @ so3.skew(self.t_bc)
        jac[:, 3:6, TH] = rotations
        state_cov = np.array(covs)
        return Trajectory(
            t=self.poses.t[np.array(frames, dtype=int)],
            position=centres,
            quaternion=_quaternion(rotations @ self.r_bc),
            covariance=jac @ state_cov @ np.swapaxes(jac, 1, 2),
            velocity=np.array([s.velocity for s in states]),
            gyro_bias=np.array([s.gyro_bias for s in states]),
            accel_bias=np.array([s.accel_bias for s in states]),
            state_covariance=state_cov,
        )

    def result(self) -> FusionResult:
        if not self.frames:
            raise RecordingError(f"pose.t: no pose at or after the start at {self.t:.6f} s")
        filtered = self.trajectory([s for s, _ in self.outputs], [c for _, c in self.outputs])
        smoothed = None
        if self.keep_history:
            states, covs = rts(self.history)
            smoothed = self.trajectory(
                [states[k] for k in self.frame_epochs], [covs[k] for k in self.frame_epochs]
            )
        counts = {name: StreamCounts(**c) for name, c in self.counts.items()}
        return FusionResult(
            np.array(self.frames, dtype=int),
            np.array(self.accepted),
            filtered,
            smoothed,
            counts,
            np.array(self.forced_frames, dtype=bool),
        )


def _events(
    imu: ImuStream,
    poses: PoseStream,
    depth: DepthStream | None,
    dvl: DvlStream | None,
    initial: InitialState | None,
) -> list[tuple[int, int, float]]:
    """(kind, row, t) of every reading, in processing order."""
    parts = [(IMU, imu.t), (POSE, poses.t)]
    parts += [(DEPTH, depth.t)] if depth is not None else []
    parts += [(DVL, dvl.t)] if dvl is not None else []
    parts += [(INIT, np.array([float(initial.t)]))] if initial is not None else []
    kinds = np.concatenate([np.full(len(t), k) for k, t in parts])
    rows = np.concatenate([np.arange(len(t)) for _, t in parts])
    stamps = np.concatenate([t for _, t in parts])
    order = np.lexsort((kinds, stamps))
    return list(
        zip(kinds[order].tolist(), rows[order].tolist(), stamps[order].tolist(), strict=True)
    )


def _until(stream, t: float):
    """The rows of a stream stamped at or before ``t`` (None where none or no stream)."""
    if stream is None:
        return None
    n = int(np.searchsorted(stream.t, t, side="right"))
    if n == 0:
        return None
    fields = {f: getattr(stream, f) for f in stream.__dataclass_fields__}
    return type(stream)(**{f: (v[:n] if np.ndim(v) and len(v) == len(stream.t) else v)
                           for f, v in fields.items()})  # fmt: skip


def confirmed_start(
    imu: ImuStream,
    poses: PoseStream,
    settings: FusionSettings,
    extrinsics: Extrinsics,
    depth: DepthStream | None = None,
    dvl: DvlStream | None = None,
) -> int:
    """The first pose (row) to start from whose next ``pose.start_check`` poses mostly pass
    the gate when the filter starts there: a gross error in the first pose would start the
    filter wrong and the gate would then reject the good poses after it. 0 where the check
    or the pose gate is off, or no start is confirmed."""
    k = settings.pose.start_check
    if k == 0 or settings.pose.gate_probability is None:
        return 0
    candidates = np.flatnonzero(poses.t >= imu.t[0])
    for i in candidates[: max(len(candidates) - k, 0)].tolist():
        if start_confirmed(i, imu, poses, settings, extrinsics, depth, dvl):
            return i
    return 0


def start_confirmed(
    i: int,
    imu: ImuStream,
    poses: PoseStream,
    settings: FusionSettings,
    extrinsics: Extrinsics,
    depth: DepthStream | None,
    dvl: DvlStream | None,
) -> bool:
    """Whether a filter started at pose ``i`` lets most of the next ``pose.start_check``
    poses through its gate (a trial pass over the streams up to the last of them)."""
    k = settings.pose.start_check
    end = float(poses.t[i + k])
    run = CausalPass(settings, extrinsics, _until(imu, end), _until(poses, end),
                     _until(depth, end), _until(dvl, end), keep_history=False)  # fmt: skip
    run.first_pose = i
    run.run(None)
    if 2 * int(np.sum(run.accepted[1:])) > k:
        return True
    logger.info("the pose at %.3f s is not confirmed by the next %d: not a start", poses.t[i], k)
    return False


def fuse(
    imu: ImuStream,
    poses: PoseStream,
    settings: FusionSettings,
    extrinsics: Extrinsics | None = None,
    *,
    depth: DepthStream | None = None,
    dvl: DvlStream | None = None,
    initial: InitialState | None = None,
    smooth: bool | None = None,
) -> FusionResult:
    """Fuse the streams causally; smooth too if ``smooth`` (default: ``settings.smooth``).
    Without ``initial``, the filter starts at ``confirmed_start``'s pose; the poses before
    it are skipped (counted) and have no fused pose."""
    extrinsics = extrinsics or Extrinsics()
    run = CausalPass(
        settings,
        extrinsics,
        imu,
        poses,
        depth,
        dvl,
        settings.smooth if smooth is None else smooth,
    )
    if initial is None:
        run.first_pose = confirmed_start(imu, poses, settings, extrinsics, depth, dvl)
    run.run(initial)
    result = run.result()
    logger.info(
        "fused %d camera frames; rejected by the gates: %s",
        len(result.frame_index),
        ", ".join(f"{n} {c.rejected}" for n, c in result.counts.items() if n != "imu"),
    )
    return result
