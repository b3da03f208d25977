"""admittance_node: the thin rclpy wrapper around `controller.AdmittanceController`.

Subscribes ``/joint_states`` (sensor_msgs/JointState), ``/ft/wrench`` (geometry_msgs/WrenchStamped,
frame ``probe``, sensor-data QoS), ``/scan/target_pose`` (geometry_msgs/PoseStamped, ``world``).
Publishes ``/velocity_controller/commands`` (std_msgs/Float64MultiArray, 7 joint velocities,
panda_joint1..7) every ``1 / control_rate_hz`` s of the ROS clock (sim time with
``use_sim_time: true``) -- or, with ``lockstep: true``, once per /joint_states sample at its stamp,
when the /ft/wrench of the same stamp is in, naming that stamp (`us_common.ros.frame_done.stamped_command`:
the sim's lockstep waits for that command and applies it one state later; a target
stamped ahead of the state then takes effect at its stamp, the navigator's fixed latency) -- and ``/scan/status`` (diagnostic_msgs/DiagnosticStatus) at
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

import math
import sys
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from us_common.robot_description import panda_probe_urdf_path
from us_common.ros import qos
from us_common.ros.conversions import ns_to_s, stamp_ns, wrench_to_array
from us_common.ros.frame_done import stamped_command
from us_common.ros.node_main import node_main, quiet_shutdown
from us_common.ros.parameters import NodeParameters

from .controller import AdmittanceController, ControlOutput, State
from .kinematics import PandaProbeKinematics
from .params import MODES, AdmittanceParams, ros_specs

NODE_NAME = "admittance"
PENDING_SAMPLES = 50  # lockstep: unpaired samples kept at most (0.2 s at 250 Hz)
THROTTLE_S = 1.0
# dynamic parameters: ROS name -> AdmittanceParams field
_DYNAMIC = {"mode": "mode", "force.desired_n": "desired_force_n"}


class AdmittanceNode(Node):
    """Converts messages, owns the parameters, runs the controller on a ROS-clock timer."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, ros_specs(), validate=self._validate, apply=self._apply)
        self.params = AdmittanceParams.from_ros(self.parameters.values)  # raises ParameterError
        urdf = self.params.urdf_path or str(panda_probe_urdf_path())
        self.controller = AdmittanceController(self.params, PandaProbeKinematics(urdf))
        self._last_key: tuple | None = None
        self._status_period_s = 1.0 / self.params.status_rate_hz
        self._status_slot: int | None = None  # the node-clock slot (of one status period) last reported
        self._state_ns = -1  # lockstep: the stamp (ns) of the state sample of the current cycle
        self._cycle_ns = -1  # lockstep: the stamp of the last cycle
        self._pending_joints: dict[int, JointState] = {}  # lockstep: samples waiting for their pair, by stamp
        self._pending_wrenches: dict[int, WrenchStamped] = {}
        self._due_targets: deque[tuple[int, PoseStamped]] = deque()  # lockstep: targets stamped ahead

        self.command_pub = self.create_publisher(Float64MultiArray, "/velocity_controller/commands", qos.RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticStatus, "/scan/status", qos.RELIABLE)
        # the target first: the executor serves ready subscriptions in creation order, so a target that
        # came with a state sample is in before that sample's cycle (the lockstep's determinism)
        self.create_subscription(PoseStamped, "/scan/target_pose", self._on_target, qos.RELIABLE)
        self.create_subscription(JointState, "/joint_states", self._on_joint_state, qos.RELIABLE)
        self.create_subscription(WrenchStamped, "/ft/wrench", self._on_wrench, qos.SENSOR)
        self.create_service(Trigger, "~/reset", self._on_reset)
        for mode in MODES:
            self.create_service(Trigger, f"~/set_mode/{mode}", self._mode_service(mode))
        self.timer = None if self.params.lockstep else self.create_timer(self.params.dt, self._cycle)
        clock = ("one cycle per state sample (lockstep)" if self.params.lockstep
                 else f"{'sim' if self.get_parameter('use_sim_time').value else 'wall'} time")
        self.get_logger().info(
            f"admittance control at {self.params.control_rate_hz:g} Hz ({clock}), mode {self.params.mode}, "
            f"F_d {self.params.desired_force_n:g} N, hard limit {self.params.hard_force_limit_n:g} N, model {urdf}")

    # ------------------------------------------------------------------ parameters
    def _validate(self, values: dict[str, Any]) -> None:
        AdmittanceParams.from_ros(values)  # no side effects: raises ParameterError

    def _apply(self, changes: dict[str, Any]) -> None:
        updated = self.controller.params.with_values(
            **{_DYNAMIC[name]: value for name, value in changes.items() if name in _DYNAMIC})
        if "mode" in changes:
            self.controller.set_mode(updated.mode)
            self.get_logger().info(f"mode -> {updated.mode}")
        if "force.desired_n" in changes:
            self.controller.set_desired_force(updated.desired_force_n)
            self.get_logger().info(f"desired force -> {updated.desired_force_n:g} N (ramped)")

    def _mode_service(self, mode: str):
        def handle(_request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            result = self.set_parameters([Parameter("mode", Parameter.Type.STRING, mode)])[0]
            response.success = result.successful
            response.message = f"mode {mode}" if result.successful else result.reason
            return response

        return handle

    # ------------------------------------------------------------------ inputs
    def _now(self) -> float:
        if self.params.lockstep and self._state_ns >= 0:
            return ns_to_s(self._state_ns)
        return ns_to_s(self.get_clock().now().nanoseconds)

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
        if self.params.lockstep:
            self._hold_for_cycle(self._pending_joints, msg)
            return
        self._feed_joint_state(msg)

    def _feed_joint_state(self, msg: JointState) -> None:
        self._feed("/joint_states", self.controller.set_joint_state, list(msg.name),
                   np.asarray(msg.position, dtype=float))

    def _on_wrench(self, msg: WrenchStamped) -> None:
        if self.params.lockstep:
            self._hold_for_cycle(self._pending_wrenches, msg)
            return
        self._feed_wrench(msg)

    def _feed_wrench(self, msg: WrenchStamped) -> None:
        self._feed("/ft/wrench", self.controller.set_wrench, wrench_to_array(msg.wrench), msg.header.frame_id)

    def _hold_for_cycle(self, pending: dict, msg: JointState | WrenchStamped) -> None:
        """Lockstep: keep a sample by its stamp until its pair is in, then run the cycles now due."""
        pending[stamp_ns(msg.header)] = msg
        self._lockstep_cycles()

    def _lockstep_cycles(self) -> None:
        """Lockstep: one cycle, in stamp order, for each stamp whose joint state and wrench are both in.

        The sim may send the next state sample before this cycle's command is out (it waits one
        state behind), so samples are kept by stamp and fed to the controller only at their cycle.
        """
        joints, wrenches = self._pending_joints, self._pending_wrenches
        for stamp in sorted(set(joints) & set(wrenches)):
            if stamp > self._cycle_ns:
                self._cycle_ns = self._state_ns = stamp
                self._feed_joint_state(joints[stamp])
                self._feed_wrench(wrenches[stamp])
                while self._due_targets and self._due_targets[0][0] <= stamp:
                    self._take_target(self._due_targets.popleft()[1])
                self._cycle()
        for pending in (joints, wrenches):  # what can no longer be paired: older than the last cycle
            for stamp in [k for k in pending if k <= self._cycle_ns] + sorted(pending)[:-PENDING_SAMPLES]:
                pending.pop(stamp, None)

    def _on_target(self, msg: PoseStamped) -> None:
        if self.params.lockstep and stamp_ns(msg.header) > self._state_ns >= 0:
            self._due_targets.append((stamp_ns(msg.header), msg))
            return
        self._take_target(msg)

    def _take_target(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self._feed("/scan/target_pose", self.controller.set_target, np.array([p.x, p.y, p.z]),
                   np.array([q.x, q.y, q.z, q.w]), msg.header.frame_id)

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        fault = self.controller.faults.fault.value
        self._due_targets.clear()
        self.controller.reset()
        response.success = True
        response.message = f"reset (cleared fault: {fault}); re-activating"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ output
    def _cycle(self) -> None:
        """One control cycle: step the controller, publish the command and the status."""
        try:
            with quiet_shutdown(self.context):  # a stop mid-cycle is not an error
                out = self.controller.step(self._now())  # never raises; a fault stops it instead
                self.command_pub.publish(stamped_command(out.qdot, self._cycle_ns) if self.params.lockstep
                                         else Float64MultiArray(data=[float(v) for v in out.qdot]))
                self._publish_status(out)
        except Exception as exc:  # noqa: BLE001 - a broken publish must not kill the node
            self.get_logger().error(f"control cycle failed: {type(exc).__name__}: {exc}",
                                    throttle_duration_sec=THROTTLE_S)
            self.publish_zero()

    def _publish_status(self, out: ControlOutput) -> None:
        """The status on a change, and in the first cycle of each status period of the node's clock.

        By the clock, not by a count of cycles: a starved process runs fewer cycles, and its status
        must still come every period (the navigator takes a silent controller for a dead one).
        """
        slot = math.floor(self._now() / self._status_period_s + 1e-6)
        key = (out.mode, out.state, out.fault)
        changed = key != self._last_key
        if changed:
            text = f"mode {out.mode.value}, state {out.state.value}, fault {out.fault.value} {out.fault_detail}"
            if out.fault.value != "none":
                self.get_logger().error(text)
            else:
                self.get_logger().info(text)
        if changed or slot != self._status_slot:
            self.status_pub.publish(status_message(out))
            self._last_key = key
            self._status_slot = slot

    def publish_zero(self) -> None:
        """One zero-velocity command (on shutdown)."""
        self.command_pub.publish(Float64MultiArray(data=[0.0] * 7))

    def destroy_node(self) -> None:
        """A last zero command while the context is up, then destroy the node."""
        with quiet_shutdown(self.context):
            if self.context.ok():
                self.publish_zero()
        super().destroy_node()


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


main = node_main(AdmittanceNode, "admittance_node")

if __name__ == "__main__":
    sys.exit(main())
