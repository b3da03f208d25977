"""The nodes every robot graph starts with: the sim, perception and the admittance controller.

`usscan record` adds the clinician and the recorder, `usscan scan` / `evaluate` the navigator.
"""
from __future__ import annotations

from pathlib import Path

from .orchestrator import NodeSpec


def robot_graph_specs(scenario_file: Path, real_time_factor: float) -> list[NodeSpec]:
    """sim_node (on the scenario file's first placement), segmentation, confidence and admittance.

    Args:
        scenario_file: the scenario file the sim loads.
        real_time_factor: the sim's pace, a multiple of real time.

    Returns:
        The node specs, in start order.
    """
    return [
        NodeSpec("us_sim_bridge", "sim_node", params_files=["config/sim.yaml"],
                 parameters={"scenario_file": str(scenario_file), "scenario_index": 0,
                             "real_time_factor": real_time_factor}),
        NodeSpec("us_perception", "segmentation_node", params_files=["config/segmentation.yaml"]),
        NodeSpec("us_perception", "confidence_node", params_files=["config/confidence.yaml"]),
        NodeSpec("us_admittance", "admittance_node", params_files=["config/admittance.yaml"]),
    ]
