"""select_parameters: the scoring rule against the models themselves, the known best width, folds
that never score a model on a demonstration it was fitted on, and bad input."""
import numpy as np
import pytest

from us_promp_core import IntervalIProMP, IProMP, default_width, gaussian, select_parameters
from us_promp_core import selection as selection_module

FRACTIONS = (0.1, 0.4, 1.0)


def basis_demos(spacings: float, n_demos: int, seed: int, n_basis: int = 10) -> list[np.ndarray]:
    """Demos drawn from a ProMP of the library's own basis with width ``spacings`` centre
    spacings: weights mu + A z (z ~ N(0, I_3), shared by the observed dims 0-1 and the unobserved
    dims 2-3) plus a 0.5 % measurement noise."""
    rng = np.random.default_rng(seed)
    basis = IProMP(n_basis=n_basis, width=spacings * default_width(n_basis))
    mean = rng.normal(0.0, 1.0, (4, n_basis))
    loadings = rng.normal(0.0, 0.5, (3, 4, n_basis))
    demos = []
    for _ in range(n_demos):
        z = np.linspace(0.0, 1.0, int(rng.integers(80, 120)))
        weights = mean + np.tensordot(rng.normal(size=3), loadings, axes=1)
        demos.append(basis.basis(z) @ weights.T + rng.normal(0.0, 0.005, (z.size, 4)))
    return demos


def brute_force_score(model_class, params, demos, noise, folds, stride):
    """The scoring rule run with the model itself: fit on the other folds, condition on each prefix
    with ``condition``, predict with ``mean_trajectory``."""
    fold_scores = []
    for fold in range(folds):
        train = [d for i, d in enumerate(demos) if i % folds != fold]
        model = model_class(**params).fit(train, [0, 1])
        rmse = []
        for demo in (d for i, d in enumerate(demos) if i % folds == fold):
            z = np.linspace(0.0, 1.0, len(demo))
            observed = np.arange(0, len(demo), stride)
            for fraction in FRACTIONS:
                seen = observed[z[observed] <= fraction + 1e-9]
                post = model.condition(z[seen], demo[seen][:, :2], noise)
                rmse.append(np.sqrt(np.mean(np.sum((post.mean_trajectory(z)[:, 2:] - demo[:, 2:]) ** 2, axis=1))))
        fold_scores.append(np.mean(rmse))
    return np.mean(fold_scores), fold_scores


def test_prefix_posteriors_equal_conditioning_one_observation_at_a_time(demos, new_trajectory):
    model = IProMP(n_basis=12).fit(demos, [0, 1])
    z = np.linspace(0, 1, 100)[::7]
    values = new_trajectory[::7][:, :2]
    noise = 1e-3 * np.eye(2) + np.diag(model.obs_noise_var[:2])  # what condition adds to 1e-3
    counts = np.array([0, 1, 4, len(z)])
    run = gaussian.prefix_posteriors(model.weight_mean, model.weight_cov, model.basis(z), slice(0, 2), values,
                                     noise, counts)
    for f, count in enumerate(counts):
        post = model.condition(z[:count], values[:count], 1e-3) if count else model
        np.testing.assert_allclose(run.means[f], post.weight_mean, rtol=1e-9, atol=1e-11)
    current = model
    for j in range(len(z)):
        np.testing.assert_allclose(run.onestep[j], current.mean_trajectory(z[j : j + 1])[0, :2], rtol=1e-9,
                                   atol=1e-11)
        current = current.condition(z[j : j + 1], values[j : j + 1], 1e-3)


@pytest.mark.parametrize("model_class", [IProMP, IntervalIProMP])
def test_scores_are_the_models_own_cross_validated_rmse(model_class):
    """Every row of the table equals the rule run with the model class itself (the interval
    model's replayed alpha and closed-form blend included)."""
    demos = basis_demos(1.0, 9, seed=2)
    grid = {"n_basis": [8], "width": [0.5, 2.0], "ridge": [1e-6], "cov_reg": [1e-3]}
    if model_class is IntervalIProMP:
        grid["gamma"] = [1.0, 300.0]
    chosen = select_parameters(model_class, demos, [0, 1], folds=3, grid=grid, noise=1e-3, fractions=FRACTIONS,
                               stride=5)
    assert len(chosen.table) == 2
    for row in chosen.table:
        score, fold_scores = brute_force_score(model_class, row["params"], demos, 1e-3, 3, 5)
        assert row["score"] == pytest.approx(score, rel=1e-8)
        np.testing.assert_allclose(row["fold_scores"], fold_scores, rtol=1e-8)
    assert chosen.score == min(row["score"] for row in chosen.table)
    np.testing.assert_array_equal(chosen.noise, [1e-3, 1e-3])
    assert chosen.relative_noise is None and chosen.folds == 3
    assert isinstance(chosen.model(), model_class)


