"""sim_node: the thin rclpy wrapper around `world.SimWorld` (headless, the source of /clock).

The node drives the simulation itself: a loop steps the physics at ``physics_rate_hz`` of sim time
and publishes, paced to ``real_time_factor`` x real time (0: as fast as possible); an executor
thread serves the subscriptions and services. Sim time restarts from the scenario's t = 0 at each
reset but /clock keeps increasing across resets.

Publishes (frames and QoS as in ARCHITECTURE.md):
  /clock (rosgraph_msgs/Clock, best effort, depth 1), /joint_states (sensor_msgs/JointState,
  panda_joint1..7: position, velocity, effort), /ft/wrench (geometry_msgs/WrenchStamped, ``probe``,
  sensor data; sign convention in `us_sim_bridge.ft_sensor`), /probe/pose (geometry_msgs/PoseStamped,
  ``world``) -- all every ``1 / state_rate_hz`` s of sim time;
  /us/image (sensor_msgs/Image mono8, frame ``probe``, rows = depth, sensor data),
  /sim/ground_truth/mask (sensor_msgs/Image mono8, 0 / 255) and /sim/ground_truth/seroma
  (geometry_msgs/PointStamped, ``probe``, stamp of the image) -- every ``1 / image_rate_hz`` s;
  /us/image_info (std_msgs/Float32MultiArray [row_spacing_m, col_spacing_m], latched) and
  /sim/scenario (std_msgs/String, the scenario's JSON object, latched, re-sent at each reset).
Subscribes: /velocity_controller/commands (std_msgs/Float64MultiArray, 7 joint velocities, rad/s;
  none for ``command_timeout_s`` of sim time -> zero), /sim/hand_wrench (geometry_msgs/WrenchStamped,
  frame ``world``: force at and torque about the probe origin; held until ``hand_wrench_timeout_s``).
Service: ~/reset (std_srvs/Trigger): loads the scenario the parameters select (scenario_file +
  scenario_index, or seed). Bad input (wrong length, NaN/Inf, wrong frame, a scenario that is
  invalid or out of reach) is refused with a logged error; the robot stays where it is.
"""
from __future__ import annotations

import array
import json
import sys
import threading
import time
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float32MultiArray, Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from .sim_params import SPECS, ParameterError, ParamSpec, SimNodeParams, scenario_from_params
from .world import SimWorld

