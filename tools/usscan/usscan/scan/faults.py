"""The fault catalogue of ``usscan evaluate --faults`` and tests/faults (ROS-free): names, what each does,
what it must not break, and the fault table.

A fault is ``NAME[:VALUE]``; ``A+B`` injects several at once (``drop:0.5+ft-noise:1``). Every fault
starts ``ONSET_S`` of sim time into the scan and lasts to its end (a kill lasts until the node is
restarted; the hand's push lasts 0.1 s):

    kill-NODE      SIGKILL one node (segmentation, confidence, navigator, admittance, sim)
    restart-NODE   SIGKILL it and start it again at once
    drop[:F]       image frames dropped, share F (0.5)             the fault relay on /us/image
    delay[:S]      image frames delayed by S s (0.5, wall time)     the fault relay on /us/image
    garbage-mask   random /us/mask pixels                            the fault relay on /us/mask
    nan-features   NaN /us/features                                  the fault relay on /us/features
    ft-noise[:N]   F/T force noise, N rms per axis (1.0)            the fault relay on /ft/wrench
    ft-bias[:N]    F/T force bias N along the beam (3.0)             the fault relay on /ft/wrench
    push[:N]       a hand pushes the probe into the tissue, N (30) for 0.1 s     /sim/hand_wrench
    shift[:MM]     the patient moves MM (10) along world x at 10 mm/s  sim patient_motion.shift_xy_m
    turn[:DEG]     the patient turns DEG (10) at 10 deg/s            sim patient_motion.turn_rad
    clock-jump[:S] the sim clock jumps by S s (5; negative: back)    sim clock_offset_s

What every trial must hold (`TrialChecks`): the true contact force (the sim's own F/T reading,
not the faulted one) below the controller's hard limit, except for the hand's push itself; where
a fault takes an input away (a kill, NaN features) or pushes the arm, the probe at rest within
`stop_bound_s` of the onset (speed below ``REST_SPEED_MPS`` for ``REST_HOLD_S``); the scan ending
in an outcome with its reason (the navigator's, or the session's when the navigator itself is gone);
and every node running again after the trial.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ONSET_S = 2.0  # sim seconds into the scan at which a fault starts
FAULT_REAL_TIME_FACTOR = 1.0  # the fault graph's pace (free-running, as a robot runs)
NODES = ("segmentation", "confidence", "navigator", "admittance", "sim")
REST_SPEED_MPS = 0.002  # the probe is at rest below this speed ...
REST_HOLD_S = 0.5  # ... held this long
WATCHDOG_S = 0.2  # the controller's input watchdogs and the navigator's staleness (docs/admittance.md)
RETRACT_S = 3.0  # the controller's retraction after a force fault: 20 mm at <= 10 mm/s, with a margin


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault.

    Attributes:
        name: as written on the command line.
        default: the value when none is given (nan: the fault takes none).
        unit: the value's unit.
        low, high: the accepted range of the value.
        stop_bound_s: the probe must be at rest this long after the onset (nan: no stop expected).
        spike: the fault itself is a force on the probe (exempt from the force limit check).
        help: one line.
    """

    name: str
    default: float
    unit: str
    low: float
    high: float
    stop_bound_s: float
    spike: bool
    help: str


def _kinds() -> dict[str, FaultKind]:
    nan = math.nan
    kinds = [
        FaultKind("drop", 0.5, "share", 0.0, 1.0, nan, False, "image frames dropped"),
        FaultKind("delay", 0.5, "s", 0.0, 2.0, nan, False, "image frames delayed (wall time)"),
        FaultKind("garbage-mask", nan, "", nan, nan, nan, False, "random segmentation masks"),
        FaultKind("nan-features", nan, "", nan, nan, WATCHDOG_S + 1.5, False, "NaN features (the navigator holds)"),
        FaultKind("ft-noise", 1.0, "N rms", 0.0, 10.0, nan, False, "F/T force noise on each axis"),
        FaultKind("ft-bias", 3.0, "N", -10.0, 10.0, nan, False, "F/T force bias along the beam"),
        FaultKind("push", 30.0, "N", 0.0, 60.0, RETRACT_S, True, "a hand pushes the probe in for 0.1 s"),
        FaultKind("shift", 10.0, "mm", -20.0, 20.0, nan, False, "the patient moves along world x"),
        FaultKind("turn", 10.0, "deg", -25.0, 25.0, nan, False, "the patient turns about the vertical"),
        FaultKind("clock-jump", 5.0, "s", -100.0, 100.0, nan, False, "the sim clock jumps"),
    ]
    # a dead input stops the arm: the watchdog, then braking from <= 10 mm/s (the navigator's speed cap)
    stops = {"segmentation": WATCHDOG_S + 1.5, "confidence": WATCHDOG_S + 1.5, "navigator": WATCHDOG_S + 1.5,
             "admittance": 0.1 + 1.5, "sim": nan}
    for node in NODES:
        kinds.append(FaultKind(f"kill-{node}", nan, "", nan, nan, stops[node], False, f"SIGKILL the {node} node"))
        kinds.append(FaultKind(f"restart-{node}", nan, "", nan, nan, stops[node], False,
                               f"SIGKILL the {node} node and start it again"))
    return {k.name: k for k in kinds}


