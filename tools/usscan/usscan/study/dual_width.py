"""A single iProMP whose basis holds both widths of the interval model (an alternative to the blend).

Per dimension the basis is the N normalised Gaussians of the wide width and the N of the narrow
width on the same centres, each set normalised as `us_promp_core.GaussianBasis` does and scaled
by 1/2 (rows sum to one): 2N functions, fitted by the same ridge regression, one weight
distribution over all of them, conditioned and predicted exactly like `IProMP`. Instead of blending
two fitted models, the regression decides per demonstration how much of each width it uses.

`dual_width_class(ratio)` makes the `IProMP` subclass for narrow width = ``ratio`` x wide width,
constructed like `IProMP` (``n_basis`` is N, ``width`` the wide width in phase units), so
`us_promp_core.select_parameters` can cross-validate it. Its ``n_basis`` reports 2N (the weights
per dimension). Study use only: it is not written to model files.
"""
from __future__ import annotations

import functools

import numpy as np

from us_promp_core import GaussianBasis, IProMP


class DualWidthBasis:
    """Wide and narrow normalised Gaussians on the same N centres, (len, 2N) rows summing to one.

    Args:
        n_basis: N centres, linspace(0, 1, N).
        wide_width: standard deviation of the wide set (phase units).
        narrow_width: standard deviation of the narrow set (phase units, <= wide_width).
    """

    def __init__(self, n_basis: int, wide_width: float, narrow_width: float) -> None:
        if not 0.0 < narrow_width <= wide_width:
            raise ValueError(f"need 0 < narrow width <= wide width, got {narrow_width}, {wide_width}")
        self.wide = GaussianBasis(n_basis, wide_width)
        self.narrow = GaussianBasis(n_basis, narrow_width)
        self.n_basis = 2 * self.wide.n_basis
        self.width = self.wide.width
        self.centres = self.wide.centres

    def __call__(self, phases: np.ndarray) -> np.ndarray:
        """The basis at checked phases, (len, 2N)."""
        return np.hstack([self.wide(phases), self.narrow(phases)]) * 0.5

    def evaluate_unchecked(self, phases: np.ndarray) -> np.ndarray:
        """The basis at phases already checked, (len, 2N) (read-only)."""
        out = np.hstack([self.wide.evaluate_unchecked(phases), self.narrow.evaluate_unchecked(phases)]) * 0.5
        out.flags.writeable = False
        return out

    def __repr__(self) -> str:
        return f"DualWidthBasis(N={self.wide.n_basis}, widths={self.wide.width:g}, {self.narrow.width:g})"


@functools.lru_cache(maxsize=None)
def dual_width_class(ratio: float) -> type[IProMP]:
    """The IProMP subclass with a dual-width basis, narrow width = ``ratio`` x wide width.

    Args:
        ratio: narrow / wide width, in (0, 1].

    Returns:
        A class constructed as IProMP(n_basis, width (the wide one, phase units), ridge, cov_reg).
    """
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"the width ratio must lie in (0, 1], got {ratio}")

    class DualWidthIProMP(IProMP):
        """IProMP on a `DualWidthBasis` (wide ``width``, narrow ``width * RATIO``)."""

        RATIO = float(ratio)

        def __init__(self, n_basis: int = 15, width: float | None = None, ridge: float = 1e-6,
                     cov_reg: float = 1e-5) -> None:
            super().__init__(n_basis=n_basis, width=width, ridge=ridge, cov_reg=cov_reg)
            wide = self._basis.width
            self._basis = DualWidthBasis(self._basis.n_basis, wide, wide * self.RATIO)

    DualWidthIProMP.__name__ = DualWidthIProMP.__qualname__ = f"DualWidthIProMP_{ratio:g}"
    return DualWidthIProMP
