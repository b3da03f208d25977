"""gaussian.prefix_log_evidence: the prefix posteriors and each prefix's marginal log-likelihood."""
import numpy as np
import pytest

from us_promp_core import IProMP, gaussian


def _fitted(make_demos):
    demos = make_demos(8, seed=3)
    return IProMP(n_basis=6).fit(demos, [0, 1]), demos


def test_prefix_evidence_equals_the_likelihood_of_each_prefix_and_the_posteriors(make_demos):
    model, demos = _fitted(make_demos)
    test = demos[0]
    phases = np.linspace(0.0, 1.0, test.shape[0])[::4]
    values = test[::4][:, :2]
    noise = np.diag([1e-3, 2e-3])
    counts = np.array([0, 1, 3, phases.size])
    total = noise + np.diag(model.obs_noise_var[:2])
    args = (model.weight_mean, model.weight_cov, model.basis(phases), gaussian.dims_index(np.array([0, 1])),
            values, total, counts)
    posteriors, evidence = gaussian.prefix_log_evidence(*args)
    plain = gaussian.prefix_posteriors(*args)
    np.testing.assert_allclose(posteriors.means, plain.means)
    np.testing.assert_allclose(posteriors.onestep, plain.onestep)
    assert evidence[0] == 0.0
    for f, n in enumerate(counts[1:], start=1):
        assert evidence[f] == pytest.approx(model.log_likelihood(phases[:n], values[:n], noise), rel=1e-9, abs=1e-9)


def test_prefix_evidence_prefers_the_model_of_the_data(make_demos):
    model, demos = _fitted(make_demos)
    phases = np.linspace(0.0, 1.0, demos[0].shape[0])[::4]
    values = demos[0][::4][:, :2]
    total = 1e-3 * np.eye(2) + np.diag(model.obs_noise_var[:2])
    index = gaussian.dims_index(np.array([0, 1]))
    counts = np.array([phases.size])
    _, own = gaussian.prefix_log_evidence(model.weight_mean, model.weight_cov, model.basis(phases), index,
                                          values, total, counts)
    _, shifted = gaussian.prefix_log_evidence(model.weight_mean, model.weight_cov, model.basis(phases), index,
                                              values + 1.0, total, counts)
    assert own[0] > shifted[0]