def test_finds_the_known_best_width():
    """Demos from a ProMP with a basis of 2 centre spacings: the selection picks width 2 of
    {0.5, 1, 2, 4} (and both the noise and the rest from their grids)."""
    demos = basis_demos(2.0, 15, seed=0)
    chosen = select_parameters(IProMP, demos, [0, 1], grid={"n_basis": [10], "width": [0.5, 1.0, 2.0, 4.0],
                                                            "ridge": [1e-6], "cov_reg": [1e-4]})
    assert chosen.params["width"] == pytest.approx(2.0 * default_width(10))
    assert chosen.params["n_basis"] == 10
    by_width = {round(row["params"]["width"] / default_width(10), 3): row["score"] for row in chosen.table
                if row["relative_noise"] == chosen.relative_noise}
    assert by_width[2.0] < min(by_width[0.5], by_width[1.0], by_width[4.0])
    variance = np.var(np.concatenate(demos)[:, :2], axis=0)
    np.testing.assert_allclose(chosen.noise, chosen.relative_noise * variance)
    model = chosen.model().fit(demos, [0, 1])  # params are IProMP's own arguments
    assert model.width == chosen.params["width"]


@pytest.mark.parametrize("model_class", [IProMP, IntervalIProMP])
def test_never_scores_a_model_on_a_demonstration_it_was_fitted_on(model_class, monkeypatch):
    """A spy IProMP records the demos each fit saw (by their first value, unique here); a spy on
    the scorer records which demo each set of fitted models was scored on."""
    demos = basis_demos(1.0, 7, seed=4)
    fitted_on: dict[int, frozenset] = {}
    scored: list[tuple[frozenset, float]] = []

    class SpyIProMP(IProMP):
        def fit(self, demos, observed_dims, **kwargs):
            fitted_on[id(self)] = frozenset(float(d[0, 0]) for d in demos)
            return super().fit(demos, observed_dims, **kwargs)

    real_scorer = selection_module._held_out_scores

    def spy_scorer(models, demo, *args):
        training = {fitted_on[id(m)] for m in models}
        assert len(training) == 1  # every candidate of a set saw the same demos
        scored.append((training.pop(), float(demo[0, 0])))
        return real_scorer(models, demo, *args)

    monkeypatch.setattr(selection_module, "_held_out_scores", spy_scorer)
    if model_class is IntervalIProMP:
        monkeypatch.setattr(selection_module, "IProMP", SpyIProMP)
        spy_class = IntervalIProMP
    else:
        spy_class = SpyIProMP
    grid = {"n_basis": [8], "width": [0.5, 2.0], "ridge": [1e-6], "cov_reg": [1e-4], "noise": [1e-3]}
    select_parameters(spy_class, demos, [0, 1], folds=3, grid=grid, fractions=FRACTIONS)
    everyone = frozenset(float(d[0, 0]) for d in demos)
    assert len(everyone) == 7 and len(scored) == 7  # each demo held out once (one fit set per fold)
    assert {demo for _, demo in scored} == everyone
    for training, demo in scored:
        assert demo not in training
        assert len(training) >= 4 and training | {demo} <= everyone


def test_runs_are_the_same_and_folds_cap_at_leave_one_out():
    demos = basis_demos(1.0, 4, seed=5)
    grid = {"n_basis": [8], "width": [1.0, 2.0], "ridge": [1e-6], "cov_reg": [1e-4]}
    first = select_parameters(IProMP, demos, [0, 1], folds=10, grid=grid, fractions=FRACTIONS)
    again = select_parameters(IProMP, demos, [0, 1], folds=10, grid=grid, fractions=FRACTIONS)
    assert first.folds == 4 and all(len(row["fold_scores"]) == 4 for row in first.table)
    assert first.table == again.table and first.params == again.params


def test_default_grid_includes_the_number_of_basis_functions():
    grid = selection_module.default_grid(IntervalIProMP, [150, 200])
    assert grid["n_basis"] == (10, 15, 20, 30) and len(grid["width"]) >= 2 and "gamma" in grid
    assert selection_module.default_grid(IProMP, [50, 200])["n_basis"] == (10,)
    assert selection_module.default_grid(IProMP, [20, 30])["n_basis"] == (5,)
    assert "gamma" not in selection_module.default_grid(IProMP, [200])


