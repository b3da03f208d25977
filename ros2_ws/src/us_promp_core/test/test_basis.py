"""Normalised Gaussian basis."""
import numpy as np
import pytest

from us_promp_core import GaussianBasis, default_width


def test_rows_sum_to_one_and_shape():
    basis = GaussianBasis(12, 0.05)
    psi = basis(np.linspace(0.0, 1.0, 37))
    assert psi.shape == (37, 12)
    np.testing.assert_allclose(psi.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all(psi >= 0.0)


def test_formula_and_centres():
    basis = GaussianBasis(5, 0.2)
    np.testing.assert_allclose(basis.centres, [0.0, 0.25, 0.5, 0.75, 1.0])
    z = np.array([0.0, 0.3, 1.0])
    raw = np.exp(-((z[:, None] - basis.centres) ** 2) / (2 * 0.2**2))
    np.testing.assert_allclose(basis(z), raw / raw.sum(axis=1, keepdims=True), rtol=1e-12)


def test_each_function_peaks_at_its_centre():
    basis = GaussianBasis(9, default_width(9))
    psi = basis(basis.centres.copy())
    assert np.all(np.argmax(psi, axis=1) == np.arange(9))


def test_very_narrow_width_stays_finite():
    psi = GaussianBasis(10, 1e-4)(np.linspace(0.0, 1.0, 50))
    assert np.all(np.isfinite(psi))
    np.testing.assert_allclose(psi.sum(axis=1), 1.0)


def test_wider_width_is_smoother():
    z = np.linspace(0.0, 1.0, 200)
    narrow, wide = GaussianBasis(10, 0.03)(z), GaussianBasis(10, 0.2)(z)
    assert np.abs(np.diff(wide[:, 4])).max() < np.abs(np.diff(narrow[:, 4])).max()


@pytest.mark.parametrize("phases", [[-0.1, 0.5], [0.5, 1.0001], [np.nan], [[0.1, 0.2]], []])
def test_bad_phases(phases):
    with pytest.raises(ValueError):
        GaussianBasis(5, 0.1)(phases)


@pytest.mark.parametrize("n_basis, width", [(0, 0.1), (5, 0.0), (5, -1.0), (2.5, 0.1), (True, 0.1)])
def test_bad_parameters(n_basis, width):
    with pytest.raises(ValueError):
        GaussianBasis(n_basis, width)
