"""Supervisor pieces: watchdog, fault latch, workspace, clamps, retraction."""
import numpy as np
import pytest

from us_admittance.kinematics import Pose
from us_admittance.supervisor import (Fault, FaultLatch, Retraction, TwistLimiter, Watchdog, Workspace,
                                      clamp_joint_step, clamp_norm)

DOWN = np.diag([1.0, -1.0, -1.0])
WORKSPACE = Workspace((0.5, 0.0), 0.2, 0.005, 0.4, 1.3)


def test_watchdog_fresh_stale_invalid():
    dog = Watchdog(0.2)
    assert not dog.fresh(0.0)  # never fed
    dog.feed(1.0)
    assert dog.fresh(1.0) and dog.fresh(1.2)
    assert not dog.fresh(1.2001)
    dog.feed(1.3)
    dog.invalidate()
    assert not dog.fresh(1.3)


def test_watchdog_rejects_samples_from_far_in_the_future():
    dog = Watchdog(0.2)
    dog.feed(10.0)
    assert not dog.fresh(5.0)  # the clock went back (sim reset): not fresh


def test_fault_latch_keeps_the_first_fault_until_reset():
    latch = FaultLatch()
    assert latch.trip(Fault.FORCE_LIMIT, "25 N")
    assert not latch.trip(Fault.INTERNAL_NAN, "later")
    assert latch.fault is Fault.FORCE_LIMIT and latch.detail == "25 N"
    latch.reset()
    assert not latch.active


def test_workspace_rejects_targets_outside_or_flipped():
    assert WORKSPACE.target_rejection(Pose(np.array([0.55, 0.05, 0.05]), DOWN)) is None
    assert "outside" in WORKSPACE.target_rejection(Pose(np.array([0.8, 0.0, 0.05]), DOWN))
    assert "outside" in WORKSPACE.target_rejection(Pose(np.array([0.5, 0.0, 0.0]), DOWN))
    assert "outside" in WORKSPACE.target_rejection(Pose(np.array([0.5, 0.0, 0.6]), DOWN))
    assert "straight down" in WORKSPACE.target_rejection(Pose(np.array([0.5, 0.0, 0.1]), np.eye(3)))


def test_workspace_removes_only_outward_velocity_at_the_boundary():
    v, hit = WORKSPACE.limit_velocity(np.array([0.5, 0.0, 0.1]), np.array([0.05, 0.0, -0.01]))
    assert not hit and np.allclose(v, [0.05, 0.0, -0.01])
    v, hit = WORKSPACE.limit_velocity(np.array([0.71, 0.0, 0.1]), np.array([0.05, 0.02, 0.0]))
    assert hit and np.allclose(v, [0.0, 0.02, 0.0])
    v, hit = WORKSPACE.limit_velocity(np.array([0.71, 0.0, 0.1]), np.array([-0.05, 0.02, 0.0]))
    assert not hit  # moving back in is allowed
    v, hit = WORKSPACE.limit_velocity(np.array([0.5, 0.0, 0.004]), np.array([0.0, 0.0, -0.01]))
    assert hit and v[2] == 0.0


def test_clamp_norm_keeps_direction():
    v, hit = clamp_norm(np.array([3.0, 4.0, 0.0]), 1.0)
    assert hit and np.allclose(v, [0.6, 0.8, 0.0])


def test_twist_limiter_clamps_speed_and_acceleration():
    dt = 0.004
    lim = TwistLimiter(0.05, 0.5, 0.5, 5.0, dt)
    out, hits = lim.limit(np.array([1.0, 0, 0, 0, 0, 2.0]), np.zeros(6))
    assert {"linear_velocity", "angular_velocity", "linear_acceleration", "angular_acceleration"} <= hits
    assert np.linalg.norm(out[:3]) == pytest.approx(0.5 * dt)
    assert np.linalg.norm(out[3:]) == pytest.approx(5.0 * dt)
    previous = np.zeros(6)
    for _ in range(200):
        out, _ = lim.limit(np.array([1.0, 0, 0, 0, 0, 2.0]), previous)
        assert np.linalg.norm(out[:3] - previous[:3]) <= 0.5 * dt + 1e-12
        previous = out
    assert np.linalg.norm(out[:3]) == pytest.approx(0.05) and np.linalg.norm(out[3:]) == pytest.approx(0.5)


def test_joint_step_clamp():
    qdot, hit = clamp_joint_step(np.array([2.0, -1.0, 0, 0, 0, 0, 0]), 0.004, 0.004)
    assert hit and np.allclose(qdot, [1.0, -0.5, 0, 0, 0, 0, 0])
    qdot, hit = clamp_joint_step(np.array([0.5, 0, 0, 0, 0, 0, 0]), 0.004, 0.004)
    assert not hit


def test_retraction_goes_up_the_probe_axis_and_stops():
    start = Pose(np.array([0.5, 0.0, 0.05]), DOWN)
    retraction = Retraction(start, 0.02, 0.01, 0.5)
    np.testing.assert_allclose(retraction.goal.position, [0.5, 0.0, 0.07])
    p, dt, speeds = start.position.copy(), 0.004, []
    for _ in range(2000):
        twist = retraction.twist(Pose(p, DOWN))
        speeds.append(np.linalg.norm(twist[:3]))
        p = p + twist[:3] * dt
        if retraction.done:
            break
    assert retraction.done and np.linalg.norm(p - retraction.goal.position) <= Retraction.TOLERANCE_M
    assert max(speeds) <= 0.01 + 1e-12
