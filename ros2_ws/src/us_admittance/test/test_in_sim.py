"""The controller in closed loop with the PyBullet simulator, in-process (`us_sim_bridge.world`).

Physics at the world's rate (500 Hz), the controller at 250 Hz: two physics steps per cycle with
the command held, inputs read from the world before each cycle, as the sim node does.
Ground truth (contact force, probe pose) comes from the simulator, not from the controller.
"""
from __future__ import annotations

import numpy as np
import pytest

from us_admittance.controller import AdmittanceController, State
from us_admittance.kinematics import PandaProbeKinematics, matrix_to_quaternion
from us_admittance.params import AdmittanceParams
from us_admittance.supervisor import Fault
from us_admittance.wrench_filter import contact_force, external_wrench, tool_gravity_reading

world_module = pytest.importorskip("us_sim_bridge.world")

pytestmark = pytest.mark.slow
SEED = 3


@pytest.fixture(scope="module")
def world():
    with world_module.SimWorld() as w:
        yield w


@pytest.fixture(scope="module")
def kin():
    from us_common.robot_description import panda_probe_urdf_path

    return PandaProbeKinematics(panda_probe_urdf_path())


class Loop:
    """World + controller; ``run`` advances whole control cycles and records ground truth."""

    def __init__(self, world, kin, params: AdmittanceParams) -> None:
        world.reset(seed=SEED)
        self.world, self.params = world, params
        self.controller = AdmittanceController(params, kin)
        self.steps = int(round(params.dt / world.dt))
        self.names = list(world.joint_names)

    def cycle(self, wrench=True, joints=True, reading=None):
        w, t = self.world, self.world.time_s
        if joints:
            self.controller.set_joint_state(self.names, w.joint_positions(), t)
        if wrench:
            self.controller.set_wrench(w.wrench_probe() if reading is None else reading, "probe", t)
        out = self.controller.step(t)
        for _ in range(self.steps):
            w.step(out.qdot)
        return out

    def run(self, seconds: float, **kwargs):
        record = {"force": [], "position": [], "out": []}
        for _ in range(int(round(seconds / self.params.dt))):
            out = self.cycle(**kwargs)
            record["force"].append(self.world.contact().normal_force_n)
            record["position"].append(self.world.probe_pose_world().position)
            record["out"].append(out)
        return {k: (np.array(v) if k != "out" else v) for k, v in record.items()}


def speed(positions: np.ndarray, dt: float) -> np.ndarray:
    return np.linalg.norm(np.diff(positions, axis=0), axis=1) / dt


def test_sign_convention_of_the_simulated_sensor(world):
    """At rest in the air the reading is the tool's weight; pressed, the external force is -z_probe."""
    world.reset(seed=SEED)
    start = world.scenario.probe_start
    params = AdmittanceParams()
    pressed = world.wrench_probe()
    gravity = tool_gravity_reading(world.probe_pose_world().rotation, params.tool_mass_kg, np.array(params.tool_com_m))
    assert (pressed - gravity)[2] > 1.0  # beyond holding the tool up, the flange pushes it into the tissue
    assert contact_force(external_wrench(pressed, gravity)) == pytest.approx(world.contact().normal_force_n, abs=0.1)
    lifted = world.phantom.probe_pose_world(start.polar_rad, start.azimuth_rad, start.roll_rad, -0.03)
    world.teleport(world.solve_ik(lifted).q)
    for _ in range(50):
        world.step(np.zeros(7))
    rotation = world.probe_pose_world().rotation
    gravity = tool_gravity_reading(rotation, params.tool_mass_kg, np.array(params.tool_com_m))
    np.testing.assert_allclose(external_wrench(world.wrench_probe(), gravity)[:3], 0.0, atol=0.05)


class NoisySensor:
    """The simulated reading plus white noise (N, N m rms), as a real F/T sensor has."""

    def __init__(self, world, force_rms: float, torque_rms: float) -> None:
        self.world, self.rms = world, np.array([force_rms] * 3 + [torque_rms] * 3)
        self.rng = np.random.default_rng(0)

    def reading(self) -> np.ndarray:
        return self.world.wrench_probe() + self.rng.normal(size=6) * self.rms


@pytest.mark.parametrize("mode, noise", [("hold", None), ("hand_guiding", None), ("hand_guiding", (0.2, 0.01))])
def test_steady_contact_force_on_the_phantom(world, kin, mode, noise):
    loop = Loop(world, kin, AdmittanceParams(mode=mode))
    sensor = NoisySensor(world, *noise) if noise else None
    forces, positions = [], []
    for i in range(int(3.0 / loop.params.dt)):
        loop.cycle(reading=sensor.reading() if sensor else None)
        forces.append(world.contact().normal_force_n)  # ground truth normal force of the tissue
        positions.append(world.probe_pose_world().position)
    steady = np.array(forces[int(2.0 / loop.params.dt):])
    assert np.all(np.abs(steady - 5.0) <= 0.5), (steady.min(), steady.max())
    assert abs(steady.mean() - 5.0) < 0.1
    drift = np.linalg.norm(positions[-1] - positions[int(2.0 / loop.params.dt)])
    assert drift < 1e-4  # no creeping in the free axes of hand guiding, with or without noise


def angle_to_surface_normal(world) -> float:
    """Angle (rad) between the beam and the inward normal of the hemisphere under the probe."""
    pose = world.probe_pose_world()
    inward = world.phantom.base_center_world - pose.position
    return float(np.arccos(np.clip(pose.rotation[:, 2] @ inward / np.linalg.norm(inward), -1.0, 1.0)))


