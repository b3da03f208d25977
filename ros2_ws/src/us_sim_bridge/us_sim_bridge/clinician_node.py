"""clinician_node: the thin rclpy wrapper around `clinician.Clinician` (the simulated clinician's hand).

Subscribes: /sim/scenario (std_msgs/String, the scenario's JSON, latched: each one loads its
  expert path, `clinician.plan_demonstration` with the ``seed`` parameter), /probe/pose
  (geometry_msgs/PoseStamped, ``world``), /scan/status (diagnostic_msgs/DiagnosticStatus: the
  admittance controller's, by ``controller_status_name``), /us/features (std_msgs/Float32MultiArray,
  labelled; used with ``require_image_centred``).
Publishes: /sim/hand_wrench (geometry_msgs/WrenchStamped, ``world``: force at and torque about the
  probe origin) every ``1 / control_rate_hz`` s of the node clock (sim time) while guiding, one zero
  wrench when it ends; with ``lockstep`` one for every /probe/pose instead (stamped with the pose's
  stamp, zero when not guiding), the hand stepped on the pose's time: the sim's ``lockstep.hand``
  applies it at that sample's turn, so a demonstration does not depend on the machine's speed;
  /scan/status (diagnostic_msgs/DiagnosticStatus, name = the node name, message = the state,
  values: state, reason, centred, scenario, progress, path_error_mm, max_path_error_mm,
  roll_error_deg, elapsed_s, path_duration_s) at ``status_rate_hz`` and at once on a change of state.
Service: ~/start (std_srvs/Trigger): switch the controller to hand guiding
  (``controller_mode_service``) and demonstrate the loaded scenario; ``start_on_launch`` does
  the same for the first scenario. A new scenario (a sim reset) ends a running demonstration and
  loads the next one (state idle).
Bad input (an unreadable scenario, a pose or status that does not parse) is logged (throttled) and
ignored; the node never dies of a message.
"""
from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32MultiArray, String
from std_srvs.srv import Trigger

from us_common.geometry import Pose
from us_common.ros import qos
from us_common.ros.conversions import fill_wrench, pose_from_msg, set_stamp
from us_common.ros.node_main import guarded, node_main, quiet_shutdown
from us_common.ros.parameters import NodeParameters

from .clinician import Clinician, ControllerView, HandCommand, Phase, controller_view, image_shows_centred, \
    plan_demonstration
from .clinician_params import SPECS, ClinicianNodeParams
from .scenario import Scenario, scenario_from_json

NODE_NAME = "clinician"
THROTTLE_S = 1.0
WORLD_FRAMES = ("world", "panda_link0")
NEWEST_RELIABLE = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)


