"""``usscan soak --scenarios FILE [--models DIR] [--method servo|iprompt|interval|mixed] --sim-minutes M --out DIR``.

The endurance run (issue 13): ONE start of the scan graph, then back-to-back trials (each as
``usscan scan`` runs it, `usscan.scan.session`) cycling through the placements of the scenario file
(and, with ``mixed``, through the methods the models allow: the servo, plus the iProMP and the
interval iProMP when ``--models`` holds their files) until M minutes of sim time have been
scanned (each trial counts the sim time of its placement: the settling, the scan and the moments
until the session had its outcome; `usscan.scan.soak.SoakClock`). A background thread samples the RSS of
every node and of this process every ``--sample-s`` wall seconds; each trial's image-to-target
latency and the navigator's compute time per image are kept. The bound and the verdict are
`usscan.scan.soak`'s. Writes, in DIR:

- ``soak.json``: ``{"settings", "samples", "trials", "growth", "verdict", "latency"}``; rewritten
  after every trial;
- ``soak.png``: RSS per process, and each trial's latency and compute (p50, p95), against sim time;
- ``report.md``: the verdict, the growth table per process, the latency summary, every trial.

Exit code 0 when the run ended with the verdict ``pass`` or ``inconclusive``, 1 for ``fail``, 2 for
bad input, 3 when a node died or a service never answered, 128 + N on signal N (Ctrl-C: 130); the
files are written in every case but bad input.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

SOAK_METHODS = ("servo", "iprompt", "interval", "mixed")
SELF_LABEL = "usscan"  # this process, in the samples


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    from .scan.graph import REAL_TIME_FACTOR

    parser.add_argument("--scenarios", required=True, type=Path, help="scenario file (usscan scenarios --out FILE)")
    parser.add_argument("--models", type=Path, default=None,
                        help="folder with iprompt.npz / interval.npz (usscan train --out MODELDIR)")
    parser.add_argument("--method", choices=SOAK_METHODS, default="servo",
                        help="the method of every trial, or mixed: the servo and every method --models has a "
                             "file for, in turn (default servo)")
    parser.add_argument("--sim-minutes", type=float, default=30.0,
                        help="sim time to scan, in minutes (default 30)")
    parser.add_argument("--out", required=True, type=Path, help="folder for soak.json, soak.png and report.md")
    parser.add_argument("--sample-s", type=float, default=5.0, help="wall seconds between RSS samples (default 5)")
    parser.add_argument("--real-time-factor", type=float, default=REAL_TIME_FACTOR,
                        help=f"the cap of the sim's pace (default {REAL_TIME_FACTOR}; 0: none)")
    parser.add_argument("--log-dir", type=Path, default=None, help="per-node logs (default DIR/logs)")
    parser.add_argument("--name", default="soak", help="name to join the graph by (default 'soak')")
    parser.add_argument("--no-progress", action="store_true", help="plain lines instead of a progress bar")


def soak_methods(method: str, models: Path | None) -> dict[str, str]:
    """The methods of the run and their model files ('' for the servo).

    Args:
        method: ``servo``, ``iprompt``, ``interval`` or ``mixed``.
        models: the models folder (None: none).

    Returns:
        method -> model file, in the order the trials cycle through them.

    Raises:
        FileNotFoundError: a learned method without its file.
        ValueError: a model file that does not hold the method's model.
    """
    from .scan.graph import MODEL_FILES, model_path

    if method != "mixed":
        return {method: model_path(models, method)}
    chosen = {"servo": ""}
    for learned in ("iprompt", "interval"):
        if models is not None and (models / MODEL_FILES[learned]).is_file():
            chosen[learned] = model_path(models, learned)
    return chosen


class _Progress:
    """tqdm over the sim minutes scanned, or plain lines with ``--no-progress``."""

    def __init__(self, total_min: float, off: bool) -> None:
        self.bar = None
        if not off:
            from tqdm import tqdm

            self.bar = tqdm(total=round(total_min, 3), unit="sim min", file=sys.stderr, dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim min [{elapsed}<{remaining}{postfix}]")

    def state(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=True)

    def done(self, minutes: float, description: str, line: str) -> None:
        if self.bar is None:
            print(f"{line} [{description}]", file=sys.stderr, flush=True)
            return
        self.bar.set_description(description)
        self.bar.update(round(min(minutes, self.bar.total - self.bar.n), 3))
        self.bar.write(line)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def trial_summary(number: int, outcome, latencies_s: np.ndarray, compute_s: np.ndarray, sim_s: float,
                  sim_end_s: float, wall_end_s: float) -> dict[str, Any]:
    """One trial of the soak (JSON-ready).

    Args:
        number: the trial's number.
        outcome: its `usscan.scan.outcome.ScanOutcome`.
        latencies_s: the navigator's image-to-target latencies (s).
        compute_s: the navigator's compute per image (s).
        sim_s: the trial's sim time (its placement's since the reset, s).
        sim_end_s: the soak's sim time at its end (s).
        wall_end_s: wall s since the soak began, at its end.
    """
    from .scan.soak import quantiles_ms

    lat50, lat95 = quantiles_ms(latencies_s)
    com50, com95 = quantiles_ms(compute_s)
    return {"trial": number, "scenario": outcome.scenario, "scenario_index": outcome.scenario_index,
            "method": outcome.method, "success": outcome.success, "reason": outcome.reason,
            "duration_s": outcome.duration_s, "sim_s": sim_s, "sim_end_s": sim_end_s, "wall_end_s": wall_end_s,
            "wall_s": outcome.wall_s, "wall_per_sim": outcome.wall_s / sim_s if sim_s > 0 else math.nan,
            "peak_force_n": outcome.peak_force_n, "images": int(latencies_s.size),
            "latency_p50_ms": lat50, "latency_p95_ms": lat95, "compute_p50_ms": com50, "compute_p95_ms": com95}


def latency_summary(trials: list[dict], latencies: list[np.ndarray], computes: list[np.ndarray],
                    warmup: float) -> dict[str, Any]:
    """Latency and compute over the run: pooled p50 / p95 (all trials, and per method) and per method
    the median of the trials' p50 / p95 in the first and last 5 sim minutes after the warm-up."""
    from .scan.soak import quantiles_ms, trend

    def pooled(chosen: list[int]) -> dict[str, float]:
        lat = np.concatenate([latencies[i] for i in chosen]) if chosen else np.zeros(0)
        com = np.concatenate([computes[i] for i in chosen]) if chosen else np.zeros(0)
        (l50, l95), (c50, c95) = quantiles_ms(lat), quantiles_ms(com)
        return {"trials": len(chosen), "successes": sum(trials[i]["success"] for i in chosen), "images": int(lat.size),
                "latency_p50_ms": l50, "latency_p95_ms": l95, "compute_p50_ms": c50, "compute_p95_ms": c95}

    methods = list(dict.fromkeys(t["method"] for t in trials))
    summary: dict[str, Any] = {"all": pooled(list(range(len(trials)))), "methods": {}}
    trends = {key: trend(trials, key, warmup) for key in ("latency_p95_ms", "compute_p50_ms", "compute_p95_ms",
                                                          "wall_per_sim")}
    for m in methods:
        summary["methods"][m] = {**pooled([i for i, t in enumerate(trials) if t["method"] == m]),
                                 **{f"{key}_first_last": list(trends[key][m]) for key in trends}}
    return summary


