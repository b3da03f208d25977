"""recorder_node over real topics: every message published during a recording is in the bag, with the
publishers' QoS (best effort bursts too), the latched topics published before the start, the
metadata from the parameters and /sim/scenario; refusals say why; the parameter file matches."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from us_common.parameters import parameter_file_mismatches, read_parameter_file  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.conversions import labelled_array, set_stamp  # noqa: E402
from us_common.ros.testing import TopicProbe  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

from us_demonstrations import FEATURE_LABELS, MOMENT_LABELS, read_bag  # noqa: E402
from us_demonstrations.recorder_node import SPECS  # noqa: E402

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "us_demonstrations" / "config" / "recorder.yaml"
SCENARIO = {"name": "s042", "note": "a test scenario"}
N = 60  # messages per streamed topic (a burst: no pauses)


def test_config_matches_the_specs():
    assert parameter_file_mismatches(read_parameter_file(CONFIG), SPECS) == []


class RecorderProbe(TopicProbe):
    """Plays the graph: the sim's clock, pose, wrench, latched topics; perception's features; statuses."""

    def __init__(self) -> None:
        super().__init__("recorder_test_probe", background=True)
        self.clock = self.publisher(Clock, "/clock", qos.CLOCK)
        self.pose = self.publisher(PoseStamped, "/probe/pose", qos.RELIABLE)
        self.wrench = self.publisher(WrenchStamped, "/ft/wrench", qos.SENSOR)
        self.features = self.publisher(Float32MultiArray, "/us/features", qos.RELIABLE)
        self.moment = self.publisher(Float32MultiArray, "/us/confidence_moment", qos.RELIABLE)
        # two nodes publish /scan/status in the graph (the clinician and the controller): two writers
        self.status = {name: self.publisher(DiagnosticStatus, "/scan/status", qos.RELIABLE)
                       for name in ("clinician", "admittance")}
        self.scenario = self.publisher(String, "/sim/scenario", qos.LATCHED)
        self.info = self.publisher(Float32MultiArray, "/us/image_info", qos.LATCHED)
        self.ns = 1_000_000_000
        self.record(DiagnosticStatus, "/recorder/status", qos.RELIABLE, key="recorder", keep=False)

    def received(self) -> dict[str, int]:
        """The recorder's counts so far, from its ~/status ({} while idle)."""
        status = self.latest("recorder")
        values = {kv.key: kv.value for kv in status.values} if status is not None else {}
        return json.loads(values.get("messages", "{}"))

    def wait_received(self, topic: str, count: int) -> None:
        self.wait_for(lambda: self.received().get(topic, 0) >= count, f"{count} messages on {topic} recorded")

    def tick(self) -> None:
        self.ns += 4_000_000
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.ns, 1_000_000_000)
        self.clock.publish(msg)

    def trigger(self, name: str) -> Trigger.Response:
        return self.call(self.node.create_client(Trigger, name), Trigger.Request())

    def set(self, **values) -> None:
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        results = self.call(self.node.create_client(SetParameters, "/recorder/set_parameters"), request).results
        assert all(r.successful for r in results), [r.reason for r in results]

    def stream(self, count: int) -> None:
        for i in range(count):
            self.tick()
            pose, wrench = PoseStamped(), WrenchStamped()
            pose.header.frame_id, wrench.header.frame_id = "world", "probe"
            set_stamp(pose.header, self.ns)
            set_stamp(wrench.header, self.ns)
            pose.pose.orientation.w = 1.0
            pose.pose.position.x = 0.001 * i
            self.pose.publish(pose)
            self.wrench.publish(wrench)
            self.features.publish(labelled_array(FEATURE_LABELS, [1e-4, 0.001 * i, 0.02, 1.0]))
            self.moment.publish(labelled_array(MOMENT_LABELS, [1e7, 0.1, 0.6]))
            for name, pub in self.status.items():
                pub.publish(DiagnosticStatus(name=name, message="guiding",
                                                     values=[KeyValue(key="centred", value="false")]))


@pytest.fixture
def recorder(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(10 + os.getpid() % 80))
    spec = NodeSpec("us_demonstrations", "recorder_node", params_files=["config/recorder.yaml"],
                    parameters={"out_dir": str(tmp_path / "bags")})
    with Graph([spec], tmp_path / "logs") as graph, RecorderProbe() as probe:
        yield graph, probe
    log = graph.nodes[0].log_path.read_text()
    assert "Traceback" not in log, log


