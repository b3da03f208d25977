"""Scoring of the regime study's methods on held-out test demonstrations, any set of observed features.

A test demonstration (`TestDemo`) has the robot trajectory at every 30 Hz sample and its observed
features at some of the samples (every 3rd: 10 Hz). For each observed fraction f the models see
the observations at t <= f T (at least the first) and predict the whole robot trajectory; the
in-plane RMSE (lateral + beam, mm, `data.rmse_mm`) and the 3-D RMSE are recorded. Methods:

- ``ipromp``: an `IProMP`;
- ``interval``: an `IntervalIProMP` (the paper's alpha law), with ``upper`` and ``lower`` its two
  models alone;
- ``bma``: Bayesian model averaging of the same upper and lower models, weights from their
  marginal likelihoods of the observations so far (`bma`);
- ``dual``: an iProMP whose basis holds both widths (`dual_width`), if given.

True phase (``true_phase``, T known): every model's posterior after each prefix comes from one
factorisation (`us_promp_core.gaussian.prefix_log_evidence`), the interval model's alpha law is
replayed on its models' one-step predictions (`us_promp_core.selection.replay_alpha`): equal to
conditioning the models one prefix after another (test against `eval.evaluate_placement`).
Estimated phase (``estimated_phase``): each model estimates the duration by maximum likelihood
(grid over the training durations widened by `eval.DURATION_MARGIN`), conditions at t / T_hat and
predicts at min(t / T_hat, 1), as `eval`; BMA weighs upper and lower, each at its own estimate, by
their likelihood there (a profile-likelihood approximation of the evidence).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from us_promp_core import IntervalIProMP, IProMP, gaussian
from us_promp_core.selection import replay_alpha

from .bma import bma_average, bma_weights
from .data import IN_PLANE_AXES, rmse_mm
from .eval import DURATION_GRID, DURATION_MARGIN

PHASES = ("true_phase", "estimated_phase")
METRICS = ("rmse_in_plane_mm", "rmse_3d_mm")


@dataclass(frozen=True)
class TestDemo:
    """A held-out demonstration: 30 Hz robot truth and the features at the observed samples.

    ``times_s`` (T,) s; ``robot_mm`` (T, 3) probe translation from the start, start probe frame;
    ``obs_index`` (K,) ascending sample indices observed (the first is 0); ``obs_values``
    (K, n_obs) the features there, in model units (scaled as the training data).
    """

    name: str
    times_s: np.ndarray
    robot_mm: np.ndarray
    obs_index: np.ndarray
    obs_values: np.ndarray

    @property
    def duration_s(self) -> float:
        """Duration T (s)."""
        return float(self.times_s[-1])

    def counts(self, fractions: np.ndarray) -> np.ndarray:
        """Observations seen at each fraction: those at t <= f T, at least one, (F,)."""
        seen = self.times_s[self.obs_index] <= np.asarray(fractions)[:, None] * self.duration_s + 1e-9
        return np.maximum(seen.sum(axis=1), 1)


@dataclass(frozen=True)
class Models:
    """The fitted models of one training set and their observation noise (model units^2, scalar
    or per observed dim); ``dual`` optional. All share the observed and robot dims."""

    ipromp: IProMP
    ipromp_noise: float | np.ndarray
    interval: IntervalIProMP
    interval_noise: float | np.ndarray
    dual: IProMP | None = None
    dual_noise: float | np.ndarray = 0.0

    @property
    def observed(self) -> np.ndarray:
        """The observed dims."""
        return np.asarray(self.ipromp.observed_dims)

    @property
    def robot(self) -> np.ndarray:
        """The robot dims (the unobserved ones: dx, dy, dz in mm)."""
        return np.asarray(self.ipromp.unobserved_dims)


@dataclass
class Scores:
    """Per method and metric the RMSE per fraction (F,) (mm); ``alpha`` (F,) the interval's robot
    alpha, ``bma_upper`` (F,) the BMA weight of the upper model, ``duration_s`` per method (F,)
    the duration used (true or estimated)."""

    values: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    alpha: np.ndarray | None = None
    bma_upper: np.ndarray | None = None
    duration_s: dict[str, np.ndarray] = field(default_factory=dict)

    def record(self, method: str, predicted: np.ndarray, truth: np.ndarray) -> None:
        """Store the scores of predictions (F, T, 3) against the truth (T, 3) (mm)."""
        axes = list(IN_PLANE_AXES)
        self.values[method] = {
            "rmse_in_plane_mm": np.array([rmse_mm(p[:, axes], truth[:, axes]) for p in predicted]),
            "rmse_3d_mm": np.array([rmse_mm(p, truth) for p in predicted]),
        }


def _noise(noise: float | np.ndarray, n_obs: int) -> np.ndarray:
    array = np.asarray(noise, dtype=float)
    return array * np.eye(n_obs) if array.ndim == 0 else np.diag(array)


@dataclass(frozen=True)
class SingleRun:
    """One single-basis model conditioned on each prefix (true phase): robot predictions
    (F, T, 3) mm, one-step predictions of the observations (K, n_obs), log-evidence (F,)."""

    predicted: np.ndarray
    onestep: np.ndarray
    log_evidence: np.ndarray


def single_run(model: IProMP, noise: float | np.ndarray, demo: TestDemo, counts: np.ndarray) -> SingleRun:
    """Condition ``model`` on each prefix at the true phases and predict the robot trajectory.

    Args:
        model: a fitted IProMP (or subclass), robot dims = its unobserved dims.
        noise: the sensor noise (model units^2).
        demo: the test demonstration.
        counts: (F,) prefix lengths.

    Returns:
        The run.
    """
    observed = np.asarray(model.observed_dims)
    robot = list(model.unobserved_dims)
    phases = demo.times_s / demo.duration_s
    psi_obs = model.basis(phases[demo.obs_index[: counts.max()]])
    values = demo.obs_values[: counts.max()]
    total = _noise(noise, observed.size) + np.diag(model.obs_noise_var[observed])
    posteriors, evidence = gaussian.prefix_log_evidence(model.weight_mean, model.weight_cov, psi_obs,
                                                        gaussian.dims_index(observed), values, total, counts)
    weights = posteriors.means.reshape(counts.size, model.n_dims, model.n_basis)[:, robot]
    predicted = np.einsum("tn,frn->ftr", model.basis(phases), weights)
    return SingleRun(predicted, posteriors.onestep, evidence)


def interval_alpha(interval: IntervalIProMP, upper: SingleRun, lower: SingleRun, demo: TestDemo,
                   counts: np.ndarray) -> np.ndarray:
    """The interval model's robot alpha after each prefix (F,), its law replayed on the runs."""
    observed = np.asarray(interval.observed_dims)
    values = demo.obs_values[: counts.max()]
    variance = interval.upper.dim_variance[observed]
    return replay_alpha(upper.onestep[None], lower.onestep[None], values, variance, np.array([interval.gamma]),
                        interval.alpha0, counts)[0, 0]


