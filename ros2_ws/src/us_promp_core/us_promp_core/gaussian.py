"""Linear-Gaussian operations in weight space: conditioning and the observation likelihood.

Weights w ~ N(mu, Sigma), observations y = A w + e, e ~ N(0, R). With S = R + A Sigma A^T:
    K = Sigma A^T S^-1,  mu* = mu + K (y - A mu),  Sigma* = Sigma - K A Sigma      (eqs. 18-21)
and the marginal log-likelihood log N(y | A mu, S). Every solve goes through a Cholesky factor
(LAPACK potrf / trtrs / potrs called directly: these matrices are small and the generic scipy
wrappers cost more than the arithmetic).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """(M + M^T) / 2, as a new array."""
    return 0.5 * (matrix + matrix.T)


def cholesky_lower(matrix: np.ndarray, what: str) -> np.ndarray:
    """Lower Cholesky factor of a symmetric positive definite matrix.

    Args:
        matrix: (n, n), symmetric.
        what: what the matrix is, for the error message.

    Returns:
        L (n, n), L L^T = matrix, upper triangle zeroed.

    Raises:
        ValueError: the matrix is not numerically positive definite.
    """
    factor, info = lapack.dpotrf(matrix, lower=1, clean=1)
    if info != 0:
        raise ValueError(
            f"{what} is not positive definite (numerically singular): give a larger observation "
            "noise or remove repeated observations at the same phase"
        )
    return factor


def _solve_lower(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """L^-1 rhs for a lower-triangular factor L."""
    solution, info = lapack.dtrtrs(factor, rhs, lower=1)
    if info != 0:
        raise ValueError("triangular solve failed: singular Cholesky factor")
    return solution


def dims_index(dims: np.ndarray) -> slice | np.ndarray:
    """An index selecting some dimensions' blocks.

    Args:
        dims: (b,) dimension indices, ascending or not.

    Returns:
        A slice when they are consecutive (so selecting them makes a view, not a copy), else
        ``dims``.
    """
    if dims.size and dims.size == dims[-1] - dims[0] + 1 and np.all(np.diff(dims) == 1):
        return slice(int(dims[0]), int(dims[-1]) + 1)
    return dims


def condition(
    mean: np.ndarray,
    cov: np.ndarray,
    psi: np.ndarray,
    dims: slice | np.ndarray,
    values: np.ndarray,
    noise_cov: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Posterior of the weights given block observations.

    The weights are D blocks of N (dimension by dimension, P = D N). Observation i (k of them) is
    values[i] (b,) = A_i w + e_i, A_i the rows of H^T(z_i) for the b dimensions ``dims`` (basis
    row psi[i] in the block of each of those dimensions), e_i ~ N(0, noise_cov) independent.
    The block structure replaces a dense (k b, P) matrix, so A Sigma costs O(k b N P). With
    S = A Sigma A^T + R = C C^T and W = C^-1 A Sigma:
        mu* = mu + W^T C^-1 (y - A mu),   Sigma* = Sigma - W^T W
    and W^T W is computed as a symmetric rank-k product (numpy uses BLAS syrk for X.T @ X), so
    Sigma* stays exactly symmetric when Sigma is.

    Args:
        mean: prior mean (P,).
        cov: prior covariance (P, P).
        psi: basis rows (k, N) at the observation phases.
        dims: the observed dimensions, an index from dims_index.
        values: (k, b) observed values.
        noise_cov: (b, b) observation noise covariance (units^2).

    Returns:
        (posterior mean (P,), posterior covariance (P, P)).

    Raises:
        ValueError: S is not numerically positive definite.
    """
    whitened, step, _ = _whitened_update(mean, cov, psi, dims, values, noise_cov)
    return mean + whitened.T @ step, cov - whitened.T @ whitened


