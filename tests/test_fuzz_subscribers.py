"""Every subscriber of every node, fed hostile messages (hypothesis, `us_common.ros.fuzzing`), in-process.

Each node is built in this process (a ROS context inside the private namespace) and each of its
subscription callbacks is called directly with at least `CASES` messages of the subscription's type:
any content (NaN, Inf, huge values, empty or wrong-size arrays, wrong frame ids and encodings,
stamps far in the past and the future) and valid messages broken in one field. For each:

- the callback returns (a node never dies of a message);
- nothing non-finite reaches what moves the robot: the sim's joint velocity command, the
  controller's target, joint state and wrench, the navigator's published targets (a scan is
  running), the clinician's pose;
- every warning or error a message causes is throttled (rclpy's ``throttle_duration_sec``), so a
  flood of bad messages cannot flood the log;
- afterwards the node still works: a valid message is taken (perception: a valid image still
  gives its features).

`FUZZ_COUNTS` (printed with ``-s``) holds the cases run per node and topic.
"""
from __future__ import annotations

import json
import math
import os
import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_msgs.msg import Float32MultiArray, Float64MultiArray, Header, String  # noqa: E402

from us_common.ros.fuzzing import hostile  # noqa: E402
from us_common.ros.testing import wait_for  # noqa: E402
from us_common.geometry import Pose  # noqa: E402
from us_common.ros.conversions import fill_pose, labelled_array  # noqa: E402
from us_sim_bridge.image_plane import ImagePlane  # noqa: E402
from us_sim_bridge.scenario import generate_scenarios  # noqa: E402

# overflow in the nodes' own checks of huge values is expected here
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.filterwarnings("ignore::RuntimeWarning")]
CASES = 1000
FUZZ_COUNTS: dict[str, int] = {}
FEATURES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "visible")
MOMENT = ("moment", "moment_normalised", "mean_confidence", "uncoupled_left", "uncoupled_right")
START = Pose(np.array([0.5, 0.0, 0.09]), np.diag([1.0, -1.0, -1.0]))  # over the phantom, beam down


