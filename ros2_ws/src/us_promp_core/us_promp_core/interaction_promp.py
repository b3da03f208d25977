"""Interaction ProMP (iProMP): one Gaussian over the weights of all dimensions of both agents.

Model (paper eqs. 2-8): y_t = H_t^T w + e_y, H_t^T = blockdiag(psi(z_t)^T, ..., psi(z_t)^T),
w ~ N(mu_w, Sigma_w) over the weights concatenated dimension by dimension (N weights of dim 0,
then dim 1, ...). Observations of the observed agent (a subset of dimensions) update the whole
weight distribution, and through the cross-covariance the prediction of the unobserved agent.

A model is immutable once fitted: ``condition`` returns a new model and the arrays it exposes are
read-only (fitted arrays are shared, not copied, between a model and its conditioned children).
Input checks, files and the attributes shared with IntervalIProMP are in conditionable.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from . import gaussian
from .basis import GaussianBasis, default_width
from .blas_threads import one_blas_thread
from .conditionable import ConditionableModel, FitInput
from .defaults import IPROMP_DEFAULTS
from .fitted_state import ConditioningState, DemoStatistics, frozen, read_state, state_entries
from .model_file import ModelFileContent, ModelFileError
from .ridge import fit_weights
from .validation import positive_int, positive_scalar

# Floor of the model noise Sigma_y, relative to each dimension's demonstration variance, so the
# predictive covariance used by the likelihood stays positive definite when the basis fits exactly.
OBS_NOISE_FLOOR = 1e-10
# Phase grid on which the weight-covariance jitter is scaled to the demonstrations' trajectory variance.
SCALE_PHASES = np.linspace(0.0, 1.0, 101)


class IProMP(ConditionableModel):
    """Interaction ProMP over D dimensions split into an observed and an unobserved agent.

    Defaults are defaults.IPROMP_DEFAULTS (chosen by cross-validation in the simulation study).
    IntervalIProMP uses its public surface, the protected API of ConditionableModel and five more
    protected methods: ``_basis_rows``, ``_mean_from_basis``, ``_conditioned_on_basis`` (one
    observation at a time on shared basis rows) and ``_entries`` / ``_from_entries`` (file
    sections with an array-name prefix).

    Args:
        n_basis: N Gaussians per dimension.
        width: basis standard deviation in phase units (default: IPROMP_DEFAULTS.width times the
            centre spacing 1 / (N - 1)).
        ridge: ridge factor lambda of the per-demo regression (>= 0).
        cov_reg: weight-covariance regularisation (>= 0): eps_d = cov_reg * s_d is added to the
            diagonal of dimension d's block, s_d the isotropic weight variance whose trajectory
            variance equals the demonstrations' (``_jitter_scale``): the jitter adds cov_reg
            times dimension d's trajectory variance, whatever the units and the basis width.
    """

    def __init__(
        self,
        n_basis: int = IPROMP_DEFAULTS.n_basis,
        width: float | None = None,
        ridge: float = IPROMP_DEFAULTS.ridge,
        cov_reg: float = IPROMP_DEFAULTS.cov_reg,
    ) -> None:
        n_basis = positive_int(n_basis, "n_basis")
        if width is None:
            width = IPROMP_DEFAULTS.width * default_width(n_basis)
        self._basis = GaussianBasis(n_basis, width)
        self._ridge = positive_scalar(ridge, "ridge", allow_zero=True)
        self._cov_reg = positive_scalar(cov_reg, "cov_reg", allow_zero=True)
        self._stats: DemoStatistics | None = None
        self._state: ConditioningState | None = None
        self._observed_cov_factor: np.ndarray | None = None

    # ------------------------------------------------------------------ fitting
    def _fit_checked(self, fit_input: FitInput) -> None:
        n_dims, n_basis = len(fit_input.dim_names), self._basis.n_basis
        ridge = fit_weights(self._basis, fit_input.demos, self._ridge)
        mean = ridge.weights.mean(axis=0)
        centred = ridge.weights - mean
        cov = gaussian.symmetrize(centred.T @ centred / (len(fit_input.demos) - 1))
        cov[np.diag_indices_from(cov)] += np.repeat(self._cov_reg * self._jitter_scale(cov, mean, n_dims), n_basis)
        obs_noise = np.maximum(ridge.residual_var, OBS_NOISE_FLOOR * fit_input.dim_variance)
        self._stats = DemoStatistics(
            observed_dims=fit_input.observed_dims,
            dim_names=fit_input.dim_names,
            prior_mean=frozen(mean),
            prior_cov=frozen(cov),
            obs_noise_var=frozen(obs_noise),
            dim_variance=frozen(fit_input.dim_variance.copy()),
            durations=frozen(fit_input.durations.copy()),
        )
        self._state = ConditioningState.prior(self._stats)
        self._observed_cov_factor = None

    def _jitter_scale(self, cov: np.ndarray, mean: np.ndarray, n_dims: int) -> np.ndarray:
        """The jitter's unit per dimension, (D,) (weight units^2).

        s_d = mean_z psi(z)^T S_dd psi(z) / mean_z psi(z)^T psi(z) over a phase grid, S_dd the
        dimension-d block of the sample covariance: the isotropic weight variance whose
        trajectory variance equals the demonstrations' (averaged over the phase). Measured on the
        trajectory, not on the weights, so it does not grow with the near-invisible weight
        directions of a wide basis. Falls back to the mean squared mean trajectory, then to 1.
        """
        n_basis = self._basis.n_basis
        psi = self._basis.evaluate_unchecked(SCALE_PHASES)
        blocks = np.einsum("dndm->dnm", cov.reshape(n_dims, n_basis, n_dims, n_basis))
        trajectory_var = np.einsum("zn,dnm,zm->d", psi, blocks, psi) / SCALE_PHASES.size
        trajectory_msq = ((psi @ mean.reshape(n_dims, n_basis).T) ** 2).mean(axis=0)
        per_weight = np.einsum("zn,zn->", psi, psi) / SCALE_PHASES.size
        scale = np.where(trajectory_var > 0.0, trajectory_var, np.where(trajectory_msq > 0.0, trajectory_msq, 1.0))
        return scale / per_weight

    def _fit_statistics(self) -> DemoStatistics | None:
        return self._stats

    def _conditioning_state(self) -> ConditioningState:
        if self._state is None:
            raise self._not_fitted()
        return self._state

    def _with_state(self, state: ConditioningState) -> IProMP:
        """A new model sharing the basis and fit statistics, with ``state``."""
        model = object.__new__(type(self))
        model._basis, model._ridge, model._cov_reg = self._basis, self._ridge, self._cov_reg
        model._stats, model._state = self._stats, state
        model._observed_cov_factor = None
        return model

    def _prior(self) -> IProMP:
        return self._with_state(ConditioningState.prior(self._require_fitted()))

    # ------------------------------------------------------------------ conditioning
    @one_blas_thread
    def condition(self, phases: Any, values: Any, noise: Any, sequential: bool = False) -> IProMP:
        """A new model conditioned on observations of the observed agent (eqs. 18-21).

        Args:
            phases: (k,) in [0, 1].
            values: (k, n_observed), columns in the order of observed_dims.
            noise: sensor noise variance (units^2): scalar, (n_observed,) or
                (n_observed, n_observed), the same for every observation; the update adds the
                model noise Sigma_y of the observed dims (a trajectory is H^T w + e_y).
            sequential: apply the observations one at a time (identical result up to rounding);
                the default stacks them into one update.

        Returns:
            The conditioned model (this one is unchanged).
        """
        checked = self._checked_observations(phases, values, noise)
        return self._condition_checked(*checked, None, sequential)

    @one_blas_thread
    def condition_on_times(
        self,
        times: Any,
        values: Any,
        noise: Any,
        duration: Any = None,
        duration_range: Any = None,
        sequential: bool = False,
    ) -> IProMP:
        """Condition on observations at ``times`` of a movement of known or estimated duration.

        Args:
            times: (k,) s since the start, >= 0.
            values, noise, sequential: as for ``condition``.
            duration: the movement's duration (s); default: the maximum-likelihood estimate
                (``estimate_duration``).
            duration_range: (low, high) s searched for the estimate (default: the demos' range).

        Returns:
            The conditioned model, the duration used kept as its ``duration``.
        """
        checked = self._checked_timed_observations(times, values, noise, duration, duration_range)
        return self._condition_checked(*checked, sequential)

    def _condition_checked(
        self,
        phases: np.ndarray,
        values: np.ndarray,
        noise_cov: np.ndarray,
        duration: float | None,
        sequential: bool = False,
    ) -> IProMP:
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
        """Condition on checked inputs whose basis rows psi (k, N) are already evaluated.

        An observation is y = H_o w + e_y + e with the model noise e_y ~ N(0, Sigma_y,o) (eq. 3,
        the part of a trajectory the basis does not represent) and the caller's noise e ~
        N(0, noise_cov), so the update uses Sigma_y,o + noise_cov, as the likelihood does; the
        caller's noise alone is what the observations record.
        """
        stats = self._require_fitted()
        state = self._conditioning_state()
        observed = stats.observed_index
        total_noise = noise_cov + np.diag(stats.obs_noise_var[observed])
        mean, cov = state.mean, state.cov
        if sequential:
            for row in range(phases.size):
                mean, cov = gaussian.condition(
                    mean, cov, psi[row : row + 1], observed, values[row : row + 1], total_noise
                )
        else:
            mean, cov = gaussian.condition(mean, cov, psi, observed, values, total_noise)
        new_state = ConditioningState(
            mean=frozen(mean),
            cov=frozen(cov),
            phases=frozen(np.concatenate([state.phases, phases])),
            values=frozen(np.concatenate([state.values, values])),
            noises=frozen(np.concatenate([state.noises, np.repeat(noise_cov[None], phases.size, axis=0)])),
            duration=state.duration if duration is None else duration,
        )
        return self._with_state(new_state)

    # ------------------------------------------------------------------ likelihood
    def _log_likelihood_checked(self, phases: np.ndarray, values: np.ndarray, noise_cov: np.ndarray) -> float:
        """The joint Gaussian N(H_o mu_w, H_o Sigma_w H_o^T + I (x) (Sigma_y,o + noise)) of the
        observations: the predictive distribution of eq. 8 plus the given noise (units^2)."""
        stats = self._require_fitted()
        state = self._conditioning_state()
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

    # ------------------------------------------------------------------ prediction
    def basis(self, phases: Any) -> np.ndarray:
        """Normalised basis functions.

        Args:
            phases: (len,) in [0, 1].

        Returns:
            Psi (len, N), read-only.
        """
        return self._basis(phases)

    def _basis_rows(self, phases: np.ndarray) -> np.ndarray:
        """Psi (len, N) at checked phases."""
        return self._basis.evaluate_unchecked(phases)

    def _mean_checked(self, phases: np.ndarray) -> np.ndarray:
        return self._mean_from_basis(self._basis.evaluate_unchecked(phases))

    def _mean_from_basis(self, psi: np.ndarray) -> np.ndarray:
        """Predicted mean H_t^T mu_w (len, D) from evaluated basis rows psi (len, N)."""
        stats = self._require_fitted()
        return psi @ self._conditioning_state().mean.reshape(len(stats.dim_names), self._basis.n_basis).T

    def _covariance_checked(self, phases: np.ndarray) -> np.ndarray:
        """H_t^T Sigma_w H_t + Sigma_y at each checked phase, (len, D, D)."""
        psi = self._basis.evaluate_unchecked(phases)
        stats, state = self._require_fitted(), self._conditioning_state()
        n_dims, n_basis = len(stats.dim_names), self._basis.n_basis
        left = psi @ state.cov.reshape(n_dims, n_basis, n_dims * n_basis)  # (D, len, D N)
        cov = (left.reshape(n_dims, -1, n_dims, n_basis) * psi[None, :, None, :]).sum(axis=3)
        cov = cov.transpose(1, 0, 2)  # (len, D, D)
        cov[:, np.arange(n_dims), np.arange(n_dims)] += stats.obs_noise_var
        return 0.5 * (cov + cov.transpose(0, 2, 1))

    def _variance_checked(self, phases: np.ndarray) -> np.ndarray:
        """Diagonal of _covariance_checked, (len, D)."""
        psi = self._basis.evaluate_unchecked(phases)
        stats, state = self._require_fitted(), self._conditioning_state()
        n_dims, n_basis = len(stats.dim_names), self._basis.n_basis
        diagonal_blocks = np.einsum("dndm->dnm", state.cov.reshape(n_dims, n_basis, n_dims, n_basis))
        variance = ((psi @ diagonal_blocks) * psi).sum(axis=2)  # (D, len)
        return variance.T + stats.obs_noise_var

    # ------------------------------------------------------------------ attributes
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
    def weight_mean(self) -> np.ndarray:
        """Current mu_w (D * N,), dimension by dimension (read-only)."""
        self._require_fitted()
        return self._conditioning_state().mean

    @property
    def weight_cov(self) -> np.ndarray:
        """Current Sigma_w (D * N, D * N) (read-only)."""
        self._require_fitted()
        return self._conditioning_state().cov

    @property
    def obs_noise_var(self) -> np.ndarray:
        """Model noise Sigma_y diagonal (D,) (units^2, read-only)."""
        return self._require_fitted().obs_noise_var

    def __repr__(self) -> str:
        fitted = (
            f", D={self.n_dims}, observed={list(self.observed_dims)}, k={self.n_observations}"
            if self.is_fitted
            else ", unfitted"
        )
        return f"{type(self).__name__}(n_basis={self.n_basis}, width={self.width:g}, ridge={self.ridge:g}{fitted})"

    # ------------------------------------------------------------------ file entries
    def _to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        section, arrays = self._entries("")
        return {"model": section}, arrays

    @classmethod
    def _from_arrays(cls, content: ModelFileContent) -> IProMP:
        return cls._from_entries(content, content.field(content.metadata, "model", dict), "")

    def _entries(self, prefix: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(metadata section, arrays) of this fitted model; array names start with ``prefix``."""
        metadata, arrays = state_entries(self._require_fitted(), self._conditioning_state())
        parameters = {"n_basis": self.n_basis, "width": self.width, "ridge": self.ridge, "cov_reg": self.cov_reg}
        return {**parameters, **metadata}, {prefix + name: array for name, array in arrays.items()}

    @classmethod
    def _from_entries(cls, content: ModelFileContent, metadata: dict[str, Any], prefix: str) -> IProMP:
        """The model written by ``_entries`` as the metadata section ``metadata`` and the arrays
        named ``prefix`` + name; ModelFileError on any problem."""
        try:
            model = cls(
                n_basis=content.field(metadata, "n_basis", int),
                width=content.field(metadata, "width", (int, float)),
                ridge=content.field(metadata, "ridge", (int, float)),
                cov_reg=content.field(metadata, "cov_reg", (int, float)),
            )
        except ModelFileError:
            raise
        except ValueError as error:
            raise content.error(f"invalid model parameters: {error}") from None
        model._stats, model._state = read_state(content, metadata, prefix, model.n_basis)
        return model