def _whitened_update(
    mean: np.ndarray,
    cov: np.ndarray,
    psi: np.ndarray,
    dims: slice | np.ndarray,
    values: np.ndarray,
    noise_cov: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(W = C^-1 A Sigma (k b, P), e = C^-1 (y - A mu) (k b,), C (k b, k b)) with
    S = A Sigma A^T + R = C C^T, for the arguments of ``condition``."""
    n_points, n_basis = psi.shape
    n_weights, block = mean.size, values.shape[1]
    n_dims = n_weights // n_basis
    size = n_points * block
    cov_rows = cov.reshape(n_dims, n_basis, n_weights)[dims]  # (b, N, P)
    a_sigma = (psi @ cov_rows).transpose(1, 0, 2).reshape(size, n_weights)  # A Sigma, (k b, P)
    cols = a_sigma.reshape(size, n_dims, n_basis)[:, dims]  # (k b, b, N)
    innovation = (cols @ psi.T).transpose(0, 2, 1).reshape(size, size)  # A Sigma A^T
    diagonal_blocks = innovation.reshape(n_points, block, n_points, block)
    points = np.arange(n_points)
    diagonal_blocks[points, :, points, :] += noise_cov
    factor = cholesky_lower(symmetrize(innovation), "innovation covariance R + A Sigma A^T")
    whitened = _solve_lower(factor, a_sigma)
    predicted = psi @ mean.reshape(n_dims, n_basis)[dims].T  # (k, b)
    step = _solve_lower(factor, (values - predicted).ravel())
    return whitened, step, factor


@dataclass(frozen=True)
class PrefixPosteriors:
    """What conditioning on the first observations, one prefix after another, gives.

    Args:
        onestep: (k, b) prediction of each observation from the ones before it (the mean of
            y_i given y_0..y_{i-1}).
        means: (F, P) posterior weight mean after each prefix.
    """

    onestep: np.ndarray
    means: np.ndarray


def prefix_posteriors(
    mean: np.ndarray,
    cov: np.ndarray,
    psi: np.ndarray,
    dims: slice | np.ndarray,
    values: np.ndarray,
    noise_cov: np.ndarray,
    counts: np.ndarray,
) -> PrefixPosteriors:
    """Sequential conditioning on block observations in their order, from one factorisation.

    With S = A Sigma A^T + R = C C^T over all k observations (as ``condition``), the leading
    block of C is the factor of any prefix's S, so with W = C^-1 A Sigma and e = C^-1 (y - A mu)
    the posterior mean after the first n observations is mu + W[:n]^T e[:n] (a cumulative sum),
    and the one-step prediction of observation i is y_i - C_ii e_i (C_ii its b x b diagonal
    block). Equal to conditioning one observation at a time (up to rounding), in one O((k b)^3)
    factorisation instead of k updates.

    Args:
        mean, cov, psi, dims, values, noise_cov: as for ``condition``.
        counts: (F,) prefix lengths, each in [0, k].

    Returns:
        The one-step predictions and the posterior means after each prefix.

    Raises:
        ValueError: S is not numerically positive definite.
    """
    return _prefixes(mean, cov, psi, dims, values, noise_cov, counts)[0]


def _prefixes(mean: np.ndarray, cov: np.ndarray, psi: np.ndarray, dims: slice | np.ndarray, values: np.ndarray,
              noise_cov: np.ndarray, counts: np.ndarray) -> tuple[PrefixPosteriors, np.ndarray, np.ndarray]:
    """`prefix_posteriors`, plus the whitened residual e = C^-1 (y - A mu) and the factor C it came from."""
    n_points, block = values.shape
    whitened, step, factor = _whitened_update(mean, cov, psi, dims, values, noise_cov)
    points = np.arange(n_points)
    own = factor.reshape(n_points, block, n_points, block)[points, :, points, :]  # (k, b, b)
    onestep = values - np.einsum("kij,kj->ki", own, step.reshape(n_points, block))
    cumulative = np.cumsum(whitened * step[:, None], axis=0)
    rows = np.asarray(counts, dtype=int) * block - 1
    means = np.where((rows >= 0)[:, None], mean + cumulative[np.maximum(rows, 0)], mean)
    return PrefixPosteriors(onestep=onestep, means=means), step, factor


def block_log_likelihood(
    mean: np.ndarray,
    cov_factor: np.ndarray,
    psi: np.ndarray,
    values: np.ndarray,
    noise_cov: np.ndarray,
) -> float:
    """log N(vec(values) | A mean, A Sigma A^T + I_k (x) noise_cov) for block observations.

    b dimensions share one basis: observation i is y_i = (I_b (x) psi_i^T) w + e_i. By the
    Woodbury identity and the determinant lemma, with P = noise_cov^-1 (from its b x b Cholesky
    factor), r_i = y_i - (I (x) psi_i^T) mean:
        M = I + L^T (P (x) Psi^T Psi) L,   v = L^T vec(P R^T Psi)
        r^T S^-1 r = sum_i r_i^T P r_i - v^T M^-1 v,   log|S| = k log|noise_cov| + log|M|
    so the cost is O(k N^2 + (b N)^3), whatever the number k of observations.

    Args:
        mean: (b * N,) mean of those dimensions' weights, dimension by dimension.
        cov_factor: L (b N, b N), lower, Sigma = L L^T over the same weights.
        psi: basis rows (k, N).
        values: (k, b) observed values.
        noise_cov: (b, b) positive definite noise covariance (units^2).

    Returns:
        The log-likelihood.
    """
    n_points, n_basis = psi.shape
    block = values.shape[1]
    noise_factor = cholesky_lower(noise_cov, "observation noise (model noise + given noise)")
    whitener = _solve_lower(noise_factor, np.eye(block))
    precision = whitener.T @ whitener
    residual = values - psi @ mean.reshape(block, n_basis).T  # (k, b)
    weighted = residual @ precision
    projected = cov_factor.T @ (weighted.T @ psi).ravel()
    capacitance = cov_factor.T @ np.kron(precision, psi.T @ psi) @ cov_factor
    capacitance[np.diag_indices_from(capacitance)] += 1.0
    cap_factor = cholesky_lower(symmetrize(capacitance), "Woodbury capacitance matrix")
    half = _solve_lower(cap_factor, projected)
    quad = float(np.sum(weighted * residual)) - float(half @ half)
    log_det = n_points * 2.0 * np.sum(np.log(np.diag(noise_factor))) + 2.0 * np.sum(
        np.log(np.diag(cap_factor))
    )
    return -0.5 * (quad + log_det + values.size * np.log(2.0 * np.pi))


def prefix_log_evidence(
    mean: np.ndarray,
    cov: np.ndarray,
    psi: np.ndarray,
    dims: slice | np.ndarray,
    values: np.ndarray,
    noise_cov: np.ndarray,
    counts: np.ndarray,
) -> tuple[PrefixPosteriors, np.ndarray]:
    """``prefix_posteriors`` plus the marginal log-likelihood of each prefix, from one factorisation.

    With S = C C^T over all k observations and e = C^-1 (y - A mu) (as ``prefix_posteriors``),
    the first n observations have log N(y_1..n | A mu, S_1..n) = -0.5 (|e[:n b]|^2
    + 2 sum log diag C[:n b] + n b log 2 pi): cumulative sums, so every prefix's evidence costs
    nothing beyond the factorisation (Bayesian model averaging over models of the same data).

    Args:
        mean, cov, psi, dims, values, noise_cov, counts: as for ``prefix_posteriors``.

    Returns:
        (the posteriors as ``prefix_posteriors`` gives them, (F,) log-evidence of each prefix; 0 for
        an empty prefix).

    Raises:
        ValueError: S is not numerically positive definite.
    """
    posteriors, step, factor = _prefixes(mean, cov, psi, dims, values, noise_cov, counts)
    block = values.shape[1]
    terms = step**2 + 2.0 * np.log(np.diag(factor)) + np.log(2.0 * np.pi)
    evidence = np.concatenate([[0.0], -0.5 * np.cumsum(terms)])[np.asarray(counts, dtype=int) * block]
    return posteriors, evidence
