"""recorder_node: records the demonstration topics into one rosbag2 MCAP bag per ``~/start`` / ``~/stop``.

A thin rclpy wrapper around `recording.Recording` and `bag_writer.BagWriter` (there is no
``ros2 bag record`` here). It subscribes, from start-up on, every topic of the contract
(`topics.RECORDED_TOPICS`) raw (serialized CDR, nothing is deserialized) with the QoS of its
publisher: sensor data best effort, state reliable, latched reliable + transient local, with
queues of ``queue_depth`` messages so a slow moment loses nothing. The latched topics' last
messages are kept while idle and written first into every bag.

Services (std_srvs/Trigger):
  ~/start: open ``out_dir/bag_name`` (``.partial`` until stopped) and record. What the bag is
    about comes from the parameters set before the call (``ros2 param set`` or SetParameters):
    ``out_dir``, ``bag_name``, ``images``, ``scenario_index``, ``scenario_name``; the scenario's
    JSON comes from the latched /sim/scenario. Refused (success false, the reason in ``message``)
    while recording, before the first /clock with ``use_sim_time``, or while /sim/scenario does
    not yet name ``scenario_name`` (a sim reset not yet received: call again).
  ~/stop: write what is queued, complete the bag and answer with a JSON object in ``message``:
    ``bag``, ``recorded``, ``published``, ``lost``, ``clamped``, ``errors``, ``sequence_ranges``
    (`recording.RecordingSummary`). The counts also go into the bag's metadata
    (``recorder.recorded``, ``recorder.published``, ``recorder.lost``).
Publishes ~/status (diagnostic_msgs/DiagnosticStatus, reliable: state idle | recording, bag,
messages so far as JSON, ``written_until_ns`` = the newest log time written: a recorder behind
its inputs has not yet taken what was published up to the graph's now, so whoever stops it waits
for this to pass the end) at ``status_rate_hz`` of wall time and on every start / stop.
Times: the receive time is the node clock (sim time with ``use_sim_time: true``, as in
config/recorder.yaml); stamped messages are logged at their header stamp (`BagWriter`).
"""
from __future__ import annotations

import json
import re
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.serde import SerdeError
from std_srvs.srv import Trigger

from us_common.parameters import ParameterError, ParameterSpec
from us_common.ros import qos
from us_common.ros.node_main import node_main, quiet_shutdown
from us_common.ros.parameters import NodeParameters

from .bag_writer import TYPESTORE, BagMetadata, BagWriter
from .output_folder import BAG_BYTES_WITH_IMAGES, BAG_BYTES_WITHOUT_IMAGES, check_output_folder
from .recording import Recording, RecordingSummary, status_source
from .topics import RECORDED_TOPICS, QosKind, TopicSpec, recorded_topics

NODE_NAME = "recorder"
THROTTLE_S = 1.0
_BAG_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")

SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("out_dir", "bags", "folder the bags go in (created if missing), read at ~/start", dynamic=True),
    ParameterSpec("bag_name", "", "name of the next bag (letters, digits, _ . -); '' = demo_<index> or "
                  "demo_<start time>", dynamic=True),
    ParameterSpec("images", True, "record /us/image and /us/mask too, read at ~/start", dynamic=True),
    ParameterSpec("scenario_index", -1, "index of the scenario in its file, for the metadata; -1 = none", "",
                  -1, 1_000_000, dynamic=True),
    ParameterSpec("scenario_name", "", "the scenario the next bag is of: ~/start waits until /sim/scenario names it; "
                  "'' = whatever /sim/scenario holds (or none)", dynamic=True),
    ParameterSpec("recorded_by", "recorder_node", "the bag metadata's recorded_by", dynamic=True),
    ParameterSpec("queue_depth", 10000, "subscription queue depth (keep last) of the non-latched topics: the "
                  "backlog a busy recorder may build without losing messages (40 s of a 250 Hz topic)", "", 10,
                  1_000_000),
    ParameterSpec("status_rate_hz", 5.0, "rate of ~/status (wall time)", "Hz", 0.1, 50.0),
)


def subscription_qos(kind: QosKind, depth: int) -> QoSProfile:
    """The QoS a recorder subscribes a topic of ``kind`` with.

    The publisher's reliability and durability, with a deep keep-last queue (latched: the last
    message only).

    Args:
        kind: the topic's QoS kind in the contract.
        depth: the keep-last queue depth (not used for latched topics).

    Returns:
        The QoS profile.
    """
    if kind is QosKind.LATCHED:
        return qos.LATCHED
    reliability = ReliabilityPolicy.BEST_EFFORT if kind is QosKind.SENSOR_DATA else ReliabilityPolicy.RELIABLE
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=reliability,
                      durability=DurabilityPolicy.VOLATILE)


def _validate(values: dict[str, Any]) -> None:
    if values["bag_name"] and not _BAG_NAME.match(values["bag_name"]):
        raise ParameterError("bag_name", f"use letters, digits, '_', '.', '-', got {values['bag_name']!r}")
    if not values["out_dir"]:
        raise ParameterError("out_dir", "must not be empty")


def _message_class(type_name: str) -> type:
    package, kind, name = type_name.split("/")
    module = __import__(f"{package}.{kind}", fromlist=[name])
    return getattr(module, name)


