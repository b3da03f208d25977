"""Records of running node graphs, so that a second terminal can join a graph's network namespace.

A graph started by ``usscan launch`` runs in a private network namespace (`netns`); DDS discovery
does not cross namespaces, so another process sees the graph only from inside the same one. While
it runs, the launching process keeps a record ``<run dir>/<name>.pid`` holding one line
``PID NETNS_INODE``: a process in that namespace and the namespace's inode (which guards against a
reused pid). ``scripts/isolated --join[=NAME]`` reads the same files (``nsenter --net=/proc/PID/ns/net``).

The run directory is ``$US_SCAN_RUN_DIR``, by default ``<checkout>/.cache/graphs``.
"""
from __future__ import annotations

import os
import re
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from .netns import current_netns, netns_of, workspace_root

_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def run_dir() -> Path:
    """Directory of the graph records."""
    configured = os.environ.get("US_SCAN_RUN_DIR")
    return Path(configured) if configured else workspace_root() / ".cache" / "graphs"


@dataclass(frozen=True)
class GraphRecord:
    """A running graph: its name, a process inside its namespace, and the namespace's inode."""

    name: str
    pid: int
    netns: int

    @property
    def path(self) -> Path:
        """The record file."""
        return run_dir() / f"{self.name}.pid"

    def alive(self) -> bool:
        """True while the recorded process exists and is still in the recorded namespace."""
        return netns_of(self.pid) == self.netns


def _read(path: Path) -> GraphRecord | None:
    try:
        pid, inode = path.read_text().split()
        return GraphRecord(path.stem, int(pid), int(inode))
    except (OSError, ValueError):
        return None


def running() -> list[GraphRecord]:
    """The graphs that are running now, by name; records of graphs that died are removed."""
    records = []
    for path in sorted(run_dir().glob("*.pid")):
        record = _read(path)
        if record is not None and record.alive():
            records.append(record)
        else:
            path.unlink(missing_ok=True)
    return records


def find(name: str | None) -> GraphRecord:
    """The running graph called ``name``, or the only running graph when ``name`` is None.

    Raises:
        ValueError: no such graph, no graph at all, or several graphs and no name.
    """
    graphs = running()
    if name is not None:
        for record in graphs:
            if record.name == name:
                return record
        known = ", ".join(r.name for r in graphs) or "none"
        raise ValueError(f"no running graph named '{name}' (running: {known})")
    if not graphs:
        raise ValueError("no node graph is running (start one with `scripts/usscan launch GRAPH.yaml`)")
    if len(graphs) > 1:
        raise ValueError(f"several graphs are running ({', '.join(r.name for r in graphs)}): "
                         "choose one with --graph NAME")
    return graphs[0]


@contextmanager
def registered(name: str) -> Iterator[GraphRecord]:
    """Record the current process as graph ``name`` for as long as the block runs.

    Raises:
        ValueError: a bad name, or a graph of that name is already running.
    """
    if not _NAME.match(name):
        raise ValueError(f"graph name {name!r}: use letters, digits, '_', '.', '-'")
    for record in running():
        if record.name == name:
            raise ValueError(f"a graph named '{name}' is already running (pid {record.pid}); "
                             "stop it or choose another --name")
    record = GraphRecord(name, os.getpid(), current_netns())
    record.path.parent.mkdir(parents=True, exist_ok=True)
    record.path.write_text(f"{record.pid} {record.netns}\n")
    try:
        yield record
    finally:
        if _read(record.path) == record:
            record.path.unlink(missing_ok=True)


def join_hint(name: str) -> str:
    """How to reach graph ``name`` from another terminal (printed by the commands that start one)."""
    return (f"graph '{name}' runs in a private network namespace; from another terminal:\n"
            f"  scripts/usscan topics [--graph {name}]          topics, types, publishers, rates\n"
            f"  scripts/usscan echo TOPIC [--graph {name}]      one line per message\n"
            f"  scripts/isolated --join={name} [CMD ...]        a shell, or any command, inside the graph")
