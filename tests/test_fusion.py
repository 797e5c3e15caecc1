"""uwpose.fusion against an analytic truth (tests/fusion_truth.py): exact sensors, noise
consistency (NEES), a batch least-squares reference, fused against raw poses, gating,
a DVL dropout, and the checks on inputs and settings.

Figures in the comments were measured on the development machine (docs/fusion.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sparse
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from fusion_truth import EXTRINSICS, GRAVITY, R_BC, Helix, Noise, Recording, record
from uwpose.errors import ConfigError, InputError, RecordingError
from uwpose.fusion import (
    DepthStream,
    DvlStream,
    Extrinsics,
    FusionResult,
    FusionSettings,
    ImuStream,
    InitialState,
    PoseStream,
    Trajectory,
    fuse,
    gate_threshold,
    load,
    so3,
)
from uwpose.geometry import orientation_error_deg, position_error

HELIX = Helix()


def settings(*overrides: str) -> FusionSettings:
    return load(list(overrides))


def run(rec: Recording, cfg: FusionSettings | None = None, **kwargs) -> FusionResult:
    return fuse(
        rec.imu, rec.poses, cfg or settings(), EXTRINSICS, depth=rec.depth, dvl=rec.dvl, **kwargs
    )


def errors(traj: Trajectory, helix: Helix = HELIX) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and orientation (deg) errors of fused camera poses against the truth."""
    centres, r_wc = helix.camera(traj.t)
    q_true = Rotation.from_matrix(r_wc).as_quat(scalar_first=True)
    return position_error(centres, traj.position), orientation_error_deg(q_true, traj.quaternion)


def raw_errors(rec: Recording, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centres, r_wc = HELIX.camera(rec.poses.t[rows])
    q_true = Rotation.from_matrix(r_wc).as_quat(scalar_first=True)
    return (
        position_error(centres, rec.poses.position[rows]),
        orientation_error_deg(q_true, rec.poses.quaternion[rows]),
    )


def true_start(helix: Helix, t: float, covariance: np.ndarray | None = None) -> InitialState:
    r = helix.rotation(np.array([t]))[0]
    return InitialState(
        t,
        helix.position(np.array([t]))[0],
        Rotation.from_matrix(r).as_quat(scalar_first=True),
        helix.velocity(np.array([t]))[0],
        covariance=covariance,
    )


# -- the truth and the rotation maps ---------------------------------------------------------


def test_the_truth_is_self_consistent() -> None:
    """Closed-form velocity, acceleration and body rate agree with finite differences."""
    t, h = np.linspace(0.5, 20.0, 40), 1e-5
    assert np.allclose(
        (HELIX.position(t + h) - HELIX.position(t - h)) / (2 * h), HELIX.velocity(t), atol=1e-8
    )
    assert np.allclose(
        (HELIX.velocity(t + h) - HELIX.velocity(t - h)) / (2 * h), HELIX.acceleration(t), atol=1e-8
    )
    r0, r1 = HELIX.rotation(t - h), HELIX.rotation(t + h)
    rates = Rotation.from_matrix(np.swapaxes(r0, 1, 2) @ r1).as_rotvec() / (2 * h)
    assert np.allclose(rates, HELIX.angular_rate(t), atol=1e-8)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-3, 0.5, 2.0, math.pi - 1e-6, math.pi])
def test_so3_maps_agree_with_scipy(angle: float) -> None:
    rng = np.random.default_rng(7)
    for axis in rng.standard_normal((20, 3)):
        phi = axis / np.linalg.norm(axis) * angle
        matrix = Rotation.from_rotvec(phi).as_matrix()
        assert np.allclose(so3.exp(phi), matrix, atol=1e-14)
        back = so3.log(matrix)
        # At pi, phi and -phi are the same rotation.
        assert np.allclose(Rotation.from_rotvec(back).as_matrix(), matrix, atol=1e-9)
        assert abs(np.linalg.norm(back) - angle) < 1e-9
        assert np.allclose(so3.skew(phi) @ axis, np.cross(phi, axis))


# -- exact sensors -------------------------------------------------------------------------


