"""Pose: composition, inverse, quaternions (ROS-free)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose


def random_pose(rng) -> Pose:
    return Pose(rng.normal(size=3), Rotation.random(random_state=rng.integers(1 << 30)).as_matrix())


def test_compose_inverse_and_points_agree():
    rng = np.random.default_rng(3)
    a, b = random_pose(rng), random_pose(rng)
    point = rng.normal(size=3)
    ab = a.compose(b)
    np.testing.assert_allclose(ab.transform_point(point), a.transform_point(b.transform_point(point)), atol=1e-12)
    identity = a.compose(a.inverse())
    np.testing.assert_allclose(identity.position, 0.0, atol=1e-12)
    np.testing.assert_allclose(identity.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(a.inverse_transform_point(a.transform_point(point)), point, atol=1e-12)
    np.testing.assert_allclose(a.probe_axis, a.rotation[:, 2])


def test_quaternion_round_trip_and_bad_input():
    rng = np.random.default_rng(4)
    pose = random_pose(rng)
    back = Pose.from_quaternion(pose.position, 3.0 * pose.quaternion())  # normalised
    np.testing.assert_allclose(back.rotation, pose.rotation, atol=1e-12)
    for position, quaternion in (([0, 0], [0, 0, 0, 1]), ([0, 0, np.nan], [0, 0, 0, 1]), ([0, 0, 0], [0, 0, 0, 0])):
        with pytest.raises(ValueError):
            Pose.from_quaternion(position, quaternion)


def test_quaternion_conversions_agree_with_scipy_sign_included():
    """The scalar conversions give scipy's quaternion (the same of the two signs) and matrix, on random
    rotations and on the half turns where Markley's method changes branch."""
    from us_common.geometry import matrix_to_quaternion, quaternion_to_matrix

    rotations = Rotation.random(2000, random_state=5)
    half_turns = Rotation.from_rotvec(np.pi * np.vstack([np.eye(3), np.ones((1, 3)) / np.sqrt(3)]))
    quarter_turns = Rotation.from_rotvec(np.pi / 2 * np.eye(3))  # the trace ties a diagonal element
    near_half = Rotation.from_rotvec((np.pi - 1e-7) * np.eye(3))
    for matrix in np.concatenate([rotations.as_matrix(), half_turns.as_matrix(), quarter_turns.as_matrix(), near_half.as_matrix(), [np.eye(3)]]):
        np.testing.assert_allclose(matrix_to_quaternion(matrix), Rotation.from_matrix(matrix).as_quat(), atol=1e-12)
    for q in rotations.as_quat() * np.linspace(0.1, 10.0, len(rotations))[:, None]:  # any non-zero norm
        np.testing.assert_allclose(quaternion_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-12)
