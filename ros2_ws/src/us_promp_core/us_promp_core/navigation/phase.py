"""Online phase: condition on each new observation with the movement's duration estimated as it goes.

At reproduction the duration T of the movement is unknown. After each new observation (time t_k
since the start of the movement, s; the observed features y_k) the tracker

1. estimates T by maximum likelihood of all observations so far under the prior
   (`estimate_duration`, Dermy et al.; the search range is the demonstrations' range widened by
   ``duration_margin`` on both sides and never below t_k, so the phase t / T stays in [0, 1]).
   The first ``global_observations`` search that whole range (41 grid points, then refined);
   later ones search only within a factor ``local_factor`` of the current estimate on
   ``local_grid`` points (the estimate moves little from one observation to the next, and the
   likelihood evaluations are almost all of the tracker's cost: this makes it about 3 times
   cheaper per image);
2. conditions: if T moved by less than ``rephase_tolerance`` (relative) from the duration the
   current posterior was built with, the posterior is conditioned on the new observation alone at
   z_k = t_k / T_used (for the interval model alpha takes one more adaptive step from where it
   was); otherwise the prior is conditioned on all observations at their new phases t_i / T
   (the phases of earlier observations change with T), which replays the alpha law over the same
   sequence. Either way alpha is carried across updates, never reset to alpha0 mid-scan.

Observations closer than ``min_spacing_s`` to the previous one are skipped (10 Hz by default:
neighbouring images at 30 Hz carry almost the same information and cost three times as much).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conditionable import ConditionableModel
from ..interval_promp import IntervalIProMP


@dataclass(frozen=True)
class PhaseConfig:
    """Tracker settings.

    Attributes:
        min_spacing_s: skip observations closer than this to the previous one (s).
        rephase_tolerance: re-condition from the prior when the duration moves by more (relative).
        duration_margin: widen the demonstrations' duration range by this fraction on both sides.
        global_observations: the first this many observations search the whole duration range.
        local_factor: later searches span [T / factor, T x factor] around the current estimate T.
        local_grid: grid points of a later search (before the bounded refinement).
    """

    min_spacing_s: float = 0.1
    rephase_tolerance: float = 0.05
    duration_margin: float = 0.5
    global_observations: int = 3
    local_factor: float = 1.25
    local_grid: int = 7

    def __post_init__(self) -> None:
        if not (self.min_spacing_s >= 0 and self.rephase_tolerance >= 0 and 0 <= self.duration_margin < 1
                and self.global_observations >= 1 and self.local_factor > 1 and self.local_grid >= 3):
            raise ValueError(f"invalid PhaseConfig {self}")


class PhaseTracker:
    """Duration estimate and posterior of one movement (module docstring).

    Args:
        prior: a fitted, unconditioned model (IProMP or IntervalIProMP).
        noise: observation-noise variance per observed dim (n_obs,), units^2.
        config: settings.
    """

    def __init__(self, prior: ConditionableModel, noise: np.ndarray, config: PhaseConfig = PhaseConfig()) -> None:
        if prior.n_observations:
            raise ValueError("the tracker needs the unconditioned model (prior())")
        self.prior = prior
        self.noise = np.asarray(noise, dtype=float)
        self.config = config
        low, high = float(prior.durations.min()), float(prior.durations.max())
        self._range = ((1.0 - config.duration_margin) * low, (1.0 + config.duration_margin) * high)
        self.model: ConditionableModel = prior
        self.duration = float(prior.mean_duration)
        self._used_duration = self.duration
        self._times: list[float] = []
        self._values: list[np.ndarray] = []

    @property
    def n_observations(self) -> int:
        """Observations conditioned on so far."""
        return len(self._times)

    @property
    def last_time(self) -> float | None:
        """Time of the newest conditioned observation (s), None before any."""
        return self._times[-1] if self._times else None

    def phase(self, t: float) -> float:
        """The phase of time ``t`` (s since the start) under the current duration, in [0, 1]."""
        return float(np.clip(t / self.duration, 0.0, 1.0))

    @property
    def alpha(self) -> np.ndarray:
        """The interval model's alpha (D,), or an empty array for an iProMP."""
        return np.array(self.model.alpha) if isinstance(self.model, IntervalIProMP) else np.zeros(0)

    def add(self, t: float, values: np.ndarray) -> bool:
        """Condition on the features ``values`` (n_obs,) seen at ``t`` (s since the start).

        Returns:
            False if the observation was skipped (too close to the previous one), else True.
        """
        if self._times and t - self._times[-1] < self.config.min_spacing_s - 1e-6:  # 1 us: clock rounding
            return False
        if self._times and t <= self._times[-1]:
            return False
        self._times.append(float(t))
        self._values.append(np.asarray(values, dtype=float))
        times, obs = np.array(self._times), np.array(self._values)
        low, high = self._range
        grid = 41
        if len(times) > self.config.global_observations:
            factor = self.config.local_factor
            low, high, grid = max(low, self.duration / factor), min(high, self.duration * factor), self.config.local_grid
        high = max(high, times[-1])
        low = min(max(low, times[-1]), high)
        duration = float(self.prior.estimate_duration(times, obs, self.noise, (low, high), n_grid=grid)) \
            if high > low else high
        self.duration = max(duration, times[-1])
        if self.model is self.prior or abs(self.duration - self._used_duration) > self.config.rephase_tolerance \
                * self._used_duration:
            self.model = self.prior.condition(times / self.duration, obs, self.noise)
            self._used_duration = self.duration
        else:
            z = min(times[-1] / self._used_duration, 1.0)
            self.model = self.model.condition([z], obs[-1:], self.noise)
        return True

    def mean(self, phases: np.ndarray) -> np.ndarray:
        """The posterior's crisp mean (len, D) at ``phases``."""
        return self.model.mean_trajectory(np.clip(phases, 0.0, 1.0))
