"""The PyBullet world: determinism, start pose, F/T sensor, contact, joint control, bad input."""
import math

import numpy as np
import pytest

from us_sim_bridge.contact_model import indentation_for_force, static_normal_force
from us_sim_bridge.ft_sensor import tool_gravity_reading
from us_common.robot_description import DEFAULT_PROBE
from us_sim_bridge.scenario import OperationArea, Scenario, generate_scenarios
from us_sim_bridge.phantom import rot_z
from us_sim_bridge.world import SimConfig, SimWorld

G = 9.81


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return generate_scenarios(1, 3)[0]


@pytest.fixture(scope="module")
def world(scenario):
    with SimWorld() as w:
        w.reset(scenario)
        yield w


def _lift(world: SimWorld, tilt_rad: float = 0.0, height_m: float = 0.03) -> None:
    """Put the probe in the air above the start pose (tilted by ``tilt_rad`` in polar angle)."""
    st = world.scenario.probe_start
    pose = world.phantom.probe_pose_world(st.polar_rad + tilt_rad, st.azimuth_rad, st.roll_rad, -height_m)
    result = world.solve_ik(pose)
    assert result.converged
    world.teleport(result.q)


def _run(world: SimWorld, steps: int, command=None) -> None:
    for _ in range(steps):
        world.step(np.zeros(7) if command is None else command)


def _tool_gravity(world: SimWorld, payload_kg: float = 0.0) -> np.ndarray:
    mass = DEFAULT_PROBE.tool_mass_kg + payload_kg
    com = np.array(DEFAULT_PROBE.tool_com_in_probe_m) * DEFAULT_PROBE.tool_mass_kg / mass  # payload at the face
    return tool_gravity_reading(mass, com, world.probe_pose_world().rotation)


