"""The simulated clinician hand-guides the admittance controller on the PyBullet phantom (no ROS).

World + `AdmittanceController` in ``hand_guiding`` + `Clinician`, in-process, as the nodes run
them: physics at 500 Hz, the controller and the hand at 250 Hz (two physics steps per cycle, the
command and the hand wrench held). Ground truth (probe pose, contact force) from the simulator.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from us_admittance.controller import AdmittanceController, ControlOutput, State
from us_admittance.kinematics import PandaProbeKinematics
from us_admittance.params import AdmittanceParams
from us_common.robot_description import panda_probe_urdf_path
from us_sim_bridge.clinician import Clinician, ControllerView, FailReason, HandParams, Phase, path_deviation, \
    plan_demonstration
from us_sim_bridge.scenario import generate_scenarios
from us_sim_bridge.world import SimWorld

pytestmark = pytest.mark.slow
SCENARIOS = generate_scenarios(10, seed=11)
# s001: hesitation; s008: the longest arc (26 mm) with an overshoot; s010: the fastest (4.2 s)
CASES = [SCENARIOS[0], SCENARIOS[7], SCENARIOS[9]]
FORCE_SETTLED_N = 0.3


def controller_view(out: ControlOutput, params: AdmittanceParams) -> ControllerView:
    """What the clinician node reads from the controller's /scan/status."""
    ready = (out.mode.value == "hand_guiding" and out.state is State.ACTIVE
             and out.force_setpoint_n == pytest.approx(params.desired_force_n)
             and abs(out.contact_force_n - params.desired_force_n) < FORCE_SETTLED_N)
    return ControllerView(ready, out.in_contact, "" if out.fault.value == "none" else out.fault.value)


@pytest.fixture(scope="module")
def world():
    with SimWorld() as w:
        yield w


@pytest.fixture(scope="module")
def kinematics():
    return PandaProbeKinematics(panda_probe_urdf_path())


def demonstrate(world, kinematics, scenario, limit_s: float = 20.0, after_s: float = 0.5):
    """Run one demonstration, then ``after_s`` with the hand off; returns the plan, the last command,
    per-cycle records while guiding, and the probe positions (world) at the end and ``after_s`` later."""
    world.reset(scenario)
    params = AdmittanceParams(mode="hand_guiding")
    controller = AdmittanceController(params, kinematics)
    plan = plan_demonstration(scenario, seed=0)
    clinician = Clinician(HandParams())
    clinician.load(plan.phantom, plan.path)
    steps = int(round(params.dt / world.dt))
    names = list(world.joint_names)

    def cycle() -> ControlOutput:
        t = world.time_s
        controller.set_joint_state(names, world.joint_positions(), t)
        controller.set_wrench(world.wrench_probe(), "probe", t)
        return controller.step(t)

    record = {k: [] for k in ("position", "reference", "rotation", "reference_rotation", "force", "hand", "error")}
    command = None
    assert clinician.start(world.time_s) is None
    for _ in range(int(limit_s / params.dt)):
        out = cycle()
        probe = world.probe_pose_world()
        command = clinician.step(world.time_s, probe, controller_view(out, params))
        world.apply_hand_wrench(command.force_n, command.torque_nm)
        for _ in range(steps):
            world.step(out.qdot)
        if command.phase is Phase.GUIDING:
            reference = clinician.reference_pose(command.progress * plan.path.duration_s)
            record["position"].append(probe.position)
            record["rotation"].append(probe.rotation)
            record["reference"].append(reference.position)
            record["reference_rotation"].append(reference.rotation)
            record["force"].append(world.contact().normal_force_n)
            record["hand"].append(np.linalg.norm(command.force_n))
            record["error"].append(command.path_error_m)
        if command.phase.final:
            break
    world.apply_hand_wrench(np.zeros(3))
    end = world.probe_pose_world().position
    for _ in range(int(after_s / params.dt)):
        out = cycle()
        for _ in range(steps):
            world.step(out.qdot)
    return plan, command, {k: np.array(v) for k, v in record.items()}, (end, world.probe_pose_world().position)


@pytest.mark.parametrize("scenario", CASES, ids=[s.name for s in CASES])
def test_the_probe_follows_the_expert_path_within_2_mm(world, kinematics, scenario):
    plan, command, rec, (end, later) = demonstrate(world, kinematics, scenario)
    assert command.phase is Phase.CENTRED, command.reason
    assert command.reason is FailReason.NONE
    # the whole path was followed, in about the expert's time (the dwell at the end is 0.3 s)
    assert command.progress == pytest.approx(1.0)
    assert command.elapsed_s < plan.path.duration_s + 1.0
    # position: tracking error to the reference, and distance to the path, on the breast surface
    assert rec["error"].max() < 2e-3
    assert np.sqrt(np.mean(rec["error"] ** 2)) < 0.5e-3
    assert path_deviation(plan.path, plan.phantom, rec["position"]).max() < 2e-3
    # orientation: the beam stays on the reference's (the surface normal), the roll follows
    beams = np.einsum("ni,ni->n", rec["rotation"][:, :, 2], rec["reference_rotation"][:, :, 2])
    assert np.degrees(np.arccos(np.clip(beams, -1.0, 1.0))).max() < 4.0
    relative = np.einsum("nji,njk->nik", rec["reference_rotation"], rec["rotation"])
    angles = np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    assert np.degrees(angles).max() < 4.0
    # the controller's contact force throughout, a hand force a person applies
    assert np.all(np.abs(rec["force"] - 5.0) < 0.6), (rec["force"].min(), rec["force"].max())
    assert rec["hand"].max() < 5.0
    # ends at the centred pose, and stays there once the hand lets go
    goal = plan.phantom.pose_in_world.compose(plan.path.poses(plan.path.duration_s)[0])
    assert path_deviation(plan.path, plan.phantom, end[None])[0] < 0.5e-3
    inward = plan.phantom.base_center_world - end
    assert math.degrees(math.acos(inward @ goal.rotation[:, 2] / np.linalg.norm(inward))) < 1.0
    assert np.linalg.norm(later - end) < 0.2e-3