def test_exact_sensors_on_a_constant_rate_track_give_the_truth_to_rounding() -> None:
    """Constant yaw rate and climb: the midpoint rule is exact over every step, so the
    filter must reproduce the truth to rounding, through every update."""
    spin = Helix(radius=0.0, climb=0.1, roll=(0.0, 0.0, 0.0), pitch=(0.0, 0.0, 0.0))
    rec = record(spin, 20.0)
    result = run(rec, initial=true_start(spin, 0.0))
    position, _ = errors(result.filtered, spin)
    _, r_wc = spin.camera(result.filtered.t)
    estimate = Rotation.from_quat(result.filtered.quaternion, scalar_first=True)
    # The angle from the rotation vector: acos in orientation_error_deg resolves 1e-6 deg.
    angle = (Rotation.from_matrix(r_wc).inv() * estimate).magnitude()
    assert position.max() < 1e-12 and angle.max() < 1e-12
    velocity = spin.velocity(result.filtered.t)
    assert np.abs(result.filtered.velocity - velocity).max() < 1e-12
    assert np.abs(result.filtered.gyro_bias).max() < 1e-10
    assert result.counts["pose"].used == len(rec.poses.t) and result.accepted.all()


def test_exact_sensors_on_the_helix_stay_within_the_integration_error() -> None:
    """On the helix the midpoint rule is not exact: errors stay below 0.2 mm and 0.002
    deg at 200 Hz (0.06 mm and 0.0004 deg median measured) and fall with the IMU step,
    to at most 0.6 of them at 400 Hz (0.42 and 0.41 measured)."""
    medians = []
    for rate in (200.0, 400.0):
        result = run(record(HELIX, 20.0, imu_rate=rate), initial=true_start(HELIX, 0.0))
        position, orientation = errors(result.filtered)
        assert position.max() < 2e-4 and orientation.max() < 0.002
        medians.append((np.median(position), np.median(orientation)))
    ratio = np.array(medians[1]) / np.array(medians[0])
    assert np.all(ratio < 0.6), ratio


# -- consistency -------------------------------------------------------------------------


def pose_nees(traj: Trajectory, helix: Helix = HELIX) -> np.ndarray:
    """Per frame e^T C^-1 e of the 6-dof camera pose error (dp, left eps in W)."""
    centres, r_wc = helix.camera(traj.t)
    estimate = Rotation.from_quat(traj.quaternion, scalar_first=True)
    eps = (Rotation.from_matrix(r_wc) * estimate.inv()).as_rotvec()  # R_true = Exp(eps) R_est
    e = np.concatenate([centres - traj.position, eps], axis=1)
    return np.einsum("ni,ni->n", e, np.linalg.solve(traj.covariance, e[..., None])[..., 0])


@pytest.mark.parametrize("imu_rate", [200.0, 100.0])
def test_noisy_runs_are_consistent_nees_within_chi_square_bounds(imu_rate: float) -> None:
    """Monte Carlo: the average pose NEES over the runs at each frame lies inside its
    two-sided 99 % chi-square interval at (nearly) every frame, and its mean over the
    track is near 6, the pose's dimension; for the filter (5.8 measured at 200 Hz, 6.3
    at 100 Hz) and for the smoother (6.3, 7.1: the integration error, unmodelled,
    weighs more against its smaller covariance)."""
    runs, duration, dof = 8, 15.0, 6
    cfg = settings()
    nees: dict[str, list[np.ndarray]] = {"filtered": [], "smoothed": []}
    for seed in range(runs):
        noise = Noise(
            seed=100 + seed,
            gyro_bias=cfg.initial.gyro_bias_std,
            accel_bias=cfg.initial.accel_bias_std,
        )
        result = run(record(HELIX, duration, noise, imu_rate=imu_rate), cfg, smooth=True)
        nees["filtered"].append(pose_nees(result.filtered))
        nees["smoothed"].append(pose_nees(result.smoothed))
    low, high = chi2.ppf([0.005, 0.995], runs * dof) / runs
    for name, values in nees.items():
        average = np.mean(values, axis=0)
        inside = np.mean((average > low) & (average < high))
        print(
            f"{name}: ANEES mean {average.mean():.2f}, inside {inside:.3f}, "
            f"bounds {low:.2f} {high:.2f}"
        )
        assert inside >= 0.95, (name, inside, average.mean())
        assert 0.8 * dof < average.mean() < 1.2 * dof, name


# -- reference: batch least squares --------------------------------------------------------


