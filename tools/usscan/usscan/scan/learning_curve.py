"""Success against the number of demonstrations (ROS-free): does learning from more demonstrations help?

``usscan learning-curve --demos 5,10,25,50 --placements N --seed S --methods iprompt,interval --out DIR``
runs the ROS-free closed loop (`usscan.scan.closed_loop.ClosedLoop`) so:

- **Training sets, nested.** ``max(demos)`` training scenarios are drawn with the training seed
  (``generate_scenarios(max(demos), train_seed, prefix="d")``; default ``train_seed = seed + 1``,
  never the placements' seed) and demonstrated by the kinematic expert (`expert_training_set`, expert
  seed ``train_seed``). The set of n demonstrations is the first n of them, so the 5 are the first 5
  of the 10, the 10 the first 10 of the 25, ... (the expert's draw for scenario i does not depend on
  how many are demonstrated). For each n both models are fitted as `fit_models` fits them: the
  library's defaults (`us_promp_core.defaults`, chosen by the study's cross-validation), not a
  selection per n.
- **Placements, paired.** ``N`` test placements, the same for every n: exactly the file
  ``usscan scenarios --count N --seed S`` writes (drawn again until the arm can reach the start).
- **Trials.** Placement after placement: the servo baseline once (it needs no demonstrations),
  then each n with each method (an interrupted run leaves a complete paired curve). Perception:
  geometric (perfect segmentation, coupling-based confidence map; fast) or, with ``--rendered``,
  the simulated image through the U-Net and the Karamalis confidence map. The training columns are
  the expert's either way (as in the harness).

DIR gets ``learning_curve.json`` (settings, training sets, placements, every trial with ``n_demos``
(null for the servo), the table; rewritten after every trial), ``learning_curve.md`` (success k/N and
% with a 95 % Wilson interval per method and n, the servo row, the failure reasons and peak forces
per cell, the paired changes), ``learning_curve.png`` (success vs n per method with the intervals,
the servo as a band) and ``placements.json`` (the scenario file of the placements).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from us_sim_bridge.scenario import Scenario, generate_scenarios, save_scenarios

from .closed_loop import ClosedLoop, Trial, expert_training_set, fit_models, make_navigator
from .report import COLOURS
from .table import Rate, wilson_interval

LEARNED = ("iprompt", "interval")
BASELINE = "servo"
MIN_DEMOS = 3  # the library's parameter selection needs at least 3 demonstrations
TRAINING_PREFIX = "d"


# ---------------------------------------------------------------------- arguments
def parse_demos(text: str) -> tuple[int, ...]:
    """The demonstration counts of a comma-separated list, ascending.

    Args:
        text: e.g. ``"5,10,25,50"``.

    Returns:
        The distinct counts, ascending.

    Raises:
        ValueError: an empty list, a non-integer, a count below MIN_DEMOS or a repeated count.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if not any(parts):
        raise ValueError("--demos: give a comma-separated list of demonstration counts, e.g. 5,10,25,50")
    counts = []
    for part in parts:
        try:
            counts.append(int(part))
        except ValueError:
            raise ValueError(f"--demos: {part!r} is not an integer (e.g. --demos 5,10,25,50)") from None
    low = [n for n in counts if n < MIN_DEMOS]
    if low:
        raise ValueError(f"--demos: every count must be >= {MIN_DEMOS} (the parameter selection needs that many), "
                         f"got {low}")
    if len(set(counts)) != len(counts):
        raise ValueError(f"--demos: repeated count in {counts}")
    return tuple(sorted(counts))


def parse_methods(text: str) -> tuple[str, ...]:
    """The learned methods of a comma-separated list (the servo baseline always runs).

    Args:
        text: e.g. ``"iprompt,interval"``.

    Returns:
        The distinct methods, in the order given.

    Raises:
        ValueError: an empty list or a method other than iprompt and interval.
    """
    methods = [m.strip() for m in str(text).split(",") if m.strip()]
    if not methods:
        raise ValueError(f"--methods: give one or more of {', '.join(LEARNED)}")
    unknown = [m for m in methods if m not in LEARNED]
    if unknown:
        raise ValueError(f"--methods: unknown {unknown}; choose from {', '.join(LEARNED)} "
                         f"(the {BASELINE} baseline always runs)")
    return tuple(dict.fromkeys(methods))


