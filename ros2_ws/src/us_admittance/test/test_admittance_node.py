"""admittance_node over real topics (inside the private network namespace of scripts/test).

Parameters: every declared parameter reaches the controller; invalid ones stop the node at start.
Topics: commands at a fixed rate on sim time, zero on stale or invalid input, status, services.
The arm and the tissue are the ideal `FlatTissuePlant` of conftest (the simulator has its own tests).
"""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, qos_profile_sensor_data  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from us_admittance.admittance_node import AdmittanceNode  # noqa: E402
from us_admittance.kinematics import matrix_to_quaternion  # noqa: E402
from us_admittance.params import AdmittanceParams, specs  # noqa: E402
from us_common.parameters import ParameterError  # noqa: E402

pytestmark = pytest.mark.ros

# a valid, non-default value for every parameter (the test fails if a parameter is missing here)
NON_DEFAULT = {
    "mode": "tracking", "control_rate_hz": 200.0, "lockstep": True, "status_rate_hz": 5.0, "robot.urdf_path": "",
    "admittance.selected_axes": [True, True, True, True, True, False],
    "admittance.mass": [1.5, 1.6, 0.4, 0.04, 0.045, 0.03],
    "admittance.damping_ratio": [0.9, 0.95, 1.1, 1.2, 1.3, 0.8],
    "admittance.damping": [90.0, 95.0, 250.0, 0.9, 0.8, 0.7],
    "admittance.stiffness": [900.0, 800.0, 0.0, 25.0, 26.0, 27.0],
    "hand_guiding.stiffness": [0.0, 10.0, 0.0, 20.0, 21.0, 1.0],
    "force.desired_n": 4.0, "force.ramp_rate_n_per_s": 3.0, "force.hard_limit_n": 18.0,
    "force.contact_lost_n": 0.4, "force.approach_speed_mps": 0.004,
    "wrench.filter_time_constant_s": 0.02, "wrench.deadband_force_n": 0.15, "wrench.deadband_torque_nm": 0.01,
    "wrench.tare_on_activation": False, "wrench.tare_samples": 10, "wrench.tare_max_force_n": 0.8,
    "tool.mass_kg": 0.6, "tool.com_m": [0.001, -0.001, -0.09],
    "safety.max_linear_velocity_mps": 0.04, "safety.max_angular_velocity_radps": 0.4,
    "safety.max_linear_acceleration_mps2": 0.4, "safety.max_angular_acceleration_radps2": 4.0,
    "safety.max_joint_step_rad": 0.003, "safety.retract_distance_m": 0.015, "safety.retract_speed_mps": 0.008,
    "watchdog.wrench_timeout_s": 0.15, "watchdog.joint_state_timeout_s": 0.16, "watchdog.target_timeout_s": 0.3,
    "workspace.center_xy_m": [0.45, 0.01], "workspace.radius_m": 0.25, "workspace.z_min_m": 0.01,
    "workspace.z_max_m": 0.35, "workspace.max_tilt_rad": 1.2,
    "ik.damping": 0.03, "ik.joint_velocity_scale": 0.4, "ik.joint_limit_margin_rad": 0.12,
    "ik.posture": [0.1, -0.3, 0.0, -2.1, 0.0, 1.9, 0.7], "ik.posture_gain": 0.3,
}


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    yield ctx
    ctx.try_shutdown()


def overrides(values: dict) -> list:
    return [Parameter(name, value=value) for name, value in values.items()]


def test_every_declared_parameter_reaches_the_controller(context):
    assert set(NON_DEFAULT) == {spec.name for _, spec, _ in specs()}
    expected = AdmittanceParams.from_ros(NON_DEFAULT)
    assert all(getattr(expected, a) != d or a == "urdf_path" for a, _, d in specs())  # really non-default
    node = AdmittanceNode(context=context, parameter_overrides=overrides(NON_DEFAULT))
    try:
        declared = set(node._parameters) - {"use_sim_time", "start_type_description_service"}  # rclpy's own
        assert declared == set(NON_DEFAULT)
        for name in declared:
            value = node.get_parameter(name).value
            assert (list(value) if hasattr(value, "__len__") and not isinstance(value, str) else value) == NON_DEFAULT[name]
        c = node.controller
        assert c.params == expected
        # and the pieces built from them
        assert c.dt == pytest.approx(1 / 200.0) and c.law.dt == c.dt
        assert c.mode.value == "tracking" and c.desired_force_n == 4.0
        assert c.wrench.tool_mass_kg == 0.6 and list(c.wrench.tool_com_m) == [0.001, -0.001, -0.09]
        assert c.joint_watchdog.timeout_s == 0.16 and c.wrench_watchdog.timeout_s == 0.15
        assert c.target_watchdog.timeout_s == 0.3
        assert c.limiter.max_linear == 0.04 and c.limiter.max_linear_step == pytest.approx(0.4 / 200)
        assert c.workspace.radius == 0.25 and c.workspace.center_xy == (0.45, 0.01)
        assert c.ik.damping == 0.03 and c.ik.margin == 0.12 and c.ik.posture_gain == 0.3
        np.testing.assert_allclose(c.ik.velocity_limits, c.kinematics.velocity_limits * 0.4)
        assert c.force_setpoint.rate == 3.0
        assert node.timer is None  # lockstep: one cycle per state sample, no timer
        assert node._status_period_s == pytest.approx(0.2)
    finally:
        node.destroy_node()


