"""``usscan scan --scenario FILE [--index I] --models MODELDIR --method {iprompt,interval,servo}``: one autonomous scan.

Starts the scan graph (sim, segmentation, confidence, admittance, navigator; each its own process)
in a private network namespace (it prints how to join it), resets the sim to placement I of the
scenario file, waits until the probe holds the set force, starts the scan (``/scan/start``) and
waits for the navigator's centred / failed, or 60 s of sim time. The outcome is judged from the
simulator's ground truth (`usscan.scan.outcome`). It prints the outcome, the time, the path length
and the peak force; ``--out FILE`` also writes the trial as JSON (with its time series).

Exit code 0 on success, 1 when the scan failed, 2 for bad input before anything starts (scenario
file, index, missing model file), 3 when a node died or a service never answered.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_SUCCESS, EXIT_FAILED, EXIT_GRAPH_FAILED = 0, 1, 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    from .scan.graph import METHODS, REAL_TIME_FACTOR

    parser.add_argument("--scenario", required=True, type=Path, help="scenario file (usscan scenarios --out FILE)")
    parser.add_argument("--index", type=int, default=0, help="the placement in the file (default 0)")
    parser.add_argument("--models", type=Path, default=None,
                        help="folder with iprompt.npz / interval.npz (usscan train --out MODELDIR)")
    parser.add_argument("--method", required=True, choices=METHODS, help="navigation method")
    parser.add_argument("--real-time-factor", type=float, default=REAL_TIME_FACTOR,
                        help=f"the cap of the sim's pace, a multiple of real time (default {REAL_TIME_FACTOR}; 0: "
                             "none). The graph runs in the sim's lockstep: the outcome does not depend on it")
    parser.add_argument("--out", type=Path, default=None, help="write the trial (JSON, with its time series)")
    parser.add_argument("--log-dir", type=Path, default=None, help="per-node logs (default .cache/scan/logs)")
    parser.add_argument("--name", default="scan", help="name to join the graph by (default 'scan')")


def scenario_list(path: Path) -> list:
    """The scenarios of a file.

    Raises:
        FileNotFoundError: no such file. ValueError: an invalid or empty file.
    """
    from us_sim_bridge.scenario import load_scenarios

    if not path.is_file():
        raise FileNotFoundError(f"no scenario file {path} (write one with `usscan scenarios --out FILE`)")
    scenarios = load_scenarios(path)
    if not scenarios:
        raise ValueError(f"{path} holds no scenarios")
    return scenarios


def outcome_line(outcome) -> str:
    """One human-readable line of a trial."""
    what = "SUCCESS" if outcome.success else f"FAILED ({outcome.reason})"
    return (f"{outcome.scenario} [{outcome.method}]: {what}; navigator {outcome.navigator_state}, "
            f"{outcome.duration_s:.1f} s sim ({outcome.wall_s:.1f} s wall), path {outcome.path_length_mm:.1f} mm, "
            f"peak force {outcome.peak_force_n:.1f} N{' (LIMIT REACHED)' if outcome.force_limit_hit else ''}, "
            f"final force {outcome.final_force_n:.2f} N, seroma at lateral {outcome.final_lateral_mm:+.1f} mm, "
            f"elevation {outcome.final_elevation_mm:+.1f} mm{'' if outcome.visible else ' (not visible)'}, "
            f"latency p50 {outcome.latency_p50_ms:.0f} ms p95 {outcome.latency_p95_ms:.0f} ms")


def run(args: argparse.Namespace) -> int:
    """Run ``usscan scan``: one autonomous scan of placement ``--index`` with ``--method``.

    Args:
        args: the parsed options.

    Returns:
        0 on success, 1 when the scan failed, 3 when the graph failed.

    Raises:
        ValueError: a bad ``--index`` or ``--real-time-factor``.
        FileNotFoundError: a missing scenario or model file.
    """
    from .graph_client import GraphError
    from .orchestrator import NodeDied
    from .scan.graph import model_path, scan_graph

    scenarios = scenario_list(args.scenario)
    if not 0 <= args.index < len(scenarios):
        raise ValueError(f"--index {args.index}: {args.scenario} holds {len(scenarios)} scenarios")
    if not args.real_time_factor >= 0:
        raise ValueError("--real-time-factor must be >= 0 (0: no cap)")
    model = model_path(args.models, args.method)
    log_dir = args.log_dir or Path(".cache/scan/logs")
    scenario = scenarios[args.index]
    try:
        with scan_graph(args.scenario, log_dir, args.name, args.real_time_factor) as session:
            outcome = session.scan(args.index, scenario.name, args.method, model)
    except (NodeDied, GraphError) as exc:
        print(f"usscan scan: {exc}", file=sys.stderr)
        return EXIT_GRAPH_FAILED
    print(outcome_line(outcome))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({**outcome.summary(), "series": outcome.series}) + "\n")
    return EXIT_SUCCESS if outcome.success else EXIT_FAILED
