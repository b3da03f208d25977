"""Benchmark of us_promp_core against movement_primitives' ProMP (plain script, prints a table).

Data: 50 demonstrations, 10 dimensions (4 observed, 6 unobserved), 200 samples each, 20 basis
functions per dimension, the movement_primitives basis width (overlap 0.7) and ridge 1e-6 for
both libraries. movement_primitives has no closed-form distribution fit (``imitate`` is EM), so
its "fit" is ``weights`` per demo plus the sample mean and covariance, as ours. Its conditioning
is ``condition_position`` on a full state (single agent); ours on the 4 observed dimensions.
Targets on the 2-core machine: fit <= 50 ms, one update + 200-phase prediction <= 1 ms (median).
The prediction grid is the same every repetition (as in a control loop, where the basis of the
grid is cached); one row uses a new grid each time for comparison.

Run: scripts/bench promp. BLAS runs single-threaded unless OPENBLAS_NUM_THREADS is already set:
on this shared 2-core machine multi-threaded OpenBLAS makes these small products many times
slower whenever other jobs run (export OPENBLAS_NUM_THREADS=2 to measure that).
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
from movement_primitives.promp import ProMP  # noqa: E402

from us_promp_core import IntervalIProMP, IProMP  # noqa: E402

N_DEMOS, N_DIMS, N_OBSERVED, N_SAMPLES, N_BASIS = 50, 10, 4, 200, 20
RIDGE, NOISE = 1e-6, 1e-4
PHASES = np.linspace(0.0, 1.0, 200)


def make_demos(rng: np.random.Generator) -> list[np.ndarray]:
    """Smooth random movements sharing latent factors across dimensions, (200, 10) each."""
    z = np.linspace(0.0, 1.0, N_SAMPLES)
    shapes = np.stack([np.sin((d + 1) * np.pi * z / 2) for d in range(N_DIMS)], axis=1)
    mixing = rng.normal(size=(3, N_DIMS))
    demos = []
    for _ in range(N_DEMOS):
        latent = rng.normal(size=3)
        demos.append(shapes * (1.0 + latent @ mixing * 0.2) + rng.normal(0, 0.01, (N_SAMPLES, N_DIMS)))
    return demos


def timings(run: Callable[[int], object], reps: int) -> tuple[float, float, float]:
    """(median, p90) wall time and median process CPU time, in ms, of ``run(rep)`` over ``reps``
    repetitions (after 3 warm-ups). CPU time shows the cost when other jobs share the cores."""
    for rep in range(3):
        run(rep)
    wall, cpu = np.empty(reps), np.empty(reps)
    for rep in range(reps):
        start, start_cpu = time.perf_counter(), time.process_time()
        run(rep)
        wall[rep], cpu[rep] = time.perf_counter() - start, time.process_time() - start_cpu
    return float(np.median(wall) * 1e3), float(np.percentile(wall, 90) * 1e3), float(np.median(cpu) * 1e3)


def mp_width(n_basis: int, overlap: float = 0.7) -> float:
    """Our width (phase std) equal to movement_primitives' h = -1 / (8 N^2 ln overlap)."""
    return float(np.sqrt(-1.0 / (8.0 * n_basis**2 * np.log(overlap))))


def main() -> None:
    rng = np.random.default_rng(0)
    demos = make_demos(rng)
    observed = list(range(N_OBSERVED))
    width = mp_width(N_BASIS)
    times = [np.linspace(0.0, 1.0, N_SAMPLES) for _ in demos]

    def fit_ours(_: int) -> IProMP:
        return IProMP(n_basis=N_BASIS, width=width, ridge=RIDGE).fit(demos, observed)

    def fit_interval(_: int) -> IntervalIProMP:
        return IntervalIProMP(n_basis=N_BASIS, upper_width=1.5 * width, lower_width=width).fit(demos, observed)

    def fit_mp(_: int) -> ProMP:
        model = ProMP(n_dims=N_DIMS, n_weights_per_dim=N_BASIS)
        weights = np.array([model.weights(t.copy(), d, lmbda=RIDGE) for t, d in zip(times, demos)])
        return model.from_weight_distribution(weights.mean(axis=0), np.cov(weights, rowvar=False))

    ours, interval, theirs = fit_ours(0), fit_interval(0), fit_mp(0)
    probe_phases = rng.uniform(0.0, 1.0, 1000)
    probe_values = rng.normal(0.0, 0.5, (1000, N_DIMS))

    def update_interval(rep: int) -> np.ndarray:
        post = interval.condition(probe_phases[rep : rep + 1], probe_values[rep : rep + 1, :N_OBSERVED], NOISE)
        return post.mean_trajectory(PHASES)

    fresh_grids = [np.sort(rng.uniform(0.0, 1.0, 200)) for _ in range(1000)]

    def update_interval_fresh(rep: int) -> np.ndarray:
        post = interval.condition(probe_phases[rep : rep + 1], probe_values[rep : rep + 1, :N_OBSERVED], NOISE)
        return post.mean_trajectory(fresh_grids[rep])

    def update_ours(rep: int) -> np.ndarray:
        post = ours.condition(probe_phases[rep : rep + 1], probe_values[rep : rep + 1, :N_OBSERVED], NOISE)
        return post.mean_trajectory(PHASES)

    def update_mp(rep: int) -> np.ndarray:
        post = theirs.condition_position(probe_values[rep], y_cov=NOISE * np.eye(N_DIMS), t=probe_phases[rep])
        return post.mean_trajectory(PHASES.copy())

    seen = 50
    seen_times = np.arange(seen) * 0.05
    seen_values = demos[0][:seen, :N_OBSERVED]

    def batch_interval(_: int) -> IntervalIProMP:
        return interval.condition(seen_times / 9.95, seen_values, NOISE)

    def estimate_interval(_: int) -> float:
        return interval.estimate_duration(seen_times, seen_values, NOISE, duration_range=(5.0, 15.0))

    def covariance_interval(_: int) -> np.ndarray:
        return interval.covariance_trajectory(PHASES)

    rows = [
        ("fit, 50 demos x 200 samples x 10 dims, N = 20", "IProMP", fit_ours, 30, "<= 50"),
        ("", "IntervalIProMP", fit_interval, 30, "<= 50"),
        ("", "movement_primitives ProMP", fit_mp, 5, ""),
        ("1 observation update + mean of 200 phases", "IntervalIProMP", update_interval, 500, "<= 1"),
        ("", "IntervalIProMP, new 200-phase grid every time (no basis cache)", update_interval_fresh, 500, ""),
        ("", "IProMP", update_ours, 500, "<= 1"),
        ("", "movement_primitives ProMP", update_mp, 100, ""),
        ("50 observations, one at a time (alpha adapts)", "IntervalIProMP", batch_interval, 20, ""),
        ("ML duration from 50 observations (41-grid + Brent)", "IntervalIProMP", estimate_interval, 20, ""),
        ("covariance_trajectory, 200 phases (200 x 10 x 10)", "IntervalIProMP", covariance_interval, 50, ""),
    ]
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, "
          f"cpus={os.cpu_count()}, load average {os.getloadavg()[0]:.2f}")
    print()
    print("| operation | model | median (ms) | p90 (ms) | CPU median (ms) | reps | target (ms) |")
    print("|---|---|---:|---:|---:|---:|---|")
    for operation, model, run, reps, target in rows:
        median, p90, cpu = timings(run, reps)
        print(f"| {operation} | {model} | {median:.3f} | {p90:.3f} | {cpu:.3f} | {reps} | {target} |")


if __name__ == "__main__":
    main()