class Batch:
    """The MAP estimate of every state the filter passes through, by Gauss-Newton on the
    whitened residuals (prior, one process residual per step, every reading), written
    independently of the filter with scipy's Rotation, vectorised over the states."""

    def __init__(self, rec: Recording, cfg: FusionSettings, start: InitialState) -> None:
        kinds = [(0, start.t, 1)] + [(i, t, 0) for i, t in enumerate(rec.imu.t) if t > start.t]
        kinds += [(i, t, 2) for i, t in enumerate(rec.depth.t)]
        kinds += [(i, t, 3) for i, t in enumerate(rec.dvl.t)]
        kinds += [(i, t, 4) for i, t in enumerate(rec.poses.t)]
        kinds.sort(key=lambda e: (e[1], e[2]))  # the filter's order: by stamp, then kind
        self.rows = np.array([e[0] for e in kinds])
        self.kind = np.array([e[2] for e in kinds])
        self.t = np.array([e[1] for e in kinds])
        self.n = n = len(kinds)
        self.held = np.searchsorted(rec.imu.t, self.t, side="right") - 1  # last sample at or before
        self.dt = np.diff(self.t)
        self.rec, self.cfg = rec, cfg
        self.r_bd = Rotation.from_quat(EXTRINSICS.dvl_quaternion, scalar_first=True).as_matrix()
        # Whitening: L^-1 of each step's Q (the docs' formula) and of the prior.
        sa, sg = cfg.imu.accel_noise_density**2, cfg.imu.gyro_noise_density**2
        q = np.zeros((n - 1, 15, 15))
        for i in range(3):
            q[:, i, i] = sa * self.dt**3 / 3
            q[:, i, i + 3] = q[:, i + 3, i] = sa * self.dt**2 / 2
            q[:, i + 3, i + 3] = sa * self.dt
            q[:, i + 6, i + 6] = sg * self.dt
            q[:, i + 9, i + 9] = cfg.imu.gyro_random_walk**2 * self.dt
            q[:, i + 12, i + 12] = cfg.imu.accel_random_walk**2 * self.dt
        self.w_process = np.linalg.inv(np.linalg.cholesky(q))
        self.w_prior = np.linalg.inv(np.linalg.cholesky(start.covariance))
        self.w_pose = np.linalg.inv(np.linalg.cholesky(rec.poses.covariance))
        rotation = Rotation.from_quat(start.quaternion, scalar_first=True).as_matrix()
        self.start = (start.position, start.velocity, rotation, start.gyro_bias, start.accel_bias)
        # Linearisation points: dead reckoning from the start.
        ref = [tuple(np.array(a, dtype=float)[None] for a in self.start)]
        for j in range(n - 1):
            ref.append(self.propagate(ref[-1], np.array([j])))
        self.ref = tuple(np.concatenate([r[k] for r in ref]) for k in range(5))

    def imu_at(self, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The IMU at the middle of each step, interpolated between the samples around it."""
        imu, k = self.rec.imu, self.held[steps]
        mid = 0.5 * (self.t[steps] + self.t[steps + 1])
        gyro = np.stack([np.interp(mid, imu.t, imu.gyro[:, i]) for i in range(3)], 1)
        accel = np.stack([np.interp(mid, imu.t, imu.accel[:, i]) for i in range(3)], 1)
        after = k + 1 >= len(imu.t)  # held after the last sample
        gyro[after], accel[after] = imu.gyro[k[after]], imu.accel[k[after]]
        return gyro, accel

    def propagate(self, x: tuple, steps: np.ndarray) -> tuple:
        """The midpoint rule: the force rotated by the attitude at mid-step."""
        p, v, r, bg, ba = x
        dt = self.dt[steps][:, None]
        gyro, accel = self.imu_at(steps)
        half = Rotation.from_rotvec(0.5 * (gyro - bg) * dt).as_matrix()
        r_mid = r @ half
        a = np.einsum("nij,nj->ni", r_mid, accel - ba) + GRAVITY
        return p + v * dt + 0.5 * a * dt**2, v + a * dt, r_mid @ half, bg, ba

    def states(self, xi: np.ndarray) -> tuple:
        xi = xi.reshape(self.n, 15)
        p, v, r, bg, ba = self.ref
        turn = Rotation.from_rotvec(xi[:, 6:9]).as_matrix()
        return p + xi[:, :3], v + xi[:, 3:6], r @ turn, bg + xi[:, 9:12], ba + xi[:, 12:]

    @staticmethod
    def minus(a: tuple, b: tuple) -> np.ndarray:
        angle = Rotation.from_matrix(np.swapaxes(b[2], 1, 2) @ a[2]).as_rotvec()
        return np.concatenate([a[0] - b[0], a[1] - b[1], angle, a[3] - b[3], a[4] - b[4]], axis=1)

    def residual(self, xi: np.ndarray) -> np.ndarray:
        x = self.states(xi)
        rec, ext = self.rec, EXTRINSICS
        first = tuple(a[:1] for a in x)
        prior = self.w_prior @ self.minus(first, tuple(np.asarray(a)[None] for a in self.start))[0]
        steps = np.arange(self.n - 1)
        predicted = self.propagate(tuple(a[:-1] for a in x), steps)
        later = tuple(a[1:] for a in x)
        process = np.einsum("nij,nj->ni", self.w_process, self.minus(later, predicted))
        p, v, r, bg, _ = x
        out = [prior, process.ravel()]
        j = np.flatnonzero(self.kind == 4)
        i = self.rows[j]
        centre = p[j] + r[j] @ ext.camera_position
        r_meas = Rotation.from_quat(rec.poses.quaternion[i], scalar_first=True)
        eps = (r_meas * Rotation.from_matrix(r[j] @ R_BC).inv()).as_rotvec()
        pose = np.concatenate([rec.poses.position[i] - centre, eps], axis=1)
        out.append(np.einsum("nij,nj->ni", self.w_pose[i], pose).ravel())
        j = np.flatnonzero(self.kind == 2)
        i = self.rows[j]
        z = p[j, 2] + (r[j] @ ext.depth_lever_arm)[:, 2]
        out.append((rec.depth.z[i] - z) / rec.depth.std[i])
        j = np.flatnonzero(self.kind == 3)
        i = self.rows[j]
        omega = rec.imu.gyro[self.held[j]] - bg[j]
        body = np.einsum("nji,nj->ni", r[j], v[j]) + np.cross(omega, ext.dvl_lever_arm)
        out.append(((rec.dvl.velocity[i] - body @ self.r_bd) / rec.dvl.std[i]).ravel())
        return np.concatenate(out)

    def row_nodes(self) -> np.ndarray:
        """(rows, 2): the states each residual row depends on (-1: none)."""
        nodes = [np.tile([0, -1], (15, 1))]
        step = np.arange(self.n - 1)
        nodes.append(np.repeat(np.stack([step, step + 1], 1), 15, axis=0))
        for kind, size in ((4, 6), (2, 1), (3, 3)):
            j = np.flatnonzero(self.kind == kind)
            nodes.append(np.repeat(np.stack([j, np.full_like(j, -1)], 1), size, axis=0))
        return np.concatenate(nodes)

    def jacobian(self, xi: np.ndarray, nodes: np.ndarray, h: float = 1e-6) -> sparse.csc_matrix:
        """Central differences, 45 column groups: states 3 apart share no residual row."""
        rows, cols, values = [], [], []
        for group in range(3):
            owner = np.where(
                nodes[:, 0] % 3 == group,
                nodes[:, 0],
                np.where((nodes[:, 1] >= 0) & (nodes[:, 1] % 3 == group), nodes[:, 1], -1),
            )
            hit = np.flatnonzero(owner >= 0)
            for comp in range(15):
                step = np.zeros((self.n, 15))
                step[group::3, comp] = h
                d = (self.residual(xi + step.ravel()) - self.residual(xi - step.ravel())) / (2 * h)
                rows.append(hit)
                cols.append(15 * owner[hit] + comp)
                values.append(d[hit])
        shape = (len(nodes), 15 * self.n)
        return sparse.csc_matrix(
            (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))), shape=shape
        )

    def solve(self) -> tuple:
        xi, nodes = np.zeros(15 * self.n), self.row_nodes()
        for _ in range(10):
            r, jac = self.residual(xi), self.jacobian(xi, nodes)
            step = spsolve((jac.T @ jac).tocsc(), -(jac.T @ r))
            xi = xi + step
            if np.abs(step).max() < 1e-10:
                return self.states(xi)
        raise AssertionError("Gauss-Newton did not converge")


def smoother_against_batch(scale: float) -> float:
    """The largest difference between the smoothed and the batch estimates at the camera
    frames (camera centre, orientation, velocity, biases), in smoothed standard deviations."""
    noise = Noise(
        seed=3,
        gyro=1e-3 * scale,
        accel=1e-2 * scale,
        depth=0.01 * scale,
        dvl=0.01 * scale,
        pose_position=0.03 * scale,
        pose_orientation_deg=1.0 * scale,
    )
    rec = record(HELIX, 1.0, noise, imu_rate=50.0)
    cfg = settings(
        "pose.gate_probability=null",
        "depth.gate_probability=null",
        "dvl.gate_probability=null",
        f"imu.gyro_noise_density={1e-3 * scale}",
        f"imu.accel_noise_density={1e-2 * scale}",
    )
    spread = np.repeat(np.array([0.02, 0.05, 0.01, 0.002, 0.02]) * scale, 3)
    x0 = np.random.default_rng(5).standard_normal(15) * spread  # the prior's error
    truth = true_start(HELIX, 0.0)
    r0 = Rotation.from_quat(truth.quaternion, scalar_first=True) * Rotation.from_rotvec(x0[6:9])
    start = InitialState(
        0.0,
        truth.position + x0[:3],
        r0.as_quat(scalar_first=True),
        truth.velocity + x0[3:6],
        x0[9:12],
        x0[12:],
        np.diag(spread**2),
    )
    result = run(rec, cfg, initial=start, smooth=True)
    batch = Batch(rec, cfg, start)
    p, v, r, bg, ba = batch.solve()
    cams = np.flatnonzero(batch.kind == 4)
    assert np.array_equal(batch.rows[cams], result.frame_index)
    sm = result.smoothed
    sd = np.sqrt(np.diagonal(sm.state_covariance, axis1=1, axis2=2))
    sd_cam = np.sqrt(np.diagonal(sm.covariance, axis1=1, axis2=2))
    centre = p[cams] + r[cams] @ EXTRINSICS.camera_position
    angle = (
        Rotation.from_quat(sm.quaternion, scalar_first=True)
        * Rotation.from_matrix(r[cams] @ R_BC).inv()
    ).as_rotvec()
    gaps = [
        (sm.position - centre) / sd_cam[:, :3],
        angle / sd_cam[:, 3:],
        (sm.velocity - v[cams]) / sd[:, 3:6],
        (sm.gyro_bias - bg[cams]) / sd[:, 9:12],
        (sm.accel_bias - ba[cams]) / sd[:, 12:],
    ]
    return float(max(np.abs(g).max() for g in gaps))


def test_the_smoother_equals_a_batch_least_squares_solution() -> None:
    """One second of helix (50 Hz IMU, depth, DVL, 10 poses): the RTS smoother against
    the batch MAP over all ~90 states. The smoother linearises once, about the filtered
    states, the batch iterates to the minimum: they differ by second-order terms, so
    the gap, in standard deviations, shrinks in proportion to the noise. Measured 0.027
    sigma at the realistic noise, 0.0080 at 0.3 times it: the bound is 0.05 and a
    ratio below 0.5 (a bug, e.g. a sign or a missed term, gives a gap of the order of
    sigma that does not shrink)."""
    full, reduced = smoother_against_batch(1.0), smoother_against_batch(0.3)
    print(f"smoother - batch: {full:.4f} sigma at noise x1, {reduced:.4f} at x0.3")
    assert full < 0.05
    assert reduced < 0.5 * full


# -- fused against raw, gating, dropouts -----------------------------------------------------


def with_outliers(
    rec: Recording, rows: np.ndarray, seed: int, metres: float = 1.0, degrees: float = 20.0
) -> Recording:
    """``rec`` with gross errors on the poses ``rows``: ``metres`` in a random direction
    and a rotation of ``degrees`` about a random axis."""
    rng = np.random.default_rng(seed)
    position = rec.poses.position.copy()
    quaternion = rec.poses.quaternion.copy()
    direction = rng.standard_normal((len(rows), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    position[rows] += metres * direction
    axis = rng.standard_normal((len(rows), 3))
    axis *= math.radians(degrees) / np.linalg.norm(axis, axis=1, keepdims=True)
    turned = Rotation.from_rotvec(axis) * Rotation.from_quat(quaternion[rows], scalar_first=True)
    quaternion[rows] = turned.as_quat(scalar_first=True)
    poses = PoseStream(rec.poses.t, position, quaternion, rec.poses.covariance)
    return Recording(rec.imu, poses, rec.depth, rec.dvl, rec.gyro_bias, rec.accel_bias)


def test_fused_poses_beat_the_raw_regressor_poses() -> None:
    """Poses with 3 cm and 1 deg of noise and five 1 m spikes: the fused median and 90th
    percentile errors are below the raw ones, the 90th percentile by at least 30 %, in
    position and in orientation; the smoother is better again."""
    rec = record(HELIX, 30.0, Noise(seed=11))
    rec = with_outliers(rec, np.array([40, 90, 150, 210, 260]), seed=1, degrees=5.0)
    result = run(rec, smooth=True)
    raw = raw_errors(rec, result.frame_index)
    fused, smoothed = errors(result.filtered), errors(result.smoothed)
    for raw_e, fused_e, smooth_e in zip(raw, fused, smoothed, strict=True):
        raw_p = np.percentile(raw_e, [50, 90])
        fused_p = np.percentile(fused_e, [50, 90])
        print(f"raw {raw_p}, fused {fused_p}, smoothed {np.percentile(smooth_e, [50, 90])}")
        assert np.all(fused_p < raw_p)
        assert fused_p[1] <= 0.7 * raw_p[1]
        assert np.median(smooth_e) < np.median(fused_e)
    assert result.counts["pose"].rejected >= 5


def test_the_gate_keeps_gross_pose_errors_out() -> None:
    """Gross errors (1 m, 20 deg) on 10 % of the poses: with the gates the fused median
    position and orientation errors rise by less than 20 % against the clean run;
    without them by more (and by more than 20 %)."""
    clean = record(HELIX, 30.0, Noise(seed=12))
    rng = np.random.default_rng(4)
    rows = np.sort(rng.choice(np.arange(5, len(clean.poses.t)), len(clean.poses.t) // 10, False))
    dirty = with_outliers(clean, rows, seed=2)
    median = {}
    for name, cfg in (("gated", settings()), ("ungated", settings("pose.gate_probability=null"))):
        median[name, "clean"] = np.median(errors(run(clean, cfg).filtered), axis=1)
        result = run(dirty, cfg)
        median[name, "dirty"] = np.median(errors(result.filtered), axis=1)
        if name == "gated":
            assert result.counts["pose"].rejected >= len(rows)
            assert not result.accepted[np.isin(result.frame_index, rows)].any()
    rise = {n: median[n, "dirty"] / median[n, "clean"] - 1 for n in ("gated", "ungated")}
    print(
        f"median rise (position, orientation) with gating {rise['gated']}, "
        f"without {rise['ungated']}"
    )
    assert np.all(rise["gated"] < 0.2)
    assert np.all(rise["ungated"] > np.maximum(0.2, 2 * rise["gated"]))


def test_a_dvl_dropout_grows_the_position_covariance_and_it_recovers() -> None:
    """No DVL for 5 s (10 to 15 s): the filter goes on with the IMU, depth and poses; its
    position covariance grows through the gap and is back afterwards."""
    rec = record(HELIX, 25.0, Noise(seed=13))
    keep = (rec.dvl.t < 10.0) | (rec.dvl.t >= 15.0)
    dvl = DvlStream(rec.dvl.t[keep], rec.dvl.velocity[keep], rec.dvl.std[keep])
    result = fuse(rec.imu, rec.poses, settings(), EXTRINSICS, depth=rec.depth, dvl=dvl)
    t = result.filtered.t
    trace = np.trace(result.filtered.state_covariance[:, :3, :3], axis1=1, axis2=2)
    before = trace[(t > 9.0) & (t < 10.0)].mean()
    early = trace[(t > 10.0) & (t < 11.0)].mean()
    late = trace[(t > 14.0) & (t < 15.0)].mean()
    after = trace[(t > 18.0) & (t < 19.0)].mean()
    print(f"position trace: before {before:.3g}, gap {early:.3g} .. {late:.3g}, after {after:.3g}")
    assert before < early < late
    assert late > 1.2 * before
    assert abs(after / before - 1) < 0.1
    assert len(t) == len(rec.poses.t)  # every frame fused, through the gap
    assert result.counts["dvl"].used + result.counts["dvl"].rejected == keep.sum()


def _body_frame_reset(p: np.ndarray, dx: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The textbook reset, dtheta' = (I - [dtheta/2]x) dtheta, dp and dv kept: the one the
    filter used before (ErrorStateEkf._reset says why it leaks)."""
    g = np.eye(15)
    g[6:9, 6:9] -= 0.5 * so3.skew(dx[6:9])
    return g @ p @ g.T


def heading_std_deg(result: FusionResult) -> np.ndarray:
    """Per frame, the std of the body's rotation error about the world's vertical."""
    r_wc = Rotation.from_quat(result.filtered.quaternion, scalar_first=True).as_matrix()
    r_wb = r_wc @ R_BC.T
    up = np.einsum("nji,j->ni", r_wb, [0.0, 0.0, 1.0])  # R_WB^T e_z: the body's vertical
    theta = result.filtered.state_covariance[:, 6:9, 6:9]
    return np.degrees(np.sqrt(np.einsum("ni,nij,nj->n", up, theta, up)))


@pytest.mark.parametrize("reset", ["invariant", "body-frame"])
def test_imu_and_dvl_leave_the_heading_as_unknown_as_it_started(reset, monkeypatch) -> None:
    """IMU, DVL and depth cannot observe the heading: with poses that carry no weight,
    the heading's std stays at its 40 deg prior through 10 s of helix, although the
    start's 0.3 m/s velocity error makes every early DVL update move the nominal.
    Measured: 39.9 deg at the end with the filter's reset, 1.7 deg with the body-frame
    one (its leak is what the second case shows)."""
    import uwpose.fusion.ekf as ekf

    if reset == "body-frame":
        monkeypatch.setattr(ekf.ErrorStateEkf, "_reset", staticmethod(_body_frame_reset))
    rec = record(HELIX, 10.0, Noise(seed=21))
    mute = PoseStream(rec.poses.t, rec.poses.position, rec.poses.quaternion, np.eye(6) * 1e8)
    start = true_start(HELIX, 0.0)
    up = Rotation.from_quat(start.quaternion, scalar_first=True).inv().apply([0.0, 0.0, 1.0])
    # a velocity prior this wide holds no heading (with 0.5 m/s it would hold some)
    cov = np.diag(np.repeat(np.square([0.05, 5.0, math.radians(1.0), 1e-4, 0.02]), 3))
    cov[6:9, 6:9] += np.outer(up, up) * math.radians(40.0) ** 2
    wrong = InitialState(start.t, start.position, start.quaternion,
                         start.velocity + [0.3, -0.2, 0.0], covariance=cov)  # fmt: skip
    cfg = settings("pose.gate_probability=null", "dvl.gate_probability=null")
    result = fuse(rec.imu, mute, cfg, EXTRINSICS, depth=rec.depth, dvl=rec.dvl, initial=wrong)
    heading = heading_std_deg(result)
    print(f"{reset}: heading std {heading[0]:.1f} -> {heading[-1]:.2f} deg")
    if reset == "invariant":
        assert heading.min() > 38.0
    else:
        assert heading[-1] < 5.0


# -- bad input, settings -----------------------------------------------------------------------


def _short() -> Recording:
    return record(HELIX, 2.0, Noise(seed=14))


def _bad(rec: Recording, stream: str, field: str, change) -> None:
    """Rebuild ``stream`` of ``rec`` with ``field`` changed; must raise."""
    source = getattr(rec, stream)
    kind = type(source)
    values = {f: getattr(source, f) for f in source.__dataclass_fields__}
    values[field] = change(np.array(values[field], dtype=float))
    kind(**values)


@pytest.mark.parametrize(
    ("stream", "field", "change", "message"),
    [
        ("imu", "t", lambda t: t[[0, 2, 1, *range(3, len(t))]], "imu.t: stamps must increase"),
        ("pose", "t", lambda t: np.r_[t[:3], t[2], t[4:]], "pose.t: stamps must increase"),
        (
            "imu",
            "gyro",
            lambda g: np.where(np.arange(len(g))[:, None] == 7, np.nan, g),
            "imu.gyro: row 7 is not finite",
        ),
        ("depth", "z", lambda z: np.r_[z[:3], np.inf, z[4:]], "depth.z: row 3 is not finite"),
        (
            "dvl",
            "velocity",
            lambda v: v[:, :2],
            "dvl.velocity: expected shape (20, 3), got (20, 2)",
        ),
        ("imu", "accel", lambda a: a[:-1], "imu.accel: expected shape (400, 3), got (399, 3)"),
        ("pose", "quaternion", lambda q: q * 2.0, "pose.quaternion: row 0: expected a unit"),
        ("pose", "covariance", lambda c: -c, "pose.covariance: row 0: not positive definite"),
        ("depth", "std", lambda s: s * 0.0, "depth.std: row 0: standard deviations must be > 0"),
    ],
)
def test_bad_streams_name_the_stream_and_field(stream, field, change, message) -> None:
    rec = _short()
    rec = Recording(rec.imu, rec.poses, rec.depth, rec.dvl, rec.gyro_bias, rec.accel_bias)
    names = {"pose": "poses"}
    with pytest.raises(RecordingError, match=message.replace("(", r"\(").replace(")", r"\)")):
        _bad(rec, names.get(stream, stream), field, change)


def test_an_imu_dropout_and_a_start_before_the_imu_are_errors() -> None:
    rec = _short()
    keep = (rec.imu.t < 1.0) | (rec.imu.t > 1.3)
    imu = ImuStream(rec.imu.t[keep], rec.imu.gyro[keep], rec.imu.accel[keep])
    with pytest.raises(
        RecordingError, match=r"imu.t: no IMU sample between 0.995000 and 1.103100 s"
    ):
        fuse(imu, rec.poses, settings(), EXTRINSICS)
    with pytest.raises(ConfigError, match="before the first IMU sample"):
        fuse(rec.imu, rec.poses, settings(), EXTRINSICS, initial=true_start(HELIX, -1.0))
    late = PoseStream(rec.poses.t - 10.0, rec.poses.position, rec.poses.quaternion)
    with pytest.raises(RecordingError, match="pose.t: no pose at or after the first IMU"):
        fuse(rec.imu, late, settings(), EXTRINSICS)
    with pytest.raises(ConfigError, match="extrinsics.camera_quaternion: expected a unit"):
        Extrinsics(camera_quaternion=np.array([2.0, 0, 0, 0]))
    with pytest.raises(InputError, match="depth.t: the stream is empty"):
        DepthStream(np.zeros(0), np.zeros(0), 0.01)


def test_poses_before_the_imu_are_skipped_and_counted() -> None:
    rec = _short()
    late_imu = rec.imu.t >= 0.5
    imu = ImuStream(rec.imu.t[late_imu], rec.imu.gyro[late_imu], rec.imu.accel[late_imu])
    result = fuse(imu, rec.poses, settings(), EXTRINSICS, depth=rec.depth, dvl=rec.dvl)
    assert result.frame_index[0] == np.argmax(rec.poses.t >= 0.5)
    assert result.counts["pose"].skipped == result.frame_index[0]
    assert result.counts["depth"].skipped == np.sum(rec.depth.t < rec.poses.t[5])
    start = rec.poses.t[result.frame_index[0]]
    assert result.counts["imu"].skipped == np.sum(imu.t <= start)
    assert result.counts["imu"].used == np.sum(imu.t > start)


def test_the_gates_are_the_chi_square_quantiles() -> None:
    for dof in (1, 3, 6):  # the quantile of calibration's coverage too: chi2.ppf's own float
        for probability in (0.95, 0.99, 0.997, 0.9999):
            assert gate_threshold(probability, dof) == chi2.ppf(probability, dof)
    assert gate_threshold(None, 6) is None
    assert settings().smooth is False and run(_short()).smoothed is None
    assert run(_short(), settings("smooth=true")).smoothed is not None


def test_conf_fuse_holds_every_setting_and_unknown_keys_are_errors(tmp_path) -> None:
    cfg = settings()
    assert cfg.gravity == (0.0, 0.0, -9.81) and cfg.pose.gate_probability == 0.997
    assert settings("smooth=true", "dvl.gate_probability=null").dvl.gate_probability is None
    with pytest.raises(ConfigError, match=r"--set imu.gyro_nois: unknown key"):
        settings("imu.gyro_nois=1e-3")
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        settings("smooth")
    tree = {
        "gravity": [0, 0, -9.81],
        "imu": {
            "gyro_noise_density": 1e-3,
            "accel_noise_density": 1e-2,
            "gyro_random_walk": 1e-5,
            "accel_random_walk": 1e-4,
            "max_gap": 0.1,
            "rate": 200,
        },
        "initial": {
            "position_std": 0.05,
            "orientation_std_deg": 2,
            "velocity_std": 0.5,
            "gyro_bias_std": 0.01,
            "accel_bias_std": 0.1,
        },
        "pose": {
            "position_std": 0.05,
            "orientation_std_deg": 1,
            "gate_probability": 0.997,
            "max_rejected_run": 5,
            "start_check": 3,
        },
        "depth": {"std": 0.01, "gate_probability": 0.997, "max_rejected_run": 10},
        "dvl": {"std": 0.002, "gate_probability": None, "max_rejected_run": 10},
        "smooth": False,
    }
    with pytest.raises(ConfigError, match=r"fusion settings: imu.rate: unknown key"):
        FusionSettings.from_dict(tree)
    del tree["imu"]["rate"]
    assert FusionSettings.from_dict(tree).dvl.gate_probability is None
    for key, value, message in [
        ("smooth", "yes", "smooth: expected true or false"),
        ("gravity", [0, -9.81], "gravity: expected 3 numbers"),
        (
            "depth",
            {"std": 0.01, "gate_probability": 1.5, "max_rejected_run": 10},
            r"depth.gate_probability: expected a probability",
        ),
        ("dvl", {"gate_probability": None, "max_rejected_run": 10}, r"dvl.std: missing"),
        (
            "imu",
            {**tree["imu"], "gyro_noise_density": -1},
            r"imu.gyro_noise_density: expected a value > 0",
        ),
        ("pose", {"position_std": 0.05}, r"pose.gate_probability: missing"),
    ]:
        with pytest.raises(ConfigError, match=message):
            FusionSettings.from_dict({**tree, key: value})
    broken = tmp_path / "fuse.yaml"
    broken.write_text("imu: [unclosed\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="cannot read the fusion settings"):
        load(path=broken)
