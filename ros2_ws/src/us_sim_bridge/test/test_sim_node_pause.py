"""sim_node's /sim/paused in the lockstep: the installed executable as a subprocess, a client in this
process standing in for the controller (it answers each state sample with a stamped command).

The sim must say it holds still only once the controller has answered the state sample it holds
at, so that a client acting on /sim/paused (a reset, a mode switch) finds the control loop done with
that instant; and it must say so again for every new pause request and for a reset while paused.
"""
import os
import subprocess
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, Header  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from us_common.ros import qos  # noqa: E402
from us_common.ros.frame_done import stamped_command  # noqa: E402
from us_common.ros.testing import TopicProbe, stop_process  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

INSTALL = Path(__file__).resolve().parents[3] / "install" / "us_sim_bridge"
EXECUTABLE = INSTALL / "lib" / "us_sim_bridge" / "sim_node"
CONFIG = INSTALL / "share" / "us_sim_bridge" / "config" / "sim.yaml"
# The sim's first state sample goes out before this client is matched, so its answer never comes: the sim
# stops waiting for it after LOCKSTEP_TIMEOUT_S and waits again once answers come. The client must be
# matched by then, and answering, well before the pause: with the pause at 20 ms and a 2 s timeout, a
# discovery slower than 2 s (seen in CI) had the sim pause before this client saw a single state.
PAUSE_NS = 1_000_000_000  # 1 s: the 251st state sample at 250 Hz
LOCKSTEP_TIMEOUT_S = 15.0  # the slowest discovery tolerated
WITHHELD_CHECK_S = 1.0  # how long the test waits for a /sim/paused that must not come (< LOCKSTEP_TIMEOUT_S)


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Controller(TopicProbe):
    """Answers every state sample at once, except those listed in ``withheld`` (until `release`)."""

    def __init__(self) -> None:
        super().__init__("sim_pause_test_controller", background=True)
        self.withheld: set[int] = set()
        self.states: list[int] = []
        self.guard = threading.Lock()
        self.command_pub = self.publisher(Float64MultiArray, "/velocity_controller/commands", qos.RELIABLE)
        self.node.create_subscription(JointState, "/joint_states", self._on_state, qos.RELIABLE)
        self.record(Header, "/sim/paused", qos.RELIABLE, key="paused")
        self.reset = self.node.create_client(Trigger, "/sim/reset")
        self.set_params = self.node.create_client(SetParameters, "/sim/set_parameters")

    def _on_state(self, msg: JointState) -> None:
        ns = _ns(msg.header.stamp)
        with self.guard:
            self.states.append(ns)
            if ns in self.withheld:
                return
        self.command_pub.publish(stamped_command([0.0] * 7, ns))

    def release(self, ns: int) -> None:
        with self.guard:
            self.withheld.discard(ns)
        self.command_pub.publish(stamped_command([0.0] * 7, ns))

    def paused(self) -> list[int]:
        return [_ns(m.stamp) for m in self.messages("paused")]

    def pause_at(self, seconds: float) -> None:
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=seconds)
        result = self.call(self.set_params, SetParameters.Request(
            parameters=[ParameterMsg(name="pause_at_s", value=value)]))
        assert result.results[0].successful, result.results[0].reason


def test_the_sim_says_it_holds_still_once_the_controller_has_answered(tmp_path):
    assert EXECUTABLE.exists(), f"{EXECUTABLE} missing: run scripts/setup (scripts/test does)"
    controller = Controller()
    controller.withheld.add(PAUSE_NS)
    with (tmp_path / "sim_node.log").open("w") as log:
        proc = subprocess.Popen(
            [str(EXECUTABLE), "--ros-args", "--params-file", str(CONFIG), "-p", "seed:=1",
             "-p", "lockstep.enabled:=true", "-p", "lockstep.frame_consumers:=''",
             # the sim's first state goes out before this client is matched: LOCKSTEP_TIMEOUT_S later the sim
             # stops waiting for its answer, and waits again once answers come (`us_sim_bridge.lockstep`)
             "-p", f"lockstep.timeout_s:={LOCKSTEP_TIMEOUT_S}", "-p", f"pause_at_s:={PAUSE_NS * 1e-9}",
             "-p", "reset_clock_grid_s:=10.0"],
            stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
    try:
        controller.wait_for(lambda: PAUSE_NS in controller.states, "the state sample at the pause time")
        time.sleep(WITHHELD_CHECK_S)  # the answer to it is withheld: the sim must not say it holds still
        assert controller.paused() == []
        controller.release(PAUSE_NS)
        controller.wait_for(lambda: controller.paused() == [PAUSE_NS], "/sim/paused at the pause time")

        controller.pause_at(0.0)  # a new request while holding still at that instant: said again
        controller.wait_for(lambda: controller.paused() == [PAUSE_NS] * 2, "/sim/paused again")

        result = controller.call(controller.reset, Trigger.Request())  # while paused at t = 0
        assert result.success, result.message
        start_ns = 10_000_000_000  # the clock grid: the next multiple of 10 s
        controller.wait_for(lambda: controller.paused() == [PAUSE_NS] * 2 + [start_ns],
                            "/sim/paused at the new placement's start")
        assert controller.states[-1] == start_ns
    finally:
        stop_process(proc)
        controller.close()
