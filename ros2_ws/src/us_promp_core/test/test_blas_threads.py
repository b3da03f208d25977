"""The models' linear algebra runs on one BLAS thread whatever the environment, and leaves the
caller's BLAS settings as they were."""
import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from us_promp_core import IntervalIProMP, IProMP


def _blas_threads() -> list[int]:
    return [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]


@pytest.mark.parametrize("model_class", [IProMP, IntervalIProMP])
def test_fit_and_condition_restore_the_callers_blas_threads(model_class) -> None:
    rng = np.random.default_rng(0)
    z = np.linspace(0.0, 1.0, 60)
    demos = [np.stack([np.sin(z + s), np.cos(z - s), z * s], axis=1) for s in rng.uniform(0.5, 1.5, 6)]
    with threadpool_limits(limits=2, user_api="blas"):  # a caller that wants threaded BLAS for its own work
        before = _blas_threads()
        model = model_class(n_basis=6).fit(demos, [0, 1])
        model.condition([0.3], [[demos[0][18, 0], demos[0][18, 1]]], 1e-4).mean_trajectory(z)
        model.log_likelihood([0.3], [[0.1, 0.2]], 1e-4)
        after = _blas_threads()
    assert after == before


def test_the_limit_is_in_force_inside_the_models_linear_algebra(monkeypatch) -> None:
    from us_promp_core import ridge

    rng = np.random.default_rng(1)
    z = np.linspace(0.0, 1.0, 40)
    demos = [np.stack([z * s, z**2 * s], axis=1) + rng.normal(0, 1e-3, (40, 2)) for s in rng.uniform(0.5, 1.5, 5)]
    inside: list[list[int]] = []
    real = ridge.fit_weights

    def spy(*args, **kwargs):
        inside.append(_blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr("us_promp_core.interaction_promp.fit_weights", spy)
    with threadpool_limits(limits=2, user_api="blas"):
        IProMP(n_basis=5).fit(demos, [0])
    assert inside and all(set(threads) == {1} for threads in inside)
