"""The causal filter fed reading by reading, as on the vehicle (``OnlineFusion``).

``uwpose.fusion.fuse`` takes whole streams; this class takes the same readings one at a
time, in the order they arrive, and hands back each camera frame's fused pose as soon as
the filter has everything the batch pass would have used for it. It runs the batch pass's
own event loop (``filter.CausalPass.step``) over the readings so far, so that fed a recording's
readings it gives that pass's poses and covariances, frame for frame.

When a reading can be used:

- Every event waits for the IMU sample after it (the step to a reading's stamp takes the
  IMU interpolated between the samples around it) and for the pose stream to reach its
  stamp: the regressor's poses come late (after inference), and an IMU step past a
  camera frame cannot be taken back. So the filter runs one inference latency behind the
  IMU, and a frame's pose comes out once its own pose and the next IMU sample are in.
- Depth and DVL readings are expected in time with the IMU. One stamped before what the
  filter has already processed comes too late to use: it is counted as skipped, with a
  warning.
- The start check (``pose.start_check``) needs the poses after a candidate start: until
  one is confirmed the readings from the candidate on are held (a few poses' worth), then
  processed. ``finish`` starts at the first pose if no start was confirmed, as ``fuse``
  does.

No smoother here: an RTS pass needs the whole recording (``fuse(smooth=True)``).
"""

from __future__ import annotations

import heapq
import logging
import math
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from uwpose.errors import RecordingError
from uwpose.fusion.filter import (
    DEPTH,
    DVL,
    IMU,
    POSE,
    STREAMS,
    CausalPass,
    FusionResult,
    rotation_matrix,
    start_confirmed,
)
from uwpose.fusion.settings import FusionSettings
from uwpose.fusion.streams import DepthStream, DvlStream, Extrinsics, ImuStream, PoseStream

logger = logging.getLogger(__name__)


class _Rows:
    """Named columns that grow a row at a time (capacity doubling: amortised O(1)), read
    as the arrays of the rows so far: what ``CausalPass`` indexes."""

    def __init__(self, **shapes: tuple[int, ...]) -> None:
        self._data = {name: np.empty((16, *shape)) for name, shape in shapes.items()}
        self.n = 0

    def append(self, **row: object) -> int:
        if self.n == len(self._data["t"]):
            self._data = {k: np.concatenate([v, np.empty_like(v)]) for k, v in self._data.items()}
        for name, value in row.items():
            self._data[name][self.n] = value
        self.n += 1
        return self.n - 1

    def __getattr__(self, name: str) -> np.ndarray:
        data = self.__dict__.get("_data")
        if data is None or name not in data:
            raise AttributeError(name)
        return data[name][: self.n]

    def last(self) -> float:
        return float(self._data["t"][self.n - 1]) if self.n else -np.inf


class _NoStartConfirmed(Exception):
    """At ``finish``: no candidate had ``pose.start_check`` poses after it to confirm it."""


@dataclass(frozen=True)
class FusedFrame:
    """One camera frame's fused pose: T_WC with its 6 x 6 covariance (dp, left eps, W)."""

    row: int  # the pose's row: the how-manieth ``add_pose``, from 0
    t: float
    position: np.ndarray  # (3,) camera centre in W
    quaternion: np.ndarray  # (4,) R_WC, w first, w >= 0
    covariance: np.ndarray  # (6, 6)
    accepted: bool  # its own pose passed the gate
    forced: bool  # used without the gate after a run of rejections