class RecordingLogger:
    """Stands in for a node's logger: keeps (level, text, keyword arguments) of what the callback fed
    a fuzzed message logs while ``feeding``. Lines from the node's own threads (the sim loop's
    lockstep notes) are not the message's doing and are left out, however the threads interleave."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str, dict]] = []
        self._feeder: int | None = None

    @property
    def feeding(self) -> bool:
        return self._feeder is not None

    @feeding.setter
    def feeding(self, on: bool) -> None:
        self._feeder = threading.get_ident() if on else None

    def _log(self, level: str):
        return lambda text, **kwargs: (threading.get_ident() == self._feeder
                                       and self.lines.append((level, str(text), kwargs)))

    def __getattr__(self, level: str):
        if level in ("debug", "info", "warning", "warn", "error", "fatal"):
            return self._log(level)
        raise AttributeError(level)


def _stamp(msg_header, seconds: float) -> None:
    msg_header.stamp.sec, msg_header.stamp.nanosec = int(seconds), int(round((seconds % 1) * 1e9))


def _pose_msg(pose: Pose = START, frame: str = "world", t: float = 1.0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    _stamp(msg.header, t)
    fill_pose(msg.pose, pose)
    return msg


def _image(t: float = 1.0) -> Image:
    plane = ImagePlane()
    rows = np.full((plane.height_px, plane.width_px), 40, np.uint8)
    rows[plane.height_px // 3: plane.height_px // 2, plane.width_px // 3: plane.width_px // 2] = 5  # a dark blob
    msg = Image(height=plane.height_px, width=plane.width_px, encoding="mono8", step=plane.width_px,
                data=rows.tobytes())
    msg.header.frame_id = "probe"
    _stamp(msg.header, t)
    return msg


def _templates() -> dict[str, object]:
    joints = JointState(name=[f"panda_joint{i}" for i in range(1, 8)],
                        position=[0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8], velocity=[0.0] * 7, effort=[0.0] * 7)
    _stamp(joints.header, 1.0)
    wrench = WrenchStamped()
    wrench.header.frame_id = "probe"
    wrench.wrench.force.z = 5.0
    hand = WrenchStamped()
    hand.header.frame_id = "world"
    status = DiagnosticStatus(name="admittance", message="active (tracking)", values=[
        KeyValue(key=k, value=v) for k, v in (("mode", "tracking"), ("state", "active"), ("fault", "none"),
                                               ("contact_force_n", "5.0"), ("force_setpoint_n", "5.0"),
                                               ("in_contact", "true"))])
    done = Header(frame_id="segmentation")
    _stamp(done, 1.0)
    return {
        "/joint_states": joints, "/ft/wrench": wrench, "/sim/hand_wrench": hand, "/scan/status": status,
        "/scan/target_pose": _pose_msg(), "/probe/pose": _pose_msg(),
        "/velocity_controller/commands": Float64MultiArray(data=[0.0] * 7),
        "/sim/frame_done": done, "/us/image": _image(), "/us/mask": _image(),
        "/us/features": labelled_array(FEATURES, [2e-4, 0.004, 0.02, 1.0]),
        "/us/confidence_moment": labelled_array(MOMENT, [1.0, 0.1, 0.6, 0.0, 0.0]),
        "/us/image_info": labelled_array(("row_spacing_m", "col_spacing_m"), [2e-4, 2e-4]),
        "/sim/scenario": String(data=json.dumps(generate_scenarios(1, seed=3)[0].to_json())),
    }


@pytest.fixture()
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    yield ctx
    ctx.try_shutdown()


def _finite(*arrays) -> bool:
    return all(a is None or bool(np.all(np.isfinite(np.asarray(a, dtype=float)))) for a in arrays)


def _fuzz(node, name: str, check, templates: dict[str, object]) -> RecordingLogger:
    """Feed every subscription of ``node`` `CASES` hostile messages; ``check()`` after each one."""
    logger = RecordingLogger()
    node._logger = logger
    subscriptions = list(node.subscriptions)
    assert subscriptions, name
    for sub in subscriptions:
        topic, key = sub.topic_name, f"{name} {sub.topic_name}"
        FUZZ_COUNTS[key] = 0
        if sub.raw:  # the recorder: serialized bytes of any content
            strategy = st.binary(max_size=4096)
        else:
            strategy = hostile(sub.msg_type, templates.get(topic))

        def feed(msg, sub=sub, key=key):
            FUZZ_COUNTS[key] += 1
            logger.feeding = True
            try:
                if sub.raw:  # rclpy hands a raw subscription's callback the message info too
                    sub.callback(msg, {"publication_sequence_number": FUZZ_COUNTS[key]})
                else:
                    sub.callback(msg)
            finally:
                logger.feeding = False
            assert check(), f"{key}: non-finite state after {msg}"

        settings(max_examples=CASES, deadline=None, database=None, derandomize=True,
                 suppress_health_check=list(HealthCheck))(given(strategy)(lambda msg: feed(msg)))()
        assert FUZZ_COUNTS[key] >= CASES, (key, FUZZ_COUNTS[key])
    loud = [line for line in logger.lines if line[0] in ("warning", "warn", "error", "fatal")
            and not line[2].get("throttle_duration_sec") and not line[2].get("once")]
    assert not loud, f"{name}: unthrottled warnings or errors for bad messages: {loud[:3]}"
    return logger


def test_the_controller_survives_any_message_and_no_bad_value_reaches_it(context):
    from us_admittance.admittance_node import AdmittanceNode

    node = AdmittanceNode(context=context)
    try:
        c = node.controller
        target = lambda: c._target and (c._target.position, c._target.rotation)  # noqa: E731
        _fuzz(node, "admittance", lambda: _finite(c._q, c._raw_wrench, *(target() or ())), _templates())
        assert c.rejected["joint_states"] > 0 and c.rejected["wrench"] > 0 and c.rejected["target"] > 0
        node._on_joint_state(_templates()["/joint_states"])  # still takes a valid sample
        assert c._q is not None and np.allclose(c._q, _templates()["/joint_states"].position)
    finally:
        node.destroy_node()


def test_the_sim_survives_any_message_and_never_takes_a_bad_command(context):
    from us_sim_bridge.sim_node import SimNode

    node = SimNode(context=context, parameter_overrides=[
        Parameter("lockstep.enabled", value=True), Parameter("lockstep.timeout_s", value=0.05),
        Parameter("pause_at_s", value=0.0), Parameter("seed", value=1)])
    try:
        _fuzz(node, "sim", lambda: _finite(node.runner._command), _templates())
        node._on_command(Float64MultiArray(data=[0.01] * 7))  # an unstamped valid command is taken
        assert np.allclose(node.runner._command, 0.01)
    finally:
        node.destroy_node()


def test_the_navigator_survives_any_message_and_publishes_only_finite_targets(context):
    from us_promp_core.navigator_node import NavigatorNode

    node = NavigatorNode(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("set_controller_mode", value=False)])
    targets: list[PoseStamped] = []
    node.target_pub.publish = targets.append
    try:
        templates = _templates()
        for topic, callback in (("/probe/pose", node._on_pose), ("/us/features", node._on_features),
                                ("/us/confidence_moment", node._on_confidence)):
            callback(templates[topic])
        for frame in ("segmentation", "confidence"):
            node._on_frame_done(Header(stamp=templates["/probe/pose"].header.stamp, frame_id=frame))
        from std_srvs.srv import Trigger
        response = node._on_start(Trigger.Request(), Trigger.Response())
        assert response.success, response.message  # a scan runs: every decision publishes a target

        def finite_targets() -> bool:
            ok = all(_finite([t.pose.position.x, t.pose.position.y, t.pose.position.z, t.pose.orientation.x,
                              t.pose.orientation.y, t.pose.orientation.z, t.pose.orientation.w]) for t in targets)
            targets.clear()
            return ok

        _fuzz(node, "navigator", finite_targets, templates)
        # still deciding: a new image (stamped now: the fuzzing took longer than the 1 s of clock ahead a
        # frame_done may be), once both inputs are done with it, gives a target
        later = Header(frame_id="segmentation")
        _stamp(later, node.get_clock().now().nanoseconds * 1e-9 + 0.9)
        node._on_features(templates["/us/features"])
        node._on_confidence(templates["/us/confidence_moment"])
        posed = _pose_msg()
        posed.header.stamp = later.stamp
        node._on_pose(posed)
        for frame in ("segmentation", "confidence"):
            node._on_frame_done(Header(stamp=later.stamp, frame_id=frame))
        assert targets and finite_targets(), "the navigator no longer decides after the fuzzing"
    finally:
        node.destroy_node()


def test_the_clinician_survives_any_message_and_keeps_only_finite_poses(context):
    from us_sim_bridge.clinician_node import ClinicianNode

    node = ClinicianNode(context=context)
    node.hand_pub.publish = lambda msg: None
    try:
        def finite() -> bool:
            pose = node._pose and node._pose[0]
            return pose is None or _finite(pose.position, pose.rotation)

        _fuzz(node, "clinician", finite, _templates())
    finally:
        node.destroy_node()


def test_the_recorder_survives_any_bytes(context, tmp_path):
    from us_demonstrations.recorder_node import RecorderNode

    node = RecorderNode(context=context, parameter_overrides=[Parameter("out_dir", value=str(tmp_path))])
    try:
        from std_srvs.srv import Trigger
        response = node._on_start(Trigger.Request(), Trigger.Response())
        assert response.success, response.message  # recording: every message goes to the bag
        _fuzz(node, "recorder", lambda: True, _templates())
        response = node._on_stop(Trigger.Request(), Trigger.Response())
        assert response.success, response.message
    finally:
        node.destroy_node()


@pytest.mark.parametrize("which", ["segmentation", "confidence"])
def test_perception_survives_any_image_and_still_measures_a_valid_one(context, which):
    if which == "segmentation":
        from us_perception.segmentation_node import SegmentationNode as NodeClass
    else:
        from us_perception.confidence_node import ConfidenceNode as NodeClass
    node = NodeClass(context=context)
    published: list[Float32MultiArray] = []
    for name in dir(node):
        pub = getattr(node, name, None)
        if name.endswith("_pub") and getattr(pub, "msg_type", None) is Float32MultiArray:
            pub.publish = published.append
    try:
        _fuzz(node, which, lambda: True, _templates())
        published.clear()
        node._on_image(_image(5.0))
        wait_for(lambda: published, "the features of a valid image after the fuzzing")
        assert published and all(math.isfinite(v) or math.isnan(v) for v in published[-1].data)
    finally:
        node.destroy_node()


def teardown_module() -> None:
    for key, count in sorted(FUZZ_COUNTS.items()):
        print(f"fuzzed {key}: {count} cases")
