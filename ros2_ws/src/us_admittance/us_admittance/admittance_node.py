"""admittance_node: the thin rclpy wrapper around `controller.AdmittanceController`.

Subscribes ``/joint_states`` (sensor_msgs/JointState), ``/ft/wrench`` (geometry_msgs/WrenchStamped,
frame ``probe``, sensor-data QoS), ``/scan/target_pose`` (geometry_msgs/PoseStamped, ``world``).
Publishes ``/velocity_controller/commands`` (std_msgs/Float64MultiArray, 7 joint velocities,
panda_joint1..7) every ``1 / control_rate_hz`` s of the ROS clock (sim time with
``use_sim_time: true``), and ``/scan/status`` (diagnostic_msgs/DiagnosticStatus) at
``status_rate_hz`` and at once on any change of mode, state or fault.

Services: ``~/reset`` (std_srvs/Trigger: clear a latched fault, re-tare, hold the current pose);
``~/set_mode/hand_guiding``, ``~/set_mode/tracking``, ``~/set_mode/hold`` (std_srvs/Trigger; they
set the ``mode`` parameter, which can also be set directly). ``force.desired_n`` may change at run
time (the setpoint ramps); every other parameter is read-only.

Parameters: exactly the fields of `params.AdmittanceParams` (names, ranges, descriptions), loaded
from ``config/admittance.yaml``; invalid values stop the node at start with a message naming the
parameter. Bad messages (NaN/Inf, wrong lengths, wrong frame_id) are logged (throttled) and
ignored; the node never dies of an input.
"""
from __future__ import annotations

import sys
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, \
    SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from .controller import AdmittanceController, ControlOutput, State
from .kinematics import PandaProbeKinematics
from .params import MODES, AdmittanceParams, ParameterError, ParamSpec, specs