# ---------------------------------------------------------------------- training sets and placements
@dataclass(frozen=True)
class TrainingSet:
    """The first n demonstrations: scenario names, training arrays (T_i, 10) and durations (s)."""

    names: tuple[str, ...]
    arrays: tuple[np.ndarray, ...]
    durations: np.ndarray


def training_sets(demos: Sequence[int], seed: int) -> dict[int, TrainingSet]:
    """Nested training sets: the set of n is the first n of ``max(demos)`` expert demonstrations.

    Args:
        demos: the counts (each >= MIN_DEMOS).
        seed: the training seed (scenarios and expert).

    Returns:
        n -> its TrainingSet.
    """
    scenarios = generate_scenarios(max(demos), seed, prefix=TRAINING_PREFIX)
    arrays, durations = expert_training_set(scenarios, seed=seed)
    return {n: TrainingSet(tuple(s.name for s in scenarios[:n]), tuple(arrays[:n]), np.asarray(durations[:n]))
            for n in demos}


def curve_placements(count: int, seed: int, reachable: Callable[[Scenario], bool]) -> list[Scenario]:
    """The placements every n is tested on (as ``usscan scenarios --count count --seed seed``).

    Args:
        count: the number of placements (>= 1).
        seed: the placements' seed.
        reachable: keeps a start the arm can reach (`us_sim_bridge.world.SimWorld.is_reachable`).

    Returns:
        The scenarios.
    """
    return generate_scenarios(count, seed, accept=reachable)


# ---------------------------------------------------------------------- the trials
def trial_record(trial: Trial, n_demos: int | None) -> dict[str, Any]:
    """A trial's JSON-ready summary with its number of demonstrations (None for the servo)."""
    return {"n_demos": n_demos, **trial.summary()}


