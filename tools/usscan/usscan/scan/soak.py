"""The soak run's core (ROS-free): RSS per process, the soak's sim clock, growth statistics, the verdict, the plot.

``usscan soak`` (`usscan.soak_cmd`) runs back-to-back scans on one start of the scan graph and samples
the resident set size (``VmRSS`` of ``/proc/PID/status``, MiB = 2**20 bytes) of every node and of
itself every few wall seconds, each sample placed on the soak's sim clock (the sim time scanned so
far, `SoakClock`).

The bound (`BOUND_MIB`, `WARMUP_S`): after the first 5 minutes of sim time (warm-up), no process may
grow by more than 20 MiB over the rest of the run, by either of two measures: the mean of its last
2 sim minutes of samples minus the mean of its first 2 minutes after the warm-up (`WINDOW_S`), and
the least-squares slope over all samples after the warm-up times their span. Why these numbers:

- warm-up: the first trials of each method load its model into the navigator, torch's CPU
  allocator, the confidence solver's buffers and Python's caches grow to their working set, and
  glibc's arenas settle; 5 of the 30 minutes cover every method of a mixed run several times;
- 20 MiB over the remaining 25 minutes (48 MiB per hour, about 0.4 GiB over an 8-hour clinical day
  per process: the most a node of a robot PC may take on in a day without a restart). It catches
  every leak per message or per control cycle (one 64 KiB image per 30 Hz frame is about 2.7 GiB,
  one 1 KiB message per frame about 44 MiB, 500 bytes per 250 Hz cycle about 180 MiB over 25
  minutes) and a per-trial leak of 0.25 MiB or more (some 80 trials after the warm-up); it tolerates
  the allocator's drift of a few MiB (freed arrays that glibc keeps mapped, a new arena).
  Both measures, so that neither one step in the middle (the slope) nor noise in a window decides
  alone; the same absolute bound holds for longer runs, which makes them stricter.

A run with less than `MIN_SPAN_S` of sim time after the warm-up (or fewer than `MIN_SAMPLES`
samples of a process) is ``inconclusive``: too short to tell a leak from the allocator. For runs
shorter than 30 minutes the warm-up is at most `WARMUP_FRACTION` of the run.
"""
from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

BOUND_MIB = 20.0  # the most a process may grow after the warm-up (MiB, module docstring)
WARMUP_S = 300.0  # sim s of warm-up left out of the growth statistics
WARMUP_FRACTION = 1.0 / 6.0  # of the run's sim time, when that is shorter than 6 x WARMUP_S
WINDOW_S = 120.0  # sim s of the first and last windows after the warm-up
MIN_SPAN_S = 600.0  # sim s after the warm-up a verdict needs
MIN_SAMPLES = 10  # samples of each process after the warm-up a verdict needs
_KIB_PER_MIB = 1024.0


def rss_mib(pid: int, proc: Path = Path("/proc")) -> float | None:
    """The resident set size (``VmRSS``) of process ``pid`` in MiB; None when it is gone (or a zombie).

    Args:
        pid: the process id.
        proc: the proc file system's mount point.

    Returns:
        MiB (2**20 bytes), or None when the process (or its ``VmRSS`` line) does not exist.
    """
    try:
        text = (proc / str(pid) / "status").read_text()
    except (OSError, ValueError):  # ENOENT / ESRCH for a vanished process, EACCES
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            value, unit = line.split()[1:3]
            if unit != "kB":
                raise ValueError(f"/proc/{pid}/status: VmRSS in '{unit}', not kB")
            return int(value) / _KIB_PER_MIB
    return None  # a zombie has no VmRSS


@dataclass
class SoakSample:
    """One sample: when, and the RSS of each process.

    Attributes:
        wall_s: wall-clock seconds since the soak began.
        sim_s: the soak's sim time at the sample (s, `SoakClock`).
        rss_mib: process label -> RSS (MiB), None for a process that was gone.
    """

    wall_s: float
    sim_s: float
    rss_mib: dict[str, float | None]


