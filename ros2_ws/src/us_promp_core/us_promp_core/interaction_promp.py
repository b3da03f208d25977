"""Interaction ProMP (iProMP): one Gaussian over the weights of all dimensions of both agents.

Model (paper eqs. 2-8): y_t = H_t^T w + e_y, H_t^T = blockdiag(psi(z_t)^T, ..., psi(z_t)^T),
w ~ N(mu_w, Sigma_w) over the weights concatenated dimension by dimension (N weights of dim 0,
then dim 1, ...). Observations of the observed agent (a subset of dimensions) update the whole
weight distribution, and through the cross-covariance the prediction of the unobserved agent.

A model is immutable once fitted: ``condition`` returns a new model and the arrays it exposes are
read-only (fitted arrays are shared, not copied, between a model and its conditioned children).
"""
from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import gaussian
from .basis import GaussianBasis, default_width
from .model_file import ModelFileContent, ModelFileError, read_model_file, write_model_file
from .phase_estimation import maximum_likelihood_duration
from .ridge import fit_weights
from .validation import (
    demo_durations,
    demonstrations,
    dim_names_tuple,
    finite_array,
    noise_covariance,
    observed_dims_tuple,
    phases_array,
    positive_int,
    positive_scalar,
    times_array,
    values_array,
)

