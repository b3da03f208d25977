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
- a bad frame (wrong encoding, step or data size, empty image) is dropped with a throttled error;
  the node keeps running.

Parameters (config/segmentation.yaml): ``model_path`` ('' = the committed weights), ``threshold``,
``min_area_px`` (smaller mask components are removed before the mask and features are published),
``row_spacing_m`` / ``col_spacing_m`` (pixel size in depth / lateral), ``probe_frame``,
``num_threads`` (torch CPU threads).
"""
from __future__ import annotations

import os

# Passive OpenMP waiting (set before torch loads OpenMP): with the default busy-waiting, 2 torch
# threads on a shared machine are several times slower than 1. An explicit setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
import torch  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout  # noqa: E402

from .features import FEATURE_ORDER, mask_features  # noqa: E402
from .segmenter import Segmenter, remove_small_components  # noqa: E402

ACCEPTED_ENCODINGS = ("mono8", "8UC1")
ERROR_THROTTLE_S = 2.0


def image_from_msg(msg: Image) -> np.ndarray:
    """uint8 (H, W) view of a mono8 Image message; ValueError saying what is wrong with it."""
    if msg.encoding not in ACCEPTED_ENCODINGS:
        raise ValueError(f"encoding '{msg.encoding}' not supported (expected mono8)")
    if msg.height == 0 or msg.width == 0:
        raise ValueError(f"empty image ({msg.width} x {msg.height})")
    if msg.step < msg.width:
        raise ValueError(f"step {msg.step} < width {msg.width} for mono8")
    if len(msg.data) != msg.step * msg.height:
        raise ValueError(f"data holds {len(msg.data)} bytes, expected step x height = {msg.step} x {msg.height}")
    rows = np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)
    return rows[:, :msg.width]


def _descriptor(text: str, *, lo: float | None = None, hi: float | None = None, integer: bool = False,
                read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, read_only=read_only)
    if integer and lo is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    elif lo is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


class SegmentationNode(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__("segmentation_node")
        p = self.declare_parameter
        model_path = p("model_path", "", _descriptor(
            "U-Net weights file; empty = the weights committed with us_perception", read_only=True)).value
        threads = p("num_threads", 2, _descriptor("torch CPU threads", lo=1, hi=64, integer=True,
                                                  read_only=True)).value
        p("threshold", 0.5, _descriptor("seroma probability above which a pixel is in the mask", lo=0.01, hi=0.99))
        p("min_area_px", 20, _descriptor("mask components smaller than this (pixels) are removed",
                                         lo=0, hi=1_000_000, integer=True))
        p("row_spacing_m", 0.055 / 256, _descriptor("pixel size along depth (rows), m", lo=1e-6, hi=0.01))
        p("col_spacing_m", 0.040 / 256, _descriptor("pixel size along the array (columns), m", lo=1e-6, hi=0.01))
        p("probe_frame", "probe", _descriptor("frame_id of /us/seroma", read_only=True))
        torch.set_num_threads(int(threads))
        self._segmenter = Segmenter(model_path or None, threshold=self.get_parameter("threshold").value)
        self._read_tunables()
        self.add_post_set_parameters_callback(self._on_parameters)
        self._frame = self.get_parameter("probe_frame").value
        self._dropped = 0

        sensor_in = QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability,
                               durability=qos_profile_sensor_data.durability,
                               history=qos_profile_sensor_data.history)
        self._mask_pub = self.create_publisher(Image, "/us/mask", qos_profile_sensor_data)
        self._features_pub = self.create_publisher(Float32MultiArray, "/us/features", 10)
        self._seroma_pub = self.create_publisher(PointStamped, "/us/seroma", 10)
        self.create_subscription(Image, "/us/image", self._on_image, sensor_in)
        self.get_logger().info(f"segmenting /us/image with {self._segmenter.weights} "
                               f"({self._segmenter.config.image_size} px grid, {threads} threads)")

    def _read_tunables(self) -> None:
        self._segmenter.threshold = float(self.get_parameter("threshold").value)
        self._min_area = int(self.get_parameter("min_area_px").value)
        self._spacing = (float(self.get_parameter("row_spacing_m").value),
                         float(self.get_parameter("col_spacing_m").value))

    def _on_parameters(self, params: list[Parameter]) -> None:
        self._read_tunables()

    def _on_image(self, msg: Image) -> None:
        try:
            image = image_from_msg(msg)
            mask = remove_small_components(self._segmenter(image), self._min_area)
        except ValueError as exc:
            self._dropped += 1
            self.get_logger().error(f"dropped a bad /us/image frame ({self._dropped} so far): {exc}",
                                    throttle_duration_sec=ERROR_THROTTLE_S)
            return
        features = mask_features(mask, self._spacing)
        values = [float(v) for v in features.as_array()]

        out = Image(header=msg.header, height=mask.shape[0], width=mask.shape[1], encoding="mono8",
                    is_bigendian=0, step=mask.shape[1])
        out.data = (mask.astype(np.uint8) * 255).tobytes()
        self._mask_pub.publish(out)
        layout = MultiArrayLayout(dim=[MultiArrayDimension(label=",".join(FEATURE_ORDER), size=len(FEATURE_ORDER),
                                                      stride=len(FEATURE_ORDER))],
                                  data_offset=0)
        self._features_pub.publish(Float32MultiArray(layout=layout, data=values))
        if features.visible:
            point = PointStamped()
            point.header.stamp = msg.header.stamp
            point.header.frame_id = self._frame
            point.point.x, point.point.y, point.point.z = values[1], 0.0, values[2]
            self._seroma_pub.publish(point)


def main(args: list[str] | None = None) -> None:
    """Entry point (``ros2 run us_perception segmentation_node``)."""
    rclpy.init(args=args)
    node = None
    try:
        node = SegmentationNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