NODE_NAME = "sim"
THROTTLE_S = 1.0
HAND_FRAMES = ("world", "panda_link0")


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ROS descriptor: description with unit, range, read-only unless dynamic."""
    d = ParameterDescriptor(name=spec.name, description=spec.description + (f" [{spec.unit}]" if spec.unit else ""),
                            read_only=not spec.dynamic)
    if spec.low is not None and spec.length is None:
        if isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    elif spec.low is not None:
        d.additional_constraints = f"exactly {spec.length} elements, each in [{spec.low}, {spec.high}]"
    return d


def _stamp(msg_header, ns: int) -> None:
    msg_header.stamp.sec = ns // 1_000_000_000
    msg_header.stamp.nanosec = ns % 1_000_000_000


class SimNode(Node):
    """Owns the world, the parameters and the publishers; `run` is the stepping loop."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        values = {s.name: self.declare_parameter(s.name, s.default, descriptor(s)).value for s in SPECS}
        self.params = SimNodeParams.from_values(values)  # raises ParameterError
        self.world = SimWorld(self.params.sim_config())
        self._lock = threading.Lock()  # the world: stepped by the loop, reset by the service
        self._loaded = False
        self._offset_ns = 0  # /clock at the world's t = 0
        self._step_ns = 1_000_000_000 / self.params["physics_rate_hz"]
        self._command = np.zeros(7)
        self._command_ns = -(1 << 62)
        self._hand_ns = -(1 << 62)
        self._hand_on = False
        self._next_image_ns = 0
        self._image_period_ns = (round(1e9 / self.params["image_rate_hz"]) if self.params["image_rate_hz"] > 0
                                 else 0)
        self._pace_anchor: tuple[float, int] | None = None
        self._rtf = self.params["real_time_factor"]

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.clock_pub = self.create_publisher(Clock, "/clock",
                                               QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.joint_pub = self.create_publisher(JointState, "/joint_states", reliable)
        self.wrench_pub = self.create_publisher(WrenchStamped, "/ft/wrench", qos_profile_sensor_data)
        self.pose_pub = self.create_publisher(PoseStamped, "/probe/pose", reliable)
        self.image_pub = self.create_publisher(Image, "/us/image", qos_profile_sensor_data)
        self.mask_pub = self.create_publisher(Image, "/sim/ground_truth/mask", reliable)
        self.seroma_pub = self.create_publisher(PointStamped, "/sim/ground_truth/seroma", reliable)
        self.info_pub = self.create_publisher(Float32MultiArray, "/us/image_info", latched)
        self.scenario_pub = self.create_publisher(String, "/sim/scenario", latched)
        self.create_subscription(Float64MultiArray, "/velocity_controller/commands", self._on_command, reliable)
        self.create_subscription(WrenchStamped, "/sim/hand_wrench", self._on_hand_wrench, reliable)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._make_messages()
        self.info_pub.publish(self._image_info())

        self._log_reset(*self._reset_world())
        self.get_logger().info(
            f"physics {self.params['physics_rate_hz']:g} Hz, "
            f"state {1e9 / (self._step_ns * self.params.steps_per_state):g} Hz, "
            f"images {self.params['image_rate_hz']:g} Hz, real-time factor {self._rtf:g} (0 = as fast as possible)")

    # ------------------------------------------------------------------ messages
    def _make_messages(self) -> None:
        self._clock_msg = Clock()
        self._joint_msg = JointState()
        self._joint_msg.name = list(self.world.joint_names)
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = "probe"
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = "world"
        plane = self.world.config.plane
        self._image_msg = Image(height=plane.height_px, width=plane.width_px, encoding="mono8", is_bigendian=0,
                                step=plane.width_px)
        self._image_msg.header.frame_id = "probe"
        self._mask_msg = Image(height=plane.height_px, width=plane.width_px, encoding="mono8", is_bigendian=0,
                               step=plane.width_px)
        self._mask_msg.header.frame_id = "probe"
        self._seroma_msg = PointStamped()
        self._seroma_msg.header.frame_id = "probe"

    def _image_info(self) -> Float32MultiArray:
        plane = self.world.config.plane
        msg = Float32MultiArray()
        msg.layout.dim = [MultiArrayDimension(label="row_spacing_m,col_spacing_m", size=2, stride=2)]
        msg.data = [float(plane.row_spacing_m), float(plane.col_spacing_m)]
        return msg

    def now_ns(self) -> int:
        """The sim clock (ns): what /clock publishes."""
        return self._offset_ns + round(self.world.step_count * self._step_ns)

    def _publish_state(self, ns: int) -> None:
        w = self.world
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        self.clock_pub.publish(self._clock_msg)
        position, velocity, effort = w.joint_state()
        js = self._joint_msg
        _stamp(js.header, ns)
        js.position, js.velocity, js.effort = position.tolist(), velocity.tolist(), effort.tolist()
        self.joint_pub.publish(js)
        wrench = w.wrench_probe()
        m = self._wrench_msg
        _stamp(m.header, ns)
        m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = (float(v) for v in wrench[:3])
        m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = (float(v) for v in wrench[3:])
        self.wrench_pub.publish(m)
        pose = w.probe_pose_world()
        p = self._pose_msg
        _stamp(p.header, ns)
        p.pose.position.x, p.pose.position.y, p.pose.position.z = (float(v) for v in pose.position)
        x, y, z, qw = (float(v) for v in Rotation.from_matrix(pose.rotation).as_quat())
        p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w = x, y, z, qw
        self.pose_pub.publish(p)

    def _publish_image(self, ns: int) -> None:
        frame = self.world.render()
        img = self._image_msg
        _stamp(img.header, ns)
        img.data = array.array("B", frame.image.tobytes())
        self.image_pub.publish(img)
        mask = self._mask_msg
        _stamp(mask.header, ns)
        mask.data = array.array("B", (frame.mask.astype(np.uint8) * 255).tobytes())
        self.mask_pub.publish(mask)
        s = self._seroma_msg
        _stamp(s.header, ns)
        s.point.x, s.point.y, s.point.z = (float(v) for v in frame.seroma_center_probe)
        self.seroma_pub.publish(s)

    # ------------------------------------------------------------------ inputs
    def _on_command(self, msg: Float64MultiArray) -> None:
        values = np.asarray(msg.data, dtype=float)
        now = self.now_ns()
        if values.shape != (7,) or not np.all(np.isfinite(values)):
            self._command = np.zeros(7)  # refuse: no motion
            self._command_ns = now
            self.get_logger().error(
                f"refused velocity command {values.tolist()}: need 7 finite joint velocities (rad/s); holding still",
                throttle_duration_sec=THROTTLE_S)
            return
        self._command = values
        self._command_ns = now

    def _on_hand_wrench(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        values = np.array([f.x, f.y, f.z, t.x, t.y, t.z])
        if msg.header.frame_id not in HAND_FRAMES or not np.all(np.isfinite(values)):
            self.get_logger().error(
                f"refused hand wrench in frame '{msg.header.frame_id}' {values.tolist()}: need finite values in "
                f"frame 'world'", throttle_duration_sec=THROTTLE_S)
            return
        with self._lock:
            if self._loaded:
                self.world.apply_hand_wrench(values[:3], values[3:])
                self._hand_on = True
            self._hand_ns = self.now_ns()

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        specs = {s.name: s for s in SPECS}
        for p in parameters:
            spec = specs.get(p.name)
            if spec is None:
                continue
            try:
                SimNodeParams.from_values({**self.params.values, p.name: p.value})
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        for p in parameters:
            if p.name == "real_time_factor":
                self._rtf = float(p.value)
                self._pace_anchor = None
        return SetParametersResult(successful=True)

    def _current_params(self) -> SimNodeParams:
        values = dict(self.params.values)
        for name in ("scenario_file", "scenario_index", "seed"):
            values[name] = self.get_parameter(name).value
        return SimNodeParams.from_values(values)

    def _reset_world(self) -> tuple[bool, str]:
        """Load the scenario the parameters select; on failure the world stays as it was."""
        try:
            params = self._current_params()
            scenario = scenario_from_params(params, self.world.config.area)
            with self._lock:
                end_ns = self.now_ns()
                self.world.reset(scenario)
                if self._loaded:
                    self._offset_ns = end_ns + round(self._step_ns)
                self._loaded = True
                self._command = np.zeros(7)
                self._command_ns = -(1 << 62)
                self._hand_on = False
                self._next_image_ns = self.now_ns()
                self._pace_anchor = None
                self._publish_state(self.now_ns())
            self.scenario_pub.publish(String(data=json.dumps(scenario.to_json())))
        except (ValueError, FileNotFoundError, OSError) as exc:
            return False, f"reset refused: {exc}"
        contact = self.world.contact()
        return True, (f"loaded scenario '{scenario.name}': probe at the start pose, "
                      f"{contact.normal_force_n:.2f} N contact ({contact.indentation_m * 1e3:.2f} mm)")

    def _log_reset(self, ok: bool, message: str) -> None:
        if ok:
            self.get_logger().info(message)
        else:
            self.get_logger().error(message)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok, message = self._reset_world()
        self._log_reset(ok, message)
        response.success, response.message = ok, message
        return response

    # ------------------------------------------------------------------ loop
    def step_once(self) -> None:
        """One physics step with the current inputs, then whatever is due for publishing."""
        with self._lock:
            if not self._loaded:
                return
            now = self.now_ns()
            command = self._command if now - self._command_ns <= self.params["command_timeout_s"] * 1e9 else None
            if self._hand_on and now - self._hand_ns > self.params["hand_wrench_timeout_s"] * 1e9:
                self.world.apply_hand_wrench(np.zeros(3), np.zeros(3))
                self._hand_on = False
            self.world.step(np.zeros(7) if command is None else command)
            now = self.now_ns()
            if self.world.step_count % self.params.steps_per_state == 0:
                self._publish_state(now)
            if self._image_period_ns and now >= self._next_image_ns:
                self._publish_image(now)
                self._next_image_ns += self._image_period_ns

    def _pace(self) -> None:
        """Sleep so that sim time runs at ``real_time_factor`` x wall time (no catch-up bursts)."""
        if self._rtf <= 0:
            return
        now_ns, wall = self.now_ns(), time.monotonic()
        if self._pace_anchor is None:
            self._pace_anchor = (wall, now_ns)
            return
        wall0, sim0 = self._pace_anchor
        ahead = wall0 + (now_ns - sim0) * 1e-9 / self._rtf - wall
        if ahead > 0.001:
            time.sleep(ahead)
        elif ahead < -0.25:  # far behind (CPU starved): do not try to catch up
            self._pace_anchor = (wall, now_ns)

    def run(self) -> None:
        """The stepping loop, until the ROS context shuts down."""
        while self.context.ok():
            if not self._loaded:
                time.sleep(0.01)
                continue
            self.step_once()
            self._pace()


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = SimNode()
    except (ParameterError, ValueError) as exc:
        print(f"sim_node: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def spin() -> None:
        # a callback that raises must not stop the node: log it and keep serving
        while node.context.ok():
            try:
                executor.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, KeyboardInterrupt):
                return
            except Exception as exc:  # noqa: BLE001 - anything a callback raises
                if not node.context.ok():
                    return
                node.get_logger().error(f"callback failed: {exc!r}", throttle_duration_sec=THROTTLE_S)

    thread = threading.Thread(target=spin, name="sim_node_executor", daemon=True)
    thread.start()
    try:
        node.run()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()  # stops the executor thread's loop
        thread.join(timeout=2.0)
        executor.shutdown(timeout_sec=1.0)
        node.world.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
