"""fault_relay: puts transport and sensor faults on edges of the graph, through the real topics.

Each channel republishes one topic with the faults of `us_sim_bridge.faults` (all off at start:
a pass-through). The graph remaps the producer's output onto the channel's input:

    channel   in (remap the producer's topic here)   out              type, QoS
    image     /us/image_raw   (sim)                  /us/image        sensor_msgs/Image, sensor data
    mask      /us/mask_raw    (segmentation)         /us/mask         sensor_msgs/Image, sensor data
    features  /us/features_raw (segmentation)        /us/features     std_msgs/Float32MultiArray, reliable
    wrench    /ft/wrench_raw  (sim)                  /ft/wrench       geometry_msgs/WrenchStamped, sensor data

Parameters (all dynamic, so a test or ``usscan evaluate --faults`` switches a fault on mid-scan):
``channels`` (read-only: which channels to relay), and per channel ``<channel>.drop_fraction``,
``<channel>.delay_s`` (wall s), ``<channel>.garbage``; for the wrench also ``wrench.noise_rms_n`` and
``wrench.bias_n`` (probe frame, N); ``seed``. Stamps and frame ids pass unchanged, so a delayed
message arrives old, as it would over a slow link. A message the relay cannot handle (a garbage
fault on an unreadable payload) is passed as it came, with a throttled warning.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray

from us_common.parameters import ParameterError, ParameterSpec
from us_common.ros import qos
from us_common.ros.conversions import fill_wrench, wrench_to_array
from us_common.ros.node_main import node_main, quiet_shutdown
from us_common.ros.parameters import NodeParameters

from .faults import MAX_DELAY_S, ChannelFaults, FaultChannel

NODE_NAME = "fault_relay"
THROTTLE_S = 1.0
TICK_S = 0.002  # how often held (delayed) messages are checked (wall s)


@dataclass(frozen=True)
class ChannelTopics:
    """One channel's topics, type and QoS."""

    source: str
    sink: str
    msg_type: type
    qos: QoSProfile


CHANNELS: dict[str, ChannelTopics] = {
    "image": ChannelTopics("/us/image_raw", "/us/image", Image, qos.SENSOR),
    "mask": ChannelTopics("/us/mask_raw", "/us/mask", Image, qos.SENSOR),
    "features": ChannelTopics("/us/features_raw", "/us/features", Float32MultiArray, qos.RELIABLE),
    "wrench": ChannelTopics("/ft/wrench_raw", "/ft/wrench", WrenchStamped, qos.SENSOR),
}


def _channel_specs(name: str) -> tuple[ParameterSpec, ...]:
    specs = (
        ParameterSpec(f"{name}.drop_fraction", 0.0, f"share of {name} messages dropped", "", 0.0, 1.0, dynamic=True),
        ParameterSpec(f"{name}.delay_s", 0.0, f"every {name} message goes out this long after it came (wall time)",
                      "s", 0.0, MAX_DELAY_S, dynamic=True),
        ParameterSpec(f"{name}.garbage", False, f"replace the {name} payload (NaN arrays, random pixels)",
                      dynamic=True),
    )
    if name == "wrench":
        specs += (
            ParameterSpec("wrench.noise_rms_n", 0.0, "white noise on each force axis, rms", "N", 0.0, 100.0,
                          dynamic=True),
            ParameterSpec("wrench.bias_n", [0.0, 0.0, 0.0], "constant force added, probe frame", "N", -100.0, 100.0,
                          length=3, dynamic=True),
        )
    return specs


SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("channels", ",".join(CHANNELS), f"comma-separated channels to relay, of {list(CHANNELS)}"),
    ParameterSpec("seed", 0, "seed of the drops, garbage and noise (applied at start)", "", 0, 2**31 - 1),
    *(spec for name in CHANNELS for spec in _channel_specs(name)),
)


def channel_faults(values: dict[str, Any], name: str) -> ChannelFaults:
    """The `ChannelFaults` of channel ``name`` from the node's parameter values."""
    wrench = name == "wrench"
    return ChannelFaults(
        drop_fraction=float(values[f"{name}.drop_fraction"]), delay_s=float(values[f"{name}.delay_s"]),
        garbage=bool(values[f"{name}.garbage"]),
        noise_rms_n=float(values["wrench.noise_rms_n"]) if wrench else 0.0,
        bias_n=tuple(float(b) for b in values["wrench.bias_n"]) if wrench else (0.0, 0.0, 0.0))


def channel_names(text: str) -> tuple[str, ...]:
    """The channels of the ``channels`` parameter; raises ParameterError for an unknown one."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = sorted(set(names) - set(CHANNELS))
    if unknown:
        raise ParameterError(f"channels: unknown {unknown}, known {list(CHANNELS)}")
    return names


def _validate(values: dict[str, Any]) -> None:
    for name in channel_names(values["channels"]):
        channel_faults(values, name)


class FaultRelayNode(Node):
    """One subscription and one publisher per channel, and a wall-clock timer for delayed messages."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, SPECS, validate=_validate, apply=self._apply)
        values = self.parameters.values
        self.names = channel_names(values["channels"])
        self.channels: dict[str, FaultChannel] = {
            name: FaultChannel(channel_faults(values, name), seed=int(values["seed"]) + i)
            for i, name in enumerate(self.names)}
        self.pubs = {}
        for name in self.names:
            topics = CHANNELS[name]
            self.pubs[name] = self.create_publisher(topics.msg_type, topics.sink, topics.qos)
            self.create_subscription(topics.msg_type, topics.source, lambda msg, n=name: self._on_message(n, msg),
                                     topics.qos)
        self.create_timer(TICK_S, self._release, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info("relaying " + ", ".join(f"{CHANNELS[n].source} -> {CHANNELS[n].sink}"
                                                        for n in self.names) + " (no faults yet)")

    def _apply(self, changes: dict[str, Any]) -> None:
        for name, channel in self.channels.items():
            faults = channel_faults(self.parameters.values, name)
            if faults != channel.faults:
                channel.configure(faults)
                self.get_logger().info(f"{name}: {faults if faults.active else 'no faults'}")

    def _on_message(self, name: str, msg: Any) -> None:
        channel = self.channels[name]
        try:
            self._corrupt(name, channel, msg)
        except (ValueError, TypeError) as exc:
            self.get_logger().warning(f"{name}: passed unchanged, cannot apply the fault ({exc})",
                                      throttle_duration_sec=THROTTLE_S)
        for out in channel.push(msg, time.monotonic()):
            self._publish(name, out)

    @staticmethod
    def _corrupt(name: str, channel: FaultChannel, msg: Any) -> None:
        faults = channel.faults
        if name == "wrench" and (faults.garbage or faults.noise_rms_n > 0 or any(faults.bias_n)):
            fill_wrench(msg.wrench, channel.wrench(wrench_to_array(msg.wrench)))
        elif faults.garbage and isinstance(msg, Float32MultiArray):
            msg.data = channel.array(np.array(msg.data, float)).astype(np.float32).tolist()
        elif faults.garbage and isinstance(msg, Image):
            msg.data = channel.image(np.frombuffer(bytes(msg.data), np.uint8)).tobytes()

    def _release(self) -> None:
        now = time.monotonic()
        for name, channel in self.channels.items():
            for msg in channel.due(now):
                self._publish(name, msg)

    def _publish(self, name: str, msg: Any) -> None:
        with quiet_shutdown(self.context):
            self.pubs[name].publish(msg)


main = node_main(FaultRelayNode, "fault_relay")

if __name__ == "__main__":
    sys.exit(main())