@pytest.mark.parametrize("axis", [0, 1])  # along the array (x), along the elevation (y)
def test_hand_guiding_moves_under_the_hand_and_stops_when_released(world, kin, axis):
    loop = Loop(world, kin, AdmittanceParams(mode="hand_guiding"))
    loop.run(1.0)
    pose = world.probe_pose_world()
    world.apply_hand_wrench(3.0 * pose.rotation[:, axis])  # 3 N in the surface plane
    pushed = loop.run(1.0)
    moved = np.linalg.norm(pushed["position"][-1] - pose.position)
    assert moved > 0.02  # about 25 degrees around the 76 mm hemisphere...
    assert angle_to_surface_normal(world) < np.radians(5.0)  # ...and still about normal to its surface
    assert np.all(np.abs(pushed["force"][50:] - 5.0) < 1.0)  # force still regulated while sliding
    world.apply_hand_wrench(np.zeros(3))
    released = loop.run(0.6)
    v = speed(released["position"], loop.params.dt)
    assert np.all(v[int(0.3 / loop.params.dt):] < 1e-3)  # stopped within 0.3 s of the release
    assert np.all(np.abs(released["force"][-50:] - 5.0) < 0.5)
    assert angle_to_surface_normal(world) < np.radians(1.5)  # rolled back onto the normal


def test_tracking_reaches_a_target_on_the_surface(world, kin):
    loop = Loop(world, kin, AdmittanceParams(mode="tracking"))
    start = world.scenario.probe_start
    target = world.phantom.probe_pose_world(start.polar_rad + 0.15, start.azimuth_rad, start.roll_rad + 0.2)
    quat = matrix_to_quaternion(target.rotation)
    for _ in range(int(4.0 / loop.params.dt)):
        loop.controller.set_target(target.position, quat, "world", world.time_s)
        out = loop.cycle()
    assert out.state is State.ACTIVE and out.in_contact
    probe = world.probe_pose_world()
    offset = probe.position - target.position
    beam = target.rotation[:, 2]
    lateral = np.linalg.norm(offset - (offset @ beam) * beam)
    assert lateral < 0.002  # along the beam the force decides: the indentation at 5 N
    assert world.contact().normal_force_n == pytest.approx(5.0, abs=0.5)
    assert np.arccos(np.clip(probe.rotation[:, 2] @ beam, -1, 1)) < 0.03


def test_force_spike_latches_the_fault_and_the_probe_retracts(world, kin):
    loop = Loop(world, kin, AdmittanceParams(mode="hand_guiding"))
    loop.run(1.5)
    axis = world.probe_pose_world().rotation[:, 2]  # the beam, into the tissue
    world.apply_hand_wrench(30.0 * axis)  # someone shoves the probe into the tissue
    spike = loop.run(0.1)
    world.apply_hand_wrench(np.zeros(3))
    trip = next(i for i, o in enumerate(spike["out"]) if o.fault is Fault.FORCE_LIMIT)
    fault_position = spike["position"][trip]
    after = loop.run(3.5)
    outs = after["out"]
    assert all(o.fault is Fault.FORCE_LIMIT for o in outs)
    assert outs[-1].state is State.FAULTED and np.all(outs[-1].qdot == 0.0)
    moved = after["position"][-1] - fault_position
    along = moved @ -axis
    assert along == pytest.approx(loop.params.retract_distance_m, abs=0.003)  # away from the tissue
    assert np.linalg.norm(moved + along * axis) < 0.003
    assert after["force"][-1] == 0.0  # off the tissue
    assert speed(after["position"], loop.params.dt).max() < loop.params.retract_speed_mps * 1.5
    loop.controller.reset()
    back = loop.run(1.0)
    assert back["out"][-1].fault is Fault.NONE and back["out"][-1].state is State.ACTIVE


def test_lost_wrench_stops_motion_within_the_watchdog_time(world, kin):
    loop = Loop(world, kin, AdmittanceParams(mode="hand_guiding"))
    loop.run(1.0)
    world.apply_hand_wrench(3.0 * world.probe_pose_world().rotation[:, 0])
    loop.run(0.5)
    assert np.linalg.norm(world.joint_velocities()) > 1e-3
    starved = loop.run(0.4, wrench=False)
    timeout_cycles = int(round(loop.params.wrench_timeout_s / loop.params.dt))
    assert all(np.all(o.qdot == 0.0) for o in starved["out"][timeout_cycles:])
    v = speed(starved["position"], loop.params.dt)
    assert np.all(v[timeout_cycles + 10:] < 1e-3)  # the arm has stopped (brakes at its joint limits)
    world.apply_hand_wrench(np.zeros(3))


def test_nan_wrench_gives_no_motion(world, kin):
    """NaN from rest: a hand push that would move the probe moves nothing. NaN while sliding: stop."""
    loop = Loop(world, kin, AdmittanceParams(mode="hand_guiding"))
    loop.run(1.0)
    nan = np.full(6, np.nan)
    world.apply_hand_wrench(3.0 * world.probe_pose_world().rotation[:, 0])
    still = loop.run(0.5, reading=nan)
    assert all(np.all(o.qdot == 0.0) for o in still["out"])
    assert np.linalg.norm(still["position"][-1] - still["position"][0]) < 5e-5
    assert loop.controller.rejected["wrench"] == len(still["out"])
    loop.run(0.5)  # valid again: sliding under the hand
    moving = loop.run(0.5, reading=nan)
    assert all(np.all(o.qdot == 0.0) for o in moving["out"])  # from the first NaN sample on
    v = speed(moving["position"], loop.params.dt)
    assert v[0] > 0.01 and np.all(v[25:] < 1e-4)  # braked to a stop within 0.1 s
    world.apply_hand_wrench(np.zeros(3))