def build_doc(settings: dict, samples: list, trials: list[dict], latencies: list[np.ndarray],
              computes: list[np.ndarray]) -> dict[str, Any]:
    """soak.json's content: settings, samples, trials, growth table, verdict, latency summary."""
    from .scan.soak import growth_json, growth_table, samples_json, verdict, warmup_s

    warmup = warmup_s(settings["sim_s"])
    table = growth_table(samples, warmup)
    v = verdict(table)
    settings = {**settings, "warmup_s": warmup}
    return {"settings": settings, "verdict": {"status": v.status, "reasons": v.reasons},
            "growth": growth_json(table), "latency": latency_summary(trials, latencies, computes, warmup),
            "trials": trials, "samples": samples_json(samples)}


def _f(value: float | None, digits: int = 1) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def markdown_report(doc: dict, table) -> str:
    """report.md: the verdict, the bound, the growth table, latency, every trial."""
    from .scan.soak import BOUND_MIB, MIN_SPAN_S, WINDOW_S, growth_markdown

    s, v, lat, trials = doc["settings"], doc["verdict"], doc["latency"], doc["trials"]
    lines = ["# Soak run", "",
             f"Scenarios `{s['scenarios']}` ({s['placements']} placements), models `{s['models']}`, methods "
             f"{', '.join(s['methods'])} in turn; one graph start; {len(trials)} trials, "
             f"{sum(t['success'] for t in trials)} successes; {s['sim_s'] / 60:.1f} of {s['sim_minutes']:g} sim "
             f"minutes scanned in {s['wall_s'] / 60:.1f} min of wall time after a {s['startup_s']:.0f} s start-up "
             f"({s['stopped']}); RSS sampled every "
             f"{s['sample_s']:g} wall s ({len(doc['samples'])} samples).", "",
             f"## Verdict: {v['status']}", "", *[f"- {r}" for r in v["reasons"]], "",
             f"Bound (`usscan.scan.soak`): after a warm-up of {s['warmup_s'] / 60:.1f} sim min, no process grows by "
             f"more than {BOUND_MIB:g} MiB: neither the mean of its last {WINDOW_S / 60:g} sim min of samples minus "
             f"the mean of its first {WINDOW_S / 60:g} min after the warm-up, nor the least-squares slope times the "
             f"span; a verdict needs {MIN_SPAN_S / 60:g} sim min after the warm-up.", "",
             "## RSS per process", "", growth_markdown(table), "", "![soak](soak.png)", "",
             "## Latency (navigator: image-to-target on the sim clock; compute per image on the wall clock)", "",
             "| method | trials | successes | images | latency p50 / p95 (ms) | compute p50 / p95 (ms) | "
             "median trial latency p95, first / last 5 min (ms) | median trial compute p50, first / last 5 min "
             "(ms) | median wall s / sim s, first / last 5 min |", "|:--|--:|--:|--:|--:|--:|--:|--:|--:|"]
    rows = [("all", lat["all"])] + list(lat["methods"].items())
    for name, r in rows:
        first_last = [r.get(k, [None, None]) for k in ("latency_p95_ms_first_last", "compute_p50_ms_first_last",
                                                        "wall_per_sim_first_last")]
        trend_cells = [f"{_f(a, 2 if i == 2 else 1)} / {_f(b, 2 if i == 2 else 1)}" if name != "all" else ""
                       for i, (a, b) in enumerate(first_last)]
        lines.append(f"| {name} | {r['trials']} | {r['successes']} | {r['images']} | {_f(r['latency_p50_ms'])} / "
                     f"{_f(r['latency_p95_ms'])} | {_f(r['compute_p50_ms'], 2)} / {_f(r['compute_p95_ms'], 2)} | "
                     f"{trend_cells[0]} | {trend_cells[1]} | {trend_cells[2]} |")
    lines += ["", "## Trials", "",
              "| # | scenario | method | outcome | reason | duration (s) | sim end (min) | wall end (min) | latency "
              "p50 / p95 (ms) | compute p50 / p95 (ms) | wall s / sim s | peak force (N) |",
              "|--:|:--|:--|:--|:--|--:|--:|--:|--:|--:|--:|--:|"]
    for t in trials:
        lines.append(f"| {t['trial']} | {t['scenario']} | {t['method']} | {'success' if t['success'] else 'failed'} | "
                     f"{t['reason']} | {t['duration_s']:.1f} | {t['sim_end_s'] / 60:.2f} | {t['wall_end_s'] / 60:.1f} | "
                     f"{_f(t['latency_p50_ms'])} / {_f(t['latency_p95_ms'])} | {_f(t['compute_p50_ms'], 2)} / "
                     f"{_f(t['compute_p95_ms'], 2)} | {_f(t['wall_per_sim'], 2)} | {_f(t['peak_force_n'])} |")
    return "\n".join(lines) + "\n"


