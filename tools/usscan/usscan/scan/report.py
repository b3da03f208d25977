"""The evaluation's report (ROS-free): markdown, one figure per trial and a summary figure (matplotlib Agg).

Per trial (``plots/<nn>_<scenario>_<method>.png``): the probe path over the phantom from above
(world x-y, mm: the breast outline, the seroma, start and end), the contact force, the image
features (area, centroid lateral) and the interval model's mean alpha over scan time. Summary
(``summary.png``): success rate per method with its 95 % interval, every path relative to its
seroma (top view), and the peak forces against the limit.

The per-trial figures have a fixed layout (no ``tight_layout``, a third of their cost) and are drawn on
several processes at once (`plot_trials`): 72 of them took 38 s on one core, the evaluation's longest
step after its trials.
"""
from __future__ import annotations

import math
import os
import pickle
import re
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .table import TableRow, table_markdown

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")
COLOURS = {"iprompt": "tab:blue", "interval": "tab:orange", "servo": "tab:green"}
FIGURES_PER_WORKER = 8  # fewer trial figures than this per extra process are drawn in this one (a worker's
# start-up, importing matplotlib, costs about as much as 3 figures)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def trial_plot_name(number: int, trial: dict) -> str:
    """File name of a trial's figure.

    Args:
        number: the trial's number.
        trial: its result dict (``scenario``, ``method``).

    Returns:
        ``NNN_<scenario>_<method>.png``.
    """
    return f"{number:03d}_{_SAFE.sub('_', trial['scenario'])}_{trial['method']}.png"