class OnlineFusion:
    """``add_imu``, ``add_depth``, ``add_dvl`` and ``add_pose`` as readings arrive (each
    stream's stamps increasing, in seconds on one clock); each returns the frames fused
    by it. ``finish`` uses what is still held and returns the last frames; ``result``
    gives the whole pass as ``fuse`` does (without smoothing)."""

    def __init__(self, settings: FusionSettings, extrinsics: Extrinsics | None = None) -> None:
        self.settings = settings
        self.extrinsics = extrinsics or Extrinsics()
        self.imu = _Rows(t=(), gyro=(3,), accel=(3,))
        self.depth = _Rows(t=(), z=(), std=())
        self.dvl = _Rows(t=(), velocity=(3,), std=(3,))
        self.poses = _Rows(t=(), position=(3,), quaternion=(4,), covariance=(6, 6), rotation=(3, 3))
        self.run = CausalPass(settings, self.extrinsics, self.imu, self.poses, self.depth,
                              self.dvl, keep_history=False)  # fmt: skip
        self.run.pose_rotations = _Column(self.poses, "rotation")
        self.pending: list[tuple[float, int, int]] = []  # (t, kind, row): a heap
        self.processed_t = -np.inf  # the stamp of the last event the filter took
        self.checking = settings.pose.start_check > 0 and settings.pose.gate_probability is not None
        self.candidate: int | None = None  # the pose row the start check is on
        self.emitted = 0
        self.finished = False

    # -- readings ------------------------------------------------------------------------

    def add_imu(self, t: float, gyro: np.ndarray, accel: np.ndarray) -> list[FusedFrame]:
        values = _finite(t, gyro, accel)  # the common case, fast (the IMU's 200 Hz)
        if values is None:
            with _reading_of(IMU, self.imu, t):  # says what is wrong, and raises
                ImuStream(np.array([t]), _row(gyro, 3), _row(accel, 3))
        t, gyro, accel = values
        row = self._append(IMU, self.imu, t=t, gyro=gyro, accel=accel)
        return self._pushed(t, IMU, row)

    def add_depth(self, t: float, z: float, std: float | None = None) -> list[FusedFrame]:
        std = self.settings.depth.std if std is None else std
        with _reading_of(DEPTH, self.depth, t):
            checked = DepthStream(np.array([t]), [z], std)
        return self._reading(DEPTH, self.depth, t=checked.t[0], z=checked.z[0],
                             std=checked.std[0])  # fmt: skip

    def add_dvl(
        self, t: float, velocity: np.ndarray, std: np.ndarray | float | None = None
    ) -> list[FusedFrame]:
        std = self.settings.dvl.std if std is None else std
        with _reading_of(DVL, self.dvl, t):
            checked = DvlStream(np.array([t]), _row(velocity, 3), std)
        return self._reading(DVL, self.dvl, t=checked.t[0], velocity=checked.velocity[0],
                             std=checked.std[0])  # fmt: skip

    def add_pose(
        self,
        t: float,
        position: np.ndarray,
        quaternion: np.ndarray,
        covariance: np.ndarray | None = None,
    ) -> list[FusedFrame]:
        with _reading_of(POSE, self.poses, t):
            cov = None if covariance is None else np.asarray(covariance, dtype=float)[None]
            checked = PoseStream(np.array([t]), _row(position, 3), _row(quaternion, 4), cov)
        row = self._append(
            POSE,
            self.poses,
            t=checked.t[0],
            position=checked.position[0],
            quaternion=checked.quaternion[0],
            covariance=self.run.default_pose_cov if cov is None else checked.covariance[0],
            rotation=rotation_matrix(checked.quaternion[0]),
        )
        return self._pushed(t, POSE, row)

    def finish(self) -> list[FusedFrame]:
        """Use every reading still held (the last IMU sample held past its stamp)."""
        self.finished = True
        try:
            self._drain()
        except _NoStartConfirmed:  # fuse then starts at the first pose: the pass again
            self._replay_from_the_first_pose()
        self.run.check_started()
        return self._new_frames()

    def result(self) -> FusionResult:
        return self.run.result()

    # -- the event loop ------------------------------------------------------------------

    def _append(self, kind: int, rows: _Rows, **row: object) -> int:
        if self.finished:
            raise RecordingError(f"{STREAMS[kind]}: a reading after finish()")
        if row["t"] <= rows.last():
            raise RecordingError(
                f"{STREAMS[kind]}.t: stamps must increase strictly; row {rows.n} "
                f"({float(row['t']):.6f} s) follows {rows.last():.6f} s"
            )
        return rows.append(**row)

    def _reading(self, kind: int, rows: _Rows, **row: object) -> list[FusedFrame]:
        index = self._append(kind, rows, **row)
        if row["t"] < self.processed_t:  # the filter is past it: fuse would have used it
            self.run.counts[STREAMS[kind]]["skipped"] += 1
            logger.warning("%s reading at %.6f s came after the filter reached %.6f s: skipped",
                           STREAMS[kind], row["t"], self.processed_t)  # fmt: skip
            return []
        return self._pushed(float(row["t"]), kind, index)

    def _pushed(self, t: float, kind: int, row: int) -> list[FusedFrame]:
        heapq.heappush(self.pending, (float(t), kind, row))
        self._drain()
        return self._new_frames()

    def _ready(self, t: float) -> bool:
        """Whether the readings that sort before an event at ``t`` are all in."""
        return self.finished or (t <= self.imu.last() and t <= self.poses.last())

    def _drain(self) -> None:
        while self.pending and self._ready(self.pending[0][0]):
            t, kind, row = self.pending[0]
            if self.checking and not self._start_decided(t, kind, row):
                return
            heapq.heappop(self.pending)
            self.run.step(kind, row, t)
            self.processed_t = t

    def _start_decided(self, t: float, kind: int, row: int) -> bool:
        """The start check (``filter.confirmed_start``, candidate by candidate): events
        before the candidate pose go on; from it on they wait for its verdict."""
        if self.imu.n == 0:
            return True  # nothing is a candidate before the first IMU sample
        if self.candidate is None:
            later = np.flatnonzero(self.poses.t >= self.imu.t[0])
            if not len(later):
                return True
            self.candidate = int(later[0])
        k = self.settings.pose.start_check
        while True:
            if t < self.poses.t[self.candidate]:
                return True
            end = self.candidate + k
            if end >= self.poses.n and self.finished:
                raise _NoStartConfirmed
            if end >= self.poses.n or (not self.finished and self.imu.last() < self.poses.t[end]):
                return False  # its verdict needs poses and IMU samples not yet here
            if start_confirmed(self.candidate, *self._snapshot()):
                self.checking = False
                return True
            self.candidate += 1
            self.run.first_pose = self.candidate  # the poses before it are skipped

    def _replay_from_the_first_pose(self) -> None:
        """No start was confirmed (``filter.confirmed_start`` gives 0): the batch pass
        over everything held, from the first pose on. Nothing was fused before."""
        imu, poses, settings, extrinsics, depth, dvl = self._snapshot()
        self.run = CausalPass(settings, extrinsics, imu, poses, depth, dvl, keep_history=False)
        self.run.run(None)
        self.pending, self.checking = [], False

    def _snapshot(self) -> tuple:
        """The readings so far as the batch pass's streams. Views, not copies: rows are
        only ever appended (a growing buffer is replaced, never written below ``n``)."""
        imu, poses, depth, dvl = self.imu, self.poses, self.depth, self.dvl
        return (
            ImuStream(imu.t, imu.gyro, imu.accel),
            PoseStream(poses.t, poses.position, poses.quaternion, poses.covariance),
            self.settings,
            self.extrinsics,
            DepthStream(depth.t, depth.z, depth.std) if depth.n else None,
            DvlStream(dvl.t, dvl.velocity, dvl.std) if dvl.n else None,
        )

    def _new_frames(self) -> list[FusedFrame]:
        run, start = self.run, self.emitted
        if len(run.frames) == start:
            return []
        outputs = run.outputs[start:]
        rows = run.frames[start:]
        traj = run.trajectory([s for s, _ in outputs], [c for _, c in outputs], rows)
        self.emitted = len(run.frames)
        return [
            FusedFrame(row, float(traj.t[j]), traj.position[j], traj.quaternion[j],
                       traj.covariance[j], run.accepted[start + j], run.forced_frames[start + j])
            for j, row in enumerate(rows)
        ]  # fmt: skip


