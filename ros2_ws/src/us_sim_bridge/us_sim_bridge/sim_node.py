"""sim_node: the thin rclpy wrapper around `sim_runner.SimRunner` (headless, the source of /clock).

A thread of the node runs `SimRunner.run` (the physics at ``physics_rate_hz`` of sim time, paced
to ``real_time_factor`` x real time, 0: as fast as possible) and publishes what each step makes
due; the executor serves the subscriptions, the service and the parameters. With
``lockstep.enabled`` the thread also waits for the graph's answers (`us_sim_bridge.lockstep`: the
controller's command after each state sample, with ``lockstep.hand`` also the clinician's hand
wrench for it, each frame consumer's /sim/frame_done of an image before the next image), so the run does not depend on the machine's speed; ``pause_at_s`` holds the sim still at a given time
after a reset (a scan client starts a scan from a state that does not depend on its own speed); once it holds
still (and, with the lockstep, the controller has answered the last state sample) it says so on
/sim/paused. Sim time restarts from the scenario's t = 0 at each reset but /clock keeps increasing across
resets (``reset_clock_grid_s`` > 0: each reset starts it at the next multiple of that).
Fault injection: a change of ``clock_offset_s`` makes the clock jump (either way); a change of
``patient_motion.*`` moves the phantom (the patient) at a bounded speed while the sim runs.

Publishes (frames and QoS as in ARCHITECTURE.md):
  /clock (rosgraph_msgs/Clock, best effort, depth 1), /joint_states (sensor_msgs/JointState,
  panda_joint1..7: position, velocity, effort), /ft/wrench (geometry_msgs/WrenchStamped, ``probe``,
  sensor data; sign convention in `us_sim_bridge.ft_sensor`), /probe/pose (geometry_msgs/PoseStamped,
  ``world``) -- all every ``1 / state_rate_hz`` s of sim time;
  /us/image (sensor_msgs/Image mono8, frame ``probe``, rows = depth, sensor data),
  /sim/ground_truth/mask (sensor_msgs/Image mono8, 0 / 255) and /sim/ground_truth/seroma
  (geometry_msgs/PointStamped, ``probe``, stamp of the image) -- every ``1 / image_rate_hz`` s;
  /us/image_info (std_msgs/Float32MultiArray [row_spacing_m, col_spacing_m], latched) and
  /sim/scenario (std_msgs/String, the scenario's JSON object, latched, re-sent at each reset);
  /sim/state_log (std_msgs/Float64MultiArray, `us_common.ros.state_log`): every state sample's time,
  probe pose and F/T reading in batches, before each image and each /sim/paused (for scan clients);
  /sim/paused (std_msgs/Header, reliable; stamp = the sim time it holds still at, frame_id ``sim``):
  once each time the sim comes to hold still at ``pause_at_s`` (after a reset while paused too),
  with the lockstep only after the controller's command for the last state sample is in, so a
  client acting then finds the whole control loop done with that instant.
Subscribes: /sim/frame_done (std_msgs/Header, `us_common.ros.frame_done`; with the lockstep on),
  /velocity_controller/commands (std_msgs/Float64MultiArray, 7 joint velocities, rad/s;
  none for ``command_timeout_s`` of sim time -> zero), /sim/hand_wrench (geometry_msgs/WrenchStamped,
  frame ``world``: force at and torque about the probe origin; held until ``hand_wrench_timeout_s``;
  with ``lockstep.hand``, keyed by its stamp and applied at that state sample's turn).
Service: ~/reset (std_srvs/Trigger): loads the scenario the parameters select (scenario_file +
  scenario_index, or seed). Bad input (wrong length, NaN/Inf, wrong frame, a scenario that is
  invalid or out of reach) is refused with a logged error; the robot stays where it is.
"""
from __future__ import annotations

import json
import sys
import threading
from typing import Any

import numpy as np

from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float32MultiArray, Float64MultiArray, Header, String
from std_srvs.srv import Trigger

from us_common.ros import frame_done, qos, state_log
from us_common.ros.conversions import fill_image, fill_pose, fill_wrench, labelled_array, ns_to_s, \
    set_stamp, wrench_to_array
from us_common.ros.node_main import node_main, quiet_shutdown
from us_common.ros.parameters import NodeParameters

