"""Fixtures for the ROS-free tests: the robot model and an ideal kinematic plant with flat tissue.

`FlatTissuePlant` integrates the commanded joint velocities exactly (an ideal velocity-controlled
arm) and produces the F/T reading in the simulator's convention (`us_admittance.wrench_filter`):
``reading = tool_gravity_reading - W_ext`` with ``W_ext`` (environment on probe, probe frame) =
elastic tissue below the plane ``z = surface_z`` (force along world +z, ``stiffness`` N/m times
the indentation) + an optional hand wrench.
"""
from __future__ import annotations

import numpy as np
import pytest

from us_admittance.controller import AdmittanceController, ControlOutput
from us_admittance.kinematics import PandaProbeKinematics
from us_admittance.params import AdmittanceParams
from us_admittance.wrench_filter import tool_gravity_reading

# probe straight down over the operation area, 0.21 m above the table (rad)
Q_DOWN = np.array([0.0, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785])


@pytest.fixture
def q_down() -> np.ndarray:
    """Joint configuration with the probe straight down over the operation area (rad)."""
    return Q_DOWN.copy()


@pytest.fixture(scope="session")
def kinematics() -> PandaProbeKinematics:
    from us_common.robot_description import panda_probe_urdf_path

    return PandaProbeKinematics(panda_probe_urdf_path())


class FlatTissuePlant:
    """Ideal arm + flat elastic tissue + tool weight; drives an `AdmittanceController`."""

    def __init__(self, kinematics: PandaProbeKinematics, params: AdmittanceParams, q0: np.ndarray = Q_DOWN,
                 surface_offset_m: float = 0.0, stiffness_n_per_m: float = 3000.0,
                 tool_mass_kg: float | None = None, tool_com_m: tuple | None = None) -> None:
        self.kin = kinematics
        self.q = np.array(q0, dtype=float)
        self._pose_q, self._pose = None, None
        self.surface_z = self.kin.forward(self.q).position[2] - surface_offset_m
        self.stiffness = stiffness_n_per_m
        self.tool_mass = params.tool_mass_kg if tool_mass_kg is None else tool_mass_kg
        self.tool_com = np.array(params.tool_com_m if tool_com_m is None else tool_com_m)
        self.hand_world = np.zeros(6)  # hand wrench on the probe: force (world) and torque (world)
        self.controller = AdmittanceController(params, kinematics)
        self.t = 0.0
        self.dt = params.dt

    @property
    def pose(self):
        if self._pose_q is None or not np.array_equal(self._pose_q, self.q):
            self._pose_q, self._pose = self.q.copy(), self.kin.forward(self.q)
        return self._pose

    def indentation(self) -> float:
        return max(0.0, self.surface_z - self.pose.position[2])

    def external(self) -> np.ndarray:
        """Wrench tissue + hand exert on the probe (probe frame, about its origin)."""
        pose = self.pose
        r_t = pose.rotation.T
        tissue = np.concatenate([r_t @ np.array([0.0, 0.0, self.stiffness * self.indentation()]), np.zeros(3)])
        return tissue + np.concatenate([r_t @ self.hand_world[:3], r_t @ self.hand_world[3:]])

    def wrench(self) -> np.ndarray:
        """The sensor reading."""
        return tool_gravity_reading(self.pose.rotation, self.tool_mass, self.tool_com) - self.external()

    def feed(self, joints: bool = True, wrench: bool = True) -> None:
        if joints:
            self.controller.set_joint_state(list(self.kin.joint_names), self.q, self.t)
        if wrench:
            self.controller.set_wrench(self.wrench(), "probe", self.t)

    def run(self, seconds: float, joints: bool = True, wrench: bool = True, each=None) -> ControlOutput:
        out = None
        for _ in range(int(round(seconds / self.dt))):
            self.feed(joints, wrench)
            if each is not None:
                each(self)
            out = self.controller.step(self.t)
            self.q = self.q + out.qdot * self.dt
            self.t += self.dt
        return out


@pytest.fixture
def make_plant(kinematics):
    def make(params: AdmittanceParams | None = None, **kwargs) -> FlatTissuePlant:
        return FlatTissuePlant(kinematics, params or AdmittanceParams(), **kwargs)

    return make
