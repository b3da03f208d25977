"""``usscan evaluate --scenarios FILE --models MODELDIR --method {iprompt,interval,servo,both,all} --out DIR``.

Scans every placement of the scenario file with each method (``both`` = iprompt and interval,
``all`` = those and the servo) on ONE start of the scan graph (the sim is reset to each placement,
the navigator's method and model are parameters), each trial as ``usscan scan`` runs it
(`usscan.scan.session`). Writes, in DIR:

- ``results.json``: ``{"trials": [...], "table": [...], "settings": {...}}``, each trial with scenario,
  method, success, reason, peak_force_n, duration_s, final_lateral_mm, final_elevation_mm,
  path_length_mm and more (`usscan.scan.outcome.ScanOutcome`); rewritten after every trial;
- ``series/<nn>_<scenario>_<method>.json``: each trial's time series (path, force, features, alpha);
- ``report.md``: Table I (first 9, 12, 15 trials and all, with a 95 % Wilson interval), failures by
  reason, peak forces, latency, run time, every trial; ``summary.png`` and ``plots/`` (one per trial).

A progress bar shows the trials done and the running success rate of each method. Exit code 0
when every trial ran (whatever its outcome), 2 for bad input, 3 when a node died or a service
never answered, 130 on Ctrl-C (in both cases the trials so far are written, report included).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    from .scan.graph import METHOD_SETS, REAL_TIME_FACTOR

    parser.add_argument("--scenarios", required=True, type=Path, help="scenario file (usscan scenarios --out FILE)")
    parser.add_argument("--models", type=Path, default=None,
                        help="folder with iprompt.npz / interval.npz (usscan train --out MODELDIR)")
    parser.add_argument("--method", required=True, choices=tuple(METHOD_SETS),
                        help="both = iprompt + interval; all = iprompt + interval + servo")
    parser.add_argument("--out", required=True, type=Path, help="folder for results.json, the report and the plots")
    parser.add_argument("--count", type=int, default=0, help="only the first N placements (default: all)")
    parser.add_argument("--real-time-factor", type=float, default=REAL_TIME_FACTOR,
                        help=f"the cap of the sim's pace, a multiple of real time (default {REAL_TIME_FACTOR}; 0: "
                             "none; the lockstep makes the outcome independent of it)")
    parser.add_argument("--no-plots", action="store_true", help="no per-trial figures (the summary is still drawn)")
    parser.add_argument("--log-dir", type=Path, default=None, help="per-node logs (default DIR/logs)")
    parser.add_argument("--name", default="evaluate", help="name to join the graph by (default 'evaluate')")
    parser.add_argument("--no-progress", action="store_true", help="plain lines instead of a progress bar")


class _Progress:
    """tqdm, or plain lines with ``--no-progress``."""

    def __init__(self, total: int, off: bool) -> None:
        self.bar = None
        if not off:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="trial", file=sys.stderr, dynamic_ncols=True)

    def state(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=True)

    def done(self, description: str, line: str) -> None:
        if self.bar is None:
            print(line, file=sys.stderr)
            return
        self.bar.set_description(description)
        self.bar.update(1)
        self.bar.write(line)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def running_rates(trials: list[dict], methods: tuple[str, ...]) -> str:
    """The success counts so far, e.g. 'interval 3/4 iprompt 2/4'.

    Args:
        trials: the result dicts so far (``method``, ``success``).
        methods: the methods, in print order (a method without trials is left out).

    Returns:
        The text.
    """
    parts = []
    for m in methods:
        mine = [t for t in trials if t["method"] == m]
        if mine:
            parts.append(f"{m} {sum(t['success'] for t in mine)}/{len(mine)}")
    return " ".join(parts)


def write_results(out: Path, trials: list[dict], methods: tuple[str, ...], settings: dict) -> Path:
    """DIR/results.json with the trials, Table I and the settings.

    Args:
        out: the output folder.
        trials: the result dicts.
        methods: the methods of Table I.
        settings: the run's settings.

    Returns:
        The file's path.
    """
    from .scan.table import table_json, table_one

    path = out / "results.json"
    doc = {"trials": trials, "table": table_json(table_one(trials, methods)), "settings": settings}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def write_report(out: Path, trials: list[dict], series: list[dict], scenarios: list, methods: tuple[str, ...],
                 settings: dict, plots: bool, hard_limit_n: float) -> Path:
    """report.md, summary.png and (with ``plots``) one figure per trial.

    Args:
        out: the output folder.
        trials: the result dicts.
        series: each trial's time series, in the order of ``trials``.
        scenarios: the scenarios scanned (by name in the trials).
        methods: the methods of Table I.
        settings: the run's settings.
        plots: draw one figure per trial (in DIR/plots).
        hard_limit_n: the controller's force limit drawn in the summary (N).

    Returns:
        The report's path.
    """
    from .scan.report import markdown_report, plot_summary, plot_trial, trial_plot_name
    from .scan.table import table_one

    by_name = {s.name: s for s in scenarios}
    rows = table_one(trials, methods)
    names = [trial_plot_name(i, t) for i, t in enumerate(trials)]
    if plots:
        (out / "plots").mkdir(exist_ok=True)
        for trial, s, name in zip(trials, series, names):
            plot_trial(out / "plots" / name, trial, s, by_name[trial["scenario"]])
    plot_summary(out / "summary.png", trials, series, by_name, rows, hard_limit_n)
    path = out / "report.md"
    path.write_text(markdown_report(trials, rows, settings, names if plots else [""] * len(trials)))
    return path


def run(args: argparse.Namespace) -> int:
    """Run ``usscan evaluate``: every placement with every method on one graph; write the results and
    the report (also on Ctrl-C or a failed graph, with the trials done so far).

    Args:
        args: the parsed options.

    Returns:
        0, 3 when the graph failed, 130 on Ctrl-C.

    Raises:
        ValueError: a bad ``--count`` or ``--real-time-factor``.
        FileNotFoundError: a missing scenario or model file.
    """
    from .graph_client import GraphError
    from .orchestrator import NodeDied
    from .scan.graph import METHOD_SETS, model_path, scan_graph
    from .scan.report import trial_plot_name
    from .scan.table import table_markdown, table_one
    from .scan_cmd import outcome_line, scenario_list

    scenarios = scenario_list(args.scenarios)
    if args.count < 0 or args.count > len(scenarios):
        raise ValueError(f"--count {args.count}: {args.scenarios} holds {len(scenarios)} scenarios")
    if not args.real_time_factor >= 0:
        raise ValueError("--real-time-factor must be >= 0 (0: no cap)")
    scenarios = scenarios[:args.count or len(scenarios)]
    methods = METHOD_SETS[args.method]
    models = {m: model_path(args.models, m) for m in methods}
    out = args.out.resolve()
    (out / "series").mkdir(parents=True, exist_ok=True)
    settings: dict[str, Any] = {"scenarios": str(args.scenarios), "placements": len(scenarios),
                                "models": str(args.models), "methods": list(methods), "model_files": models,
                                "real_time_factor": args.real_time_factor, "wall_s": 0.0}
    trials: list[dict] = []
    series: list[dict] = []
    hard_limit = 20.0
    started = time.monotonic()
    plan = [(i, s, m) for i, s in enumerate(scenarios) for m in methods]
    code = 0
    try:
        with scan_graph(args.scenarios, args.log_dir or out / "logs", args.name, args.real_time_factor,
                        ) as session:
            hard_limit = session.hard_limit_n
            progress = _Progress(len(plan), args.no_progress)
            for index, scenario, method in plan:
                outcome = session.scan(index, scenario.name, method, models[method],
                                       lambda state, s=scenario.name, m=method: progress.state(f"{s} {m}: {state}"))
                trials.append(outcome.summary())
                series.append(outcome.series)
                (out / "series" / trial_plot_name(len(trials) - 1, trials[-1]).replace(".png", ".json")).write_text(
                    json.dumps(outcome.series) + "\n")
                settings["wall_s"] = time.monotonic() - started
                write_results(out, trials, methods, settings)
                progress.done(running_rates(trials, methods), outcome_line(outcome))
            progress.close()
    except (NodeDied, GraphError) as exc:
        print(f"usscan evaluate: {exc}", file=sys.stderr)
        code = 3
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP (`cli.Terminated`)
        print("usscan evaluate: interrupted; writing the trials so far", file=sys.stderr)
        code = 128 + getattr(exc, "signum", 2)
    settings["wall_s"] = time.monotonic() - started
    results = write_results(out, trials, methods, settings)
    report = write_report(out, trials, series, scenarios, methods, settings, not args.no_plots, hard_limit)
    print(table_markdown(table_one(trials, methods)))
    print(f"{len(trials)} trials in {settings['wall_s'] / 60:.1f} min; results {results}, report {report}")
    return code
