"""Closed-loop behaviour of the controller on an ideal arm pressing flat elastic tissue (ROS-free)."""
import numpy as np
import pytest

from us_admittance.controller import State
from us_admittance.kinematics import matrix_to_quaternion
from us_admittance.params import AdmittanceParams, ParameterError
from us_admittance.supervisor import Fault

HG = AdmittanceParams(mode="hand_guiding")


def settle(plant, seconds=3.0):
    return plant.run(seconds)


def stream_target(position, rotation):
    quat = matrix_to_quaternion(rotation)

    def each(plant):
        plant.controller.set_target(position, quat, "world", plant.t)

    return each


def test_force_regulated_to_the_setpoint(make_plant):
    plant = make_plant(HG, surface_offset_m=0.002)  # tissue 2 mm below the probe: approach first
    out = settle(plant, 4.0)
    assert out.state is State.ACTIVE and out.in_contact
    assert out.contact_force_n == pytest.approx(5.0, abs=0.02)
    assert plant.indentation() * plant.stiffness == pytest.approx(5.0, abs=0.02)


def test_force_setpoint_ramps_from_the_force_at_activation(make_plant):
    plant = make_plant(HG, surface_offset_m=-0.001)  # starts pressed with 3 N
    setpoints = []
    plant.run(3.0, each=lambda p: setpoints.append(p.controller.force_setpoint.value))
    active = [s for s in setpoints if s > 0]  # 0 until activated (after the tare)
    assert active[0] == pytest.approx(3.0, abs=0.05)
    assert np.max(np.abs(np.diff(active))) <= HG.force_ramp_n_per_s * HG.dt + 1e-12
    assert setpoints[-1] == pytest.approx(5.0)


def test_activation_in_hold_keeps_the_pose(make_plant):
    plant = make_plant(AdmittanceParams(mode="hold"), surface_offset_m=0.0)  # touching, no force
    start = plant.pose.position.copy()
    out = plant.run(1.5)
    assert out.state is State.ACTIVE and not out.in_contact and "contact_lost" in out.limits
    assert np.linalg.norm(plant.pose.position - start) < 1e-9


def test_hold_in_contact_keeps_position_and_regulates_force(make_plant):
    plant = make_plant(AdmittanceParams(mode="hold"), surface_offset_m=-0.001)
    start = plant.pose.position.copy()
    out = plant.run(3.0)
    assert out.contact_force_n == pytest.approx(5.0, abs=0.02)
    moved = plant.pose.position - start
    assert np.linalg.norm(moved[:2]) < 1e-5  # only along the beam (vertical here)


def test_tare_removes_a_small_offset_at_rest(make_plant):
    plant = make_plant(HG, surface_offset_m=0.05, tool_mass_kg=HG.tool_mass_kg + 0.08)  # 0.8 N model error
    out = plant.run(0.2)
    assert out.note.startswith("tared")
    assert abs(out.contact_force_n) < 1e-6


def test_tare_refused_in_contact(make_plant):
    plant = make_plant(HG, surface_offset_m=-0.0015)  # 4.5 N at activation
    out = plant.run(0.2)
    assert out.note.startswith("tare refused")
    assert np.allclose(plant.controller.wrench.bias, 0.0)


def test_force_spike_latches_fault_and_retracts(make_plant):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 3.0)
    plant.surface_z += 0.006  # the tissue moves up 6 mm: ~23 N
    out = plant.run(HG.dt)
    assert out.fault is Fault.FORCE_LIMIT and out.state is State.RETRACTING
    fault_pose = plant.pose
    speeds, states = [], []
    for _ in range(int(4.0 / HG.dt)):
        before = plant.pose.position
        out = plant.run(HG.dt)
        speeds.append(np.linalg.norm(plant.pose.position - before) / HG.dt)
        states.append(out.state)
    moved = plant.pose.position - fault_pose.position
    assert moved @ -fault_pose.probe_axis == pytest.approx(HG.retract_distance_m, abs=2e-4)  # away from tissue
    assert np.linalg.norm(np.cross(moved, fault_pose.probe_axis)) < 5e-4  # along the probe axis
    assert max(speeds) <= HG.retract_speed_mps * 1.01
    assert states[-1] is State.FAULTED and np.all(out.qdot == 0.0)
    assert out.fault is Fault.FORCE_LIMIT  # still latched though the force is gone
    plant.controller.reset()
    out = plant.run(0.5)
    assert out.fault is Fault.NONE and out.state is State.ACTIVE