# Floor of the model noise Sigma_y, relative to each dimension's demonstration variance, so the
# predictive covariance used by the likelihood stays positive definite when the basis fits exactly.
OBS_NOISE_FLOOR = 1e-10


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class DemoStatistics:
    """What a fit learns from the demonstrations, shared by a model and its conditioned children.

    observed_dims: observed agent, in the order of the columns of ``values``; dim_names: (D,).
    prior_mean (P,), prior_cov (P, P): p(w), P = D * N, regularised.
    obs_noise_var (D,): diagonal model noise Sigma_y (units^2), the mean squared ridge residual
        (floored, see OBS_NOISE_FLOOR). dim_variance (D,): variance of each dimension over all
        samples of all demos (units^2). durations (M,): demo durations (s).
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


@dataclass(frozen=True)
class ConditioningState:
    """The current weight distribution and the observations that produced it from the prior.

    phases (k,), values (k, n_observed), noises (k, n_observed, n_observed); duration (s) used
    to turn times into phases by the last ``condition_on_times`` (None if phases were given).
    """

    mean: np.ndarray
    cov: np.ndarray
    phases: np.ndarray
    values: np.ndarray
    noises: np.ndarray
    duration: float | None


def dim_variance_of(demos: list[np.ndarray]) -> np.ndarray:
    """Variance (D,) of each dimension over every sample of every demo, floored at the tiniest
    positive float so it can divide (units^2)."""
    return np.maximum(np.var(np.concatenate(demos, axis=0), axis=0), np.finfo(float).tiny)


class IProMP:
    """Interaction ProMP over D dimensions split into an observed and an unobserved agent.

    Parameters (all keyword):
        n_basis: N Gaussians per dimension.
        width: basis standard deviation in phase units (default: half the centre spacing
            1 / (N - 1), chosen by cross-validation in the simulation study).
        ridge: ridge factor lambda of the per-demo regression (>= 0).
        cov_reg: weight-covariance regularisation: eps_d = cov_reg * (mean diagonal of the
            dimension-d block of the sample covariance) is added to that block's diagonal (>= 0).
    """

    def __init__(
        self, n_basis: int = 15, width: float | None = None, ridge: float = 1e-6, cov_reg: float = 1e-5
    ) -> None:
        n_basis = positive_int(n_basis, "n_basis")
        self._basis = GaussianBasis(n_basis, 0.5 * default_width(n_basis) if width is None else width)
        self._ridge = positive_scalar(ridge, "ridge", allow_zero=True)
        self._cov_reg = positive_scalar(cov_reg, "cov_reg", allow_zero=True)
        self._stats: DemoStatistics | None = None
        self._state: ConditioningState | None = None
        self._observed_cov_factor: np.ndarray | None = None

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        demos: Any,
        observed_dims: Any,
        dim_names: Any = None,
        durations: Any = None,
        sample_rate: Any = None,
    ) -> IProMP:
        """Learn p(w) from demos (list of (T_i, D) arrays, each on phase linspace(0, 1, T_i)).

        observed_dims: indices of the observed agent (the rest is the unobserved agent).
        durations (M,) in s, or sample_rate in Hz (duration_i = (T_i - 1) / rate); default 1 Hz.
        The caller's arrays are copied, never modified. Returns self.
        """
        arrays = demonstrations(demos)
        n_dims = arrays[0].shape[1]
        self._fit_checked(
            arrays,
            observed_dims_tuple(observed_dims, n_dims),
            dim_names_tuple(dim_names, n_dims),
            demo_durations(durations, sample_rate, [demo.shape[0] for demo in arrays]),
            dim_variance_of(arrays),
        )
        return self

    def _fit_checked(
        self,
        demos: list[np.ndarray],
        observed_dims: tuple[int, ...],
        dim_names: tuple[str, ...],
        durations: np.ndarray,
        dim_variance: np.ndarray,
    ) -> None:
        """Fit on already-checked inputs (shared with IntervalIProMP, which checks once)."""
        n_dims, n_basis = len(dim_names), self._basis.n_basis
        ridge = fit_weights(self._basis, demos, self._ridge)
        mean = ridge.weights.mean(axis=0)
        centred = ridge.weights - mean
        cov = gaussian.symmetrize(centred.T @ centred / (len(demos) - 1))
        block_diag = np.diag(cov).reshape(n_dims, n_basis).mean(axis=1)
        block_msq = (mean.reshape(n_dims, n_basis) ** 2).mean(axis=1)
        scale = np.where(block_diag > 0.0, block_diag, np.where(block_msq > 0.0, block_msq, 1.0))
        cov[np.diag_indices_from(cov)] += np.repeat(self._cov_reg * scale, n_basis)
        obs_noise = np.maximum(ridge.residual_var, OBS_NOISE_FLOOR * dim_variance)
        self._stats = DemoStatistics(
            observed_dims=observed_dims,
            dim_names=dim_names,
            prior_mean=_frozen(mean),
            prior_cov=_frozen(cov),
            obs_noise_var=_frozen(obs_noise),
            dim_variance=_frozen(dim_variance.copy()),
            durations=_frozen(durations.copy()),
        )
        self._state = self._prior_state(self._stats, len(observed_dims))
        self._observed_cov_factor = None

    @staticmethod
    def _prior_state(stats: DemoStatistics, n_observed: int) -> ConditioningState:
        return ConditioningState(
            mean=stats.prior_mean,
            cov=stats.prior_cov,
            phases=_frozen(np.zeros(0)),
            values=_frozen(np.zeros((0, n_observed))),
            noises=_frozen(np.zeros((0, n_observed, n_observed))),
            duration=None,
        )

    def _require_fitted(self) -> tuple[DemoStatistics, ConditioningState]:
        if self._stats is None or self._state is None:
            raise ValueError(f"{type(self).__name__} is not fitted: call fit(demos, observed_dims) first")
        return self._stats, self._state

    def _with_state(self, state: ConditioningState) -> IProMP:
        """A new model sharing the basis and fit statistics, with ``state``."""
        model = object.__new__(type(self))
        model._basis, model._ridge, model._cov_reg = self._basis, self._ridge, self._cov_reg
        model._stats, model._state = self._stats, state
        model._observed_cov_factor = None
        return model

    def prior(self) -> IProMP:
        """The fitted, unconditioned model."""
        stats, _ = self._require_fitted()
        return self._with_state(self._prior_state(stats, len(stats.observed_dims)))

    # ------------------------------------------------------------------ conditioning
    def condition(self, phases: Any, values: Any, noise: Any, sequential: bool = False) -> IProMP:
        """A new model conditioned on observations of the observed agent (eqs. 18-21).

        phases (k,) in [0, 1]; values (k, n_observed) in the order of observed_dims; noise: the
        observation noise variance (units^2): scalar, (n_observed,) or (n_observed, n_observed),
        the same for every observation. ``sequential`` applies the observations one at a time
        (identical result up to rounding); the default stacks them into one update.
        """
        stats, _ = self._require_fitted()
        n_observed = len(stats.observed_dims)
        checked_phases = phases_array(phases)
        checked_values = values_array(values, checked_phases.size, n_observed)
        return self._conditioned(checked_phases, checked_values, noise_covariance(noise, n_observed), sequential)

    def condition_on_times(
        self,
        times: Any,
        values: Any,
        noise: Any,
        duration: Any = None,
        duration_range: Any = None,
        sequential: bool = False,
    ) -> IProMP:
        """Condition on observations at ``times`` (s since the start) of a movement whose duration
        is ``duration`` (s) or, by default, its maximum-likelihood estimate (estimate_duration).
        The duration used is kept as ``.duration`` of the returned model."""
        stats, _ = self._require_fitted()
        n_observed = len(stats.observed_dims)
        checked_times = times_array(times)
        checked_values = values_array(values, checked_times.size, n_observed)
        noise_cov = noise_covariance(noise, n_observed)
        if duration is None:
            duration = self._estimate_duration_checked(checked_times, checked_values, noise_cov, duration_range)
        else:
            duration = positive_scalar(duration, "duration")
        phases = phases_array(checked_times / duration, "times / duration")
        return self._conditioned(phases, checked_values, noise_cov, sequential, duration)

    def _conditioned(
        self,
        phases: np.ndarray,
        values: np.ndarray,
        noise_cov: np.ndarray,
        sequential: bool,
        duration: float | None = None,
    ) -> IProMP:
        """Condition on checked inputs."""
        psi = self._basis.evaluate_unchecked(phases)
        return self._conditioned_on_basis(psi, phases, values, noise_cov, sequential, duration)

    def _conditioned_on_basis(
        self,
        psi: np.ndarray,
        phases: np.ndarray,
        values: np.ndarray,
        noise_cov: np.ndarray,
        sequential: bool,
        duration: float | None,
    ) -> IProMP:
        """Condition on checked inputs whose basis rows psi (k, N) are already evaluated."""
        stats, state = self._require_fitted()
        observed = stats.observed_index
        mean, cov = state.mean, state.cov
        if sequential:
            for row in range(phases.size):
                mean, cov = gaussian.condition(
                    mean, cov, psi[row : row + 1], observed, values[row : row + 1], noise_cov
                )
        else:
            mean, cov = gaussian.condition(mean, cov, psi, observed, values, noise_cov)
        new_state = ConditioningState(
            mean=_frozen(mean),
            cov=_frozen(cov),
            phases=_frozen(np.concatenate([state.phases, phases])),
            values=_frozen(np.concatenate([state.values, values])),
            noises=_frozen(np.concatenate([state.noises, np.repeat(noise_cov[None], phases.size, axis=0)])),
            duration=state.duration if duration is None else duration,
        )
        return self._with_state(new_state)

    # ------------------------------------------------------------------ likelihood, phase
    def log_likelihood(self, phases: Any, values: Any, noise: Any = 0.0) -> float:
        """log p(values | phases) of observations of the observed agent under the current model:
        the joint Gaussian N(H_o mu_w, H_o Sigma_w H_o^T + I (x) (Sigma_y,o + noise)), i.e. the
        predictive distribution of eq. 8 plus the given observation noise (units^2)."""
        stats, _ = self._require_fitted()
        n_observed = len(stats.observed_dims)
        checked_phases = phases_array(phases)
        checked_values = values_array(values, checked_phases.size, n_observed)
        return self._log_likelihood_checked(checked_phases, checked_values, noise_covariance(noise, n_observed))

    def _log_likelihood_checked(self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray) -> float:
        stats, state = self._require_fitted()
        observed = np.asarray(stats.observed_dims)
        n_basis = self._basis.n_basis
        index = (observed[:, None] * n_basis + np.arange(n_basis)).ravel()
        if self._observed_cov_factor is None:
            try:
                self._observed_cov_factor = np.linalg.cholesky(state.cov[np.ix_(index, index)])
            except np.linalg.LinAlgError:
                raise ValueError(
                    "the observed agent's weight covariance is singular: use cov_reg > 0"
                ) from None
        noise_block = np.diag(stats.obs_noise_var[observed]) + noise_cov
        return gaussian.block_log_likelihood(
            state.mean[index],
            self._observed_cov_factor,
            self._basis.evaluate_unchecked(phases),
            values,
            noise_block,
        )

    def estimate_duration(
        self, times: Any, values: Any, noise: Any = 0.0, duration_range: Any = None, n_grid: int = 41
    ) -> float:
        """Maximum-likelihood duration (s) of the movement observed at ``times`` (s since the
        start) with ``values`` (k, n_observed): argmax_T log_likelihood(times / T, values, noise)
        over ``duration_range`` (default: the shortest to the longest demo duration)."""
        stats, _ = self._require_fitted()
        n_observed = len(stats.observed_dims)
        checked_times = times_array(times)
        checked_values = values_array(values, checked_times.size, n_observed)
        return self._estimate_duration_checked(
            checked_times, checked_values, noise_covariance(noise, n_observed), duration_range, n_grid
        )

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
        stats, _ = self._require_fitted()
        if duration_range is None:
            return float(stats.durations.min()), float(stats.durations.max())
        checked = finite_array(duration_range, "duration_range", ndim=1)
        if checked.shape != (2,):
            raise ValueError(f"duration_range must be (low, high), got shape {checked.shape}")
        return float(checked[0]), float(checked[1])

    # ------------------------------------------------------------------ prediction
    def basis(self, phases: Any) -> np.ndarray:
        """Normalised basis Psi (len, N) at ``phases`` (len,) in [0, 1]."""
        return self._basis(phases)

    def mean_trajectory(self, phases: Any) -> np.ndarray:
        """Predicted mean H_t^T mu_w of every dimension, (len, D)."""
        return self._mean_from_basis(self._basis(phases))

    def _mean_from_basis(self, psi: np.ndarray) -> np.ndarray:
        """Predicted mean (len, D) from evaluated basis rows psi (len, N)."""
        stats, state = self._require_fitted()
        return psi @ state.mean.reshape(len(stats.dim_names), self._basis.n_basis).T

    def covariance_trajectory(self, phases: Any) -> np.ndarray:
        """Predicted covariance H_t^T Sigma_w H_t + Sigma_y at each phase, (len, D, D)."""
        stats, state = self._require_fitted()
        psi = self._basis(phases)
        n_dims, n_basis = len(stats.dim_names), self._basis.n_basis
        left = psi @ state.cov.reshape(n_dims, n_basis, n_dims * n_basis)  # (D, len, D N)
        cov = (left.reshape(n_dims, -1, n_dims, n_basis) * psi[None, :, None, :]).sum(axis=3)
        cov = cov.transpose(1, 0, 2)  # (len, D, D)
        cov[:, np.arange(n_dims), np.arange(n_dims)] += stats.obs_noise_var
        return 0.5 * (cov + cov.transpose(0, 2, 1))

    def variance_trajectory(self, phases: Any) -> np.ndarray:
        """Diagonal of covariance_trajectory, (len, D) (units^2)."""
        stats, state = self._require_fitted()
        psi = self._basis(phases)
        n_dims, n_basis = len(stats.dim_names), self._basis.n_basis
        diagonal_blocks = np.einsum("dndm->dnm", state.cov.reshape(n_dims, n_basis, n_dims, n_basis))
        variance = ((psi @ diagonal_blocks) * psi).sum(axis=2)  # (D, len)
        return variance.T + stats.obs_noise_var

    # ------------------------------------------------------------------ properties
    @property
    def is_fitted(self) -> bool:
        """True once fit has run."""
        return self._stats is not None

    @property
    def n_basis(self) -> int:
        """N, basis functions per dimension."""
        return self._basis.n_basis

    @property
    def width(self) -> float:
        """Basis standard deviation (phase units)."""
        return self._basis.width

    @property
    def ridge(self) -> float:
        """Ridge factor lambda."""
        return self._ridge

    @property
    def cov_reg(self) -> float:
        """Relative weight-covariance regularisation."""
        return self._cov_reg

    @property
    def n_dims(self) -> int:
        """D, all dimensions (observed + unobserved)."""
        return len(self._require_fitted()[0].dim_names)

    @property
    def dim_names(self) -> tuple[str, ...]:
        """Names of the D dimensions."""
        return self._require_fitted()[0].dim_names

    @property
    def observed_dims(self) -> tuple[int, ...]:
        """Observed agent's dimensions, in the column order of ``values``."""
        return self._require_fitted()[0].observed_dims

    @property
    def unobserved_dims(self) -> tuple[int, ...]:
        """Unobserved agent's dimensions, ascending."""
        stats = self._require_fitted()[0]
        return tuple(d for d in range(len(stats.dim_names)) if d not in stats.observed_dims)

    @property
    def weight_mean(self) -> np.ndarray:
        """Current mu_w (D * N,), dimension by dimension (read-only)."""
        return self._require_fitted()[1].mean

    @property
    def weight_cov(self) -> np.ndarray:
        """Current Sigma_w (D * N, D * N) (read-only)."""
        return self._require_fitted()[1].cov

    @property
    def obs_noise_var(self) -> np.ndarray:
        """Model noise Sigma_y diagonal (D,) (units^2, read-only)."""
        return self._require_fitted()[0].obs_noise_var

    @property
    def dim_variance(self) -> np.ndarray:
        """Variance of each dimension over all demo samples (D,) (units^2, read-only)."""
        return self._require_fitted()[0].dim_variance

    @property
    def durations(self) -> np.ndarray:
        """Demo durations (M,) in s (read-only)."""
        return self._require_fitted()[0].durations

    @property
    def mean_duration(self) -> float:
        """Mean demo duration (s)."""
        return float(self.durations.mean())

    @property
    def n_observations(self) -> int:
        """Number of observations conditioned on since the prior."""
        return int(self._require_fitted()[1].phases.size)

    @property
    def observations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phases (k,), values (k, n_observed), noises (k, n_observed, n_observed)), read-only."""
        state = self._require_fitted()[1]
        return state.phases, state.values, state.noises

    @property
    def duration(self) -> float | None:
        """Duration (s) used by the last condition_on_times, None if never."""
        return self._require_fitted()[1].duration

    def __repr__(self) -> str:
        fitted = (
            f", D={self.n_dims}, observed={list(self.observed_dims)}, k={self.n_observations}"
            if self.is_fitted
            else ", unfitted"
        )
        return f"{type(self).__name__}(n_basis={self.n_basis}, width={self.width:g}, ridge={self.ridge:g}{fitted})"

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model (fit and conditioning state) to one .npz file (see model_file)."""
        metadata, arrays = self.file_entries("")
        write_model_file(path, type(self).__name__, {"model": metadata}, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> IProMP:
        """Read a model written by ``IProMP.save``; ValueError (ModelFileError) on any problem."""
        return cls.from_file_content(read_model_file(path))

    @classmethod
    def from_file_content(cls, content: ModelFileContent) -> IProMP:
        """Build the model from a read file, checking it holds this class."""
        if content.class_name != cls.__name__:
            raise content.error(f"holds a {content.class_name}, not a {cls.__name__} (use load_model)")
        return cls.from_file_entries(content, content.field(content.metadata, "model", dict), "")

    def file_entries(self, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(metadata, arrays) describing this model; array names start with ``prefix``."""
        stats, state = self._require_fitted()
        metadata = {
            "n_basis": self.n_basis,
            "width": self.width,
            "ridge": self.ridge,
            "cov_reg": self.cov_reg,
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
        return metadata, {prefix + name: array for name, array in arrays.items()}

    @classmethod
    def from_file_entries(cls, content: ModelFileContent, metadata: dict[str, Any], prefix: str) -> IProMP:
        """Rebuild a model from its metadata section and the arrays named ``prefix`` + name."""
        try:
            model = cls(
                n_basis=content.field(metadata, "n_basis", int),
                width=content.field(metadata, "width", (int, float)),
                ridge=content.field(metadata, "ridge", (int, float)),
                cov_reg=content.field(metadata, "cov_reg", (int, float)),
            )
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
        n_weights = n_dims * model.n_basis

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
        model._stats = DemoStatistics(
            observed_dims=observed,
            dim_names=dim_names,
            prior_mean=_frozen(array("prior_mean", (n_weights,))),
            prior_cov=_frozen(prior_cov),
            obs_noise_var=_frozen(obs_noise_var),
            dim_variance=_frozen(dim_variance),
            durations=_frozen(durations),
        )
        model._state = ConditioningState(
            mean=_frozen(array("weight_mean", (n_weights,))),
            cov=_frozen(weight_cov),
            phases=_frozen(phases),
            values=_frozen(array("observed_values", (n_obs_points, n_observed))),
            noises=_frozen(array("observation_noises", (n_obs_points, n_observed, n_observed))),
            duration=None if duration is None else float(duration),
        )
        return model
