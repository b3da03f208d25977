"""Ridge regression of each demonstration onto a basis (paper eqs. 6, 14, 15).

Per demonstration i and dimension d, with Psi_i (T_i, N) the basis at z = linspace(0, 1, T_i):
    w_{i,d} = (Psi_i^T Psi_i + lambda I)^-1 Psi_i^T y_{i,d}
solved by Cholesky; demonstrations of equal length share one factorisation and are solved together.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .basis import GaussianBasis


@dataclass(frozen=True)
class RidgeFit:
    """Per-demonstration weights and fit residuals.

    Args:
        weights: (M, D * N), each row the weights of one demo concatenated dimension by dimension.
        residual_var: (D,) mean squared residual per dimension over all samples of all demos
            (units^2).
    """

    weights: np.ndarray
    residual_var: np.ndarray


def fit_weights(basis: GaussianBasis, demos: list[np.ndarray], ridge: float) -> RidgeFit:
    """Ridge-fit every demonstration onto a basis.

    Args:
        basis: the basis (N functions).
        demos: checked (T_i, D) arrays, demo i on phase linspace(0, 1, T_i).
        ridge: the factor lambda >= 0 added to the diagonal of Psi^T Psi.

    Returns:
        The weights of every demo and the residual variance per dimension.

    Raises:
        ValueError: a ridge system is singular (lambda too small for the sample count).
    """
    n_dims = demos[0].shape[1]
    n_basis = basis.n_basis
    weights = np.empty((len(demos), n_dims * n_basis))
    residual_sq = np.zeros(n_dims)
    by_length: dict[int, list[int]] = {}
    for index, demo in enumerate(demos):
        by_length.setdefault(demo.shape[0], []).append(index)
    for length, indices in by_length.items():
        psi = basis.evaluate_unchecked(np.linspace(0.0, 1.0, length))
        gram = psi.T @ psi
        gram[np.diag_indices_from(gram)] += ridge
        try:
            factor = scipy.linalg.cho_factor(gram, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise ValueError(
                f"ridge system is singular for demos of {length} samples with {n_basis} basis "
                f"functions: increase the ridge factor (now {ridge:g})"
            ) from None
        stacked = np.stack([demos[i] for i in indices], axis=1)  # (T, m, D)
        rhs = psi.T @ stacked.reshape(length, -1)  # (N, m * D)
        solved = scipy.linalg.cho_solve(factor, rhs, check_finite=False)  # (N, m * D)
        per_demo = solved.reshape(n_basis, len(indices), n_dims)  # (N, m, D)
        weights[indices] = per_demo.transpose(1, 2, 0).reshape(len(indices), n_dims * n_basis)
        residual = stacked - np.einsum("tn,nmd->tmd", psi, per_demo)
        residual_sq += np.einsum("tmd,tmd->d", residual, residual)
    n_samples = sum(demo.shape[0] for demo in demos)
    return RidgeFit(weights=weights, residual_var=residual_sq / n_samples)
