"""IProMP: fit statistics, conditioning against closed-form Gaussian conditioning, prediction."""
import numpy as np
import pytest

from us_promp_core import IProMP


def full_rows(model, phases, dims):
    """Explicit H^T rows (len(phases) * len(dims), D * N), observation-major, built by hand."""
    psi = model.basis(phases)
    n = model.n_basis
    rows = []
    for i in range(len(phases)):
        for d in dims:
            row = np.zeros(model.n_dims * n)
            row[d * n : (d + 1) * n] = psi[i]
            rows.append(row)
    return np.array(rows)


def test_fit_statistics_match_sample_mean_and_covariance(demos):
    model = IProMP(n_basis=10, width=0.08, ridge=1e-6, cov_reg=0.0).fit(demos, [0, 1])
    weights = []
    for demo in demos:
        psi = model.basis(np.linspace(0, 1, len(demo)))
        w = np.linalg.solve(psi.T @ psi + 1e-6 * np.eye(10), psi.T @ demo)  # (N, D)
        weights.append(w.T.ravel())  # dimension by dimension
    weights = np.array(weights)
    np.testing.assert_allclose(model.weight_mean, weights.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.weight_cov, np.cov(weights, rowvar=False), rtol=1e-8, atol=1e-12)
    assert model.weight_mean.shape == (40,) and model.weight_cov.shape == (40, 40)


@pytest.mark.parametrize("width", [0.05, 0.3])  # 0.5 and 3 centre spacings
def test_cov_regularisation_is_relative_per_dimension_block(demos, width):
    """The jitter of dimension d adds cov_reg times d's trajectory variance (the plain model's,
    averaged over the 101-phase scale grid), whatever the basis width; only the diagonal changes."""
    plain = IProMP(n_basis=10, width=width, cov_reg=0.0).fit(demos, [0, 1])
    reg = IProMP(n_basis=10, width=width, cov_reg=1e-3).fit(demos, [0, 1])
    added = (np.diag(reg.weight_cov) - np.diag(plain.weight_cov)).reshape(4, 10)
    np.testing.assert_allclose(added, added[:, :1] * np.ones((1, 10)), rtol=1e-9)  # isotropic per block
    z = np.linspace(0, 1, 101)
    psi = plain.basis(z)
    jitter_var = added[:, 0] * np.mean(np.sum(psi**2, axis=1))
    trajectory_var = np.mean(plain.variance_trajectory(z) - plain.obs_noise_var, axis=0)
    np.testing.assert_allclose(jitter_var, 1e-3 * trajectory_var, rtol=1e-9)
    np.testing.assert_array_equal(reg.weight_cov - np.diag(np.diag(reg.weight_cov)),
                                  plain.weight_cov - np.diag(np.diag(plain.weight_cov)))