def run_curve(loop: ClosedLoop, placements: Sequence[Scenario], training: dict[int, TrainingSet],
              methods: Sequence[str], on_trial: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Every trial of the learning curve, placement by placement: the servo, then each n with each method.

    The models of every n are fitted first; the trials then run placement after placement, so the
    trials of an interrupted run are a complete paired curve over the placements they reached.

    Args:
        loop: the closed loop (``run(scenario, navigator, method) -> Trial``).
        placements: the test placements (the same for every n).
        training: n -> its training set (`training_sets`).
        methods: the learned methods.
        on_trial: called with each trial's record as it ends.

    Returns:
        The trial records (`trial_record`), in run order.
    """
    records: list[dict[str, Any]] = []

    def scan(scenario: Scenario, method: str, models: dict, n_demos: int | None) -> None:
        records.append(trial_record(loop.run(scenario, make_navigator(method, models), method), n_demos))
        if on_trial is not None:
            on_trial(records[-1])

    models = {n: fit_models(list(training[n].arrays), training[n].durations) for n in sorted(training)}
    for scenario in placements:
        scan(scenario, BASELINE, {}, None)
        for n, fitted in models.items():
            for method in methods:
                scan(scenario, method, fitted, n)
    return records


# ---------------------------------------------------------------------- the table
@dataclass(frozen=True)
class CurveCell:
    """One method at one number of demonstrations (None: the servo, no demonstrations).

    Attributes:
        method: the method.
        n_demos: the demonstrations it was trained on.
        rate: successes of trials.
        interval: the 95 % Wilson interval of the rate (low, high).
        reasons: failure reason -> count (failed trials only).
        peak_force_max_n: the highest peak contact force of its trials (N).
        force_limit_hits: trials that reached the force limit.
        success_duration_s: the median scan time of its successes (s; nan for none).
        success_offset_mm: the median final |lateral|, |elevation| offset of the seroma centre in
            its successes (mm; nan for none).
    """

    method: str
    n_demos: int | None
    rate: Rate
    interval: tuple[float, float]
    reasons: dict[str, int]
    peak_force_max_n: float
    force_limit_hits: int
    success_duration_s: float
    success_offset_mm: tuple[float, float]

    def label(self) -> str:
        """'iprompt, 5 demos' or 'servo (no demos)'."""
        return f"{self.method}, {self.n_demos} demos" if self.n_demos is not None else f"{self.method} (no demos)"


def curve_table(trials: Sequence[dict], methods: Sequence[str], demos: Sequence[int]) -> list[CurveCell]:
    """The cells: each method at each n, then the servo.

    Args:
        trials: trial records (``method``, ``n_demos``, ``success``, ``reason``, ``peak_force_n``,
            ``force_limit_hit``).
        methods: the learned methods.
        demos: the demonstration counts.

    Returns:
        One cell per (method, n), then the servo's (n_demos None).
    """
    cells = []
    for method, n in [(m, n) for m in methods for n in demos] + [(BASELINE, None)]:
        mine = [t for t in trials if t["method"] == method and t["n_demos"] == n]
        wins = sum(bool(t["success"]) for t in mine)
        reasons = Counter(t["reason"] for t in mine if not t["success"])
        wins_of = [t for t in mine if t["success"]]
        cells.append(CurveCell(method, n, Rate(wins, len(mine)), wilson_interval(wins, len(mine)),
                               dict(sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))),
                               max((float(t["peak_force_n"]) for t in mine), default=math.nan),
                               sum(bool(t["force_limit_hit"]) for t in mine),
                               _median([t["duration_s"] for t in wins_of]),
                               (_median([abs(t["final_lateral_mm"]) for t in wins_of]),
                                _median([abs(t["final_elevation_mm"]) for t in wins_of]))))
    return cells


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else math.nan


def paired_changes(trials: Sequence[dict], method: str, low: int, high: int) -> tuple[list[str], list[str]]:
    """The placements ``method`` gains and loses from ``low`` to ``high`` demonstrations.

    Args:
        trials: trial records.
        method: a learned method.
        low, high: two demonstration counts.

    Returns:
        (placements failed with low and succeeded with high, placements succeeded with low and failed with high).
    """
    outcome = {(t["n_demos"], t["scenario"]): bool(t["success"]) for t in trials if t["method"] == method}
    names = [s for (n, s) in outcome if n == low and (high, s) in outcome]
    gained = [s for s in names if outcome[(high, s)] and not outcome[(low, s)]]
    lost = [s for s in names if outcome[(low, s)] and not outcome[(high, s)]]
    return gained, lost


def _percent(interval: tuple[float, float]) -> str:
    low, high = interval
    return f"{100 * low:.0f}-{100 * high:.0f} %" if math.isfinite(low) else "-"


def curve_markdown(cells: Sequence[CurveCell], trials: Sequence[dict], methods: Sequence[str],
                   demos: Sequence[int], settings: dict) -> str:
    """The report: the success table, the per-cell details (interval, failures, forces), the paired changes."""
    lines = ["# Success against the number of demonstrations", "",
             f"{settings['placements']} placements (`usscan scenarios --count {settings['placements']} --seed "
             f"{settings['seed']}`), the same for every n; nested training sets of the kinematic expert (training "
             f"seed {settings['train_seed']}); {settings['perception']} perception; models fitted with the library "
             f"defaults (`fit_models`). {len(trials)} trials in {settings['wall_s'] / 60:.1f} min wall.", "",
             "Success, k/N (%) [95 % Wilson interval]:", "",
             "| method | " + " | ".join(f"{n} demos" for n in demos) + " |",
             "|:--|" + "--:|" * len(demos)]
    by_key = {(c.method, c.n_demos): c for c in cells}
    for method in methods:
        row = [by_key[(method, n)] for n in demos]
        lines.append(f"| {method} | " + " | ".join(f"{c.rate.text()} [{_percent(c.interval)}]" for c in row) + " |")
    servo = by_key[(BASELINE, None)]
    lines.append(f"| {BASELINE} (no demos) | " + " | ".join([f"{servo.rate.text()} [{_percent(servo.interval)}]"]
                                                            * len(demos)) + " |")
    lines += ["", "Per cell: failures by reason, peak contact force, and the median time and final offset of the "
              "successes:", "",
              "| method | demos | success | 95 % Wilson | failures (reason: count) | max peak force "
              "| force limit reached | median time (s) | median final offset, lateral / elevation (mm) |",
              "|:--|--:|--:|--:|:--|--:|--:|--:|--:|"]
    for c in cells:
        failures = ", ".join(f"{r}: {k}" for r, k in c.reasons.items()) or "none"
        demos_text = "-" if c.n_demos is None else str(c.n_demos)
        lines.append(f"| {c.method} | {demos_text} | {c.rate.text()} | {_percent(c.interval)} | {failures} | "
                     f"{c.peak_force_max_n:.1f} N | {c.force_limit_hits} | {c.success_duration_s:.1f} | "
                     f"{c.success_offset_mm[0]:.2f} / {c.success_offset_mm[1]:.2f} |")
    if len(demos) > 1:
        lines += ["", f"Paired, {demos[0]} -> {demos[-1]} demonstrations (the same placements):", ""]
        for method in methods:
            gained, lost = paired_changes(trials, method, demos[0], demos[-1])
            lines.append(f"- {method}: gained {len(gained)} ({', '.join(gained) or '-'}), "
                         f"lost {len(lost)} ({', '.join(lost) or '-'})")
    return "\n".join(lines) + "\n"


def plot_curve(path: Path, cells: Sequence[CurveCell], demos: Sequence[int]) -> None:
    """Success (%) against n per learned method with the 95 % intervals; the servo as a line and band.

    Args:
        path: the PNG to write.
        cells: `curve_table`'s cells.
        demos: the demonstration counts (x axis, log scale).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    learned = [c for c in cells if c.n_demos is not None]
    methods = list(dict.fromkeys(c.method for c in learned))
    for k, method in enumerate(methods):
        mine = [c for c in learned if c.method == method and c.rate.trials]
        if not mine:
            continue
        shift = 1.0 + 0.03 * (k - (len(methods) - 1) / 2)  # side by side on the log axis
        x = np.array([c.n_demos for c in mine], dtype=float) * shift
        y = np.array([100 * c.rate.rate for c in mine])
        err = np.array([[y_ - 100 * c.interval[0], 100 * c.interval[1] - y_] for c, y_ in zip(mine, y)]).T
        ax.errorbar(x, y, yerr=err, marker="o", capsize=4, color=COLOURS.get(method, "k"), label=method)
    servo = next((c for c in cells if c.n_demos is None), None)
    if servo is not None and servo.rate.trials:
        ax.axhline(100 * servo.rate.rate, color=COLOURS.get(BASELINE, "0.5"), ls="--", label=f"{BASELINE} (no demos)")
        ax.axhspan(100 * servo.interval[0], 100 * servo.interval[1], color=COLOURS.get(BASELINE, "0.5"), alpha=0.12)
    ax.set_xscale("log")
    ax.set_xticks(list(demos))
    ax.set_xticklabels([str(n) for n in demos])
    ax.minorticks_off()
    ax.set_ylim(0, 105)
    ax.set(xlabel="training demonstrations", ylabel="success (%)",
           title="success vs demonstrations (95 % Wilson intervals)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_json(out: Path, trials: Sequence[dict], settings: dict, training: dict[int, TrainingSet],
               placements: Sequence[Scenario], methods: Sequence[str], demos: Sequence[int]) -> Path:
    """DIR/learning_curve.json: settings, training sets, placements, trials and the table."""
    cells = curve_table(trials, methods, demos)
    doc = {"settings": settings,
           "training_sets": {str(n): list(t.names) for n, t in training.items()},
           "placements": [s.name for s in placements],
           "trials": list(trials),
           "table": [{"method": c.method, "n_demos": c.n_demos, "successes": c.rate.successes,
                      "trials": c.rate.trials, "rate": c.rate.rate, "wilson95": list(c.interval),
                      "failure_reasons": c.reasons, "peak_force_max_n": c.peak_force_max_n,
                      "force_limit_hits": c.force_limit_hits, "success_duration_s": c.success_duration_s,
                      "success_offset_mm": list(c.success_offset_mm)} for c in cells]}
    path = out / "learning_curve.json"
    path.write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n")
    return path


def write_report(out: Path, trials: Sequence[dict], settings: dict, methods: Sequence[str],
                 demos: Sequence[int]) -> Path:
    """DIR/learning_curve.md and DIR/learning_curve.png from the trials; returns the report's path.

    Args:
        out: the output folder.
        trials: the trial records.
        settings: the run's settings (``placements``, ``seed``, ``train_seed``, ``perception``, ``wall_s``).
        methods: the learned methods.
        demos: the demonstration counts.
    """
    cells = curve_table(trials, methods, demos)
    report = out / "learning_curve.md"
    report.write_text(curve_markdown(cells, trials, methods, demos, settings))
    plot_curve(out / "learning_curve.png", cells, demos)
    return report


# ---------------------------------------------------------------------- the command
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    parser.description = (f"{parser.description}. The same test placements for every count, iProMP / interval "
                          "iProMP and the servo baseline. Writes DIR/learning_curve.json, .md and .png.")
    parser.add_argument("--demos", default="5,10,25,50",
                        help=f"comma-separated demonstration counts, each >= {MIN_DEMOS} (default 5,10,25,50)")
    parser.add_argument("--placements", type=int, default=36, help="test placements (default 36)")
    parser.add_argument("--seed", type=int, default=9500,
                        help="the placements' seed: the placements of `usscan scenarios --count N --seed S` "
                             "(default 9500)")
    parser.add_argument("--train-seed", type=int, default=None,
                        help="the training scenarios' and expert's seed (default: --seed + 1; never --seed)")
    parser.add_argument("--methods", default="iprompt,interval",
                        help="comma-separated learned methods from iprompt, interval (default both; the servo "
                             "baseline always runs)")
    parser.add_argument("--out", required=True, type=Path, help="folder for learning_curve.json, .md and .png")
    parser.add_argument("--rendered", action="store_true",
                        help="rendered perception (simulated image -> U-Net, Karamalis confidence map; slow) "
                             "instead of the geometric one")
    parser.add_argument("--no-progress", action="store_true", help="plain lines instead of a progress bar")


def _checked(args: argparse.Namespace) -> tuple[tuple[int, ...], tuple[str, ...], int]:
    demos = parse_demos(args.demos)
    methods = parse_methods(args.methods)
    if args.placements < 1:
        raise ValueError(f"--placements must be >= 1, got {args.placements}")
    train_seed = args.seed + 1 if args.train_seed is None else args.train_seed
    if train_seed == args.seed:
        raise ValueError("--train-seed must differ from --seed (training and test placements are disjoint)")
    return demos, methods, train_seed


def _trial_line(t: dict) -> str:
    what = "SUCCESS" if t["success"] else f"FAILED ({t['reason']})"
    demos = "no demos" if t["n_demos"] is None else f"{t['n_demos']} demos"
    return (f"{t['scenario']} [{t['method']}, {demos}]: {what}; {t['duration_s']:.1f} s, "
            f"peak force {t['peak_force_n']:.1f} N")


def run(args: argparse.Namespace) -> int:
    """Run ``usscan learning-curve`` (module docstring); the files are written also on Ctrl-C.

    Args:
        args: the parsed options.

    Returns:
        0, 130 on Ctrl-C.

    Raises:
        ValueError: bad ``--demos``, ``--methods``, ``--placements`` or seeds.
    """
    demos, methods, train_seed = _checked(args)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    settings: dict[str, Any] = {"demos": list(demos), "placements": args.placements, "seed": args.seed,
                                "train_seed": train_seed, "methods": list(methods) + [BASELINE],
                                "perception": "rendered" if args.rendered else "geometric", "wall_s": 0.0}
    print(f"demonstrating {max(demos)} training scenarios (seed {train_seed})", file=sys.stderr)
    training = training_sets(demos, train_seed)
    perception = None
    if args.rendered:
        from .closed_loop import RenderedPerception

        perception = RenderedPerception()
    trials: list[dict] = []
    code = 0
    with ClosedLoop(perception) as loop:
        placements = curve_placements(args.placements, args.seed, loop.world.is_reachable)
        save_scenarios(out / "placements.json", placements)
        total = len(placements) * (1 + len(methods) * len(demos))
        bar = None
        if not args.no_progress:
            from tqdm import tqdm

            bar = tqdm(total=total, unit="trial", file=sys.stderr, dynamic_ncols=True)

        def on_trial(record: dict) -> None:
            trials.append(record)
            settings["wall_s"] = time.monotonic() - started
            write_json(out, trials, settings, training, placements, methods, demos)
            if bar is None:
                print(_trial_line(record), file=sys.stderr)
                return
            mine = [t for t in trials if t["method"] == record["method"] and t["n_demos"] == record["n_demos"]]
            bar.set_description(f"{record['method']} n={record['n_demos'] or '-'} "
                                f"{sum(t['success'] for t in mine)}/{len(mine)}")
            bar.update(1)

        try:
            run_curve(loop, placements, training, methods, on_trial)
        except KeyboardInterrupt:
            print("usscan learning-curve: interrupted; writing the trials so far", file=sys.stderr)
            code = 130
        finally:
            if bar is not None:
                bar.close()
    settings["wall_s"] = time.monotonic() - started
    path = write_json(out, trials, settings, training, placements, methods, demos)
    report = write_report(out, trials, settings, methods, demos)
    print(report.read_text())
    print(f"{len(trials)} trials in {settings['wall_s'] / 60:.1f} min; {path}, {report}, {out / 'learning_curve.png'}")
    return code
