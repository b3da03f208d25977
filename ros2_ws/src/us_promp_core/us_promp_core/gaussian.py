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


def log_likelihood(
    mean: np.ndarray,
    cov_factor: np.ndarray,
    obs_matrix: np.ndarray,
    obs: np.ndarray,
    noise_block: np.ndarray,
) -> float:
    """log N(obs | A mean, A Sigma A^T + R), R = blockdiag(noise_block, ..., noise_block).

    ``cov_factor`` is the lower Cholesky factor L of Sigma (P, P); ``noise_block`` (b, b) is the
    positive-definite noise of one observation, repeated for the k = m / b observations (obs is in
    observation-major order). Uses the Woodbury identity and the determinant lemma, so the cost is
    O(m P^2) rather than O(m^3):
        S^-1 = R^-1 - R^-1 B M^-1 B^T R^-1,  log|S| = log|R| + log|M|,  B = A L,  M = I + B^T R^-1 B.
    """
    block = noise_block.shape[0]
    n_points = obs.shape[0] // block
    noise_factor = _cholesky(noise_block, "observation noise (model noise + given noise)")

    def noise_solve(matrix: np.ndarray) -> np.ndarray:
        """R^-1 matrix for (m, c) ``matrix``."""
        cols = matrix.shape[1]
        grouped = matrix.reshape(n_points, block, cols).transpose(1, 0, 2).reshape(block, -1)
        solved = scipy.linalg.cho_solve(noise_factor, grouped, check_finite=False)
        return solved.reshape(block, n_points, cols).transpose(1, 0, 2).reshape(-1, cols)

    residual = (obs - obs_matrix @ mean)[:, None]
    scaled = obs_matrix @ cov_factor  # B, (m, P)
    r_inv_b = noise_solve(scaled)
    r_inv_res = noise_solve(residual)
    capacitance = scaled.T @ r_inv_b
    capacitance[np.diag_indices_from(capacitance)] += 1.0
    cap_factor = _cholesky(symmetrize(capacitance), "Woodbury capacitance matrix")
    projected = scaled.T @ r_inv_res
    quad = float(residual[:, 0] @ r_inv_res[:, 0]) - float(
        projected[:, 0] @ scipy.linalg.cho_solve(cap_factor, projected, check_finite=False)[:, 0]
    )
    log_det = n_points * 2.0 * np.sum(np.log(np.diag(noise_factor[0]))) + 2.0 * np.sum(
        np.log(np.diag(cap_factor[0]))
    )
    return -0.5 * (quad + log_det + obs.shape[0] * np.log(2.0 * np.pi))