from .lockstep import Lockstep
from .sim_params import SPECS, SimNodeParams, scenario_from_params
from .sim_runner import SimRunner, StateSample, StepOutput
from .world import SimWorld

NODE_NAME = "sim"
THROTTLE_S = 1.0
HAND_FRAMES = ("world", "panda_link0")
IMAGE_INFO_LABELS = ("row_spacing_m", "col_spacing_m")


class SimNode(Node):
    """Owns the world, the runner, the parameters and the publishers."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, SPECS, validate=SimNodeParams.from_values, apply=self._apply)
        self.params = SimNodeParams.from_values(self.parameters.values)  # start-up values
        self.world = SimWorld(self.params.sim_config())
        self.runner = SimRunner(self.world, self.params.runner_config())
        self.runner.set_pause_at(self.params["pause_at_s"])
        self.runner.set_image_start(self.params["image_start_s"])
        self._clock_offset_s = self.params["clock_offset_s"]  # the clock jumps applied so far
        self.runner.jump_clock(self._clock_offset_s)
        self.runner.move_patient(self.params["patient_motion.shift_xy_m"], self.params["patient_motion.turn_rad"],
                                 self.params["patient_motion.speed_mps"],
                                 self.params["patient_motion.angular_speed_radps"])
        self.lockstep = (Lockstep(self.params.frame_consumers, self.params["lockstep.timeout_s"],
                                  hand=self.params["lockstep.hand"])
                         if self.params["lockstep.enabled"] else None)
        self._last_image_ns = -1  # lockstep: the stamp of the last image published
        self._last_state_ns = -1  # the stamp of the last state sample published
        self._pause_requests = 0  # pause_at_s settings so far: each one is answered on /sim/paused
        self._paused = (-1, -1)  # (sim time, pause request) /sim/paused last reported
        self._state_lock = threading.Lock()  # the sim thread and a reset both publish state samples

        self.clock_pub = self.create_publisher(Clock, "/clock", qos.CLOCK)
        self.joint_pub = self.create_publisher(JointState, "/joint_states", qos.RELIABLE)
        self.wrench_pub = self.create_publisher(WrenchStamped, "/ft/wrench", qos.SENSOR)
        self.pose_pub = self.create_publisher(PoseStamped, "/probe/pose", qos.RELIABLE)
        self.image_pub = self.create_publisher(Image, "/us/image", qos.SENSOR)
        self.mask_pub = self.create_publisher(Image, "/sim/ground_truth/mask", qos.RELIABLE)
        self.seroma_pub = self.create_publisher(PointStamped, "/sim/ground_truth/seroma", qos.RELIABLE)
        self.info_pub = self.create_publisher(Float32MultiArray, "/us/image_info", qos.LATCHED)
        self.scenario_pub = self.create_publisher(String, "/sim/scenario", qos.LATCHED)
        self.paused_pub = self.create_publisher(Header, "/sim/paused", qos.RELIABLE)
        self.state_log_pub = self.create_publisher(Float64MultiArray, state_log.TOPIC, state_log.QOS)
        self._state_rows: list[np.ndarray] = []  # the samples since the last /sim/state_log
        self._rows_lock = threading.Lock()  # the sim thread and a reset both add to them
        self.create_subscription(Float64MultiArray, "/velocity_controller/commands", self._on_command, qos.RELIABLE)
        self.create_subscription(WrenchStamped, "/sim/hand_wrench", self._on_hand_wrench, qos.RELIABLE)
        if self.lockstep is not None:
            self.create_subscription(Header, frame_done.TOPIC, self._on_frame_done, frame_done.QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._make_messages()
        plane = self.world.config.plane
        self.info_pub.publish(labelled_array(IMAGE_INFO_LABELS, [plane.row_spacing_m, plane.col_spacing_m]))

        self._log_reset(*self._reset_world())
        self.get_logger().info(
            f"physics {self.params['physics_rate_hz']:g} Hz, "
            f"state {self.params['physics_rate_hz'] / self.params.steps_per_state:g} Hz, "
            f"images {self.params['image_rate_hz']:g} Hz, real-time factor {self.params['real_time_factor']:g} "
            f"(0 = as fast as possible)" + (
                f", lockstep with the controller{', the hand' if self.lockstep.hand else ''} and "
                f"{list(self.lockstep.frame_consumers)}"
                if self.lockstep is not None else ""))
        self._stop = threading.Event()
        self._loop = threading.Thread(target=self._run, name="sim_loop", daemon=True)
        self._loop.start()

    # ------------------------------------------------------------------ messages
    def _make_messages(self) -> None:
        self._clock_msg = Clock()
        self._joint_msg = JointState()
        self._joint_msg.name = list(self.world.joint_names)
        self._wrench_msg = WrenchStamped()
        self._wrench_msg.header.frame_id = "probe"
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = "world"
        self._image_msg = Image()
        self._image_msg.header.frame_id = "probe"
        self._mask_msg = Image()
        self._mask_msg.header.frame_id = "probe"
        self._seroma_msg = PointStamped()
        self._seroma_msg.header.frame_id = "probe"

    def _publish_state(self, state: StateSample) -> None:
        ns = state.ns
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        if self.clock_pub.get_subscription_count():  # 250 Hz; the lockstep's nodes keep time by the stamps
            self.clock_pub.publish(self._clock_msg)
        js = self._joint_msg
        set_stamp(js.header, ns)
        js.position, js.velocity, js.effort = state.position.tolist(), state.velocity.tolist(), state.effort.tolist()
        self.joint_pub.publish(js)
        set_stamp(self._wrench_msg.header, ns)
        fill_wrench(self._wrench_msg.wrench, state.wrench)
        self.wrench_pub.publish(self._wrench_msg)
        set_stamp(self._pose_msg.header, ns)
        quaternion = state.probe_pose.quaternion()
        fill_pose(self._pose_msg.pose, state.probe_pose, quaternion)
        self.pose_pub.publish(self._pose_msg)
        row = np.concatenate([[ns_to_s(ns)], state.probe_pose.position, quaternion, state.wrench])
        with self._rows_lock:
            self._state_rows.append(row)
            full = len(self._state_rows) >= state_log.MAX_ROWS
        if full:
            self._flush_state_log()

    def _flush_state_log(self) -> None:
        """Publish the state samples since the last /sim/state_log (nothing when there are none)."""
        with self._rows_lock:
            rows, self._state_rows = self._state_rows, []
        if rows:
            self.state_log_pub.publish(state_log.state_log_msg(np.array(rows)))

    def _publish(self, out: StepOutput) -> None:
        with quiet_shutdown(self.context):
            if out.state is not None:
                self._publish_state(out.state)
            if out.image is not None:
                self._flush_state_log()
                ns, frame = out.image_ns, out.image
                for msg, pixels, pub in ((self._image_msg, frame.image, self.image_pub),
                                         (self._mask_msg, frame.mask, self.mask_pub)):
                    set_stamp(msg.header, ns)
                    pub.publish(fill_image(msg, pixels))
                s = self._seroma_msg
                set_stamp(s.header, ns)
                s.point.x, s.point.y, s.point.z = (float(v) for v in frame.seroma_center_probe)
                self.seroma_pub.publish(s)

    def _stopped(self) -> bool:
        return self._stop.is_set() or not self.context.ok()

    def _publish_and_wait(self, out: StepOutput) -> None:
        """Publish a step's output; with the lockstep on, wait until the graph has answered it."""
        lockstep = self.lockstep
        if lockstep is None:
            self._publish(out)
            return
        if out.image is not None:  # the consumers finish an image before the next one goes out
            self._log_lockstep(lockstep.wait_frame(self._last_image_ns, self._stopped))
            self._last_image_ns = out.image_ns
        with self._state_lock:
            self._publish(out)
            previous = self._last_state_ns
            if out.state is not None:
                self._last_state_ns = out.state.ns
        if out.state is not None and previous >= 0:  # the command for the previous state acts from now on
            command, line = lockstep.take_command(previous, self._stopped)
            self._log_lockstep(line)
            if command is not None:
                self._apply_command(command)
            wrench, line = lockstep.take_hand(previous, self._stopped)
            self._log_lockstep(line)
            if wrench is not None:
                self._apply_hand_wrench(np.asarray(wrench))

    def _log_lockstep(self, line: str | None) -> None:
        if line:
            self.get_logger().warning(line)

    def _run(self) -> None:
        self.runner.run(self._stopped, self._publish_and_wait, self._holding)

    def _holding(self) -> None:
        """The sim thread, while the sim holds still: report it once the loop has answered (once per instant)."""
        with self._state_lock:  # a reset publishes its state under this lock
            now_ns, last_state_ns = self.runner.now_ns(), self._last_state_ns
        instant = (now_ns, self._pause_requests)
        if instant == self._paused:
            return
        if self.lockstep is not None and last_state_ns >= 0:
            self._log_lockstep(self.lockstep.wait_answer(last_state_ns, self._stopped))
        self._paused = instant
        msg = Header(frame_id=NODE_NAME)
        set_stamp(msg, now_ns)
        with quiet_shutdown(self.context):
            self._flush_state_log()  # a client acting on the pause has every sample up to it
            self.paused_pub.publish(msg)

    # ------------------------------------------------------------------ inputs
    def _on_frame_done(self, msg: Header) -> None:
        self.lockstep.frame_done(msg.frame_id, msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec)

    def _on_command(self, msg: Float64MultiArray) -> None:
        stamp = frame_done.command_stamp_ns(msg) if self.lockstep is not None else None
        if stamp is not None:  # the lockstep applies it at its turn
            self.lockstep.command_received(stamp, msg.data)
            return
        self._apply_command(msg.data)

    def _apply_command(self, joint_velocities) -> None:
        why = self.runner.set_command(joint_velocities)
        if why:
            self.get_logger().error(f"refused velocity command: {why}", throttle_duration_sec=THROTTLE_S)

    def _on_hand_wrench(self, msg: WrenchStamped) -> None:
        values = wrench_to_array(msg.wrench)
        if msg.header.frame_id not in HAND_FRAMES:
            self._refuse_hand_wrench(values, f"frame '{msg.header.frame_id}', need frame 'world'")
        elif self.lockstep is not None and self.lockstep.hand:  # applied at its turn (the stamp's state)
            self.lockstep.hand_received(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, values)
        else:
            self._apply_hand_wrench(values)

    def _apply_hand_wrench(self, values: np.ndarray) -> None:
        why = self.runner.set_hand_wrench(values[:3], values[3:])
        if why:
            self._refuse_hand_wrench(values, why)

    def _refuse_hand_wrench(self, values: np.ndarray, why: str) -> None:
        self.get_logger().error(f"refused hand wrench {values.tolist()}: {why}", throttle_duration_sec=THROTTLE_S)

    def _apply(self, changes: dict[str, Any]) -> None:
        if "real_time_factor" in changes:
            self.runner.set_real_time_factor(changes["real_time_factor"])
        if "clock_offset_s" in changes:
            jump = changes["clock_offset_s"] - self._clock_offset_s
            self._clock_offset_s = changes["clock_offset_s"]
            self.runner.jump_clock(jump)
            self.get_logger().warning(f"the sim clock jumped by {jump:+g} s (clock_offset_s {self._clock_offset_s:g})")
        if any(name.startswith("patient_motion.") for name in changes):
            v = self.parameters.values
            self.runner.move_patient(v["patient_motion.shift_xy_m"], v["patient_motion.turn_rad"],
                                     v["patient_motion.speed_mps"], v["patient_motion.angular_speed_radps"])
            self.get_logger().info(f"the patient moves to a shift of {list(v['patient_motion.shift_xy_m'])} m and "
                                   f"a turn of {v['patient_motion.turn_rad']:g} rad")
        if "image_start_s" in changes:
            self.runner.set_image_start(changes["image_start_s"])
        if "pause_at_s" in changes:
            self._pause_requests += 1  # first: a sim already holding still at the new time says so again
            self.runner.set_pause_at(changes["pause_at_s"])

    def _reset_world(self) -> tuple[bool, str]:
        """Load the scenario the parameters select; on failure the world stays as it was."""
        try:
            scenario = scenario_from_params(SimNodeParams.from_values(self.parameters.values), self.world.config.area)
            with self._state_lock:  # the reset and its state sample, at once for the sim thread
                state = self.runner.reset(scenario)
                self._publish(StepOutput(state))
                self._last_state_ns = state.ns
        except (ValueError, OSError) as exc:
            return False, f"reset refused: {exc}"
        self.scenario_pub.publish(String(data=json.dumps(scenario.to_json())))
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

    def destroy_node(self) -> None:
        """Stop the stepping loop, close the world, destroy the node."""
        self._stop.set()
        self._loop.join(timeout=5.0)
        self.world.close()
        super().destroy_node()


main = node_main(SimNode, "sim_node")

if __name__ == "__main__":
    sys.exit(main())
