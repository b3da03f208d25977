"""Interval iProMP (paper Sec. II.B): an upper (wider basis) and a lower (narrower basis) iProMP
fitted on the same demonstrations, blended per dimension by an adaptive factor alpha in [0, 1]:

    crisp y*_d(z) = alpha_d * upper_d(z) + (1 - alpha_d) * lower_d(z)                 (eq. 22)

Adaptive law (eq. 23, reading Delta y* as the one-step prediction error; docs/method.md), applied
before each observation (z, y) in turn:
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

from typing import Any

import numpy as np

from .basis import default_width
from .conditionable import ConditionableModel, FitInput
from .defaults import INTERVAL_DEFAULTS
from .fitted_state import ConditioningState, DemoStatistics, frozen
from .interaction_promp import IProMP
from .model_file import ModelFileContent, ModelFileError
from .validation import finite_array, positive_int, positive_scalar

UNOBSERVED_ALPHA_MODES = ("mean", "fixed")


class IntervalIProMP(ConditionableModel):
    """Upper and lower iProMPs with an adaptive per-dimension blend alpha.

    Conditioning is always one observation at a time (alpha adapts before each). Defaults are
    defaults.INTERVAL_DEFAULTS (chosen by cross-validation in the simulation study).

    Args:
        n_basis: N Gaussians per dimension (both models).
        upper_width: basis standard deviation of the upper model (phase units), >= lower_width;
            default INTERVAL_DEFAULTS.upper_width times the centre spacing 1 / (N - 1).
        lower_width: basis standard deviation of the lower model (phase units); default
            INTERVAL_DEFAULTS.lower_width times the centre spacing.
        upper_ridge: ridge factor of the upper model (>= 0).
        lower_ridge: ridge factor of the lower model (>= 0).
        cov_reg: relative weight-covariance regularisation of both models (see IProMP).
        gamma: adaptation gain (> 0, dimensionless, see the module docstring).
        alpha0: initial alpha of every dimension, in [0, 1].
        unobserved_alpha: "mean" (shared: mean of the observed dims' alphas) or "fixed".
    """

    def __init__(
        self,
        n_basis: int = INTERVAL_DEFAULTS.n_basis,
        upper_width: float | None = None,
        lower_width: float | None = None,
        upper_ridge: float = INTERVAL_DEFAULTS.upper_ridge,
        lower_ridge: float = INTERVAL_DEFAULTS.lower_ridge,
        cov_reg: float = INTERVAL_DEFAULTS.cov_reg,
        gamma: float = INTERVAL_DEFAULTS.gamma,
        alpha0: float = INTERVAL_DEFAULTS.alpha0,
        unobserved_alpha: str = "mean",
    ) -> None:
        n_basis = positive_int(n_basis, "n_basis")
        spacing = default_width(n_basis)
        if upper_width is None:
            upper_width = INTERVAL_DEFAULTS.upper_width * spacing
        else:
            upper_width = positive_scalar(upper_width, "upper_width")
        if lower_width is None:
            lower_width = INTERVAL_DEFAULTS.lower_width * spacing
        else:
            lower_width = positive_scalar(lower_width, "lower_width")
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
    def _fit_checked(self, fit_input: FitInput) -> None:
        self._upper._fit_checked(fit_input)
        self._lower._fit_checked(fit_input)
        self._alpha_history = frozen(np.full((1, len(fit_input.dim_names)), self._alpha0))

    def _fit_statistics(self) -> DemoStatistics | None:
        return None if self._alpha_history is None else self._upper._fit_statistics()

    def _conditioning_state(self) -> ConditioningState:
        return self._upper._conditioning_state()

    def _history(self) -> np.ndarray:
        """alpha_history; ValueError if not fitted."""
        if self._alpha_history is None:
            raise self._not_fitted()
        return self._alpha_history

    def _with(self, upper: IProMP, lower: IProMP, alpha_history: np.ndarray) -> IntervalIProMP:
        """A new model with these parts and this model's hyper-parameters."""
        model = object.__new__(type(self))
        model._upper, model._lower = upper, lower
        model._gamma, model._alpha0, model._unobserved_alpha = self._gamma, self._alpha0, self._unobserved_alpha
        model._alpha_history = frozen(alpha_history)
        return model

    def _prior(self) -> IntervalIProMP:
        """The fitted, unconditioned model, alpha back to alpha0."""
        n_dims = self._history().shape[1]
        return self._with(self._upper.prior(), self._lower.prior(), np.full((1, n_dims), self._alpha0))

    # ------------------------------------------------------------------ conditioning
    def _condition_checked(
        self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray, duration: float | None
    ) -> IntervalIProMP:
        history = self._history()
        observed = np.asarray(self.observed_dims)
        unobserved = np.asarray(self.unobserved_dims)
        scale = self._upper.dim_variance[observed]
        upper, lower = self._upper, self._lower
        alpha = history[-1].copy()
        new_rows = np.empty((phases.size, alpha.size))
        for row in range(phases.size):
            phase = phases[row : row + 1]
            upper_psi = upper._basis_rows(phase)
            lower_psi = lower._basis_rows(phase)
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

    # ------------------------------------------------------------------ likelihood
    def _log_likelihood_checked(self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray) -> float:
        """a * upper log-likelihood + (1 - a) * lower log-likelihood, a the mean alpha of the
        observed dimensions (a geometric blend of the two likelihoods, as the means blend)."""
        blend = float(self.alpha[np.asarray(self.observed_dims)].mean())
        upper = self._upper._log_likelihood_checked(phases, values, noise_cov)
        lower = self._lower._log_likelihood_checked(phases, values, noise_cov)
        return blend * upper + (1.0 - blend) * lower

    # ------------------------------------------------------------------ prediction
    def basis(self, phases: Any, which: str = "upper") -> np.ndarray:
        """Basis functions of one of the two models.

        Args:
            phases: (len,) in [0, 1].
            which: "upper" or "lower".

        Returns:
            Psi (len, N), read-only.
        """
        if which not in ("upper", "lower"):
            raise ValueError(f"which must be 'upper' or 'lower', got {which!r}")
        return (self._upper if which == "upper" else self._lower).basis(phases)

    def _mean_checked(self, phases: np.ndarray) -> np.ndarray:
        """Crisp prediction alpha * upper + (1 - alpha) * lower per dimension, (len, D)."""
        alpha = self.alpha
        return alpha * self._upper._mean_checked(phases) + (1.0 - alpha) * self._lower._mean_checked(phases)

    def _covariance_checked(self, phases: np.ndarray) -> np.ndarray:
        """Crisp covariance per phase, A C_upper A + B C_lower B with A = diag(sqrt(alpha)),
        B = diag(sqrt(1 - alpha)): positive semidefinite, its diagonal the alpha-weighted mean of
        the two variances (a choice: the paper blends only the means)."""
        alpha = self.alpha
        root_a, root_b = np.sqrt(alpha), np.sqrt(1.0 - alpha)
        upper = self._upper._covariance_checked(phases) * np.outer(root_a, root_a)
        lower = self._lower._covariance_checked(phases) * np.outer(root_b, root_b)
        return upper + lower

    def _variance_checked(self, phases: np.ndarray) -> np.ndarray:
        """alpha * upper variance + (1 - alpha) * lower variance, (len, D)."""
        alpha = self.alpha
        return alpha * self._upper._variance_checked(phases) + (1.0 - alpha) * self._lower._variance_checked(phases)

    # ------------------------------------------------------------------ attributes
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
        return self._history()[-1]

    @property
    def alpha_history(self) -> np.ndarray:
        """Alpha before any observation, then after each, (k + 1, D) (read-only)."""
        return self._history()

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
    def n_basis(self) -> int:
        """N, basis functions per dimension (both models)."""
        return self._upper.n_basis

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

    def __repr__(self) -> str:
        fitted = f", D={self.n_dims}, k={self.n_observations}" if self.is_fitted else ", unfitted"
        return (
            f"IntervalIProMP(n_basis={self.n_basis}, upper_width={self._upper.width:g}, "
            f"lower_width={self._lower.width:g}, gamma={self.gamma:g}{fitted})"
        )

    # ------------------------------------------------------------------ file entries
    def _to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        history = self._history()
        upper_meta, upper_arrays = self._upper._entries("upper.")
        lower_meta, lower_arrays = self._lower._entries("lower.")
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
        return metadata, {"alpha_history": history, **upper_arrays, **lower_arrays}

    @classmethod
    def _from_arrays(cls, content: ModelFileContent) -> IntervalIProMP:
        section = content.field(content.metadata, "model", dict)
        upper = IProMP._from_entries(content, content.field(content.metadata, "upper", dict), "upper.")
        lower = IProMP._from_entries(content, content.field(content.metadata, "lower", dict), "lower.")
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