class SoakClock:
    """The sim time scanned so far (s), from the sim clock, which starts each placement at the next
    whole multiple of ``grid_s`` (`usscan.scan.graph.RESET_CLOCK_GRID_S`); read from any thread.

    A trial counts the sim time its placement ran (from the reset: the settling, the scan and the
    moments until the session had its outcome). Between trials (the sim clock still on the
    finished placement) the clock stays at the trials done; during one it adds the sim time since
    that placement's reset.

    Args:
        grid_s: the sim clock's grid at resets (s); every placement lasts less than that.
        start_raw_s: the sim clock when the soak begins (the start-up placement, not counted).
    """

    def __init__(self, grid_s: float, start_raw_s: float) -> None:
        if not grid_s > 0:
            raise ValueError("grid_s must be > 0")
        self.grid_s = grid_s
        self.done_s = 0.0  # the sim time of the trials done (s)
        self._cell = math.floor(start_raw_s / grid_s)  # the grid cell of the last finished placement
        self._lock = threading.Lock()

    def _split(self, raw_s: float) -> tuple[int, float]:
        cell, elapsed = divmod(raw_s, self.grid_s)
        return math.floor(cell), elapsed

    def now(self, raw_s: float) -> float:
        """The soak's sim time (s) at the sim clock reading ``raw_s`` (s)."""
        with self._lock:
            cell, elapsed = self._split(raw_s)
            return self.done_s + (elapsed if cell != self._cell else 0.0)

    def trial_done(self, raw_s: float) -> float:
        """Count the trial whose placement the sim clock reads ``raw_s`` (s) at its end.

        Returns:
            The trial's sim time (s): that placement's, since its reset.

        Raises:
            ValueError: the sim clock is still on the placement of the trial before (no reset).
        """
        with self._lock:
            cell, elapsed = self._split(raw_s)
            if cell == self._cell:
                raise ValueError(f"sim clock {raw_s:.3f} s: still on the placement of the trial before")
            self._cell = cell
            self.done_s += elapsed
            return elapsed


