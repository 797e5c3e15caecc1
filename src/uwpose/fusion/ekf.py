"""The error-state EKF: IMU propagation and the depth, DVL and pose updates.

State (docs/fusion.md, "State"): the nominal p (body origin in W, m), v (W, m/s), R_WB
(body-to-world rotation), b_g (rad/s), b_a (m/s^2); the 15-dim error state
dx = (dp, dv, dtheta, db_g, db_a) with the orientation error a *right* (body-frame)
perturbation, R_true = R_nominal Exp(dtheta). Each update is gated by its chi-square
bound (``threshold``; None: no gate) on the normalised innovation squared. After an
update the covariance is carried to the moved nominal so that the world-frame error
stays (``ErrorStateEkf._reset``: the heading IMU, DVL and depth cannot see stays unseen).

Propagation is the midpoint rule: the caller gives the IMU's rate and specific force
at the middle of the step (``uwpose.fusion.filter`` interpolates the samples), and with
E = Exp((w - b_g) dt / 2): R <- R E E, a = R E (f - b_a) + g, p <- p + v dt + a dt^2/2,
v <- v + a dt. Its error-state Jacobian F and the process noise Q (white noise and bias
random walks integrated over dt) are in docs/fusion.md. Arrays are preallocated and
the rotation maps are ``uwpose.fusion.so3``'s: the per-step cost is a few 15 x 15
products (benchmarks/bench_fuse.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwpose.fusion import so3

P, V, TH, BG, BA = (slice(3 * k, 3 * k + 3) for k in range(5))
DIM = 15
_I3 = np.eye(3)
_I15 = np.eye(DIM)


def _inverse(s: np.ndarray) -> np.ndarray:
    """The inverse of an innovation covariance: 1 x 1 and 3 x 3 in closed form (the
    adjugate; numpy's general inverse costs more than the rest of a depth or DVL
    update), larger ones by numpy."""
    if s.shape == (1, 1):
        return np.array([[1.0 / s[0, 0]]])
    if s.shape == (3, 3):
        a, b, c = s[0].tolist(), s[1].tolist(), s[2].tolist()
        cof = [
            [b[1] * c[2] - b[2] * c[1], a[2] * c[1] - a[1] * c[2], a[1] * b[2] - a[2] * b[1]],
            [b[2] * c[0] - b[0] * c[2], a[0] * c[2] - a[2] * c[0], a[2] * b[0] - a[0] * b[2]],
            [b[0] * c[1] - b[1] * c[0], a[1] * c[0] - a[0] * c[1], a[0] * b[1] - a[1] * b[0]],
        ]
        det = a[0] * cof[0][0] + a[1] * cof[1][0] + a[2] * cof[2][0]
        return np.array(cof) / det
    return np.linalg.inv(s)


@dataclass
class NominalState:
    """The filter's nominal state (mutable: the filter updates it in place)."""

    position: np.ndarray  # body origin in W, m
    velocity: np.ndarray  # body origin's velocity in W, m/s
    rotation: np.ndarray  # R_WB, 3 x 3
    gyro_bias: np.ndarray  # rad/s
    accel_bias: np.ndarray  # m/s^2

    def copy(self) -> NominalState:
        return NominalState(
            self.position.copy(),
            self.velocity.copy(),
            self.rotation.copy(),
            self.gyro_bias.copy(),
            self.accel_bias.copy(),
        )

    def boxplus(self, dx: np.ndarray) -> NominalState:
        """This state moved by the error ``dx`` (a new state; right perturbation)."""
        return NominalState(
            self.position + dx[P],
            self.velocity + dx[V],
            self.rotation @ so3.exp(dx[TH]),
            self.gyro_bias + dx[BG],
            self.accel_bias + dx[BA],
        )

    def boxminus(self, other: NominalState) -> np.ndarray:
        """The error dx with ``other.boxplus(dx) == self``."""
        return np.concatenate(
            [
                self.position - other.position,
                self.velocity - other.velocity,
                so3.log(other.rotation.T @ self.rotation),
                self.gyro_bias - other.gyro_bias,
                self.accel_bias - other.accel_bias,
            ]
        )


@dataclass(frozen=True)
class Noise:
    """Continuous-time densities (conf/fuse/default.yaml ``imu``) and gravity, as the loop
    reads them."""

    gyro: float
    accel: float
    gyro_walk: float
    accel_walk: float
    gravity: np.ndarray


