"""Parameters of ``clinician_node`` (ROS-free): the specs, and the hand, style and area they give.

The node declares exactly these (`us_common.ros.parameters`); ``config/clinician.yaml`` holds
their defaults (a test keeps the two equal). `ClinicianNodeParams.from_values` checks a full set.
The hand's defaults are `clinician.HandParams` (tuned in the closed loop with the admittance
controller, docs/sim.md "Clinician").
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from us_common.parameters import ParameterError, ParameterSpec, check_values

from .clinician import HandParams
from .expert import ExpertStyle
from .scenario import OperationArea

_HAND = HandParams()
_STYLE = ExpertStyle()
_AREA = OperationArea()

# hand.<field> -> (description, unit, low, high); every field of HandParams is a parameter
_HAND_SPECS = {
    "stiffness_n_per_m": ("stiffness of the hand towards the reference, on the surface", "N/m", 0.0, 1.0e5),
    "integral_gain_n_per_m_s": ("integral gain: pushing harder while the probe lags", "N/(m s)", 0.0, 1.0e6),
    "max_force_n": ("largest hand force", "N", 0.1, 50.0),
    "max_integral_force_n": ("largest force of the integral term", "N", 0.0, 50.0),
    "roll_stiffness_nm_per_rad": ("stiffness of the hand about the beam (roll)", "N m/rad", 0.0, 100.0),
    "roll_integral_gain_nm_per_rad_s": ("integral gain about the beam", "N m/(rad s)", 0.0, 1000.0),
    "max_torque_nm": ("largest hand torque about the beam", "N m", 0.0, 5.0),
    "max_integral_torque_nm": ("largest torque of the roll integral term", "N m", 0.0, 5.0),
    "slow_down_error_m": ("tracking error where the person starts to slow down, and where they wait", "m",
                          1.0e-5, 0.05),
    "centred_position_tolerance_m": ("centred: surface distance to the path's end below this", "m", 0.0, 0.01),
    "centred_roll_tolerance_rad": ("centred: roll error below this", "rad", 0.0, 0.5),
    "centred_speed_mps": ("centred: probe speed below this", "m/s", 0.0, 0.05),
    "centred_dwell_s": ("centred: all of it for this long", "s", 0.001, 10.0),
    "settle_timeout_s": ("after the path's duration, fail (timeout) if not centred within this", "s", 0.01, 600.0),
    "prepare_timeout_s": ("fail (controller_not_ready) if the controller is not ready within this", "s", 0.01, 600.0),
    "off_path_error_m": ("fail (off_path) when the probe is this far from the reference", "m", 0.001, 0.1),
    "contact_lost_timeout_s": ("fail (contact_lost) after this long out of contact", "s", 0.001, 60.0),
    "stale_pose_timeout_s": ("fail (stale_pose) after this long without /probe/pose", "s", 0.001, 60.0),
    "speed_filter_time_constant_s": ("low-pass time constant of the probe speed estimate", "s", 0.0, 1.0),
    "max_period_s": ("a longer control period (the node was held up) advances the path by this only", "s",
                     0.001, 1.0),
}


def _hand_spec(name: str) -> ParameterSpec:
    description, unit, low, high = _HAND_SPECS[name]
    default = getattr(_HAND, name)
    length = len(default) if isinstance(default, tuple) else None
    return ParameterSpec(f"hand.{name}", list(default) if length else float(default), description, unit, low, high,
                         length=length)


SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("control_rate_hz", 250.0, "rate of /sim/hand_wrench while guiding (node clock: sim time)", "Hz",
                  10.0, 1000.0),
    ParameterSpec("lockstep", False, "step on each /probe/pose (the sim's state sample) instead of a timer and "
                  "answer it with one /sim/hand_wrench stamped with it, zero when not guiding (the sim's "
                  "lockstep.hand waits for it); control_rate_hz is then the sim's state rate"),
    ParameterSpec("status_rate_hz", 10.0, "rate of /scan/status (also sent at once on a change of state)", "Hz",
                  0.5, 100.0),
    ParameterSpec("start_on_launch", False, "start the demonstration of the first scenario without ~/start"),
    ParameterSpec("seed", 0, "seed of the expert path's variation (with the scenario's content)", "", 0, 2**31 - 1),
    ParameterSpec("set_controller_mode", True, "call controller_mode_service on start (switch to hand guiding)"),
    ParameterSpec("controller_mode_service", "/admittance/set_mode/hand_guiding",
                  "std_srvs/Trigger that puts the admittance controller in hand guiding"),
    ParameterSpec("controller_status_name", "admittance", "name of the controller's /scan/status messages"),
    ParameterSpec("controller_status_timeout_s", 1.0, "controller status older than this counts as unknown", "s",
                  0.01, 60.0),
    ParameterSpec("force_settled_n", 0.3, "ready: contact force within this of the set force, set force no longer "
                  "ramping", "N", 0.01, 5.0),
    ParameterSpec("pose_timeout_s", 0.1, "/probe/pose older than this counts as missing", "s", 0.001, 10.0),
    ParameterSpec("require_image_centred", False, "centred also needs /us/features: seroma visible, "
                  "|centroid_lateral| <= image_centred_tolerance_m"),
    ParameterSpec("image_centred_tolerance_m", 1.0e-3, "lateral centroid tolerance of the image check", "m",
                  0.0, 0.02),
    ParameterSpec("features_timeout_s", 0.5, "/us/features older than this do not show the seroma centred", "s",
                  0.01, 60.0),
    ParameterSpec("expert.duration_s", list(_STYLE.duration_s), "range of the expert path's duration", "s",
                  0.1, 600.0, length=2),
    ParameterSpec("operation_area.center_xy_m", list(_AREA.center_xy_m),
                  "centre of the operation area, world frame (as the sim's)", "m", -2.0, 2.0, length=2),
    *(_hand_spec(f.name) for f in fields(HandParams)),
)


@dataclass(frozen=True)
class ClinicianNodeParams:
    """A checked set of node parameters and the core objects they configure."""

    values: dict
    hand: HandParams
    style: ExpertStyle
    area: OperationArea

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> "ClinicianNodeParams":
        """Check every value (missing names keep their defaults) and build the hand, style and area.

        Raises:
            ParameterError: naming the parameter and the rule it breaks.
        """
        checked = check_values(SPECS, values)
        hand_values = {f.name: checked[f"hand.{f.name}"] for f in fields(HandParams)}
        try:
            hand = HandParams(**hand_values)
        except ValueError as exc:
            name = next((n for n in hand_values if f"HandParams.{n} " in str(exc)), "slow_down_error_m")
            raise ParameterError(f"hand.{name}", str(exc)) from None
        try:
            style = ExpertStyle(duration_s=tuple(checked["expert.duration_s"]))
        except ValueError as exc:
            raise ParameterError("expert.duration_s", str(exc)) from None
        area = OperationArea(center_xy_m=tuple(checked["operation_area.center_xy_m"]), radius_m=_AREA.radius_m,
                             table_z_m=_AREA.table_z_m)
        return cls(checked, hand, style, area)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]
