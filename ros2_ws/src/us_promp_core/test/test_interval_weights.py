"""IntervalIProMP weight_mean / weight_cov: the per-dimension alpha-blend of the two models."""
import numpy as np

from us_promp_core import IntervalIProMP


def test_weight_summary_blends_upper_and_lower_per_dimension():
    rng = np.random.default_rng(3)
    phases = np.linspace(0, 1, 60)
    demos = [np.column_stack([np.sin(3 * phases + rng.normal(0, 0.2)), phases * rng.normal(1, 0.1)]) for _ in range(6)]
    model = IntervalIProMP(n_basis=8).fit(demos, observed_dims=[0])
    post = model.condition([0.1, 0.2], [[0.5], [0.7]], noise=1e-4)
    a = np.repeat(post.alpha, 8)
    expected = a * post.upper.weight_mean + (1 - a) * post.lower.weight_mean
    np.testing.assert_allclose(post.weight_mean, expected)
    assert post.weight_cov.shape == (16, 16)
    np.testing.assert_allclose(post.weight_cov, post.weight_cov.T)
    assert np.all(np.linalg.eigvalsh(post.weight_cov) > -1e-12)
