"""Bayesian model averaging (BMA) of models of the same observations.

With equal prior probabilities, model m's posterior probability after observations y_1..k is
    w_m = p_m(y_1..k) / sum_j p_j(y_1..k)
where p_m(y_1..k) is its marginal likelihood (evidence) of the observations so far; the averaged
prediction of any quantity is sum_m w_m * prediction_m. Evidences are handled as logarithms
(a softmax), so the weights stay finite however many observations there are.
"""
from __future__ import annotations

import numpy as np


def bma_weights(log_evidence: np.ndarray) -> np.ndarray:
    """Posterior model probabilities from log-evidences, equal priors.

    Args:
        log_evidence: (M, ...) log p_m(observations) per model (nats), any trailing shape (e.g.
            one value per observed fraction).

    Returns:
        (M, ...) weights in [0, 1] summing to one over the first axis.

    Raises:
        ValueError: fewer than one model or a value that is not finite.
    """
    values = np.asarray(log_evidence, dtype=float)
    if values.ndim < 1 or values.shape[0] < 1:
        raise ValueError(f"need log-evidences of at least one model, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("log-evidences must be finite")
    shifted = np.exp(values - values.max(axis=0, keepdims=True))
    return shifted / shifted.sum(axis=0, keepdims=True)


def bma_average(weights: np.ndarray, predictions: np.ndarray) -> np.ndarray:
    """sum_m w_m * prediction_m.

    Args:
        weights: (M, F) model weights per fraction (from `bma_weights`).
        predictions: (M, F, ...) each model's prediction per fraction.

    Returns:
        (F, ...) the averaged prediction.
    """
    w = np.asarray(weights, dtype=float)
    p = np.asarray(predictions, dtype=float)
    return np.einsum("mf,mf...->f...", w, p)
