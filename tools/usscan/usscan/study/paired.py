"""Paired comparisons over test placements: mean difference with a 95 % t-interval.

Two methods scored on the same placements give per-placement values a_i, b_i (e.g. the in-plane
RMSE averaged over the observed fractions 5-55 %, mm). The difference d_i = a_i - b_i (positive:
b is lower, better) has mean d and the interval d +- t_{0.975, n-1} sd(d) / sqrt(n). The relative
improvement is 100 d / mean(a) %, its interval the difference's interval over the same mean(a)
(the baseline's mean taken as fixed). Placements of one seed share the fitted models, so the
interval treats them as independent draws of the test placement only.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy import stats

LOW_FRACTION_MAX = 0.55  # the paper's range of the claim: 5 % to 55 % observed


def low_fraction_mean(scores: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Mean over the fractions <= 55 % of per-placement scores.

    Args:
        scores: (..., F) per placement and fraction.
        fractions: (F,) observed fractions.

    Returns:
        (...,) the mean over the fractions in (0, 0.55].

    Raises:
        ValueError: no fraction is <= 55 %.
    """
    low = np.asarray(fractions) <= LOW_FRACTION_MAX + 1e-9
    if not low.any():
        raise ValueError("no observed fraction at or below 55 %")
    return np.asarray(scores)[..., low].mean(axis=-1)


def paired(baseline: np.ndarray, other: np.ndarray) -> dict[str, Any]:
    """baseline - other per placement: mean, 95 % t-interval, relative improvement, share lower.

    Args:
        baseline: (n,) the reference method's scores (e.g. mm).
        other: (n,) the compared method's scores on the same placements.

    Returns:
        {"n", "baseline_mean", "other_mean", "difference" (mean, units of the scores),
        "ci95" [low, high], "improvement_pct" (100 d / baseline mean), "improvement_ci95_pct",
        "other_lower_share", "significant" (the interval excludes 0)}.

    Raises:
        ValueError: shapes differ or fewer than two placements.
    """
    a, b = np.asarray(baseline, dtype=float).ravel(), np.asarray(other, dtype=float).ravel()
    if a.shape != b.shape or a.size < 2:
        raise ValueError(f"need two paired arrays of >= 2 placements, got {a.shape} and {b.shape}")
    d = a - b
    half = float(stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size))
    mean, base = float(d.mean()), float(a.mean())
    return {
        "n": int(d.size),
        "baseline_mean": round(base, 4),
        "other_mean": round(float(b.mean()), 4),
        "difference": round(mean, 4),
        "ci95": [round(mean - half, 4), round(mean + half, 4)],
        "improvement_pct": round(100.0 * mean / base, 2),
        "improvement_ci95_pct": [round(100.0 * (mean - half) / base, 2), round(100.0 * (mean + half) / base, 2)],
        "other_lower_share": round(float((d > 0).mean()), 3),
        "significant": bool(mean - half > 0 or mean + half < 0),
    }


SAME_WITHIN_PCT = 0.1  # a 95 % interval inside +-0.1 % reads "the same" (e.g. BMA settled on one model)


def verdict(result: dict[str, Any], better: str, worse: str) -> str:
    """A short sentence: which is lower and whether the 95 % interval excludes no difference
    (``better`` names the method that is lower when the difference is positive)."""
    low, high = result["improvement_ci95_pct"]
    if max(abs(low), abs(high)) < SAME_WITHIN_PCT:
        return f"the same to within {SAME_WITHIN_PCT:g} % (95 % CI {low:+.2f} to {high:+.2f} %)"
    if not result["significant"]:
        return f"no clear difference ({result['improvement_pct']:+.1f} %, 95 % CI {low:+.1f} to {high:+.1f} %)"
    who = better if result["difference"] > 0 else worse
    return f"{who} lower by {abs(result['improvement_pct']):.1f} % (95 % CI {low:+.1f} to {high:+.1f} %)"
