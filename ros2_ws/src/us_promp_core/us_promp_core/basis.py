"""Normalised Gaussian basis functions over the phase z in [0, 1].

psi_n(z) = b_n(z) / sum_m b_m(z),  b_n(z) = exp(-(z - c_n)^2 / (2 width^2)),
centres c_n = linspace(0, 1, N) (the first and last centre sit on the ends of the phase range; the
normalisation keeps the ends well covered, so no centres are placed beyond [0, 1]). ``width`` is
the standard deviation of each Gaussian in phase units.
"""
from __future__ import annotations

import functools

import numpy as np

from .validation import phases_array, positive_int, positive_scalar

CACHED_MAX_PHASES = 4096


def _evaluate(centres: np.ndarray, width: float, phases: np.ndarray) -> np.ndarray:
    """Normalised activations (len, N), read-only."""
    sq = (phases[:, None] - centres[None, :]) ** 2
    # Shift by the nearest centre's distance before exp: the ratio is unchanged and a narrow
    # width cannot underflow every activation of a row to zero.
    sq -= sq.min(axis=1, keepdims=True)
    activation = np.exp(sq * (-0.5 / width**2))
    activation /= activation.sum(axis=1, keepdims=True)
    activation.flags.writeable = False
    return activation


@functools.lru_cache(maxsize=32)
def _cached_basis(n_basis: int, width: float, phase_bytes: bytes) -> np.ndarray:
    return _evaluate(np.linspace(0.0, 1.0, n_basis), width, np.frombuffer(phase_bytes, dtype=float))


def default_width(n_basis: int) -> float:
    """The spacing between basis centres, the unit of the default widths.

    Args:
        n_basis: N >= 1.

    Returns:
        1 / (N - 1) in phase units (1.0 for N = 1).
    """
    return 1.0 / max(positive_int(n_basis, "n_basis") - 1, 1)


class GaussianBasis:
    """N normalised Gaussians with centres linspace(0, 1, N) and a common width.

    Args:
        n_basis: N >= 1.
        width: standard deviation of each Gaussian (phase units, > 0).
    """

    def __init__(self, n_basis: int, width: float) -> None:
        self.n_basis = positive_int(n_basis, "n_basis")
        self.width = positive_scalar(width, "basis width")
        self.centres = np.linspace(0.0, 1.0, self.n_basis)
        self.centres.flags.writeable = False

    def __call__(self, phases: np.ndarray) -> np.ndarray:
        """The basis at checked phases.

        Args:
            phases: (len,) in [0, 1].

        Returns:
            Psi (len, N), each row summing to one (read-only).
        """
        return self.evaluate_unchecked(phases_array(phases))

    def evaluate_unchecked(self, phases: np.ndarray) -> np.ndarray:
        """The basis at phases the caller has already checked.

        Phase grids of up to CACHED_MAX_PHASES points are cached (least recently used, a few
        grids), so predicting on the same grid every control cycle evaluates it once.

        Args:
            phases: (len,) float array in [0, 1].

        Returns:
            Psi (len, N), read-only.
        """
        if phases.size <= CACHED_MAX_PHASES:
            return _cached_basis(self.n_basis, self.width, phases.tobytes())
        return _evaluate(self.centres, self.width, phases)

    def __repr__(self) -> str:
        return f"GaussianBasis(n_basis={self.n_basis}, width={self.width:g})"
