"""promp_navigator over real topics (inside scripts/isolated).

1. Its parameter file lists exactly its specs' defaults.
2. A fake feed (a TopicProbe publishing probe pose, features, confidence and the controller's
   status, and serving the controller's mode services): the target streams at >= 10 Hz while a scan
   runs, the status goes idle -> scanning -> failed (stopped) -> idle, the controller is switched to
   tracking and back to hold, a controller fault fails the scan, a bad message is survived, a
   method change to a model of the other class is refused.
3. Lockstep: the navigator decides on an image only once segmentation and confidence are both done
   with it, on the pose of the image's time; its target is stamped one latency after the image,
   and it reports the image done on /sim/frame_done.
4. In the full scan graph (sim, perception, admittance, navigator): the navigator killed mid-scan,
   the controller's watchdog stops the arm (/probe/pose stops moving within its 0.2 s of sim time)
   and the orchestrator reports the dead node.
"""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rcl_interfaces.srv import SetParametersAtomically  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Float32MultiArray, Header  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from us_common.geometry import Pose  # noqa: E402
from us_common.parameters import parameter_file_mismatches, read_parameter_file  # noqa: E402
from us_common.ros import frame_done, qos  # noqa: E402
from us_common.ros.conversions import fill_pose, labelled_array  # noqa: E402
from us_common.ros.testing import TopicProbe, wait_for  # noqa: E402
from us_sim_bridge.scenario import generate_scenarios, save_scenarios  # noqa: E402
from usscan.orchestrator import Graph, NodeDied, NodeSpec  # noqa: E402
from usscan.scan.closed_loop import expert_training_set, fit_models  # noqa: E402
from usscan.scan.graph import graph_specs  # noqa: E402
from usscan.scan.session import ScanSession  # noqa: E402

from us_promp_core.navigator_node import FEATURE_LABELS, MOMENT_LABELS, SPECS, confidence_from_msg  # noqa: E402

CONFIG = os.path.join(os.path.dirname(__file__), "..", "ros2_ws", "src", "us_promp_core", "config", "navigator.yaml")
WATCHDOG_S = 0.2  # the admittance's target_timeout_s
START = Pose.from_quaternion((0.5, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0))  # probe pointing down


def test_the_confidence_message_is_read_by_label_with_the_contact_optional():
    five = labelled_array(("uncoupled_right", "moment", "moment_normalised", "mean_confidence", "uncoupled_left"),
                          [0.25, 1e8, 0.1, 0.5, 0.0])
    c = confidence_from_msg(five, 3.0)
    assert (c.stamp_s, c.moment_normalised, c.mean_confidence) == (3.0, pytest.approx(0.1), 0.5)
    assert (c.uncoupled_left, c.uncoupled_right) == (0.0, 0.25) and c.edge_imbalance == -0.25
    old = confidence_from_msg(labelled_array(MOMENT_LABELS, [1e8, 0.1, 0.5]), 1.0)  # a bag of before
    assert (old.uncoupled_left, old.uncoupled_right) == (0.0, 0.0)
    for bad, match in (([1e8, 0.1, 0.5, 1.5, 0.0], "outside"), ([1e8, 0.1, 0.5, float("nan"), 0.0], "non-finite")):
        with pytest.raises(ValueError, match=match):
            confidence_from_msg(labelled_array(MOMENT_LABELS + ("uncoupled_left", "uncoupled_right"), bad), 0.0)


def test_config_matches_the_specs():
    assert parameter_file_mismatches(read_parameter_file(CONFIG), SPECS) == []


