"""The node orchestrator: starts a graph of ROS 2 nodes, each as its own process, and stops it.

There is no ``ros2 launch`` on these machines. A graph is a list of `NodeSpec`; each executable is
found under the ament index exactly as ``ros2 run`` finds it (``<prefix>/lib/<package>/<exe>`` for
each prefix in ``AMENT_PREFIX_PATH``) and started with ``--ros-args`` (node name, parameter files,
parameter overrides, remappings). Output of each node goes to ``<log_dir>/<name>.log``. A node's
``nice`` (0-19) lowers its CPU priority (``nice -n``): the robot graphs start perception with 10, so
that on a loaded machine the control loop (sim, controller, clinician) keeps its rate and perception,
which drops frames by design, takes what is left.

Stopping sends SIGINT (rclpy's clean shutdown), then SIGTERM, then SIGKILL after grace periods.
A node that exits on its own is reported by `Graph.poll` / `Graph.check`, which raise
`NodeDied` naming the node and the tail of its log. `Graph.kill` and `Graph.restart` kill one node on
purpose and start it again (fault injection); `check` does not report a node killed that way.

Graph files (``usscan launch FILE``) are YAML:

    nodes:
      - package: us_sim_bridge
        executable: sim_node
        name: sim                      # optional, default: the executable
        params_files: [config/sim.yaml] # relative to the package share dir, or absolute
        parameters: {use_sim_time: false}
        remappings: {/us/image: /us/image_raw}
        nice: 0                        # optional, 0-19
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from us_common.parameters import check_parameter_file
from us_common.text_file import read_text


class NodeDied(RuntimeError):
    """A node of the graph exited while the graph was meant to be running."""


def find_executable(package: str, executable: str, prefixes: Sequence[str] | None = None) -> Path:
    """Path of ``executable`` of ``package`` in the ament index, as ``ros2 run`` resolves it.

    Args:
        package: the package name.
        executable: the executable name.
        prefixes: the install prefixes searched (default ``AMENT_PREFIX_PATH``).

    Returns:
        The executable's path.

    Raises:
        FileNotFoundError: no prefixes, the package is not found or has no such executable.
    """
    if prefixes is None:
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if not prefixes:
        raise FileNotFoundError("AMENT_PREFIX_PATH is empty: source scripts/env.sh (or the workspace install)")
    for prefix in prefixes:
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", package)
        if marker.exists():
            path = Path(prefix, "lib", package, executable)
            if path.is_file() and os.access(path, os.X_OK):
                return path
            raise FileNotFoundError(f"package '{package}' (in {prefix}) has no executable '{executable}'")
    raise FileNotFoundError(f"package '{package}' not found in AMENT_PREFIX_PATH ({os.pathsep.join(prefixes)})")


def package_share(package: str, prefixes: Sequence[str] | None = None) -> Path:
    """The share directory of ``package`` in the ament index.

    Args:
        package: the package name.
        prefixes: the install prefixes searched (default ``AMENT_PREFIX_PATH``).

    Returns:
        The share directory.

    Raises:
        FileNotFoundError: the package is not found.
    """
    if prefixes is None:
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        if Path(prefix, "share", "ament_index", "resource_index", "packages", package).exists():
            return Path(prefix, "share", package)
    raise FileNotFoundError(f"package '{package}' not found in AMENT_PREFIX_PATH")


def _param_literal(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_param_literal(v) for v in value) + "]"
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


@dataclass
class NodeSpec:
    """One node of a graph."""

    package: str
    executable: str
    name: str | None = None
    params_files: list[str] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    remappings: dict[str, str] = field(default_factory=dict)
    arguments: list[str] = field(default_factory=list)
    nice: int = 0  # CPU priority offset (0-19; higher = lower priority)

    def __post_init__(self) -> None:
        if isinstance(self.nice, bool) or not isinstance(self.nice, int) or not 0 <= self.nice <= 19:
            raise ValueError(f"node '{self.label}': nice must be an integer in [0, 19], got {self.nice!r}")

    @property
    def label(self) -> str:
        """Name used for the log file and in messages."""
        return self.name or self.executable

    def command(self, prefixes: Sequence[str] | None = None) -> list[str]:
        """The full command line (executable + --ros-args ...)."""
        cmd = [str(find_executable(self.package, self.executable, prefixes)), *self.arguments, "--ros-args"]
        if self.nice:
            cmd = ["nice", "-n", str(self.nice), *cmd]
        if self.name:
            cmd += ["-r", f"__node:={self.name}"]
        for params_file in self.params_files:
            path = Path(params_file)
            if not path.is_absolute():
                path = package_share(self.package, prefixes) / path
            if not path.is_file():
                raise FileNotFoundError(f"node '{self.label}': parameter file {path} not found")
            try:  # rcl would fail inside the node; say it before any node starts
                check_parameter_file(path)
            except ValueError as exc:
                raise ValueError(f"node '{self.label}': {exc}") from None
            cmd += ["--params-file", str(path)]
        for key, value in self.parameters.items():
            cmd += ["-p", f"{key}:={_param_literal(value)}"]
        for src, dst in self.remappings.items():
            cmd += ["-r", f"{src}:={dst}"]
        return cmd

    @classmethod
    def from_mapping(cls, obj: Mapping[str, Any], where: str) -> "NodeSpec":
        """Build from a graph-file entry.

        Args:
            obj: the entry (package, executable and optional name, params_files, parameters,
                remappings, arguments, nice).
            where: names the entry in error messages.

        Returns:
            The node spec.

        Raises:
            ValueError: not a mapping, unknown keys, or no package / executable (naming the entry).
        """
        if not isinstance(obj, Mapping):
            raise ValueError(f"{where}: must be a mapping")
        unknown = set(obj) - {"package", "executable", "name", "params_files", "parameters", "remappings", "arguments",
                              "nice"}
        if unknown:
            raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
        for key in ("package", "executable"):
            if not isinstance(obj.get(key), str) or not obj[key]:
                raise ValueError(f"{where}.{key}: required non-empty string")
        return cls(
            package=obj["package"], executable=obj["executable"], name=obj.get("name"),
            params_files=list(obj.get("params_files", [])), parameters=dict(obj.get("parameters", {})),
            remappings=dict(obj.get("remappings", {})), arguments=[str(a) for a in obj.get("arguments", [])],
            nice=obj.get("nice", 0),
        )


def load_graph_file(path: str | os.PathLike) -> list[NodeSpec]:
    """Read a YAML graph file (see the module docstring)."""
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(read_text(path, "graph file"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(doc, Mapping) or not isinstance(doc.get("nodes"), list) or not doc["nodes"]:
        raise ValueError(f"{path}: expected a mapping with a non-empty 'nodes' list")
    specs = [NodeSpec.from_mapping(obj, f"{path}: nodes[{i}]") for i, obj in enumerate(doc["nodes"])]
    labels = [s.label for s in specs]
    dupes = sorted({x for x in labels if labels.count(x) > 1})
    if dupes:
        raise ValueError(f"{path}: duplicate node names {dupes}")
    return specs


@dataclass
class RunningNode:
    """A started node process."""

    spec: NodeSpec
    process: subprocess.Popen
    log_path: Path

    def log_tail(self, lines: int = 20) -> str:
        """The last lines of the node's log."""
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


