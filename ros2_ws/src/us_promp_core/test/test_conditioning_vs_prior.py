"""On held-out demonstrations a conditioned prediction is never much worse than the prior.

The case that showed the problem: a wide basis (4 centre spacings) and dense, nearly noise-free
observations (every sample, sensor noise 1e-8) of demonstrations the basis cannot represent
exactly (a sigmoid progress of random timing plus a small fast wobble). An update that treats
every observation as an exact sample of H^T w (the model noise Sigma_y left out) makes the
weights explain that residual through near-invisible directions of the wide basis, and the robot
prediction swings far beyond the prior's error; with Sigma_y in the update it does not.

Narrower bases are left out on purpose: with 20 demos for 30 observed weights and the smallest
cov_reg, chance cross-covariances can still put a narrow basis up to 1.3 times the prior at full
observation here (ordinary over-fitting of a covariance learnt from few demos, not the update's
gain), which is what cov_reg regularises and select_parameters chooses on the data.
"""
import numpy as np
import pytest

from us_promp_core import IProMP, default_width, gaussian

FRACTIONS = (0.1, 0.3, 0.5, 0.7, 1.0)


def progress_demo(rng: np.random.Generator, n_samples: int) -> np.ndarray:
    """(n_samples, 4): two observed dims driven by a sigmoid progress of random amplitude, time and
    steepness plus a 1 % wobble; robot dim 2 follows the progress, robot dim 3 is independent."""
    z = np.linspace(0.0, 1.0, n_samples)
    amplitude, centre, steepness = rng.normal(1.0, 0.3), rng.uniform(0.3, 0.7), rng.uniform(0.05, 0.15)
    wobble = 0.01 * np.sin(2 * np.pi * rng.uniform(5, 9) * z + rng.uniform(0, 2 * np.pi))
    progress = 1.0 / (1.0 + np.exp(-(z - centre) / steepness))
    observed = [amplitude * progress + wobble, amplitude * progress**2 - 0.5 * progress + wobble[::-1]]
    robot = [2.0 * amplitude * progress, rng.normal(0.0, 0.5) * np.sin(np.pi * z)]
    return np.column_stack(observed + robot)


@pytest.fixture(scope="module")
def split():
    rng = np.random.default_rng(1)
    train = [progress_demo(rng, int(rng.integers(90, 110))) for _ in range(20)]
    held_out = [progress_demo(rng, 100) for _ in range(10)]
    return train, held_out


def robot_rmse(predicted: np.ndarray, demo: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((predicted - demo[:, 2:]) ** 2, axis=1))))


@pytest.mark.parametrize("spacings", [2.0, 4.0])
def test_conditioned_prediction_is_never_much_worse_than_the_prior(split, spacings):
    train, held_out = split
    model = IProMP(n_basis=15, width=spacings * default_width(15)).fit(train, [0, 1])
    z = np.linspace(0.0, 1.0, 100)
    prior = np.mean([robot_rmse(model.mean_trajectory(z)[:, 2:], demo) for demo in held_out])
    for fraction in FRACTIONS:
        seen = np.flatnonzero(z <= fraction + 1e-9)
        conditioned = np.mean([
            robot_rmse(model.condition(z[seen], demo[seen][:, :2], 1e-8).mean_trajectory(z)[:, 2:], demo)
            for demo in held_out
        ])
        assert conditioned <= 1.1 * prior, (fraction, conditioned, prior)


def test_the_case_shows_the_problem_without_the_model_noise(split):
    """The same wide-basis case with the sensor noise alone in the update: far worse than the prior."""
    train, held_out = split
    model = IProMP(n_basis=15, width=4.0 * default_width(15)).fit(train, [0, 1])
    z = np.linspace(0.0, 1.0, 100)
    prior = np.mean([robot_rmse(model.mean_trajectory(z)[:, 2:], demo) for demo in held_out])
    worst = 0.0
    for fraction in FRACTIONS:
        seen = np.flatnonzero(z <= fraction + 1e-9)
        errors = []
        for demo in held_out:
            mean, _ = gaussian.condition(model.weight_mean, model.weight_cov, model.basis(z[seen]), slice(0, 2),
                                         demo[seen][:, :2], 1e-8 * np.eye(2))
            errors.append(robot_rmse(model.basis(z) @ mean.reshape(4, 15)[2:].T, demo))
        worst = max(worst, np.mean(errors) / prior)
    assert worst > 3.0
