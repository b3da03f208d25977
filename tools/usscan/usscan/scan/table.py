"""The paper's Table I for our system (ROS-free): success rates per method over the first trials.

The paper reports, for each method, the success rate over the first 9, 12 and 15 placements. We
give the same groups (placements in the order of the scenario file) and all trials, the last with
a 95 % Wilson score interval (good for small n and rates near 0 or 1, unlike the normal one).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

GROUPS = (9, 12, 15)
Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a binomial rate; (nan, nan) for no trials.

    Args:
        successes: the successes.
        trials: the trials.
        z: the normal quantile (default: 95 %).

    Returns:
        (low, high), clipped to [0, 1].

    Raises:
        ValueError: successes outside [0, trials].
    """
    if not 0 <= successes <= trials:
        raise ValueError(f"{successes} successes of {trials} trials")
    if trials == 0:
        return math.nan, math.nan
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Rate:
    """Successes of trials (rate = successes / trials)."""

    successes: int
    trials: int

    @property
    def rate(self) -> float:
        """successes / trials (nan for none)."""
        return self.successes / self.trials if self.trials else math.nan

    def text(self) -> str:
        """'k/n (r %)'."""
        return f"{self.successes}/{self.trials} ({100 * self.rate:.0f} %)" if self.trials else "-"


@dataclass(frozen=True)
class TableRow:
    """One method: the rate over the first 9, 12, 15 trials (None when there are fewer) and all."""

    method: str
    groups: dict[int, Rate | None]
    all: Rate
    interval: tuple[float, float]


def table_one(trials: Sequence[dict], methods: Sequence[str], groups: Sequence[int] = GROUPS) -> list[TableRow]:
    """Table I rows.

    Args:
        trials: result dicts with ``method`` and ``success``, in scenario order.
        methods: the methods, one row each.
        groups: the numbers of first placements a column counts (None when fewer trials).

    Returns:
        One row per method: the rate per group, over all trials, and its Wilson interval.
    """
    rows = []
    for method in methods:
        outcomes = [bool(t["success"]) for t in trials if t["method"] == method]
        by_group = {n: Rate(sum(outcomes[:n]), n) if len(outcomes) >= n else None for n in groups}
        everything = Rate(sum(outcomes), len(outcomes))
        rows.append(TableRow(method, by_group, everything, wilson_interval(everything.successes, everything.trials)))
    return rows


def table_markdown(rows: Sequence[TableRow]) -> str:
    """Table I as markdown."""
    groups = list(rows[0].groups) if rows else list(GROUPS)
    head = "| method | " + " | ".join(f"first {n}" for n in groups) + " | all | 95 % interval (Wilson) |"
    lines = [head, "|:--|" + "--:|" * (len(groups) + 2)]
    for row in rows:
        cells = [row.groups[n].text() if row.groups[n] is not None else "-" for n in groups]
        low, high = row.interval
        interval = f"{100 * low:.0f}-{100 * high:.0f} %" if row.all.trials else "-"
        lines.append(f"| {row.method} | " + " | ".join(cells) + f" | {row.all.text()} | {interval} |")
    return "\n".join(lines)


def table_json(rows: Sequence[TableRow]) -> list[dict]:
    """Table I as JSON-ready dicts."""
    return [{"method": r.method,
             "groups": {str(n): (None if g is None else {"successes": g.successes, "trials": g.trials, "rate": g.rate})
                        for n, g in r.groups.items()},
             "all": {"successes": r.all.successes, "trials": r.all.trials, "rate": r.all.rate},
             "wilson95": list(r.interval)} for r in rows]
