"""``usscan record --scenarios FILE --out DIR``: one demonstration bag per scenario, from the running graph.

Starts the demonstration graph (sim, segmentation, confidence, admittance, clinician, recorder; each
its own process, `orchestrator`, on the Fast DDS profile `us_demonstrations.transport.FASTDDS_PROFILE`
unless the environment names one: shared memory sized so that a stalled recorder loses nothing) in
a private network namespace (it prints how to join it), then for each scenario of the file:

1. the admittance controller holds (``/admittance/set_mode/hold``), the sim loads the scenario
   (``scenario_index`` parameter + ``/sim/reset``), the controller re-activates (``/admittance/reset``);
2. the recorder is told the bag (parameters ``bag_name``, ``scenario_index``, ``scenario_name``,
   ``images``) and ``/recorder/start`` opens it (retried until the recorder has the new latched
   /sim/scenario);
3. ``/clinician/start``: the clinician hand-guides the probe until its /scan/status says centred
   or failed (or ``--timeout`` s of wall time pass);
4. ``--tail`` s of sim time later, once the recorder has written messages up to that time (its
   ~/status ``written_until_ns``), ``/recorder/stop`` completes ``DIR/<bag>``.

By default the graph runs in the sim's lockstep (`us_sim_bridge.lockstep`): after each state sample
the sim waits for the controller's command and the clinician's hand (``lockstep.hand``), after each
image for segmentation and confidence, so a demonstration is the same on a slow or loaded machine as
on a fast one (``--real-time-factor`` caps the pace). ``--free-running`` runs every node on at its
own speed instead, as a real clinician would: the graph must then keep up with real time.

At the end it prints a table (outcome, sim and wall time, real-time factor, bag size, messages
published vs recorded) and writes it to ``DIR/recording.json``. Exit code 0 when every
demonstration ended centred, 1 when some did not (their bags are kept: training skips them with
the reason), 2 for bad input (scenario file, an existing bag), 3 when the graph failed.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .graphs import join_hint, registered
from .orchestrator import Graph, NodeDied, NodeSpec
from .robot_graph import robot_graph_specs

EXIT_ALL_CENTRED = 0
EXIT_SOME_FAILED = 1
EXIT_GRAPH_FAILED = 3
SERVICE_TIMEOUT_S = 60.0
STARTUP_TIMEOUT_S = 120.0  # torch and the U-Net load, the confidence map's kernel builds on first use
CLINICIAN = "clinician"
#: the nodes whose /sim/frame_done each image waits for in the lockstep (the recorder only listens)
LOCKSTEP_FRAME_CONSUMERS = ("segmentation", "confidence")
RECORDER_NICE = -10
_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.add_argument("--scenarios", required=True, type=Path, help="scenario file (usscan scenarios --out FILE)")
    parser.add_argument("--out", required=True, type=Path, help="folder for the bags (one per scenario)")
    parser.add_argument("--count", type=int, default=0, help="record the first N scenarios (default: all)")
    parser.add_argument("--no-images", action="store_true",
                        help="leave /us/image and /us/mask out of the bags (default: recorded, the U-Net's data)")
    parser.add_argument("--timeout", type=float, default=120.0,
                        help="wall-clock seconds one demonstration may take before it counts as failed (default 120)")
    parser.add_argument("--tail", type=float, default=0.5,
                        help="sim seconds recorded after the clinician's end (default 0.5)")
    parser.add_argument("--real-time-factor", type=float, default=1.0,
                        help="the sim's pace, a multiple of real time (default 1): its cap in the lockstep; "
                             "with --free-running the graph must keep up with it")
    parser.add_argument("--free-running", action="store_true",
                        help="no lockstep: every node runs on at its own speed, as with a real clinician "
                             "(a slow or loaded machine then changes the demonstrations)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the clinician's variation (default 0)")
    parser.add_argument("--log-dir", type=Path, default=None, help="per-node logs (default DIR/logs)")
    parser.add_argument("--name", default="record", help="name to join the graph by (default 'record')")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


@dataclass
class DemoResult:
    """One demonstration: what happened and what the bag holds."""

    index: int
    scenario: str
    bag: str
    outcome: str  # centred | failed | timeout | not_recorded
    reason: str = ""
    sim_s: float = 0.0
    wall_s: float = 0.0
    bag_bytes: int = 0
    recorded: dict[str, int] = field(default_factory=dict)
    published: dict[str, int] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    sequence_ranges: dict[str, list] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        """Sim seconds per wall second of the demonstration."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0