class FakeFeed(TopicProbe):
    """Publishes what the sim, perception and controller would; serves the controller's mode services."""

    def __init__(self) -> None:
        super().__init__("navigator_test_feed", background=True)
        self.record(PoseStamped, "/scan/target_pose", qos.RELIABLE, key="target")
        self.record(DiagnosticStatus, "/scan/status", qos.RELIABLE, key="status")
        self.pose_pub = self.publisher(PoseStamped, "/probe/pose", qos.RELIABLE)
        self.features_pub = self.publisher(Float32MultiArray, "/us/features", qos.RELIABLE)
        self.moment_pub = self.publisher(Float32MultiArray, "/us/confidence_moment", qos.RELIABLE)
        self.status_pub = self.publisher(DiagnosticStatus, "/scan/status", qos.RELIABLE)
        self.modes: list[str] = []
        for mode in ("tracking", "hold"):
            self.node.create_service(Trigger, f"/admittance/set_mode/{mode}", self._mode(mode))
        self.start = self.node.create_client(Trigger, "/scan/start")
        self.stop = self.node.create_client(Trigger, "/scan/stop")
        self.reset = self.node.create_client(Trigger, "/navigator/reset")
        self.params = self.node.create_client(SetParametersAtomically, "/navigator/set_parameters_atomically")
        self.fault = "none"
        self.lateral = 0.004
        self.node.create_timer(1.0 / 30.0, self.publish_inputs)

    def _mode(self, mode: str):
        def serve(_request, response):
            self.modes.append(mode)
            response.success, response.message = True, f"mode {mode}"
            return response
        return serve

    def publish_inputs(self) -> None:
        msg = PoseStamped()
        msg.header.frame_id = "world"
        msg.header.stamp = self.node.get_clock().now().to_msg()
        fill_pose(msg.pose, START)
        self.pose_pub.publish(msg)
        self.features_pub.publish(labelled_array(FEATURE_LABELS, [2e-4, self.lateral, 0.02, 1.0]))
        self.moment_pub.publish(labelled_array(MOMENT_LABELS, [1.0, 0.1, 0.6]))
        self.status_pub.publish(DiagnosticStatus(name="admittance", values=[KeyValue(key="fault", value=self.fault)]))

    def navigator(self) -> dict[str, str]:
        found = [m for m in self.messages("status") if m.name == "navigator"]
        return {"message": found[-1].message, **{kv.key: kv.value for kv in found[-1].values}} if found else {}

    def trigger(self, client) -> Trigger.Response:
        return self.call(client, Trigger.Request())

    def set_params(self, **values) -> bool:
        request = SetParametersAtomically.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                              for k, v in values.items()])
        return self.call(self.params, request).result.successful


@pytest.mark.ros
def test_target_rate_states_mode_switching_fault_and_bad_input(tmp_path):
    spec = NodeSpec("us_promp_core", "promp_navigator", params_files=["config/navigator.yaml"],
                    parameters={"use_sim_time": False})
    with Graph([spec], tmp_path) as graph, FakeFeed() as feed:
        feed.wait_for(lambda: feed.navigator().get("state") == "idle", "the navigator idle")
        assert feed.messages("target") == []  # no target while idle

        # started once the navigator has a probe pose (refused before: "no probe pose yet")
        feed.wait_for(lambda: feed.trigger(feed.start).success, "/scan/start to start a scan")
        feed.wait_for(lambda: feed.navigator().get("state") == "scanning", "scanning")
        feed.wait_for(lambda: "tracking" in feed.modes, "the controller switched to tracking")
        feed.wait_for(lambda: len(feed.messages("target")) >= 40, "40 targets")
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in feed.messages("target")])
        assert np.median(np.diff(stamps)) <= 0.1  # >= 10 Hz on the node's clock (the 0.2 s watchdog)
        assert all(m.header.frame_id == "world" for m in feed.messages("target"))
        assert feed.navigator()["method"] == "servo" and "image_latency_s" in feed.navigator()

        # a bad message is logged and ignored
        feed.features_pub.publish(labelled_array(("area_m2", "visible"), [1.0, 1.0]))
        assert not feed.trigger(feed.start).success  # already scanning; and the node is alive
        graph.check()

        feed.trigger(feed.stop)
        feed.wait_for(lambda: feed.navigator().get("reason") == "stopped", "failed (stopped)")
        assert feed.navigator()["state"] == "failed"
        feed.wait_for(lambda: feed.modes[-1:] == ["hold"], "the controller switched to hold")

        feed.trigger(feed.reset)
        feed.wait_for(lambda: feed.navigator().get("state") == "idle", "idle after ~/reset")

        # a controller fault ends a scan as failed (fault), and the controller holds
        assert feed.trigger(feed.start).success
        feed.wait_for(lambda: feed.navigator().get("state") == "scanning", "scanning again")
        feed.fault = "force_limit"
        feed.wait_for(lambda: feed.navigator().get("reason") == "fault", "failed (fault)")
        feed.wait_for(lambda: feed.modes[-1:] == ["hold"], "hold after the fault")
        feed.fault = "none"
        feed.trigger(feed.reset)

        # the method and its model file: checked together, a model of the other class is refused
        arrays, durations = expert_training_set(generate_scenarios(4, seed=1000), seed=2000)
        models = fit_models(arrays, durations)
        models["iprompt"].save(tmp_path / "iprompt.npz")
        assert not feed.set_params(method="interval", model_path="")
        assert not feed.set_params(method="interval", model_path=str(tmp_path / "iprompt.npz"))
        assert feed.set_params(method="iprompt", model_path=str(tmp_path / "iprompt.npz"))
        feed.wait_for(lambda: feed.navigator().get("method") == "iprompt", "the iprompt method")
        graph.check()


