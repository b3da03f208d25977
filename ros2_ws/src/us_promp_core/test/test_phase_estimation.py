"""Maximum-likelihood phase / duration estimation and the observation likelihood."""
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from us_promp_core import IntervalIProMP, IProMP, maximum_likelihood_duration

RATE = 20.0  # Hz


def timed_demo(rng, duration, noise=0.01):
    """(samples, 3) at RATE Hz lasting ``duration`` s: a phase-shaped movement, 2 observed dims."""
    z = np.linspace(0, 1, int(round(duration * RATE)) + 1)
    a = rng.normal(1.0, 0.1)
    clean = np.stack([a * np.sin(np.pi * z) + z, a * z**2, a * np.cos(2 * z)], axis=1)
    return clean + rng.normal(0, noise, clean.shape)


@pytest.fixture
def timed_demos():
    rng = np.random.default_rng(4)
    return [timed_demo(rng, d) for d in rng.uniform(6.0, 12.0, 16)]


@pytest.mark.parametrize("cls", [IProMP, IntervalIProMP])
@pytest.mark.parametrize("true_duration, fraction", [(7.0, 0.4), (10.5, 0.3), (9.0, 0.8)])
def test_recovers_a_known_duration(timed_demos, cls, true_duration, fraction):
    model = cls().fit(timed_demos, [0, 1], sample_rate=RATE)
    test = timed_demo(np.random.default_rng(7), true_duration, noise=0.005)
    n_seen = int(fraction * len(test))
    times = np.arange(n_seen) / RATE
    estimate = model.estimate_duration(times, test[:n_seen, :2], noise=1e-4)
    assert estimate == pytest.approx(true_duration, rel=0.05)


def test_condition_on_times_estimates_the_duration_by_default(timed_demos):
    model = IProMP().fit(timed_demos, [0, 1], sample_rate=RATE)
    test = timed_demo(np.random.default_rng(8), 8.0, noise=0.005)
    times, values = np.arange(50) / RATE, test[:50, :2]
    estimate = model.estimate_duration(times, values, 1e-4)
    post = model.condition_on_times(times, values, 1e-4)
    assert post.duration == pytest.approx(estimate, rel=1e-12)
    by_phase = model.condition(times / estimate, values, 1e-4)
    np.testing.assert_allclose(post.weight_mean, by_phase.weight_mean, rtol=1e-10)
    given = model.condition_on_times(times, values, 1e-4, duration=9.0)
    assert given.duration == 9.0
    np.testing.assert_allclose(given.weight_mean, model.condition(times / 9.0, values, 1e-4).weight_mean)
    interval = IntervalIProMP().fit(timed_demos, [0, 1], sample_rate=RATE).condition_on_times(times, values, 1e-4)
    assert interval.duration == pytest.approx(8.0, rel=0.1)  # 31 % observed: amplitude and duration trade off
    assert interval.upper.duration == interval.lower.duration == interval.duration


def test_durations_from_fit(timed_demos):
    explicit = [len(d) / RATE for d in timed_demos]  # any positive durations may be given
    model = IProMP().fit(timed_demos, [0, 1], durations=explicit)
    np.testing.assert_allclose(model.durations, explicit)
    default = IProMP().fit(timed_demos, [0, 1])
    np.testing.assert_allclose(default.durations, [len(d) - 1 for d in timed_demos])


def test_observations_beyond_every_duration_are_refused(timed_demos):
    model = IProMP().fit(timed_demos, [0, 1], sample_rate=RATE)
    longest = model.durations.max()
    with pytest.raises(ValueError, match="beyond"):
        model.estimate_duration([0.0, longest + 1.0], [[0, 0], [1, 1]], 1e-4)
    wider = model.estimate_duration([0.0, longest + 1.0], [[0, 0], [1, 1]], 1e-4, duration_range=(1.0, 30.0))
    assert longest + 1.0 <= wider <= 30.0
    with pytest.raises(ValueError, match="times / duration"):
        model.condition_on_times([0.0, 5.0], [[0, 0], [1, 1]], 1e-4, duration=4.0)
    with pytest.raises(ValueError):
        model.condition_on_times([-1.0, 5.0], [[0, 0], [1, 1]], 1e-4)


def test_log_likelihood_matches_explicit_joint_gaussian(timed_demos):
    model = IProMP(n_basis=10).fit(timed_demos, [1, 0]).condition([0.9], [[0.8, 1.1]], 1e-3)
    z = np.array([0.1, 0.25, 0.5, 0.7])
    values = np.array([[0.0, 0.4], [0.1, 0.9], [0.3, 1.5], [0.5, 1.6]])
    noise = np.array([[1e-3, 2e-4], [2e-4, 5e-4]])
    psi = model.basis(z)
    rows = []
    for i in range(len(z)):
        for d in (1, 0):
            row = np.zeros(30)
            row[d * 10 : d * 10 + 10] = psi[i]
            rows.append(row)
    h = np.array(rows)
    block = np.diag(model.obs_noise_var[[1, 0]]) + noise
    cov = h @ model.weight_cov @ h.T + np.kron(np.eye(len(z)), block)
    expected = multivariate_normal(h @ model.weight_mean, cov).logpdf(values.ravel())
    assert model.log_likelihood(z, values, noise) == pytest.approx(expected, rel=1e-9)


def test_estimator_on_a_known_likelihood():
    # log-likelihood peaked where the last phase equals 0.5: T* = 2 * t_last
    times = np.array([0.0, 1.0, 2.0, 3.0])
    estimate = maximum_likelihood_duration(lambda z: -((z[-1] - 0.5) ** 2), times, (4.0, 10.0))
    assert estimate == pytest.approx(6.0, rel=1e-5)
    assert maximum_likelihood_duration(lambda z: 0.0, times, (3.0, 3.0)) == 3.0
    with pytest.raises(ValueError):
        maximum_likelihood_duration(lambda z: 0.0, times, (5.0, 4.0))
