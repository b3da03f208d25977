"""Pinocchio model of the simulator's URDF: frames, FK, Jacobians, pose errors, quaternions."""
import numpy as np
import pinocchio as pin
import pytest

from us_admittance.kinematics import (ARM_JOINTS, Pose, displace, matrix_to_quaternion, pose_error,
                                      quaternion_to_matrix)


def test_model_has_the_arm_joints_and_urdf_limits(kinematics):
    assert kinematics.joint_names == ARM_JOINTS
    assert np.all(kinematics.lower_limits < kinematics.upper_limits)
    assert np.all(kinematics.velocity_limits > 2.0)


def test_probe_frame_is_the_face_centre_below_the_flange(kinematics, q_down):
    from us_common.robot_description import DEFAULT_PROBE

    flange = kinematics.frame_pose(q_down, "panda_link8")
    probe = kinematics.forward(q_down)
    np.testing.assert_allclose(probe.position, flange.position + DEFAULT_PROBE.flange_to_face_m * flange.rotation[:, 2],
                               atol=1e-12)
    np.testing.assert_allclose(probe.probe_axis, flange.rotation[:, 2], atol=1e-12)
    yaw = flange.rotation.T @ probe.rotation
    np.testing.assert_allclose(yaw, pin.exp3(np.array([0, 0, DEFAULT_PROBE.flange_yaw_rad])), atol=1e-12)
    np.testing.assert_allclose(probe.probe_axis, [0, 0, -1], atol=1e-9)  # q_down points the beam down


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobians_match_finite_differences(kinematics, seed, q_down):
    rng = np.random.default_rng(seed)
    q = q_down + rng.normal(scale=0.3, size=7)
    state = kinematics.evaluate(q)
    eps = 1e-7
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = eps
        after = kinematics.forward(q + dq)
        linear = (after.position - state.pose.position) / eps
        angular = pin.log3(after.rotation @ state.pose.rotation.T) / eps
        np.testing.assert_allclose(state.jacobian_world[:3, j], linear, atol=1e-5)
        np.testing.assert_allclose(state.jacobian_world[3:, j], angular, atol=1e-5)
        local = pin.log3(state.pose.rotation.T @ after.rotation) / eps
        np.testing.assert_allclose(state.jacobian_probe()[3:, j], local, atol=1e-5)
        np.testing.assert_allclose(state.jacobian_probe()[:3, j], state.pose.rotation.T @ linear, atol=1e-5)


def test_pose_error_and_displace_are_inverse():
    rng = np.random.default_rng(4)
    current = Pose(rng.normal(size=3), pin.exp3(rng.normal(size=3)))
    error = np.array([0.01, -0.02, 0.005, 0.1, -0.05, 0.2])
    reference = displace(current, error)
    np.testing.assert_allclose(pose_error(current, reference), error, atol=1e-12)


def test_pose_error_is_in_probe_coordinates():
    reference = Pose(np.zeros(3), np.diag([1.0, -1.0, -1.0]))
    current = Pose(np.array([0.0, 0.0, -0.01]), reference.rotation)  # 1 cm lower = 1 cm along the beam
    np.testing.assert_allclose(pose_error(current, reference), [0, 0, 0.01, 0, 0, 0], atol=1e-15)


def test_quaternion_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(10):
        rotation = pin.exp3(rng.normal(size=3))
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(rotation)), rotation, atol=1e-12)
    np.testing.assert_allclose(quaternion_to_matrix(np.array([0, 0, 0, 2.0])), np.eye(3))
