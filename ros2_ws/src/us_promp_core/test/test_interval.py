"""IntervalIProMP: upper/lower models, crisp blend and the adaptive alpha law."""
import numpy as np
import pytest

from us_promp_core import IntervalIProMP, IProMP


def step_demo(rng, n_samples):
    """Observed dim 0: a sharp step (a narrow basis fits it better); dims 1-2 follow it."""
    z = np.linspace(0, 1, n_samples)
    a, c = rng.normal(1, 0.2), rng.normal(0.5, 0.05)
    step = a / (1 + np.exp(-(z - c) / 0.015))
    return np.stack([step, 2 * step + 0.1 * rng.normal(), a * z], 1) + rng.normal(0, 0.005, (n_samples, 3))


@pytest.fixture
def step_demos():
    rng = np.random.default_rng(0)
    return [step_demo(rng, int(rng.integers(90, 110))) for _ in range(15)]


@pytest.fixture
def step_test():
    return step_demo(np.random.default_rng(99), 100)


def test_defaults_and_structure(demos):
    model = IntervalIProMP().fit(demos, [0, 1])
    assert isinstance(model.upper, IProMP) and isinstance(model.lower, IProMP)
    assert model.upper.width > model.lower.width
    assert model.upper.ridge == 1e-6 and model.lower.ridge == 1.0 and model.gamma == 10.0
    np.testing.assert_array_equal(model.alpha, np.full(4, 0.5))
    assert model.alpha.shape == (4,) and model.alpha_history.shape == (1, 4)
    assert model.basis(np.linspace(0, 1, 9)).shape == (9, 15)
    assert not np.allclose(model.basis([0.3], which="upper"), model.basis([0.3], which="lower"))


