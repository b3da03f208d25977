"""``confidence_node``: /us/image -> /us/confidence, /us/confidence_moment.

A thin rclpy wrapper around `us_perception.ConfidenceMapper` / `confidence_map` and
`confidence_moment`:

- subscribes ``/us/image`` (sensor_msgs/Image mono8 / 8UC1, or 32FC1; sensor-data QoS, depth 1);
- publishes ``/us/confidence`` (32FC1 map in [0, 1], the image's header; sensor-data QoS) and
  ``/us/confidence_moment`` (std_msgs/Float32MultiArray, one dimension labelled
  ``moment,moment_normalised,mean_confidence``, data in that order; reliable, depth 10);
- the solve runs on worker threads that always take the newest frame: frames that arrive while
  they are busy replace each other (no backlog), and the executor keeps handling messages and
  parameter requests meanwhile. With ``workers`` = 1 one thread solves in this process; with
  ``workers`` = N > 1 (fast mode) N threads feed a ConfidenceMapPool of N processes, so N frames
  are solved at once (throughput x N on free cores, latency unchanged); a map older than one
  already published is dropped, so /us/confidence stamps only increase;
- a bad frame (wrong encoding, step or data size, empty or too small, NaN / inf in a 32FC1 image)
  is dropped with a throttled error; the node keeps running.

Parameters (config/confidence.yaml): ``alpha``, ``beta``, ``gamma`` (Karamalis random walk),
``mode`` (``fast``: state kept between frames; ``exact``: stateless reference computation),
``downsample`` (fast mode only; 1 = exact resolution), ``solver`` (fast mode: ``auto``, ``grid``
or ``cholmod``, see us_perception.confidence.mapper), ``threads`` (fast mode, grid solver: cores
one frame's solve uses, 1 or 2), ``workers`` (read-only: fixed at start-up).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout

from .confidence import ConfidenceMapPool, ConfidenceMapper, confidence_map
from .confidence.image import check_parameters
from .confidence.mapper import SOLVERS
from .confidence_moment import MOMENT_ORDER, confidence_moment

MODES = ("fast", "exact")
ERROR_THROTTLE_S = 2.0
WORKER_POLL_S = 0.1


def image_from_msg(msg: Image) -> np.ndarray:
    """(H, W) uint8 or float32 array of a mono8 / 8UC1 / 32FC1 Image; ValueError saying what is wrong."""
    if msg.encoding in ("mono8", "8UC1"):
        dtype, size = np.dtype(np.uint8), 1
    elif msg.encoding == "32FC1":
        dtype, size = np.dtype(">f4" if msg.is_bigendian else "<f4"), 4
    else:
        raise ValueError(f"encoding '{msg.encoding}' not supported (expected mono8, 8UC1 or 32FC1)")
    if msg.height == 0 or msg.width == 0:
        raise ValueError(f"empty image ({msg.width} x {msg.height})")
    if msg.step < msg.width * size or msg.step % size:
        raise ValueError(f"step {msg.step} does not fit width {msg.width} for {msg.encoding}")
    if len(msg.data) != msg.step * msg.height:
        raise ValueError(f"data holds {len(msg.data)} bytes, expected step x height = {msg.step} x {msg.height}")
    rows = np.frombuffer(bytes(msg.data), dtype=dtype).reshape(msg.height, msg.step // size)
    image = rows[:, : msg.width]
    if size == 4 and not np.all(np.isfinite(image)):
        raise ValueError("32FC1 image contains NaN or infinite values")
    return image.astype(dtype.newbyteorder("="), copy=False)


def confidence_msg(conf: np.ndarray, header: object) -> Image:
    """32FC1 little-endian Image of a confidence map with the given header."""
    height, width = conf.shape
    msg = Image(header=header, height=height, width=width, encoding="32FC1", is_bigendian=0, step=4 * width)
    msg.data = conf.astype("<f4").tobytes()
    return msg


def moment_msg(values: np.ndarray) -> Float32MultiArray:
    """Float32MultiArray [moment, moment_normalised, mean_confidence] with its labelled layout."""
    dim = MultiArrayDimension(label=",".join(MOMENT_ORDER), size=len(MOMENT_ORDER), stride=len(MOMENT_ORDER))
    return Float32MultiArray(layout=MultiArrayLayout(dim=[dim], data_offset=0), data=[float(v) for v in values])


@dataclass(frozen=True)
class MapperSettings:
    """What the node's parameters ask for."""

    alpha: float
    beta: float
    gamma: float
    mode: str
    downsample: int
    solver: str = "auto"
    workers: int = 1
    threads: int = 1

    def build(self) -> Callable[[np.ndarray], np.ndarray]:
        """The image -> map callable for these settings (ValueError if they are invalid).

        Thread-safe when workers > 1 (a ConfidenceMapPool); close it with `close_mapper`.
        """
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got '{self.mode}'")
        if self.mode == "exact":
            check_parameters(self.alpha, self.beta, self.gamma)
            return lambda image: confidence_map(image, self.alpha, self.beta, self.gamma)
        if self.workers > 1:
            return ConfidenceMapPool(self.alpha, self.beta, self.gamma, workers=self.workers,
                                     downsample=self.downsample, solver=self.solver, threads=self.threads)
        return ConfidenceMapper(self.alpha, self.beta, self.gamma, downsample=self.downsample, solver=self.solver,
                                threads=self.threads)


