"""Every node stops cleanly on SIGINT and on SIGTERM while it is working: exit code 0, a quiet log.

The whole graph runs (sim -> segmentation, confidence; sim <-> admittance), so at the signal the
simulator is stepping, the perception nodes are mapping frames (the confidence node in the
SIGINT case with two worker processes, which get the signal too) and the controller is cycling.
The context-shutdown-while-a-callback-runs case is in us_common/test/test_node_main.py.
"""
from __future__ import annotations

import os
import signal

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.testing import TopicProbe  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
STOP_S = 20.0  # upper bound for a node to stop after the signal


def graph(confidence_parameters: dict) -> list[NodeSpec]:
    return [
        NodeSpec("us_sim_bridge", "sim_node", params_files=["config/sim.yaml"], parameters={"seed": 2}),
        NodeSpec("us_perception", "segmentation_node", params_files=["config/segmentation.yaml"],
                 parameters={"num_threads": 1}),
        NodeSpec("us_perception", "confidence_node", params_files=["config/confidence.yaml"],
                 parameters=confidence_parameters),
        NodeSpec("us_admittance", "admittance_node", params_files=["config/admittance.yaml"]),
    ]


@pytest.mark.parametrize("sig, confidence_parameters", [
    (signal.SIGINT, {"workers": 2, "solver": "cholmod"}),  # a process pool under the node
    (signal.SIGTERM, {}),
], ids=["SIGINT", "SIGTERM"])
def test_every_node_stops_cleanly_while_working(tmp_path, monkeypatch, sig, confidence_parameters):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(20 + (os.getpid() + sig) % 80))
    with Graph(graph(confidence_parameters), tmp_path) as running:
        with TopicProbe("clean_stop_probe", background=True) as probe:
            for msg_type, topic, profile in ((Clock, "/clock", qos.CLOCK), (Image, "/us/mask", qos.SENSOR),
                                             (Image, "/us/confidence", qos.SENSOR),
                                             (DiagnosticStatus, "/scan/status", qos.RELIABLE)):
                probe.record(msg_type, topic, profile, keep=False)
            for topic in ("/clock", "/us/mask", "/us/confidence", "/scan/status"):
                probe.wait_for(lambda t=topic: probe.latest(t) is not None, f"a message on {topic}")
            running.check()  # all alive and working
            for node in running.nodes:
                os.killpg(node.process.pid, sig)
            codes = {node.spec.label: node.process.wait(timeout=STOP_S) for node in running.nodes}
    assert codes == {"sim_node": 0, "segmentation_node": 0, "confidence_node": 0, "admittance_node": 0}
    for node in running.nodes:
        log = node.log_path.read_text()
        assert "Traceback" not in log and "Error" not in log, f"{node.spec.label}:\n{log}"
