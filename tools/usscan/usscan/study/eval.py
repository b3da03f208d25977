"""Evaluation of fitted models on held-out test demonstrations: condition on a prefix of the image
features, predict the whole robot trajectory, score it (`data.rmse_mm`).

Two phase variants:

- ``true_phase``: observations at their true phases t / T (the duration T of the test
  demonstration is known, as in the paper's study). Prefixes grow, so each model is conditioned
  incrementally (the interval model's alpha adapts along the way, as at reproduction).
- ``estimated_phase``: only the times t are known; for each prefix the model estimates the
  duration by maximum likelihood (`condition_on_times`) over the training durations widened by
  ``DURATION_MARGIN`` on both sides (a test scan may be a little faster or slower than every
  demonstration), and conditions at t / T_hat. The prediction is scored in time: at sample time t the predicted robot position is
  the model's mean at phase min(t / T_hat, 1) (the robot holds the end pose after T_hat).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from us_promp_core import IntervalIProMP, IProMP

from .data import IN_PLANE_AXES, OBSERVED_DIMS, ROBOT_DIMS, FeatureScaler, StudyDemo, observed_indices, rmse_mm

VARIANTS = ("true_phase", "estimated_phase")
DURATION_MARGIN = 0.25
DURATION_GRID = 21  # grid points of the maximum-likelihood duration search (then refined)
METRICS = ("rmse_3d_mm", "rmse_in_plane_mm")


@dataclass
class PlacementScores:
    """Scores of one test demonstration, per fraction: ``scores[method][metric]`` (F,).

    Methods: "ipromp", "interval"; for the analysis, the interval model's own "interval_upper"
    and "interval_lower" predictions (same conditioning, no blend), their fixed equal blend
    "interval_equal_blend" (alpha kept at 0.5: averaging without adaptation), and "ipromp_prior",
    the unconditioned iProMP mean (what the demonstrations alone predict; in the estimated
    variant at the mean training duration). ``alpha`` (F,) is the interval model's robot alpha
    after each prefix; ``duration_s`` (F,) per method the duration used (true, or the estimate).
    """

    scores: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    alpha: np.ndarray | None = None
    duration_s: dict[str, np.ndarray] = field(default_factory=dict)


def _score(predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    axes = list(IN_PLANE_AXES)
    return {"rmse_3d_mm": rmse_mm(predicted, truth), "rmse_in_plane_mm": rmse_mm(predicted[:, axes], truth[:, axes])}


def _record(out: PlacementScores, method: str, f: int, n_fractions: int, predicted: np.ndarray,
            truth: np.ndarray) -> None:
    per_metric = out.scores.setdefault(method, {m: np.empty(n_fractions) for m in METRICS})
    for metric, value in _score(predicted, truth).items():
        per_metric[metric][f] = value


def evaluate_placement(ipromp: IProMP, ipromp_noise: float, interval: IntervalIProMP, interval_noise: float,
                       demo: StudyDemo, scaler: FeatureScaler, fractions: np.ndarray, stride: int,
                       variant: str) -> PlacementScores:
    """Scores of fitted models on one test demonstration for every observed fraction.

    Args:
        ipromp: the fitted iProMP.
        ipromp_noise: its observation noise.
        interval: the fitted interval iProMP.
        interval_noise: its observation noise.
        demo: the test demonstration.
        scaler: scales the demonstration's state as in training.
        fractions: the observed fractions, in (0, 1].
        stride: condition on every stride-th image.
        variant: ``true_phase`` (phases t / T, T known) or ``estimated_phase`` (maximum-likelihood
            duration from the prefix).

    Returns:
        The scores per method and fraction, the interval's alpha and the durations used.

    Raises:
        ValueError: an unknown variant.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    observed, robot = list(OBSERVED_DIMS), list(ROBOT_DIMS)
    state, times, phases, truth = scaler.state(demo), demo.times_s, demo.phases, demo.robot_mm
    prefixes = [observed_indices(demo, f, stride) for f in fractions]
    n = fractions.size
    out = PlacementScores(alpha=np.empty(n), duration_s={"ipromp": np.empty(n), "interval": np.empty(n)})
    models = {"ipromp": (ipromp, ipromp_noise), "interval": (interval, interval_noise)}
    conditioned = dict.fromkeys(models)
    prior_duration = demo.duration_s if variant == "true_phase" else ipromp.mean_duration
    prior = ipromp.mean_trajectory(np.minimum(times / prior_duration, 1.0))[:, robot]
    seen = 0
    for f, prefix in enumerate(prefixes):
        _record(out, "ipromp_prior", f, n, prior, truth)
        for method, (model, noise) in models.items():
            if variant == "true_phase":
                new = prefix[seen:]
                current = model if conditioned[method] is None else conditioned[method]
                if new.size:
                    current = current.condition(phases[new], state[new][:, observed], noise)
                conditioned[method] = current
                duration = demo.duration_s
            else:
                durations = model.durations
                plausible = ((1.0 - DURATION_MARGIN) * durations.min(), (1.0 + DURATION_MARGIN) * durations.max())
                values = state[prefix][:, observed]
                estimate = model.estimate_duration(times[prefix], values, noise, plausible, DURATION_GRID)
                current = model.condition_on_times(times[prefix], values, noise, duration=estimate)
                duration = float(current.duration)
            eval_phases = np.minimum(times / duration, 1.0)
            out.duration_s[method][f] = duration
            _record(out, method, f, n, current.mean_trajectory(eval_phases)[:, robot], truth)
            if method == "interval":
                out.alpha[f] = float(current.alpha[robot[0]])
                upper = current.upper.mean_trajectory(eval_phases)[:, robot]
                lower = current.lower.mean_trajectory(eval_phases)[:, robot]
                _record(out, "interval_upper", f, n, upper, truth)
                _record(out, "interval_lower", f, n, lower, truth)
                _record(out, "interval_equal_blend", f, n, 0.5 * (upper + lower), truth)
        seen = prefix.size
    return out
