"""Graph records (usscan.graphs) and where each usscan command runs (usscan.cli.namespace_prefix)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from usscan import cli, graphs
from usscan.netns import current_netns, interfaces


@pytest.fixture
def run_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("US_SCAN_RUN_DIR", str(tmp_path))
    monkeypatch.delenv("US_SCAN_NO_NETNS", raising=False)
    return tmp_path


def test_interfaces_are_read_from_the_namespace_table():
    table = ("Inter-|   Receive |  Transmit\n face |bytes    packets\n"
             "    lo:       0       0    0\n  eth0: 1234 5 0\n")
    assert interfaces(table) == ["lo", "eth0"]
    assert "lo" in interfaces()


def test_a_registered_graph_is_listed_until_its_block_ends(run_dir):
    with graphs.registered("sim") as record:
        assert (run_dir / "sim.pid").read_text() == f"{os.getpid()} {current_netns()}\n"
        assert graphs.running() == [record] and graphs.find(None) == record == graphs.find("sim")
        with pytest.raises(ValueError, match="already running"):
            with graphs.registered("sim"):
                pass
        with graphs.registered("second"):
            with pytest.raises(ValueError, match=r"several graphs are running \(second, sim\)"):
                graphs.find(None)
    assert not list(run_dir.iterdir())
    with pytest.raises(ValueError, match="no node graph is running"):
        graphs.find(None)
    with pytest.raises(ValueError, match="graph name"):
        with graphs.registered("../x"):
            pass


def test_records_of_dead_graphs_are_dropped(run_dir):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (run_dir / "dead.pid").write_text(f"{gone.pid} {current_netns()}\n")
    (run_dir / "moved.pid").write_text(f"{os.getpid()} {current_netns() + 1}\n")
    (run_dir / "garbage.pid").write_text("not a record\n")
    assert graphs.running() == []
    assert not list(run_dir.iterdir())
    with pytest.raises(ValueError, match="no running graph named 'dead'"):
        graphs.find("dead")


def test_ros_commands_run_in_the_right_namespace(run_dir, monkeypatch):
    isolated = str(cli.isolated_script())
    monkeypatch.setattr(cli, "in_private_netns", lambda: False)  # as in a terminal on the host
    assert cli.namespace_prefix("private") == [isolated]
    with pytest.raises(ValueError, match="no node graph is running"):
        cli.namespace_prefix("graph")
    (run_dir / "sim.pid").write_text(f"{os.getpid()} {current_netns()}\n")
    assert cli.namespace_prefix("graph") == []  # already in the graph's namespace
    monkeypatch.setattr(cli, "current_netns", lambda: 1)  # a terminal elsewhere
    assert cli.namespace_prefix("graph") == [isolated, "--join=sim"]
    assert cli.namespace_prefix("graph", "sim") == [isolated, "--join=sim"]
    monkeypatch.setattr(cli, "in_private_netns", lambda: True)  # e.g. a shell from scripts/isolated --join
    assert cli.namespace_prefix("private") == []
    assert cli.namespace_prefix("graph") == []
    assert cli.namespace_prefix("graph", "sim") == [isolated, "--join=sim"]
    monkeypatch.setenv("US_SCAN_NO_NETNS", "1")
    assert cli.namespace_prefix("graph", "sim") == []


def test_every_command_parses_with_its_own_module_only():
    code = ("import sys; from usscan.cli import build_parser\n"
            "args = build_parser().parse_args(['launch', 'g.yaml', '--name', 'x'])\n"
            "print(args.func.__module__, args.name, 'torch' in sys.modules, 'us_perception.train' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.split() == ["usscan.launch", "x", "False", "False"], done.stderr
    for name, command in cli.COMMANDS.items():
        done = subprocess.run([sys.executable, "-m", "usscan", name, "--help"], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0 and done.stdout.startswith(f"usage: usscan {name}"), done.stderr
        assert command.help in " ".join(done.stdout.split())
    done = subprocess.run([sys.executable, "-m", "usscan"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and all(name in done.stdout for name in cli.COMMANDS)
