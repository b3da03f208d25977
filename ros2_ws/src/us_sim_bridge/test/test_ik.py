"""Damped least-squares IK: reaches reachable poses within tolerance, reports unreachable ones, keeps limits."""
import math

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from us_common.robot_description import (DEFAULT_PROBE, FLANGE_LINK, PROBE_LINK, REST_POSTURE,
                                         panda_probe_urdf_path)
from us_sim_bridge.ik import IkResult, link_pose, rotation_vector, solve_link_pose

REST = np.array(REST_POSTURE)


class _Arm:
    """The Panda + probe model in its own PyBullet DIRECT client (kinematics only)."""

    def __init__(self, urdf: str) -> None:
        self.client = pb.connect(pb.DIRECT)
        self.body = pb.loadURDF(urdf, useFixedBase=True, physicsClientId=self.client)
        infos = [pb.getJointInfo(self.body, i, physicsClientId=self.client)
                 for i in range(pb.getNumJoints(self.body, physicsClientId=self.client))]
        self.joints = [info[0] for info in infos if info[2] != pb.JOINT_FIXED]
        self.links = {info[12].decode(): info[0] for info in infos}
        self.lower = np.array([infos[j][8] for j in self.joints])
        self.upper = np.array([infos[j][9] for j in self.joints])
        self.probe = self.links[PROBE_LINK]

    def set(self, q) -> None:
        for j, value in zip(self.joints, q):
            pb.resetJointState(self.body, j, float(value), 0.0, physicsClientId=self.client)

    def q(self) -> np.ndarray:
        return np.array([pb.getJointState(self.body, j, physicsClientId=self.client)[0] for j in self.joints])

    def probe_pose_at(self, q) -> tuple[np.ndarray, np.ndarray]:
        self.set(q)
        return link_pose(self.client, self.body, self.probe)

    def solve(self, position, rotation, seeds, lower=None, upper=None, **kwargs) -> IkResult:
        return solve_link_pose(self.client, self.body, self.joints, self.probe, position, rotation,
                               self.lower if lower is None else lower, self.upper if upper is None else upper,
                               seeds, REST, **kwargs)


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    a = _Arm(str(panda_probe_urdf_path(cache_dir=tmp_path_factory.mktemp("urdf"))))
    yield a
    pb.disconnect(a.client)


@pytest.fixture(scope="module")
def seeds(arm):
    return [REST] + list(np.random.default_rng(0).uniform(arm.lower, arm.upper, size=(8, 7)))


def _errors(arm: _Arm, q, position, rotation) -> tuple[float, float]:
    """Position (m) and rotation (rad) error of the probe at ``q`` against a target pose."""
    p, r = arm.probe_pose_at(q)
    return float(np.linalg.norm(position - p)), Rotation.from_matrix(rotation @ r.T).magnitude()


# --- rotation vector ----------------------------------------------------------------------------

def test_rotation_vector_matches_axis_times_angle():
    rng = np.random.default_rng(1)
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(1e-3, math.pi - 1e-3)
        rot = Rotation.from_rotvec(angle * axis).as_matrix()
        np.testing.assert_allclose(rotation_vector(rot), angle * axis, atol=1e-9)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-4])
def test_rotation_vector_of_small_rotations(angle):
    axis = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    rot = Rotation.from_rotvec(angle * axis).as_matrix()
    np.testing.assert_allclose(rotation_vector(rot), angle * axis, atol=1e-12)


@pytest.mark.parametrize("angle", [math.pi, math.pi - 1e-7, math.pi - 1e-5])
def test_rotation_vector_near_half_a_turn_rebuilds_the_rotation(angle):
    axis = np.array([1.0, -2.0, 2.0]) / 3.0  # a negative component: the sign must come out right
    rot = Rotation.from_rotvec(angle * axis).as_matrix()
    v = rotation_vector(rot)
    assert np.linalg.norm(v) == pytest.approx(angle, abs=1e-6)
    np.testing.assert_allclose(Rotation.from_rotvec(v).as_matrix(), rot, atol=1e-5)


# --- link poses -------------------------------------------------------------------------------------

def test_link_pose_is_the_urdf_frame_not_the_centre_of_mass(arm):
    arm.set(REST)
    flange_p, flange_r = link_pose(arm.client, arm.body, arm.links[FLANGE_LINK])
    body_p, body_r = link_pose(arm.client, arm.body, arm.links["probe_body"])
    probe_p, probe_r = link_pose(arm.client, arm.body, arm.probe)
    # probe_body's frame is at the sensor's far face; its centre of mass would be body_length / 2 further
    np.testing.assert_allclose(body_p, flange_p + DEFAULT_PROBE.sensor_length * flange_r[:, 2], atol=1e-6)
    np.testing.assert_allclose(probe_p, flange_p + DEFAULT_PROBE.flange_to_face_m * flange_r[:, 2], atol=1e-6)
    yaw = Rotation.from_euler("z", DEFAULT_PROBE.flange_yaw_rad).as_matrix()
    np.testing.assert_allclose(probe_r, flange_r @ yaw, atol=1e-6)
    np.testing.assert_allclose(body_r, probe_r, atol=1e-6)
    np.testing.assert_allclose(probe_r.T @ probe_r, np.eye(3), atol=1e-6)


