"""Helpers for single 3-vectors (numpy's general routines cost microseconds on tiny arrays)."""
from __future__ import annotations

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (3,).

    Args:
        a: the first vector (3,).
        b: the second vector (3,).

    Returns:
        a x b (3,).
    """
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