def _trace(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with SimWorld() as w:
        w.reset(scenario)
        joints, wrenches, images = [], [], []
        for k in range(150):
            t = k * w.dt
            qdot = 0.15 * np.sin(2 * np.pi * np.array([0.5, 0.7, 0.9, 1.1, 1.3, 1.5, 1.7]) * t)
            if k == 50:
                w.apply_hand_wrench([1.0, -2.0, 0.5], [0.0, 0.05, 0.0])
            w.step(qdot)
            joints.append(np.concatenate([w.joint_positions(), w.joint_velocities()]))
            wrenches.append(w.wrench_probe())
            if k % 50 == 49:
                images.append(w.render().image)
        return np.array(joints), np.array(wrenches), np.array(images)


def test_same_scenario_and_commands_give_identical_runs(scenario):
    first, second = _trace(scenario), _trace(scenario)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    assert np.ptp(first[0][:, 0]) > 0  # the run did move


def test_reset_by_seed_is_reproducible():
    with SimWorld() as w:
        a = w.reset(seed=11)
        qa = w.joint_positions()
        b = w.reset(seed=11)
        assert a == b
        np.testing.assert_array_equal(qa, w.joint_positions())
        assert w.reset(seed=12) != a


def test_start_pose_is_in_contact_with_the_start_force(world, scenario):
    world.reset(scenario)
    assert world.time_s == 0.0
    st = scenario.probe_start
    target = world.phantom.probe_pose_world(st.polar_rad, st.azimuth_rad, st.roll_rad,
                                            indentation_for_force(world.config.start_force_n))
    pose = world.probe_pose_world()
    assert np.linalg.norm(pose.position - target.position) < 1e-4
    assert np.allclose(pose.rotation, target.rotation, atol=1e-3)
    contact = world.contact()
    assert contact.in_contact
    assert contact.normal_force_n == pytest.approx(world.config.start_force_n, rel=0.05)
    # the F/T sees the contact: reading minus tool weight is the push along +z_probe
    pushed = world.wrench_probe() - _tool_gravity(world)
    assert pushed[2] == pytest.approx(contact.normal_force_n, rel=0.02)


@pytest.mark.parametrize("payload_kg", [0.0, 0.5])
def test_ft_reads_a_static_payload_within_two_percent(scenario, payload_kg):
    with SimWorld(SimConfig(payload_kg=payload_kg)) as w:
        w.reset(scenario)
        weight = (DEFAULT_PROBE.tool_mass_kg + payload_kg) * G
        for tilt in (0.0, 0.35, 0.7):
            _lift(w, tilt)
            _run(w, 100)
            assert not w.contact().in_contact
            reading = w.wrench_probe()
            expected = _tool_gravity(w, payload_kg)
            assert np.linalg.norm(reading[:3]) == pytest.approx(weight, rel=0.02)
            assert np.linalg.norm(reading[:3] - expected[:3]) < 0.02 * weight
            assert np.linalg.norm(reading[3:] - expected[3:]) < 0.02 * weight * 0.1
            # the robot holds the weight up: the force points up in the world
            up = w.probe_pose_world().rotation @ reading[:3]
            assert up[2] == pytest.approx(weight, rel=0.02)


def test_hand_wrench_is_measured_by_the_sensor(world, scenario):
    world.reset(scenario)
    _lift(world)
    _run(world, 50)
    before = world.wrench_probe()
    force, torque = np.array([3.0, -2.0, 1.0]), np.array([0.1, 0.2, -0.3])
    world.apply_hand_wrench(force, torque)
    _run(world, 20)
    rot = world.probe_pose_world().rotation
    delta = world.wrench_probe() - before
    # the flange balances the hand: the reading changes by minus the hand wrench
    np.testing.assert_allclose(delta[:3], -rot.T @ force, atol=0.02 * np.linalg.norm(force))
    np.testing.assert_allclose(delta[3:], -rot.T @ torque, atol=0.02 * np.linalg.norm(torque))
    world.apply_hand_wrench(np.zeros(3))
    _run(world, 20)
    np.testing.assert_allclose(world.wrench_probe(), before, atol=1e-2)


def test_measured_force_grows_with_indentation(world, scenario):
    world.reset(scenario)
    st = scenario.probe_start
    pushes = []
    for depth in (0.5e-3, 1e-3, 2e-3, 3e-3, 4e-3):
        pose = world.phantom.probe_pose_world(st.polar_rad, st.azimuth_rad, st.roll_rad, depth)
        world.teleport(world.solve_ik(pose).q)
        _run(world, 25)
        assert world.contact().indentation_m == pytest.approx(depth, abs=2e-5)
        push = (world.wrench_probe() - _tool_gravity(world))[2]
        assert push == pytest.approx(static_normal_force(depth), rel=0.03, abs=0.02)
        pushes.append(push)
    assert np.all(np.diff(pushes) > 0)


def test_joint_velocities_are_tracked(world, scenario):
    world.reset(scenario)
    q0 = world.joint_positions()
    command = np.array([0.1, -0.1, 0.1, 0.2, -0.2, 0.3, 0.5])
    _run(world, 250, command)  # 0.5 s
    np.testing.assert_allclose(world.joint_velocities(), command, atol=1e-3)
    moved = world.joint_positions() - q0
    # the first steps ramp up at the acceleration limits, then the joints follow exactly
    np.testing.assert_allclose(moved, command * 0.5, atol=0.01)
    assert np.all(np.sign(moved) == np.sign(command))


def test_joint_limits_and_velocity_limits_are_honoured(world, scenario):
    world.reset(scenario)
    upper, vmax = world.joint_upper_limits, world.joint_velocity_limits
    command = np.zeros(7)
    command[3] = 10.0  # joint 4 towards its upper limit (0 rad), far beyond its velocity limit
    peak = 0.0
    for _ in range(1500):
        world.step(command)
        peak = max(peak, abs(world.joint_velocities()[3]))
        assert world.joint_positions()[3] <= upper[3] + 1e-4
    assert peak <= 1.02 * vmax[3]  # the command is clipped at vmax; the servo overshoots it < 2 %
    assert peak > 0.9 * vmax[3]
    assert world.joint_positions()[3] == pytest.approx(upper[3], abs=1e-3)


def test_bad_commands_are_rejected_without_stepping(world, scenario):
    world.reset(scenario)
    _run(world, 5)
    q, t = world.joint_positions(), world.time_s
    for bad in ([0.0] * 6, [0.0] * 8, [0.0] * 6 + [math.nan], [math.inf] + [0.0] * 6):
        with pytest.raises(ValueError):
            world.step(bad)
    with pytest.raises(ValueError):
        world.apply_hand_wrench([0.0, math.nan, 0.0])
    assert world.time_s == t
    np.testing.assert_array_equal(world.joint_positions(), q)


def test_unreachable_or_invalid_scenario_leaves_the_world_as_it_was(scenario):
    far = OperationArea(center_xy_m=(1.6, 0.0))
    with SimWorld(SimConfig(area=far)) as w:
        with pytest.raises(ValueError, match="outside the robot's workspace"):
            w.reset(scenario)
    with SimWorld() as w:
        w.reset(scenario)
        _run(w, 10)
        q, t = w.joint_positions(), w.time_s
        outside = Scenario("off_table", (0.2, 0.0), 0.0, 0.076, (0.0, 0.0, 0.03), 0.01, scenario.probe_start)
        with pytest.raises(ValueError, match="outside its radius"):
            w.reset(outside)
        assert w.scenario == scenario and w.time_s == t
        np.testing.assert_array_equal(w.joint_positions(), q)
        w.step(np.zeros(7))  # still usable


def test_the_patient_moves_at_its_speed_and_stays_moved_across_resets(scenario):
    with SimWorld() as w:
        w.reset(scenario)
        placed = w.phantom
        seroma0 = placed.seroma_center_world.copy()
        w.move_patient([0.01, 0.0], np.radians(5.0), speed_mps=0.01, angular_speed_radps=np.radians(10.0))
        _run(w, 250)  # 0.5 s: half way along x, the whole turn
        np.testing.assert_allclose(w.patient_offset, [0.005, 0.0, np.radians(5.0)], atol=1e-9)
        _run(w, 300)
        np.testing.assert_allclose(w.patient_offset, [0.01, 0.0, np.radians(5.0)], atol=1e-12)
        np.testing.assert_allclose(w.phantom.base_center_world - placed.base_center_world, [0.01, 0.0, 0.0])
        assert w.phantom.yaw_rad == pytest.approx(placed.yaw_rad + np.radians(5.0))
        turned = rot_z(placed.yaw_rad + np.radians(5.0)) @ placed.seroma_center  # the seroma moved with the patient
        np.testing.assert_allclose(w.phantom.seroma_center_world, placed.base_center_world + [0.01, 0, 0] + turned)
        assert np.linalg.norm(w.phantom.seroma_center_world - seroma0) > 0.005
        w.reset(scenario)
        np.testing.assert_allclose(w.phantom.base_center_world - placed.base_center_world, [0.01, 0.0, 0.0])
        w.move_patient([0.0, 0.0], 0.0)
        _run(w, 1200)
        np.testing.assert_allclose(w.phantom.base_center_world, placed.base_center_world, atol=1e-12)
        with pytest.raises(ValueError):
            w.move_patient([float("nan"), 0.0], 0.0)
        with pytest.raises(ValueError):
            w.move_patient([0.0, 0.0], 0.0, speed_mps=0.0)
