"""The nodes every robot graph starts with: the sim, perception and the admittance controller.

`usscan record` adds the clinician and the recorder, `usscan scan` / `evaluate` the navigator.
"""
from __future__ import annotations

from pathlib import Path

from .orchestrator import NodeSpec

#: perception's CPU priority offset: on a loaded machine the control loop keeps its rate (perception
#: drops frames by design; in the lockstep the sim waits for it anyway)
PERCEPTION_NICE = 10
#: lockstep: wall seconds the sim waits for a silent participant before it runs on without it; only a
#: dead or stopped node takes this long (a slow machine's answers take tens of ms), and giving up on a
#: live one would make the run depend on the machine's speed again
LOCKSTEP_TIMEOUT_S = 5.0


def robot_graph_specs(scenario_file: Path, real_time_factor: float,
                      frame_consumers: tuple[str, ...] | None = None,
                      reset_clock_grid_s: float = 0.0, hand: bool = False, reset_clock_base_s: float = 0.0,
                      confidence_rate_hz: float = 0.0) -> list[NodeSpec]:
    """sim_node (on the scenario file's first placement), segmentation, confidence and admittance.

    Args:
        scenario_file: the scenario file the sim loads.
        real_time_factor: the sim's pace, a multiple of real time (with the lockstep: its cap).
        frame_consumers: None: the sim runs on at its pace; else the sim's lockstep
            (`us_sim_bridge.lockstep`) with these nodes' /sim/frame_done after each image, the
            controller's command after each state sample, and perception reporting each frame done.
        reset_clock_grid_s: the sim's ``reset_clock_grid_s`` (0: the clock goes on one step after
            each placement's end).
        reset_clock_base_s: the sim's ``reset_clock_base_s`` (no placement starts before it).
        hand: with the lockstep, the sim also waits for the clinician's hand after each state sample
            (``lockstep.hand``; the clinician runs with ``lockstep: true``).
        confidence_rate_hz: the confidence node's ``max_rate_hz`` (0: it maps every frame).

    Returns:
        The node specs, in start order.
    """
    lockstep = frame_consumers is not None
    sim = {"scenario_file": str(scenario_file), "scenario_index": 0, "real_time_factor": real_time_factor,
           "reset_clock_grid_s": reset_clock_grid_s, "reset_clock_base_s": reset_clock_base_s}
    if lockstep:
        sim |= {"lockstep.enabled": True, "lockstep.frame_consumers": ",".join(frame_consumers),
                "lockstep.timeout_s": LOCKSTEP_TIMEOUT_S, "lockstep.hand": hand}
    return [
        NodeSpec("us_sim_bridge", "sim_node", params_files=["config/sim.yaml"], parameters=sim),
        NodeSpec("us_perception", "segmentation_node", params_files=["config/segmentation.yaml"],
                 parameters={"lockstep": True} if lockstep else {}, nice=PERCEPTION_NICE),
        NodeSpec("us_perception", "confidence_node", params_files=["config/confidence.yaml"],
                 parameters={"max_rate_hz": confidence_rate_hz, **({"lockstep": True} if lockstep else {})},
                 nice=PERCEPTION_NICE),
        NodeSpec("us_admittance", "admittance_node", params_files=["config/admittance.yaml"],
                 # lockstep: its clock is the state samples' stamps, so it needs no /clock (250 callbacks/s less)
                 parameters={"lockstep": True, "use_sim_time": False} if lockstep else {}),
    ]
