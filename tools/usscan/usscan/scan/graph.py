"""The scan graph (``usscan scan`` / ``usscan evaluate``): which nodes, with which parameters.

sim + segmentation + confidence + admittance + navigator, each its own process (`orchestrator`),
started once; the method and the model file are parameters of the navigator that change between
trials (`session.ScanSession`). The graph runs in the sim's lockstep (`us_sim_bridge.lockstep`): the
sim waits after each state sample for the controller's command and after each image for the
navigator's /sim/frame_done, so the outcome does not depend on the machine's speed;
``real_time_factor`` only caps the pace (docs/navigation.md, "Running a scan").
"""
from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from ..orchestrator import Graph, NodeSpec
from ..robot_graph import robot_graph_specs

if TYPE_CHECKING:
    from .session import ScanSession

METHODS = ("iprompt", "interval", "servo")
METHOD_SETS = {"iprompt": ("iprompt",), "interval": ("interval",), "servo": ("servo",),
               "both": ("iprompt", "interval"), "all": ("iprompt", "interval", "servo")}
MODEL_FILES = {"iprompt": "iprompt.npz", "interval": "interval.npz"}  # as usscan train writes them
REAL_TIME_FACTOR = 3.0  # the lockstep's cap; this machine's graph answers at about 1 x real time
# lockstep: the k-th placement of a graph starts at 2^20 s + k x 1024 s of sim time (a trial with its
# settling is at most ~65 s, the start-up at most STARTUP_TIMEOUT_S x the cap). Its times then do not
# depend on what ran before it, and they all lie in [2^20, 2^21) s, one binade of float64 (for 1023
# placements per graph start): a time in seconds has the same fractional rounding in every placement,
# so a trial computes the same to the bit whatever trials ran before it on the graph (`--jobs`)
RESET_CLOCK_GRID_S = 1024.0
RESET_CLOCK_BASE_S = 2.0 ** 20
NAVIGATOR = "navigator"
#: the confidence map's rate in a scan (Hz of sim time; every third 30 Hz image): the navigator judges the
#: image's quality and contact from it, which changes over tenths of a second; the map is the graph's
#: costliest step (57 ms a frame), and demonstrations keep it at every frame
CONFIDENCE_RATE_HZ = 10.0


def model_path(models_dir: Path | None, method: str) -> str:
    """The model file of ``method`` in ``models_dir`` ('' for the servo).

    Args:
        models_dir: the folder ``usscan train`` wrote (None: no models).
        method: ``iprompt``, ``interval`` or ``servo``.

    Returns:
        The model file's absolute path, '' for the servo.

    Raises:
        FileNotFoundError: a learned method and no such file (train it with ``usscan train``).
        ValueError: the file is not a readable model of the class the method needs (checked here, before
            any node starts, rather than by the navigator mid-run).
    """
    if method == "servo":
        return ""
    if models_dir is None:
        raise FileNotFoundError(f"method '{method}' needs --models MODELDIR (written by `usscan train`)")
    path = Path(models_dir) / MODEL_FILES[method]
    if not path.is_file():
        raise FileNotFoundError(f"no {MODEL_FILES[method]} in {models_dir} (write it with `usscan train --out "
                                f"{models_dir}`)")
    from us_promp_core import IntervalIProMP, IProMP, load_model

    model = load_model(path)  # ModelFileError (a ValueError) names the file and the problem
    needed = {"iprompt": IProMP, "interval": IntervalIProMP}[method]
    if type(model) is not needed:
        raise ValueError(f"{path}: holds a {type(model).__name__}, method '{method}' needs a {needed.__name__}")
    return str(path.resolve())


def graph_specs(scenario_file: Path, real_time_factor: float = REAL_TIME_FACTOR,
                lockstep: bool = True) -> list[NodeSpec]:
    """The scan graph; the navigator starts with the servo (no model) and is set per trial.

    Args:
        scenario_file: the scenario file the sim loads.
        real_time_factor: the cap of the sim's pace (lockstep) or its pace, a multiple of real time.
        lockstep: the sim's lockstep; False: every node runs on at its own speed, as on a real
            robot (for the real-time latency benchmark).

    Returns:
        The node specs.
    """
    return [
        *robot_graph_specs(scenario_file, real_time_factor, frame_consumers=(NAVIGATOR,) if lockstep else None,
                           reset_clock_grid_s=RESET_CLOCK_GRID_S if lockstep else 0.0,
                           reset_clock_base_s=RESET_CLOCK_BASE_S if lockstep else 0.0,
                           confidence_rate_hz=CONFIDENCE_RATE_HZ),
        NodeSpec("us_promp_core", "promp_navigator", name=NAVIGATOR, params_files=["config/navigator.yaml"],
                 # lockstep: its clock is the /probe/pose stamps, so it needs no /clock (250 callbacks/s less)
                 parameters={"lockstep": True, "use_sim_time": False} if lockstep else {"lockstep": False}),
    ]


@contextmanager
def scan_graph(scenario_file: Path, log_dir: Path, name: str, real_time_factor: float = REAL_TIME_FACTOR,
               wall_timeout_s: float = 600.0, lockstep: bool = True,
               specs: list[NodeSpec] | None = None,
               env: Mapping[str, str] | None = None) -> Iterator[ScanSession]:
    """Start the scan graph, wait until it is ready and yield a `ScanSession` on it.

    The graph is registered as ``name`` so another terminal can join it; it stops on the way out.

    Args:
        scenario_file: the scenario file the sim loads.
        log_dir: the per-node logs.
        name: the name to join the graph by.
        real_time_factor: the sim's pace, a multiple of real time.
        wall_timeout_s: the session's wall-clock deadline for each wait (s).
        lockstep: the sim's lockstep (`graph_specs`).
        specs: the nodes, instead of `graph_specs` (the fault graph, `fault_trials.fault_graph_specs`).
        env: variables set for the nodes on top of this process's environment (the fault graph's
            `fault_trials.FAULT_GRAPH_ENV`).

    Returns:
        A context manager yielding the session.

    Raises:
        NodeDied: a node exited (at any wait of the session).
        GraphError: the graph did not get ready in time.
    """
    from ..graphs import join_hint, registered
    from .session import ScanSession

    specs = specs or graph_specs(scenario_file.resolve(), real_time_factor, lockstep)
    pace = f"lockstep, at most {real_time_factor:g}" if lockstep else f"free-running at {real_time_factor:g}"
    print(f"starting {len(specs)} nodes: {', '.join(s.label for s in specs)} ({pace} x real time; logs in {log_dir})",
          file=sys.stderr)
    with registered(name) as record, Graph(specs, log_dir, env={**os.environ, **(env or {})}) as graph:
        print(join_hint(record.name), file=sys.stderr)
        with ScanSession(graph.check, wall_timeout_s) as session:
            session.graph = graph
            session.wait_ready()
            yield session