class ClinicianNode(Node):
    """Owns the clinician core, the parameters, the subscriptions and the hand publisher."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, SPECS, validate=ClinicianNodeParams.from_values)
        self.params = ClinicianNodeParams.from_values(self.parameters.values)  # raises ParameterError
        self.clinician = Clinician(self.params.hand)
        self.scenario: Scenario | None = None
        self._path_duration_s = 0.0
        self._started_once = False
        self._mode_pending = False  # a hand-guiding request to send to the controller
        self._pose: tuple[Pose, float] | None = None  # pose, received at (node clock, s)
        self._controller: tuple[ControllerView, float] | None = None
        self._setpoint: float | None = None
        self._features: tuple[bool, float] | None = None
        self._last: HandCommand | None = None
        self._lockstep = bool(self.params["lockstep"])
        self._pose_ns = -1  # the stamp of the newest /probe/pose (lockstep: the node's clock)
        self._status_at: float | None = None  # node clock of the last periodic status (s)

        self.hand_pub = self.create_publisher(WrenchStamped, "/sim/hand_wrench", qos.RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticStatus, "/scan/status", qos.RELIABLE)
        self.create_subscription(String, "/sim/scenario", self._on_scenario, qos.LATCHED)
        # free-running, only the newest pose: after a hold-up the hand reacts to where the probe is, not to a
        # backlog; lockstep: every pose is answered (the sim waits for each answer, so no backlog builds up)
        self.create_subscription(PoseStamped, "/probe/pose", self._on_pose,
                                 qos.RELIABLE if self._lockstep else NEWEST_RELIABLE)
        self.create_subscription(DiagnosticStatus, "/scan/status", self._on_status, qos.RELIABLE)
        self.create_subscription(Float32MultiArray, "/us/features", self._on_features, qos.RELIABLE)
        self.create_service(Trigger, "~/start", self._on_start)
        self.mode_client = self.create_client(Trigger, self.params["controller_mode_service"])
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = "world"
        self.timer = None if self._lockstep else self.create_timer(1.0 / self.params["control_rate_hz"], self._step)
        self.get_logger().info(
            "clinician: hand " + ("on every /probe/pose (lockstep)" if self._lockstep else
                                  f"at {self.params['control_rate_hz']:g} Hz "
                                  f"({'sim' if self.get_parameter('use_sim_time').value else 'wall'} time)") + ", "
            f"start {'on the first scenario' if self.params['start_on_launch'] else 'on ~/start'}")

    # ------------------------------------------------------------------ helpers
    def _now(self) -> float:
        """The node's time (s): the newest pose's stamp in the lockstep, else the node clock."""
        if self._lockstep:
            return max(self._pose_ns, 0) * 1e-9
        return self.get_clock().now().nanoseconds * 1e-9

    def _error(self, text: str) -> None:
        self.get_logger().error(text, throttle_duration_sec=THROTTLE_S)

    def _fresh(self, sample: tuple[Any, float] | None, timeout_s: float, now: float) -> Any:
        if sample is None or now - sample[1] > timeout_s:
            return None
        return sample[0]

    # ------------------------------------------------------------------ inputs
    def _on_scenario(self, msg: String) -> None:
        try:
            scenario = scenario_from_json(json.loads(msg.data), "/sim/scenario", self.params.area)
            plan = plan_demonstration(scenario, self.params["seed"], self.params.area, self.params.style)
        except (ValueError, TypeError) as exc:  # JSONDecodeError is a ValueError
            self._error(f"ignored /sim/scenario: {exc}")
            return
        if self.clinician.phase in (Phase.PREPARING, Phase.GUIDING):
            self.get_logger().warning(f"new scenario '{scenario.name}': the running demonstration ends")
            self._release()
        self.scenario = scenario
        self.clinician.load(plan.phantom, plan.path)
        self._path_duration_s = plan.path.duration_s
        self._last = None
        self.get_logger().info(f"scenario '{scenario.name}': expert path of {plan.path.duration_s:.2f} s, "
                               f"{plan.path.arc_angle_rad * plan.path.radius_m * 1e3:.1f} mm")
        if self.params["start_on_launch"] and not self._started_once:
            self._start()
        self._publish_status(self._snapshot())

    def _on_pose(self, msg: PoseStamped) -> None:
        try:
            if msg.header.frame_id not in WORLD_FRAMES:
                raise ValueError(f"frame '{msg.header.frame_id}', need 'world'")
            pose = pose_from_msg(msg.pose)
        except ValueError as exc:
            self._error(f"ignored /probe/pose: {exc}")
            return
        if self._lockstep:
            self._pose_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self._pose = (pose, self._now())
        if self._lockstep:
            self._step()

    def _on_status(self, msg: DiagnosticStatus) -> None:
        if msg.name != self.params["controller_status_name"]:
            return
        values = {kv.key: kv.value for kv in msg.values}
        try:
            view = controller_view(values, self._setpoint, self.params["force_settled_n"])
            self._setpoint = float(values["force_setpoint_n"])
        except ValueError as exc:
            self._error(f"ignored controller status: {exc}")
            return
        self._controller = (view, self._now())

    def _on_features(self, msg: Float32MultiArray) -> None:
        labels = msg.layout.dim[0].label.split(",") if msg.layout.dim and msg.layout.dim[0].label else []
        try:
            centred = image_shows_centred(list(msg.data), labels, self.params["image_centred_tolerance_m"])
        except ValueError as exc:
            self._error(f"ignored /us/features: {exc}")
            return
        self._features = (centred, self._now())

    # ------------------------------------------------------------------ start
    def _start(self) -> str | None:
        why = self.clinician.start(self._now())
        if why is not None:
            return why
        self._started_once = True
        self._mode_pending = self.params["set_controller_mode"]
        self._request_mode()
        self.get_logger().info(f"demonstrating '{self.scenario.name}'")
        return None

    def _request_mode(self) -> None:
        """Ask the controller for hand guiding once its service is there (while preparing)."""
        if self._mode_pending and self.mode_client.service_is_ready():
            self._mode_pending = False
            # an executor task: one that raises would kill the process (rclpy's EventsExecutor)
            self.mode_client.call_async(Trigger.Request()).add_done_callback(guarded(self, self._on_mode_set))

    def _on_mode_set(self, future) -> None:
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 - a failed call is reported, the state machine times out
            self._error(f"setting the controller mode failed: {exc!r}")
            return
        if response is None or not response.success:
            self._error(f"the controller refused hand guiding: {getattr(response, 'message', 'no answer')}")

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        why = self._start()
        response.success = why is None
        response.message = why or (f"preparing '{self.scenario.name}' (expert path {self._path_duration_s:.2f} s)")
        if why is None:
            self._publish_status(self._snapshot())
        return response

    # ------------------------------------------------------------------ output
    def _snapshot(self) -> HandCommand:
        """The current state without stepping (for statuses outside the timer)."""
        if self._last is not None and self._last.phase is self.clinician.phase:
            return self._last
        zero = np.zeros(3)
        return HandCommand(zero, zero, self.clinician.phase, self.clinician.reason, 0.0, float("nan"), 0.0,
                           float("nan"), 0.0)

    def _step(self) -> None:
        """One hand step at the node's time: the wrench while guiding, the status when due."""
        now = self._now()
        p = self.params
        was = self.clinician.phase
        if was is Phase.PREPARING:
            self._request_mode()
        features = self._fresh(self._features, p["features_timeout_s"], now)
        command = self.clinician.step(
            now, self._fresh(self._pose, p["pose_timeout_s"], now),
            self._fresh(self._controller, p["controller_status_timeout_s"], now),
            (features is True) if p["require_image_centred"] else None)
        self._last = command
        if command.phase is Phase.GUIDING:
            self._publish_wrench(command.wrench)
        elif was is Phase.GUIDING or self._lockstep:  # the lockstep waits for an answer to every pose
            self._release()
        if command.phase is not was:
            self.get_logger().info(self._describe(command))
        due = self._status_at is None or not 0.0 <= now - self._status_at < 1.0 / p["status_rate_hz"] - 1e-9
        if command.phase is not was or due:
            self._publish_status(command)
            if due:
                self._status_at = now

    def _publish_wrench(self, wrench: np.ndarray) -> None:
        """Publish the hand's wrench stamped now (lockstep: exactly the newest pose's stamp)."""
        stamp_ns = self._pose_ns if self._lockstep else int(round(self._now() * 1e9))
        set_stamp(self._wrench_msg.header, max(stamp_ns, 0))
        fill_wrench(self._wrench_msg.wrench, wrench)
        self.hand_pub.publish(self._wrench_msg)

    def _release(self) -> None:
        """One zero wrench: the hand lets go now (the sim would after its timeout)."""
        self._publish_wrench(np.zeros(6))

    def _describe(self, c: HandCommand) -> str:
        text = f"{c.phase.value}" + (f" ({c.reason.value})" if c.reason.value else "")
        if c.phase.final:
            text += (f" after {c.elapsed_s:.2f} s guiding, path error max {c.max_path_error_m * 1e3:.3f} mm"
                     if c.elapsed_s > 0 else "")
        return text

    def _publish_status(self, c: HandCommand) -> None:
        level = DiagnosticStatus.ERROR if c.phase is Phase.FAILED else DiagnosticStatus.OK
        values = [
            ("state", c.phase.value), ("reason", c.reason.value), ("centred", str(c.phase is Phase.CENTRED).lower()),
            ("scenario", self.scenario.name if self.scenario else ""), ("progress", f"{c.progress:.4f}"),
            ("path_error_mm", f"{c.path_error_m * 1e3:.4f}"), ("max_path_error_mm", f"{c.max_path_error_m * 1e3:.4f}"),
            ("roll_error_deg", f"{np.degrees(c.roll_error_rad):.3f}"), ("elapsed_s", f"{c.elapsed_s:.3f}"),
            ("path_duration_s", f"{self._path_duration_s:.3f}"),
        ]
        with quiet_shutdown(self.context):
            self.status_pub.publish(DiagnosticStatus(
                level=level, name=self.get_name(), message=c.phase.value, hardware_id="simulated_clinician",
                values=[KeyValue(key=k, value=v) for k, v in values]))

    def destroy_node(self) -> None:
        """Let go of the probe if guiding, then destroy the node."""
        with quiet_shutdown(self.context):
            if self.context.ok() and self.clinician.phase is Phase.GUIDING:
                self._release()
        super().destroy_node()


main = node_main(ClinicianNode, "clinician_node")

if __name__ == "__main__":
    sys.exit(main())
