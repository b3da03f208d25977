"""Parameters of ``sim_node`` (ROS-free): the specs, and the SimConfig and RunnerConfig they give.

The node declares exactly these (`us_common.ros.parameters`), ``config/sim.yaml`` holds their
defaults (a test keeps the two equal), and `SimNodeParams.from_values` checks a full set and
builds the `SimConfig` of the world and the `RunnerConfig` of the runner. ``dynamic`` parameters
may change while the node runs; the scenario selection takes effect at the next ``~/reset``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from us_common.parameters import ParameterSpec, check_values

from .contact_model import ContactParams
from .ultrasound_renderer import RenderParams
from .scenario import OperationArea, Scenario, generate_scenarios, load_scenarios
from .sim_runner import RunnerConfig
from .world import SimConfig


SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("physics_rate_hz", 500.0, "fixed physics step rate", "Hz", 60.0, 5000.0),
    ParameterSpec("state_rate_hz", 250.0, "rate of /clock, /joint_states, /ft/wrench and /probe/pose "
                  "(sim time; rounded to a whole number of physics steps)", "Hz", 1.0, 5000.0),
    ParameterSpec("image_rate_hz", 30.0, "rate of /us/image and the ground truth (sim time)", "Hz", 0.0, 200.0),
    ParameterSpec("real_time_factor", 1.0, "pace the loop at this multiple of real time; 0 = as fast as possible",
                  "", 0.0, 1000.0, dynamic=True),
    ParameterSpec("lockstep.enabled", False, "wait after each state sample for the controller's command and after "
                  "each image for every frame consumer's /sim/frame_done (us_sim_bridge.lockstep); "
                  "real_time_factor then caps the pace"),
    ParameterSpec("lockstep.frame_consumers", "navigator", "comma-separated names whose /sim/frame_done each image "
                  "waits for ('' = none)"),
    ParameterSpec("lockstep.hand", False, "also wait after each state sample for the hand's /sim/hand_wrench "
                  "stamped with it (the clinician with lockstep: true; a hand-guided demonstration)"),
    ParameterSpec("lockstep.timeout_s", 1.0, "wall time a lockstep participant may take before the sim stops "
                  "waiting for it (until it answers again)", "s", 0.01, 60.0),
    ParameterSpec("pause_at_s", -1.0, "hold still once the time since the last reset reaches this; "
                  "-1 = never (a later value lets it go on)", "s", -1.0, 1.0e6, dynamic=True),
    ParameterSpec("image_start_s", 0.0, "the first image of a placement this long after its reset, none before "
                  "(from the next reset on; the scan session's settling needs only its last images)", "s", 0.0,
                  1.0e6, dynamic=True),
    ParameterSpec("reset_clock_grid_s", 0.0, "> 0: each reset starts the clock at the next multiple of this "
                  "(a placement's sim times then do not depend on how long the sim ran before); "
                  "0: one physics step after the previous end", "s", 0.0, 1.0e6),
    ParameterSpec("reset_clock_base_s", 0.0, "no reset starts the clock before this (a power of two that "
                  "reset_clock_grid_s divides keeps every placement's times in one float64 binade)", "s", 0.0, 1.0e9),
    ParameterSpec("clock_offset_s", 0.0, "added to the sim clock (/clock and every stamp); a change makes the "
                  "clock jump by the difference at once (fault injection: a clock step)", "s", -1.0e6, 1.0e6,
                  dynamic=True),
    ParameterSpec("patient_motion.shift_xy_m", [0.0, 0.0], "the phantom's shift from its scenario placement "
                  "(world x, y); a change moves it there at patient_motion.speed_mps (fault injection: the "
                  "patient moves); kept across resets", "m", -0.05, 0.05, length=2, dynamic=True),
    ParameterSpec("patient_motion.turn_rad", 0.0, "the phantom's turn about its vertical axis from its scenario "
                  "placement; reached at patient_motion.angular_speed_radps", "rad", -0.5, 0.5, dynamic=True),
    ParameterSpec("patient_motion.speed_mps", 0.01, "how fast the phantom moves to a new shift", "m/s", 1.0e-4, 1.0,
                  dynamic=True),
    ParameterSpec("patient_motion.angular_speed_radps", 0.17453292519943295, "how fast the phantom turns to a "
                  "new turn", "rad/s", 1.0e-3, 10.0, dynamic=True),
    ParameterSpec("command_timeout_s", 0.1, "no valid velocity command for this long (sim time): zero velocity",
                  "s", 0.001, 10.0),
    ParameterSpec("hand_wrench_timeout_s", 0.1, "no hand wrench message for this long (sim time): the hand lets go",
                  "s", 0.001, 10.0),
    ParameterSpec("scenario_file", "", "scenario file (JSON v1) read at start and on ~/reset; "
                  "'' = draw one with 'seed'", dynamic=True),
    ParameterSpec("scenario_index", 0, "index of the scenario in scenario_file", "", 0, 1_000_000, dynamic=True),
    ParameterSpec("seed", 0, "seed of the random scenario when scenario_file is ''", "", 0, 2**31 - 1, dynamic=True),
    ParameterSpec("start_force_n", 2.0, "static contact force of the start pose (sets its indentation)", "N",
                  0.0, 20.0),
    ParameterSpec("payload_kg", 0.0, "extra mass at the probe face centre", "kg", 0.0, 5.0),
    ParameterSpec("operation_area.center_xy_m", [0.5, 0.0], "centre of the operation area on the table, world frame",
                  "m", -2.0, 2.0, length=2),
    ParameterSpec("operation_area.radius_m", 0.114, "radius of the operation area", "m", 0.0, 1.0),
    ParameterSpec("contact.stiffness_n_per_m_1_5", 3.0e4, "k of the tissue law F = k d^1.5 (1 + c d_dot)",
                  "N/m^1.5", 1.0e2, 1.0e7),
    ParameterSpec("contact.damping_s_per_m", 2.0, "c of the tissue law (Hunt-Crossley damping)", "s/m", 0.0, 100.0),
    ParameterSpec("contact.friction_coefficient", 0.1, "probe-on-gel friction coefficient", "", 0.0, 2.0),
    ParameterSpec("image.gain_db", 0.0, "display gain of the ultrasound image", "dB", -40.0, 40.0),
    ParameterSpec("image.noise_amplitude", 0.02, "electronic noise amplitude, relative to mean tissue", "", 0.0, 1.0),
    ParameterSpec("image.dynamic_range_db", 55.0, "log-compression dynamic range", "dB", 10.0, 100.0),
)


@dataclass(frozen=True)
class SimNodeParams:
    """A checked set of node parameters."""

    values: dict

    @classmethod
    def from_values(cls, values: dict) -> "SimNodeParams":
        """Check every value against its spec (type, length, range); missing names keep their defaults.

        Raises:
            ParameterError: naming the parameter and the rule it breaks.
        """
        return cls(check_values(SPECS, values))

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    @property
    def frame_consumers(self) -> tuple[str, ...]:
        """The lockstep's frame consumers (names, in order)."""
        return tuple(name.strip() for name in self["lockstep.frame_consumers"].split(",") if name.strip())

    @property
    def steps_per_state(self) -> int:
        """Physics steps between state messages (>= 1)."""
        return max(1, round(self["physics_rate_hz"] / self["state_rate_hz"]))

    def runner_config(self) -> RunnerConfig:
        """Timing of the `SimRunner`."""
        return RunnerConfig(steps_per_state=self.steps_per_state, image_rate_hz=float(self["image_rate_hz"]),
                            command_timeout_s=float(self["command_timeout_s"]),
                            hand_wrench_timeout_s=float(self["hand_wrench_timeout_s"]),
                            real_time_factor=float(self["real_time_factor"]),
                            reset_clock_grid_s=float(self["reset_clock_grid_s"]),
                            reset_clock_base_s=float(self["reset_clock_base_s"]))

    def sim_config(self) -> SimConfig:
        """The world's configuration."""
        base = SimConfig()
        return replace(
            base,
            physics_rate_hz=float(self["physics_rate_hz"]),
            start_force_n=float(self["start_force_n"]),
            payload_kg=float(self["payload_kg"]),
            area=OperationArea(center_xy_m=tuple(float(v) for v in self["operation_area.center_xy_m"]),
                               radius_m=float(self["operation_area.radius_m"])),
            contact=ContactParams(stiffness_n_per_m_1_5=float(self["contact.stiffness_n_per_m_1_5"]),
                                  damping_s_per_m=float(self["contact.damping_s_per_m"]),
                                  friction_coefficient=float(self["contact.friction_coefficient"])),
            render=replace(RenderParams(), gain_db=float(self["image.gain_db"]),
                           noise_amplitude=float(self["image.noise_amplitude"]),
                           dynamic_range_db=float(self["image.dynamic_range_db"])),
        )


def scenario_from_params(params: SimNodeParams, area: OperationArea) -> Scenario:
    """The scenario the parameters select: ``scenario_file`` [``scenario_index``], else drawn with ``seed``.

    Args:
        params: the sim node's parameters (``scenario_file``, ``scenario_index``, ``seed``).
        area: the operation area.

    Returns:
        The scenario.

    Raises:
        ValueError: an invalid scenario file or an out-of-range index (naming the problem).
        FileNotFoundError: the scenario file does not exist.
    """
    path = params["scenario_file"]
    if path:
        scenarios = load_scenarios(path, area)
        index = params["scenario_index"]
        if index >= len(scenarios):
            raise ValueError(f"scenario_index {index} is out of range: {path} holds {len(scenarios)} scenarios")
        return scenarios[index]
    seed = params["seed"]
    return generate_scenarios(1, seed, area, prefix=f"seed{seed}_")[0]