def _stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


@pytest.mark.ros
def test_lockstep_decides_once_per_complete_image_on_the_pose_of_its_time():
    """The node's callbacks called in-process (no discovery race): what it publishes, in order."""
    from us_promp_core.navigator_node import NavigatorNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = NavigatorNode(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("lockstep_latency_s", value=0.05),
        Parameter("set_controller_mode", value=False)])
    sent: dict[str, list] = {"done": [], "target": [], "status": []}
    node._done._pub.publish = sent["done"].append
    node.target_pub.publish = sent["target"].append
    node.status_pub.publish = lambda m: sent["status"].append({kv.key: kv.value for kv in m.values})
    try:
        def pose(ns: int, x: float) -> None:
            msg = PoseStamped()
            msg.header.frame_id, msg.header.stamp = "world", _stamp(ns)
            fill_pose(msg.pose, Pose(START.position + np.array([x, 0.0, 0.0]), START.rotation))
            node._on_pose(msg)

        def image(ns: int, confidence_done: bool = True) -> None:
            node._on_features(labelled_array(FEATURE_LABELS, [2e-4, 0.004, 0.02, 1.0]))
            node._on_frame_done(Header(stamp=_stamp(ns), frame_id="segmentation"))
            node._on_confidence(labelled_array(MOMENT_LABELS, [1.0, 0.1, 0.6]))
            if confidence_done:
                node._on_frame_done(Header(stamp=_stamp(ns), frame_id="confidence"))

        image_ns = 1_000_000_000
        for k in range(3):  # poses up to the image's time (x + 1 mm) and one after it (x + 2 mm)
            pose(image_ns - 4_000_000 + k * 4_000_000, 0.001 * k)
        image(image_ns)
        assert [(m.stamp.sec, m.stamp.nanosec, m.frame_id) for m in sent["done"]] == [(1, 0, "navigator")]
        assert float(sent["status"][-1]["time_s"]) == pytest.approx(1.0)

        response = node._on_start(Trigger.Request(), Trigger.Response())
        assert response.success and sent["status"][-1]["state"] == "scanning"
        # the scan starts from the pose of the image's time, not the newest one
        assert sent["target"][-1].pose.position.x == pytest.approx(START.position[0] + 0.001, abs=1e-6)
        image_ns += 33_333_333
        image(image_ns, confidence_done=False)  # incomplete: no decision yet
        assert len(sent["done"]) == 1
        node._on_frame_done(Header(stamp=_stamp(image_ns), frame_id="confidence"))
        assert len(sent["done"]) == 1  # complete, but the pose of its time has not come yet (a loaded machine)
        pose(image_ns + 2_000_000, 0.003)
        assert len(sent["done"]) == 2  # decided on the pose at or before its time: the one before the image
        target = sent["target"][-1]  # takes effect one latency after its image
        assert target.header.stamp.sec * 1_000_000_000 + target.header.stamp.nanosec == image_ns + 50_000_000
        assert float(sent["status"][-1]["image_latency_s"]) == pytest.approx(0.05)  # the fixed latency, not 0
        node._on_frame_done(Header(stamp=_stamp(image_ns), frame_id="segmentation"))  # a repeat: nothing new
        assert len(sent["done"]) == 2
        # an image stamped far after the node's clock (a broken source) is refused: it would hold back
        # every later decision until the clock got there
        future_ns = image_ns + 10**10  # 10 s after the newest pose (the node's clock in the lockstep)
        image(future_ns)
        assert len(sent["done"]) == 2
        pose(image_ns + 40_000_000, 0.004)
        image_ns += 33_333_333
        image(image_ns)
        assert len(sent["done"]) == 3
        # no image for 0.1 s of pose time (a broken perception): the core steps on the poses alone,
        # every 1 / publish_rate_hz (20 Hz) of pose time, so the staleness rules run on sim time
        before = len(sent["status"])
        for k in range(1, 101):
            pose(image_ns + k * 4_000_000, 0.004)
        times = np.array([float(s["time_s"]) for s in sent["status"][before:]])
        assert times[0] == pytest.approx(image_ns * 1e-9 + 0.1, abs=0.005)
        np.testing.assert_allclose(np.diff(times), 0.05, atol=0.0045)
        assert len(times) == 6 and len(sent["done"]) == 3  # 0.1 .. 0.4 s in steps of 52 ms (4 ms poses)
    finally:
        node.destroy_node()
        context.try_shutdown()