NODE_NAME = "admittance"
THROTTLE_S = 1.0
_ROS_TYPES = {
    (bool, False): ParameterType.PARAMETER_BOOL, (bool, True): ParameterType.PARAMETER_BOOL_ARRAY,
    (int, False): ParameterType.PARAMETER_INTEGER, (int, True): ParameterType.PARAMETER_INTEGER_ARRAY,
    (float, False): ParameterType.PARAMETER_DOUBLE, (float, True): ParameterType.PARAMETER_DOUBLE_ARRAY,
    (str, False): ParameterType.PARAMETER_STRING,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ROS descriptor of a parameter: type, description with unit, range, read-only flag."""
    text = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPES[(spec.kind, spec.length is not None)],
                            description=text, read_only=not spec.dynamic)
    constraints = []
    if spec.length is not None:
        constraints.append(f"exactly {spec.length} elements")
    if spec.low is not None:
        if spec.length is None and spec.kind is float:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
        elif spec.length is None and spec.kind is int:
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
        constraints.append(f"{'each element ' if spec.length else ''}in [{spec.low}, {spec.high}]")
    if spec.choices is not None:
        constraints.append(f"one of {list(spec.choices)}")
    d.additional_constraints = "; ".join(constraints)
    return d


class AdmittanceNode(Node):
    """Converts messages, owns the parameters, runs the controller on a ROS-clock timer."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.params = self._declare_parameters()  # raises ParameterError
        urdf = self.params.urdf_path
        if not urdf:
            from us_sim_bridge.robot_model import panda_probe_urdf_path

            urdf = str(panda_probe_urdf_path())
        self.controller = AdmittanceController(self.params, PandaProbeKinematics(urdf))
        self._last_key: tuple | None = None
        self._cycles = 0
        self._status_every = max(1, round(self.params.control_rate_hz / self.params.status_rate_hz))

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.command_pub = self.create_publisher(Float64MultiArray, "/velocity_controller/commands", reliable)
        self.status_pub = self.create_publisher(DiagnosticStatus, "/scan/status", reliable)
        self.create_subscription(JointState, "/joint_states", self._on_joint_state, reliable)
        self.create_subscription(WrenchStamped, "/ft/wrench", self._on_wrench, qos_profile_sensor_data)
        self.create_subscription(PoseStamped, "/scan/target_pose", self._on_target, reliable)
        self.create_service(Trigger, "~/reset", self._on_reset)
        for mode in MODES:
            self.create_service(Trigger, f"~/set_mode/{mode}", self._mode_service(mode))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.timer = self.create_timer(self.params.dt, self._on_timer)
        self.get_logger().info(
            f"admittance control at {self.params.control_rate_hz:g} Hz "
            f"({'sim' if self.get_parameter('use_sim_time').value else 'wall'} time), mode {self.params.mode}, "
            f"F_d {self.params.desired_force_n:g} N, hard limit {self.params.hard_force_limit_n:g} N, model {urdf}")

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> AdmittanceParams:
        values = {}
        for _, spec, default in specs():
            value = list(default) if isinstance(default, tuple) else default
            try:
                param = self.declare_parameter(spec.name, value, descriptor(spec))
            except ParameterException as exc:
                raise ParameterError(spec.name, str(exc)) from None
            values[spec.name] = param.value
        return AdmittanceParams.from_ros(values)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in parameters:
            if p.name == "mode":
                changes["mode"] = p.value
            elif p.name == "force.desired_n":
                changes["desired_force_n"] = p.value
        if not changes:
            return SetParametersResult(successful=True)
        try:
            updated = self.controller.params.with_values(**changes)
        except (ParameterError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if "mode" in changes:
            self.controller.set_mode(updated.mode)
            self.get_logger().info(f"mode -> {updated.mode}")
        if "desired_force_n" in changes:
            self.controller.set_desired_force(updated.desired_force_n)
            self.get_logger().info(f"desired force -> {updated.desired_force_n:g} N (ramped)")
        return SetParametersResult(successful=True)

    def _mode_service(self, mode: str):
        def handle(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            result = self.set_parameters([Parameter("mode", Parameter.Type.STRING, mode)])[0]
            response.success = result.successful
            response.message = f"mode {mode}" if result.successful else result.reason
            return response

        return handle

    # ------------------------------------------------------------------ inputs
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _warn_input(self, what: str, why: str) -> None:
        self.get_logger().error(f"ignored {what}: {why}", throttle_duration_sec=THROTTLE_S)

    def _feed(self, topic: str, setter, *args) -> None:
        """Hand one input sample to the controller; a refusal or an error is logged, never raised."""
        try:
            why = setter(*args, self._now())
        except Exception as exc:  # noqa: BLE001 - never die of an input
            why = f"{type(exc).__name__}: {exc}"
        if why:
            self._warn_input(topic, why)

    def _on_joint_state(self, msg: JointState) -> None:
        self._feed("/joint_states", self.controller.set_joint_state, list(msg.name),
                   np.asarray(msg.position, dtype=float))

    def _on_wrench(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        self._feed("/ft/wrench", self.controller.set_wrench, np.array([f.x, f.y, f.z, t.x, t.y, t.z]),
                   msg.header.frame_id)

    def _on_target(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self._feed("/scan/target_pose", self.controller.set_target, np.array([p.x, p.y, p.z]),
                   np.array([q.x, q.y, q.z, q.w]), msg.header.frame_id)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        fault = self.controller.faults.fault.value
        self.controller.reset()
        response.success = True
        response.message = f"reset (cleared fault: {fault}); re-activating"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ output
    def _on_timer(self) -> None:
        try:
            out = self.controller.step(self._now())  # never raises; a fault stops it instead
            self.command_pub.publish(Float64MultiArray(data=[float(v) for v in out.qdot]))
            self._publish_status(out)
        except Exception as exc:  # noqa: BLE001 - a broken publish must not kill the node
            self.get_logger().error(f"control cycle failed: {type(exc).__name__}: {exc}",
                                    throttle_duration_sec=THROTTLE_S)
            self.publish_zero()

    def _publish_status(self, out: ControlOutput) -> None:
        self._cycles += 1
        key = (out.mode, out.state, out.fault)
        changed = key != self._last_key
        if changed:
            text = f"mode {out.mode.value}, state {out.state.value}, fault {out.fault.value} {out.fault_detail}"
            if out.fault.value != "none":
                self.get_logger().error(text)
            else:
                self.get_logger().info(text)
        if changed or self._cycles % self._status_every == 0:
            self.status_pub.publish(status_message(out))
            self._last_key = key

    def publish_zero(self) -> None:
        """One zero-velocity command (on shutdown)."""
        self.command_pub.publish(Float64MultiArray(data=[0.0] * 7))


def status_message(out: ControlOutput) -> DiagnosticStatus:
    """/scan/status for one controller output."""
    if out.fault.value != "none":
        level, message = DiagnosticStatus.ERROR, f"fault {out.fault.value}: {out.fault_detail}"
    elif out.state is State.ACTIVE:
        level, message = (DiagnosticStatus.WARN if out.limits else DiagnosticStatus.OK), f"active ({out.mode.value})"
    else:
        level, message = DiagnosticStatus.WARN, f"{out.state.value}" + (f": stale {','.join(out.stale)}" if out.stale else "")
    return DiagnosticStatus(level=level, name="admittance", message=message, hardware_id="panda_us_probe",
                            values=[KeyValue(key=k, value=v) for k, v in out.status_values()])


def main(args: list[str] | None = None) -> None:
    """Entry point of ``lib/us_admittance/admittance_node``."""
    rclpy.init(args=args)
    try:
        node = AdmittanceNode()
    except ParameterError as exc:
        print(f"admittance_node: refusing to start: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if rclpy.ok():
            node.publish_zero()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
