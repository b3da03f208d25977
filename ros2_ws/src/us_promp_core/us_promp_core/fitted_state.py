"""The state of one fitted iProMP, as frozen records, and its model-file entries.

DemoStatistics is what a fit learns (shared, read-only, by a model and its conditioned children);
ConditioningState is the current weight distribution with the observations that produced it.
Both hold read-only arrays. ``state_entries`` / ``read_state`` turn them into model-file arrays
and metadata fields and back, checking everything read.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import gaussian
from .model_file import ModelFileContent, ModelFileError
from .validation import dim_names_tuple, observed_dims_tuple


def frozen(array: np.ndarray) -> np.ndarray:
    """Mark ``array`` read-only and return it (no copy)."""
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class DemoStatistics:
    """What a fit learns from the demonstrations, shared by a model and its conditioned children.

    Args:
        observed_dims: the observed agent's dimensions, in the column order of ``values``.
        dim_names: names of the D dimensions.
        prior_mean: mean (P,) of p(w), P = D * N, weights dimension by dimension.
        prior_cov: covariance (P, P) of p(w), regularised.
        obs_noise_var: diagonal model noise Sigma_y (D,) (units^2): the mean squared ridge
            residual, floored.
        dim_variance: variance (D,) of each dimension over all samples of all demos (units^2).
        durations: demo durations (M,) (s).
    """

    observed_dims: tuple[int, ...]
    dim_names: tuple[str, ...]
    prior_mean: np.ndarray
    prior_cov: np.ndarray
    obs_noise_var: np.ndarray
    dim_variance: np.ndarray
    durations: np.ndarray

    @functools.cached_property
    def observed_index(self) -> slice | np.ndarray:
        """Index of the observed dims for gaussian.condition (a slice when consecutive)."""
        return gaussian.dims_index(np.asarray(self.observed_dims))

    @functools.cached_property
    def unobserved_dims(self) -> tuple[int, ...]:
        """The unobserved agent's dimensions, ascending."""
        return tuple(d for d in range(len(self.dim_names)) if d not in self.observed_dims)


@dataclass(frozen=True)
class ConditioningState:
    """The current weight distribution and the observations that produced it from the prior.

    Args:
        mean: current mu_w (P,).
        cov: current Sigma_w (P, P).
        phases: observation phases (k,) in [0, 1].
        values: observed values (k, n_observed), columns in the order of observed_dims.
        noises: observation noise covariances (k, n_observed, n_observed) (units^2).
        duration: duration (s) the last condition_on_times used to turn times into phases, None
            if phases were given.
    """

    mean: np.ndarray
    cov: np.ndarray
    phases: np.ndarray
    values: np.ndarray
    noises: np.ndarray
    duration: float | None

    @classmethod
    def prior(cls, stats: DemoStatistics) -> ConditioningState:
        """The unconditioned state of a fit.

        Args:
            stats: the fit.

        Returns:
            p(w) (the prior arrays, shared) and no observations.
        """
        n_observed = len(stats.observed_dims)
        return cls(
            mean=stats.prior_mean,
            cov=stats.prior_cov,
            phases=frozen(np.zeros(0)),
            values=frozen(np.zeros((0, n_observed))),
            noises=frozen(np.zeros((0, n_observed, n_observed))),
            duration=None,
        )


def state_entries(stats: DemoStatistics, state: ConditioningState) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Model-file entries of a fitted, possibly conditioned, iProMP.

    Args:
        stats: the fit.
        state: the current conditioning state.

    Returns:
        (metadata fields, arrays by name); read back by ``read_state``.
    """
    metadata = {
        "dim_names": list(stats.dim_names),
        "observed_dims": list(stats.observed_dims),
        "n_demos": int(stats.durations.size),
        "n_observations": int(state.phases.size),
        "duration": state.duration,
    }
    arrays = {
        "prior_mean": stats.prior_mean,
        "prior_cov": stats.prior_cov,
        "obs_noise_var": stats.obs_noise_var,
        "dim_variance": stats.dim_variance,
        "durations": stats.durations,
        "weight_mean": state.mean,
        "weight_cov": state.cov,
        "observed_phases": state.phases,
        "observed_values": state.values,
        "observation_noises": state.noises,
    }
    return metadata, arrays


def read_state(
    content: ModelFileContent, metadata: dict[str, Any], prefix: str, n_basis: int
) -> tuple[DemoStatistics, ConditioningState]:
    """Rebuild the state written by ``state_entries``, checking every field and array.

    Args:
        content: the file read.
        metadata: the model's metadata section.
        prefix: the prefix of the model's array names ("" or e.g. "upper.").
        n_basis: N of the model (fixes the weight count with the dimension names).

    Returns:
        (fit statistics, conditioning state), arrays read-only.

    Raises:
        ModelFileError: a field or array is missing, malformed or out of range.
    """
    try:
        names = content.field(metadata, "dim_names", list)
        dim_names = dim_names_tuple(names, len(names))
        observed = observed_dims_tuple(content.field(metadata, "observed_dims", list), len(dim_names))
    except ModelFileError:
        raise
    except ValueError as error:
        raise content.error(f"invalid model parameters: {error}") from None
    n_demos = content.field(metadata, "n_demos", int)
    n_obs_points = content.field(metadata, "n_observations", int)
    duration = metadata.get("duration")
    valid_number = isinstance(duration, (int, float)) and not isinstance(duration, bool)
    if duration is not None and not (valid_number and duration > 0):
        raise content.error(f"metadata field 'duration' must be null or > 0, got {duration!r}")
    n_dims, n_observed = len(dim_names), len(observed)
    n_weights = n_dims * n_basis

    def array(name: str, shape: tuple[int, ...]) -> np.ndarray:
        return content.array(prefix + name, shape)

    prior_cov = array("prior_cov", (n_weights, n_weights))
    weight_cov = array("weight_cov", (n_weights, n_weights))
    for name, cov in (("prior_cov", prior_cov), ("weight_cov", weight_cov)):
        if not np.allclose(cov, cov.T, rtol=1e-12, atol=0.0):
            raise content.error(f"array {prefix + name!r} is not symmetric")
    prior_cov, weight_cov = gaussian.symmetrize(prior_cov), gaussian.symmetrize(weight_cov)
    obs_noise_var = array("obs_noise_var", (n_dims,))
    dim_variance = array("dim_variance", (n_dims,))
    durations = array("durations", (n_demos,))
    phases = array("observed_phases", (n_obs_points,))
    for name, ok in (
        ("obs_noise_var", np.all(obs_noise_var > 0.0)),
        ("dim_variance", np.all(dim_variance > 0.0)),
        ("durations", np.all(durations > 0.0)),
        ("observed_phases", np.all((phases >= 0.0) & (phases <= 1.0))),
    ):
        if not ok:
            raise content.error(f"array {prefix + name!r} has values out of range")
    stats = DemoStatistics(
        observed_dims=observed,
        dim_names=dim_names,
        prior_mean=frozen(array("prior_mean", (n_weights,))),
        prior_cov=frozen(prior_cov),
        obs_noise_var=frozen(obs_noise_var),
        dim_variance=frozen(dim_variance),
        durations=frozen(durations),
    )
    state = ConditioningState(
        mean=frozen(array("weight_mean", (n_weights,))),
        cov=frozen(weight_cov),
        phases=frozen(phases),
        values=frozen(array("observed_values", (n_obs_points, n_observed))),
        noises=frozen(array("observation_noises", (n_obs_points, n_observed, n_observed))),
        duration=None if duration is None else float(duration),
    )
    return stats, state
