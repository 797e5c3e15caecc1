"""Updates per second of the fusion filter (uwpose.fusion) on one core.

    nice -n 19 .venv/bin/python benchmarks/bench_fuse.py [--seconds 60] [--rounds 5]

Times, each the median over ``--rounds`` rounds run in turns (a shared machine's load
hits all alike):

- IMU propagations (``ErrorStateEkf.propagate``) and each measurement update (pose,
  depth, DVL), counted separately, per second;
- the whole causal pass (``fuse``) over a mixed stream (IMU 200 Hz, depth 20 Hz, DVL
  10 Hz, poses 10 Hz) of ``--seconds`` of a circling vehicle, in events per second, and
  the same pass with the RTS smoother (the history it keeps and its backward pass),
  and fed reading by reading in arrival order to ``OnlineFusion`` (the vehicle's path:
  per-reading checks, the event heap), poses arriving 40 ms late;
- the references measured in the same run: a bare numpy loop of the propagation's
  covariance product ``P = F @ P @ F.T + Q`` (15 x 15) of the same count, and the
  rotation exp by scipy's ``Rotation.from_rotvec(...).as_matrix()`` against
  ``uwpose.fusion.so3.exp`` (why the loop does not use scipy Rotation objects).

The process is pinned to one core and BLAS to one thread. The target is >= 1,000
updates per second.
"""

from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from uwpose.fusion import (  # noqa: E402
    DepthStream,
    DvlStream,
    ErrorStateEkf,
    Extrinsics,
    ImuStream,
    Noise,
    NominalState,
    OnlineFusion,
    PoseStream,
    fuse,
    load,
    so3,
)
from uwpose.machine import describe  # noqa: E402


def pin_one_core() -> str:
    if hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return f"core {core}"
    return "not pinned (no sched_setaffinity)"


def circling(seconds: float) -> tuple[ImuStream, PoseStream, DepthStream, DvlStream]:
    """A vehicle circling at 0.3 m/s (radius 2 m), exact readings plus small noise."""
    rng = np.random.default_rng(0)
    rate, radius = 0.15, 2.0

    def state(t: np.ndarray):
        yaw = rate * t + math.pi / 2
        p = np.stack([radius * np.cos(rate * t), radius * np.sin(rate * t), 1 + 0 * t], -1)
        v = np.stack(
            [-radius * rate * np.sin(rate * t), radius * rate * np.cos(rate * t), 0 * t], -1
        )
        return p, v, Rotation.from_euler("z", yaw[:, None]).as_matrix()

    t = np.arange(0.0, seconds, 1 / 200)
    p, v, r = state(t)
    a = -(rate**2) * np.concatenate([p[:, :2], 0 * p[:, 2:]], 1)
    force = np.einsum("nji,nj->ni", r, a - np.array([0, 0, -9.81]))
    gyro = np.tile([0.0, 0.0, rate], (len(t), 1))
    imu = ImuStream(
        t,
        gyro + 1e-3 * rng.standard_normal(gyro.shape),
        force + 1e-2 * rng.standard_normal(force.shape),
    )
    tc = np.arange(0.0031, seconds, 0.1)
    p, _, r = state(tc)
    quat = Rotation.from_matrix(r).as_quat(scalar_first=True)
    poses = PoseStream(
        tc,
        p + 0.03 * rng.standard_normal(p.shape),
        quat,
        np.diag([0.03**2] * 3 + [math.radians(1) ** 2] * 3),
    )
    td = np.arange(0.0017, seconds, 0.05)
    depth = DepthStream(td, state(td)[0][:, 2] + 0.01 * rng.standard_normal(len(td)), 0.01)
    tv = np.arange(0.0043, seconds, 0.1)
    _, v, r = state(tv)
    body = np.einsum("nji,nj->ni", r, v)
    dvl = DvlStream(tv, body + 0.01 * rng.standard_normal(body.shape), 0.01)
    return imu, poses, depth, dvl


def fresh_filter(settings) -> ErrorStateEkf:
    noise = Noise(
        settings.imu.gyro_noise_density,
        settings.imu.accel_noise_density,
        settings.imu.gyro_random_walk,
        settings.imu.accel_random_walk,
        settings.gravity_vector,
    )
    state = NominalState(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3))
    return ErrorStateEkf(state, np.eye(15) * 1e-2, noise)