def bag_name(index: int, scenario: str) -> str:
    """The bag of scenario ``index``: ``demo_<index>_<name>`` (unsafe characters as '_').

    Args:
        index: the scenario's index (three digits at least).
        scenario: the scenario's name.

    Returns:
        The bag's name.
    """
    return f"demo_{index:03d}_{_SAFE.sub('_', scenario).strip('_') or 'scenario'}"


def graph_specs(scenario_file: Path, out_dir: Path, images: bool, real_time_factor: float,
                seed: int, lockstep: bool = True) -> list[NodeSpec]:
    """The demonstration graph: sim, segmentation, confidence, admittance, clinician and recorder.

    Args:
        scenario_file: the scenario file the sim loads.
        out_dir: the recorder's bag folder.
        images: record /us/image and /us/mask.
        real_time_factor: the sim's pace, a multiple of real time (with the lockstep: its cap).
        seed: the clinician's seed.
        lockstep: the sim waits for the controller, the clinician's hand and perception
            (`LOCKSTEP_FRAME_CONSUMERS`); False: every node runs on at its own speed.

    Returns:
        The node specs.
    """
    return [
        *robot_graph_specs(scenario_file, real_time_factor,
                           frame_consumers=LOCKSTEP_FRAME_CONSUMERS if lockstep else None, hand=lockstep),
        NodeSpec("us_sim_bridge", "clinician_node", params_files=["config/clinician.yaml"],
                 parameters={"seed": seed, "lockstep": lockstep}),
        NodeSpec("us_demonstrations", "recorder_node", params_files=["config/recorder.yaml"],
                 parameters={"out_dir": str(out_dir), "images": images, "recorded_by": "usscan record"}),
    ]


def _check_args(args: argparse.Namespace) -> list[Any]:
    from us_sim_bridge.scenario import load_scenarios

    if not args.scenarios.is_file():
        raise FileNotFoundError(f"no scenario file {args.scenarios} (write one with `usscan scenarios --out FILE`)")
    scenarios = load_scenarios(args.scenarios)
    if not scenarios:
        raise ValueError(f"{args.scenarios} holds no scenarios")
    if args.count < 0 or args.count > len(scenarios):
        raise ValueError(f"--count {args.count}: {args.scenarios} holds {len(scenarios)} scenarios")
    if args.timeout <= 0 or args.tail < 0 or args.real_time_factor < 0:
        raise ValueError("--timeout must be > 0, --tail and --real-time-factor >= 0")
    scenarios = scenarios[:args.count or len(scenarios)]
    existing = [bag_name(i, s.name) for i, s in enumerate(scenarios) if (args.out / bag_name(i, s.name)).exists()]
    if existing:
        raise ValueError(f"{args.out} already holds {', '.join(existing)}: choose another --out or remove them")
    return scenarios