class Sampler:
    """Samples the RSS of processes every ``period_s`` wall seconds on a background thread.

    Args:
        processes: returns label -> pid of the processes to sample (called at each sample).
        sim_now: returns the soak's sim time (s, `SoakClock.now` of the sim clock).
        period_s: wall seconds between samples.
        clock: the wall clock (s).
    """

    def __init__(self, processes: Callable[[], Mapping[str, int]], sim_now: Callable[[], float], period_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.processes, self.sim_now, self.period_s, self.clock = processes, sim_now, period_s, clock
        self.began = clock()
        self._samples: list[SoakSample] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak_sampler", daemon=True)

    def sample(self) -> SoakSample:
        """Take one sample now (also from the caller's thread) and keep it."""
        sample = SoakSample(self.clock() - self.began, float(self.sim_now()),
                            {label: rss_mib(pid) for label, pid in self.processes().items()})
        with self._lock:
            self._samples.append(sample)
        return sample

    @property
    def samples(self) -> list[SoakSample]:
        """A copy of the samples so far."""
        with self._lock:
            return list(self._samples)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def start(self) -> Sampler:
        """Take a first sample, then sample on the thread."""
        self.sample()
        self._thread.start()
        return self

    def stop(self, last_sample: bool = True) -> None:
        """Stop the thread (after a sample in progress) and, with ``last_sample``, take a last sample."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        if last_sample:
            self.sample()


def warmup_s(total_sim_s: float) -> float:
    """The warm-up (sim s) for a run of ``total_sim_s``: `WARMUP_S`, at most `WARMUP_FRACTION` of the run."""
    return min(WARMUP_S, WARMUP_FRACTION * max(0.0, total_sim_s))


@dataclass
class NodeGrowth:
    """The RSS of one process over the run (MiB; sim time in s).

    Attributes:
        label: the process (a node's label, or ``usscan``).
        samples: samples with a value; ``after_warmup``: of them, after the warm-up.
        first_mib, last_mib, peak_mib: the first, last and largest sample.
        warm_first_mib, warm_last_mib: the means of the first and last `WINDOW_S` after the warm-up.
        growth_mib: ``warm_last_mib - warm_first_mib``.
        slope_mib_per_h: the least-squares slope after the warm-up (MiB per hour of sim time).
        fit_growth_mib: the slope times the span after the warm-up.
        span_s: sim time from the first to the last sample after the warm-up.
        missing: samples where the process was gone.
    """

    label: str
    samples: int
    after_warmup: int
    first_mib: float
    last_mib: float
    peak_mib: float
    warm_first_mib: float
    warm_last_mib: float
    growth_mib: float
    slope_mib_per_h: float
    fit_growth_mib: float
    span_s: float
    missing: int


def slope_per_hour(sim_s: np.ndarray, values: np.ndarray) -> float:
    """The least-squares slope of ``values`` against ``sim_s`` (s), per hour; nan for fewer than 2 distinct times."""
    sim_s, values = np.asarray(sim_s, float), np.asarray(values, float)
    if sim_s.size < 2 or np.ptp(sim_s) <= 0:
        return math.nan
    return float(np.polyfit(sim_s / 3600.0, values, 1)[0])


def node_growth(label: str, samples: Sequence[SoakSample], warmup: float, window_s: float = WINDOW_S) -> NodeGrowth:
    """The growth statistics of process ``label`` (`NodeGrowth`).

    Args:
        label: the process.
        samples: the soak's samples, in time order.
        warmup: sim s left out of the growth measures.
        window_s: the first and last windows (sim s), at most a quarter of the span after the warm-up; each
            holds at least 3 samples when there are.

    Returns:
        The statistics (nan where there are too few samples).
    """
    pairs = [(s.sim_s, s.rss_mib.get(label)) for s in samples]
    present = np.array([(t, v) for t, v in pairs if v is not None], float).reshape(-1, 2)
    missing = sum(v is None for _, v in pairs)
    nan = math.nan
    if not len(present):
        return NodeGrowth(label, 0, 0, nan, nan, nan, nan, nan, nan, nan, nan, 0.0, missing)
    after = present[present[:, 0] >= warmup]
    t, v = after[:, 0], after[:, 1]
    if len(after):
        window_s = min(window_s, (t[-1] - t[0]) / 4.0)
        first = v[t <= t[0] + window_s] if np.sum(t <= t[0] + window_s) >= 3 else v[:3]
        last = v[t >= t[-1] - window_s] if np.sum(t >= t[-1] - window_s) >= 3 else v[-3:]
        warm_first, warm_last, span = float(np.mean(first)), float(np.mean(last)), float(t[-1] - t[0])
    else:
        warm_first = warm_last = nan
        span = 0.0
    slope = slope_per_hour(t, v)
    return NodeGrowth(label, len(present), len(after), float(present[0, 1]), float(present[-1, 1]),
                      float(present[:, 1].max()), warm_first, warm_last, warm_last - warm_first, slope,
                      slope * span / 3600.0 if math.isfinite(slope) else nan, span, missing)


def growth_table(samples: Sequence[SoakSample], warmup: float, window_s: float = WINDOW_S) -> list[NodeGrowth]:
    """`node_growth` of every process that appears in ``samples``, in order of first appearance."""
    labels: dict[str, None] = {}
    for s in samples:
        labels.update(dict.fromkeys(s.rss_mib))
    return [node_growth(label, samples, warmup, window_s) for label in labels]


@dataclass
class Verdict:
    """``pass``, ``fail`` or ``inconclusive``, with the reasons (one line each)."""

    status: str
    reasons: list[str] = field(default_factory=list)


def verdict(table: Sequence[NodeGrowth], bound_mib: float = BOUND_MIB, min_span_s: float = MIN_SPAN_S,
            min_samples: int = MIN_SAMPLES) -> Verdict:
    """The soak's verdict on the bound (module docstring).

    Args:
        table: the growth statistics of every process.
        bound_mib: the most a process may grow after the warm-up, by either measure (MiB).
        min_span_s: sim s after the warm-up each process needs for a verdict.
        min_samples: samples after the warm-up each process needs.

    Returns:
        ``fail`` when a process grew beyond the bound or vanished; else ``inconclusive`` when one has
        too short a record; else ``pass``.
    """
    if not table:
        return Verdict("inconclusive", ["no samples"])
    failed, short = [], []
    for g in table:
        if g.missing:
            failed.append(f"{g.label}: gone in {g.missing} of {g.samples + g.missing} samples")
        grew = [f"{name} {value:+.1f} MiB" for name, value in (("window means", g.growth_mib),
                                                               ("fit", g.fit_growth_mib))
                if math.isfinite(value) and value > bound_mib]
        if grew:
            failed.append(f"{g.label}: grew {', '.join(grew)} after the warm-up (bound {bound_mib:g} MiB)")
        if g.after_warmup < min_samples or g.span_s < min_span_s:
            short.append(f"{g.label}: {g.after_warmup} samples over {g.span_s / 60:.1f} sim min after the warm-up "
                         f"(a verdict needs {min_samples} over {min_span_s / 60:g})")
    if failed:
        return Verdict("fail", failed)
    if short:
        return Verdict("inconclusive", short)
    return Verdict("pass", [f"every process within {bound_mib:g} MiB after the warm-up"])


def quantiles_ms(values_s: Sequence[float]) -> tuple[float, float]:
    """(p50, p95) in ms of the finite values (s); nan for none."""
    v = np.asarray(values_s, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return math.nan, math.nan
    p50, p95 = np.percentile(v, [50, 95]) * 1e3
    return float(p50), float(p95)


def trend(trials: Sequence[Mapping], key: str, warmup: float, window_s: float = 300.0) -> dict[str, tuple[float, float]]:
    """Per method, the median of the trials' ``key`` in the first and in the last ``window_s`` of sim time
    after the warm-up (by each trial's ``sim_end_s``); nan for an empty window.

    Args:
        trials: per-trial dicts with ``method``, ``sim_end_s`` and ``key``.
        key: e.g. ``compute_p50_ms``.
        warmup: the warm-up (sim s).
        window_s: the windows (sim s).

    Returns:
        method -> (first median, last median).
    """
    out: dict[str, tuple[float, float]] = {}
    for method in dict.fromkeys(str(t["method"]) for t in trials):
        mine = [(float(t["sim_end_s"]), float(t[key])) for t in trials
                if t["method"] == method and float(t["sim_end_s"]) >= warmup and t[key] is not None
                and math.isfinite(float(t[key]))]
        if not mine:
            out[method] = (math.nan, math.nan)
            continue
        ends = np.array([e for e, _ in mine])
        values = np.array([v for _, v in mine])
        first, last = values[ends <= ends.min() + window_s], values[ends >= ends.max() - window_s]
        out[method] = (float(np.median(first)), float(np.median(last)))
    return out


def growth_markdown(table: Sequence[NodeGrowth]) -> str:
    """The growth table as Markdown."""
    lines = ["| process | samples (after warm-up) | first (MiB) | last (MiB) | peak (MiB) | first window after "
             "warm-up (MiB) | last window (MiB) | growth (MiB) | slope (MiB / sim h) | fit x span (MiB) | gone |",
             "|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
    for g in table:
        lines.append(f"| {g.label} | {g.samples} ({g.after_warmup}) | {g.first_mib:.1f} | {g.last_mib:.1f} | "
                     f"{g.peak_mib:.1f} | {g.warm_first_mib:.1f} | {g.warm_last_mib:.1f} | {g.growth_mib:+.1f} | "
                     f"{g.slope_mib_per_h:+.1f} | {g.fit_growth_mib:+.1f} | {g.missing} |")
    return "\n".join(lines)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_soak(path: Path, samples: Sequence[SoakSample], trials: Sequence[Mapping], warmup: float,
              bound_mib: float = BOUND_MIB) -> None:
    """The soak figure, against sim time: RSS per process, absolute and relative to its first window
    after the warm-up (with the bound); each trial's image-to-target latency (p50, p95), the navigator's
    compute per image (p50, p95) and the graph's pace (wall s per sim s).

    Args:
        path: the PNG to write.
        samples: the samples.
        trials: per-trial dicts with ``sim_end_s``, ``method``, ``latency_p50_ms``, ``latency_p95_ms``,
            ``compute_p50_ms``, ``compute_p95_ms``, ``wall_per_sim``.
        warmup: the warm-up (sim s), shaded.
        bound_mib: the bound, drawn above each process's first window after the warm-up.
    """
    from .report import COLOURS

    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(10, 15), sharex=True)
    absolute, relative, latency, compute, pace = axes
    for g in growth_table(samples, warmup):
        kept = [(s.sim_s, s.rss_mib[g.label]) for s in samples if s.rss_mib.get(g.label) is not None]
        if not kept:
            continue
        t, v = np.array(kept, float).T
        line, = absolute.plot(t / 60.0, v, lw=1.0, label=g.label)
        if math.isfinite(g.warm_first_mib):
            relative.plot(t / 60.0, v - g.warm_first_mib, lw=1.0, color=line.get_color(), label=g.label)
    relative.axhline(bound_mib, color="r", ls="--", lw=0.8, label=f"bound (+{bound_mib:g} MiB)")
    relative.axhline(0.0, color="k", lw=0.5)
    absolute.set(ylabel="RSS (MiB)", title="resident set size per process (VmRSS)")
    relative.set(ylabel="MiB", title="RSS minus its first window after the warm-up")
    for ax in (absolute, relative):
        ax.legend(fontsize=7, ncol=4, loc="best")
    markers = {"iprompt": "o", "interval": "s", "servo": "^"}
    methods = sorted({str(t["method"]) for t in trials})
    panels = ((latency, ("latency_p50_ms", "latency_p95_ms"), "ms",
               "image-to-target latency per trial (navigator, sim clock)"),
              (compute, ("compute_p50_ms", "compute_p95_ms"), "ms",
               "navigator compute per image, per trial (wall clock)"),
              (pace, ("wall_per_sim",), "wall s / sim s", "the graph's pace per trial (lockstep; machine load)"))
    for ax, keys, unit, title in panels:
        for method in methods:
            mine = [t for t in trials if t["method"] == method]
            x = np.array([t["sim_end_s"] for t in mine], float) / 60.0
            colour = COLOURS.get(method, "k")
            for key in keys:
                y = np.array([np.nan if t.get(key) is None else t[key] for t in mine], float)
                hollow = key.endswith("p50_ms")
                ax.plot(x, y, markers.get(method, "o"), ms=4, color=colour, mfc="none" if hollow else colour,
                        label=f"{method} {key.split('_')[1] if len(keys) > 1 else ''}".strip())
        ax.set(ylabel=unit, title=title)
        if trials:
            ax.legend(fontsize=7, ncol=3, loc="best")
    for ax in axes:
        ax.axvspan(0, warmup / 60.0, color="0.9", zorder=0)
        ax.grid(alpha=0.3)
    compute.set_yscale("log")
    pace.set(xlabel="sim time scanned (min); shaded: warm-up")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def samples_json(samples: Sequence[SoakSample]) -> list[dict]:
    """The samples as JSON-ready dicts (RSS rounded to 1 KiB)."""
    return [{"wall_s": round(s.wall_s, 3), "sim_s": round(s.sim_s, 3),
             "rss_mib": {k: (None if v is None else round(v, 3)) for k, v in s.rss_mib.items()}} for s in samples]


def samples_from_json(rows: Sequence[Mapping]) -> list[SoakSample]:
    """`SoakSample` from `samples_json`'s dicts."""
    return [SoakSample(float(r["wall_s"]), float(r["sim_s"]), dict(r["rss_mib"])) for r in rows]


def growth_json(table: Sequence[NodeGrowth]) -> list[dict]:
    """The growth table as JSON-ready dicts (nan as None)."""
    return [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(g).items()}
            for g in table]


def dumps(doc: Mapping) -> str:
    """JSON text of ``doc`` with nan / inf as null."""
    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, Mapping):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(doc), indent=1) + "\n"