def test_the_status_comes_every_period_of_the_clock_however_few_cycles_run(context):
    node = AdmittanceNode(context=context, parameter_overrides=overrides({"lockstep": True, "status_rate_hz": 10.0}))
    sent = []
    node.status_pub.publish = sent.append
    try:
        def cycles_at(stamps_s):
            before = len(sent)
            for t in stamps_s:
                node._state_ns = int(round(t * 1e9))
                node._publish_status(node.controller.step(node._now()))
            return len(sent) - before

        cycles_at([100.0])  # the first cycle reports (and the state the controller starts in)
        assert cycles_at(100.004 + 0.004 * np.arange(249)) == 9  # 1 s at 250 Hz: one per 0.1 s
        assert cycles_at(101.0 + 0.08 * np.arange(13)) == 10  # starved, a cycle every 80 ms: still each 0.1 s slot
        assert cycles_at([102.5, 102.55]) == 1  # a long gap: once, then nothing new within the period
    finally:
        node.destroy_node()


@pytest.mark.parametrize("name, value, message", [
    ("force.hard_limit_n", 100.0, "force.hard_limit_n"),
    ("admittance.stiffness", [100.0, 100.0, 50.0, 1.0, 1.0, 1.0], "must be 0"),
    ("admittance.mass", [1.0, 1.0, 1.0], "6 float"),
    ("mode", "dance", "mode"),
])
def test_invalid_parameters_are_refused_at_start(context, name, value, message):
    with pytest.raises(ParameterError) as info:
        AdmittanceNode(context=context, parameter_overrides=overrides({name: value}))
    assert message in str(info.value) and info.value.name == name