class Graph:
    """A running set of node processes; a context manager that always stops them.

    Args:
        specs: the nodes (unique names).
        log_dir: where each node's log goes.
        env: the nodes' environment (default: this process's).

    Raises:
        ValueError: duplicate node names.
    """

    def __init__(self, specs: Sequence[NodeSpec], log_dir: str | os.PathLike,
                 env: Mapping[str, str] | None = None) -> None:
        labels = [s.label for s in specs]
        if len(set(labels)) != len(labels):
            raise ValueError(f"duplicate node names in graph: {labels}")
        self.specs = list(specs)
        self.log_dir = Path(log_dir)
        self.env = dict(os.environ if env is None else env)
        self.nodes: list[RunningNode] = []
        self.killed: set[str] = set()  # labels of the nodes `kill` stopped on purpose (until `restart`)

    def _launch(self, spec: NodeSpec, cmd: list[str], mode: str) -> RunningNode:
        log_path = self.log_dir / f"{spec.label}.log"
        with open(log_path, mode) as log:
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        return RunningNode(spec, proc, log_path)

    def start(self) -> "Graph":
        """Start every node (in order). Resolves all commands first, so a typo starts nothing."""
        commands = [spec.command() for spec in self.specs]
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for spec, cmd in zip(self.specs, commands):
            self.nodes.append(self._launch(spec, cmd, "wb"))
        return self

    def node(self, label: str) -> RunningNode:
        """The running node ``label``; KeyError naming the graph's nodes when there is none."""
        for n in self.nodes:
            if n.spec.label == label:
                return n
        raise KeyError(f"no node '{label}' in the graph (nodes: {[n.spec.label for n in self.nodes]})")

    def kill(self, label: str, sig: int = signal.SIGKILL, timeout_s: float = 5.0) -> int:
        """Kill node ``label`` on purpose (its process group, with ``sig``) and wait until it is gone.

        `check` does not report it (`poll` does) until `restart` starts it again.

        Returns:
            Its exit code.
        """
        n = self.node(label)
        self.killed.add(label)
        try:
            os.killpg(n.process.pid, sig)
        except ProcessLookupError:
            pass
        return n.process.wait(timeout=timeout_s)

    def restart(self, label: str) -> RunningNode:
        """Start node ``label`` again (stopping it first if it still runs); its log goes on in the same file."""
        n = self.node(label)
        if n.process.poll() is None:
            self.kill(label, signal.SIGTERM)
        with open(n.log_path, "ab") as log:
            log.write(f"\n--- restarted by the orchestrator at {time.time():.3f} (wall clock, s) ---\n".encode())
        fresh = self._launch(n.spec, n.spec.command(), "ab")
        self.nodes[self.nodes.index(n)] = fresh
        self.killed.discard(label)
        return fresh

    def poll(self) -> list[RunningNode]:
        """Nodes that have exited (killed on purpose or not)."""
        return [n for n in self.nodes if n.process.poll() is not None]

    def check(self) -> None:
        """Raise `NodeDied` if any node has exited, other than one `kill` stopped on purpose."""
        dead = [n for n in self.poll() if n.spec.label not in self.killed]
        if dead:
            n = dead[0]
            raise NodeDied(f"node '{n.spec.label}' exited with code {n.process.returncode}; "
                           f"last lines of {n.log_path}:\n{n.log_tail()}")

    def stop(self, grace_s: float = 5.0) -> dict[str, int]:
        """Stop all nodes (SIGINT, then SIGTERM, then SIGKILL); returns their exit codes."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [n for n in self.nodes if n.process.poll() is None]
            if not alive:
                break
            for n in alive:
                try:
                    os.killpg(n.process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace_s
            for n in alive:
                try:
                    n.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {n.spec.label: n.process.wait() for n in self.nodes}

    def __enter__(self) -> "Graph":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
