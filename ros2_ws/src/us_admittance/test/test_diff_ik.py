"""Differential IK: converges to a pose, honours joint position and velocity limits, null space."""
import numpy as np
import pinocchio as pin
import pytest

from us_admittance.diff_ik import DifferentialIk, damped_pinv_and_null_projector
from us_admittance.kinematics import Pose
from us_common.robot_description import REST_POSTURE

DT = 0.004


def make_ik(kin, posture_gain=0.0, scale=0.5, margin=0.1):
    return DifferentialIk(kin.lower_limits, kin.upper_limits, kin.velocity_limits * scale, damping=0.02,
                          margin_rad=margin, posture=np.array(REST_POSTURE), posture_gain=posture_gain)


def servo_twist(pose: Pose, goal: Pose, gain: float = 5.0) -> np.ndarray:
    return gain * np.concatenate([goal.position - pose.position, pin.log3(goal.rotation @ pose.rotation.T)])


@pytest.mark.parametrize("offset", [np.array([0.05, -0.08, -0.1]), np.array([-0.1, 0.1, 0.05])])
def test_converges_to_a_pose(kinematics, offset, q_down):
    ik = make_ik(kinematics, posture_gain=0.5)
    q = q_down.copy()
    start = kinematics.forward(q)
    goal = Pose(start.position + offset, pin.exp3(np.array([0.2, -0.1, 0.4])) @ start.rotation)
    for _ in range(2000):
        state = kinematics.evaluate(q)
        result = ik.solve(q, state.jacobian_world, servo_twist(state.pose, goal))
        q = q + result.qdot * DT
    final = kinematics.forward(q)
    assert np.linalg.norm(final.position - goal.position) < 1e-4
    assert np.linalg.norm(pin.log3(goal.rotation.T @ final.rotation)) < 1e-3
    assert np.all(q >= kinematics.lower_limits) and np.all(q <= kinematics.upper_limits)


def test_velocity_limits_scale_uniformly_and_keep_direction(kinematics, q_down):
    ik = make_ik(kinematics, scale=0.1)
    state = kinematics.evaluate(q_down)
    twist = np.array([0.5, 0.2, -0.3, 0, 0, 0])
    result = ik.solve(q_down, state.jacobian_world, twist)
    assert result.velocity_scale < 1.0
    assert np.all(np.abs(result.qdot) <= ik.velocity_limits * (1 + 1e-9))
    achieved = state.jacobian_world @ result.qdot
    cos = achieved[:3] @ twist[:3] / np.linalg.norm(achieved[:3]) / np.linalg.norm(twist[:3])
    assert cos > 0.999


def test_joint_position_limit_is_never_crossed(kinematics, q_down):
    """Spin the probe about its beam: joint 7 runs into its limit, the other joints take over."""
    ik = make_ik(kinematics)
    q = q_down.copy()
    limited_seen = False
    for _ in range(3000):
        state = kinematics.evaluate(q)
        twist = np.concatenate([np.zeros(3), 0.5 * state.pose.probe_axis])
        result = ik.solve(q, state.jacobian_world, twist)
        limited_seen |= 6 in result.position_limited
        q = q + result.qdot * DT
        assert np.all(q <= kinematics.upper_limits) and np.all(q >= kinematics.lower_limits)
    assert limited_seen
    assert kinematics.upper_limits[6] - q[6] < 0.02


def test_starting_beyond_a_limit_only_allows_motion_back(kinematics, q_down):
    ik = make_ik(kinematics)
    q = q_down.copy()
    q[3] = kinematics.upper_limits[3] + 0.01
    lo, hi = ik.position_bounds(q)
    assert hi[3] == 0.0 and lo[3] < 0.0


def test_posture_term_does_not_move_the_probe(kinematics, q_down):
    ik = make_ik(kinematics, posture_gain=2.0)
    ik.posture = q_down + np.array([0.5, 0.0, -0.5, 0.0, 0.3, 0.0, 0.0])  # elbow swivel: has a null-space part
    state = kinematics.evaluate(q_down)
    result = ik.solve(q_down, state.jacobian_world, np.zeros(6))
    assert np.linalg.norm(result.qdot) > 0.01  # the elbow moves towards the posture...
    np.testing.assert_allclose(state.jacobian_world @ result.qdot, 0.0, atol=1e-12)  # ...the probe does not


def test_null_space_projector_and_damped_pinv(kinematics, q_down):
    jac = kinematics.evaluate(q_down).jacobian_world
    pinv, n = damped_pinv_and_null_projector(jac, 0.02)
    np.testing.assert_allclose(jac @ n, 0.0, atol=1e-12)
    np.testing.assert_allclose(n @ n, n, atol=1e-12)
    np.testing.assert_allclose(pinv, jac.T @ np.linalg.inv(jac @ jac.T + 0.02**2 * np.eye(6)), atol=1e-10)
    np.testing.assert_allclose(jac @ damped_pinv_and_null_projector(jac, 1e-6)[0], np.eye(6), atol=1e-6)


def test_damped_pinv_with_fewer_joints_than_task_rows(kinematics, q_down):
    jac = kinematics.evaluate(q_down).jacobian_world[:, :4]  # 6 x 4, as after fixing 3 joints
    pinv, n = damped_pinv_and_null_projector(jac, 0.02)
    np.testing.assert_allclose(pinv, np.linalg.solve(jac.T @ jac + 0.02**2 * np.eye(4), jac.T), atol=1e-10)
    assert n.shape == (4, 4) and np.allclose(n, 0.0)
