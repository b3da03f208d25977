"""Sparse Cholesky (CHOLMOD through cvxopt) for the confidence-map system of one image shape.

The matrix pattern is fixed by the shape (see lattice.py), so the symbolic analysis (elimination
tree, supernodes) is done once here, with the nested-dissection order of ordering.py in place of
CHOLMOD's own AMD, and every frame only refactorises the numbers and solves. The system matrix
is built from arrays once; afterwards its value array is overwritten in place (no per-frame
conversion through Python lists).
"""

from __future__ import annotations

import numpy as np
from cvxopt import cholmod, matrix, spmatrix

from .lattice import LatticePattern
from .ordering import nested_dissection_order


class LaplacianSolver:
    """Solves A x = b for the lower-triangular CSC pattern of one LatticePattern (not thread-safe)."""

    def __init__(self, pattern: LatticePattern) -> None:
        self.pattern = pattern
        n = pattern.n_unknowns
        placeholder = matrix(np.ones(pattern.rows.size))
        rows = matrix(pattern.rows.astype(np.int64))
        cols = matrix(pattern.cols.astype(np.int64))
        # The values are placeholders: the symbolic analysis only reads the pattern.
        self._matrix = spmatrix(placeholder, rows, cols, (n, n))
        # cvxopt stores CSC with sorted rows; the pattern's value slots rely on that order.
        if not (np.array_equal(np.asarray(self._matrix.I).ravel(), pattern.rows)
                and np.array_equal(np.asarray(self._matrix.J).ravel(), pattern.cols)):
            raise RuntimeError("cvxopt reordered the confidence-map pattern; value slots would be wrong")
        order = matrix(nested_dissection_order(pattern.height - 2, pattern.width))
        # nmethods = 1: CHOLMOD takes the given order (by default it also tries AMD and keeps the one it rates best).
        previous = dict(cholmod.options)
        cholmod.options["nmethods"] = 1
        try:
            self._factor = cholmod.symbolic(self._matrix, p=order, uplo="L")
        finally:
            cholmod.options.clear()
            cholmod.options.update(previous)

    def factorise(self, values: np.ndarray) -> None:
        """Numeric Cholesky factorisation of A with new lower-triangle values (CSC slot order)."""
        self._matrix.V = matrix(values)
        cholmod.numeric(self._matrix, self._factor)

    def apply_inverse(self, rhs: np.ndarray) -> np.ndarray:
        """x = A^-1 rhs with the current factor (float64, n_unknowns)."""
        solution = matrix(np.asarray(rhs, dtype=np.float64))
        cholmod.solve(self._factor, solution)
        return np.asarray(solution).ravel()

    def solve(self, values: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Refactorise with new lower-triangle values and return x = A^-1 rhs.

        Args:
            values: the lower-triangle values of A (CSC slot order).
            rhs: the right-hand side b (n_unknowns,).

        Returns:
            x (n_unknowns,), float64.
        """
        self.factorise(values)
        return self.apply_inverse(rhs)
