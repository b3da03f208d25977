"""Synthetic demonstrations shared by the us_promp_core tests."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest


def coupled_demo(rng: np.random.Generator, n_samples: int, noise: float = 0.01) -> np.ndarray:
    """One demo (n_samples, 4): two observed dims and two unobserved dims driven by the same
    random amplitude a and offset b, so observing dims 0-1 informs dims 2-3."""
    z = np.linspace(0.0, 1.0, n_samples)
    a, b = rng.normal(1.0, 0.2), rng.normal(0.0, 0.3)
    clean = np.stack(
        [a * np.sin(3.0 * z) + b, a * z**2, 2.0 * a * np.sin(3.0 * z) - b, a * np.cos(2.0 * z)], axis=1
    )
    return clean + rng.normal(0.0, noise, clean.shape)


@pytest.fixture
def make_demos() -> Callable[..., list[np.ndarray]]:
    """make_demos(n_demos, seed=0, lengths=(80, 120)) -> list of (T_i, 4) demos."""

    def make(n_demos: int, seed: int = 0, lengths: tuple[int, int] = (80, 120)) -> list[np.ndarray]:
        rng = np.random.default_rng(seed)
        return [coupled_demo(rng, int(rng.integers(*lengths))) for _ in range(n_demos)]

    return make


@pytest.fixture
def demos(make_demos: Callable[..., list[np.ndarray]]) -> list[np.ndarray]:
    """Twelve demos of 80-120 samples, 4 dims (observed: 0, 1)."""
    return make_demos(12)


@pytest.fixture
def new_trajectory() -> np.ndarray:
    """A held-out trajectory from the same family, (100, 4)."""
    return coupled_demo(np.random.default_rng(12345), 100, noise=0.0)