class RecorderNode(Node):
    """Owns the subscriptions, the latched cache and the current `Recording`."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, SPECS, validate=_validate)
        self.recording: Recording | None = None
        self.last_summary: RecordingSummary | None = None
        self._latched: dict[str, bytes] = {}
        self._scenario_name = ""
        self._scenario_json = ""
        depth = self.parameters["queue_depth"]
        for spec in RECORDED_TOPICS:
            self.create_subscription(_message_class(spec.msgtype), spec.name, self._callback(spec),
                                     subscription_qos(spec.qos, depth), raw=True)
        self.status_pub = self.create_publisher(DiagnosticStatus, "~/status", qos.RELIABLE)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_timer(1.0 / self.parameters["status_rate_hz"], self._publish_status,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))  # also while the sim is paused
        self.get_logger().info(
            f"recorder: {len(RECORDED_TOPICS)} topics subscribed (queues of {depth}), "
            f"{'sim' if self.get_parameter('use_sim_time').value else 'wall'} time; ~/start, ~/stop")

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _callback(self, spec: TopicSpec):
        topic, latched = spec.name, spec.qos is QosKind.LATCHED
        is_status = spec.msgtype == "diagnostic_msgs/msg/DiagnosticStatus"

        def on_message(data: bytes, info: dict) -> None:
            if latched:
                self._latched[topic] = data
                if topic == "/sim/scenario":
                    self._on_scenario(data)
            recording = self.recording
            if recording is not None:
                recording.offer(topic, data, self._now_ns(), info.get("publication_sequence_number"),
                                status_source(data) if is_status else "")

        return on_message

    def _on_scenario(self, data: bytes) -> None:
        try:
            text = TYPESTORE.deserialize_cdr(data, "std_msgs/msg/String").data
            scenario = json.loads(text)
            if not isinstance(scenario, dict):
                raise ValueError("not a JSON object")
        except (ValueError, TypeError, SerdeError) as exc:  # JSONDecodeError is a ValueError; bad CDR: SerdeError
            self.get_logger().error(f"/sim/scenario is not a scenario's JSON object ({exc}); not in the metadata",
                                    throttle_duration_sec=THROTTLE_S)
            self._scenario_name, self._scenario_json = "", ""
            return
        self._scenario_name, self._scenario_json = str(scenario.get("name", "")), text

    # ------------------------------------------------------------------ services
    def _start(self) -> str:
        """Open the next bag; returns what is recorded. Raises ValueError with the reason to refuse."""
        if self.recording is not None:
            raise ValueError(f"already recording {self.recording.writer.path}")
        p = self.parameters
        now = self._now_ns()
        if now <= 0:
            raise ValueError("no /clock received yet (use_sim_time is true)")
        expected = p["scenario_name"]
        if expected and expected != self._scenario_name:
            raise ValueError(f"waiting for /sim/scenario '{expected}' (it holds '{self._scenario_name or 'nothing'}')")
        index = p["scenario_index"]
        name = p["bag_name"] or (f"demo_{index:03d}" if index >= 0 else f"demo_{now}")
        metadata = BagMetadata(scenario_name=expected or self._scenario_name,
                               scenario_index=index if index >= 0 else None,
                               scenario_json=self._scenario_json, recorded_by=p["recorded_by"])
        topics = [spec.name for spec in recorded_topics(images=p["images"])]
        check_output_folder(p["out_dir"], BAG_BYTES_WITH_IMAGES if p["images"] else BAG_BYTES_WITHOUT_IMAGES)
        recording = Recording(BagWriter(p["out_dir"], name, topics=topics, metadata=metadata),
                              self._latched, now)
        try:
            recording.start()
        except OSError as exc:
            raise ValueError(f"cannot write {recording.writer.partial_path}: {exc}") from None
        self.recording = recording
        return f"recording {len(topics)} topics to {recording.writer.path}"

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            response.message = self._start()
            response.success = True
            self.get_logger().info(response.message)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            self.get_logger().warning(f"~/start refused: {exc}", throttle_duration_sec=THROTTLE_S)
        self._publish_status()
        return response

    def _stop(self) -> RecordingSummary:
        recording, self.recording = self.recording, None
        if recording is None:
            raise ValueError("not recording")
        try:
            summary = recording.close()
        except (OSError, ValueError) as exc:
            recording.abort()
            raise ValueError(f"the bag could not be completed: {exc}") from None
        self.last_summary = summary
        return summary

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            summary = self._stop()
        except ValueError as exc:
            response.success, response.message = False, str(exc)
        else:
            response.success, response.message = True, json.dumps(summary.to_json())
            lost = f", LOST {summary.lost}" if summary.lost else ", nothing lost"
            self.get_logger().info(f"wrote {summary.path}: {sum(summary.recorded.values())} messages{lost}")
        self._publish_status()
        return response

    # ------------------------------------------------------------------ status
    def _publish_status(self) -> None:
        recording = self.recording
        values = [("state", "recording" if recording else "idle")]
        if recording is not None:
            values += [("bag", str(recording.writer.path)), ("messages", json.dumps(recording.counts())),
                       ("written_until_ns", str(recording.written_until_ns))]
        elif self.last_summary is not None:
            values += [("last_bag", str(self.last_summary.path)), ("last_lost", json.dumps(self.last_summary.lost))]
        values.append(("scenario", self._scenario_name))
        with quiet_shutdown(self.context):
            self.status_pub.publish(DiagnosticStatus(
                level=DiagnosticStatus.OK, name=self.get_name(), message=values[0][1], hardware_id="recorder",
                values=[KeyValue(key=k, value=v) for k, v in values]))

    def destroy_node(self) -> None:
        """Complete a bag still being recorded, then destroy the node."""
        if self.recording is not None:
            try:
                summary = self._stop()
                self.get_logger().info(f"stopped: completed {summary.path}")
            except ValueError as exc:
                self.get_logger().error(str(exc))
        super().destroy_node()


# its callbacks take rclpy's message info, which the EventsExecutor does not hand over (rclpy 7.1.6)
main = node_main(RecorderNode, "recorder_node", executor="single")

if __name__ == "__main__":
    sys.exit(main())