def process_noise_terms(noise: Noise) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q1, Q2, Q3) with the step's process noise Q = Q1 dt + Q2 dt^2 + Q3 dt^3: white
    accelerometer noise integrated twice (position-velocity block
    [[dt^3/3, dt^2/2], [dt^2/2, dt]] sigma_a^2, isotropic so that the rotation drops
    out), white gyro noise once, the bias random walks once."""
    q1, q2, q3 = np.zeros((DIM, DIM)), np.zeros((DIM, DIM)), np.zeros((DIM, DIM))
    diag = np.arange(3)
    sa = noise.accel**2
    q3[diag, diag] = sa / 3.0
    q2[diag, diag + 3] = q2[diag + 3, diag] = sa / 2.0
    q1[diag + 3, diag + 3] = sa
    q1[diag + 6, diag + 6] = noise.gyro**2
    q1[diag + 9, diag + 9] = noise.gyro_walk**2
    q1[diag + 12, diag + 12] = noise.accel_walk**2
    return q1, q2, q3


def process_noise(noise: Noise, dt: float) -> np.ndarray:
    """Q of one step of ``dt`` seconds (``process_noise_terms``)."""
    q1, q2, q3 = process_noise_terms(noise)
    return q1 * dt + q2 * dt**2 + q3 * dt**3


@dataclass(frozen=True)
class UpdateOutcome:
    accepted: bool
    nis: float  # normalised innovation squared, r^T S^-1 r


class ErrorStateEkf:
    """One filter: ``propagate`` with each IMU sample, ``update_*`` with each reading.

    ``track_transition``: also keep the product of the step Jacobians since the last
    ``take_transition`` (what the RTS smoother needs between stored epochs).
    """

    def __init__(
        self,
        state: NominalState,
        covariance: np.ndarray,
        noise: Noise,
        *,
        track_transition: bool = False,
    ) -> None:
        self.state = state
        self.covariance = np.array(covariance, dtype=np.float64)
        self.noise = noise
        self.track_transition = track_transition
        self.transition = np.eye(DIM)
        self._f = np.eye(DIM)
        self._q_terms = process_noise_terms(noise)
        self._q = np.zeros((DIM, DIM))
        self._dt = -1.0  # no step yet: the first one computes Q
        self._h_pose = np.zeros((6, DIM))
        self._h_pose[0:3, P] = _I3
        self._h_depth = np.zeros((1, DIM))
        self._h_depth[0, 2] = 1.0
        self._h_dvl = np.zeros((3, DIM))
        self._steps = 0

    # -- propagation -------------------------------------------------------------------

    def propagate(self, dt: float, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Advance by ``dt`` seconds with the IMU's rate and specific force at the middle
        of the step (midpoint rule: the force is rotated by the attitude at mid-step)."""
        s = self.state
        force = accel - s.accel_bias
        turn = (gyro - s.gyro_bias) * dt
        rotation = s.rotation
        half = so3.exp(0.5 * turn)
        force_mid = half @ force  # the force in the start frame, rotated to mid-step
        # R_mid [f]x = R [E f]x E: d(R_mid f)/d(dtheta) = -R [E f]x (E = Exp(w dt / 2)).
        rf_skew = rotation @ so3.skew(force_mid)
        accel_w = rotation @ force_mid + self.noise.gravity
        half_dt2 = 0.5 * dt * dt
        s.position += s.velocity * dt + accel_w * half_dt2
        s.velocity += accel_w * dt
        step = half @ half
        s.rotation = rotation @ step
        self._steps += 1
        if self._steps % 1000 == 0:  # products of exp() drift off SO(3) by rounding
            s.rotation = so3.orthonormalise(s.rotation)

        f = self._f
        f[0, 3] = f[1, 4] = f[2, 5] = dt
        f[6, 9] = f[7, 10] = f[8, 11] = -dt
        # IMU steps mostly repeat (to rounding, or split by a reading): Q is recomputed
        # only when dt changes by more than 1e-9 of itself, a change Q cannot show.
        if abs(dt - self._dt) > 1e-9 * dt:
            q1, q2, q3 = self._q_terms
            self._q = q1 * dt + q2 * (dt * dt) + q3 * (dt * dt * dt)
            self._dt = dt
        f[P, TH] = rf_skew * -half_dt2
        r_half = rotation @ half
        f[P, BA] = r_half * -half_dt2
        f[V, TH] = rf_skew * -dt
        f[V, BA] = r_half * -dt
        f[TH, TH] = step.T
        cov = f @ self.covariance @ f.T
        cov += self._q
        self.covariance = cov
        if self.track_transition:
            self.transition = f @ self.transition

    def take_transition(self) -> np.ndarray:
        """The product of the step Jacobians since the last call; restarts it."""
        out, self.transition = self.transition, np.eye(DIM)
        return out

    # -- updates -----------------------------------------------------------------------

    def _update(
        self, residual: np.ndarray, h: np.ndarray, r: np.ndarray, threshold: float | None
    ) -> UpdateOutcome:
        p = self.covariance
        pht = p @ h.T
        s = h @ pht
        s += r
        s_inv = _inverse(s)
        nis = float(residual @ s_inv @ residual)
        if threshold is not None and nis > threshold:
            return UpdateOutcome(False, nis)
        gain = pht @ s_inv
        dx = gain @ residual
        ikh = _I15 - gain @ h
        # Joseph form: symmetric and positive semi-definite whatever the rounding.
        p = ikh @ p @ ikh.T
        p += gain @ r @ gain.T
        rotation = self.state.rotation.copy()
        self._inject(dx)
        p = self._reset(p, dx, rotation)
        p += p.T
        p *= 0.5
        self.covariance = p
        return UpdateOutcome(True, nis)

    @staticmethod
    def _reset(p: np.ndarray, dx: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """The covariance carried over to the moved nominal (``rotation``: R_WB before the
        injection) so that the world-frame error (eps = R dtheta, dv + [v]x eps,
        dp + [p]x eps: the right-invariant error of an invariant EKF) stays as it was.

        The usual reset, dtheta' = (I - [dtheta/2]x) dtheta with dp and dv unchanged,
        keeps the body-frame error instead; after a jump of the nominal velocity it ties
        the heading to it in a way no sensor measured. With a DVL at 2 mm/s such a leak
        makes the heading, which IMU and DVL cannot observe, look known: on the
        simulator's test pass a start with 35 deg of heading error (std 40 deg) fell to a
        std of 0.5 deg within 0.4 s and then gated the good poses out for 30 s. Under this
        reset the unobservable heading direction is the same at every nominal, so no
        update can inform it (tests/test_fusion.py holds the heading's std at its prior).
        """
        j = _I15.copy()
        j[TH, TH] = so3.exp(dx[TH]).T  # R_new^T R_old
        j[V, TH] = -so3.skew(dx[V]) @ rotation
        j[P, TH] = -so3.skew(dx[P]) @ rotation
        return j @ p @ j.T

    def _inject(self, dx: np.ndarray) -> None:
        s = self.state
        s.position += dx[P]
        s.velocity += dx[V]
        s.rotation = s.rotation @ so3.exp(dx[TH])
        s.gyro_bias += dx[BG]
        s.accel_bias += dx[BA]

    def pose_jacobian(self, camera_position: np.ndarray) -> np.ndarray:
        """d(camera centre, world rotation error) / dx at the nominal (6 x 15)."""
        h = self._h_pose
        rotation = self.state.rotation
        h[0:3, TH] = -rotation @ so3.skew(camera_position)
        h[3:6, TH] = rotation
        return h

    def camera_pose(
        self, camera_position: np.ndarray, camera_rotation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The camera's centre, R_WC and 6 x 6 covariance (dp in W, left eps in W)."""
        s = self.state
        centre = s.position + s.rotation @ camera_position
        h = self.pose_jacobian(camera_position)
        return centre, s.rotation @ camera_rotation, h @ self.covariance @ h.T

    def update_pose(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        covariance: np.ndarray,
        camera_position: np.ndarray,
        camera_rotation: np.ndarray,
        threshold: float | None,
    ) -> UpdateOutcome:
        """A camera pose T_WC (centre, R_WC) with its covariance (dp, left eps, both W)."""
        s = self.state
        centre = s.position + s.rotation @ camera_position
        residual = np.concatenate(
            [position - centre, so3.log(rotation @ (s.rotation @ camera_rotation).T)]
        )
        h = self.pose_jacobian(camera_position)
        return self._update(residual, h, covariance, threshold)

    def update_depth(
        self, z: float, std: float, lever_arm: np.ndarray, threshold: float | None
    ) -> UpdateOutcome:
        """The world height z_W of the depth sensor at ``lever_arm`` in B."""
        s = self.state
        predicted = s.position[2] + s.rotation[2] @ lever_arm
        h = self._h_depth
        h[0, TH] = -(s.rotation @ so3.skew(lever_arm))[2]
        return self._update(np.array([z - predicted]), h, np.array([[std * std]]), threshold)

    def update_dvl(
        self,
        velocity: np.ndarray,
        std: np.ndarray,
        gyro: np.ndarray,
        dvl_rotation: np.ndarray,
        lever_arm: np.ndarray,
        threshold: float | None,
    ) -> UpdateOutcome:
        """The DVL's velocity in its frame D: R_BD^T (R_WB^T v + w x t_BD), w the latest
        gyro sample less the bias."""
        s = self.state
        v_body = s.rotation.T @ s.velocity
        omega = gyro - s.gyro_bias
        predicted = dvl_rotation.T @ (v_body + so3.skew(omega) @ lever_arm)
        h = self._h_dvl
        h[:, V] = dvl_rotation.T @ s.rotation.T
        h[:, TH] = dvl_rotation.T @ so3.skew(v_body)
        h[:, BG] = dvl_rotation.T @ so3.skew(lever_arm)
        return self._update(velocity - predicted, h, np.diag(std * std), threshold)