@pytest.mark.parametrize("starve", ["wrench", "joints"])
def test_stale_input_stops_within_the_watchdog_time(make_plant, starve):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 2.0)
    plant.hand_world[0] = 3.0  # the hand pushes along world x: the probe slides
    out = plant.run(0.5)
    assert np.linalg.norm(out.qdot) > 1e-3
    outputs = []
    for _ in range(int(0.4 / HG.dt)):
        plant.feed(joints=starve != "joints", wrench=starve != "wrench")
        outputs.append((plant.t, plant.controller.step(plant.t)))
        plant.t += HG.dt
    last_valid = outputs[0][0] - HG.dt
    for t, o in outputs:
        if t - last_valid > HG.wrench_timeout_s + 1e-9:
            assert np.all(o.qdot == 0.0) and o.state is State.STOPPED
    assert outputs[-1][1].stale == (("wrench",) if starve == "wrench" else ("joint_states",))
    out = plant.run(0.5)  # input back: re-activated, moving again from zero
    assert out.state is State.ACTIVE and np.linalg.norm(out.qdot) > 1e-3


def test_stale_target_in_tracking_stops(make_plant):
    plant = make_plant(AdmittanceParams(mode="tracking"), surface_offset_m=0.0)
    pose = plant.pose
    plant.run(1.0, each=stream_target(pose.position + np.array([0.03, 0, 0]), pose.rotation))
    out = plant.run(0.3)
    assert out.state is State.STOPPED and out.stale == ("target",) and np.all(out.qdot == 0.0)


@pytest.mark.parametrize("bad", [
    ([0, 0, float("nan"), 0, 0, 0], "probe"), ([0, 0, float("inf"), 0, 0, 0], "probe"),
    ([0, 0, 1.0, 0, 0], "probe"), ([0, 0, 1.0, 0, 0, 0], "world")])
def test_invalid_wrench_stops_at_once_and_is_counted(make_plant, bad):
    plant = make_plant(HG, surface_offset_m=0.0)
    plant.hand_world[0] = 3.0
    settle(plant, 2.0)
    assert plant.controller.set_wrench(np.array(bad[0]), bad[1], plant.t) is not None
    out = plant.controller.step(plant.t)
    assert np.all(out.qdot == 0.0) and out.stale == ("wrench",)
    assert plant.controller.rejected["wrench"] == 1


@pytest.mark.parametrize("names, positions", [
    (["panda_joint1"], [0.0]), ([f"panda_joint{i}" for i in range(1, 8)], [0.0] * 6),
    ([f"panda_joint{i}" for i in range(1, 8)], [0.0] * 6 + [float("nan")])])
def test_invalid_joint_state_stops(make_plant, names, positions):
    plant = make_plant(HG)
    settle(plant, 0.5)
    assert plant.controller.set_joint_state(names, np.array(positions), plant.t) is not None
    out = plant.controller.step(plant.t)
    assert np.all(out.qdot == 0.0) and "joint_states" in out.stale


def test_joint_state_in_any_order_with_extra_joints(make_plant):
    plant = make_plant(HG)
    names = list(reversed(plant.kin.joint_names)) + ["panda_finger_joint1"]
    assert plant.controller.set_joint_state(names, np.append(plant.q[::-1], 0.04), 0.0) is None
    np.testing.assert_allclose(plant.controller._q, plant.q)


def test_nan_inside_the_controller_latches_a_stop(make_plant, monkeypatch):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 1.0)
    real_solve = plant.controller.ik.solve

    def nan_solve(*args):
        result = real_solve(*args)
        return type(result)(result.qdot * np.nan)

    monkeypatch.setattr(plant.controller.ik, "solve", nan_solve)
    out = plant.run(HG.dt)
    assert out.fault is Fault.INTERNAL_NAN and np.all(out.qdot == 0.0)
    monkeypatch.setattr(plant.controller.ik, "solve", real_solve)
    out = plant.run(0.5)
    assert out.state is State.FAULTED and np.all(out.qdot == 0.0)  # stays stopped until reset
    plant.controller.reset()
    assert plant.run(0.5).state is State.ACTIVE


def test_exception_inside_the_controller_latches_a_stop(make_plant, monkeypatch):
    plant = make_plant(HG)
    settle(plant, 0.5)

    def boom(*args):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(plant.controller.ik, "solve", boom)
    out = plant.run(HG.dt)
    assert out.fault is Fault.INTERNAL_ERROR and "singular" in out.fault_detail and np.all(out.qdot == 0.0)


