"""Maximum-likelihood duration (time scaling) of a partly observed movement (Dermy et al.).

Observations at times t_1..t_k (s, since the start) of a movement of unknown duration T sit at
phases z_i = t_i / T. The estimate is
    T* = argmax_T  log p(y_1..y_k | z = t / T)
over T in [max(T_lo, t_k), T_hi]: a grid search, then a bounded scalar refinement (Brent) in the
bracket around the best grid point.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.optimize

from .validation import positive_int, positive_scalar


def maximum_likelihood_duration(
    log_likelihood: Callable[[np.ndarray], float],
    times: np.ndarray,
    duration_range: tuple[float, float],
    n_grid: int = 41,
) -> float:
    """The duration T (s) maximising ``log_likelihood(times / T)``.

    Args:
        log_likelihood: maps phases (k,) in [0, 1] to the log-likelihood of the fixed
            observations.
        times: checked (k,) observation times (s), >= 0.
        duration_range: (T_lo, T_hi) s, 0 < T_lo <= T_hi. The lower end is raised to the last
            observation time (no phase may exceed 1).
        n_grid: grid points before the bounded refinement (>= 3).

    Returns:
        T* in [max(T_lo, t_k), T_hi].

    Raises:
        ValueError: the last observation time is beyond T_hi (no plausible duration).
    """
    n_grid = positive_int(n_grid, "n_grid", minimum=3)
    low = positive_scalar(duration_range[0], "duration_range[0]")
    high = positive_scalar(duration_range[1], "duration_range[1]")
    if low > high:
        raise ValueError(f"duration_range must be increasing, got ({low}, {high})")
    last = float(np.max(times))
    if last > high:
        raise ValueError(
            f"observation time {last:g} s is beyond the longest plausible duration {high:g} s "
            "(widen duration_range if the movement may be slower than every demonstration)"
        )
    low = max(low, last)
    if low == high:
        return low

    def cost(duration: float) -> float:
        return -log_likelihood(times / duration)  # <= 1 since duration >= max(times)

    grid = np.linspace(low, high, n_grid)
    costs = np.array([cost(duration) for duration in grid])
    best = int(np.argmin(costs))
    bracket = (grid[max(best - 1, 0)], grid[min(best + 1, n_grid - 1)])
    result = scipy.optimize.minimize_scalar(
        cost, bounds=bracket, method="bounded", options={"xatol": 1e-6 * (high - low)}
    )
    return float(result.x) if result.fun <= costs[best] else float(grid[best])