def test_a_recording_holds_every_message_and_the_latched_topics(recorder, tmp_path):
    graph, probe = recorder
    probe.scenario.publish(String(data=json.dumps(SCENARIO)))  # latched, long before the start
    probe.info.publish(labelled_array(("row_spacing_m", "col_spacing_m"), [2e-4, 1.5e-4]))
    assert probe.node.create_client(Trigger, "/recorder/start").wait_for_service(timeout_sec=60)

    no_clock = probe.trigger("/recorder/start")
    assert not no_clock.success and "/clock" in no_clock.message
    probe.tick()
    probe.set(bag_name="demo_a", scenario_index=7, scenario_name="s099", images=False)
    waiting = probe.trigger("/recorder/start")
    assert not waiting.success and waiting.message.startswith("waiting for /sim/scenario 's099'")
    probe.set(scenario_name="s042")
    # the latched scenario reaches the recorder once discovery has matched the two (a moment on a busy
    # machine): until then the start is refused with "waiting for /sim/scenario", as `usscan record` expects
    answers: list = []
    probe.wait_for(lambda: answers.append(probe.trigger("/recorder/start")) or answers[-1].success,
                   "the recorder to start once it holds /sim/scenario 's042'")
    assert all(a.message.startswith("waiting for /sim/scenario 's042'") for a in answers[:-1]), answers
    again = probe.trigger("/recorder/start")
    assert not again.success and "already recording" in again.message

    probe.stream(N)
    for topic, count in (("/probe/pose", N), ("/ft/wrench", N), ("/us/features", N), ("/us/confidence_moment", N),
                         ("/scan/status", 2 * N)):
        probe.wait_received(topic, count)  # in flight until the recorder has taken them
    stopped = probe.trigger("/recorder/stop")
    assert stopped.success, stopped.message
    summary = json.loads(stopped.message)
    assert not probe.trigger("/recorder/stop").success
    graph.check()

    expected = {"/probe/pose": N, "/ft/wrench": N, "/us/features": N, "/scan/status": 2 * N, "/sim/scenario": 1,
                "/us/image_info": 1, "/us/confidence_moment": N, "/joint_states": 0}
    bag = tmp_path / "bags" / "demo_a"
    assert summary["bag"] == str(bag)
    assert summary["recorded"] == expected
    assert summary["published"] == expected and summary["lost"] == {}
    with AnyReader([bag]) as reader:
        counts = {t: info.msgcount for t, info in reader.topics.items()}
        assert counts == expected  # no image topics: images = false
        assert reader.topics["/ft/wrench"].msgtype == "geometry_msgs/msg/WrenchStamped"
        stamps = [s for c, s, _ in reader.messages() if c.topic == "/probe/pose"]
    assert stamps == sorted(stamps) and stamps[0] == 1_000_000_000 + 2 * 4_000_000  # the header stamps (sim time)
    record = read_bag(bag)
    assert record.metadata.scenario_name == "s042" and record.metadata.scenario_index == 7
    assert json.loads(record.metadata.scenario_json) == SCENARIO
    assert record.metadata.recorded_by == "recorder_node" and record.metadata.software_version
    assert json.loads(record.metadata.extra["recorder.published"]) == expected
    assert [s.values["centred"] for s in record.statuses] == ["false"] * (2 * N)

    # a second bag from the same node: the latched topics again, although published only once
    probe.set(bag_name="demo_b", images=True)
    assert probe.trigger("/recorder/start").success
    probe.stream(3)
    probe.wait_received("/scan/status", 6)
    summary = json.loads(probe.trigger("/recorder/stop").message)
    assert summary["recorded"]["/sim/scenario"] == 1 and summary["recorded"]["/us/image_info"] == 1
    assert summary["recorded"]["/probe/pose"] == 3 and summary["recorded"]["/us/image"] == 0
    assert sorted(p.name for p in (tmp_path / "bags").iterdir()) == ["demo_a", "demo_b"]


def test_a_bad_parameter_is_refused(recorder):
    _, probe = recorder
    request = SetParameters.Request(parameters=[Parameter("bag_name", value="../x").to_parameter_msg()])
    result = probe.call(probe.node.create_client(SetParameters, "/recorder/set_parameters"), request).results[0]
    assert not result.successful and "bag_name" in result.reason


@pytest.mark.slow
def test_a_killed_recorder_loses_at_most_the_last_second(recorder, tmp_path):
    from us_demonstrations.bag_writer import PARTIAL_SUFFIX, SEGMENT_S, recover_partial

    graph, probe = recorder
    assert probe.node.create_client(Trigger, "/recorder/start").wait_for_service(timeout_sec=60)
    probe.tick()
    probe.set(bag_name="killed", images=False)
    assert probe.trigger("/recorder/start").success
    ticks = 0
    while ticks < 750:  # 3 s of sim time at 250 Hz, in bursts the publishers' queues hold
        probe.stream(50)
        ticks += 50
        probe.wait_received("/probe/pose", ticks)  # every message is in the recorder, not in flight
    last_ns = probe.ns
    node = graph.nodes[0].process
    node.kill()  # SIGKILL: no cleanup of any kind
    node.wait(timeout=30)
    partial = tmp_path / "bags" / ("killed" + PARTIAL_SUFFIX)
    closed = sorted(s for s in (partial / "segments").iterdir() if (s / "metadata.yaml").is_file())
    assert closed, "no closed segment"
    with AnyReader(closed) as reader:  # what remains, read as it is
        poses = [s for c, s, _ in reader.messages() if c.topic == "/probe/pose"]
    assert poses == sorted(poses) and len(poses) == len(set(poses))
    lost_s = (last_ns - poses[-1]) * 1e-9
    assert lost_s <= SEGMENT_S + 0.01, f"lost {lost_s:.3f} s"  # the segment being written, at most
    recovered = recover_partial(partial)
    with AnyReader([recovered]) as reader:
        assert reader.topics["/probe/pose"].msgcount == len(poses)
