"""Parameter selection for the study: `us_promp_core.select_parameters` on the TRAINING demonstrations.

Both methods get the same budget: one grid of single-basis configurations (width, ridge,
cov_reg, noise) at the study's number of basis functions. The iProMP picks one configuration; the
interval iProMP picks an upper and a lower configuration (upper strictly wider; same cov_reg and
noise, as the library shares them) and a gain gamma. The library's score is the study's: k-fold
cross-validation (fold = index mod k), true phases, every ``stride``-th image, the RMSE of the
in-plane robot translation (lateral and beam, mm, `data.rmse_mm`) of the held-out demonstrations,
averaged over them and the observed fractions. The elevation component is left out of the score:
the image features cannot tell its sign (docs/study.md), so its error only measures how strongly
a configuration follows spurious feature/elevation correlations of the training set.

The demonstrations go to the library in raw units (features in mm^2 and mm): the library scales
the observation noise to each fold's training variance, which is what standardising the features
on each fold's training part did, so no held-out sample enters the scaling. The chosen relative
noise is the study's noise in standardised feature units^2 (unit variance over the training
samples).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from us_promp_core import IntervalIProMP, IProMP, Selection, default_width, select_parameters as select_library

from .data import IN_PLANE_AXES, OBSERVED_DIMS, ROBOT_DIMS, StudyDemo
from .params import IntervalParams, IProMPParams, SelectedParams

TOP_ROWS = 10  # best candidates written to the selection record, per method


@dataclass(frozen=True)
class SelectionGrid:
    """Candidate values (units as in `params`)."""

    widths: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    ridges: tuple[float, ...] = (1e-6, 1e-2, 1.0)
    cov_regs: tuple[float, ...] = (1e-5, 1e-2, 1.0)
    noises: tuple[float, ...] = (1e-3, 1e-2, 1e-1)
    gammas: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0)

    def __post_init__(self) -> None:
        for name in ("widths", "ridges", "cov_regs", "noises", "gammas"):
            values = getattr(self, name)
            if not values or any(not np.isfinite(v) or v < 0 for v in values):
                raise ValueError(f"SelectionGrid.{name} must be a non-empty tuple of numbers >= 0, got {values!r}")
        if len(set(self.widths)) < 2:
            raise ValueError("SelectionGrid.widths needs at least two different widths (upper > lower)")

    def library_grid(self, n_basis: int, interval: bool) -> dict[str, tuple[float, ...]]:
        """The grid in `us_promp_core.select_parameters` terms (widths in centre spacings).

        Args:
            n_basis: the number of basis functions (fixed).
            interval: add the interval model's ``gamma``.

        Returns:
            {parameter: candidate values}.
        """
        grid: dict[str, tuple[float, ...]] = {"n_basis": (n_basis,), "width": self.widths, "ridge": self.ridges,
                                              "cov_reg": self.cov_regs, "noise": self.noises}
        if interval:
            grid["gamma"] = self.gammas
        return grid


def _spacings(width: float, n_basis: int) -> float:
    """A width in phase units as centre spacings (rounded off the float division)."""
    return round(width / default_width(n_basis), 9)


def _top(selection: Selection, interval: bool) -> list[dict[str, Any]]:
    rows = sorted(range(len(selection.table)), key=lambda r: selection.table[r]["score"])[:TOP_ROWS]
    out = []
    for r in rows:
        row = selection.table[r]
        params, n_basis = row["params"], row["params"]["n_basis"]
        if interval:
            entry = {"upper_width": _spacings(params["upper_width"], n_basis), "upper_ridge": params["upper_ridge"],
                     "lower_width": _spacings(params["lower_width"], n_basis), "lower_ridge": params["lower_ridge"],
                     "cov_reg": params["cov_reg"], "noise": row["relative_noise"], "gamma": params["gamma"]}
        else:
            entry = {"width": _spacings(params["width"], n_basis), "ridge": params["ridge"],
                     "cov_reg": params["cov_reg"], "noise": row["relative_noise"]}
        out.append({**entry, "cv_rmse_mm": round(row["score"], 4)})
    return out


def select_parameters(demos: list[StudyDemo], fractions: np.ndarray, stride: int, n_basis: int,
                      folds: int = 5, grid: SelectionGrid = SelectionGrid(), progress: bool = True) -> SelectedParams:
    """Cross-validate every grid configuration on ``demos`` (training data only) and pick the best.

    Args:
        demos: the training demonstrations.
        fractions: the observed fractions scored.
        stride: condition on every stride-th image.
        n_basis: the number of basis functions.
        folds: the cross-validation folds, in [2, len(demos)].
        grid: the candidate values.
        progress: show progress.

    Returns:
        The selected iProMP and interval parameters and a record of the selection.

    Raises:
        ValueError: ``folds`` outside [2, len(demos)].
    """
    if not 2 <= folds <= len(demos):
        raise ValueError(f"folds must be in [2, number of demos = {len(demos)}], got {folds}")
    states = [d.raw_state for d in demos]
    scored = [ROBOT_DIMS[axis] for axis in IN_PLANE_AXES]
    common = dict(folds=folds, progress=progress, fractions=tuple(fractions), stride=stride, scored_dims=scored)
    single = select_library(IProMP, states, list(OBSERVED_DIMS), grid=grid.library_grid(n_basis, False), **common)
    pair = select_library(IntervalIProMP, states, list(OBSERVED_DIMS), grid=grid.library_grid(n_basis, True), **common)
    p, q = single.params, pair.params
    ipromp = IProMPParams(n_basis, _spacings(p["width"], n_basis), p["ridge"], p["cov_reg"], single.relative_noise)
    interval = IntervalParams(n_basis, _spacings(q["upper_width"], n_basis), _spacings(q["lower_width"], n_basis),
                              q["upper_ridge"], q["lower_ridge"], q["cov_reg"], q["gamma"], pair.relative_noise,
                              q["alpha0"])
    selection = {
        "method": f"us_promp_core.select_parameters: {folds}-fold cross-validation over {len(demos)} training "
                  f"demonstrations (fold = index mod {folds})",
        "score": "in-plane robot translation RMSE (lateral + beam, mm, true phases), mean over held-out demos "
                 "and observed fractions, then over folds",
        "library_scoring": single.scoring,
        "fractions": [round(float(f), 4) for f in fractions],
        "observation_stride": stride,
        "grid": {"widths_in_centre_spacings": list(grid.widths), "ridges": list(grid.ridges),
                 "cov_regs": list(grid.cov_regs), "noises": list(grid.noises), "gammas": list(grid.gammas)},
        "configurations_scored": {"ipromp": len(single.table), "interval": len(pair.table)},
        "ipromp_cv_rmse_mm": round(single.score, 4),
        "interval_cv_rmse_mm": round(pair.score, 4),
        "top_ipromp": _top(single, False),
        "top_interval": _top(pair, True),
    }
    return SelectedParams(ipromp, interval, selection)
