"""The orchestrator resolves executables like `ros2 run`, passes --ros-args, and stops its nodes."""
from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from usscan.orchestrator import Graph, NodeDied, NodeSpec, find_executable, load_graph_file


def _fake_prefix(tmp_path: Path, package: str, scripts: dict[str, str]) -> Path:
    prefix = tmp_path / "install" / package
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).write_text("")
    (prefix / "share" / package / "config").mkdir(parents=True)
    (prefix / "share" / package / "config" / "p.yaml").write_text("x:\n  ros__parameters: {}\n")
    (prefix / "lib" / package).mkdir(parents=True)
    for name, body in scripts.items():
        path = prefix / "lib" / package / name
        path.write_text("#!/bin/sh\n" + body + "\n")
        path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return prefix


def test_find_executable_like_ros2_run(tmp_path):
    prefix = _fake_prefix(tmp_path, "pkg_a", {"node_a": "exit 0"})
    assert find_executable("pkg_a", "node_a", [str(prefix)]) == prefix / "lib" / "pkg_a" / "node_a"
    with pytest.raises(FileNotFoundError, match="no executable 'nope'"):
        find_executable("pkg_a", "nope", [str(prefix)])
    with pytest.raises(FileNotFoundError, match="package 'pkg_b' not found"):
        find_executable("pkg_b", "node_a", [str(prefix)])


def test_command_line_carries_ros_args(tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path, "pkg_a", {"node_a": "exit 0"})
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    spec = NodeSpec("pkg_a", "node_a", name="n1", params_files=["config/p.yaml"],
                    parameters={"use_sim_time": True, "gain": 2.5, "axes": [1, 0]},
                    remappings={"/in": "/other"})
    cmd = spec.command()
    assert cmd[1] == "--ros-args"
    assert ["-r", "__node:=n1"] == cmd[2:4]
    assert str(prefix / "share" / "pkg_a" / "config" / "p.yaml") in cmd
    assert "use_sim_time:=true" in cmd and "gain:=2.5" in cmd and "axes:=[1,0]" in cmd
    assert "/in:=/other" in cmd
    with pytest.raises(FileNotFoundError, match="parameter file"):
        NodeSpec("pkg_a", "node_a", params_files=["config/missing.yaml"]).command()


def test_a_niced_node_runs_at_a_lower_cpu_priority(tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path, "pkg_a", {"prio": "cut -d' ' -f19 /proc/$$/stat; exec sleep 60"})
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    graph = Graph([NodeSpec("pkg_a", "prio", nice=7)], tmp_path / "logs")
    with graph:
        log = tmp_path / "logs" / "prio.log"
        deadline = time.monotonic() + 10
        while not log.read_text().strip() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert int(log.read_text().split()[0]) == os.getpriority(os.PRIO_PROCESS, 0) + 7
        node = graph.nodes[0].process
    assert node.poll() is not None  # nice execs the node: stopping it stops the node itself
    for bad in (-1, 20, 2.5, True):
        with pytest.raises(ValueError, match="nice"):
            NodeSpec("pkg_a", "prio", nice=bad)
    graph_file = tmp_path / "g.yaml"
    graph_file.write_text("nodes:\n  - {package: pkg_a, executable: prio, nice: 5}\n")
    assert load_graph_file(graph_file)[0].nice == 5