@pytest.mark.ros
@pytest.mark.slow
def test_killing_the_navigator_mid_scan_stops_the_arm_and_is_reported(tmp_path):
    save_scenarios(tmp_path / "scenarios.json", generate_scenarios(2, seed=7000))
    with Graph(graph_specs(tmp_path / "scenarios.json"), tmp_path / "logs") as graph, \
            ScanSession(graph.check) as session:
        session.wait_ready()
        session.prepare(0, "servo", "")
        assert session.start()[0]
        session.client.wait(lambda: session.controller.get("mode") == "tracking", "tracking", 60.0)
        started = session.sim_s
        session.client.wait(lambda: session.sim_s > started + 1.0, "1 s of scanning", 120.0)
        poses: list[tuple[float, np.ndarray]] = []
        session.client.watch(PoseStamped, "/probe/pose", qos.RELIABLE,
                             lambda m: poses.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                                     np.array([m.pose.position.x, m.pose.position.y,
                                                               m.pose.position.z]))))
        navigator = next(n for n in graph.nodes if n.spec.label == "navigator")
        killed_at = session.sim_s
        os.killpg(navigator.process.pid, signal.SIGKILL)
        navigator.process.wait(timeout=30)
        with pytest.raises(NodeDied, match="navigator"):
            graph.check()
        # a session wait reports it too
        with pytest.raises(NodeDied, match="navigator"):
            session.client.wait(lambda: False, "anything", 5.0)
        wait_for(lambda: session.controller.get("state") == "stopped"
                 and "target" in session.controller.get("stale_inputs", ""), "the controller stopped (stale target)")
        wait_for(lambda: session.sim_s > killed_at + WATCHDOG_S + 1.0, "sim time to pass")
    # the last target came at most at killed_at (+ one /clock tick); the controller's watchdog stops
    # the arm WATCHDOG_S later; let the arm's deceleration take one more 0.1 s (the acceleration clamp)
    after = [(t, p) for t, p in poses if t >= killed_at + WATCHDOG_S + 0.1]
    assert after and after[-1][0] > after[0][0] + 0.5, "no poses recorded after the kill"
    moved = max(np.linalg.norm(p - after[0][1]) for _, p in after)
    assert moved < 2e-4, f"the probe moved {moved * 1e3:.2f} mm after the watchdog time"


def _quiet_lockstep_node(*overrides: Parameter):
    """A lockstep NavigatorNode (no mode switching) whose dones are collected, whose target and status go
    nowhere, and whose core's confidence inputs are recorded: (context, node, dones, confidences)."""
    from us_promp_core.navigator_node import NavigatorNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = NavigatorNode(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("set_controller_mode", value=False), *overrides])
    done: list = []
    node._done._pub.publish = done.append
    node.status_pub.publish = lambda m: None
    node.target_pub.publish = lambda m: None
    seen: list = []
    observe = node.core.observe_confidence
    node.core.observe_confidence = lambda c: (seen.append(c), observe(c))
    return context, node, done, seen


