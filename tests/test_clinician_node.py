"""sim_node + admittance_node + clinician_node through real topics (inside scripts/isolated).

The three installed executables run as a graph of the orchestrator, each with its shipped
parameter file (the expert path shortened to 4-5 s, no images), in the sim's lockstep with the
controller and the hand (as `usscan record` runs them), so that a loaded machine changes nothing but
the wall time. The test asks the clinician to
demonstrate (~/start) and checks that it ends centred, that the probe path the sim published
follows the expert path within 2 mm, and that a sim reset loads the next scenario (idle). All waits
are for conditions, bounded by a generous wall-clock deadline.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.conversions import pose_from_msg  # noqa: E402
from us_common.ros.testing import TopicProbe  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

from us_sim_bridge.clinician import path_deviation, plan_demonstration  # noqa: E402
from us_sim_bridge.expert import ExpertStyle  # noqa: E402
from us_sim_bridge.scenario import scenario_from_json  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
DURATION_S = (4.0, 5.0)
DEMO_DEADLINE_S = 180.0  # wall time for preparing + guiding on a loaded 2-core machine


class Bench(TopicProbe):
    """Records the clinician's and the controller's statuses, the probe path and the hand."""

    def __init__(self) -> None:
        super().__init__("clinician_node_test", background=True)
        self.record(DiagnosticStatus, "/scan/status", qos.RELIABLE, key="status")
        self.record(PoseStamped, "/probe/pose", qos.RELIABLE, key="pose")
        self.record(WrenchStamped, "/sim/hand_wrench", qos.RELIABLE, key="hand")
        self.record(String, "/sim/scenario", qos.LATCHED, key="scenario", keep=False)
        self.scenario_pub = self.publisher(String, "/sim/scenario", qos.LATCHED)
        self.start = self.node.create_client(Trigger, "/clinician/start")
        self.reset = self.node.create_client(Trigger, "/sim/reset")

    def statuses(self, name: str) -> list[dict[str, str]]:
        return [{"message": m.message, **{kv.key: kv.value for kv in m.values}}
                for m in self.messages("status") if m.name == name]

    def last(self, name: str) -> dict[str, str]:
        found = self.statuses(name)
        return found[-1] if found else {}


@pytest.fixture(scope="module")
def graph_and_bench(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(20 + (os.getpid() + 17) % 80))  # private to this test process
        specs = [
            NodeSpec("us_sim_bridge", "sim_node", params_files=["config/sim.yaml"],
                     parameters={"seed": 3, "image_rate_hz": 0.0, "lockstep.enabled": True,
                                 "lockstep.frame_consumers": "", "lockstep.hand": True, "lockstep.timeout_s": 5.0}),
            NodeSpec("us_admittance", "admittance_node", params_files=["config/admittance.yaml"],
                     parameters={"lockstep": True, "use_sim_time": False}),
            NodeSpec("us_sim_bridge", "clinician_node", params_files=["config/clinician.yaml"],
                     parameters={"expert.duration_s": list(DURATION_S), "lockstep": True}),
        ]
        with Graph(specs, tmp_path_factory.mktemp("clinician_graph")) as graph, Bench() as bench:
            bench.wait_for(lambda: bench.last("clinician").get("state") == "idle", "the clinician idle")
            bench.wait_for(lambda: bench.last("admittance").get("state") == "active", "the controller active")
            bench.wait_for(lambda: bench.latest("scenario") is not None, "the latched /sim/scenario")
            yield graph, bench


def test_a_demonstration_follows_the_expert_path_and_ends_centred(graph_and_bench):
    graph, bench = graph_and_bench
    scenario = scenario_from_json(json.loads(bench.latest("scenario").data), "/sim/scenario")
    assert bench.last("admittance")["mode"] == "hold"  # the shipped default: the clinician switches it
    response = bench.call(bench.start, Trigger.Request())
    assert response.success, response.message
    assert "preparing" in response.message
    bench.wait_for(lambda: bench.last("clinician").get("state") in ("centred", "failed"),
                   "the end of the demonstration", timeout_s=DEMO_DEADLINE_S)
    graph.check()
    end = bench.last("clinician")
    assert end["state"] == "centred", end
    assert end["message"] == "centred" and end["centred"] == "true" and end["reason"] == ""
    assert end["scenario"] == scenario.name
    assert float(end["progress"]) == pytest.approx(1.0)
    assert float(end["max_path_error_mm"]) < 2.0  # tracking error to the reference, as the clinician saw it
    states = [s["state"] for s in bench.statuses("clinician")]
    assert states.index("preparing") < states.index("guiding") < states.index("centred")
    assert all(s["centred"] == "false" for s in bench.statuses("clinician")[:states.index("centred")])
    assert "hand_guiding" in {s["mode"] for s in bench.statuses("admittance")}

    # the probe path the sim published, against the expert path (ground truth of the sim)
    plan = plan_demonstration(scenario, seed=0, style=ExpertStyle(duration_s=DURATION_S))
    positions = np.array([pose_from_msg(m.pose).position for m in bench.messages("pose")])
    deviation = path_deviation(plan.path, plan.phantom, positions)
    assert deviation.max() < 2e-3
    goal = plan.phantom.pose_in_world.compose(plan.path.poses(plan.path.duration_s)[0])
    assert path_deviation(plan.path, plan.phantom, positions[-1:])[0] < 0.5e-3
    assert np.linalg.norm(positions[-1] - goal.position) < 5e-3  # the face pressed ~3 mm in, at the goal

    hands = bench.messages("hand")
    assert hands and all(h.header.frame_id == "world" for h in hands)
    forces = np.array([[h.wrench.force.x, h.wrench.force.y, h.wrench.force.z] for h in hands])
    assert np.linalg.norm(forces, axis=1).max() <= 15.0
    assert np.all(forces[-1] == 0.0)  # the hand let go at the end

    again = bench.call(bench.start, Trigger.Request())
    assert not again.success and "already centred" in again.message


def test_a_sim_reset_loads_the_next_demonstration_and_bad_scenarios_are_ignored(graph_and_bench):
    graph, bench = graph_and_bench
    before = len(bench.statuses("clinician"))
    assert bench.call(bench.reset, Trigger.Request()).success
    bench.wait_for(lambda: any(s["state"] == "idle" for s in bench.statuses("clinician")[before:]),
                   "the clinician idle after the reset")
    bench.scenario_pub.publish(String(data="{not json"))
    bench.scenario_pub.publish(String(data=json.dumps({"name": "x"})))
    count = len(bench.statuses("clinician"))
    bench.wait_for(lambda: len(bench.statuses("clinician")) > count + 3, "statuses after bad scenarios")
    graph.check()  # still alive
    assert bench.last("clinician")["state"] == "idle"