def plot_trial(path: Path, trial: dict, series: dict, scenario) -> None:
    """One trial's figure (module docstring).

    Args:
        path: the PNG to write.
        trial: the trial's result dict.
        series: its time series.
        scenario: its `us_sim_bridge.scenario.Scenario`.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    top, force, features, alpha = axes.ravel()
    phantom = scenario.phantom()
    centre = np.asarray(phantom.base_center_world)[:2] * 1e3
    circle = plt.Circle(centre, phantom.radius_m * 1e3, fill=False, color="0.5", label="breast base")
    top.add_patch(circle)
    seroma = np.asarray(phantom.seroma_center_world)[:2] * 1e3
    top.add_patch(plt.Circle(seroma, phantom.seroma_radius_m * 1e3, color="tab:red", alpha=0.3, label="seroma"))
    xy = np.array(series.get("position") or np.zeros((0, 3)))[:, :2] * 1e3
    if len(xy):
        top.plot(xy[:, 0], xy[:, 1], color=COLOURS.get(trial["method"], "k"), label="probe path")
        top.plot(*xy[0], "o", color="k", label="start")
        top.plot(*xy[-1], "x", color="k", label="end")
        span = max(15.0, float(np.max(np.abs(xy - seroma))) + 5.0)
        top.set_xlim(seroma[0] - span, seroma[0] + span)
        top.set_ylim(seroma[1] - span, seroma[1] + span)
    top.set_aspect("equal")
    top.set(xlabel="world x (mm)", ylabel="world y (mm)", title="probe path (top view)")
    top.legend(fontsize=7, loc="best")
    force.plot(series.get("force_t", []), series.get("force_n", []), lw=0.8)
    force.axhline(trial["force_setpoint_n"], color="k", ls=":", lw=0.8, label="set force")
    force.set(xlabel="scan time (s)", ylabel="contact force (N)", title=f"force (peak {trial['peak_force_n']:.1f} N)")
    force.legend(fontsize=7)
    feats = np.array(series.get("features") or np.zeros((0, 4)))
    if len(feats):
        t = series["features_t"]
        features.plot(t, feats[:, 0] * 1e6, label="area (mm²)")
        features.plot(t, feats[:, 1] * 1e3 * 10, label="centroid lateral (0.1 mm)")
    features.set(xlabel="scan time (s)", title="image features")
    features.legend(fontsize=7)
    if series.get("alpha"):
        alpha.plot(series["alpha_t"], series["alpha"])
    else:
        alpha.text(0.5, 0.5, "no alpha (not an interval model)", ha="center", va="center", transform=alpha.transAxes)
    alpha.set(xlabel="scan time (s)", ylabel="mean alpha", title="interval alpha")
    outcome = "success" if trial["success"] else f"failed: {trial['reason']}"
    fig.suptitle(f"{trial['scenario']} / {trial['method']}: {outcome}, {trial['duration_s']:.1f} s, "
                 f"final lateral {trial['final_lateral_mm']:+.1f} mm, elevation {trial['final_elevation_mm']:+.1f} mm")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.07, top=0.92, wspace=0.25, hspace=0.35)
    fig.savefig(path, dpi=80)
    plt.close(fig)


# a drawing process: this process's sys.path, then its figures, pickled on stdin (a fresh interpreter, so
# nothing of the caller is re-run: multiprocessing's spawn would import the caller's main script again)
_DRAW = ("import pickle, sys; sys.path[:] = pickle.load(sys.stdin.buffer); "
         "from usscan.scan.report import plot_trial; [plot_trial(*f) for f in pickle.load(sys.stdin.buffer)]")


def plot_trials(figures: Sequence[tuple[Path, dict, dict, object]], workers: int | None = None) -> None:
    """Draw trial figures (`plot_trial`), on up to ``workers`` processes at once.

    Args:
        figures: (path, trial, series, scenario) of each figure.
        workers: processes to draw on; None: one per CPU this process may use, and no more than one per
            ``FIGURES_PER_WORKER`` figures (1: all in this process).

    Raises:
        RuntimeError: a drawing process failed (its traceback is on stderr; the others finish first).
    """
    if workers is None:
        workers = min(len(os.sched_getaffinity(0)), len(figures) // FIGURES_PER_WORKER)
    if workers <= 1:
        for figure in figures:
            plot_trial(*figure)
        return
    procs = []
    for k in range(workers):
        proc = subprocess.Popen([sys.executable, "-c", _DRAW], stdin=subprocess.PIPE)
        procs.append(proc)
        with proc.stdin:
            pickle.dump(sys.path, proc.stdin)
            pickle.dump(list(figures[k::workers]), proc.stdin)
    failed = [code for code in (proc.wait() for proc in procs) if code != 0]
    if failed:
        raise RuntimeError(f"{len(failed)} of {workers} figure-drawing processes failed (exit {failed[0]})")


def plot_summary(path: Path, trials: Sequence[dict], series: Sequence[dict], scenarios: dict, rows: Sequence[TableRow],
                 hard_limit_n: float) -> None:
    """The summary figure (module docstring).

    Args:
        path: the PNG to write.
        trials: the result dicts.
        series: each trial's time series, in the order of ``trials``.
        scenarios: name -> Scenario.
        rows: the Table I rows.
        hard_limit_n: the controller's force limit, drawn (N).
    """
    plt = _pyplot()
    fig, (bars, paths, forces) = plt.subplots(1, 3, figsize=(14, 4.5))
    for i, row in enumerate(rows):
        low, high = row.interval
        rate = row.all.rate
        bars.bar(i, 100 * rate if math.isfinite(rate) else 0, color=COLOURS.get(row.method, "0.5"))
        if row.all.trials:
            # the Wilson bound of n / n is 1 up to rounding, which may put it a hair below the rate
            below, above = max(rate - low, 0.0), max(high - rate, 0.0)
            bars.errorbar(i, 100 * rate, yerr=[[100 * below], [100 * above]], color="k", capsize=4)
    bars.set_xticks(range(len(rows)), [r.method for r in rows])
    bars.set(ylabel="success (%)", ylim=(0, 105), title="success rate (95 % Wilson interval)")
    for trial, s in zip(trials, series):
        xy = np.array(s.get("position") or np.zeros((0, 3)))[:, :2]
        if not len(xy) or trial["scenario"] not in scenarios:
            continue
        seroma = np.asarray(scenarios[trial["scenario"]].phantom().seroma_center_world)[:2]
        rel = (xy - seroma) * 1e3
        paths.plot(rel[:, 0], rel[:, 1], color=COLOURS.get(trial["method"], "k"), lw=0.7,
                   ls="-" if trial["success"] else ":")
    paths.plot(0, 0, "r*", ms=10)
    paths.set_aspect("equal")
    paths.set(xlabel="x - seroma x (mm)", ylabel="y - seroma y (mm)", title="paths (solid: success, dotted: failed)")
    methods = [r.method for r in rows]
    for i, method in enumerate(methods):
        peaks = [t["peak_force_n"] for t in trials if t["method"] == method]
        forces.scatter(np.full(len(peaks), i) + np.linspace(-0.2, 0.2, len(peaks)), peaks, s=12,
                       color=COLOURS.get(method, "0.5"))
    forces.axhline(hard_limit_n, color="r", ls="--", label="force limit")
    forces.set_xticks(range(len(methods)), methods)
    forces.set(ylabel="peak contact force (N)", title="peak force per trial")
    forces.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def markdown_report(trials: Sequence[dict], rows: Sequence[TableRow], settings: dict, plot_names: Sequence[str]) -> str:
    """The report: settings, Table I, failures by reason, forces, latency, time, every trial.

    Args:
        trials: the result dicts.
        rows: the Table I rows.
        settings: the run's settings.
        plot_names: each trial's figure name, in the order of ``trials``.

    Returns:
        The Markdown text.
    """
    jobs = int(settings.get("jobs", 1))
    graphs = "one graph start" if jobs == 1 else f"{jobs} graphs side by side, one start each"
    lines = ["# Evaluation of the autonomous scan", "",
             f"Scenarios `{settings['scenarios']}` ({settings['placements']} placements), models "
             f"`{settings['models']}`, methods {', '.join(settings['methods'])}; the sim's lockstep, capped at "
             f"{settings['real_time_factor']:g} x real time; {len(trials)} trials in {settings['wall_s'] / 60:.1f} min "
             f"of wall time ({graphs}).", "",
             "## Table I (success rate over the first 9, 12, 15 placements, and all)", "", table_markdown(rows), ""]
    lines += ["## Failures, forces, latency", "",
              "| method | failures (reason: count) | peak force max (N) | force limit reached | median duration of "
              "successes (s) | latency p50 / p95 (ms, sim clock) |", "|:--|:--|--:|--:|--:|--:|"]
    for row in rows:
        mine = [t for t in trials if t["method"] == row.method]
        reasons: dict[str, int] = {}
        for t in mine:
            if not t["success"]:
                reasons[t["reason"]] = reasons.get(t["reason"], 0) + 1
        durations = [t["duration_s"] for t in mine if t["success"]]
        p50 = [t["latency_p50_ms"] for t in mine if math.isfinite(t["latency_p50_ms"])]
        p95 = [t["latency_p95_ms"] for t in mine if math.isfinite(t["latency_p95_ms"])]
        lines.append(f"| {row.method} | {', '.join(f'{k} {v}' for k, v in sorted(reasons.items())) or 'none'} | "
                     f"{max((t['peak_force_n'] for t in mine), default=math.nan):.1f} | "
                     f"{sum(t['force_limit_hit'] for t in mine)} | "
                     f"{np.median(durations) if durations else math.nan:.1f} | "
                     f"{np.median(p50) if p50 else math.nan:.0f} / {max(p95) if p95 else math.nan:.0f} |")
    lines += ["", "![summary](summary.png)", "", "## Trials", "",
              "| # | scenario | method | outcome | reason | duration (s) | final lateral (mm) | final elevation (mm) | "
              "path (mm) | peak force (N) | wall (s) | figure |", "|--:|:--|:--|:--|:--|--:|--:|--:|--:|--:|--:|:--|"]
    for i, (t, name) in enumerate(zip(trials, plot_names)):
        lines.append(f"| {i} | {t['scenario']} | {t['method']} | {'success' if t['success'] else 'failed'} | "
                     f"{t['reason']} | {t['duration_s']:.1f} | {t['final_lateral_mm']:+.1f} | "
                     f"{t['final_elevation_mm']:+.1f} | {t['path_length_mm']:.0f} | {t['peak_force_n']:.1f} | "
                     f"{t['wall_s']:.0f} | [png](plots/{name}) |")
    return "\n".join(lines) + "\n"