def run(args: argparse.Namespace) -> int:
    """Run ``usscan record``: one demonstration bag per scenario, then a summary.

    Args:
        args: the parsed options.

    Returns:
        0 when every demonstration centred, 1 when some did not, 3 when the graph failed.
    """
    from us_demonstrations.transport import with_recording_transport

    from us_demonstrations.output_folder import BAG_BYTES_WITH_IMAGES, BAG_BYTES_WITHOUT_IMAGES, check_output_folder

    scenarios = _check_args(args)
    per_bag = BAG_BYTES_WITHOUT_IMAGES if args.no_images else BAG_BYTES_WITH_IMAGES
    out_dir = check_output_folder(args.out.resolve(), len(scenarios) * per_bag)  # before any node starts
    log_dir = args.log_dir or out_dir / "logs"
    specs = graph_specs(args.scenarios.resolve(), out_dir, not args.no_images, args.real_time_factor, args.seed,
                        lockstep=not args.free_running)
    print(f"starting {len(specs)} nodes: {', '.join(s.label for s in specs)} (logs in {log_dir})", file=sys.stderr)
    results: list[DemoResult] = []
    started = time.monotonic()
    try:
        env = with_recording_transport(os.environ)
        with registered(args.name) as record, Graph(specs, log_dir, env=env) as graph:
            print(join_hint(record.name), file=sys.stderr)
            from .demonstrator import Demonstrator

            with Demonstrator(graph.check, args.timeout, args.tail) as demo:
                demo.wait_ready(STARTUP_TIMEOUT_S)
                _prioritise(graph, "recorder_node")
                progress = _progress(len(scenarios), args.no_progress)
                for index, scenario in enumerate(scenarios):
                    progress.set_description(f"{scenario.name}")
                    result = demo.record(index, scenario.name, bag_name(index, scenario.name), not args.no_images,
                                         lambda state: progress.set_postfix_str(state, refresh=True))
                    result.bag_bytes = _size(out_dir / result.bag)
                    results.append(result)
                    progress.update(1)
                    progress.write(_line(result))
                progress.close()
    except NodeDied as exc:
        print(f"usscan record: {exc}", file=sys.stderr)
        _write_summary(out_dir, results, time.monotonic() - started)
        return EXIT_GRAPH_FAILED
    except RuntimeError as exc:  # GraphError: a service that never answered
        print(f"usscan record: {exc}", file=sys.stderr)
        _write_summary(out_dir, results, time.monotonic() - started)
        return EXIT_GRAPH_FAILED
    path = _write_summary(out_dir, results, time.monotonic() - started)
    print(_table(results))
    centred = sum(r.outcome == "centred" for r in results)
    print(f"{centred} of {len(results)} demonstrations centred; bags in {out_dir}, summary {path}")
    return EXIT_ALL_CENTRED if centred == len(results) else EXIT_SOME_FAILED


def _prioritise(graph: Graph, label: str) -> None:
    """Run one node's process (every thread) at ``RECORDER_NICE``: on a loaded machine a starved
    recorder falls behind its inputs and, past its queues, loses messages. Needs the right to raise
    a priority (root, CAP_SYS_NICE); without it the node runs as it is, with a note."""
    node = next(n for n in graph.nodes if n.spec.label == label)
    try:
        os.setpriority(os.PRIO_PGRP, node.process.pid, RECORDER_NICE)  # the node's session: all its threads
    except OSError as exc:
        print(f"note: {label} runs at normal priority ({exc}); on a busy machine it may lose messages",
              file=sys.stderr)


class _NoProgress:
    def set_description(self, *_: Any) -> None: ...
    def set_postfix_str(self, *_: Any, **__: Any) -> None: ...
    def update(self, *_: Any) -> None: ...
    def close(self) -> None: ...

    @staticmethod
    def write(text: str) -> None:
        print(text, file=sys.stderr)


def _progress(total: int, off: bool) -> Any:
    if off:
        return _NoProgress()
    from tqdm import tqdm

    return tqdm(total=total, unit="demo", file=sys.stderr, dynamic_ncols=True)


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.exists() else 0


def _line(r: DemoResult) -> str:
    why = f" ({r.reason})" if r.reason else ""
    total_rec, total_pub = sum(r.recorded.values()), sum(r.published.values())
    return (f"[{r.index}] {r.scenario}: {r.outcome}{why}, {r.sim_s:.1f} s sim in {r.wall_s:.1f} s "
            f"(x{r.real_time_factor:.2f}), {r.bag_bytes / 1e6:.1f} MB, {total_rec} of {total_pub} published messages "
            f"recorded" + (f", LOST {r.lost}" if r.lost else ""))


def _table(results: list[DemoResult]) -> str:
    lines = ["| # | scenario | outcome | sim (s) | wall (s) | RTF | bag (MB) | recorded / published |",
             "|--:|:--|:--|--:|--:|--:|--:|--:|"]
    for r in results:
        lines.append(f"| {r.index} | {r.scenario} | {r.outcome}{' (' + r.reason + ')' if r.reason else ''} | "
                     f"{r.sim_s:.2f} | {r.wall_s:.2f} | {r.real_time_factor:.2f} | {r.bag_bytes / 1e6:.2f} | "
                     f"{sum(r.recorded.values())} / {sum(r.published.values())} |")
    return "\n".join(lines)


def _write_summary(out_dir: Path, results: list[DemoResult], seconds: float) -> Path:
    path = out_dir / "recording.json"
    doc = {"wall_s": seconds, "demonstrations": [{**asdict(r), "real_time_factor": r.real_time_factor}
                                                 for r in results]}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path