def test_upper_and_lower_are_conditioned_like_plain_ipromps(demos):
    kwargs = dict(n_basis=12, upper_width=0.12, lower_width=0.05, upper_ridge=1e-3, lower_ridge=1e-7)
    model = IntervalIProMP(**kwargs).fit(demos, [0, 1])
    z, y = np.array([0.1, 0.3, 0.5]), np.array([[0.3, 0.0], [0.6, 0.1], [0.9, 0.3]])
    post = model.condition(z, y, 1e-3)
    upper = IProMP(n_basis=12, width=0.12, ridge=1e-3).fit(demos, [0, 1]).condition(z, y, 1e-3)
    lower = IProMP(n_basis=12, width=0.05, ridge=1e-7).fit(demos, [0, 1]).condition(z, y, 1e-3)
    np.testing.assert_allclose(post.upper.weight_mean, upper.weight_mean, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(post.lower.weight_cov, lower.weight_cov, rtol=1e-8, atol=1e-12)
    assert post.n_observations == 3 and model.n_observations == 0


def test_crisp_prediction_blends_upper_and_lower(demos):
    post = IntervalIProMP().fit(demos, [0, 1]).condition([0.2, 0.4], [[0.5, 0.05], [0.9, 0.15]], 1e-4)
    z = np.linspace(0, 1, 21)
    expected = post.alpha * post.upper.mean_trajectory(z) + (1 - post.alpha) * post.lower.mean_trajectory(z)
    np.testing.assert_allclose(post.mean_trajectory(z), expected, rtol=1e-12)
    expected_var = post.alpha * post.upper.variance_trajectory(z) + (1 - post.alpha) * post.lower.variance_trajectory(z)
    np.testing.assert_allclose(post.variance_trajectory(z), expected_var, rtol=1e-12)


def test_alpha_law_first_step_by_hand(demos):
    model = IntervalIProMP(gamma=3.0, alpha0=0.4).fit(demos, [1, 0])
    z, y = 0.35, np.array([0.2, 1.1])  # columns: dim 1, dim 0
    u, l = model.upper.mean_trajectory([z])[0], model.lower.mean_trajectory([z])[0]
    obs = [1, 0]
    crisp = 0.4 * u[obs] + 0.6 * l[obs]
    expected_obs = np.clip(0.4 + 3.0 * (y - crisp) * (u[obs] - l[obs]) / model.dim_variance[obs], 0, 1)
    post = model.condition([z], [y], 1e-4)
    np.testing.assert_allclose(post.alpha[obs], expected_obs, rtol=1e-12)
    np.testing.assert_allclose(post.alpha[[2, 3]], expected_obs.mean(), rtol=1e-12)
    np.testing.assert_array_equal(post.alpha_history[0], np.full(4, 0.4))


def test_alpha_stays_in_unit_interval_with_huge_gain(demos, new_trajectory):
    model = IntervalIProMP(gamma=1e6).fit(demos, [0, 1])
    z = np.linspace(0, 1, 100)
    idx = np.arange(0, 100, 3)
    post = model.condition(z[idx], new_trajectory[idx][:, :2] + 0.3, 1e-4)
    history = post.alpha_history
    assert history.shape == (idx.size + 1, 4)
    assert np.all((history >= 0.0) & (history <= 1.0))
    assert np.any((history == 0.0) | (history == 1.0))  # the bounds are reached, and held


def test_alpha_moves_towards_the_narrow_model_when_it_predicts_better(step_demos, step_test):
    model = IntervalIProMP(gamma=20.0, lower_ridge=1e-6).fit(step_demos, [0])  # a lightly ridged narrow model
    z = np.linspace(0, 1, 100)
    idx = np.arange(0, 100, 4)
    post = model.condition(z[idx], step_test[idx][:, :1], 1e-4)
    assert post.alpha[0] < 0.15
    # the lower model's one-step errors at the observations are indeed smaller
    errors = {"upper": [], "lower": []}
    for k, i in enumerate(idx):
        partial = model.condition(z[idx[:k]], step_test[idx[:k]][:, :1], 1e-4) if k else model
        for name in errors:
            errors[name].append(abs(getattr(partial, name).mean_trajectory([z[i]])[0, 0] - step_test[i, 0]))
    assert np.sum(errors["lower"]) < np.sum(errors["upper"])


def test_alpha_moves_towards_the_upper_model_when_the_lower_is_biased(step_demos, step_test):
    # gamma 1: the wide upper model does not interpolate the step (its model noise enters the
    # update), so its one-step errors are not ~0 and a larger gain swings alpha across [0, 1]
    model = IntervalIProMP(gamma=1.0, lower_ridge=30.0).fit(step_demos, [0])  # lower shrunk to 0
    z = np.linspace(0, 1, 100)
    idx = np.arange(0, 100, 4)
    post = model.condition(z[idx], step_test[idx][:, :1], 1e-4)
    assert post.alpha[0] > 0.8


def test_observation_order_changes_alpha_not_the_posteriors(demos, new_trajectory):
    model = IntervalIProMP(gamma=50.0).fit(demos, [0, 1])
    idx = np.array([5, 20, 40, 60])
    z, y = idx / 99.0, new_trajectory[idx][:, :2] + 0.1
    forward, backward = model.condition(z, y, 1e-4), model.condition(z[::-1], y[::-1], 1e-4)
    np.testing.assert_allclose(forward.upper.weight_mean, backward.upper.weight_mean, rtol=1e-8, atol=1e-10)
    assert not np.allclose(forward.alpha, backward.alpha)


def test_unobserved_alpha_modes(demos, new_trajectory):
    idx = np.arange(0, 60, 6)
    z, y = idx / 99.0, new_trajectory[idx][:, :2] + 0.2
    mean_mode = IntervalIProMP(gamma=50.0).fit(demos, [0, 1]).condition(z, y, 1e-4)
    np.testing.assert_allclose(mean_mode.alpha[[2, 3]], mean_mode.alpha[[0, 1]].mean())
    fixed = IntervalIProMP(gamma=50.0, alpha0=0.3, unobserved_alpha="fixed").fit(demos, [0, 1]).condition(z, y, 1e-4)
    np.testing.assert_array_equal(fixed.alpha[[2, 3]], [0.3, 0.3])
    assert not np.allclose(fixed.alpha[[0, 1]], 0.3)


def test_crisp_covariance_reduces_to_upper_or_lower(demos):
    z = np.linspace(0, 1, 6)
    ones = IntervalIProMP(alpha0=1.0).fit(demos, [0, 1])
    np.testing.assert_allclose(ones.covariance_trajectory(z), ones.upper.covariance_trajectory(z), rtol=1e-12)
    zeros = IntervalIProMP(alpha0=0.0).fit(demos, [0, 1])
    np.testing.assert_allclose(zeros.covariance_trajectory(z), zeros.lower.covariance_trajectory(z), rtol=1e-12)
    half = IntervalIProMP().fit(demos, [0, 1]).condition([0.3], [[0.4, 0.1]], 1e-3)
    for cov in half.covariance_trajectory(z):
        assert np.linalg.eigvalsh(cov).min() > 0.0


def test_prior_resets_alpha_and_observations(demos):
    model = IntervalIProMP(gamma=100.0).fit(demos, [0, 1])
    post = model.condition([0.2, 0.5], [[1.0, 0.3], [1.5, 0.4]], 1e-4)
    prior = post.prior()
    np.testing.assert_array_equal(prior.alpha, model.alpha)
    np.testing.assert_array_equal(prior.upper.weight_mean, model.upper.weight_mean)
    assert prior.n_observations == 0 and post.n_observations == 2
