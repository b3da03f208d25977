"""``segmentation_node``: /us/image -> /us/mask, /us/features, /us/seroma.

A thin rclpy wrapper around `us_perception.Segmenter` and `us_perception.mask_features`:

- subscribes ``/us/image`` (sensor_msgs/Image, mono8 or 8UC1; sensor-data QoS with depth 1, so a
  slow frame never builds a backlog: the node always works on the newest frame);
- publishes ``/us/mask`` (mono8, 0 / 255, the image's header; sensor-data QoS),
  ``/us/features`` (std_msgs/Float32MultiArray, one dimension labelled
  ``area_m2,centroid_lateral_m,centroid_depth_m,visible``; reliable, depth 10), and
  ``/us/seroma`` (geometry_msgs/PointStamped in ``probe_frame``, the image's stamp: x = centroid
  lateral, y = 0, z = centroid depth, metres; reliable, depth 10) only when the seroma is visible,
  so no NaN ever goes on the wire (an empty mask gives ``visible = 0`` on /us/features);
- with ``lockstep: true``, ``/sim/frame_done`` after each frame (also a dropped one:
  `us_common.ros.frame_done`);
- a bad frame (wrong encoding, step or data size, empty image) is dropped with a throttled error;
  the node keeps running.

Parameters (config/segmentation.yaml, `SPECS`): ``model_path`` ('' = the committed weights), ``threshold``,
``min_area_px`` (smaller mask components are removed before the mask and features are published),
``row_spacing_m`` / ``col_spacing_m`` (pixel size in depth / lateral), ``probe_frame``,
``num_threads`` (torch CPU threads for each frame, default 1: the fastest setting here, see `us_perception.segmenter`),
``lockstep``.
"""
from __future__ import annotations

import os

# Passive OpenMP waiting (set before torch loads OpenMP): with the default busy-waiting, 2 torch
# threads on a shared machine are several times slower than 1. An explicit setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import sys  # noqa: E402
from typing import Any  # noqa: E402

from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402

from us_common.parameters import ParameterSpec  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.frame_done import LOCKSTEP_SPEC, FrameDone  # noqa: E402
from us_common.ros.conversions import image_from_msg, image_msg, labelled_array, stamp_ns  # noqa: E402
from us_common.ros.node_main import node_main  # noqa: E402
from us_common.ros.parameters import NodeParameters  # noqa: E402

from .features import FEATURE_ORDER, mask_features  # noqa: E402
from .segmenter import Segmenter, remove_small_components  # noqa: E402

NODE_NAME = "segmentation"
ACCEPTED_ENCODINGS = ("mono8", "8UC1")
ERROR_THROTTLE_S = 2.0

SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("model_path", "", "U-Net weights file; empty = the weights committed with us_perception"),
    ParameterSpec("threshold", 0.5, "seroma probability above which a pixel is in the mask", "", 0.01, 0.99,
                  dynamic=True),
    ParameterSpec("min_area_px", 20, "mask components smaller than this (pixels) are removed", "", 0, 1_000_000,
                  dynamic=True),
    ParameterSpec("row_spacing_m", 0.055 / 256, "pixel size along depth (rows)", "m", 1e-6, 0.01, dynamic=True),
    ParameterSpec("col_spacing_m", 0.040 / 256, "pixel size along the array (columns)", "m", 1e-6, 0.01,
                  dynamic=True),
    ParameterSpec("probe_frame", "probe", "frame_id of /us/seroma"),
    ParameterSpec("num_threads", 1, "torch CPU threads for each frame (1 is fastest here, see us_perception.segmenter)", "", 1, 64),
    LOCKSTEP_SPEC,
)


class SegmentationNode(Node):
    """The ``segmentation_node``: /us/image -> /us/mask, /us/features and /us/seroma.

    Segments each newest frame with a `Segmenter`, removes small components and publishes the mask's
    features (the seroma point only when visible); bad frames are dropped with a throttled error.
    Topics, QoS and parameters are in the module docstring.

    Args:
        **node_kwargs: passed to rclpy's ``Node`` (e.g. ``parameter_overrides``, ``context``).
    """

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, SPECS, apply=self._apply)
        values = self.parameters.values
        self._segmenter = Segmenter(values["model_path"] or None, threshold=values["threshold"],
                                    threads=values["num_threads"])
        self._apply(values)
        self._frame = values["probe_frame"]
        self._dropped = 0

        self._mask_pub = self.create_publisher(Image, "/us/mask", qos.SENSOR)
        self._features_pub = self.create_publisher(Float32MultiArray, "/us/features", qos.RELIABLE)
        self._seroma_pub = self.create_publisher(PointStamped, "/us/seroma", qos.RELIABLE)
        self._done = FrameDone(self, values["lockstep"])
        self.create_subscription(Image, "/us/image", self._on_image, qos.SENSOR_LATEST)
        self.get_logger().info(f"segmenting /us/image with {self._segmenter.weights} "
                               f"({self._segmenter.config.image_size} px grid, {values['num_threads']} threads)")

    def _apply(self, _changes: dict[str, Any]) -> None:
        values = self.parameters.values
        self._segmenter.threshold = values["threshold"]
        self._min_area = values["min_area_px"]
        self._spacing = (values["row_spacing_m"], values["col_spacing_m"])

    def _on_image(self, msg: Image) -> None:
        self._segment(msg)
        self._done.publish(msg.header.stamp)

    def _segment(self, msg: Image) -> None:
        try:
            image = image_from_msg(msg, ACCEPTED_ENCODINGS)
            mask = remove_small_components(self._segmenter(image), self._min_area)
        except ValueError as exc:
            self._dropped += 1
            self.get_logger().error(f"dropped a bad /us/image frame ({self._dropped} so far): {exc}",
                                    throttle_duration_sec=ERROR_THROTTLE_S)
            return
        features = mask_features(mask, self._spacing)
        values = [float(v) for v in features.as_array()]

        if self._mask_pub.get_subscription_count():  # 64 KB a frame: built only for a listener
            self._mask_pub.publish(image_msg(mask.astype(bool), msg.header))
        self._features_pub.publish(labelled_array(FEATURE_ORDER, values, stamp_ns(msg.header)))
        if features.visible:
            point = PointStamped()
            point.header.stamp = msg.header.stamp
            point.header.frame_id = self._frame
            point.point.x, point.point.y, point.point.z = values[1], 0.0, values[2]
            self._seroma_pub.publish(point)


main = node_main(SegmentationNode, "segmentation_node")

if __name__ == "__main__":
    sys.exit(main())
