"""Online phase: the duration estimated as observations arrive, conditioning, alpha carried across updates."""
import numpy as np
import pytest

from us_promp_core import IntervalIProMP, IProMP
from us_promp_core.navigation import PhaseConfig, PhaseTracker


def demos(rng: np.random.Generator, n: int = 12):
    """Observed: a feature that rises like the progress of the movement; unobserved: the motion."""
    arrays, durations = [], []
    for _ in range(n):
        duration = rng.uniform(4.0, 8.0)
        z = np.linspace(0.0, 1.0, int(duration * 30) + 1)
        progress = 3 * z**2 - 2 * z**3
        size = rng.uniform(0.8, 1.2)
        arrays.append(np.column_stack([size * progress, np.sin(np.pi * z) * size, 0.02 * size * progress]))
        durations.append(duration)
    return arrays, np.array(durations)


@pytest.fixture(scope="module")
def fitted():
    arrays, durations = demos(np.random.default_rng(3))
    return {cls.__name__: cls(n_basis=10).fit(arrays, [0, 1], durations=durations) for cls in (IProMP, IntervalIProMP)}


@pytest.mark.parametrize("name", ["IProMP", "IntervalIProMP"])
def test_the_duration_and_the_prediction_converge(fitted, name):
    model = fitted[name]
    tracker = PhaseTracker(model, np.full(2, 1e-4), PhaseConfig(min_spacing_s=0.1))
    true_duration, size = 6.5, 1.1
    for t in np.arange(0.0, 0.6 * true_duration, 1.0 / 30.0):
        z = t / true_duration
        tracker.add(t, [size * (3 * z**2 - 2 * z**3), size * np.sin(np.pi * z)])
    assert tracker.n_observations == pytest.approx(0.6 * true_duration / 0.1, abs=2)  # 10 Hz of the 30 Hz
    assert tracker.duration == pytest.approx(true_duration, rel=0.1)
    assert tracker.phase(tracker.last_time) == pytest.approx(0.6, abs=0.06)
    final = tracker.mean(np.array([1.0]))[0]
    assert final[2] == pytest.approx(0.02 * size, rel=0.1)


def test_alpha_is_carried_across_updates(fitted):
    model = fitted["IntervalIProMP"]
    tracker = PhaseTracker(model, np.full(2, 1e-4))
    assert tracker.alpha.tolist() == [model.alpha0] * 3
    for k, t in enumerate(np.arange(0.0, 3.0, 0.1)):
        z = t / 6.0
        tracker.add(t, [3 * z**2 - 2 * z**3, np.sin(np.pi * z)])
        assert tracker.model.alpha_history.shape[0] == k + 2  # one adaptive step per observation, no reset
    assert not np.allclose(tracker.alpha, model.alpha0)
    assert PhaseTracker(fitted["IProMP"], np.full(2, 1e-4)).alpha.size == 0


def test_the_tracker_needs_the_prior(fitted):
    model = fitted["IProMP"]
    with pytest.raises(ValueError, match="prior"):
        PhaseTracker(model.condition([0.0], [[0.0, 0.0]], 1e-4), np.full(2, 1e-4))