def write_all(out: Path, doc: dict, samples: list, final: bool) -> None:
    """soak.json (always), and with ``final`` soak.png and report.md."""
    from .scan.soak import dumps, growth_table, plot_soak

    (out / "soak.json").write_text(dumps(doc))
    if final:
        warmup = doc["settings"]["warmup_s"]
        plot_soak(out / "soak.png", samples, doc["trials"], warmup)
        (out / "report.md").write_text(markdown_report(doc, growth_table(samples, warmup)))


class _Soak:
    """The run's state: settings, trials with their latencies, the sampler; writes the files."""

    def __init__(self, out: Path, settings: dict[str, Any]) -> None:
        self.out, self.settings = out, settings
        self.trials: list[dict] = []
        self.latencies: list[np.ndarray] = []
        self.computes: list[np.ndarray] = []
        self.sampler = None  # `usscan.scan.soak.Sampler`, once the graph is ready
        self.began = time.monotonic()  # wall clock of the command's start, then of the first sample

    def add(self, outcome, record, trial_s: float, sim_end_s: float) -> dict:
        """Keep a finished trial (its `ScanOutcome`, the session's `ScanRecord`) and rewrite soak.json."""
        lat = np.array(record.latencies_s if record is not None else [], float)
        com = np.array(record.compute_s if record is not None else [], float)
        self.latencies.append(lat)
        self.computes.append(com)
        trial = trial_summary(len(self.trials), outcome, lat, com, trial_s, sim_end_s, time.monotonic() - self.began)
        self.trials.append(trial)
        self.settings["sim_s"] = sim_end_s
        self.write(final=False)
        return trial

    def write(self, final: bool) -> dict:
        """soak.json, and with ``final`` soak.png and report.md; returns the document."""
        self.settings["wall_s"] = time.monotonic() - self.began
        samples = self.sampler.samples if self.sampler is not None else []
        doc = build_doc(self.settings, samples, self.trials, self.latencies, self.computes)
        write_all(self.out, doc, samples, final)
        return doc


