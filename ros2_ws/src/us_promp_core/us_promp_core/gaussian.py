"""Linear-Gaussian operations in weight space: observation matrices, conditioning, likelihood.

Weights w ~ N(mu, Sigma), observations y = A w + e, e ~ N(0, R). With S = R + A Sigma A^T:
    K = Sigma A^T S^-1,  mu* = mu + K (y - A mu),  Sigma* = Sigma - K A Sigma      (eqs. 18-21)
and the marginal log-likelihood log N(y | A mu, S). Every solve goes through a Cholesky factor.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """(M + M^T) / 2, as a new array."""
    return 0.5 * (matrix + matrix.T)


def observation_matrix(psi: np.ndarray, dims: np.ndarray, n_dims: int) -> np.ndarray:
    """Stacked H^T rows for k phases and the given dimensions, (k * len(dims), n_dims * N).

    Row i * len(dims) + j holds the basis row psi[i] (N,) in the weight block of dimension
    dims[j] (observation-major order, matching ``values.ravel()`` for values (k, len(dims))).
    """
    n_points, n_basis = psi.shape
    matrix = np.zeros((n_points, len(dims), n_dims, n_basis))
    matrix[:, np.arange(len(dims)), dims, :] = psi[:, None, :]
    return matrix.reshape(n_points * len(dims), n_dims * n_basis)


def _cholesky(matrix: np.ndarray, what: str) -> tuple[np.ndarray, bool]:
    try:
        return scipy.linalg.cho_factor(matrix, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise ValueError(
            f"{what} is not positive definite (numerically singular): give a larger observation "
            "noise or remove repeated observations at the same phase"
        ) from None


def condition(
    mean: np.ndarray, cov: np.ndarray, obs_matrix: np.ndarray, obs: np.ndarray, obs_cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Posterior (mean (P,), cov (P, P)) of w given y = obs (m,) = A w + e, e ~ N(0, obs_cov)."""
    gain_t = cov @ obs_matrix.T  # Sigma A^T, (P, m)
    innovation = symmetrize(obs_matrix @ gain_t + obs_cov)
    factor = _cholesky(innovation, "innovation covariance R + A Sigma A^T")
    solved = scipy.linalg.cho_solve(factor, gain_t.T, check_finite=False)  # S^-1 A Sigma, (m, P)
    new_mean = mean + solved.T @ (obs - obs_matrix @ mean)
    new_cov = symmetrize(cov - gain_t @ solved)
    return new_mean, new_cov


def block_log_likelihood(
    mean: np.ndarray,
    cov_factor: np.ndarray,
    psi: np.ndarray,
    values: np.ndarray,
    noise_cov: np.ndarray,
) -> float:
    """log N(vec(values) | A mean, A Sigma A^T + I_k (x) noise_cov) for block observations.

    b dimensions share one basis: observation i is y_i = (I_b (x) psi_i^T) w + e_i, with
    mean (b * N,) and Sigma = L L^T (``cov_factor`` L lower, (b N, b N)) over those dimensions'
    weights (dimension by dimension), psi (k, N), values (k, b), noise_cov (b, b) positive
    definite. By the Woodbury identity and the determinant lemma, with P = noise_cov^-1 (from its
    b x b Cholesky factor), r_i = y_i - (I (x) psi_i^T) mean:
        M = I + L^T (P (x) Psi^T Psi) L,   v = L^T vec(P R^T Psi)
        r^T S^-1 r = sum_i r_i^T P r_i - v^T M^-1 v,   log|S| = k log|noise_cov| + log|M|
    so the cost is O(k N^2 + (b N)^3), whatever the number k of observations.
    """
    n_points, n_basis = psi.shape
    block = values.shape[1]
    noise_factor = _cholesky(noise_cov, "observation noise (model noise + given noise)")[0]
    whitener = scipy.linalg.solve_triangular(noise_factor, np.eye(block), lower=True, check_finite=False)
    precision = whitener.T @ whitener
    residual = values - psi @ mean.reshape(block, n_basis).T  # (k, b)
    weighted = residual @ precision
    projected = cov_factor.T @ (weighted.T @ psi).ravel()
    capacitance = cov_factor.T @ np.kron(precision, psi.T @ psi) @ cov_factor
    capacitance[np.diag_indices_from(capacitance)] += 1.0
    cap_factor = _cholesky(symmetrize(capacitance), "Woodbury capacitance matrix")
    quad = float(np.sum(weighted * residual)) - float(
        projected @ scipy.linalg.cho_solve(cap_factor, projected, check_finite=False)
    )
    log_det = n_points * 2.0 * np.sum(np.log(np.diag(noise_factor))) + 2.0 * np.sum(
        np.log(np.diag(cap_factor[0]))
    )
    return -0.5 * (quad + log_det + values.size * np.log(2.0 * np.pi))