def test_graph_reports_a_dead_node_and_stops_the_rest(tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path, "pkg_a", {"sleeper": "echo up; exec sleep 60", "crasher": "echo boom; exit 3"})
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    graph = Graph([NodeSpec("pkg_a", "sleeper"), NodeSpec("pkg_a", "crasher")], tmp_path / "logs")
    with graph:
        deadline = time.monotonic() + 10
        while not graph.poll() and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(NodeDied, match="'crasher' exited with code 3(.|\n)*boom"):
            graph.check()
    codes = {n.spec.label: n.process.returncode for n in graph.nodes}
    assert codes["crasher"] == 3
    assert codes["sleeper"] != 0  # it was signalled, not left running
    assert (tmp_path / "logs" / "sleeper.log").read_text().startswith("up")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_terminated_cli_stops_its_graph(tmp_path, sig):
    """`usscan launch` stopped by SIGTERM / SIGHUP / SIGINT stops its nodes (they run in sessions of their
    own), also when started as a background job (SIGINT ignored, as a shell leaves it)."""
    pid_file = tmp_path / "sleeper.pid"
    prefix = _fake_prefix(tmp_path, "pkg_a", {"sleeper": f"echo $$ > {pid_file}; exec sleep 60"})
    (tmp_path / "graph.yaml").write_text("nodes:\n  - {package: pkg_a, executable: sleeper}\n")
    env = {**os.environ, "AMENT_PREFIX_PATH": str(prefix), "US_SCAN_NO_NETNS": "1",
           "US_SCAN_RUN_DIR": str(tmp_path / "run")}
    cli = subprocess.Popen([sys.executable, "-m", "usscan", "launch", str(tmp_path / "graph.yaml"),
                            "--log-dir", str(tmp_path / "logs"), "--name", f"term{os.getpid()}"],
                           env=env, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 30
    while not (pid_file.exists() and pid_file.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.05)
    node_pid = int(pid_file.read_text())
    cli.send_signal(sig)
    _, err = cli.communicate(timeout=30)
    if sig == signal.SIGINT:  # Ctrl-C: a normal stop
        assert cli.returncode == 0 and "stopping" in err, err
    else:
        assert cli.returncode == 128 + sig, err
        assert f"stopping ({signal.Signals(sig).name})" in err
    with pytest.raises(ProcessLookupError):
        os.kill(node_pid, 0)


def test_graph_file_errors_name_the_entry(tmp_path):
    bad = tmp_path / "g.yaml"
    bad.write_text("nodes:\n  - package: p\n")
    with pytest.raises(ValueError, match=r"nodes\[0\].executable"):
        load_graph_file(bad)
    bad.write_text("nodes:\n  - {package: p, executable: e, colour: red}\n")
    with pytest.raises(ValueError, match="unknown keys"):
        load_graph_file(bad)
    bad.write_text("nodes:\n  - {package: p, executable: e}\n  - {package: q, executable: e}\n")
    with pytest.raises(ValueError, match="duplicate node names"):
        load_graph_file(bad)
    bad.write_text("nodes: [")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_graph_file(bad)


def test_a_node_killed_on_purpose_is_not_reported_and_restarts_with_its_log_kept(tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path, "pkg_a", {"sleeper": "echo up; exec sleep 60"})
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    with Graph([NodeSpec("pkg_a", "sleeper"), NodeSpec("pkg_a", "sleeper", name="other")], tmp_path / "logs") as graph:
        first = graph.node("sleeper").process.pid
        deadline = time.monotonic() + 10
        while "up" not in (tmp_path / "logs" / "sleeper.log").read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert graph.kill("sleeper") == -signal.SIGKILL
        assert [n.spec.label for n in graph.poll()] == ["sleeper"]  # the orchestrator sees it dead
        graph.check()  # but does not report a kill it was asked for
        fresh = graph.restart("sleeper")
        assert fresh.process.pid != first and graph.node("sleeper") is fresh and not graph.poll()
        deadline = time.monotonic() + 10
        while (tmp_path / "logs" / "sleeper.log").read_text().count("up") < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        log = (tmp_path / "logs" / "sleeper.log").read_text()
        assert log.startswith("up") and "restarted by the orchestrator" in log and log.count("up") == 2
        os.killpg(graph.node("other").process.pid, signal.SIGKILL)  # a death nobody asked for is reported
        graph.node("other").process.wait(5)
        with pytest.raises(NodeDied, match="'other'"):
            graph.check()
        with pytest.raises(KeyError, match="no node 'nope'"):
            graph.kill("nope")
