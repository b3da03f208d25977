"""Ridge fit of demonstrations onto the basis."""
import numpy as np
import pytest

from us_promp_core.basis import GaussianBasis
from us_promp_core.ridge import fit_weights


def test_recovers_weights_of_a_basis_trajectory():
    basis = GaussianBasis(8, 0.1)
    rng = np.random.default_rng(1)
    true = rng.normal(size=(2, 8))  # (D, N)
    demo = basis(np.linspace(0, 1, 61)) @ true.T  # demo[::2] lies on linspace(0, 1, 31)
    fit = fit_weights(basis, [demo, demo[::2]], ridge=1e-12)
    np.testing.assert_allclose(fit.weights[0], true.ravel(), atol=1e-6)
    np.testing.assert_allclose(fit.weights[1], true.ravel(), atol=1e-6)
    np.testing.assert_allclose(fit.residual_var, 0.0, atol=1e-18)


def test_batched_equal_lengths_match_one_by_one_closed_form():
    basis = GaussianBasis(6, 0.15)
    rng = np.random.default_rng(2)
    demos = [rng.normal(size=(n, 3)) for n in (40, 55, 40, 70, 55)]
    ridge = 0.3
    fit = fit_weights(basis, demos, ridge)
    residual_sq = np.zeros(3)
    for i, demo in enumerate(demos):
        psi = basis(np.linspace(0, 1, len(demo)))
        expected = np.linalg.solve(psi.T @ psi + ridge * np.eye(6), psi.T @ demo)  # (N, D)
        np.testing.assert_allclose(fit.weights[i], expected.T.ravel(), rtol=1e-10, atol=1e-12)
        residual_sq += ((demo - psi @ expected) ** 2).sum(axis=0)
    np.testing.assert_allclose(fit.residual_var, residual_sq / sum(len(d) for d in demos), rtol=1e-10)


def test_larger_ridge_shrinks_weights():
    basis = GaussianBasis(10, 0.1)
    demo = np.random.default_rng(3).normal(size=(50, 2))
    small = fit_weights(basis, [demo, demo], 1e-8).weights[0]
    large = fit_weights(basis, [demo, demo], 10.0).weights[0]
    assert np.linalg.norm(large) < np.linalg.norm(small)


def test_singular_system_without_ridge_is_a_value_error():
    basis = GaussianBasis(10, 0.1)
    demo = np.ones((3, 2))  # 3 samples cannot determine 10 weights
    with pytest.raises(ValueError, match="ridge"):
        fit_weights(basis, [demo, demo], 0.0)
