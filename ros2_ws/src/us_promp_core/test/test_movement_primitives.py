"""Agreement with movement_primitives.promp.ProMP (PyPI movement-primitives) on a single agent.

movement_primitives places N centres on linspace(0, 1, N) and uses exp(-(z - c)^2 / (2 h)) with
h = -1 / (8 N^2 ln(overlap)), overlap = 0.7, normalised per step: our width is sqrt(h). Its
``weights`` is the same ridge regression (on the block-diagonal basis); it has no closed-form fit
of the weight distribution (``imitate`` is EM), so the distribution is the sample mean and the
unbiased sample covariance of its per-demo weights, as ours is with cov_reg = 0.
"""
import numpy as np
import pytest

from us_promp_core import IProMP
from us_promp_core import gaussian

promp = pytest.importorskip("movement_primitives.promp")

N_BASIS, RIDGE = 9, 1e-8


def mp_width(n_basis, overlap=0.7):
    return float(np.sqrt(-1.0 / (8.0 * n_basis**2 * np.log(overlap))))


@pytest.fixture
def shared(make_demos):
    demos = [demo[:, :3] for demo in make_demos(20, seed=3)]
    ours = IProMP(n_basis=N_BASIS, width=mp_width(N_BASIS), ridge=RIDGE, cov_reg=0.0).fit(demos, [0])
    theirs = promp.ProMP(n_dims=3, n_weights_per_dim=N_BASIS)
    weights = np.array([theirs.weights(np.linspace(0, 1, len(d)), d, lmbda=RIDGE) for d in demos])
    theirs.from_weight_distribution(weights.mean(axis=0), np.cov(weights, rowvar=False))
    return ours, theirs, demos


def test_same_basis():
    theirs = promp.ProMP(n_dims=1, n_weights_per_dim=N_BASIS)
    z = np.linspace(0, 1, 57)
    ours = IProMP(n_basis=N_BASIS, width=mp_width(N_BASIS)).basis(z)
    np.testing.assert_allclose(ours, theirs._rbfs_1d_sequence(z.copy()).T, rtol=1e-12, atol=1e-15)


def test_same_weight_distribution_and_trajectories(shared):
    ours, theirs, _ = shared
    np.testing.assert_allclose(ours.weight_mean, theirs.weight_mean, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(ours.weight_cov, theirs.weight_cov, rtol=1e-6, atol=1e-9)
    z = np.linspace(0, 1, 101)
    np.testing.assert_allclose(ours.mean_trajectory(z), theirs.mean_trajectory(z.copy()), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(
        ours.variance_trajectory(z) - ours.obs_noise_var, theirs.var_trajectory(z.copy()), rtol=1e-6, atol=1e-10
    )


def test_same_conditioning_on_a_full_state(shared):
    ours, theirs, _ = shared
    y, y_cov, t = np.array([0.4, 0.2, 1.1]), np.diag([1e-3, 2e-3, 1e-3]), 0.35
    conditioned = theirs.condition_position(y, y_cov=y_cov, t=t, t_max=1.0)
    mean, cov = gaussian.condition(ours.weight_mean, ours.weight_cov, ours.basis([t]), np.arange(3), y[None], y_cov)
    np.testing.assert_allclose(mean, conditioned.weight_mean, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(cov, conditioned.weight_cov, rtol=1e-6, atol=1e-10)
