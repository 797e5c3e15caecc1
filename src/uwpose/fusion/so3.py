"""Rotation maps of the filter's inner loop: skew, exp and log on SO(3) as 3 x 3 arrays.

scipy's ``Rotation`` does the same maths, and ``uwpose.geometry`` uses it at every
boundary (quaternion orders, hemisphere); here one ``Rotation`` object per IMU sample
cost more than the whole propagation step (docs/fusion.md, "Cost"), so the two maps the
loop needs are written out (Rodrigues' formula) and tests/test_fusion.py checks them
against scipy's ``from_rotvec`` / ``as_rotvec``.
"""

from __future__ import annotations

import math

import numpy as np

# Below this angle (rad) the series of sin(x)/x and (1 - cos x)/x^2 replace the ratios.
_SMALL = 1e-8


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x: the matrix with [v]x @ u == cross(v, u)."""
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp(phi: np.ndarray) -> np.ndarray:
    """The rotation matrix of the rotation vector ``phi`` (axis times angle, rad):
    cos(t) I + sin(t)/t [phi]x + (1 - cos t)/t^2 phi phi^T, entry by entry in Python
    floats (one array built: the cheapest form for one 3-vector)."""
    x, y, z = phi.tolist()
    angle2 = x * x + y * y + z * z
    if angle2 < _SMALL * _SMALL:
        a, b, c = 1.0 - angle2 / 6.0, 0.5 - angle2 / 24.0, 1.0 - 0.5 * angle2
    else:
        angle = math.sqrt(angle2)
        c = math.cos(angle)
        a, b = math.sin(angle) / angle, (1.0 - c) / angle2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array(
        [
            [c + b * x * x, bxy - a * z, bxz + a * y],
            [bxy + a * z, c + b * y * y, byz - a * x],
            [bxz - a * y, byz + a * x, c + b * z * z],
        ]
    )


def log(rotation: np.ndarray) -> np.ndarray:
    """The rotation vector (rad, angle in [0, pi]) of a rotation matrix."""
    cos_angle = min(1.0, max(-1.0, 0.5 * (rotation[0, 0] + rotation[1, 1] + rotation[2, 2] - 1.0)))
    axis = np.array(
        [
            rotation[2, 1] - rotation[1, 2],
            rotation[0, 2] - rotation[2, 0],
            rotation[1, 0] - rotation[0, 1],
        ]
    )
    angle = math.acos(cos_angle)
    if angle < 1e-6:  # sin(angle) / angle ~ 1 - angle^2 / 6
        return 0.5 * axis * (1.0 + angle * angle / 6.0)
    if math.pi - angle < 1e-4:  # sin -> 0: the axis from the symmetric part,
        # (R + R^T)/2 - cos(angle) I = (1 - cos(angle)) n n^T
        symmetric = 0.5 * (rotation + rotation.T) - cos_angle * np.eye(3)
        column = symmetric[:, int(np.argmax(np.diag(symmetric)))]
        unit = column / np.linalg.norm(column)
        if axis @ unit < 0:  # the sign the small antisymmetric part still gives
            unit = -unit
        return angle * unit
    return axis * (0.5 * angle / math.sin(angle))


def orthonormalise(rotation: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``rotation`` (SVD): products of many exp() drift off SO(3)."""
    u, _, vt = np.linalg.svd(rotation)
    return u @ vt