def _finite(t: float, *vectors: object) -> tuple | None:
    """``(t, *vectors)`` as a float and 3-vectors of finite floats, or None where a value
    is not (the stream's own check then names it)."""
    try:
        arrays = [np.asarray(v, dtype=np.float64) for v in vectors]
        t = float(t)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(t) or any(a.shape != (3,) or not np.isfinite(a).all() for a in arrays):
        return None
    return (t, *arrays)


def _row(value: object, width: int) -> np.ndarray:
    """One reading's vector as a 1-row array (a wrong length stays wrong, for the check)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return value  # the stream's check says what it expected
    return array[None] if array.shape == (width,) else array


@contextmanager
def _reading_of(kind: int, rows: _Rows, t: float):
    """The stream checks' errors (written for whole streams: "row 0") said of this
    reading: which one of its stream it is and its stamp."""
    try:
        yield
    except RecordingError as exc:
        raise RecordingError(f"{STREAMS[kind]} reading {rows.n} at {float(t):.6f} s: "
                             f"{str(exc).replace('row 0', 'this reading')}") from None  # fmt: skip


class _Column:
    """``rows.<name>[i]`` of the rows so far, indexable as the batch pass's arrays are."""

    def __init__(self, rows: _Rows, name: str) -> None:
        self.rows, self.name = rows, name

    def __getitem__(self, i: int) -> np.ndarray:
        return getattr(self.rows, self.name)[i]
