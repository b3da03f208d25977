"""scripts/isolated: a private namespace is detected (not nested), a fresh one on request, and
--join / --join-pid enter the namespace of a running graph or process."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ISOLATED = str(ROOT / "scripts" / "isolated")

pytestmark = pytest.mark.skipif(shutil.which("unshare") is None or shutil.which("nsenter") is None,
                                reason="needs util-linux unshare and nsenter")


def _env(run_dir: Path | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "US_SCAN_NO_NETNS"}
    if run_dir is not None:
        env["US_SCAN_RUN_DIR"] = str(run_dir)
    return env


def _run(command: list[str], run_dir: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(command, env=_env(run_dir), capture_output=True, text=True, timeout=60, cwd=ROOT)


def _host_like(script: str) -> list[str]:
    """Run ``script`` in a throwaway namespace that, like a host's, has an interface besides lo
    (a bridge that stays down); return its output lines."""
    done = _run(["unshare", "-n", "sh", "-c", f"ip link add usscan-test type bridge && {script}"])
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_a_private_namespace_is_not_nested():
    show = "readlink /proc/self/ns/net"
    outside, isolated, inner = _host_like(f'{show}; {ISOLATED} sh -c "{show}; {ISOLATED} {show}"')
    assert isolated != outside  # a namespace with more than loopback is left
    assert inner == isolated    # from inside a private one, scripts/isolated runs the command in place


def test_new_always_makes_a_fresh_namespace():
    show = "readlink /proc/self/ns/net"
    isolated, fresh = _host_like(f'{ISOLATED} sh -c "{show}; {ISOLATED} --new {show}"')
    assert fresh != isolated


@pytest.fixture
def namespaced_sleeper():
    """A process in a namespace of its own (stands for a running graph)."""
    proc = subprocess.Popen(["unshare", "-n", "sleep", "60"])
    try:
        ns_path = Path(f"/proc/{proc.pid}/ns/net")
        for _ in range(200):  # until unshare has entered the new namespace
            if os.readlink(ns_path) != os.readlink("/proc/self/ns/net"):
                break
            subprocess.run(["sleep", "0.05"])
        yield proc.pid, os.readlink(ns_path), os.stat(ns_path).st_ino
    finally:
        proc.kill()
        proc.wait()


def test_join_pid_enters_the_namespace_of_a_process(namespaced_sleeper):
    pid, ns, _ = namespaced_sleeper
    assert ns != os.readlink("/proc/self/ns/net")
    done = _run([ISOLATED, f"--join-pid={pid}", "readlink", "/proc/self/ns/net"])
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == ns


def test_join_finds_the_running_graph_by_its_record(namespaced_sleeper, tmp_path):
    pid, ns, inode = namespaced_sleeper
    done = _run([ISOLATED, "--join", "true"], tmp_path)
    assert done.returncode == 1 and "no node graph is running" in done.stderr
    (tmp_path / "stale.pid").write_text(f"{pid} {inode + 1}\n")  # same pid, another namespace: ignored
    done = _run([ISOLATED, "--join", "true"], tmp_path)
    assert done.returncode == 1 and "no node graph is running" in done.stderr

    (tmp_path / "sim.pid").write_text(f"{pid} {inode}\n")
    done = _run([ISOLATED, "--join", "readlink", "/proc/self/ns/net"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == ns
    (tmp_path / "other.pid").write_text(f"{os.getpid()} {os.stat('/proc/self/ns/net').st_ino}\n")
    done = _run([ISOLATED, "--join", "true"], tmp_path)
    assert done.returncode == 1 and "several graphs are running (other sim)" in done.stderr
    done = _run([ISOLATED, "--join=sim", "readlink", "/proc/self/ns/net"], tmp_path)
    assert done.stdout.strip() == ns
    done = _run([ISOLATED, "--join=nope", "true"], tmp_path)
    assert done.returncode == 1 and "no running graph named 'nope' (running: other sim)" in done.stderr


def test_usage_errors():
    assert _run([ISOLATED]).returncode == 2
    assert _run([ISOLATED, "--new"]).returncode == 2
    assert _run([ISOLATED, "--bogus", "true"]).returncode == 2
