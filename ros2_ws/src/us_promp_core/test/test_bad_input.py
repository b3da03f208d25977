"""Every kind of bad input raises a ValueError that names the problem (both model classes)."""
import numpy as np
import pytest

from us_promp_core import IntervalIProMP, IProMP, gaussian

CLASSES = [IProMP, IntervalIProMP]


def good_demos():
    rng = np.random.default_rng(0)
    return [rng.normal(size=(n, 3)) for n in (30, 40, 35)]


def with_bad(index, value):
    demos = good_demos()
    demos[index] = value
    return demos


BAD_FITS = {
    "nan": (with_bad(1, np.full((30, 3), np.nan)), [0], "NaN"),
    "inf": (with_bad(2, np.r_[np.zeros((29, 3)), [[np.inf, 0, 0]]]), [0], "NaN or Inf"),
    "wrong dim count": (with_bad(1, np.zeros((30, 4))), [0], "dimensions"),
    "1-D demo": (with_bad(0, np.zeros(30)), [0], "2-D"),
    "non-numeric demo": (with_bad(0, [["a", "b", "c"]] * 3), [0], "numeric"),
    "empty list": ([], [0], "empty"),
    "single demo": (good_demos()[:1], [0], "single"),
    "one-sample demo": (with_bad(0, np.zeros((1, 3))), [0], "at least 2"),
    "one dimension": ([np.zeros((5, 1)), np.zeros((6, 1))], [0], "at least 2 dimensions"),
    "dims out of range": (good_demos(), [3], "out of range"),
    "negative dim": (good_demos(), [-1], "out of range"),
    "duplicate dims": (good_demos(), [0, 0], "duplicates"),
    "empty dims": (good_demos(), [], "empty"),
    "all dims": (good_demos(), [0, 1, 2], "every dimension"),
    "float dim": (good_demos(), [0.5], "integers"),
    "not a list": ("demos", [0], "list"),
}


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize("case", list(BAD_FITS))
def test_bad_fit_input(cls, case):
    demos, observed, message = BAD_FITS[case]
    with pytest.raises(ValueError, match=message):
        cls().fit(demos, observed)


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(dim_names=["a", "b"]), "dim_names"),
        (dict(dim_names=["a", "a", "b"]), "unique"),
        (dict(durations=[1.0, 2.0]), "one entry per demo"),
        (dict(durations=[1.0, -2.0, 3.0]), "> 0"),
        (dict(durations=[1.0, 2.0, 3.0], sample_rate=10.0), "not both"),
        (dict(sample_rate=0.0), "sample_rate"),
    ],
)
def test_bad_fit_options(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls().fit(good_demos(), [0], **kwargs)


@pytest.mark.parametrize(
    "cls, kwargs, message",
    [
        (IProMP, dict(n_basis=0), "n_basis"),
        (IProMP, dict(width=-0.1), "width"),
        (IProMP, dict(ridge=-1.0), "ridge"),
        (IProMP, dict(cov_reg=np.nan), "cov_reg"),
        (IntervalIProMP, dict(gamma=0.0), "gamma"),
        (IntervalIProMP, dict(alpha0=1.5), "alpha0"),
        (IntervalIProMP, dict(alpha0=-0.1), "alpha0"),
        (IntervalIProMP, dict(upper_width=0.05, lower_width=0.1), "upper_width"),
        (IntervalIProMP, dict(upper_ridge=-1e-3), "ridge"),
        (IntervalIProMP, dict(unobserved_alpha="median"), "unobserved_alpha"),
    ],
)
def test_bad_constructor_arguments(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls(**kwargs)


@pytest.fixture(params=CLASSES)
def model(request):
    return request.param().fit(good_demos(), [0, 2])


BAD_CONDITIONS = {
    "phase below 0": (([-0.01], [[0, 0]], 1e-3), r"\[0, 1\]"),
    "phase above 1": (([0.5, 1.2], [[0, 0], [0, 0]], 1e-3), r"\[0, 1\]"),
    "nan phase": (([np.nan], [[0, 0]], 1e-3), "NaN"),
    "empty phases": (([], np.zeros((0, 2)), 1e-3), "empty"),
    "2-D phases": (([[0.5]], [[0, 0]], 1e-3), "1-D"),
    "nan value": (([0.5], [[np.nan, 0]], 1e-3), "NaN"),
    "too few values": (([0.5, 0.6], [[0, 0]], 1e-3), "shape"),
    "wrong value width": (([0.5], [[0, 0, 0]], 1e-3), "shape"),
    "1-D values": (([0.5], [0, 0], 1e-3), "2-D"),
    "negative noise": (([0.5], [[0, 0]], -1e-3), ">= 0"),
    "negative noise entry": (([0.5], [[0, 0]], [1e-3, -1e-3]), ">= 0"),
    "nan noise": (([0.5], [[0, 0]], np.nan), "NaN"),
    "noise wrong length": (([0.5], [[0, 0]], [1e-3] * 3), "shape"),
    "noise not symmetric": (([0.5], [[0, 0]], [[1e-3, 1e-4], [0.0, 1e-3]]), "symmetric"),
    "noise indefinite": (([0.5], [[0, 0]], [[1e-3, 1e-2], [1e-2, 1e-3]]), "semidefinite"),
    "noise 3-D": (([0.5], [[0, 0]], np.zeros((2, 2, 2))), "noise"),
}


@pytest.mark.parametrize("case", list(BAD_CONDITIONS))
def test_bad_condition_input(model, case):
    args, message = BAD_CONDITIONS[case]
    with pytest.raises(ValueError, match=message):
        model.condition(*args)


def test_bad_time_input(model):
    with pytest.raises(ValueError, match=">= 0"):
        model.condition_on_times([-0.5, 1.0], [[0, 0], [0, 0]], 1e-3)
    with pytest.raises(ValueError, match="beyond"):
        model.condition_on_times([0.0, 1e6], [[0, 0], [0, 0]], 1e-3)
    with pytest.raises(ValueError, match="duration"):
        model.condition_on_times([0.0, 1.0], [[0, 0], [0, 0]], 1e-3, duration=0.0)
    with pytest.raises(ValueError, match="duration_range"):
        model.estimate_duration([0.0, 1.0], [[0, 0], [0, 0]], 1e-3, duration_range=(1.0,))
    with pytest.raises(ValueError, match="n_grid"):
        model.estimate_duration([0.0, 1.0], [[0, 0], [0, 0]], 1e-3, n_grid=1)


def test_bad_prediction_phases(model):
    for method in (model.mean_trajectory, model.covariance_trajectory, model.variance_trajectory, model.basis):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            method([0.0, 1.5])


@pytest.mark.parametrize("cls", CLASSES)
def test_unfitted_model_refuses_everything(cls):
    model = cls()
    calls = [
        lambda: model.condition([0.5], [[0.0]], 1e-3),
        lambda: model.condition_on_times([0.5], [[0.0]], 1e-3),
        lambda: model.estimate_duration([0.5], [[0.0]]),
        lambda: model.log_likelihood([0.5], [[0.0]]),
        lambda: model.mean_trajectory([0.5]),
        lambda: model.covariance_trajectory([0.5]),
        lambda: model.prior(),
        lambda: model.observed_dims,
    ]
    if cls is IProMP:
        calls.append(lambda: model.weight_mean)
    else:
        calls.append(lambda: model.alpha)
    for call in calls:
        with pytest.raises(ValueError, match="not fitted"):
            call()
    assert not model.is_fitted


def test_singular_innovation_is_a_clear_error():
    """A rank-deficient weight covariance and zero noise make R + A Sigma A^T singular. A model
    never builds that system (its own noise Sigma_y > 0 enters the update), so it conditions; the
    Gaussian update itself names the problem."""
    demos = good_demos()
    model = IProMP(cov_reg=0.0).fit(demos, [0])  # 3 demos: rank-2 weight covariance
    z = np.linspace(0, 1, 10)
    assert np.all(np.isfinite(model.condition(z, np.zeros((10, 1)), 0.0).mean_trajectory(z)))
    with pytest.raises(ValueError, match="positive definite"):
        gaussian.condition(model.weight_mean, model.weight_cov, model.basis(z), slice(0, 1), np.zeros((10, 1)),
                           np.zeros((1, 1)))
