"""The controller's parameters: one validated, immutable dataclass shared by the core and the node.

Every field carries a `us_common.parameters.ParameterSpec` (its ROS parameter name, unit, per-element range, length,
allowed choices, description). The node declares exactly these parameters, with these ranges,
and builds an `AdmittanceParams` from them; the core reads nothing else. `AdmittanceParams`
validates itself on construction (ranges, lengths, cross-field rules) and raises
`ParameterError` naming the parameter, the value and the rule.

Axis order of every 6-vector: probe frame ``[x, y, z, rx, ry, rz]`` (x along the array, z along
the beam into tissue); translational entries in SI (kg, N s/m, N/m), rotational entries in
kg m^2, N m s/rad, N m/rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

from us_common.parameters import ParameterError, ParameterSpec, check_values
from us_common.robot_description import REST_POSTURE

MODES: tuple[str, ...] = ("hand_guiding", "tracking", "hold")
PROBE_AXIS = 2  # index of the probe z axis (beam) in a probe-frame 6-vector


def _p(default: Any, name: str, description: str, unit: str = "", low: float | None = None,
       high: float | None = None, length: int | None = None, choices: tuple[str, ...] | None = None,
       dynamic: bool = False) -> Any:
    spec = ParameterSpec(name, default, description, unit, low, high, length, choices, dynamic)
    return field(default=default, metadata={"spec": spec})


@dataclass(frozen=True)
class AdmittanceParams:
    """All controller parameters (see each field's `ParameterSpec`; defaults = config/admittance.yaml)."""

    mode: str = _p("hold", "mode", "Control mode: hand_guiding (free in the surface plane, force along the "
                   "probe axis), tracking (follow /scan/target_pose), hold (keep the pose).",
                   choices=MODES, dynamic=True)
    control_rate_hz: float = _p(250.0, "control_rate_hz", "Fixed control rate on the ROS (sim) clock.",
                                "Hz", 50.0, 1000.0)
    lockstep: bool = _p(False, "lockstep", "Run one control cycle per /joint_states sample, at its stamp, once "
                        "the /ft/wrench of the same stamp is in (the sim's lockstep; its state rate must be "
                        "control_rate_hz), instead of a timer on the ROS clock.")
    status_rate_hz: float = _p(10.0, "status_rate_hz", "Rate of /scan/status (also sent at once on a "
                               "state or fault change).", "Hz", 0.5, 100.0)
    urdf_path: str = _p("", "robot.urdf_path", "URDF of the arm + probe; empty: the robot description's "
                        "model (us_common.robot_description.panda_probe_urdf_path()).")

    # admittance law  M a + D v + K (x - x_ref) = W_ext - W_set   (probe frame)
    selected_axes: tuple[bool, ...] = _p((True,) * 6, "admittance.selected_axes",
                                         "Probe-frame axes [x y z rx ry rz] that move; unselected ones "
                                         "get zero velocity.", length=6)
    mass: tuple[float, ...] = _p((2.0, 2.0, 0.5, 0.01, 0.01, 0.01), "admittance.mass",
                                 "Virtual mass / inertia per probe axis.", "kg | kg m^2", 1e-3, 100.0, 6)
    damping_ratio: tuple[float, ...] = _p((1.0,) * 6, "admittance.damping_ratio",
                                          "Damping ratio of the axes with stiffness > 0: "
                                          "D = 2 zeta sqrt(M K).", "", 0.1, 5.0, 6)
    free_damping: tuple[float, ...] = _p((100.0, 100.0, 300.0, 0.05, 0.05, 0.3), "admittance.damping",
                                         "Damping of the axes with zero stiffness in the current mode "
                                         "(free and force-regulated axes).", "N s/m | N m s/rad",
                                         0.01, 1e4, 6)
    stiffness: tuple[float, ...] = _p((1000.0, 1000.0, 0.0, 30.0, 30.0, 30.0), "admittance.stiffness",
                                      "Stiffness towards the reference pose in tracking and hold; "
                                      "element 2 (probe z) must be 0: that axis is force-regulated.",
                                      "N/m | N m/rad", 0.0, 1e5, 6)
    hand_guiding_stiffness: tuple[float, ...] = _p((0.0,) * 6, "hand_guiding.stiffness",
                                                   "Stiffness in hand_guiding (0 = free under the hand and the "
                                                   "contact; free rx, ry let the contact torque keep the probe "
                                                   "normal to the surface); element 2 must be 0.",
                                                   "N/m | N m/rad", 0.0, 1e5, 6)

    # force regulation along the probe axis
    desired_force_n: float = _p(5.0, "force.desired_n", "Desired contact force F_d along the probe axis "
                                "(pressing into tissue).", "N", 0.0, 15.0, dynamic=True)
    force_ramp_n_per_s: float = _p(5.0, "force.ramp_rate_n_per_s", "Rate at which the force setpoint "
                                   "moves towards F_d.", "N/s", 0.1, 100.0)
    hard_force_limit_n: float = _p(20.0, "force.hard_limit_n", "Contact force magnitude that latches "
                                   "the force fault (stop, retract, wait for ~/reset).", "N", 1.0, 60.0)
    contact_lost_n: float = _p(0.5, "force.contact_lost_n", "Contact force below which contact counts "
                               "as lost (tracking: in-plane motion stops and the probe approaches at "
                               "force.approach_speed_mps; hold: everything stops; hand_guiding: only the "
                               "approach speed is capped).", "N", 0.05, 10.0)
    approach_speed_mps: float = _p(0.005, "force.approach_speed_mps", "Maximum speed into the tissue "
                                   "while out of contact.", "m/s", 1e-4, 0.05)

    # F/T processing
    filter_time_constant_s: float = _p(0.01, "wrench.filter_time_constant_s", "Time constant of the "
                                       "exponential filter on the wrench (0: off).", "s", 0.0, 1.0)
    deadband_force_n: float = _p(0.2, "wrench.deadband_force_n", "Deadband on the force fed to the "
                                 "admittance law along x and y (not on the force-regulated probe axis).", "N", 0.0, 5.0)
    deadband_torque_nm: float = _p(0.005, "wrench.deadband_torque_nm", "Deadband on the torque fed to "
                                   "the admittance law.", "N m", 0.0, 1.0)
    tare_on_activation: bool = _p(True, "wrench.tare_on_activation", "Average the compensated wrench "
                                  "at rest on activation and subtract it from then on.")
    tare_samples: int = _p(25, "wrench.tare_samples", "Control cycles averaged for the tare.", "", 1, 1000)
    tare_max_force_n: float = _p(1.0, "wrench.tare_max_force_n", "A tare whose force exceeds this is "
                                 "refused (probe in contact, wrong tool model or wrong sign).", "N", 0.0, 10.0)
    tool_mass_kg: float = _p(0.651, "tool.mass_kg", "Mass the F/T sensor carries (everything below its "
                             "measuring joint), removed from the reading.", "kg", 0.0, 5.0)
    tool_com_m: tuple[float, ...] = _p((0.0, 0.0, -0.09447), "tool.com_m", "Centre of gravity of that "
                                       "mass in the probe frame.", "m", -0.5, 0.5, 3)

    # safety
    max_linear_velocity_mps: float = _p(0.05, "safety.max_linear_velocity_mps", "Clamp on the probe's "
                                        "linear speed.", "m/s", 1e-3, 0.25)
    max_angular_velocity_radps: float = _p(0.5, "safety.max_angular_velocity_radps", "Clamp on the "
                                           "probe's angular speed.", "rad/s", 1e-3, 2.0)
    max_linear_acceleration_mps2: float = _p(0.5, "safety.max_linear_acceleration_mps2", "Clamp on the "
                                             "change of the commanded linear velocity.", "m/s^2", 1e-3, 10.0)
    max_angular_acceleration_radps2: float = _p(5.0, "safety.max_angular_acceleration_radps2", "Clamp "
                                                "on the change of the commanded angular velocity.",
                                                "rad/s^2", 1e-3, 50.0)
    max_joint_step_rad: float = _p(0.004, "safety.max_joint_step_rad", "Largest joint displacement one "
                                   "control cycle may command (joint speed / control rate).", "rad", 1e-4, 0.05)
    retract_distance_m: float = _p(0.02, "safety.retract_distance_m", "Distance retracted along -z of "
                                   "the probe (away from tissue) after a force fault.", "m", 0.0, 0.1)
    retract_speed_mps: float = _p(0.01, "safety.retract_speed_mps", "Speed of that retraction.", "m/s",
                                  1e-3, 0.25)

    # watchdogs (sim time since the last valid message)
    wrench_timeout_s: float = _p(0.2, "watchdog.wrench_timeout_s", "Stale wrench -> zero velocity.", "s",
                                 0.005, 5.0)
    joint_state_timeout_s: float = _p(0.2, "watchdog.joint_state_timeout_s", "Stale joint states -> zero "
                                      "velocity.", "s", 0.005, 5.0)
    target_timeout_s: float = _p(0.2, "watchdog.target_timeout_s", "Stale target in tracking -> zero "
                                 "velocity (the navigator must stream its target).", "s", 0.005, 5.0)

    # workspace (world frame): a vertical cylinder over the operation area
    workspace_center_xy_m: tuple[float, ...] = _p((0.5, 0.0), "workspace.center_xy_m", "Axis of the "
                                                  "workspace cylinder in world x, y.", "m", -1.0, 1.0, 2)
    workspace_radius_m: float = _p(0.22, "workspace.radius_m", "Radius of the workspace cylinder.", "m",
                                   0.01, 1.0)
    workspace_z_min_m: float = _p(0.005, "workspace.z_min_m", "Lowest probe position (world z).", "m",
                                  -0.5, 1.0)
    workspace_z_max_m: float = _p(0.40, "workspace.z_max_m", "Highest probe position (world z).", "m",
                                  -0.5, 1.5)
    workspace_max_tilt_rad: float = _p(1.31, "workspace.max_tilt_rad", "Largest angle between the "
                                       "probe axis and world -z accepted in a target.", "rad", 0.0, math.pi)

    # differential IK
    ik_damping: float = _p(0.02, "ik.damping", "Damping lambda of the damped least squares.", "", 1e-5, 1.0)
    joint_velocity_scale: float = _p(0.5, "ik.joint_velocity_scale", "Fraction of the URDF joint "
                                     "velocity limits the IK may use.", "", 0.01, 1.0)
    joint_limit_margin_rad: float = _p(0.1, "ik.joint_limit_margin_rad", "Within this distance of a "
                                       "joint limit the velocity towards it falls linearly to zero.",
                                       "rad", 0.01, 0.5)
    posture: tuple[float, ...] = _p(REST_POSTURE, "ik.posture", "Joint posture the null-space term "
                                    "pulls towards (default: the robot description's rest posture).",
                                    "rad", -3.2, 4.0, 7)
    posture_gain: float = _p(0.2, "ik.posture_gain", "Gain of the null-space posture term (0: off).",
                             "1/s", 0.0, 10.0)

    def __post_init__(self) -> None:
        for f in fields(self):  # checked, ints given for floats stored as floats, arrays as tuples
            object.__setattr__(self, f.name, f.metadata["spec"].check(getattr(self, f.name)))
        self._check_cross_field_rules()

    def _check_cross_field_rules(self) -> None:
        def fail(name: str, message: str) -> None:
            raise ParameterError(name, message)

        for name, k in (("admittance.stiffness", self.stiffness),
                        ("hand_guiding.stiffness", self.hand_guiding_stiffness)):
            if k[PROBE_AXIS] != 0.0:
                fail(name, f"element 2 (probe z) must be 0, the probe axis is force-regulated; got {list(k)}")
        if not self.contact_lost_n < self.desired_force_n < self.hard_force_limit_n:
            fail("force.desired_n", f"must lie between force.contact_lost_n ({self.contact_lost_n}) and "
                 f"force.hard_limit_n ({self.hard_force_limit_n}), got {self.desired_force_n}")
        if self.tare_max_force_n >= self.hard_force_limit_n:
            fail("wrench.tare_max_force_n", f"must be below force.hard_limit_n ({self.hard_force_limit_n})")
        if self.retract_speed_mps > self.max_linear_velocity_mps:
            fail("safety.retract_speed_mps", f"must not exceed safety.max_linear_velocity_mps "
                 f"({self.max_linear_velocity_mps}), got {self.retract_speed_mps}")
        if self.approach_speed_mps > self.max_linear_velocity_mps:
            fail("force.approach_speed_mps", f"must not exceed safety.max_linear_velocity_mps "
                 f"({self.max_linear_velocity_mps}), got {self.approach_speed_mps}")
        if self.workspace_z_min_m >= self.workspace_z_max_m:
            fail("workspace.z_min_m", f"must be below workspace.z_max_m ({self.workspace_z_max_m})")

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return 1.0 / self.control_rate_hz

    def with_values(self, **changes: Any) -> "AdmittanceParams":
        """A validated copy with some fields (by attribute name) changed."""
        return replace(self, **changes)

    def to_ros(self) -> dict[str, Any]:
        """{ROS parameter name: value} (tuples as lists), in declaration order."""
        return {f.metadata["spec"].name: _to_ros_value(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_ros(cls, values: Mapping[str, Any]) -> "AdmittanceParams":
        """Build from {ROS parameter name: value}; missing names keep their defaults.

        Raises:
            ParameterError: an unknown name (a misspelt parameter is a configuration error), or a
                value that breaks its spec or a cross-field rule.
        """
        checked = check_values(ros_specs(), values)
        return cls(**{f.name: checked[f.metadata["spec"].name] for f in fields(cls)})


def specs() -> list[tuple[str, ParameterSpec, Any]]:
    """[(attribute name, spec, default)] of every parameter, in declaration order."""
    return [(f.name, f.metadata["spec"], f.default) for f in fields(AdmittanceParams)]


def ros_specs() -> tuple[ParameterSpec, ...]:
    """The specs alone, in declaration order (what the node declares)."""
    return tuple(f.metadata["spec"] for f in fields(AdmittanceParams))


def _to_ros_value(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
