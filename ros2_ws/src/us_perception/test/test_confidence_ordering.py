"""Nested-dissection order of the confidence-map lattice: a valid order that CHOLMOD uses, with less fill."""

import numpy as np
import pytest
from cvxopt import cholmod, matrix, spmatrix

from us_perception.confidence.lattice import lattice_pattern
from us_perception.confidence.ordering import nested_dissection_order
from us_perception.confidence.solver import LaplacianSolver


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (5, 9), (30, 17), (254, 256)])
def test_order_is_a_permutation_of_the_unknowns(shape: tuple[int, int]) -> None:
    order = nested_dissection_order(*shape)
    assert order.dtype == np.int64
    assert np.array_equal(np.sort(order), np.arange(shape[0] * shape[1]))


def test_each_separator_comes_after_both_halves_it_separates() -> None:
    # 7 x 7 grid, leaf 1: the middle row (row 3) is the top separator, so it is eliminated last.
    order = nested_dissection_order(7, 7, leaf_size=1)
    assert set(order[-7:]) == set(range(21, 28))
    # The separator of the upper half (rows 0-2, cut at column 3) precedes row 3 and follows its halves.
    position = np.empty(49, dtype=np.int64)
    position[order] = np.arange(49)
    upper_cut = [r * 7 + 3 for r in range(3)]
    upper_left = [r * 7 + c for r in range(3) for c in range(3)]
    assert position[upper_cut].min() > position[upper_left].max()


@pytest.mark.parametrize("bad", [dict(rows=0, cols=3), dict(rows=3, cols=-1), dict(rows=3, cols=3, leaf_size=0)])
def test_bad_grid_raises_value_error(bad: dict) -> None:
    with pytest.raises(ValueError):
        nested_dissection_order(**bad)


def _factor_flops(factor) -> float:
    """sum over the columns of L of colcount^2: the numeric factorisation's flop count, up to a constant."""
    counts = np.bincount(np.asarray(cholmod.getfactor(factor).J).ravel()).astype(float)
    return float(np.sum(counts**2))


def test_cholmod_factor_with_the_order_costs_fewer_flops_than_amd() -> None:
    pattern = lattice_pattern(128, 128)
    n = pattern.n_unknowns
    values = np.ones(pattern.rows.size)
    values[pattern.diag_slot] = 9.0  # any SPD values: the fill depends only on the pattern and order
    a = spmatrix(matrix(values), matrix(pattern.rows.astype(np.int64)), matrix(pattern.cols.astype(np.int64)), (n, n))
    amd = cholmod.symbolic(a, uplo="L")
    cholmod.numeric(a, amd)
    ours = LaplacianSolver(pattern)
    ours.factorise(values)
    assert _factor_flops(ours._factor) < 0.9 * _factor_flops(amd)
    assert cholmod.options.get("nmethods") is None  # the solver restores cvxopt's global options