def scan_until(soak: _Soak, session, clock, scenarios: list, methods: dict[str, str], target_s: float,
               progress: _Progress) -> None:
    """Back-to-back trials, placements and methods in turn, until ``target_s`` of sim time is scanned.

    Args:
        soak: the run's state (each trial is added).
        session: the `usscan.scan.session.ScanSession`.
        clock: the `usscan.scan.soak.SoakClock` of the run.
        scenarios: the placements.
        methods: method -> model file, in turn.
        target_s: sim s to scan.
        progress: the progress display.
    """
    from .scan_cmd import outcome_line

    names = list(methods)
    while clock.done_s < target_s:
        number = len(soak.trials)
        index, method = number % len(scenarios), names[number % len(names)]
        scenario = scenarios[index]
        outcome = session.scan(index, scenario.name, method, methods[method],
                               lambda state, s=scenario.name, m=method: progress.state(f"{s} {m}: {state}"))
        trial_s = clock.trial_done(session.sim_s)
        sim_end = clock.done_s
        soak.add(outcome, session.last_record, trial_s, sim_end)
        successes = sum(t["success"] for t in soak.trials)
        progress.done(trial_s / 60.0, f"{len(soak.trials)} trials, {successes} ok",
                      f"{sim_end / 60:5.1f} sim min: {outcome_line(outcome)}")


def run(args: argparse.Namespace) -> int:
    """Run ``usscan soak`` (module docstring).

    Args:
        args: the parsed options.

    Returns:
        0 (verdict pass or inconclusive), 1 (fail), 3 (the graph failed), 128 + N on signal N.

    Raises:
        ValueError: a bad ``--sim-minutes``, ``--sample-s`` or ``--real-time-factor``; a wrong model file.
        FileNotFoundError: a missing scenario or model file.
    """
    from .graph_client import GraphError
    from .orchestrator import NodeDied
    from .scan.graph import RESET_CLOCK_GRID_S, scan_graph
    from .scan.soak import Sampler, SoakClock
    from .scan_cmd import scenario_list

    if not (math.isfinite(args.sim_minutes) and args.sim_minutes > 0):
        raise ValueError(f"--sim-minutes must be > 0, got {args.sim_minutes:g}")
    if not (math.isfinite(args.sample_s) and args.sample_s > 0):
        raise ValueError(f"--sample-s must be > 0, got {args.sample_s:g}")
    if not args.real_time_factor >= 0:
        raise ValueError("--real-time-factor must be >= 0 (0: no cap)")
    scenarios = scenario_list(args.scenarios)
    methods = soak_methods(args.method, args.models)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    soak = _Soak(out, {"scenarios": str(args.scenarios), "placements": len(scenarios), "models": str(args.models),
                       "method": args.method, "methods": list(methods), "model_files": methods,
                       "sim_minutes": args.sim_minutes, "sample_s": args.sample_s,
                       "real_time_factor": args.real_time_factor, "sim_s": 0.0, "wall_s": 0.0, "startup_s": 0.0,
                       "stopped": "not started"})
    code = 0
    try:
        with scan_graph(args.scenarios, args.log_dir or out / "logs", args.name, args.real_time_factor) as session:
            pids = {n.spec.label: n.process.pid for n in session.graph.nodes} | {SELF_LABEL: os.getpid()}
            clock = SoakClock(RESET_CLOCK_GRID_S, session.sim_s)
            soak.sampler = Sampler(lambda: pids, lambda: clock.now(session.sim_s), args.sample_s)
            soak.settings["startup_s"] = soak.sampler.began - soak.began
            soak.began = soak.sampler.began
            soak.settings["stopped"] = "running"
            soak.sampler.start()
            progress = _Progress(args.sim_minutes, args.no_progress)
            try:
                scan_until(soak, session, clock, scenarios, methods, args.sim_minutes * 60.0, progress)
                soak.settings["stopped"] = "done"
            finally:  # while the graph still runs: no sample of its processes once they are stopped
                progress.close()
                soak.sampler.stop(last_sample=soak.settings["stopped"] == "done")
    except (NodeDied, GraphError) as exc:
        print(f"usscan soak: {exc}", file=sys.stderr)
        soak.settings["stopped"] = f"graph failed: {str(exc).splitlines()[0]}"
        code = 3
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP (`cli.Terminated`)
        print("usscan soak: interrupted; writing what it has", file=sys.stderr)
        soak.settings["stopped"] = f"interrupted ({exc or 'SIGINT'})"
        code = 128 + getattr(exc, "signum", 2)
    doc = soak.write(final=True)
    trials, status = soak.trials, doc["verdict"]["status"]
    print(f"soak: {len(trials)} trials ({sum(t['success'] for t in trials)} successes), "
          f"{soak.settings['sim_s'] / 60:.1f} sim min in {soak.settings['wall_s'] / 60:.1f} min; verdict {status}; "
          f"report {out / 'report.md'}")
    if code == 0 and status == "fail":
        code = 1
    return code
