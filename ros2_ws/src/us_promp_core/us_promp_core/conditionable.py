"""The public surface shared by IProMP and IntervalIProMP, written once over a small protected API.

ConditionableModel checks every input of fit, condition, condition_on_times, log_likelihood,
estimate_duration and the trajectories, then calls the model's protected method on the checked
arrays; it also implements save / load with model_file and the read-only attributes both models
share (taken from the fit statistics and the conditioning state). A model class implements:

    _fit_checked(fit_input)                                   learn from checked demos
    _fit_statistics() -> DemoStatistics | None                 None before fit
    _conditioning_state() -> ConditioningState                 observations so far (fitted only)
    _prior() -> model                                           the unconditioned model
    _condition_checked(phases, values, noise_cov, duration)     a new conditioned model
    _log_likelihood_checked(phases, values, noise_cov) -> float
    _mean_checked(phases) -> (len, D)                           checked phases, fitted model
    _covariance_checked(phases) -> (len, D, D);  _variance_checked(phases) -> (len, D)
    _to_arrays() -> (metadata, arrays);  _from_arrays(content) -> model   (classmethod)
"""
from __future__ import annotations

import abc
import os
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from .blas_threads import one_blas_thread
from .fitted_state import ConditioningState, DemoStatistics
from .model_file import ModelFileContent, read_model_file, write_model_file
from .phase_estimation import maximum_likelihood_duration
from .validation import (
    demo_durations,
    demonstrations,
    dim_names_tuple,
    finite_array,
    noise_covariance,
    observed_dims_tuple,
    phases_array,
    positive_scalar,
    times_array,
    values_array,
)

Model = TypeVar("Model", bound="ConditionableModel")


@dataclass(frozen=True)
class FitInput:
    """Checked fit arguments (see ConditionableModel.fit).

    Args:
        demos: float copies of the demonstrations, each (T_i, D).
        observed_dims: the observed agent's dimensions.
        dim_names: names of the D dimensions.
        durations: demo durations (M,) (s).
        dim_variance: variance (D,) of each dimension over every sample of every demo, floored
            at the smallest positive float so it can divide (units^2).
    """

    demos: list[np.ndarray]
    observed_dims: tuple[int, ...]
    dim_names: tuple[str, ...]
    durations: np.ndarray
    dim_variance: np.ndarray


