"""Interval iProMP (paper Sec. II.B): an upper (wider basis) and a lower (narrower basis) iProMP
fitted on the same demonstrations, blended per dimension by an adaptive factor alpha in [0, 1]:

    crisp y*_d(z) = alpha_d * upper_d(z) + (1 - alpha_d) * lower_d(z)                 (eq. 22)

Adaptive law (eq. 23, READING-NOTES reading), applied before each observation (z, y) in turn:
    u, l   = upper and lower predicted means at z (conditioned on the earlier observations)
    Delta  = y - (alpha * u + (1 - alpha) * l)         on the observed dimensions
    alpha_d <- clip(alpha_d + gamma * Delta_d * (u_d - l_d) / var_d, 0, 1)   (observed d)
a gradient step on the squared one-step prediction error 0.5 * Delta_d^2 / var_d, where var_d
is the variance of dimension d over the demonstrations: the step is scale-free, so gamma is
dimensionless and the same gamma suits dimensions in m^2, m or unitless. Unobserved dimensions
take the mean alpha of the observed ones (``unobserved_alpha="mean"``) or keep their initial
value (``"fixed"``). Then both models are conditioned on (z, y).
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from .basis import default_width
from .interaction_promp import IProMP, dim_variance_of
from .model_file import ModelFileContent, ModelFileError, read_model_file, write_model_file
from .phase_estimation import maximum_likelihood_duration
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

UNOBSERVED_ALPHA_MODES = ("mean", "fixed")


class IntervalIProMP:
    """Upper and lower iProMPs with an adaptive per-dimension blend alpha.

    Parameters (all keyword):
        n_basis: N Gaussians per dimension (both models).
        upper_width, lower_width: basis standard deviations (phase units), upper >= lower;
            defaults 4.0 and 0.5 times the centre spacing 1 / (N - 1) (chosen by cross-validation
            on training demonstrations in the simulation study, results/study/selected_params.json).
        upper_ridge, lower_ridge: ridge factors of the two models (>= 0).
        cov_reg: relative weight-covariance regularisation of both models (see IProMP).
        gamma: adaptation gain (> 0, dimensionless, see the module docstring).
        alpha0: initial alpha of every dimension, in [0, 1].
        unobserved_alpha: "mean" (shared: mean of the observed dims' alphas) or "fixed".
    """

    def __init__(
        self,
        n_basis: int = 15,
        upper_width: float | None = None,
        lower_width: float | None = None,
        upper_ridge: float = 1e-6,
        lower_ridge: float = 1e-6,
        cov_reg: float = 1e-5,
        gamma: float = 100.0,
        alpha0: float = 0.5,
        unobserved_alpha: str = "mean",
    ) -> None:
        n_basis = positive_int(n_basis, "n_basis")
        spacing = default_width(n_basis)
        upper_width = 4.0 * spacing if upper_width is None else positive_scalar(upper_width, "upper_width")
        lower_width = 0.5 * spacing if lower_width is None else positive_scalar(lower_width, "lower_width")
        if upper_width < lower_width:
            raise ValueError(
                f"upper_width ({upper_width:g}) must be >= lower_width ({lower_width:g}): the upper "
                "model has the wider basis"
            )
        self._upper = IProMP(n_basis=n_basis, width=upper_width, ridge=upper_ridge, cov_reg=cov_reg)
        self._lower = IProMP(n_basis=n_basis, width=lower_width, ridge=lower_ridge, cov_reg=cov_reg)
        self._gamma = positive_scalar(gamma, "gamma")
        self._alpha0 = positive_scalar(alpha0, "alpha0", allow_zero=True)
        if self._alpha0 > 1.0:
            raise ValueError(f"alpha0 must lie in [0, 1], got {self._alpha0}")
        if unobserved_alpha not in UNOBSERVED_ALPHA_MODES:
            raise ValueError(f"unobserved_alpha must be one of {UNOBSERVED_ALPHA_MODES}, got {unobserved_alpha!r}")
        self._unobserved_alpha = unobserved_alpha
        self._alpha_history: np.ndarray | None = None  # (k + 1, D): alpha before/after each observation

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        demos: Any,
        observed_dims: Any,
        dim_names: Any = None,
        durations: Any = None,
        sample_rate: Any = None,
    ) -> IntervalIProMP:
        """Fit the upper and lower models on the same demos (arguments as IProMP.fit); alpha is
        reset to alpha0. Returns self."""
        arrays = demonstrations(demos)
        n_dims = arrays[0].shape[1]
        checked = (
            arrays,
            observed_dims_tuple(observed_dims, n_dims),
            dim_names_tuple(dim_names, n_dims),
            demo_durations(durations, sample_rate, [demo.shape[0] for demo in arrays]),
            dim_variance_of(arrays),
        )
        self._upper._fit_checked(*checked)
        self._lower._fit_checked(*checked)
        history = np.full((1, n_dims), self._alpha0)
        history.flags.writeable = False
        self._alpha_history = history
        return self

    def _require_fitted(self) -> np.ndarray:
        if self._alpha_history is None:
            raise ValueError("IntervalIProMP is not fitted: call fit(demos, observed_dims) first")
        return self._alpha_history

    def _with(self, upper: IProMP, lower: IProMP, alpha_history: np.ndarray) -> IntervalIProMP:
        model = object.__new__(IntervalIProMP)
        model._upper, model._lower = upper, lower
        model._gamma, model._alpha0, model._unobserved_alpha = self._gamma, self._alpha0, self._unobserved_alpha
        alpha_history.flags.writeable = False
        model._alpha_history = alpha_history
        return model

    def prior(self) -> IntervalIProMP:
        """The fitted, unconditioned model (alpha back to alpha0)."""
        history = self._require_fitted()
        return self._with(self._upper.prior(), self._lower.prior(), np.full((1, history.shape[1]), self._alpha0))

    # ------------------------------------------------------------------ conditioning
    def condition(self, phases: Any, values: Any, noise: Any) -> IntervalIProMP:
        """A new model conditioned on the observations one at a time, in the given order, with
        alpha adapted before each (module docstring). Arguments as IProMP.condition."""
        self._require_fitted()
        n_observed = len(self.observed_dims)
        checked_phases = phases_array(phases)
        checked_values = values_array(values, checked_phases.size, n_observed)
        return self._conditioned(checked_phases, checked_values, noise_covariance(noise, n_observed))

    def condition_on_times(
        self, times: Any, values: Any, noise: Any, duration: Any = None, duration_range: Any = None
    ) -> IntervalIProMP:
        """Condition on observations at ``times`` (s since the start); the duration is given or,
        by default, estimated by maximum likelihood (estimate_duration)."""
        self._require_fitted()
        n_observed = len(self.observed_dims)
        checked_times = times_array(times)
        checked_values = values_array(values, checked_times.size, n_observed)
        noise_cov = noise_covariance(noise, n_observed)
        if duration is None:
            duration = self._estimate_duration_checked(checked_times, checked_values, noise_cov, duration_range)
        else:
            duration = positive_scalar(duration, "duration")
        phases = phases_array(checked_times / duration, "times / duration")
        return self._conditioned(phases, checked_values, noise_cov, duration)

    def _conditioned(
        self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray, duration: float | None = None
    ) -> IntervalIProMP:
        history = self._require_fitted()
        observed = np.asarray(self.observed_dims)
        unobserved = np.asarray(self.unobserved_dims)
        scale = self._upper.dim_variance[observed]
        upper, lower = self._upper, self._lower
        alpha = history[-1].copy()
        new_rows = np.empty((phases.size, alpha.size))
        for row in range(phases.size):
            phase = phases[row : row + 1]
            upper_psi = upper._basis.evaluate_unchecked(phase)
            lower_psi = lower._basis.evaluate_unchecked(phase)
            upper_mean = upper._mean_from_basis(upper_psi)[0, observed]
            lower_mean = lower._mean_from_basis(lower_psi)[0, observed]
            crisp = alpha[observed] * upper_mean + (1.0 - alpha[observed]) * lower_mean
            step = self._gamma * (values[row] - crisp) * (upper_mean - lower_mean) / scale
            alpha[observed] = np.clip(alpha[observed] + step, 0.0, 1.0)
            if self._unobserved_alpha == "mean":
                alpha[unobserved] = alpha[observed].mean()
            value = values[row : row + 1]
            upper = upper._conditioned_on_basis(upper_psi, phase, value, noise_cov, False, duration)
            lower = lower._conditioned_on_basis(lower_psi, phase, value, noise_cov, False, duration)
            new_rows[row] = alpha
        return self._with(upper, lower, np.concatenate([history, new_rows]))

    # ------------------------------------------------------------------ likelihood, phase
    def log_likelihood(self, phases: Any, values: Any, noise: Any = 0.0) -> float:
        """a * upper.log_likelihood + (1 - a) * lower.log_likelihood, with a the mean alpha of
        the observed dimensions (a geometric blend of the two likelihoods, as the means blend)."""
        self._require_fitted()
        n_observed = len(self.observed_dims)
        checked_phases = phases_array(phases)
        checked_values = values_array(values, checked_phases.size, n_observed)
        return self._log_likelihood_checked(checked_phases, checked_values, noise_covariance(noise, n_observed))

    def _log_likelihood_checked(self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray) -> float:
        blend = float(self.alpha[np.asarray(self.observed_dims)].mean())
        upper = self._upper._log_likelihood_checked(phases, values, noise_cov)
        lower = self._lower._log_likelihood_checked(phases, values, noise_cov)
        return blend * upper + (1.0 - blend) * lower

    def estimate_duration(
        self, times: Any, values: Any, noise: Any = 0.0, duration_range: Any = None, n_grid: int = 41
    ) -> float:
        """Maximum-likelihood duration (s), as IProMP.estimate_duration with this model's
        log_likelihood."""
        self._require_fitted()
        n_observed = len(self.observed_dims)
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
            self._upper._duration_range(duration_range),
            n_grid,
        )

    # ------------------------------------------------------------------ prediction
    def basis(self, phases: Any, which: str = "upper") -> np.ndarray:
        """Basis (len, N) of the ``which`` ("upper" or "lower") model at ``phases``."""
        if which not in ("upper", "lower"):
            raise ValueError(f"which must be 'upper' or 'lower', got {which!r}")
        return (self._upper if which == "upper" else self._lower).basis(phases)

    def mean_trajectory(self, phases: Any) -> np.ndarray:
        """Crisp prediction alpha * upper + (1 - alpha) * lower per dimension, (len, D)."""
        alpha = self.alpha
        checked = phases_array(phases)
        upper = self._upper._mean_from_basis(self._upper._basis.evaluate_unchecked(checked))
        lower = self._lower._mean_from_basis(self._lower._basis.evaluate_unchecked(checked))
        return alpha * upper + (1.0 - alpha) * lower

    def covariance_trajectory(self, phases: Any) -> np.ndarray:
        """Crisp covariance per phase, (len, D, D): A C_upper A + B C_lower B with
        A = diag(sqrt(alpha)), B = diag(sqrt(1 - alpha)); positive semidefinite, its diagonal the
        alpha-weighted mean of the two variances (a choice: the paper blends only the means)."""
        alpha = self.alpha
        checked = phases_array(phases)
        root_a, root_b = np.sqrt(alpha), np.sqrt(1.0 - alpha)
        upper = self._upper.covariance_trajectory(checked) * np.outer(root_a, root_a)
        lower = self._lower.covariance_trajectory(checked) * np.outer(root_b, root_b)
        return upper + lower

    def variance_trajectory(self, phases: Any) -> np.ndarray:
        """Diagonal of covariance_trajectory, (len, D)."""
        alpha = self.alpha
        checked = phases_array(phases)
        upper, lower = self._upper.variance_trajectory(checked), self._lower.variance_trajectory(checked)
        return alpha * upper + (1.0 - alpha) * lower

    # ------------------------------------------------------------------ properties
    @property
    def upper(self) -> IProMP:
        """The upper (wider basis) iProMP, conditioned like this model."""
        return self._upper

    @property
    def lower(self) -> IProMP:
        """The lower (narrower basis) iProMP, conditioned like this model."""
        return self._lower

    @property
    def alpha(self) -> np.ndarray:
        """Current blend factor per dimension, (D,) in [0, 1] (read-only)."""
        return self._require_fitted()[-1]

    @property
    def weight_mean(self) -> np.ndarray:
        """Alpha-blend of the upper and lower weight means, (D*N,), dimension by dimension.

        The two models use different bases, so this is a summary of the pair (what the crisp
        blend does per dimension), not the weights of one basis; predict with mean_trajectory.
        """
        a = np.repeat(self.alpha, self.n_basis)
        return a * self._upper.weight_mean + (1.0 - a) * self._lower.weight_mean

    @property
    def weight_cov(self) -> np.ndarray:
        """Alpha-blend of the weight covariances, A C_upper A + B C_lower B, (D*N, D*N).

        A = diag(sqrt(alpha)), B = diag(sqrt(1 - alpha)) per weight, as covariance_trajectory
        blends the trajectory covariances.
        """
        a = np.repeat(self.alpha, self.n_basis)
        sa, sb = np.sqrt(a), np.sqrt(1.0 - a)
        return sa[:, None] * self._upper.weight_cov * sa[None, :] + sb[:, None] * self._lower.weight_cov * sb[None, :]

    @property
    def alpha_history(self) -> np.ndarray:
        """Alpha before any observation, then after each, (k + 1, D) (read-only)."""
        return self._require_fitted()

    @property
    def gamma(self) -> float:
        """Adaptation gain."""
        return self._gamma

    @property
    def alpha0(self) -> float:
        """Initial alpha."""
        return self._alpha0

    @property
    def unobserved_alpha(self) -> str:
        """How the unobserved dimensions' alpha is set: "mean" or "fixed"."""
        return self._unobserved_alpha

    @property
    def is_fitted(self) -> bool:
        """True once fit has run."""
        return self._alpha_history is not None

    @property
    def n_basis(self) -> int:
        """N, basis functions per dimension."""
        return self._upper.n_basis

    @property
    def n_dims(self) -> int:
        """D."""
        return self._upper.n_dims

    @property
    def dim_names(self) -> tuple[str, ...]:
        """Names of the D dimensions."""
        return self._upper.dim_names

    @property
    def observed_dims(self) -> tuple[int, ...]:
        """Observed agent's dimensions."""
        return self._upper.observed_dims

    @property
    def unobserved_dims(self) -> tuple[int, ...]:
        """Unobserved agent's dimensions."""
        return self._upper.unobserved_dims

    @property
    def dim_variance(self) -> np.ndarray:
        """Variance of each dimension over the demos (D,), alpha's step normalisation."""
        return self._upper.dim_variance

    @property
    def durations(self) -> np.ndarray:
        """Demo durations (M,) in s."""
        return self._upper.durations

    @property
    def mean_duration(self) -> float:
        """Mean demo duration (s)."""
        return self._upper.mean_duration

    @property
    def n_observations(self) -> int:
        """Number of observations conditioned on since the prior."""
        return self._upper.n_observations

    @property
    def observations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(phases, values, noises) conditioned on, as IProMP.observations."""
        return self._upper.observations

    @property
    def duration(self) -> float | None:
        """Duration (s) used by the last condition_on_times, None if never."""
        return self._upper.duration

    def __repr__(self) -> str:
        fitted = f", D={self.n_dims}, k={self.n_observations}" if self.is_fitted else ", unfitted"
        return (
            f"IntervalIProMP(n_basis={self.n_basis}, upper_width={self._upper.width:g}, "
            f"lower_width={self._lower.width:g}, gamma={self.gamma:g}{fitted})"
        )

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write both models, alpha and its history to one .npz file (see model_file)."""
        history = self._require_fitted()
        upper_meta, upper_arrays = self._upper.file_entries("upper.")
        lower_meta, lower_arrays = self._lower.file_entries("lower.")
        metadata = {
            "model": {
                "gamma": self._gamma,
                "alpha0": self._alpha0,
                "unobserved_alpha": self._unobserved_alpha,
                "alpha": history[-1].tolist(),
            },
            "upper": upper_meta,
            "lower": lower_meta,
        }
        write_model_file(
            path, "IntervalIProMP", metadata, {"alpha_history": history, **upper_arrays, **lower_arrays}
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> IntervalIProMP:
        """Read a model written by ``IntervalIProMP.save``; ValueError (ModelFileError) on any
        problem."""
        return cls.from_file_content(read_model_file(path))

    @classmethod
    def from_file_content(cls, content: ModelFileContent) -> IntervalIProMP:
        """Build the model from a read file, checking it holds this class."""
        if content.class_name != cls.__name__:
            raise content.error(f"holds a {content.class_name}, not a {cls.__name__} (use load_model)")
        section = content.field(content.metadata, "model", dict)
        upper = IProMP.from_file_entries(content, content.field(content.metadata, "upper", dict), "upper.")
        lower = IProMP.from_file_entries(content, content.field(content.metadata, "lower", dict), "lower.")
        if (upper.dim_names, upper.observed_dims, upper.n_observations) != (
            lower.dim_names,
            lower.observed_dims,
            lower.n_observations,
        ) or not np.array_equal(upper.observations[0], lower.observations[0]):
            raise content.error("the upper and lower models disagree (dimensions or observations)")
        if upper.width < lower.width:
            raise content.error("the upper model's basis is narrower than the lower model's")
        try:
            model = cls(
                n_basis=upper.n_basis,
                upper_width=upper.width,
                lower_width=lower.width,
                upper_ridge=upper.ridge,
                lower_ridge=lower.ridge,
                cov_reg=upper.cov_reg,
                gamma=content.field(section, "gamma", (int, float)),
                alpha0=content.field(section, "alpha0", (int, float)),
                unobserved_alpha=content.field(section, "unobserved_alpha", str),
            )
        except ModelFileError:
            raise
        except ValueError as error:
            raise content.error(f"invalid model parameters: {error}") from None
        if lower.n_basis != upper.n_basis or lower.cov_reg != upper.cov_reg:
            raise content.error("the upper and lower models differ in n_basis or cov_reg")
        history = content.array("alpha_history", (upper.n_observations + 1, upper.n_dims))
        if np.any(history < 0.0) or np.any(history > 1.0):
            raise content.error("array 'alpha_history' has values outside [0, 1]")
        try:
            alpha = finite_array(content.field(section, "alpha", list), "alpha")
        except ModelFileError:
            raise
        except ValueError as error:
            raise content.error(f"metadata 'alpha' is invalid: {error}") from None
        if alpha.shape != (upper.n_dims,) or not np.array_equal(alpha, history[-1]):
            raise content.error("metadata 'alpha' does not match the last row of 'alpha_history'")
        return model._with(upper, lower, history)
