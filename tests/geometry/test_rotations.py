import numpy as np
import pytest

from sdp.geometry.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quat,
    project_to_rotation,
    quat_to_matrix,
    rot_x,
    rot_z,
)


def random_rotations(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return quat_to_matrix(q)


def test_quaternion_round_trip_and_convention():
    R = random_rotations(500)
    assert np.allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-12)
    # (x, y, z, w): 90 degrees about z
    q = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    assert np.allclose(quat_to_matrix(q), rot_z(np.pi / 2), atol=1e-12)


def test_axis_angle_round_trip_including_near_zero_and_pi():
    R = random_rotations(500, seed=1)
    assert np.allclose(axis_angle_to_matrix(matrix_to_axis_angle(R)), R, atol=1e-10)
    for v in [np.zeros(3), np.array([1e-10, 0, 0]), np.array([0, np.pi, 0]), np.array([0.3, -0.2, 0.1])]:
        assert np.allclose(axis_angle_to_matrix(matrix_to_axis_angle(axis_angle_to_matrix(v))), axis_angle_to_matrix(v),
                           atol=1e-9)
    assert np.allclose(axis_angle_to_matrix(np.array([np.pi / 3, 0, 0])), rot_x(np.pi / 3))


def test_projection_is_equivariant_and_idempotent():
    rng = np.random.default_rng(2)
    M = random_rotations(50) + 0.05 * rng.normal(size=(50, 3, 3))
    P = project_to_rotation(M)
    assert np.allclose(P @ np.swapaxes(P, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(P), 1.0)
    G = random_rotations(1, seed=3)[0]
    assert np.allclose(project_to_rotation(G @ M), G @ P, atol=1e-12)
    assert np.allclose(project_to_rotation(P), P, atol=1e-12)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="x, y, z, w"):
        quat_to_matrix(np.zeros((3, 3)))