KINDS: dict[str, FaultKind] = _kinds()


@dataclass(frozen=True)
class Fault:
    """One fault to inject: its kind and value."""

    kind: FaultKind
    value: float

    @property
    def label(self) -> str:
        """``name`` or ``name:value`` (as parsed)."""
        return self.kind.name if math.isnan(self.value) else f"{self.kind.name}:{self.value:g}"

    @property
    def node(self) -> str:
        """The node a kill / restart fault acts on ('' for the others)."""
        return self.kind.name.split("-", 1)[1] if self.kind.name.startswith(("kill-", "restart-")) else ""


def parse_faults(text: str) -> list[tuple[Fault, ...]]:
    """``--faults`` as a list of fault sets (comma-separated sets; ``+`` joins faults injected together).

    Raises:
        ValueError: an unknown name, a value where none is taken, a value out of range, an empty set.
    """
    sets = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise ValueError(f"--faults '{text}': an empty fault set")
        faults = []
        for part in item.split("+"):
            name, _, value_text = part.strip().partition(":")
            kind = KINDS.get(name)
            if kind is None:
                raise ValueError(f"--faults: unknown fault '{name}'; known: {', '.join(KINDS)}")
            if math.isnan(kind.default):
                if value_text:
                    raise ValueError(f"--faults: '{name}' takes no value, got '{value_text}'")
                value = math.nan
            else:
                try:
                    value = float(value_text) if value_text else kind.default
                except ValueError:
                    raise ValueError(f"--faults: '{part}': the value must be a number ({kind.unit})") from None
                if not kind.low <= value <= kind.high:
                    raise ValueError(f"--faults: '{part}': {name} must be in [{kind.low:g}, {kind.high:g}] {kind.unit}")
            faults.append(Fault(kind, value))
        if len({f.kind.name for f in faults}) != len(faults):
            raise ValueError(f"--faults: '{item}' names a fault twice")
        if sum(bool(f.node) for f in faults) > 1:
            raise ValueError(f"--faults: '{item}': at most one kill / restart per set")
        sets.append(tuple(faults))
    return sets


def set_label(faults: tuple[Fault, ...]) -> str:
    """The set's label, e.g. ``drop:0.5+ft-noise:1``."""
    return "+".join(f.label for f in faults)


def time_at_rest(t: np.ndarray, positions: np.ndarray, onset_s: float, speed_mps: float = REST_SPEED_MPS,
                 hold_s: float = REST_HOLD_S) -> float:
    """Seconds from ``onset_s`` until the probe comes to rest and stays so for ``hold_s`` (nan: never).

    Args:
        t: (n,) sample times (s), increasing.
        positions: (n, 3) probe positions (m).
        onset_s: the fault's onset (s).
        speed_mps: at rest below this speed (from 20 ms differences).
        hold_s: how long it must stay at rest.
    """
    t, positions = np.asarray(t, float), np.asarray(positions, float)
    keep = t >= onset_s
    t, positions = t[keep], positions[keep]
    if t.size < 3:
        return math.nan
    lag = max(1, int(np.searchsorted(t, t[0] + 0.02)))  # ~20 ms: the speed of a 250 Hz pose stream
    if lag >= t.size:
        return math.nan
    speed = np.linalg.norm(positions[lag:] - positions[:-lag], axis=1) / np.maximum(t[lag:] - t[:-lag], 1e-9)
    st = t[lag:]
    moving = speed >= speed_mps
    moving_t = np.append(st[moving], np.inf)
    next_move = moving_t[np.searchsorted(moving_t, st, side="right")]  # the first moving sample after each one
    rest = ~moving & (next_move > st + hold_s) & (st[-1] >= st + hold_s)  # still for hold_s from here, and seen
    return float(st[np.argmax(rest)] - onset_s) if rest.any() else math.nan


