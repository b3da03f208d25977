"""sim_node over real topics: the installed executable as a subprocess (inside the private network
namespace of scripts/test), driven by a client node in this process.

Every wait below is for a condition (a message, a movement), bounded only by a generous deadline
(`us_common.ros.testing`) so that a broken node fails the test instead of hanging it.
"""
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_msgs.msg import Float32MultiArray, Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from us_common.robot_description import DEFAULT_PROBE  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.testing import TopicProbe, stop_process  # noqa: E402
from us_sim_bridge.image_plane import ImagePlane  # noqa: E402
from us_sim_bridge.scenario import generate_scenarios, save_scenarios  # noqa: E402

pytestmark = pytest.mark.ros

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
INSTALL = PACKAGE_ROOT.parents[1] / "install" / "us_sim_bridge"
EXECUTABLE = INSTALL / "lib" / "us_sim_bridge" / "sim_node"
CONFIG = INSTALL / "share" / "us_sim_bridge" / "config" / "sim.yaml"


class Client(TopicProbe):
    """Subscribes to everything the sim publishes (spinning on its own thread); keeps the latest messages."""

    def __init__(self) -> None:
        super().__init__("sim_test_client", background=True)
        for msg_type, topic, key, profile in (
                (Clock, "/clock", "clock", qos.CLOCK), (JointState, "/joint_states", "joints", qos.RELIABLE),
                (WrenchStamped, "/ft/wrench", "wrench", qos.SENSOR), (PoseStamped, "/probe/pose", "pose", qos.RELIABLE),
                (Image, "/us/image", "image", qos.SENSOR), (Image, "/sim/ground_truth/mask", "mask", qos.RELIABLE),
                (PointStamped, "/sim/ground_truth/seroma", "seroma", qos.RELIABLE),
                (Float32MultiArray, "/us/image_info", "info", qos.LATCHED),
                (String, "/sim/scenario", "scenario", qos.LATCHED)):
            self.record(msg_type, topic, profile, key=key, keep=False)
        self.command_pub = self.publisher(Float64MultiArray, "/velocity_controller/commands", qos.RELIABLE)
        self.hand_pub = self.publisher(WrenchStamped, "/sim/hand_wrench", qos.RELIABLE)
        self.reset = self.node.create_client(Trigger, "/sim/reset")
        self.set_params = self.node.create_client(SetParameters, "/sim/set_parameters")

    def get(self, key):
        return self.latest(key)

    def joints(self) -> np.ndarray:
        return np.array(self.get("joints").position)

    def stamp(self) -> float:
        h = self.get("joints").header.stamp
        return h.sec + 1e-9 * h.nanosec

    def wait_sim(self, seconds: float, each=None) -> None:
        """Wait until the sim clock has advanced by ``seconds``."""
        start = self.stamp()
        self.wait_for(lambda: self.stamp() >= start + seconds, f"{seconds} s of sim time", each=each)

    def command(self, values) -> None:
        self.command_pub.publish(Float64MultiArray(data=[float(v) for v in values]))

    def set_parameter(self, name: str, value) -> None:
        if isinstance(value, str):
            pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=int(value))
        result = self.call(self.set_params, SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)]))
        assert result.results[0].successful, result.results[0].reason


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    assert EXECUTABLE.exists(), f"{EXECUTABLE} missing: run scripts/setup (scripts/test does)"
    log_path = tmp_path_factory.mktemp("sim") / "sim_node.log"
    log = log_path.open("w")
    proc = subprocess.Popen([str(EXECUTABLE), "--ros-args", "--params-file", str(CONFIG), "-p", "seed:=1"],
                            stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
    client = Client()
    try:
        client.wait_for(lambda: client.get("joints") is not None, "the first /joint_states")
        yield client, proc, log_path
    finally:
        stop_process(proc)
        log.close()
        client.close()


def test_publishes_every_topic(sim):
    client, proc, _ = sim
    for key in ("clock", "wrench", "pose", "image", "mask", "seroma", "info", "scenario"):
        client.wait_for(lambda k=key: client.get(k) is not None, f"a message on {key}")
    joints = client.get("joints")
    assert list(joints.name) == [f"panda_joint{i}" for i in range(1, 8)]
    assert len(joints.position) == len(joints.velocity) == len(joints.effort) == 7
    assert client.get("wrench").header.frame_id == "probe"
    assert client.get("pose").header.frame_id == "world"
    plane = ImagePlane()
    for key in ("image", "mask"):
        img = client.get(key)
        assert (img.height, img.width, img.encoding) == (plane.height_px, plane.width_px, "mono8")
        assert img.step == plane.width_px
        assert img.header.frame_id == "probe" and len(img.data) == plane.height_px * plane.width_px
    assert set(np.unique(np.frombuffer(bytes(client.get("mask").data), np.uint8))) <= {0, 255}
    assert client.get("seroma").header.frame_id == "probe"
    np.testing.assert_allclose(client.get("info").data, [plane.row_spacing_m, plane.col_spacing_m], rtol=1e-6)
    assert json.loads(client.get("scenario").data)["name"] == "seed1_001"
    # in contact at the start: the reading minus the tool weight is the 2 N push along the beam
    f = client.get("wrench").wrench.force
    q = client.get("pose").pose.orientation
    rot = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    weight = rot.T @ np.array([0.0, 0.0, DEFAULT_PROBE.tool_mass_kg * 9.81])  # what holding the tool reads
    assert f.z - weight[2] == pytest.approx(2.0, abs=0.2)
    assert proc.poll() is None


def test_velocity_command_moves_the_joint_and_stale_commands_stop_it(sim):
    client, proc, _ = sim
    q0 = client.joints()
    command = [0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    client.wait_for(lambda: client.joints()[3] - q0[3] > 0.02, "joint 4 to move", each=lambda: client.command(command))
    moved = client.joints() - q0
    assert np.all(np.abs(np.delete(moved, 3)) < 1e-4)  # only the commanded joint moves
    # no more commands: after the 0.1 s (sim) timeout the joint stops
    client.wait_sim(0.3)
    q1 = client.joints()
    client.wait_sim(0.2)
    assert np.max(np.abs(client.joints() - q1)) < 1e-5
    assert abs(client.get("joints").velocity[3]) < 1e-3
    assert proc.poll() is None


def test_bad_commands_are_refused_and_the_node_survives(sim):
    client, proc, log_path = sim
    client.wait_sim(0.2)
    q0 = client.joints()
    bad = [[0.1] * 6, [0.1] * 8, [0.1, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0],
           [0.0, float("inf"), 0.0, 0.0, 0.0, 0.0, 0.0]]
    for values in bad:
        client.wait_sim(0.05, each=lambda v=values: client.command(v))
    bad_hand = WrenchStamped()
    bad_hand.header.frame_id = "probe"  # must be world
    bad_hand.wrench.force.z = -5.0
    client.hand_pub.publish(bad_hand)
    client.wait_sim(0.1)
    assert np.max(np.abs(client.joints() - q0)) < 1e-5  # no motion
    assert proc.poll() is None
    text = log_path.read_text()
    assert "refused velocity command" in text and "refused hand wrench" in text
    # and it still obeys a good command
    client.wait_for(lambda: q0[0] - client.joints()[0] > 0.01, "joint 1 to move",
                    each=lambda: client.command([-0.2, 0, 0, 0, 0, 0, 0]))


def test_hand_wrench_shows_in_the_ft_reading(sim):
    client, proc, _ = sim

    def world_force():
        f = client.get("wrench").wrench.force
        q = client.get("pose").pose.orientation
        return Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix() @ np.array([f.x, f.y, f.z])

    client.wait_sim(0.3)
    before = world_force()
    hand = WrenchStamped()
    hand.header.frame_id = "world"
    hand.wrench.force.x = 4.0  # the hand pushes the probe along +x world

    def push():
        client.hand_pub.publish(hand)

    client.wait_sim(0.2, each=push)
    # the flange balances the hand: its force on the tool changes by -4 N along x
    delta = world_force() - before
    np.testing.assert_allclose(delta, [-4.0, 0.0, 0.0], atol=0.2)
    client.wait_sim(0.3)  # the hand lets go after its timeout
    np.testing.assert_allclose(world_force(), before, atol=0.2)


def test_reset_service_loads_scenarios_and_refuses_bad_ones(sim, tmp_path):
    client, proc, _ = sim
    good = generate_scenarios(2, 5)
    good_file = tmp_path / "good.json"
    save_scenarios(good_file, good)
    client.set_parameter("scenario_file", str(good_file))
    client.set_parameter("scenario_index", 1)
    clock_before = client.stamp()
    result = client.call(client.reset, Trigger.Request())
    assert result.success, result.message
    assert good[1].name in result.message
    client.wait_for(lambda: json.loads(client.get("scenario").data)["name"] == good[1].name, "the new /sim/scenario")
    client.wait_sim(0.05)
    assert client.stamp() > clock_before  # /clock keeps increasing across resets
    q_loaded = client.joints()

    # a scenario the robot cannot reach (far side of the area, beam pointing back at the robot)
    unreachable = generate_scenarios(300, 0)[110]
    bad_file = tmp_path / "unreachable.json"
    save_scenarios(bad_file, [unreachable])
    client.set_parameter("scenario_file", str(bad_file))
    client.set_parameter("scenario_index", 0)
    result = client.call(client.reset, Trigger.Request())
    assert not result.success and "outside the robot's workspace" in result.message
    # an index beyond the file, and a broken file
    client.set_parameter("scenario_file", str(good_file))
    client.set_parameter("scenario_index", 7)
    result = client.call(client.reset, Trigger.Request())
    assert not result.success and "out of range" in result.message
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    client.set_parameter("scenario_file", str(broken))
    result = client.call(client.reset, Trigger.Request())
    assert not result.success and "not valid JSON" in result.message
    client.wait_sim(0.05)
    np.testing.assert_allclose(client.joints(), q_loaded, atol=1e-6)  # the loaded world is untouched
    assert proc.poll() is None
