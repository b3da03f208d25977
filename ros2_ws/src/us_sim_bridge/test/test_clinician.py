"""The simulated clinician's hand law and state machine, on poses made by hand (no physics)."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose
from us_common.parameters import ParameterError, parameter_file_mismatches, read_parameter_file
from us_sim_bridge.clinician import (Clinician, ControllerView, FailReason, HandParams, Phase, controller_view,
                                     image_shows_centred, path_deviation, plan_demonstration, surface_point)
from us_sim_bridge.clinician_params import SPECS, ClinicianNodeParams
from us_sim_bridge.scenario import OperationArea, generate_scenarios

SCENARIO = generate_scenarios(1, seed=11)[0]
READY = ControllerView(ready=True, in_contact=True)
INDENTATION_M = 0.003  # the probe sits this far inside the surface at 5 N
DT = 0.004
CONFIG = Path(__file__).resolve().parents[1] / "config" / "clinician.yaml"


@pytest.fixture()
def plan():
    return plan_demonstration(SCENARIO, seed=0)


def pressed(pose: Pose, depth_m: float = INDENTATION_M) -> Pose:
    """The pose moved ``depth_m`` along its beam (into the tissue)."""
    return Pose(pose.position + depth_m * pose.rotation[:, 2], pose.rotation)


def guiding(plan, params: HandParams = HandParams()) -> tuple[Clinician, float]:
    """A clinician that has just started guiding at t = 0.1 s; returns it and the time."""
    clinician = Clinician(params)
    clinician.load(plan.phantom, plan.path)
    assert clinician.start(0.0) is None
    probe = pressed(clinician.reference_pose(0.0))
    assert clinician.step(0.0, probe, ControllerView(ready=False, in_contact=True)).phase is Phase.PREPARING
    assert clinician.step(0.1, probe, READY).phase is Phase.GUIDING
    return clinician, 0.1


def slid(plan, pose: Pose, distance_m: float, direction: int | np.ndarray = 0) -> Pose:
    """``pose`` rolled over the breast by ``distance_m`` along its axis ``direction`` (0: x, 1: y) or a vector."""
    centre = plan.phantom.base_center_world
    radial = (pose.position - centre) / np.linalg.norm(pose.position - centre)
    tangent = pose.rotation[:, direction] if isinstance(direction, int) else np.asarray(direction, dtype=float)
    axis = np.cross(radial, tangent)  # rolling about it moves the point along the tangent
    spin = Rotation.from_rotvec(distance_m / plan.phantom.radius_m * axis / np.linalg.norm(axis)).as_matrix()
    return Pose(centre + spin @ (pose.position - centre), spin @ pose.rotation)


def test_the_plan_is_the_same_for_the_same_scenario_and_seed():
    a, b, c = plan_demonstration(SCENARIO, 4), plan_demonstration(SCENARIO, 4), plan_demonstration(SCENARIO, 5)
    assert a.path.duration_s == b.path.duration_s
    np.testing.assert_array_equal(a.path.rotations(1.0), b.path.rotations(1.0))
    assert not np.allclose(a.path.rotations(1.0), c.path.rotations(1.0))


def test_the_reference_runs_from_the_scenario_start_to_the_centred_pose(plan):
    clinician = Clinician()
    clinician.load(plan.phantom, plan.path)
    start = SCENARIO.probe_start
    expected = plan.phantom.probe_pose_world(start.polar_rad, start.azimuth_rad, start.roll_rad)
    first = clinician.reference_pose(0.0)
    np.testing.assert_allclose(first.position, expected.position, atol=1e-12)
    np.testing.assert_allclose(first.rotation, expected.rotation, atol=1e-12)
    last = clinician.reference_pose(plan.path.duration_s + 1.0)  # held at the end
    goal = plan.phantom.probe_pose_world(*plan.phantom.centred_probe_angles(), 0.0)
    np.testing.assert_allclose(last.rotation[:, 2], goal.rotation[:, 2], atol=1e-9)


def test_no_hand_force_at_the_reference(plan):
    clinician, t = guiding(plan)
    command = clinician.step(t + DT, pressed(clinician.reference_pose(0.0)), READY)
    assert command.phase is Phase.GUIDING
    assert command.path_error_m == pytest.approx(0.0, abs=1e-9)  # pressed in along the normal: no error
    np.testing.assert_allclose(command.wrench, 0.0, atol=1e-6)


@pytest.mark.parametrize("direction", [0, 1])
def test_the_hand_pulls_towards_the_reference_in_the_surface_plane(plan, direction):
    params = HandParams()
    clinician, t = guiding(plan, params)
    reference = clinician.reference_pose(0.0)
    probe = pressed(slid(plan, reference, 1e-3, direction))
    command = clinician.step(t + DT, probe, READY)
    beam = probe.rotation[:, 2]
    towards = surface_point(plan.phantom.base_center_world, plan.phantom.radius_m, reference.position) - \
        surface_point(plan.phantom.base_center_world, plan.phantom.radius_m, probe.position)
    assert command.path_error_m == pytest.approx(1e-3, rel=1e-3)
    assert command.force_n @ beam == pytest.approx(0.0, abs=1e-9)  # never along the beam: the controller's axis
    assert command.force_n @ towards / np.linalg.norm(towards) == pytest.approx(
        np.linalg.norm(command.force_n), rel=1e-3)
    assert np.linalg.norm(command.force_n) == pytest.approx(params.stiffness_n_per_m * 1e-3, rel=0.01)
    later = clinician.step(t + 2 * DT, probe, READY)  # the probe does not follow: the person pushes harder
    assert np.linalg.norm(later.force_n) > np.linalg.norm(command.force_n)


def test_the_hand_force_and_torque_are_limited(plan):
    params = HandParams(off_path_error_m=0.05)
    clinician, t = guiding(plan, params)
    reference = clinician.reference_pose(0.0)
    far = slid(plan, reference, 0.03)
    rolled = Pose(far.position, far.rotation @ Rotation.from_rotvec([0.0, 0.0, 0.5]).as_matrix())
    for k in range(1, 500):
        command = clinician.step(t + k * DT, pressed(rolled), READY)
        assert np.linalg.norm(command.force_n) <= params.max_force_n + 1e-9
        assert np.linalg.norm(command.torque_nm) <= params.max_torque_nm + 1e-9
    assert np.linalg.norm(command.force_n) == pytest.approx(params.max_force_n)
    assert command.progress == 0.0  # far behind: the person waits for the probe


def test_the_hand_turns_the_probe_about_its_beam_towards_the_reference_roll(plan):
    params = HandParams()
    clinician, t = guiding(plan, params)
    reference = pressed(clinician.reference_pose(0.0))
    probe = Pose(reference.position, reference.rotation @ Rotation.from_rotvec([0.0, 0.0, 0.02]).as_matrix())
    command = clinician.step(t + DT, probe, READY)
    assert command.roll_error_rad == pytest.approx(-0.02, abs=1e-6)
    np.testing.assert_allclose(command.torque_nm, -0.02 * params.roll_stiffness_nm_per_rad * probe.rotation[:, 2],
                               atol=1e-6)
    np.testing.assert_allclose(command.force_n, 0.0, atol=1e-9)


def test_the_pace_follows_the_lag(plan):
    params = HandParams()
    lo, hi = params.slow_down_error_m
    for lag, pace in ((0.5 * lo, 1.0), (0.5 * (lo + hi), 0.5), (1.5 * hi, 0.0)):
        clinician, t = guiding(plan, params)
        probe = pressed(slid(plan, clinician.reference_pose(0.0), lag))
        for k in range(1, 26):
            command = clinician.step(t + k * DT, probe, READY)
        assert command.progress * plan.path.duration_s == pytest.approx(pace * 25 * DT, abs=1e-3), lag


def test_a_probe_stuck_far_behind_is_pushed_harder_and_one_that_moves_is_waited_for(plan):
    params = HandParams()
    hi = params.slow_down_error_m[1]
    lag = 1.3 * hi  # K e alone: 2.7 N, below the gel's static friction at 5 N
    clinician, t = guiding(plan, params)
    reference = clinician.reference_pose(0.0)
    stuck = pressed(slid(plan, reference, lag))
    first = clinician.step(t + DT, stuck, READY)
    for k in range(2, 100):
        command = clinician.step(t + k * DT, stuck, READY)
    assert np.linalg.norm(first.force_n) == pytest.approx(params.stiffness_n_per_m * lag, rel=0.02)
    assert np.linalg.norm(command.force_n) > np.linalg.norm(first.force_n) + 1.0  # the integral grows
    assert command.progress == 0.0  # and the path waits

    clinician, t = guiding(plan, params)
    x, y = reference.rotation[:, 0], reference.rotation[:, 1]
    omega = 5.0  # rad/s: circling the reference at the same lag, 9 mm/s: moving, only behind
    forces = []
    for k in range(1, 100):
        angle = omega * k * DT
        probe = pressed(slid(plan, reference, lag, math.cos(angle) * x + math.sin(angle) * y))
        forces.append(np.linalg.norm(clinician.step(t + k * DT, probe, READY).force_n))
    np.testing.assert_allclose(forces[20:], params.stiffness_n_per_m * lag, rtol=0.02)  # no harder push


def test_a_long_period_advances_the_path_by_the_longest_period_only(plan):
    params = HandParams()
    clinician, t = guiding(plan, params)
    command = clinician.step(t + 1.0, pressed(clinician.reference_pose(0.0)), READY)  # the caller was held up
    assert command.progress * plan.path.duration_s == pytest.approx(params.max_period_s)


def follow_the_path(clinician: Clinician, plan, t: float, **step_kwargs):
    """A perfect probe on the reference (pressed in) until the clinician ends or 3 s past the path."""
    command = None
    while t < plan.path.duration_s + 3.0:
        t += DT
        probe = pressed(clinician.reference_pose(command.progress * plan.path.duration_s if command else 0.0))
        command = clinician.step(t, probe, READY, **step_kwargs)
        if command.phase.final:
            break
    return command, t


def test_centred_after_the_path_once_settled_at_its_end(plan):
    params = HandParams()
    clinician, t = guiding(plan, params)
    command, t_end = follow_the_path(clinician, plan, t)
    assert command.phase is Phase.CENTRED and command.reason is FailReason.NONE
    assert command.progress == pytest.approx(1.0)
    assert command.elapsed_s == pytest.approx(plan.path.duration_s + params.centred_dwell_s, abs=0.1)
    np.testing.assert_allclose(command.wrench, 0.0)  # the hand lets go
    assert clinician.step(t_end + DT, None, READY).phase is Phase.CENTRED  # and stays so
    assert "already centred" in clinician.start(t_end + DT)


def test_not_centred_while_the_image_says_otherwise(plan):
    clinician, t = guiding(plan)
    command, _ = follow_the_path(clinician, plan, t, features_centred=False)
    assert command.phase is Phase.GUIDING


def test_start_needs_a_path_and_a_ready_controller():
    clinician = Clinician(HandParams(prepare_timeout_s=1.0))
    assert clinician.start(0.0) == "no scenario loaded"
    plan = plan_demonstration(SCENARIO)
    clinician.load(plan.phantom, plan.path)
    assert clinician.phase is Phase.IDLE and clinician.step(0.0, None, None).phase is Phase.IDLE
    assert clinician.start(0.0) is None
    assert clinician.start(0.1) == "already preparing"
    probe = pressed(clinician.reference_pose(0.0))
    not_ready = ControllerView(ready=False, in_contact=True)
    assert clinician.step(0.9, probe, not_ready).phase is Phase.PREPARING
    assert clinician.step(0.95, None, READY).phase is Phase.PREPARING  # no pose yet
    command = clinician.step(1.1, probe, not_ready)
    assert command.phase is Phase.FAILED and command.reason is FailReason.CONTROLLER_NOT_READY
    clinician.load(plan.phantom, plan.path)  # a new scenario: idle again
    assert clinician.phase is Phase.IDLE and clinician.start(2.0) is None


def failing(plan, params: HandParams, step) -> FailReason:
    clinician, t = guiding(plan, params)
    command = None
    for k in range(1, 2000):
        command = step(clinician, t + k * DT)
        assert np.all(np.isfinite(command.wrench))
        if command.phase.final:
            np.testing.assert_allclose(command.wrench, 0.0)
            return command.reason
    raise AssertionError(f"did not fail: {command}")


def test_failures(plan):
    params = HandParams(contact_lost_timeout_s=0.2, stale_pose_timeout_s=0.2, settle_timeout_s=0.5)
    at_start = pressed(plan.phantom.pose_in_world.compose(plan.path.poses(0.0)[0]))
    lost = ControllerView(ready=True, in_contact=False)
    faulted = ControllerView(ready=False, in_contact=True, fault="force_limit")
    assert failing(plan, params, lambda c, t: c.step(t, at_start, faulted)) is FailReason.CONTROLLER_FAULT
    assert failing(plan, params, lambda c, t: c.step(t, at_start, lost)) is FailReason.CONTACT_LOST
    assert failing(plan, params, lambda c, t: c.step(t, None, READY)) is FailReason.STALE_POSE
    off = pressed(slid(plan, at_start, 2.0 * params.off_path_error_m))
    assert failing(plan, params, lambda c, t: c.step(t, off, READY)) is FailReason.OFF_PATH
    stuck = pressed(slid(plan, at_start, 0.5 * params.slow_down_error_m[0]))  # never reaches the end
    assert failing(plan, params, lambda c, t: c.step(t, stuck, READY)) is FailReason.TIMEOUT
    clinician, t = guiding(plan, params)
    clinician.stop()
    assert clinician.step(t + DT, at_start, READY).reason is FailReason.STOPPED


def test_brief_contact_loss_is_tolerated(plan):
    params = HandParams(contact_lost_timeout_s=0.2)
    clinician, t = guiding(plan, params)
    probe = pressed(clinician.reference_pose(0.0))
    for k in range(1, 40):  # 0.16 s without contact
        assert clinician.step(t + k * DT, probe, ControllerView(ready=True, in_contact=False)).phase is Phase.GUIDING
    assert clinician.step(t + 40 * DT, probe, READY).phase is Phase.GUIDING


def test_invalid_hand_params_are_refused():
    with pytest.raises(ValueError, match="max_force_n"):
        HandParams(max_force_n=0.0)
    with pytest.raises(ValueError, match="stiffness_n_per_m"):
        HandParams(stiffness_n_per_m=math.nan)
    with pytest.raises(ValueError, match="slow_down_error_m"):
        HandParams(slow_down_error_m=(2e-3, 1e-3))
    assert dataclasses.replace(HandParams(), max_force_n=10.0).max_force_n == 10.0


def test_path_deviation_is_the_surface_distance_to_the_path(plan):
    world = plan.phantom.pose_in_world
    times = np.linspace(0.0, plan.path.duration_s, 7)
    on_path = [pressed(world.compose(p)) for p in plan.path.poses(times)]
    np.testing.assert_allclose(path_deviation(plan.path, plan.phantom, np.array([p.position for p in on_path])),
                               0.0, atol=1e-5)
    # across the direction of motion, at the start: the distance to the path is the offset
    start = on_path[0]
    motion = on_path[1].position - start.position
    across = np.cross(start.rotation[:, 2], motion)
    aside = slid(plan, start, 1e-3, across / np.linalg.norm(across))
    assert path_deviation(plan.path, plan.phantom, aside.position[None])[0] == pytest.approx(1e-3, rel=0.02)


STATUS = {"mode": "hand_guiding", "state": "active", "fault": "none", "contact_force_n": "4.900",
          "force_setpoint_n": "5.000", "in_contact": "true"}


def test_the_controller_is_ready_once_its_set_force_is_steady_and_reached():
    assert controller_view(STATUS, 5.0, 0.3) == ControllerView(ready=True, in_contact=True)
    assert not controller_view(STATUS, None, 0.3).ready  # one status: still ramping, maybe
    assert not controller_view(STATUS, 4.5, 0.3).ready  # the set force is ramping
    assert not controller_view({**STATUS, "contact_force_n": "4.5"}, 5.0, 0.3).ready
    assert not controller_view({**STATUS, "mode": "hold"}, 5.0, 0.3).ready
    assert not controller_view({**STATUS, "state": "taring"}, 5.0, 0.3).ready
    faulted = controller_view({**STATUS, "fault": "force_limit", "in_contact": "false"}, 5.0, 0.3)
    assert faulted == ControllerView(ready=False, in_contact=False, fault="force_limit")
    with pytest.raises(ValueError, match="lacks 'in_contact'"):
        controller_view({k: v for k, v in STATUS.items() if k != "in_contact"}, 5.0, 0.3)
    with pytest.raises(ValueError):
        controller_view({**STATUS, "contact_force_n": "many"}, 5.0, 0.3)


def test_the_image_shows_the_seroma_centred():
    labels = ["area_m2", "centroid_lateral_m", "centroid_depth_m", "visible"]
    assert image_shows_centred([1e-4, 0.5e-3, 0.02, 1.0], labels, 1e-3)
    assert image_shows_centred([1e-4, -0.5e-3, 0.02, 1.0], [], 1e-3)  # unlabelled: the /us/features order
    assert not image_shows_centred([1e-4, 2e-3, 0.02, 1.0], labels, 1e-3)
    assert not image_shows_centred([0.0, 0.0, 0.0, 0.0], labels, 1e-3)  # not visible
    assert image_shows_centred([1.0, 0.0], ["visible", "centroid_lateral_m"], 1e-3)  # by name, any order
    with pytest.raises(ValueError, match="lack 'visible'"):
        image_shows_centred([1e-4, 0.0], ["area_m2", "centroid_lateral_m"], 1e-3)
    with pytest.raises(ValueError, match="3 feature values for 4 labels"):
        image_shows_centred([1e-4, 0.0, 0.02], labels, 1e-3)


def test_node_config_matches_the_specs():
    values = read_parameter_file(CONFIG)
    assert values["use_sim_time"] is True  # the clinician runs on the sim's clock
    assert parameter_file_mismatches(values, SPECS) == []
    params = ClinicianNodeParams.from_values({})
    assert params.hand == HandParams() and params.area == OperationArea()
    assert params.style.duration_s == (4.0, 9.0)


@pytest.mark.parametrize("name, value, message", [
    ("hand.max_force_n", 0.0, "outside"),
    ("hand.slow_down_error_m", [2e-3, 1e-3], "low < high"),
    ("expert.duration_s", [5.0, 1.0], "low <= high"),
    ("control_rate_hz", "fast", "number"),
    ("operation_area.center_xy_m", [0.5], "exactly 2"),
])
def test_bad_node_parameters_name_the_parameter(name, value, message):
    with pytest.raises(ParameterError, match=message) as info:
        ClinicianNodeParams.from_values({name: value})
    assert info.value.name == name
