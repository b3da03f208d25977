"""admittance_node + sim_node over real topics (inside the private network namespace of scripts/test).

Both installed executables run as subprocesses with their shipped parameter files; the sim's F/T
topic is remapped to ``/ft/wrench_raw`` and this test relays it to ``/ft/wrench``, so it can kill
the wrench publisher (stop relaying) or corrupt it (NaN) while the simulator and its clock go on.
All waits are in sim time, bounded by a generous wall-clock deadline.
"""
from __future__ import annotations

import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from us_admittance.kinematics import matrix_to_quaternion, quaternion_to_matrix  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

INSTALL = Path(__file__).resolve().parents[3] / "install"
SIM = INSTALL / "us_sim_bridge" / "lib" / "us_sim_bridge" / "sim_node"
SIM_CONFIG = INSTALL / "us_sim_bridge" / "share" / "us_sim_bridge" / "config" / "sim.yaml"
ADMITTANCE = INSTALL / "us_admittance" / "lib" / "us_admittance" / "admittance_node"
ADMITTANCE_CONFIG = INSTALL / "us_admittance" / "share" / "us_admittance" / "config" / "admittance.yaml"
DEADLINE_S = 30.0
DT = 0.004  # control period of config/admittance.yaml and state period of config/sim.yaml


class Bench:
    """Relays the F/T topic, drives the hand and the target, records what the nodes publish."""

    def __init__(self, context) -> None:
        self.node = n = rclpy.create_node("admittance_sim_test", context=context)
        self.lock = threading.Lock()
        self.relay = "pass"  # pass | drop | nan
        self.last_relayed = None  # sim time of the last wrench passed on
        self.clock = None
        self.pose = None
        self.poses: list[tuple[float, np.ndarray]] = []
        self.commands: list[tuple[float, np.ndarray]] = []
        self.status: dict[str, str] = {}
        self.joint_velocity = None
        self.scenario = None
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        n.create_subscription(Clock, "/clock", self._on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        n.create_subscription(WrenchStamped, "/ft/wrench_raw", self._on_raw_wrench, qos_profile_sensor_data)
        n.create_subscription(PoseStamped, "/probe/pose", self._on_pose, reliable)
        n.create_subscription(JointState, "/joint_states", self._on_joints, reliable)
        n.create_subscription(Float64MultiArray, "/velocity_controller/commands", self._on_command, reliable)
        n.create_subscription(DiagnosticStatus, "/scan/status", self._on_status, reliable)
        n.create_subscription(String, "/sim/scenario", self._on_scenario, latched)
        self.wrench_pub = n.create_publisher(WrenchStamped, "/ft/wrench", qos_profile_sensor_data)
        self.hand_pub = n.create_publisher(WrenchStamped, "/sim/hand_wrench", reliable)
        self.target_pub = n.create_publisher(PoseStamped, "/scan/target_pose", reliable)
        self.clients = {name: n.create_client(Trigger, name) for name in (
            "/sim/reset", "/admittance/reset", "/admittance/set_mode/hand_guiding",
            "/admittance/set_mode/tracking", "/admittance/set_mode/hold")}
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(n)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    # --- callbacks (executor thread)
    def _on_clock(self, msg: Clock) -> None:
        with self.lock:
            self.clock = msg.clock.sec + 1e-9 * msg.clock.nanosec

    def _on_raw_wrench(self, msg: WrenchStamped) -> None:
        if self.relay == "drop":
            return
        if self.relay == "nan":
            msg.wrench.force.z = float("nan")
        self.wrench_pub.publish(msg)
        with self.lock:
            self.last_relayed = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec

    def _on_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        pose = (np.array([p.x, p.y, p.z]), quaternion_to_matrix(np.array([q.x, q.y, q.z, q.w])))
        with self.lock:
            self.pose = pose
            self.poses.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, pose[0]))

    def _on_joints(self, msg: JointState) -> None:
        with self.lock:
            self.joint_velocity = np.array(msg.velocity)

    def _on_command(self, msg: Float64MultiArray) -> None:
        with self.lock:
            self.commands.append((self.clock, np.array(msg.data)))

    def _on_status(self, msg: DiagnosticStatus) -> None:
        with self.lock:
            self.status = {kv.key: kv.value for kv in msg.values}

    def _on_scenario(self, msg: String) -> None:
        with self.lock:
            self.scenario = msg.data

    # --- test side
    def get(self, name):
        with self.lock:
            return getattr(self, name)

    def wait_for(self, condition, what: str, each=None):
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            if each is not None:
                each()
            value = condition()
            if value:
                return value
            time.sleep(0.005)
        raise AssertionError(f"timed out waiting for {what}")

    def wait_sim(self, seconds: float, each=None) -> float:
        start = self.wait_for(lambda: self.get("clock"), "the sim clock")
        self.wait_for(lambda: self.get("clock") >= start + seconds, f"{seconds} s of sim time", each)
        return self.get("clock")

    def call(self, name: str) -> Trigger.Response:
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=DEADLINE_S), name
        future = client.call_async(Trigger.Request())
        self.wait_for(future.done, f"{name} response")
        return future.result()

    def hand(self, force_world) -> None:
        msg = WrenchStamped()
        msg.header.frame_id = "world"
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in force_world)
        self.hand_pub.publish(msg)

    def target(self, position, rotation) -> None:
        msg = PoseStamped()
        msg.header.frame_id = "world"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in matrix_to_quaternion(rotation))
        self.target_pub.publish(msg)

    def start_scenario(self, mode: str, each=None) -> None:
        """Fresh scenario (same seed), controller reset, mode set, active (``each``: e.g. stream a target)."""
        self.relay = "pass"
        assert self.call("/sim/reset").success
        assert self.call(f"/admittance/set_mode/{mode}").success
        assert self.call("/admittance/reset").success
        self.wait_for(lambda: self.get("status").get("state") == "active" and self.get("status").get("mode") == mode,
                      f"the controller active in {mode}", each)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    for path in (SIM, SIM_CONFIG, ADMITTANCE, ADMITTANCE_CONFIG):
        assert path.exists(), f"{path} missing: run scripts/setup (scripts/test does)"
    logs = tmp_path_factory.mktemp("nodes")
    env = dict(os.environ)
    procs = []
    with (logs / "sim.log").open("w") as sim_log, (logs / "admittance.log").open("w") as adm_log:
        procs.append(subprocess.Popen([str(SIM), "--ros-args", "--params-file", str(SIM_CONFIG), "-p", "seed:=3",
                                       "-p", "image_rate_hz:=0.0", "-r", "/ft/wrench:=/ft/wrench_raw"],
                                      stdout=sim_log, stderr=subprocess.STDOUT, env=env))
        procs.append(subprocess.Popen([str(ADMITTANCE), "--ros-args", "--params-file", str(ADMITTANCE_CONFIG),
                                       "-p", "mode:=hand_guiding"], stdout=adm_log, stderr=subprocess.STDOUT, env=env))
        context = rclpy.Context()
        rclpy.init(context=context)
        b = Bench(context)
        try:
            b.wait_for(lambda: b.get("status").get("state") == "active", "admittance_node active")
            yield b, procs, logs
        finally:
            for proc in procs:
                proc.send_signal(2)
            for proc in procs:
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            b.executor.shutdown(timeout_sec=2.0)
            b.node.destroy_node()
            context.try_shutdown()