def close_mapper(compute: Callable[[np.ndarray], np.ndarray]) -> None:
    """Stop the worker processes of a pooled mapper (nothing to do for the others)."""
    if isinstance(compute, ConfidenceMapPool):
        compute.close()


def _float_param(text: str, lo: float, hi: float) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=text, floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    )


class ConfidenceNode(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__("confidence_node")
        p = self.declare_parameter
        p("alpha", 2.0, _float_param("depth attenuation coefficient of 1 - exp(-alpha d)", 0.0, 20.0))
        p("beta", 90.0, _float_param("edge weight sensitivity, w = exp(-beta s) + 1e-5", 0.1, 1000.0))
        p("gamma", 0.05, _float_param("penalty added to horizontal and diagonal edges", 0.0, 1.0))
        p("mode", "fast", ParameterDescriptor(description="fast (state kept between frames) | exact (stateless)",
                                              additional_constraints="one of: fast, exact"))
        p("downsample", 1, ParameterDescriptor(
            description="fast mode: solve on the image shrunk by this factor (1 = exact resolution)",
            integer_range=[IntegerRange(from_value=1, to_value=8, step=1)]))
        p("solver", "auto", ParameterDescriptor(
            description="fast mode solver: auto (grid if its C kernel builds, else cholmod) | grid | cholmod",
            additional_constraints="one of: " + ", ".join(SOLVERS)))
        p("threads", 1, ParameterDescriptor(
            description="fast mode, grid solver: cores one frame's solve uses (the two image halves at once)",
            integer_range=[IntegerRange(from_value=1, to_value=2, step=1)]))
        p("workers", 1, ParameterDescriptor(
            description="fast mode: frames solved at once, each in its own process (1 = in this process)",
            read_only=True, integer_range=[IntegerRange(from_value=1, to_value=8, step=1)]))
        self._lock = threading.Lock()
        self._settings = self._read_settings({})
        self._compute = self._settings.build()
        self._latest: Image | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._dropped = 0
        self._last_published: tuple[int, int] | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)

        sensor_in = QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability,
                               durability=qos_profile_sensor_data.durability,
                               history=qos_profile_sensor_data.history)
        self._conf_pub = self.create_publisher(Image, "/us/confidence", qos_profile_sensor_data)
        self._moment_pub = self.create_publisher(Float32MultiArray, "/us/confidence_moment", 10)
        self.create_subscription(Image, "/us/image", self._on_image, sensor_in)
        self._workers = [threading.Thread(target=self._work, name=f"confidence_worker_{k}", daemon=True)
                         for k in range(self._settings.workers)]
        for worker in self._workers:
            worker.start()
        self.get_logger().info(f"confidence map of /us/image: {self._settings}")

    def _read_settings(self, overrides: dict[str, object]) -> MapperSettings:
        def value(name: str) -> object:
            return overrides[name] if name in overrides else self.get_parameter(name).value

        return MapperSettings(alpha=float(value("alpha")), beta=float(value("beta")), gamma=float(value("gamma")),
                              mode=str(value("mode")), downsample=int(value("downsample")),
                              solver=str(value("solver")), workers=int(value("workers")),
                              threads=int(value("threads")))

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        settings = self._read_settings({param.name: param.value for param in params})
        try:
            compute = settings.build()
        except (ValueError, RuntimeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            old, self._settings, self._compute = self._compute, settings, compute
        close_mapper(old)  # frames already being solved on it finish first
        return SetParametersResult(successful=True)

    def _on_image(self, msg: Image) -> None:
        with self._lock:
            self._latest = msg  # a frame the worker has not started yet is replaced: newest wins
        self._wake.set()

    def _work(self) -> None:
        while not self._stop.is_set():
            if not self._wake.wait(WORKER_POLL_S):
                continue
            with self._lock:
                msg, self._latest = self._latest, None
                compute = self._compute
                self._wake.clear()
            if msg is not None:
                self._process(msg, compute)

    def _process(self, msg: Image, compute: Callable[[np.ndarray], np.ndarray]) -> None:
        try:
            conf = compute(image_from_msg(msg))
        except ValueError as exc:
            self._dropped += 1
            self.get_logger().error(f"dropped a bad /us/image frame ({self._dropped} so far): {exc}",
                                    throttle_duration_sec=ERROR_THROTTLE_S)
            return
        except Exception as exc:  # noqa: BLE001 - one failing frame must not stop the node
            self._dropped += 1
            self.get_logger().error(f"confidence map failed on a frame ({self._dropped} dropped so far): {exc!r}",
                                    throttle_duration_sec=ERROR_THROTTLE_S)
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        conf_msg, moment = confidence_msg(conf, msg.header), moment_msg(confidence_moment(conf).as_array())
        with self._lock:  # with several workers a later frame can finish first: never publish backwards
            if self._last_published is not None and stamp < self._last_published:
                return
            self._last_published = stamp
            self._conf_pub.publish(conf_msg)
            self._moment_pub.publish(moment)

    def destroy_node(self) -> None:
        self._stop.set()
        self._wake.set()
        for worker in self._workers:
            worker.join(timeout=5.0)
        close_mapper(self._compute)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = ConfidenceNode()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