def blend(alpha: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """alpha * upper + (1 - alpha) * lower per fraction: alpha (F,), predictions (F, T, 3)."""
    return alpha[:, None, None] * upper + (1.0 - alpha[:, None, None]) * lower


def _true_phase(models: Models, demo: TestDemo, fractions: np.ndarray) -> Scores:
    counts = demo.counts(fractions)
    out = Scores()
    truth = demo.robot_mm
    ipromp = single_run(models.ipromp, models.ipromp_noise, demo, counts)
    upper = single_run(models.interval.upper, models.interval_noise, demo, counts)
    lower = single_run(models.interval.lower, models.interval_noise, demo, counts)
    out.alpha = interval_alpha(models.interval, upper, lower, demo, counts)
    weights = bma_weights(np.stack([upper.log_evidence, lower.log_evidence]))
    out.bma_upper = weights[0]
    out.record("ipromp", ipromp.predicted, truth)
    out.record("interval", blend(out.alpha, upper.predicted, lower.predicted), truth)
    out.record("upper", upper.predicted, truth)
    out.record("lower", lower.predicted, truth)
    out.record("bma", bma_average(weights, np.stack([upper.predicted, lower.predicted])), truth)
    if models.dual is not None:
        out.record("dual", single_run(models.dual, models.dual_noise, demo, counts).predicted, truth)
    for method in out.values:
        out.duration_s[method] = np.full(fractions.size, demo.duration_s)
    return out


def _estimated_phase(models: Models, demo: TestDemo, fractions: np.ndarray,
                     methods: tuple[str, ...] | None) -> Scores:
    counts = demo.counts(fractions)
    times, truth = demo.times_s, demo.robot_mm
    robot = list(models.robot)
    obs_times = times[demo.obs_index]
    named: dict[str, tuple[IProMP | IntervalIProMP, float | np.ndarray]] = {
        "ipromp": (models.ipromp, models.ipromp_noise), "interval": (models.interval, models.interval_noise),
        "upper": (models.interval.upper, models.interval_noise),
        "lower": (models.interval.lower, models.interval_noise)}
    if models.dual is not None:
        named["dual"] = (models.dual, models.dual_noise)
    if methods is not None:
        named = {m: v for m, v in named.items() if m in methods or (m in ("upper", "lower") and "bma" in methods)}
    predicted = {m: np.empty((fractions.size, times.size, 3)) for m in named}
    durations = {m: np.empty(fractions.size) for m in named}
    evidence = np.empty((2, fractions.size))
    alpha = np.empty(fractions.size)
    for f, n in enumerate(counts):
        t, values = obs_times[:n], demo.obs_values[:n]
        for method, (model, noise) in named.items():
            plausible = ((1.0 - DURATION_MARGIN) * model.durations.min(), (1.0 + DURATION_MARGIN) * model.durations.max())
            estimate = model.estimate_duration(t, values, noise, plausible, DURATION_GRID)
            current = model.condition_on_times(t, values, noise, duration=estimate)
            predicted[method][f] = current.mean_trajectory(np.minimum(times / estimate, 1.0))[:, robot]
            durations[method][f] = estimate
            if method in ("upper", "lower"):
                evidence[0 if method == "upper" else 1, f] = model.log_likelihood(t / estimate, values, noise)
            if method == "interval":
                alpha[f] = float(current.alpha[robot[0]])
    out = Scores(alpha=alpha if "interval" in named else None, duration_s=durations)
    for method, prediction in predicted.items():
        out.record(method, prediction, truth)
    if "upper" in named:
        weights = bma_weights(evidence)
        out.bma_upper = weights[0]
        out.record("bma", bma_average(weights, np.stack([predicted["upper"], predicted["lower"]])), truth)
        out.duration_s["bma"] = weights[0] * durations["upper"] + weights[1] * durations["lower"]
    return out


def evaluate(models: Models, demo: TestDemo, fractions: np.ndarray, phase: str,
             estimated_methods: tuple[str, ...] | None = None) -> Scores:
    """Scores of every method on one test demonstration.

    Args:
        models: the fitted models.
        demo: the test demonstration (features in model units).
        fractions: observed fractions in (0, 1].
        phase: ``true_phase`` or ``estimated_phase``.
        estimated_methods: with the estimated phase, only these methods (None: all; each
            duration estimate is a grid search, so leaving methods out saves most of the time).

    Returns:
        The scores per method, metric and fraction.

    Raises:
        ValueError: an unknown phase.
    """
    if phase not in PHASES:
        raise ValueError(f"phase must be one of {PHASES}, got {phase!r}")
    if phase == "true_phase":
        return _true_phase(models, demo, fractions)
    return _estimated_phase(models, demo, fractions, estimated_methods)
