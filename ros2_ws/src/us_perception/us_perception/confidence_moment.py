"""Confidence moment of the paper (eq. 24) and its resolution-free forms.

Index convention: C(i, j) with i = row = depth index (0 at the probe face) and j = column =
lateral index, both 0-based, C in [0, 1].

- moment            c_t = sum_i sum_j i * j * C(i, j)   (grows with the image size, ~ H^2 W^2)
- moment_normalised     = mean_ij (i / (H - 1)) * (j / (W - 1)) * C(i, j), in [0, 0.25] for C
                          in [0, 1]: normalised coordinates in [0, 1] and a mean over the pixels,
                          so the same scene gives about the same value at any resolution
                          (a single row or column counts as coordinate 0)
- mean_confidence       = mean_ij C(i, j)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MOMENT_ORDER = ("moment", "moment_normalised", "mean_confidence")


@dataclass(frozen=True)
class ConfidenceMoment:
    """The three confidence features of one map."""

    moment: float
    moment_normalised: float
    mean_confidence: float

    def as_array(self) -> np.ndarray:
        """float64 [moment, moment_normalised, mean_confidence] (the /us/confidence_moment order)."""
        return np.array([self.moment, self.moment_normalised, self.mean_confidence])


def confidence_moment(confidence: np.ndarray) -> ConfidenceMoment:
    """Moments of a 2-D confidence map (non-empty, finite); see the module docstring."""
    conf = np.asarray(confidence, dtype=np.float64)
    if conf.ndim != 2 or conf.size == 0:
        raise ValueError(f"confidence map must be a non-empty 2-D array, got shape {conf.shape}")
    if not np.all(np.isfinite(conf)):
        raise ValueError("confidence map contains NaN or infinite values")
    height, width = conf.shape
    rows = np.arange(height, dtype=np.float64)
    cols = np.arange(width, dtype=np.float64)
    weighted = rows @ conf @ cols  # sum_i sum_j i j C(i, j)
    scale = max(height - 1, 1) * max(width - 1, 1)
    return ConfidenceMoment(
        moment=float(weighted),
        moment_normalised=float(weighted / scale / conf.size),
        mean_confidence=float(conf.mean()),
    )
