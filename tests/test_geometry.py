"""Geometry against scipy on random poses, and the conventions that bite."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uwpose import geometry as g


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def random_poses(rng: np.random.Generator, n: int) -> list[g.Pose]:
    rotations = Rotation.random(n, random_state=rng.integers(1 << 31))
    positions = rng.normal(size=(n, 3))
    return [
        g.Pose(p, r.as_quat(scalar_first=True)) for p, r in zip(positions, rotations, strict=True)
    ]


def test_canonical_quat_is_unit_and_w_non_negative(rng):
    q = rng.normal(size=(100, 4)) * 3
    c = g.canonical_quat(q)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, atol=1e-12)
    assert np.all(c[:, 0] >= 0)
    # same rotation as the input
    np.testing.assert_allclose(
        Rotation.from_quat(c, scalar_first=True).as_matrix(),
        Rotation.from_quat(q, scalar_first=True).as_matrix(),
        atol=1e-12,
    )


@pytest.mark.parametrize("bad", [[0, 0, 0, 0], [np.nan, 0, 0, 1], [np.inf, 0, 0, 0]])
def test_canonical_quat_rejects_degenerate(bad):
    with pytest.raises(ValueError, match="finite with non-zero norm"):
        g.canonical_quat(bad)


def test_scalar_order_conversions_round_trip(rng):
    q = g.canonical_quat(rng.normal(size=(10, 4)))
    np.testing.assert_array_equal(g.quat_xyzw_to_wxyz(g.quat_wxyz_to_xyzw(q)), q)
    # scipy's default order is scalar-last
    np.testing.assert_allclose(
        Rotation.from_quat(g.quat_wxyz_to_xyzw(q)).as_matrix(), g.matrix_from_quat(q), atol=1e-12
    )


def test_compose_and_inverse_match_matrices(rng):
    a, b = random_poses(rng, 2)
    np.testing.assert_allclose((a * b).as_matrix(), a.as_matrix() @ b.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(a.inverse().as_matrix(), np.linalg.inv(a.as_matrix()), atol=1e-12)
    np.testing.assert_allclose((a * a.inverse()).as_matrix(), np.eye(4), atol=1e-12)


def test_from_matrix_round_trip(rng):
    for pose in random_poses(rng, 20):
        back = g.Pose.from_matrix(pose.as_matrix())
        np.testing.assert_allclose(back.position, pose.position, atol=1e-12)
        np.testing.assert_allclose(back.quaternion, pose.quaternion, atol=1e-12)


def test_transform_points_is_camera_to_world(rng):
    # A camera at c looking along world +x (optical z -> world x): a point 2 m in front
    # of it lies at c + (2, 0, 0).
    r = Rotation.from_matrix(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float))
    cam = g.Pose([1.0, 2.0, 3.0], r.as_quat(scalar_first=True))
    np.testing.assert_allclose(cam.transform_points([[0, 0, 2.0]]), [[3.0, 2.0, 3.0]], atol=1e-12)


def test_compose_arrays_matches_pose_product(rng):
    poses = random_poses(rng, 30)
    t_lr = g.Pose([0.08, 0, 0], [1, 0, 0, 0])
    positions = np.stack([p.position for p in poses])
    quats = np.stack([p.quaternion for p in poses])
    out_p, out_q = g.compose_arrays(positions, quats, t_lr)
    for i, pose in enumerate(poses):
        expected = pose * t_lr
        np.testing.assert_allclose(out_p[i], expected.position, atol=1e-12)
        np.testing.assert_allclose(out_q[i], expected.quaternion, atol=1e-12)


def test_orientation_error_known_cases():
    identity = [1, 0, 0, 0]
    yaw90 = Rotation.from_euler("z", 90, degrees=True).as_quat(scalar_first=True)
    assert g.orientation_error_deg(identity, yaw90) == pytest.approx(90.0)
    assert g.orientation_error_deg(yaw90, -yaw90) == pytest.approx(0.0, abs=1e-6)
    assert g.orientation_error_deg(yaw90, 2 * yaw90) == pytest.approx(0.0, abs=1e-6)


def test_orientation_error_matches_scipy_magnitude(rng):
    a = Rotation.random(200, random_state=1)
    b = Rotation.random(200, random_state=2)
    expected = np.degrees((a.inv() * b).magnitude())
    got = g.orientation_error_deg(a.as_quat(scalar_first=True), b.as_quat(scalar_first=True))
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_orientation_error_of_identical_quaternions_is_finite_zero():
    q = g.canonical_quat([0.3, 0.1, -0.5, 0.8])
    assert g.orientation_error_deg(q, q) == pytest.approx(0.0, abs=1e-5)


def test_position_error_rejects_nan():
    with pytest.raises(ValueError, match="non-finite"):
        g.position_error([0, 0, 0], [np.nan, 0, 0])
    assert g.position_error([0, 0, 0], [3, 4, 0]) == pytest.approx(5.0)


def test_interpolation_linear_and_slerp():
    stamps = np.array([0.0, 1.0])
    positions = np.array([[0.0, 0, 0], [2.0, 0, 0]])
    quats = np.stack(
        [
            [1.0, 0, 0, 0],
            Rotation.from_euler("z", 90, degrees=True).as_quat(scalar_first=True),
        ]
    )
    p, q = g.interpolate_poses(stamps, positions, quats, np.array([0.25]))
    np.testing.assert_allclose(p, [[0.5, 0, 0]])
    assert g.orientation_error_deg(q[0], [1, 0, 0, 0]) == pytest.approx(22.5)
    with pytest.raises(ValueError, match="outside"):
        g.interpolate_poses(stamps, positions, quats, np.array([1.5]))
