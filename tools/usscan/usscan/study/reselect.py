"""Cross-validated parameters for any regime data set (training arrays only), all three model kinds.

As `selection` does for the geometric study, but for any observed features: the library's
`us_promp_core.select_parameters` (k-fold, fold = index mod k, true phases, every ``stride``-th
sample, the in-plane robot RMSE of the held-out demos averaged over them and the fractions) on
raw training arrays, for

- the iProMP: one (width, ridge, cov_reg, noise) of the grid;
- the interval iProMP: an upper and a strictly narrower lower (width, ridge), shared cov_reg and
  noise, and a gain gamma;
- the dual-width iProMP (`dual_width`): its two widths are the selected interval model's upper and
  lower widths (the same two bases); its (ridge, cov_reg, noise) are chosen from the grid.

No test demonstration enters: the caller passes the training arrays only.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from us_promp_core import IntervalIProMP, IProMP, select_parameters as select_library

from .data import IN_PLANE_AXES
from .dual_width import dual_width_class
from .params import IntervalParams, IProMPParams
from .regime_data import DualParams
from .selection import SelectionGrid, _spacings


def _common(n_obs: int, n_train: int, folds: int, fractions: np.ndarray, stride: int) -> dict[str, Any]:
    scored = [n_obs + axis for axis in IN_PLANE_AXES]
    return dict(folds=min(folds, n_train), fractions=tuple(fractions), stride=stride, scored_dims=scored)


def select_dual(arrays: list[np.ndarray], n_obs: int, interval: IntervalParams, fractions: np.ndarray, stride: int,
                folds: int, grid: SelectionGrid) -> tuple[DualParams, float]:
    """The dual-width model on the interval model's two widths; (its parameters, CV score mm)."""
    ratio = interval.lower_width / interval.upper_width
    n = interval.n_basis
    library_grid = {"n_basis": (n,), "width": (interval.upper_width,), "ridge": grid.ridges,
                    "cov_reg": grid.cov_regs, "noise": grid.noises}
    chosen = select_library(dual_width_class(ratio), arrays, list(range(n_obs)), grid=library_grid,
                            **_common(n_obs, len(arrays), folds, fractions, stride))
    p = chosen.params
    return DualParams(n, interval.upper_width, ratio, p["ridge"], p["cov_reg"], chosen.relative_noise), chosen.score


def select_all(arrays: list[np.ndarray], n_obs: int, fractions: np.ndarray, stride: int, n_basis: int, folds: int,
               grid: SelectionGrid) -> tuple[IProMPParams, IntervalParams, DualParams, dict[str, float]]:
    """Select the iProMP, the interval iProMP and the dual-width iProMP on training arrays.

    Args:
        arrays: raw training arrays (T_i, n_obs + 3), features first, robot mm last.
        n_obs: number of observed features.
        fractions: the observed fractions scored.
        stride: observe every stride-th sample of a held-out demo.
        n_basis: basis functions per dimension.
        folds: folds (at most the number of demos: leave-one-out).
        grid: the candidate values.

    Returns:
        (iProMP, interval, dual parameters, {method: CV score in mm}).
    """
    common = _common(n_obs, len(arrays), folds, fractions, stride)
    observed = list(range(n_obs))
    single = select_library(IProMP, arrays, observed, grid=grid.library_grid(n_basis, False), **common)
    pair = select_library(IntervalIProMP, arrays, observed, grid=grid.library_grid(n_basis, True), **common)
    p, q = single.params, pair.params
    ipromp = IProMPParams(n_basis, _spacings(p["width"], n_basis), p["ridge"], p["cov_reg"], single.relative_noise)
    interval = IntervalParams(n_basis, _spacings(q["upper_width"], n_basis), _spacings(q["lower_width"], n_basis),
                              q["upper_ridge"], q["lower_ridge"], q["cov_reg"], q["gamma"], pair.relative_noise,
                              q["alpha0"])
    dual, dual_score = select_dual(arrays, n_obs, interval, fractions, stride, folds, grid)
    return ipromp, interval, dual, {"ipromp": round(single.score, 4), "interval": round(pair.score, 4),
                                    "dual": round(dual_score, 4)}