class ConditionableModel(abc.ABC):
    """A probabilistic model of D dimensions (an observed and an unobserved agent) fitted on
    demonstrations and conditioned on observations of the observed agent.

    Every public method checks its input here and hands checked arrays to the subclass's
    protected methods (listed in the module docstring); a conditioned model is a new object.
    """

    # ------------------------------------------------------------------ protected API
    @abc.abstractmethod
    def _fit_checked(self, fit_input: FitInput) -> None:
        """Learn from checked demonstrations."""

    @abc.abstractmethod
    def _fit_statistics(self) -> DemoStatistics | None:
        """The fit statistics, None before fit."""

    @abc.abstractmethod
    def _conditioning_state(self) -> ConditioningState:
        """The current conditioning state (called on a fitted model only)."""

    @abc.abstractmethod
    def _prior(self: Model) -> Model:
        """The fitted, unconditioned model (called on a fitted model only)."""

    @abc.abstractmethod
    def _condition_checked(
        self: Model, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray, duration: float | None
    ) -> Model:
        """A new model conditioned on checked observations; ``duration`` (s) is recorded if not None."""

    @abc.abstractmethod
    def _log_likelihood_checked(self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray) -> float:
        """log p(values | phases) on checked inputs."""

    @abc.abstractmethod
    def _mean_checked(self, phases: np.ndarray) -> np.ndarray:
        """Predicted mean (len, D) at checked phases."""

    @abc.abstractmethod
    def _covariance_checked(self, phases: np.ndarray) -> np.ndarray:
        """Predicted covariance (len, D, D) at checked phases."""

    @abc.abstractmethod
    def _variance_checked(self, phases: np.ndarray) -> np.ndarray:
        """Predicted variance (len, D) at checked phases."""

    @abc.abstractmethod
    def _to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(metadata, arrays) of a fitted model for write_model_file."""

    @classmethod
    @abc.abstractmethod
    def _from_arrays(cls: type[Model], content: ModelFileContent) -> Model:
        """The model held by ``content`` (its class name already checked)."""

    # ------------------------------------------------------------------ checks
    def _not_fitted(self) -> ValueError:
        """The error an unfitted model raises."""
        return ValueError(f"{type(self).__name__} is not fitted: call fit(demos, observed_dims) first")

    def _require_fitted(self) -> DemoStatistics:
        """The fit statistics; ValueError if the model is not fitted."""
        stats = self._fit_statistics()
        if stats is None:
            raise self._not_fitted()
        return stats

    def _checked_observations(
        self, phases: Any, values: Any, noise: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phases (k,), values (k, n_observed), noise covariance) checked against this model."""
        n_observed = len(self._require_fitted().observed_dims)
        checked_phases = phases_array(phases)
        checked_values = values_array(values, checked_phases.size, n_observed)
        return checked_phases, checked_values, noise_covariance(noise, n_observed)

    def _checked_timed_values(
        self, times: Any, values: Any, noise: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times (k,) s, values (k, n_observed), noise covariance) checked against this model."""
        n_observed = len(self._require_fitted().observed_dims)
        checked_times = times_array(times)
        checked_values = values_array(values, checked_times.size, n_observed)
        return checked_times, checked_values, noise_covariance(noise, n_observed)

    def _checked_timed_observations(
        self, times: Any, values: Any, noise: Any, duration: Any, duration_range: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(phases, values, noise covariance, duration) for observations at ``times`` (s): the
        duration is given or the maximum-likelihood estimate."""
        checked_times, checked_values, noise_cov = self._checked_timed_values(times, values, noise)
        if duration is None:
            duration = self._estimate_duration_checked(checked_times, checked_values, noise_cov, duration_range)
        else:
            duration = positive_scalar(duration, "duration")
        phases = phases_array(checked_times / duration, "times / duration")
        return phases, checked_values, noise_cov, duration

    def _checked_phases(self, phases: Any) -> np.ndarray:
        """``phases`` checked, on a fitted model."""
        self._require_fitted()
        return phases_array(phases)

    # ------------------------------------------------------------------ fitting
    @one_blas_thread
    def fit(
        self: Model,
        demos: Any,
        observed_dims: Any,
        dim_names: Any = None,
        durations: Any = None,
        sample_rate: Any = None,
    ) -> Model:
        """Learn the model from demonstrations (a refit replaces the previous fit).

        Args:
            demos: list of (T_i, D) arrays (or a (M, T, D) array), demo i on phase
                linspace(0, 1, T_i); copied, never modified.
            observed_dims: indices of the observed agent (the rest is the unobserved agent), in
                the column order of the ``values`` given later.
            dim_names: D names (default dim0, dim1, ...).
            durations: demo durations (M,) in s; or give ``sample_rate``.
            sample_rate: Hz, duration_i = (T_i - 1) / rate; default 1 Hz.

        Returns:
            self.
        """
        arrays = demonstrations(demos)
        n_dims = arrays[0].shape[1]
        self._fit_checked(
            FitInput(
                demos=arrays,
                observed_dims=observed_dims_tuple(observed_dims, n_dims),
                dim_names=dim_names_tuple(dim_names, n_dims),
                durations=demo_durations(durations, sample_rate, [demo.shape[0] for demo in arrays]),
                dim_variance=np.maximum(np.var(np.concatenate(arrays, axis=0), axis=0), np.finfo(float).tiny),
            )
        )
        return self

    def prior(self: Model) -> Model:
        """The fitted, unconditioned model."""
        self._require_fitted()
        return self._prior()

    # ------------------------------------------------------------------ conditioning
    @one_blas_thread
    def condition(self: Model, phases: Any, values: Any, noise: Any) -> Model:
        """A new model conditioned on observations of the observed agent (this one is unchanged).

        Args:
            phases: (k,) in [0, 1].
            values: (k, n_observed), columns in the order of observed_dims.
            noise: sensor noise variance (units^2): scalar, (n_observed,) or
                (n_observed, n_observed), the same for every observation; the update adds the
                model noise Sigma_y of the observed dims (a trajectory is H^T w + e_y).

        Returns:
            The conditioned model.
        """
        return self._condition_checked(*self._checked_observations(phases, values, noise), None)

    @one_blas_thread
    def condition_on_times(
        self: Model, times: Any, values: Any, noise: Any, duration: Any = None, duration_range: Any = None
    ) -> Model:
        """Condition on observations at ``times`` of a movement of known or estimated duration.

        Args:
            times: (k,) s since the start, >= 0.
            values, noise: as for ``condition``.
            duration: the movement's duration (s); default: the maximum-likelihood estimate
                (``estimate_duration``).
            duration_range: (low, high) s searched for the estimate (default: the demos' range).

        Returns:
            The conditioned model, the duration used kept as its ``duration``.
        """
        return self._condition_checked(
            *self._checked_timed_observations(times, values, noise, duration, duration_range)
        )

    # ------------------------------------------------------------------ likelihood, phase
    @one_blas_thread
    def log_likelihood(self, phases: Any, values: Any, noise: Any = 0.0) -> float:
        """Log-likelihood of observations of the observed agent under the current model.

        Args:
            phases, values: as for ``condition``.
            noise: sensor noise variance (units^2) added to the model noise, as for ``condition``.

        Returns:
            log p(values | phases) (IProMP: the joint Gaussian of all observations; IntervalIProMP:
            the alpha-blend of its two models' log-likelihoods).
        """
        return self._log_likelihood_checked(*self._checked_observations(phases, values, noise))

    @one_blas_thread
    def estimate_duration(
        self, times: Any, values: Any, noise: Any = 0.0, duration_range: Any = None, n_grid: int = 41
    ) -> float:
        """Maximum-likelihood duration of the movement observed so far.

        Args:
            times: (k,) observation times, s since the start.
            values, noise: as for ``log_likelihood``.
            duration_range: (low, high) s searched (default: the shortest to the longest demo).
            n_grid: points of the grid search before the bounded refinement (>= 3).

        Returns:
            argmax_T log_likelihood(times / T, values, noise), in s.
        """
        return self._estimate_duration_checked(*self._checked_timed_values(times, values, noise), duration_range, n_grid)

    def _estimate_duration_checked(
        self, times: np.ndarray, values: np.ndarray, noise_cov: np.ndarray, duration_range: Any, n_grid: int = 41
    ) -> float:
        return maximum_likelihood_duration(
            lambda phases: self._log_likelihood_checked(phases, values, noise_cov),
            times,
            self._duration_range(duration_range),
            n_grid,
        )

    def _duration_range(self, duration_range: Any) -> tuple[float, float]:
        """(low, high) s: the given range, or the shortest and longest demo durations."""
        durations = self._require_fitted().durations
        if duration_range is None:
            return float(durations.min()), float(durations.max())
        checked = finite_array(duration_range, "duration_range", ndim=1)
        if checked.shape != (2,):
            raise ValueError(f"duration_range must be (low, high), got shape {checked.shape}")
        return float(checked[0]), float(checked[1])

    # ------------------------------------------------------------------ prediction
    def mean_trajectory(self, phases: Any) -> np.ndarray:
        """Predicted mean of every dimension.

        Args:
            phases: (len,) in [0, 1].

        Returns:
            (len, D).
        """
        return self._mean_checked(self._checked_phases(phases))

    @one_blas_thread
    def covariance_trajectory(self, phases: Any) -> np.ndarray:
        """Predicted covariance of all dimensions at each phase (IProMP: H_t^T Sigma_w H_t +
        Sigma_y; IntervalIProMP: the alpha-blend of its two models').

        Args:
            phases: (len,) in [0, 1].

        Returns:
            (len, D, D) (units^2), symmetric positive semidefinite.
        """
        return self._covariance_checked(self._checked_phases(phases))

    def variance_trajectory(self, phases: Any) -> np.ndarray:
        """Diagonal of covariance_trajectory.

        Args:
            phases: (len,) in [0, 1].

        Returns:
            (len, D) (units^2).
        """
        return self._variance_checked(self._checked_phases(phases))

    # ------------------------------------------------------------------ shared attributes
    @property
    def is_fitted(self) -> bool:
        """True once fit has run."""
        return self._fit_statistics() is not None

    @property
    def n_dims(self) -> int:
        """D, all dimensions (observed + unobserved)."""
        return len(self._require_fitted().dim_names)

    @property
    def dim_names(self) -> tuple[str, ...]:
        """Names of the D dimensions."""
        return self._require_fitted().dim_names

    @property
    def observed_dims(self) -> tuple[int, ...]:
        """Observed agent's dimensions, in the column order of ``values``."""
        return self._require_fitted().observed_dims

    @property
    def unobserved_dims(self) -> tuple[int, ...]:
        """Unobserved agent's dimensions, ascending."""
        return self._require_fitted().unobserved_dims

    @property
    def dim_variance(self) -> np.ndarray:
        """Variance of each dimension over all demo samples (D,) (units^2, read-only); it
        normalises IntervalIProMP's alpha step."""
        return self._require_fitted().dim_variance

    @property
    def durations(self) -> np.ndarray:
        """Demo durations (M,) in s (read-only)."""
        return self._require_fitted().durations

    @property
    def mean_duration(self) -> float:
        """Mean demo duration (s)."""
        return float(self.durations.mean())

    @property
    def n_observations(self) -> int:
        """Number of observations conditioned on since the prior."""
        self._require_fitted()
        return int(self._conditioning_state().phases.size)

    @property
    def observations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phases (k,), values (k, n_observed), noises (k, n_observed, n_observed)), read-only."""
        self._require_fitted()
        state = self._conditioning_state()
        return state.phases, state.values, state.noises

    @property
    def duration(self) -> float | None:
        """Duration (s) used by the last condition_on_times, None if never."""
        self._require_fitted()
        return self._conditioning_state().duration

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model (fit and conditioning state) to one .npz file (format: model_file).

        Args:
            path: the file; replaced atomically, no suffix appended.
        """
        self._require_fitted()
        metadata, arrays = self._to_arrays()
        write_model_file(path, type(self).__name__, metadata, arrays)

    @classmethod
    def load(cls: type[Model], path: str | os.PathLike[str]) -> Model:
        """Read a model of this class written by ``save``.

        Args:
            path: the file.

        Returns:
            The model, fitted and conditioned as it was saved.

        Raises:
            ModelFileError: (a ValueError) the file is not a valid model of this class.
        """
        content = read_model_file(path)
        if content.class_name != cls.__name__:
            raise content.error(f"holds a {content.class_name}, not a {cls.__name__} (use load_model)")
        return cls._from_arrays(content)
