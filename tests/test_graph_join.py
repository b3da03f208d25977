"""A graph started with `usscan launch` in a namespace of its own is watched from a second process:
`scripts/isolated --join=NAME usscan topics` lists its topics with rates, `usscan echo --graph NAME`
joins by itself and prints its messages, and a process outside that namespace sees nothing."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ISOLATED = str(ROOT / "scripts" / "isolated")
WAIT_S = 180.0  # generous upper bound for a node to come up on a heavily oversubscribed machine

pytestmark = [pytest.mark.ros, pytest.mark.skipif(shutil.which("unshare") is None or shutil.which("nsenter") is None,
                                                  reason="needs util-linux unshare and nsenter")]

TALKER = f"""#!{sys.executable}
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Float32MultiArray, String

rclpy.init()
node = rclpy.create_node("talker")
array = node.create_publisher(Float32MultiArray, "/demo/array", 10)
latched = node.create_publisher(String, "/demo/latched",
                                 QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
latched.publish(String(data="hello"))
node.create_timer(0.05, lambda: array.publish(Float32MultiArray(data=[0.5] * 1000)))
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


@pytest.fixture
def talker_graph(tmp_path):
    """A graph file with one test-only publisher node, under a fake ament prefix; the environment
    to run usscan with (its own run directory)."""
    prefix = tmp_path / "prefix"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "demo_pkg").write_text("")
    (prefix / "lib" / "demo_pkg").mkdir(parents=True)
    talker = prefix / "lib" / "demo_pkg" / "talker"
    talker.write_text(TALKER)
    talker.chmod(0o755)
    graph = tmp_path / "demo.yaml"
    graph.write_text("nodes:\n  - {package: demo_pkg, executable: talker}\n")
    env = {k: v for k, v in os.environ.items() if k != "US_SCAN_NO_NETNS"}
    env.update(AMENT_PREFIX_PATH=os.pathsep.join([str(prefix), os.environ.get("AMENT_PREFIX_PATH", "")]),
               US_SCAN_RUN_DIR=str(tmp_path / "run"))
    return graph, env


def _usscan(*args: str, env: dict[str, str], timeout: float = WAIT_S) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_a_launched_graph_is_joined_from_a_second_process(talker_graph, tmp_path):
    graph, env = talker_graph
    record = tmp_path / "run" / "jointest.pid"
    launch = subprocess.Popen([ISOLATED, "--new", sys.executable, "-m", "usscan", "launch", str(graph),
                               "--name", "jointest", "--log-dir", str(tmp_path / "logs")],
                              env=env, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + WAIT_S
        while not record.exists() and launch.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert record.exists(), launch.stderr.read() if launch.poll() is not None else "no record"
        pid, inode = map(int, record.read_text().split())
        assert os.stat(f"/proc/{pid}/ns/net").st_ino == inode != os.stat("/proc/self/ns/net").st_ino

        topics = _usscan(ISOLATED, "--join=jointest", sys.executable, "-m", "usscan", "topics", env=env)
        assert topics.returncode == 0, topics.stderr
        rows = {line.split()[0]: line.split()[1:] for line in topics.stdout.splitlines()[1:-1]}
        assert rows["/demo/array"][:2] == ["std_msgs/msg/Float32MultiArray", "1"]
        assert rows["/demo/array"][3] == "Hz" and 5.0 < float(rows["/demo/array"][2]) < 40.0  # published at 20 Hz
        assert rows["/demo/latched"] == ["std_msgs/msg/String", "1", "-"]

        echo = _usscan(sys.executable, "-m", "usscan", "echo", "/demo/array", "-n", "2", "--graph", "jointest", env=env)
        assert echo.returncode == 0, echo.stderr
        line = "layout.dim=[] layout.data_offset=0 data=[0.5, 0.5, 0.5, 0.5, ... (1000 values)]"
        assert echo.stdout.splitlines() == [line] * 2
        latched = _usscan(ISOLATED, "--join", sys.executable, "-m", "usscan", "echo", "demo/latched", "--once", env=env)
        assert latched.stdout == "data='hello'\n", latched.stderr

        alone = _usscan(ISOLATED, "--new", sys.executable, "-m", "usscan", "topics", "--wait", "2", env=env)
        assert alone.returncode == 1 and "no topics" in alone.stderr
    finally:
        if launch.poll() is None:
            os.kill(launch.pid, signal.SIGINT)
        code = launch.wait(timeout=WAIT_S)
    hint = launch.stderr.read()
    assert code == 0, hint
    assert "scripts/isolated --join=jointest" in hint and "scripts/usscan topics" in hint
    assert not record.exists()