def test_executable_refuses_invalid_parameters_with_a_clear_message():
    proc = subprocess.run([sys.executable, "-m", "us_admittance.admittance_node", "--ros-args",
                           "-p", "force.desired_n:=30.0"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "refusing to start" in proc.stderr and "force.desired_n" in proc.stderr


class Rig:
    """Publishes /clock, /joint_states, /ft/wrench, /scan/target_pose; records commands and status."""

    def __init__(self, context, node: AdmittanceNode, plant) -> None:
        self.node, self.plant = node, plant
        self.helper = rclpy.create_node("rig", context=context)
        reliable = QoSProfile(depth=10)
        self.clock_pub = self.helper.create_publisher(Clock, "/clock", 10)
        self.joint_pub = self.helper.create_publisher(JointState, "/joint_states", reliable)
        self.wrench_pub = self.helper.create_publisher(WrenchStamped, "/ft/wrench", qos_profile_sensor_data)
        self.target_pub = self.helper.create_publisher(PoseStamped, "/scan/target_pose", reliable)
        self.commands: list[tuple[float, np.ndarray]] = []
        self.statuses: list[DiagnosticStatus] = []
        self.helper.create_subscription(Float64MultiArray, "/velocity_controller/commands",
                                        lambda m: self.commands.append((self.t, np.array(m.data))), reliable)
        self.helper.create_subscription(DiagnosticStatus, "/scan/status", self.statuses.append, reliable)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self.executor.add_node(self.helper)
        self.t = 0.0
        self.dt = node.params.dt

    def stamp(self):
        from builtin_interfaces.msg import Time

        sec = int(self.t)
        return Time(sec=sec, nanosec=int(round((self.t - sec) * 1e9)))

    def publish_inputs(self, joints=True, wrench=None, frame="probe"):
        if joints:
            self.joint_pub.publish(JointState(name=list(self.plant.kin.joint_names), position=self.plant.q.tolist()))
        if wrench is not False:
            w = self.plant.wrench() if wrench is None else np.asarray(wrench, dtype=float)
            msg = WrenchStamped()
            msg.header.frame_id = frame
            msg.header.stamp = self.stamp()
            (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z,
             msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z) = (float(v) for v in w)
            self.wrench_pub.publish(msg)

    def publish_target(self, position, rotation, frame="world"):
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
        q = matrix_to_quaternion(rotation)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        self.target_pub.publish(msg)

    def tick(self, **inputs) -> np.ndarray:
        """Advance the clock one control period with fresh inputs; returns the command it produced."""
        self.publish_inputs(**inputs)
        for _ in range(3):
            self.executor.spin_once(timeout_sec=0.0)
        self.t += self.dt
        sec = int(self.t)
        self.clock_pub.publish(Clock(clock=self.stamp()))
        count = len(self.commands)
        deadline = time.monotonic() + 2.0
        while len(self.commands) == count and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        assert len(self.commands) > count, f"no command for sim time {self.t:.3f} (sec {sec})"
        qdot = self.commands[-1][1]
        self.plant.q = self.plant.q + qdot * self.dt
        return qdot

    def call(self, service: str) -> Trigger.Response:
        client = self.helper.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + 5.0
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.helper.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def rig(context, make_plant):
    params = {"use_sim_time": True, "mode": "hand_guiding", "safety.retract_distance_m": 0.005}  # short runs
    node = AdmittanceNode(context=context, parameter_overrides=overrides(params))
    plant = make_plant(AdmittanceParams(mode="hand_guiding"), surface_offset_m=0.001)
    r = Rig(context, node, plant)
    # wait for discovery: the node's subscriptions match the rig's publishers
    deadline = time.monotonic() + 10.0
    while (r.clock_pub.get_subscription_count() == 0 or r.wrench_pub.get_subscription_count() == 0
           or r.helper.count_publishers("/velocity_controller/commands") == 0) and time.monotonic() < deadline:
        r.executor.spin_once(timeout_sec=0.05)
    yield r
    r.close()


def run(rig, seconds, **inputs):
    for _ in range(int(round(seconds / rig.dt))):
        qdot = rig.tick(**inputs)
    return qdot


def test_node_regulates_force_on_sim_time_and_stops_on_stale_or_bad_wrench(rig):
    run(rig, 2.0)
    force = rig.plant.indentation() * rig.plant.stiffness
    assert force == pytest.approx(5.0, abs=0.1)
    times = [t for t, _ in rig.commands]
    assert len(rig.commands) == pytest.approx(2.0 / rig.dt, abs=3)  # one command per period of sim time
    assert np.allclose(np.diff(times), rig.dt)
    status = {kv.key: kv.value for kv in rig.statuses[-1].values}
    assert status["mode"] == "hand_guiding" and status["state"] == "active" and status["fault"] == "none"
    assert float(status["contact_force_n"]) == pytest.approx(5.0, abs=0.2)

    rig.plant.hand_world[0] = 3.0  # the probe slides: then the wrench publisher dies
    run(rig, 0.5)
    assert np.linalg.norm(rig.commands[-1][1]) > 1e-3
    t_last = rig.t
    stopped_at = None
    for _ in range(int(0.4 / rig.dt)):
        qdot = rig.tick(wrench=False)
        if stopped_at is None and np.all(qdot == 0.0):
            stopped_at = rig.t
    assert stopped_at is not None and stopped_at - t_last <= rig.node.params.wrench_timeout_s + 2 * rig.dt
    assert np.all(qdot == 0.0)
    stale = {kv.key: kv.value for kv in rig.statuses[-1].values}["stale_inputs"]
    assert "wrench" in stale

    run(rig, 0.5)  # wrench back: moving again
    assert np.linalg.norm(rig.commands[-1][1]) > 1e-3
    for bad in ([np.nan, 0, 0, 0, 0, 0], [np.inf, 0, 0, 0, 0, 0]):
        qdots = [rig.tick(wrench=bad) for _ in range(5)]
        assert all(np.all(q == 0.0) for q in qdots[1:])  # rejected at once -> zero velocity
    qdots = [rig.tick(frame="ft_sensor") for _ in range(5)]
    assert all(np.all(q == 0.0) for q in qdots[1:])
    assert rig.node.controller.rejected["wrench"] >= 15


def test_node_services_reset_and_set_mode(rig):
    run(rig, 1.0)
    response = rig.call("/admittance/set_mode/hold")
    assert response.success
    assert rig.node.get_parameter("mode").value == "hold"
    run(rig, 0.1)
    assert rig.node.controller.mode.value == "hold"
    rig.plant.surface_z += 0.008  # ~29 N: force fault
    run(rig, 0.5)
    status = {kv.key: kv.value for kv in rig.statuses[-1].values}
    assert status["fault"] == "force_limit" and rig.statuses[-1].level == DiagnosticStatus.ERROR
    rig.plant.surface_z -= 0.03
    run(rig, 1.0)
    assert np.all(rig.commands[-1][1] == 0.0) and rig.node.controller.faults.active
    response = rig.call("/admittance/reset")
    assert response.success and "force_limit" in response.message
    run(rig, 0.5)
    assert not rig.node.controller.faults.active
    result = rig.node.set_parameters([Parameter("mode", value="dance")])[0]
    assert not result.successful and "mode" in result.reason
    result = rig.node.set_parameters([Parameter("force.desired_n", value=6.0)])[0]
    assert result.successful and rig.node.controller.desired_force_n == 6.0
    result = rig.node.set_parameters([Parameter("force.hard_limit_n", value=30.0)])[0]
    assert not result.successful  # read-only


def test_node_rejects_bad_targets_and_tracks_good_ones(rig):
    rig.call("/admittance/set_mode/tracking")
    pose = rig.plant.pose
    rig.publish_target(pose.position + np.array([2.0, 0.0, 0.0]), pose.rotation)  # outside the workspace
    rig.publish_target(pose.position, pose.rotation, frame="probe")  # wrong frame
    run(rig, 0.1)
    assert rig.node.controller.rejected["target"] == 2
    assert np.all(rig.commands[-1][1] == 0.0)  # no valid target: stopped
    goal = pose.position + np.array([0.01, 0.0, 0.0])
    for _ in range(int(1.5 / rig.dt)):
        rig.publish_target(goal, pose.rotation)
        rig.tick()
    assert np.linalg.norm(rig.plant.pose.position[:2] - goal[:2]) < 1e-3


def test_lockstep_one_command_per_state_sample_and_targets_at_their_stamp(context, make_plant):
    """lockstep: a cycle per /joint_states + /ft/wrench pair of one stamp, none for a lone joint state;
    a target stamped ahead of the state is handed to the controller once the state reaches its stamp."""
    from builtin_interfaces.msg import Time

    node = AdmittanceNode(context=context, parameter_overrides=overrides({"lockstep": True, "mode": "hold"}))
    plant = make_plant(AdmittanceParams(mode="hold"), surface_offset_m=0.001)
    rig = Rig(context, node, plant)
    taken: list[float] = []
    set_target = node.controller.set_target
    node.controller.set_target = lambda *a: (taken.append(a[-1]), set_target(*a))[1]
    try:
        deadline = time.monotonic() + 10.0
        while (rig.wrench_pub.get_subscription_count() == 0 or rig.joint_pub.get_subscription_count() == 0
               or rig.helper.count_publishers("/velocity_controller/commands") == 0) and time.monotonic() < deadline:
            rig.executor.spin_once(timeout_sec=0.05)

        def stamp(ns: int) -> Time:
            return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

        def state(ns: int, wrench: bool = True) -> None:
            msg = JointState(name=list(plant.kin.joint_names), position=plant.q.tolist())
            msg.header.stamp = stamp(ns)
            rig.joint_pub.publish(msg)
            if wrench:
                w = WrenchStamped()
                w.header.frame_id, w.header.stamp = "probe", stamp(ns)
                (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z,
                 w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) = (float(v) for v in plant.wrench())
                rig.wrench_pub.publish(w)

        def spin(seconds: float = 0.3) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                rig.executor.spin_once(timeout_sec=0.01)

        step_ns = 4_000_000
        for k in range(1, 11):
            state(k * step_ns)
            spin(0.05)
        spin()
        assert len(rig.commands) == 10  # one per state sample, no timer
        state(11 * step_ns, wrench=False)  # its wrench never comes: no cycle
        spin()
        assert len(rig.commands) == 10
        target = PoseStamped()
        target.header.frame_id, target.header.stamp = "world", stamp(14 * step_ns)  # ahead of the state
        p = plant.pose.position
        target.pose.position.x, target.pose.position.y, target.pose.position.z = (float(v) for v in p)
        target.pose.orientation.w = 1.0
        rig.target_pub.publish(target)
        spin()
        assert taken == []  # held back until its stamp
        for k in range(12, 16):
            state(k * step_ns)
            spin(0.05)
        spin()
        assert len(rig.commands) == 14
        assert taken == [pytest.approx(14 * step_ns * 1e-9)]  # taken at the state of its stamp, on that clock
    finally:
        rig.close()