def test_cartesian_speed_and_acceleration_clamps(make_plant):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 2.0)
    plant.hand_world[:3] = [12.0, 0.0, 0.0]  # 12 N / 100 N s/m = 0.12 m/s unclamped
    plant.hand_world[3:] = [0.0, 0.0, 2.0]  # 2 N m about the beam (free in hand guiding): 2 rad/s unclamped
    previous, hits = np.zeros(6), set()
    for _ in range(int(1.0 / HG.dt)):
        before = plant.pose.position
        out = plant.run(HG.dt)
        hits |= set(out.limits)
        assert np.linalg.norm(out.twist_world[:3]) <= HG.max_linear_velocity_mps + 1e-12
        assert np.linalg.norm(out.twist_world[3:]) <= HG.max_angular_velocity_radps + 1e-12
        assert np.linalg.norm(out.twist_world[:3] - previous[:3]) <= HG.max_linear_acceleration_mps2 * HG.dt + 1e-12
        assert np.linalg.norm(out.twist_world[3:] - previous[3:]) <= HG.max_angular_acceleration_radps2 * HG.dt + 1e-12
        assert np.linalg.norm(plant.pose.position - before) / HG.dt <= HG.max_linear_velocity_mps * 1.02
        previous = out.twist_world
    assert {"linear_velocity", "angular_velocity"} <= hits


def test_joint_step_clamp(make_plant):
    params = HG.with_values(max_joint_step_rad=0.0002)
    plant = make_plant(params, surface_offset_m=0.0)
    plant.hand_world[0] = 5.0
    hits = set()
    for _ in range(int(1.5 / params.dt)):
        out = plant.run(params.dt)
        hits |= set(out.limits)
        assert np.max(np.abs(out.qdot)) * params.dt <= 0.0002 + 1e-15
    assert "joint_step" in hits


def test_hand_guiding_moves_under_the_hand_and_stops_when_released(make_plant):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 2.0)
    start = plant.pose.position.copy()
    plant.hand_world[:3] = [0.0, 3.0, 0.0]  # 3 N along world y
    out = plant.run(1.0)
    moved = plant.pose.position - start
    assert moved[1] == pytest.approx((3.0 - HG.deadband_force_n) / HG.free_damping[1] * 1.0, rel=0.05)  # v = F / D
    assert abs(moved[0]) < 1e-3
    assert out.contact_force_n == pytest.approx(5.0, abs=0.3)
    plant.hand_world[:] = 0.0
    plant.run(0.2)
    before = plant.pose.position.copy()
    plant.run(0.2)
    assert np.linalg.norm(plant.pose.position - before) < 1e-4


def test_tracking_reaches_a_target_on_the_surface(make_plant):
    plant = make_plant(AdmittanceParams(mode="tracking"), surface_offset_m=0.0)
    pose = plant.pose
    goal = np.array([pose.position[0] + 0.03, pose.position[1] - 0.02, plant.surface_z])
    out = plant.run(3.0, each=stream_target(goal, pose.rotation))
    err = plant.pose.position - goal
    assert np.linalg.norm(err[:2]) < 5e-4  # in-plane: the spring; along the beam: force regulation
    assert out.contact_force_n == pytest.approx(5.0, abs=0.05)


def test_targets_outside_the_workspace_are_rejected(make_plant):
    plant = make_plant(AdmittanceParams(mode="tracking"))
    rotation = plant.pose.rotation
    why = plant.controller.set_target(np.array([1.2, 0.0, 0.1]), matrix_to_quaternion(rotation), "world", 0.0)
    assert "outside the workspace" in why
    assert "straight down" in plant.controller.set_target(np.array([0.5, 0.0, 0.1]), np.array([0, 0, 0, 1.0]),
                                                          "world", 0.0)
    assert "frame_id" in plant.controller.set_target(plant.pose.position, matrix_to_quaternion(rotation), "probe", 0.0)
    assert plant.controller.set_target(plant.pose.position, np.array([0, 0, 0, 0.0]), "world", 0.0) is not None
    assert plant.controller.rejected["target"] == 4 and plant.controller._target is None


def test_contact_lost_in_tracking_approaches_slowly_and_holds_in_plane(make_plant):
    params = AdmittanceParams(mode="tracking")
    plant = make_plant(params, surface_offset_m=0.01)  # tissue 10 mm below
    pose = plant.pose
    each = stream_target(pose.position + np.array([0.03, 0, 0]), pose.rotation)
    plant.run(0.3, each=each)
    xy = plant.pose.position[:2].copy()
    for _ in range(int(1.0 / params.dt)):
        before = plant.pose.position
        out = plant.run(params.dt, each=each)
        assert not out.in_contact and "contact_lost" in out.limits
        assert (before[2] - plant.pose.position[2]) / params.dt <= params.approach_speed_mps * 1.01
    assert np.linalg.norm(plant.pose.position[:2] - xy) < 2e-5  # only the DLS residual of the approach
    out = plant.run(3.0, each=each)  # contact found: force regulated, target tracked
    assert out.in_contact and out.contact_force_n == pytest.approx(5.0, abs=0.1)


