"""``confidence_node``: /us/image -> /us/confidence, /us/confidence_moment.

A thin rclpy wrapper around `us_perception.confidence.stream.ConfidenceStream` and
`confidence_moment`:

- subscribes ``/us/image`` (sensor_msgs/Image mono8 / 8UC1, or 32FC1; sensor-data QoS, depth 1);
- publishes ``/us/confidence`` (32FC1 map in [0, 1], the image's header; sensor-data QoS) and
  ``/us/confidence_moment`` (std_msgs/Float32MultiArray, one dimension labelled
  ``moment,moment_normalised,mean_confidence,uncoupled_left,uncoupled_right``, data in that order;
  reliable, depth 10): the map's moments and the image's contact at each edge of the array
  (`us_perception.contact`; readers pick values by label, so the first three keep their meaning);
- the stream solves on worker threads that always take the newest frame: frames that arrive while
  they are busy replace each other (no backlog), and the executor keeps handling messages and
  parameter requests meanwhile. With ``workers`` = 1 one thread solves in this process; with
  ``workers`` = N > 1 (fast mode) N threads feed a ConfidenceMapPool of N workers, so N frames
  are solved at once (throughput x N on free cores, latency unchanged); a map older than one
  already published is dropped, so /us/confidence stamps only increase;
- a bad frame (wrong encoding, step or data size, empty or too small, NaN / inf in a 32FC1 image)
  is dropped with a throttled error; the node keeps running;
- with ``max_rate_hz`` > 0, at most that many frames per second of the images' stamp time are
  mapped (`us_perception.frame_rate`: every third frame of a 30 Hz stream at 10 Hz); the others are
  skipped unread, and /us/confidence_moment keeps its last value until the next mapped frame;
- with ``lockstep: true``, ``/sim/frame_done`` after each frame's moment (and at once after a
  skipped or a dropped bad frame: `us_common.ros.frame_done`).

Parameters (config/confidence.yaml, `us_perception.confidence.stream.SPECS`): ``alpha``, ``beta``,
``gamma`` (Karamalis random walk), ``mode`` (``fast``: state kept between frames; ``exact``:
stateless reference computation), ``downsample`` (fast mode only; 1 = exact resolution),
``solver`` (fast mode: ``auto``, ``grid`` or ``cholmod``, see us_perception.confidence.mapper),
``threads`` (fast mode, grid solver: cores one frame's solve uses, 1 or 2), ``workers``
(read-only: fixed at start-up), ``max_rate_hz`` (0: every frame), ``lockstep`` (read-only).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray

from us_common.ros import qos
from us_common.ros.conversions import image_from_msg, image_msg, labelled_array, ns_to_s, stamp_key, stamp_ns
from us_common.ros.node_main import node_main, quiet_shutdown
from us_common.parameters import ParameterSpec
from us_common.ros.frame_done import LOCKSTEP_SPEC, FrameDone
from us_common.ros.parameters import NodeParameters

from .confidence.stream import SPECS, ConfidenceStream, MapperSettings
from .confidence_moment import MOMENT_ORDER, confidence_moment
from .contact import CONTACT_ORDER, ContactExtent, image_contact
from .frame_rate import FrameRateCap

NODE_NAME = "confidence"
RATE_SPEC = ParameterSpec("max_rate_hz", 0.0, "map at most this many frames per second of image stamp time, "
                          "skipping the others (0 = every frame)", "Hz", 0.0, 1000.0, dynamic=True)
NODE_SPECS = (*SPECS, RATE_SPEC, LOCKSTEP_SPEC)  # the mapper's settings, the rate cap and the lockstep report
ERROR_THROTTLE_S = 2.0


def _check_settings(values: dict[str, Any]) -> None:
    MapperSettings.from_values(values).check()


class ConfidenceNode(Node):
    """The ``confidence_node``: /us/image -> /us/confidence (32FC1) and /us/confidence_moment.

    Maps each newest frame on a `ConfidenceStream`; bad frames are dropped with a throttled error.
    Topics, QoS and parameters are in the module docstring.

    Args:
        **node_kwargs: passed to rclpy's ``Node`` (e.g. ``parameter_overrides``, ``context``).
    """

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, NODE_SPECS, validate=_check_settings, apply=self._apply)
        settings = MapperSettings.from_values(self.parameters.values)
        self._dropped = 0
        self._rate = FrameRateCap(self.parameters.values["max_rate_hz"])
        self._conf_pub = self.create_publisher(Image, "/us/confidence", qos.SENSOR)
        self._moment_pub = self.create_publisher(Float32MultiArray, "/us/confidence_moment", qos.RELIABLE)
        self._done = FrameDone(self, self.parameters.values["lockstep"])
        self.stream = ConfidenceStream(settings, self._publish, self._log_error)
        self.create_subscription(Image, "/us/image", self._on_image, qos.SENSOR_LATEST)
        self.get_logger().info(f"confidence map of /us/image: {settings}")

    def _apply(self, changes: dict[str, Any]) -> None:
        self._rate.max_rate_hz = self.parameters.values["max_rate_hz"]
        if set(changes) <= {"max_rate_hz"}:
            self.get_logger().info(f"max_rate_hz -> {self._rate.max_rate_hz:g}")
            return
        settings = MapperSettings.from_values(self.parameters.values)
        self.stream.reconfigure(settings)  # validated in the on-set callback
        self.get_logger().info(f"confidence map settings: {settings}")

    def _on_image(self, msg: Image) -> None:
        if not self._rate.take(ns_to_s(stamp_ns(msg.header))):
            self._done_after_maps(msg.header.stamp)
            return
        try:
            image = image_from_msg(msg)
            contact = image_contact(image)
        except ValueError as exc:
            self._dropped += 1
            self._log_error(f"dropped a bad /us/image frame ({self._dropped} so far): {exc}")
            self._done_after_maps(msg.header.stamp)
            return
        self.stream.submit(stamp_key(msg.header), (msg.header, contact), image)

    def _done_after_maps(self, stamp) -> None:
        """Lockstep: /sim/frame_done for a frame not mapped, once the maps in work are out (never before
        an earlier frame's moment: a consumer takes a done as every earlier frame's too)."""
        if self._done.enabled:
            self.stream.when_idle(lambda: self._publish_done(stamp))

    def _publish_done(self, stamp) -> None:
        with quiet_shutdown(self.context):
            self._done.publish(stamp)

    def _publish(self, _key: object, tag: tuple[Any, ContactExtent], conf: np.ndarray) -> None:
        """Runs on a stream worker thread, in arrival order; ``tag`` is the frame's header and contact."""
        header, contact = tag
        moment = labelled_array(MOMENT_ORDER + CONTACT_ORDER,
                                np.concatenate([confidence_moment(conf).as_array(), contact.as_array()]),
                                stamp_ns(header))
        with quiet_shutdown(self.context):
            if self._conf_pub.get_subscription_count():  # 256 KB a map: built only for a listener
                self._conf_pub.publish(image_msg(conf.astype(np.float32), header))
            self._moment_pub.publish(moment)
            self._done.publish(header.stamp)

    def _log_error(self, message: str) -> None:
        self.get_logger().error(message, throttle_duration_sec=ERROR_THROTTLE_S)

    def destroy_node(self) -> None:
        """Stop the stream's workers and mapper, destroy the node."""
        self.stream.close()
        super().destroy_node()


main = node_main(ConfidenceNode, "confidence_node")

if __name__ == "__main__":
    sys.exit(main())