# --- solving ------------------------------------------------------------------------------------------

def _reachable_targets(arm: _Arm, count: int = 6) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(q, position, rotation): probe poses of random in-limit configurations."""
    rng = np.random.default_rng(7)
    out = []
    for _ in range(count):
        q = rng.uniform(arm.lower + 0.3, arm.upper - 0.3)
        p, r = arm.probe_pose_at(q)
        out.append((q, p, r))
    return out


def test_reachable_poses_are_reached_within_tolerance(arm, seeds):
    for _, position, rotation in _reachable_targets(arm):
        arm.set(np.zeros(7))
        result = arm.solve(position, rotation, seeds)
        assert result.converged
        assert result.position_error_m <= 1e-4 and result.rotation_error_rad <= 1e-3
        pos_err, rot_err = _errors(arm, result.q, position, rotation)
        assert pos_err == pytest.approx(result.position_error_m, abs=1e-9)  # the report is true
        assert rot_err == pytest.approx(result.rotation_error_rad, abs=1e-6)
        assert np.all(result.q >= arm.lower) and np.all(result.q <= arm.upper)


def test_the_body_is_left_at_the_returned_solution(arm, seeds):
    _, position, rotation = _reachable_targets(arm, 1)[0]
    arm.set(np.zeros(7))
    result = arm.solve(position, rotation, seeds)
    np.testing.assert_allclose(arm.q(), result.q, atol=1e-12)
    p, _ = link_pose(arm.client, arm.body, arm.probe)
    assert np.linalg.norm(p - position) == pytest.approx(result.position_error_m, abs=1e-9)


def test_tighter_tolerances_are_honoured(arm, seeds):
    for _, position, rotation in _reachable_targets(arm, 3):
        result = arm.solve(position, rotation, seeds, position_tol_m=1e-6, rotation_tol_rad=1e-5)
        assert result.converged
        pos_err, rot_err = _errors(arm, result.q, position, rotation)
        assert pos_err <= 1e-6 and rot_err <= 1e-5 + 1e-9


def test_the_first_converging_seed_wins(arm):
    q_target, position, rotation = _reachable_targets(arm, 1)[0]
    from_rest = arm.solve(position, rotation, [REST])
    from_target = arm.solve(position, rotation, [q_target])
    assert from_rest.converged and from_target.converged
    np.testing.assert_allclose(from_target.q, q_target, atol=1e-12)  # an exact seed is kept as is
    assert np.linalg.norm(from_rest.q - q_target) > 0.1  # two different arm postures, same probe pose
    np.testing.assert_array_equal(arm.solve(position, rotation, [REST, q_target]).q, from_rest.q)
    np.testing.assert_array_equal(arm.solve(position, rotation, [q_target, REST]).q, from_target.q)


def test_an_unreachable_pose_is_reported_with_its_residual(arm, seeds):
    position, rotation = np.array([2.0, 0.0, 0.3]), np.eye(3)  # 2 m out: beyond the ~1.1 m reach
    result = arm.solve(position, rotation, seeds)
    assert not result.converged
    assert result.position_error_m > 0.8
    pos_err, rot_err = _errors(arm, result.q, position, rotation)
    assert pos_err == pytest.approx(result.position_error_m, abs=1e-9)
    assert rot_err == pytest.approx(result.rotation_error_rad, abs=1e-6)
    assert np.all(result.q >= arm.lower) and np.all(result.q <= arm.upper)
    # no converged seed: the answer is the smallest residual over all of them
    singles = [arm.solve(position, rotation, [s]) for s in seeds]
    scores = [r.position_error_m + 0.1 * r.rotation_error_rad for r in singles]
    assert result.position_error_m + 0.1 * result.rotation_error_rad == pytest.approx(min(scores), abs=1e-12)


def test_joint_limits_are_kept_even_when_they_make_the_pose_unreachable(arm):
    # a box of +-0.05 rad around the rest posture; the target turns the base by 0.6 rad
    lower, upper = np.maximum(REST - 0.05, arm.lower), np.minimum(REST + 0.05, arm.upper)
    q_target = REST + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    position, rotation = arm.probe_pose_at(q_target)
    result = arm.solve(position, rotation, [REST, arm.upper, arm.lower], lower=lower, upper=upper)
    assert not result.converged
    assert np.all(result.q >= lower) and np.all(result.q <= upper)
    # the same pose with the real limits is reachable
    assert arm.solve(position, rotation, [REST]).converged


def test_seeds_outside_the_limits_are_clipped(arm):
    _, position, rotation = _reachable_targets(arm, 1)[0]
    result = arm.solve(position, rotation, [arm.upper + 1.0], max_iterations=1)
    np.testing.assert_array_equal(result.q, arm.upper)  # the first iterate is the clipped seed


def test_no_seeds_is_a_clear_error(arm):
    position, rotation = arm.probe_pose_at(REST)
    with pytest.raises(ValueError, match="seed"):
        arm.solve(position, rotation, [])