def loops(settings, n: int) -> dict[str, Callable[[], None]]:
    """Each path runs ``n`` calls."""
    gyro, accel = np.array([0.0, 0.0, 0.1]), np.array([0.01, 0.0, 9.81])
    r_cam = np.eye(3)
    arm = np.array([0.2, 0.0, 0.05])
    pose_cov = np.diag([1e-3] * 3 + [3e-4] * 3)
    rng = np.random.default_rng(1)
    f = np.eye(15) + 1e-3 * rng.standard_normal((15, 15))
    q = np.eye(15) * 1e-6
    phis = 1e-3 * rng.standard_normal((n, 3))

    def propagate() -> None:
        ekf = fresh_filter(settings)
        for _ in range(n):
            ekf.propagate(0.005, gyro, accel)

    def update(kind: str) -> Callable[[], None]:
        def go() -> None:
            ekf = fresh_filter(settings)
            for _ in range(n):
                if kind == "pose":
                    ekf.update_pose(
                        ekf.state.position, ekf.state.rotation, pose_cov, arm, r_cam, None
                    )
                elif kind == "depth":
                    ekf.update_depth(0.0, 0.01, arm, None)
                else:
                    ekf.update_dvl(np.zeros(3), np.full(3, 0.01), gyro, r_cam, arm, None)
                ekf.covariance += np.eye(15) * 1e-4  # keep the problem from collapsing

        return go

    def bare() -> None:
        p = np.eye(15)
        for _ in range(n):
            p = f @ p @ f.T + q

    def exp_scipy() -> None:
        for phi in phis:
            Rotation.from_rotvec(phi).as_matrix()

    def exp_so3() -> None:
        for phi in phis:
            so3.exp(phi)

    return {
        "propagate": propagate,
        "update pose": update("pose"),
        "update depth": update("depth"),
        "update dvl": update("dvl"),
        "bare numpy F P F^T + Q": bare,
        "scipy Rotation exp": exp_scipy,
        "so3.exp": exp_so3,
    }


POSE_LATENCY = 0.04  # s: the regressor's poses arrive this late (inference)


def arrivals(imu, poses, depth, dvl) -> list[tuple[float, str, tuple]]:
    """Every reading as (arrival time, stream, arguments of OnlineFusion.add_<stream>)."""
    out = [(t, "imu", (t, g, a)) for t, g, a in zip(imu.t, imu.gyro, imu.accel, strict=True)]
    out += [(t, "depth", (t, z, s)) for t, z, s in zip(depth.t, depth.z, depth.std, strict=True)]
    out += [(t, "dvl", (t, v, s)) for t, v, s in zip(dvl.t, dvl.velocity, dvl.std, strict=True)]
    cov = [None] * len(poses.t) if poses.covariance is None else poses.covariance
    rows = zip(poses.t, poses.position, poses.quaternion, cov, strict=True)
    out += [(t + POSE_LATENCY, "pose", (t, p, q, c)) for t, p, q, c in rows]
    return sorted(out, key=lambda r: (r[0], r[1]))


def online(settings, readings) -> None:
    fusion = OnlineFusion(settings, Extrinsics())
    add = {name: getattr(fusion, f"add_{name}") for name in ("imu", "depth", "dvl", "pose")}
    for _, stream, args in readings:
        add[stream](*args)
    fusion.finish()


def timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the mixed stream")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("-n", type=int, default=5000, help="calls per loop and round")
    args = parser.parse_args()
    where = pin_one_core()
    settings = load()
    paths = loops(settings, args.n)
    imu, poses, depth, dvl = circling(args.seconds)
    names = [*paths, "fuse", "fuse + smoother", "online"]
    times: dict[str, list[float]] = {name: [] for name in names}
    readings = arrivals(imu, poses, depth, dvl)
    for _ in range(args.rounds):
        for name, fn in paths.items():
            times[name].append(timed(fn))
        result = None

        def whole() -> None:
            nonlocal result
            result = fuse(imu, poses, settings, Extrinsics(), depth=depth, dvl=dvl, smooth=False)

        times["fuse"].append(timed(whole))
        times["fuse + smoother"].append(
            timed(
                lambda: fuse(imu, poses, settings, Extrinsics(), depth=depth, dvl=dvl, smooth=True)
            )
        )
        times["online"].append(timed(lambda: online(settings, readings)))
    print(f"{describe()} ({where}, BLAS threads {os.environ['OPENBLAS_NUM_THREADS']})")
    print(f"median of {args.rounds} rounds; n = {args.n} calls per loop")
    print(f"{'path':28s} {'per second':>12s} {'us per call':>12s}")
    for name in paths:
        t = statistics.median(times[name])
        print(f"{name:28s} {args.n / t:12,.0f} {1e6 * t / args.n:12.1f}")
    updates = sum(c.used + c.rejected for k, c in result.counts.items() if k != "imu")
    events = len(imu.t) + updates
    t = statistics.median(times["fuse"])
    print(
        f"fuse over {args.seconds:.0f} s: {len(imu.t)} propagations + {updates} updates "
        f"in {t:.2f} s = {events / t:,.0f} events/s ({args.seconds / t:.0f}x real time)"
    )
    t = statistics.median(times["fuse + smoother"])
    print(
        f"the same with the RTS smoother (history kept, backward pass): {events / t:,.0f} events/s"
    )
    t = statistics.median(times["online"])
    print(f"the same fed reading by reading to OnlineFusion: {events / t:,.0f} events/s")


if __name__ == "__main__":
    main()