def test_steady_force_and_hand_guiding_through_topics(bench):
    b, procs, _ = bench
    b.start_scenario("hand_guiding")
    b.wait_sim(2.0)
    forces = []
    b.wait_sim(0.5, each=lambda: forces.append(float(b.get("status")["contact_force_n"])))
    assert np.all(np.abs(np.array(forces) - 5.0) <= 0.5), (min(forces), max(forces))
    start = b.get("pose")
    push = 3.0 * start[1][:, 0]  # 3 N along the array, in the surface plane
    b.wait_sim(1.0, each=lambda: b.hand(push))
    assert np.linalg.norm(b.get("pose")[0] - start[0]) > 0.005
    b.wait_sim(0.4)  # released (the sim drops the hand after its timeout)
    before = b.get("pose")[0]
    b.wait_sim(0.3)
    assert np.linalg.norm(b.get("pose")[0] - before) < 3e-4
    assert float(b.get("status")["contact_force_n"]) == pytest.approx(5.0, abs=0.5)
    assert all(p.poll() is None for p in procs)


def test_killing_the_wrench_publisher_stops_motion_within_the_watchdog_time(bench):
    b, procs, _ = bench
    b.start_scenario("hand_guiding")
    b.wait_sim(1.0)
    push = 3.0 * b.get("pose")[1][:, 0]
    b.wait_sim(0.5, each=lambda: b.hand(push))
    assert np.linalg.norm(b.get("commands")[-1][1]) > 1e-3  # sliding
    b.relay = "drop"
    killed = b.get("last_relayed")
    b.wait_sim(0.3, each=lambda: b.hand(push))
    stopped_at = b.get("pose")[0]
    b.wait_sim(0.2, each=lambda: b.hand(push))
    creep = np.linalg.norm(b.get("pose")[0] - stopped_at)
    print(f"creep {creep * 1e3:.3f} mm in 0.2 s, joint speed {np.max(np.abs(b.get('joint_velocity'))):.2e} rad/s")
    assert creep < 2e-4  # the arm has stopped (the hand keeps pushing; the motors hold)
    late = [(t, c) for t, c in b.get("commands") if t is not None and t > killed]
    moving = [t - killed for t, c in late if np.any(c != 0.0)]
    # The node cuts off exactly 0.2 s after the last wrench *by its own clock* (checked without
    # transport in test_controller / test_in_sim); timed here by this process's clock, the /clock and
    # command latency of two loaded processes adds up to a few periods.
    print("last moving command", max(moving, default=0.0), "s after the last wrench")
    assert late and max(moving, default=0.0) <= 0.2 + 10 * DT, max(moving)
    assert "wrench" in b.get("status")["stale_inputs"]
    b.relay = "pass"
    assert all(p.poll() is None for p in procs)


