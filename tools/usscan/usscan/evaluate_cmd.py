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

With ``--faults NAME[:VALUE][+NAME...][,...]`` every placement and method is scanned once per fault
set while the fault is injected (`usscan.scan.faults`, `usscan.scan.fault_trials`; the graph then
runs free, at 1 x real time by default); DIR/results.json then holds the fault trials and the fault
table (fault, trials, successes, rules held, peak force, worst stop time, outcomes), DIR/faults.md
the table and every trial, and the table is printed.

``--jobs N`` runs N scan graphs side by side, each on a ROS domain of its own, each taking the next
trial of the plan when it is free (`usscan.scan.jobs`; the default, 0, is one per CPU): each graph
is in the sim's lockstep and a trial does not depend on what ran before it on its graph, so the
trials are the same as with one graph, in the same order, and only the wall time changes.

A progress bar shows the trials done and the running success rate of each method. Exit code 0
when every trial ran (whatever its outcome), 2 for bad input, 3 when a node died or a service
never answered, 130 on Ctrl-C (in both cases the trials so far are written, report included).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from contextlib import closing, contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    from .scan.faults import FAULT_REAL_TIME_FACTOR, KINDS
    from .scan.graph import METHOD_SETS, REAL_TIME_FACTOR

    parser.add_argument("--scenarios", required=True, type=Path, help="scenario file (usscan scenarios --out FILE)")
    parser.add_argument("--models", type=Path, default=None,
                        help="folder with iprompt.npz / interval.npz (usscan train --out MODELDIR)")
    parser.add_argument("--method", required=True, choices=tuple(METHOD_SETS),
                        help="both = iprompt + interval; all = iprompt + interval + servo")
    parser.add_argument("--out", required=True, type=Path, help="folder for results.json, the report and the plots")
    parser.add_argument("--count", type=int, default=0, help="only the first N placements (default: all)")
    parser.add_argument("--real-time-factor", type=float, default=None,
                        help=f"the cap of the sim's pace, a multiple of real time (default {REAL_TIME_FACTOR}; 0: "
                             "none; the lockstep makes the outcome independent of it); with --faults the sim's "
                             f"pace (default {FAULT_REAL_TIME_FACTOR:g})")
    parser.add_argument("--faults", default="", metavar="FAULT[+FAULT...][,...]",
                        help="scan under each fault set (comma-separated; + injects together), e.g. "
                             "'kill-navigator,drop:0.5+ft-noise:1'; faults: " + ", ".join(KINDS))
    parser.add_argument("--no-plots", action="store_true", help="no per-trial figures (the summary is still drawn)")
    parser.add_argument("--log-dir", type=Path, default=None, help="per-node logs (default DIR/logs)")
    parser.add_argument("--name", default="evaluate", help="name to join the graph by (default 'evaluate')")
    parser.add_argument("--no-progress", action="store_true", help="plain lines instead of a progress bar")
    parser.add_argument("--jobs", type=int, default=0, metavar="N",
                        help="scan graphs run side by side, each taking the next trial when it is free (default 0: "
                             "one per CPU, at most 8; every trial stays the same; --faults runs one)")
    # a job of `--jobs`: these plan indices only ('-': one per line on stdin), its trials to this file
    # (`usscan.scan.jobs`)
    parser.add_argument("--job-trials", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--job-file", type=Path, default=None, help=argparse.SUPPRESS)


@contextmanager
def _exit_code(interrupted: str = "") -> Iterator[list[int]]:
    """Yields [the exit code]: 0, or set to 3 when a node died or a service never answered and to 128 + N
    on signal N (Ctrl-C, or SIGTERM / SIGHUP: `cli.Terminated`); either is printed and not raised, so the
    trials so far are written after the block."""
    from .graph_client import GraphError
    from .orchestrator import NodeDied

    code = [0]
    try:
        yield code
    except (NodeDied, GraphError) as exc:
        print(f"usscan evaluate: {exc}", file=sys.stderr)
        code[0] = 3
    except KeyboardInterrupt as exc:
        print(f"usscan evaluate: interrupted{interrupted}", file=sys.stderr)
        code[0] = 128 + getattr(exc, "signum", 2)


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
    from .scan.report import markdown_report, plot_summary, plot_trials, trial_plot_name
    from .scan.table import table_one

    by_name = {s.name: s for s in scenarios}
    rows = table_one(trials, methods)
    names = [trial_plot_name(i, t) for i, t in enumerate(trials)]
    if plots:
        (out / "plots").mkdir(exist_ok=True)
        plot_trials([(out / "plots" / name, trial, s, by_name[trial["scenario"]])
                     for trial, s, name in zip(trials, series, names)])
    plot_summary(out / "summary.png", trials, series, by_name, rows, hard_limit_n)
    path = out / "report.md"
    path.write_text(markdown_report(trials, rows, settings, names if plots else [""] * len(trials)))
    return path


def run(args: argparse.Namespace) -> int:
    """Run ``usscan evaluate``: every placement with every method, on one graph or on ``--jobs``; write
    the results and the report (also on Ctrl-C or a failed graph, with the trials done so far).

    Args:
        args: the parsed options.

    Returns:
        0, 3 when a graph failed, 128 + the signal when interrupted.

    Raises:
        ValueError: a bad ``--count``, ``--real-time-factor`` or ``--jobs``.
        FileNotFoundError: a missing scenario or model file.
    """
    from .scan.graph import METHOD_SETS, REAL_TIME_FACTOR, model_path
    from .scan.jobs import job_count
    from .scan.table import table_markdown, table_one
    from .scan_cmd import scenario_list

    from .scan.faults import FAULT_REAL_TIME_FACTOR, parse_faults

    scenarios = scenario_list(args.scenarios)
    if args.count < 0 or args.count > len(scenarios):
        raise ValueError(f"--count {args.count}: {args.scenarios} holds {len(scenarios)} scenarios")
    fault_sets = parse_faults(args.faults) if args.faults else []
    if args.real_time_factor is None:
        args.real_time_factor = FAULT_REAL_TIME_FACTOR if fault_sets else REAL_TIME_FACTOR
    if not args.real_time_factor >= 0:
        raise ValueError("--real-time-factor must be >= 0 (0: no cap)")
    if fault_sets and args.jobs > 1:
        raise ValueError("--faults runs on one graph (free-running, at the pace of a robot): drop --jobs")
    scenarios = scenarios[:args.count or len(scenarios)]
    methods = METHOD_SETS[args.method]
    models = {m: model_path(args.models, m) for m in methods}
    out = args.out.resolve()
    (out / "series").mkdir(parents=True, exist_ok=True)
    if fault_sets:
        return run_faults(args, fault_sets, scenarios, methods, models, out)
    plan = [(i, s, m) for i, s in enumerate(scenarios) for m in methods]
    if args.job_trials is not None:
        return _run_job(args, plan, models, out)
    jobs = job_count(args.jobs, len(plan))
    settings: dict[str, Any] = {"scenarios": str(args.scenarios), "placements": len(scenarios),
                                "models": str(args.models), "methods": list(methods), "model_files": models,
                                "real_time_factor": args.real_time_factor, "jobs": jobs, "wall_s": 0.0}
    done: dict[int, tuple[dict, dict]] = {}  # plan index -> (trial, series)
    hard_limit = [20.0]
    started = time.monotonic()
    progress = _Progress(len(plan), args.no_progress)

    def add(k: int, trial: dict, series: dict, limit_n: float) -> None:
        done[k], hard_limit[0] = (trial, series), limit_n
        settings["wall_s"] = time.monotonic() - started
        write_results(out, [done[i][0] for i in sorted(done)], methods, settings)
        progress.done(running_rates([t for t, _ in done.values()], methods), _trial_line(trial))

    with _exit_code("; writing the trials so far") as code:
        if jobs > 1:
            code[0] = _run_jobs(args, jobs, len(plan), out, add)
        else:
            with closing(_scans(args, args.name, args.log_dir or out / "logs", range(len(plan)), plan, models,
                                progress.state)) as scans:  # closed at once on an exception: the graph stops
                for k, outcome, limit_n in scans:
                    trial = outcome.summary()
                    add(k, trial, outcome.series, limit_n)
                    _write_series(out, k, trial, outcome.series)
    progress.close()
    trials, series = [done[i][0] for i in sorted(done)], [done[i][1] for i in sorted(done)]
    settings["wall_s"] = time.monotonic() - started
    results = write_results(out, trials, methods, settings)
    report = write_report(out, trials, series, scenarios, methods, settings, not args.no_plots, hard_limit[0])
    print(table_markdown(table_one(trials, methods)))
    print(f"{len(trials)} trials in {settings['wall_s'] / 60:.1f} min; results {results}, report {report}")
    return code[0]


def _trial_line(trial: dict) -> str:
    from .scan_cmd import outcome_line

    return outcome_line(SimpleNamespace(**trial))


def _write_series(out: Path, k: int, trial: dict, series: dict) -> str:
    """DIR/series/<nnn>_<scenario>_<method>.json of plan trial ``k``; returns the file name."""
    from .scan.report import trial_plot_name

    name = trial_plot_name(k, trial).replace(".png", ".json")
    (out / "series" / name).write_text(json.dumps(series) + "\n")
    return name


def _scans(args: argparse.Namespace, name: str, log_dir: Path, indices, plan: list, models: dict[str, str],
           state):
    """Start the scan graph as ``name`` and scan the plan trials ``indices`` on it, in order; yields
    (plan index, `ScanOutcome`, the controller's force limit in N) per trial."""
    from .scan.graph import scan_graph

    with scan_graph(args.scenarios, log_dir, name, args.real_time_factor) as session:
        for k in indices:
            index, scenario, method = plan[k]
            outcome = session.scan(index, scenario.name, method, models[method],
                                   lambda text, s=scenario.name, m=method: state(f"{s} {m}: {text}"), hold_after=True)
            yield k, outcome, session.hard_limit_n


def _run_jobs(args: argparse.Namespace, jobs: int, trials: int, out: Path, add) -> int:
    """The parent of ``--jobs``: start the jobs, ``add`` each trial as a job writes it; returns 3 when a
    job's graph failed, else 0 (a Ctrl-C reaches the jobs and is raised again once they stopped)."""
    import os

    from .scan.jobs import Job, job_domains, run_jobs

    log_dir = (args.log_dir or out / "logs").resolve()
    (out / "jobs").mkdir(exist_ok=True)
    log_dir.mkdir(parents=True, exist_ok=True)
    base = int(os.environ.get("ROS_DOMAIN_ID") or 0)
    domains = job_domains(jobs, base)
    specs = []
    for k, domain in enumerate(domains):
        job_file = out / "jobs" / f"job{k}.json"
        command = [sys.executable, "-m", "usscan", "evaluate", "--scenarios", str(args.scenarios.resolve()),
                   "--method", args.method, "--out", str(out), "--count", str(args.count),
                   "--real-time-factor", repr(args.real_time_factor), "--no-plots", "--no-progress",
                   "--log-dir", str(log_dir / f"job{k}"), "--name", f"{args.name}-{k}", "--jobs", "1",
                   "--job-trials", "-", "--job-file", str(job_file)]
        if args.models is not None:
            command += ["--models", str(args.models.resolve())]
        specs.append(Job(command, {**os.environ, "ROS_DOMAIN_ID": str(domain)}, job_file, log_dir / f"job{k}.log"))
    print(f"{jobs} scan graphs side by side (ROS domains {', '.join(map(str, domains))}; "
          f"logs in {log_dir}/job<k>.log)", file=sys.stderr)

    def entry(e: dict, settings: dict) -> None:
        series = json.loads((out / "series" / e["series_file"]).read_text())
        add(int(e["plan_index"]), e["trial"], series, float(settings.get("hard_limit_n", 20.0)))

    codes = run_jobs(specs, trials, entry)
    failed = [k for k, c in enumerate(codes) if c != 0]
    for k in failed:
        print(f"usscan evaluate: job {k} exited {codes[k]} after {specs[k].done} trials (its log: {specs[k].log_file})",
              file=sys.stderr)
    return 3 if failed else 0


def _run_job(args: argparse.Namespace, plan: list, models: dict[str, str], out: Path) -> int:
    """One job of ``--jobs``: the plan trials ``--job-trials`` (comma-separated plan indices, or '-': one per
    line on stdin, as the parent hands them out, until EOF) on one graph, each written to ``--job-file``
    (and its series to DIR/series) as it ends. Returns 0, 3 when the graph failed, 128 + N on signal N."""
    from .scan.jobs import write_job_file

    if args.job_file is None:
        raise ValueError("--job-trials needs --job-file")

    def plan_index(text: str) -> int:
        try:
            k = int(text)
        except ValueError:
            raise ValueError(f"--job-trials: {text.strip()!r} is not a plan index") from None
        if not 0 <= k < len(plan):
            raise ValueError(f"--job-trials: {k} is not a trial of the plan's {len(plan)}")
        return k

    indices = ((plan_index(line) for line in sys.stdin if line.strip()) if args.job_trials == "-"
               else [plan_index(v) for v in args.job_trials.split(",") if v.strip()])
    entries: list[dict] = []
    settings = {"hard_limit_n": 20.0}
    with _exit_code() as code, closing(_scans(args, args.name, args.log_dir or out / "logs", indices, plan,
                                              models, lambda text: None)) as scans:
        for k, outcome, limit_n in scans:
            trial = outcome.summary()
            entries.append({"plan_index": k, "trial": trial, "series_file": _write_series(out, k, trial, outcome.series)})
            settings["hard_limit_n"] = limit_n
            write_job_file(args.job_file, entries, settings)
            print(_trial_line(entries[-1]["trial"]), file=sys.stderr, flush=True)
    write_job_file(args.job_file, entries, settings)
    return code[0]


def run_faults(args: argparse.Namespace, fault_sets: list, scenarios: list, methods: tuple[str, ...],
               models: dict[str, str], out: Path) -> int:
    """``usscan evaluate --faults``: every fault set x placement x method on one start of the fault graph;
    writes DIR/results.json (trials, fault table, settings) and DIR/faults.md, prints the table.

    Returns:
        0, 3 when the graph failed, 128 + the signal when interrupted.
    """
    from .scan.fault_trials import FAULT_GRAPH_ENV, fault_graph_specs, fault_trial
    from .scan.faults import fault_table, fault_table_markdown, set_label
    from .scan.graph import scan_graph
    from .scan_cmd import outcome_line

    settings: dict[str, Any] = {"scenarios": str(args.scenarios), "placements": len(scenarios),
                                "models": str(args.models), "methods": list(methods), "model_files": models,
                                "faults": [set_label(f) for f in fault_sets], "lockstep": False,
                                "real_time_factor": args.real_time_factor, "wall_s": 0.0}
    trials: list[dict] = []
    hard_limit = 20.0
    started = time.monotonic()
    plan = [(f, i, s, m) for f in fault_sets for i, s in enumerate(scenarios) for m in methods]

    def write() -> Path:
        settings["wall_s"] = time.monotonic() - started
        path = out / "results.json"
        path.write_text(json.dumps({"trials": trials, "fault_table": fault_table(trials), "settings": settings},
                                   indent=1) + "\n")
        return path

    with _exit_code("; writing the trials so far") as code:
        specs = fault_graph_specs(args.scenarios.resolve(), args.real_time_factor)
        with scan_graph(args.scenarios, args.log_dir or out / "logs", args.name, args.real_time_factor,
                        lockstep=False, specs=specs, env=FAULT_GRAPH_ENV) as session:
            hard_limit = session.hard_limit_n
            progress = _Progress(len(plan), args.no_progress)
            for faults, index, scenario, method in plan:
                label = set_label(faults)
                trial, series = fault_trial(session, faults, index, scenario.name, method, models[method],
                                            lambda state, f=label, s=scenario.name: progress.state(f"{f} {s}: {state}"))
                trials.append(trial)
                (out / "series" / f"{len(trials) - 1:03d}_{label.replace(':', '_')}_{scenario.name}_{method}.json"
                 ).write_text(json.dumps(series) + "\n")
                write()
                held = "rules held" if trial["checks_ok"] else "BROKE " + ", ".join(trial["broken_rules"])
                stop = f", at rest {trial['stop_s']:.2f} s after the onset" if math.isfinite(trial["stop_s"]) else ""
                progress.done(f"{sum(t['checks_ok'] for t in trials)}/{len(trials)} held",
                              f"[{label}] {held}{stop}; {outcome_line(SimpleNamespace(**trial))}")
            progress.close()
    results = write()
    table = fault_table_markdown(fault_table(trials), hard_limit)
    lines = ["# Scans under faults", "", table, "", "| # | fault | scenario | method | rules | outcome | reason | "
             "peak force (N) | stop (s) |", "|--:|:--|:--|:--|:--|:--|:--|--:|--:|"]
    for i, t in enumerate(trials):
        lines.append(f"| {i} | {t['fault']} | {t['scenario']} | {t['method']} | "
                     f"{'held' if t['checks_ok'] else 'broke ' + ', '.join(t['broken_rules'])} | "
                     f"{'centred' if t['success'] else t['navigator_state']} | {t['reason']} | "
                     f"{t['peak_force_n']:.1f} | {t['stop_s']:.2f} |")
    (out / "faults.md").write_text("\n".join(lines) + "\n")
    print(table)
    print(f"{len(trials)} fault trials in {settings['wall_s'] / 60:.1f} min; results {results}, table {out / 'faults.md'}")
    return code[0]