@pytest.mark.ros
def test_lockstep_waits_for_the_features_of_the_image_and_takes_an_earlier_images_moment():
    """Stamped features and moments (their image's stamp): the data may come after the dones."""
    context, node, done, seen = _quiet_lockstep_node()
    try:
        def pose(ns: int) -> None:
            msg = PoseStamped()
            msg.header.frame_id, msg.header.stamp = "world", _stamp(ns)
            fill_pose(msg.pose, START)
            node._on_pose(msg)

        def dones(ns: int) -> None:
            for name in ("segmentation", "confidence"):
                node._on_frame_done(Header(stamp=_stamp(ns), frame_id=name))

        first, second, third = 1_000_000_000, 1_033_333_333, 1_066_666_667
        pose(first)
        node._on_features(labelled_array(FEATURE_LABELS, [2e-4, 0.004, 0.02, 1.0], image_stamp_ns=first))
        node._on_confidence(labelled_array(MOMENT_LABELS, [1.0, 0.1, 0.6], image_stamp_ns=first))
        dones(first)
        assert len(done) == 1
        pose(second)
        dones(second)
        assert len(done) == 1  # both done, but the image's features have not come yet (another connection)
        node._on_features(labelled_array(FEATURE_LABELS, [2e-4, 0.004, 0.02, 1.0], image_stamp_ns=second))
        assert len(done) == 2  # decided as soon as they came
        # the first image had no moment of an earlier image; the second takes the first's, with its time
        assert [round(c.stamp_s, 9) for c in seen] == [1.0]
        pose(third)
        dones(third)  # a frame segmentation dropped: no features will come for it
        assert len(done) == 2
        fourth = third + 33_333_333  # (the sim sends it once it gives up waiting for the third's done)
        pose(fourth)
        dones(fourth)
        node._on_features(labelled_array(FEATURE_LABELS, [2e-4, 0.004, 0.02, 1.0], image_stamp_ns=fourth))
        assert len(done) == 3 and done[-1].stamp.nanosec == fourth % 1_000_000_000  # the newest image decides
    finally:
        node.destroy_node()
        context.try_shutdown()


@pytest.mark.ros
def test_lockstep_with_the_confidence_lagged_waits_for_its_done_of_the_image_before():
    """``lockstep_lagged_inputs: confidence``: the confidence node has two image periods (an image waits for
    its done with the image before it), and an image takes the moment of the image two before it (whose
    done came before the last decision), so the run does not depend on when the moments come."""
    context, node, done, confidences = _quiet_lockstep_node(Parameter("lockstep_lagged_inputs", value="confidence"))
    try:
        images = [1_000_000_000 + k * 33_333_333 for k in range(6)]
        for k, ns in enumerate(images):
            msg = PoseStamped()
            msg.header.frame_id, msg.header.stamp = "world", _stamp(ns)
            fill_pose(msg.pose, START)
            node._on_pose(msg)
            node._on_features(labelled_array(FEATURE_LABELS, [2e-4, 0.004, 0.02, 1.0], image_stamp_ns=ns))
            node._on_frame_done(Header(stamp=_stamp(ns), frame_id="segmentation"))
            if k > 0:  # the confidence node answers the image before only now (its map took long)
                assert len(done) == k  # not decided before the confidence node is done with the image before
                node._on_confidence(labelled_array(MOMENT_LABELS, [1.0, 0.1, 0.6], image_stamp_ns=images[k - 1]))
                node._on_frame_done(Header(stamp=_stamp(images[k - 1]), frame_id="confidence"))
            assert len(done) == k + 1 and done[-1].stamp.nanosec == ns % 1_000_000_000
        # image k decides on the moment of image k - 2 (none for the first two)
        assert [round(c.stamp_s, 9) for c in confidences] == [round(images[k - 2] * 1e-9, 9) for k in range(2, 6)]
        # a done from the confidence node ahead of segmentation does not let an image through early
        node._on_frame_done(Header(stamp=_stamp(images[-1] + 33_333_333), frame_id="confidence"))
        assert len(done) == 6
    finally:
        node.destroy_node()
        context.try_shutdown()


@pytest.mark.ros
@pytest.mark.parametrize("inputs, lagged, message", [
    ("segmentation,confidence", "clinician", "not among lockstep_inputs"),
    ("confidence", "confidence", "at least one of lockstep_inputs"),
])
def test_lagged_inputs_must_be_some_of_the_inputs(inputs, lagged, message):
    from us_common.parameters import ParameterError
    from us_promp_core.navigator_node import NavigatorNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    try:
        with pytest.raises(ParameterError, match=message):
            NavigatorNode(context=context, parameter_overrides=[
                Parameter("lockstep", value=True), Parameter("lockstep_inputs", value=inputs),
                Parameter("lockstep_lagged_inputs", value=lagged)])
    finally:
        context.try_shutdown()
