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