def test_nan_wrench_gives_no_motion_through_topics(bench):
    """With NaN in the wrench, a hand push that would move the probe moves nothing."""
    b, procs, _ = bench
    b.start_scenario("hand_guiding")
    b.wait_sim(1.0)
    b.relay = "nan"
    t_nan = b.wait_sim(0.1)  # the NaN samples are through
    position = b.get("pose")[0]
    push = 3.0 * b.get("pose")[1][:, 0]
    b.wait_sim(0.5, each=lambda: b.hand(push))
    after = [c for t, c in b.get("commands") if t is not None and t > t_nan]
    assert after and all(np.all(c == 0.0) for c in after)
    assert np.linalg.norm(b.get("pose")[0] - position) < 2e-4
    assert "wrench" in b.get("status")["stale_inputs"]
    b.relay = "pass"
    assert all(p.poll() is None for p in procs)


def test_force_spike_latches_the_fault_and_retracts_through_topics(bench):
    b, procs, _ = bench
    b.start_scenario("hand_guiding")
    b.wait_sim(1.5)
    position, rotation = b.get("pose")
    axis = rotation[:, 2]
    b.wait_for(lambda: b.get("status").get("fault") == "force_limit", "the force fault",
               each=lambda: b.hand(30.0 * axis))  # a shove into the tissue
    b.wait_sim(3.5)
    moved = b.get("pose")[0] - position
    assert moved @ -axis == pytest.approx(0.02, abs=0.004)  # retracted 20 mm away from the tissue
    status = b.get("status")
    assert status["fault"] == "force_limit" and status["state"] == "faulted"
    assert np.all(b.get("commands")[-1][1] == 0.0)
    assert b.call("/admittance/reset").success
    b.wait_for(lambda: b.get("status").get("fault") == "none", "the fault cleared")
    assert all(p.poll() is None for p in procs)


def test_tracking_reaches_a_target_on_the_surface_through_topics(bench):
    from us_sim_bridge.scenario import scenario_from_json

    import json

    b, procs, _ = bench
    scenario = scenario_from_json(json.loads(b.get("scenario")), "/sim/scenario")
    start = scenario.probe_start
    goal = scenario.phantom().probe_pose_world(start.polar_rad + 0.15, start.azimuth_rad, start.roll_rad + 0.2)
    b.start_scenario("tracking", each=lambda: b.target(goal.position, goal.rotation))
    b.wait_sim(4.0, each=lambda: b.target(goal.position, goal.rotation))
    position, rotation = b.get("pose")
    offset = position - goal.position
    beam = goal.rotation[:, 2]
    lateral = np.linalg.norm(offset - (offset @ beam) * beam)
    assert lateral < 0.002
    assert float(b.get("status")["contact_force_n"]) == pytest.approx(5.0, abs=0.5)
    assert all(p.poll() is None for p in procs)