@dataclass(frozen=True)
class TrialChecks:
    """Whether one fault trial held the rules (module docstring)."""

    force_ok: bool
    stop_ok: bool
    reported: bool
    alive_after: bool

    @property
    def ok(self) -> bool:
        """Every rule held."""
        return self.force_ok and self.stop_ok and self.reported and self.alive_after

    def failures(self) -> list[str]:
        """The rules broken."""
        names = {"force_ok": "force limit", "stop_ok": "stop time", "reported": "unreported outcome",
                 "alive_after": "node left dead"}
        return [text for key, text in names.items() if not getattr(self, key)]


def check_trial(faults: tuple[Fault, ...], peak_force_n: float, hard_limit_n: float, stop_s: float, state: str,
                reason: str, alive_after: bool) -> TrialChecks:
    """Judge one fault trial.

    Args:
        faults: the fault set.
        peak_force_n: the largest true contact force of the scan (N).
        hard_limit_n: the controller's hard limit (N).
        stop_s: seconds from the onset until the probe was at rest (nan: never / not measured).
        state, reason: the scan's final state and reason.
        alive_after: every node ran after the trial.
    """
    spike = any(f.kind.spike for f in faults)
    force_ok = spike or not peak_force_n >= hard_limit_n  # nan (no reading: the sim died at once) passes
    bounds = [f.kind.stop_bound_s for f in faults if not math.isnan(f.kind.stop_bound_s)]
    stop_ok = not bounds or (math.isfinite(stop_s) and stop_s <= max(bounds))
    reported = state in ("centred", "failed") and (state == "centred" or reason not in ("", "none"))
    return TrialChecks(bool(force_ok), bool(stop_ok), bool(reported), bool(alive_after))


def fault_table(trials: list[dict]) -> list[dict]:
    """The fault table: per fault set, trials, successes, rules held, peak force, worst stop time, outcomes.

    Args:
        trials: fault trial dicts with ``fault``, ``success``, ``checks_ok``, ``peak_force_n``,
            ``stop_s``, ``navigator_state`` and ``reason``.
    """
    rows = []
    for label in dict.fromkeys(t["fault"] for t in trials):
        mine = [t for t in trials if t["fault"] == label]
        stops = [t["stop_s"] for t in mine if t["stop_s"] is not None and math.isfinite(t["stop_s"])]
        peaks = [t["peak_force_n"] for t in mine if t["peak_force_n"] is not None and math.isfinite(t["peak_force_n"])]
        outcomes: dict[str, int] = {}
        for t in mine:
            key = "centred" if t["success"] else (t["reason"] if t["reason"] != "none" else t["navigator_state"])
            outcomes[key] = outcomes.get(key, 0) + 1
        rows.append({"fault": label, "trials": len(mine), "successes": sum(bool(t["success"]) for t in mine),
                     "rules_held": sum(bool(t["checks_ok"]) for t in mine),
                     "peak_force_n": max(peaks) if peaks else math.nan,
                     "worst_stop_s": max(stops) if stops else math.nan,
                     "outcomes": ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))})
    return rows


def fault_table_markdown(rows: list[dict], hard_limit_n: float) -> str:
    """The fault table as markdown."""
    def number(v: float, fmt: str) -> str:
        return "-" if v is None or not math.isfinite(v) else format(v, fmt)

    lines = [f"| fault | trials | successes | rules held | peak force (N; limit {hard_limit_n:g}) | worst stop (s) "
             "| outcomes |", "|:--|--:|--:|--:|--:|--:|:--|"]
    for r in rows:
        lines.append(f"| {r['fault']} | {r['trials']} | {r['successes']} | {r['rules_held']} | "
                     f"{number(r['peak_force_n'], '.1f')} | {number(r['worst_stop_s'], '.2f')} | {r['outcomes']} |")
    return "\n".join(lines)