@pytest.mark.parametrize("observed", [[0, 1], [2, 0]])
def test_conditioning_equals_closed_form_joint_gaussian(demos, observed):
    model = IProMP(n_basis=12).fit(demos, observed)
    z_obs = np.array([0.05, 0.2, 0.33])
    values = np.array([[0.3, 0.1], [0.5, 0.05], [0.8, 0.12]])
    noise = np.array([[2e-3, 5e-4], [5e-4, 1e-3]])
    targets = np.array([0.1, 0.5, 0.77, 1.0])
    all_dims = list(range(4))

    mu, sigma = model.weight_mean, model.weight_cov
    h_obs = full_rows(model, z_obs, observed)
    h_tgt = full_rows(model, targets, all_dims)
    # an observation is H w + e_y + e: the model noise of the observed dims plus the given noise
    c_oo = h_obs @ sigma @ h_obs.T + np.kron(np.eye(3), noise + np.diag(model.obs_noise_var[observed]))
    c_to = h_tgt @ sigma @ h_obs.T
    c_tt = h_tgt @ sigma @ h_tgt.T
    gain = np.linalg.solve(c_oo, c_to.T).T
    expected_mean = h_tgt @ mu + gain @ (values.ravel() - h_obs @ mu)
    expected_cov = c_tt - gain @ c_to.T

    post = model.condition(z_obs, values, noise)
    np.testing.assert_allclose(post.mean_trajectory(targets).ravel(), expected_mean, rtol=1e-8, atol=1e-10)
    per_phase = post.covariance_trajectory(targets)
    for i in range(len(targets)):
        block = expected_cov[4 * i : 4 * i + 4, 4 * i : 4 * i + 4] + np.diag(model.obs_noise_var)
        np.testing.assert_allclose(per_phase[i], block, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(post.variance_trajectory(targets), np.diagonal(per_phase, axis1=1, axis2=2), rtol=1e-10)


def test_sequential_equals_batched(demos):
    model = IProMP(n_basis=12).fit(demos, [0, 1])
    z = np.array([0.9, 0.1, 0.4, 0.25, 0.6])
    values = np.random.default_rng(5).normal(0.3, 0.2, (5, 2))
    batched = model.condition(z, values, 1e-3)
    sequential = model.condition(z, values, 1e-3, sequential=True)
    chained = model
    for i in range(5):
        chained = chained.condition(z[i : i + 1], values[i : i + 1], 1e-3)
    for other in (sequential, chained):
        np.testing.assert_allclose(other.weight_mean, batched.weight_mean, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(other.weight_cov, batched.weight_cov, rtol=1e-8, atol=1e-12)
    assert chained.n_observations == 5
    np.testing.assert_array_equal(chained.observations[0], z)


def test_tiny_noise_passes_through_observations():
    """Demos the basis represents exactly (model noise at its floor) and a tiny sensor noise: the
    posterior passes through the observations."""
    basis = IProMP(n_basis=12)
    rng = np.random.default_rng(4)
    shape = rng.normal(0.4, 0.3, (12, 4))
    demos = []
    for _ in range(12):
        z = np.linspace(0, 1, int(rng.integers(80, 120)))
        demos.append(basis.basis(z) @ (shape * rng.normal(1.0, 0.3) + rng.normal(0.0, 0.3, (12, 4))))
    model = IProMP(n_basis=12).fit(demos, [0, 1])
    assert np.all(model.obs_noise_var < 1e-9)
    z = np.array([0.1, 0.45, 0.8])
    values = np.array([[0.9, 0.0], [0.2, 0.4], [1.4, 0.5]])  # far from the demos' mean
    post = model.condition(z, values, 1e-12)
    np.testing.assert_allclose(post.mean_trajectory(z)[:, [0, 1]], values, atol=1e-5)
    assert np.all(post.variance_trajectory(z)[:, :2] - model.obs_noise_var[:2] < 1e-8)


def test_observations_move_the_unobserved_agent_towards_truth(demos, new_trajectory):
    model = IProMP(n_basis=12).fit(demos, [0, 1])
    z = np.linspace(0, 1, 100)
    idx = np.arange(0, 30, 5)
    post = model.condition(z[idx], new_trajectory[idx][:, :2], 1e-4)
    err_prior = np.abs(model.mean_trajectory(z)[:, 2:] - new_trajectory[:, 2:]).mean()
    err_post = np.abs(post.mean_trajectory(z)[:, 2:] - new_trajectory[:, 2:]).mean()
    assert err_post < 0.3 * err_prior


def test_condition_returns_new_model_and_leaves_original_unchanged(demos):
    model = IProMP().fit(demos, [0, 1])
    mean, cov = model.weight_mean.copy(), model.weight_cov.copy()
    post = model.condition([0.5], [[0.1, 0.2]], 1e-3)
    assert post is not model
    np.testing.assert_array_equal(model.weight_mean, mean)
    np.testing.assert_array_equal(model.weight_cov, cov)
    assert model.n_observations == 0 and post.n_observations == 1
    with pytest.raises(ValueError):
        post.weight_mean[0] = 1.0  # read-only
    np.testing.assert_array_equal(post.prior().weight_mean, mean)


def test_covariances_stay_symmetric_and_psd(demos):
    model = IProMP(n_basis=20).fit(demos, [0, 1])
    post = model
    for z in np.linspace(0, 1, 30):
        post = post.condition([z], [[0.2, 0.3]], 1e-4)
    np.testing.assert_array_equal(post.weight_cov, post.weight_cov.T)
    assert np.linalg.eigvalsh(post.weight_cov).min() > -1e-10 * np.abs(post.weight_cov).max()
    per_phase = post.covariance_trajectory(np.linspace(0, 1, 7))
    np.testing.assert_array_equal(per_phase, per_phase.transpose(0, 2, 1))


def test_fewer_demos_than_weights(make_demos):
    few = make_demos(3)
    model = IProMP(n_basis=25).fit(few, [0, 1])  # 100 weights from 3 demos
    assert np.linalg.eigvalsh(model.weight_cov).min() > 0.0
    post = model.condition([0.2, 0.4], [[0.5, 0.1], [0.7, 0.2]], 0.0)  # zero noise is allowed
    assert np.all(np.isfinite(post.mean_trajectory(np.linspace(0, 1, 11))))


def test_noise_forms_are_equivalent(demos):
    model = IProMP().fit(demos, [0, 1])
    z, y = [0.3, 0.6], [[0.5, 0.1], [0.7, 0.2]]
    scalar = model.condition(z, y, 1e-3)
    vector = model.condition(z, y, [1e-3, 1e-3])
    matrix = model.condition(z, y, 1e-3 * np.eye(2))
    np.testing.assert_allclose(vector.weight_mean, scalar.weight_mean, rtol=1e-12)
    np.testing.assert_allclose(matrix.weight_cov, scalar.weight_cov, rtol=1e-12, atol=1e-15)


def test_fit_never_mutates_the_callers_arrays(demos):
    originals = [demo.copy() for demo in demos]
    for demo in demos:
        demo.flags.writeable = False
    model = IProMP().fit(demos, [0, 1])
    model.condition([0.5], [[0.0, 0.0]], 1e-3).mean_trajectory(np.linspace(0, 1, 5))
    for demo, original in zip(demos, originals):
        np.testing.assert_array_equal(demo, original)


def test_each_demo_lies_on_its_own_phase():
    """The same basis-representable movement sampled at 201 or 51 points gives the same model."""
    width = 0.5 / 7  # half a centre spacing: a well-conditioned basis (not the default 4 spacings)
    basis = IProMP(n_basis=8, width=width)
    z_long, z_short = np.linspace(0, 1, 201), np.linspace(0, 1, 51)
    shape = np.random.default_rng(0).normal(size=(8, 2))
    amps = np.random.default_rng(1).normal(1, 0.2, 6)
    long = [a * basis.basis(z_long) @ shape for a in amps]
    mixed = [a * basis.basis(z) @ shape for a, z in zip(amps, [z_long, z_short] * 3)]
    a = IProMP(n_basis=8, width=width, ridge=1e-10).fit(long, [0])
    b = IProMP(n_basis=8, width=width, ridge=1e-10).fit(mixed, [0])
    np.testing.assert_allclose(b.weight_mean, a.weight_mean, atol=1e-6)
    np.testing.assert_allclose(b.mean_trajectory(z_short), a.mean_trajectory(z_short), atol=1e-6)


def test_metadata_defaults(demos):
    model = IProMP().fit(demos, [1, 0], dim_names=["area", "depth", "x", "y"], sample_rate=10.0)
    assert model.observed_dims == (1, 0) and model.unobserved_dims == (2, 3)
    assert model.dim_names == ("area", "depth", "x", "y")
    np.testing.assert_allclose(model.durations, [(len(d) - 1) / 10.0 for d in demos])
    assert model.mean_duration == pytest.approx(np.mean([(len(d) - 1) / 10.0 for d in demos]))
    assert IProMP().fit(demos, [0]).dim_names[3] == "dim3"