BAD = {
    "two demos": (IProMP, 2, {}, "at least 3"),
    "one fold": (IProMP, 5, {"folds": 1}, "folds"),
    "not a model class": (dict, 5, {}, "model_class"),
    "unknown grid key": (IProMP, 5, {"grid": {"gamma": [1.0]}}, "unknown grid entry"),
    "empty grid entry": (IProMP, 5, {"grid": {"width": []}}, "empty"),
    "negative ridge": (IProMP, 5, {"grid": {"ridge": [-1.0]}}, ">= 0"),
    "one width for the interval": (IntervalIProMP, 5, {"grid": {"width": [1.0]}}, "two different widths"),
    "scored observed dim": (IProMP, 5, {"scored_dims": [0]}, "scored_dims"),
    "fraction above 1": (IProMP, 5, {"fractions": [0.5, 1.5]}, "fractions"),
    "zero stride": (IProMP, 5, {"stride": 0}, "stride"),
    "negative noise": (IProMP, 5, {"noise": -1.0}, "noise"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_a_clear_error(case):
    model_class, n_demos, kwargs, message = BAD[case]
    with pytest.raises(ValueError, match=message):
        select_parameters(model_class, basis_demos(1.0, n_demos, seed=6), [0, 1], **kwargs)


def test_alpha_replay_equals_the_interval_model(make_demos):
    """The shortcut (two iProMPs' prefix runs + replayed alpha law + closed-form blend) is the
    IntervalIProMP: alpha, crisp robot prediction and its RMSE after each prefix (moved here with
    the replay from the study's selection, tests/test_study.py)."""
    demos = make_demos(11, seed=8)
    params = dict(n_basis=10, upper_width=2.0 * default_width(10), lower_width=0.5 * default_width(10),
                  upper_ridge=1e-2, lower_ridge=1e-6, cov_reg=1e-4, gamma=300.0)
    interval = IntervalIProMP(**params).fit(demos[:10], [0, 1])
    demo = demos[10]
    z = np.linspace(0, 1, len(demo))
    observed = np.arange(0, len(demo), 4)
    counts = np.array([np.count_nonzero(z[observed] <= f + 1e-9) for f in FRACTIONS])
    values = demo[observed][:, :2]
    runs = {}
    for name, model in (("upper", interval.upper), ("lower", interval.lower)):
        noise = 1e-2 * np.eye(2) + np.diag(model.obs_noise_var[:2])
        run = gaussian.prefix_posteriors(model.weight_mean, model.weight_cov, model.basis(z[observed]), slice(0, 2),
                                         values, noise, counts)
        robot = np.einsum("tn,fdn->ftd", model.basis(z), run.means.reshape(len(FRACTIONS), 4, 10)[:, 2:])
        runs[name] = (run.onestep, robot)
    alpha = selection_module.replay_alpha(runs["upper"][0][None], runs["lower"][0][None], values,
                                          interval.dim_variance[:2], np.array([300.0]), 0.5, counts)[0, 0]
    moved = False
    for f, count in enumerate(counts):
        conditioned = interval.condition(z[observed[:count]], values[:count], 1e-2)
        assert conditioned.alpha[2] == pytest.approx(alpha[f], abs=1e-12)
        upper, lower = runs["upper"][1][f], runs["lower"][1][f]
        crisp = alpha[f] * upper + (1 - alpha[f]) * lower
        np.testing.assert_allclose(conditioned.mean_trajectory(z)[:, 2:], crisp, atol=1e-9)
        eu, el = upper - demo[:, 2:], lower - demo[:, 2:]
        closed = selection_module.blended_rmse(np.array([[[alpha[f]]]]), np.array([[np.mean(np.sum(eu**2, 1))]]),
                                               np.array([[np.mean(np.sum(el**2, 1))]]),
                                               np.array([[np.mean(np.sum(eu * el, 1))]]))[0, 0, 0]
        assert closed == pytest.approx(np.sqrt(np.mean(np.sum((crisp - demo[:, 2:]) ** 2, 1))), rel=1e-9)
        moved |= abs(alpha[f] - 0.5) > 1e-3
    assert moved  # the law did adapt alpha, so the comparison is not trivially 0.5 == 0.5