def test_mode_switches_never_make_the_command_jump(make_plant):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 2.0)
    plant.hand_world[0] = 3.0
    plant.run(0.5)
    pose = plant.pose
    each = stream_target(pose.position + np.array([-0.02, 0.02, 0.0]), pose.rotation)
    previous = plant.run(HG.dt, each=each).twist_world
    moving = np.linalg.norm(previous[:3])
    assert moving > 0.01
    for mode in ("hold", "tracking", "hand_guiding", "tracking", "hold"):
        plant.controller.set_mode(mode)
        for _ in range(50):
            out = plant.run(HG.dt, each=each)
            assert out.state is State.ACTIVE
            jump = out.twist_world - previous
            assert np.linalg.norm(jump[:3]) <= HG.max_linear_acceleration_mps2 * HG.dt + 1e-12
            assert np.linalg.norm(jump[3:]) <= HG.max_angular_acceleration_radps2 * HG.dt + 1e-12
            previous = out.twist_world


def test_workspace_boundary_stops_outward_hand_guiding(make_plant):
    plant = make_plant(HG, surface_offset_m=0.0)
    centre = plant.pose.position[:2] - np.array([0.1, 0.0])  # probe 10 cm from the axis
    params = HG.with_values(workspace_center_xy_m=tuple(centre), workspace_radius_m=0.105)
    plant = make_plant(params, surface_offset_m=0.0)
    plant.hand_world[0] = 4.0  # outward
    out = plant.run(3.0)
    assert np.linalg.norm(plant.pose.position[:2] - centre) < 0.105 + 0.002
    assert "workspace" in out.limits


def test_unselected_axes_do_not_move(make_plant):
    params = HG.with_values(selected_axes=(False, True, True, True, True, True))
    plant = make_plant(params, surface_offset_m=0.0)
    settle(plant, 1.0)
    start = plant.pose
    plant.hand_world[:3] = [3.0, 3.0, 0.0]
    plant.run(1.0)
    moved = start.rotation.T @ (plant.pose.position - start.position)
    assert abs(moved[0]) < 1e-4 and abs(moved[1]) > 0.01


def test_desired_force_change_ramps_and_is_validated(make_plant):
    plant = make_plant(HG, surface_offset_m=0.0)
    settle(plant, 2.0)
    plant.controller.set_desired_force(8.0)
    out = plant.run(0.2)
    assert out.force_setpoint_n == pytest.approx(5.0 + HG.force_ramp_n_per_s * 0.2, abs=0.03)
    out = plant.run(3.0)
    assert out.contact_force_n == pytest.approx(8.0, abs=0.05)
    with pytest.raises(ParameterError):
        plant.controller.set_desired_force(25.0)


def test_status_values_name_mode_fault_force_and_limits(make_plant):
    plant = make_plant(HG)
    keys = dict(plant.run(0.5).status_values())
    assert {"mode", "state", "fault", "contact_force_n", "force_setpoint_n", "limits_hit", "stale_inputs"} <= set(keys)
    assert keys["mode"] == "hand_guiding" and keys["fault"] == "none"


def test_clock_going_back_re_activates_at_the_current_pose(make_plant):
    plant = make_plant(AdmittanceParams(mode="hold"), surface_offset_m=0.0)
    settle(plant, 1.0)
    plant.q = plant.q + np.array([0.05, 0, 0, 0, 0, 0, 0])  # the simulator is reset elsewhere...
    plant.t = 0.0  # ...and its clock restarts
    plant.feed()
    out = plant.controller.step(plant.t)
    assert out.state is State.STOPPED and np.all(out.qdot == 0.0) and "clock" in out.note
    start = plant.pose.position.copy()
    plant.run(1.0)
    assert np.linalg.norm(plant.pose.position - start) < 1e-5  # holds the new pose, not the old one


def test_joint_jump_re_activates_at_the_new_pose(make_plant):
    """A simulator reset that keeps the clock running teleports the arm: hold the new pose."""
    plant = make_plant(AdmittanceParams(mode="hold"), surface_offset_m=0.0)
    settle(plant, 1.0)
    plant.q = plant.q + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3])  # probe turned by 0.3 rad at once
    rotation = plant.pose.rotation.copy()
    out = plant.run(1.0)
    assert "jumped" in out.note and out.state is State.ACTIVE
    assert np.linalg.norm(plant.pose.rotation - rotation) < 1e-4  # not turned back to the old pose
