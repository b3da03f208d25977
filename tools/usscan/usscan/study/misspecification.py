"""Misspecification regime: the iProMP's basis fixed away from the cross-validated choice.

For every cell (N basis functions, width w in centre spacings 1 / (N - 1)) of a grid:

- ``ipromp``: one IProMP with N functions of width w;
- ``interval``: the interval iProMP bracketing it: upper width 2 w, lower width w / 2 (same N),
  the paper's alpha law with the selected gain gamma and alpha0;
- ``bma``: Bayesian model averaging of the same upper and lower models;
- ``dual``: one IProMP whose basis holds both widths 2 w and w / 2;
- ``upper``, ``lower``: the bracketing models alone.

Every model shares the selected iProMP's ridge, cov_reg and observation noise, so a cell differs
from the selected iProMP only in its basis. Scored at the true phases (`regime_eval.single_run`,
exact and fast): single models are fitted once per (N, width) and shared by the cells that use
them.
"""
from __future__ import annotations

import numpy as np

from us_promp_core import IProMP, default_width
from us_promp_core.selection import replay_alpha

from .bma import bma_average, bma_weights
from .dual_width import dual_width_class
from .params import IProMPParams
from .regime_data import ROBOT_NAMES, RegimeSet, Scaler
from .regime_eval import Scores, SingleRun, blend, single_run

CELL_METHODS = ("ipromp", "interval", "bma", "dual", "upper", "lower")
BRACKET = 2.0  # upper = BRACKET * w, lower = w / BRACKET


def _fit(model: IProMP, arrays: list[np.ndarray], data: RegimeSet) -> IProMP | None:
    names = list(data.feature_names) + list(ROBOT_NAMES)
    try:
        return model.fit(arrays, list(range(data.n_obs)), dim_names=names, durations=data.durations_s)
    except ValueError:  # a ridge system too ill-conditioned for this basis: the cell is left out
        return None


def misspecification_scores(data: RegimeSet, n_basis: tuple[int, ...], widths: tuple[float, ...],
                            base: IProMPParams, gamma: float, alpha0: float, fractions: np.ndarray
                            ) -> dict[tuple[int, float], dict[str, np.ndarray]]:
    """In-plane RMSE of every method in every grid cell on every test demonstration.

    Args:
        data: training and test data (one seed).
        n_basis: the grid's numbers of basis functions.
        widths: the grid's iProMP widths (centre spacings).
        base: the selected iProMP (its ridge, cov_reg and noise are used everywhere).
        gamma: the interval model's gain.
        alpha0: its initial alpha.
        fractions: observed fractions.

    Returns:
        {(N, w): {method: (placements, F) in-plane RMSE (mm)}}; NaN where a model could not be
        fitted.
    """
    scaler = Scaler.fit(data.train, data.n_obs)
    arrays = [scaler.array(a) for a in data.train]
    tests = [scaler.test(d) for d in data.test]
    out: dict[tuple[int, float], dict[str, np.ndarray]] = {}
    for n in n_basis:
        spacing = default_width(n)
        singles = sorted({round(w * f, 9) for w in widths for f in (1.0 / BRACKET, 1.0, BRACKET)})
        models = {w: _fit(IProMP(n_basis=n, width=w * spacing, ridge=base.ridge, cov_reg=base.cov_reg), arrays, data)
                  for w in singles}
        duals = {w: _fit(dual_width_class(1.0 / BRACKET**2)(n_basis=n, width=BRACKET * w * spacing, ridge=base.ridge,
                                                             cov_reg=base.cov_reg), arrays, data) for w in widths}
        cells = {w: {m: np.full((len(tests), fractions.size), np.nan) for m in CELL_METHODS} for w in widths}
        for p, demo in enumerate(tests):
            counts = demo.counts(fractions)
            runs: dict[float, SingleRun | None] = {
                w: None if m is None else single_run(m, base.noise, demo, counts) for w, m in models.items()}
            for w in widths:
                cell = cells[w]
                own, up, low = (runs[round(w * f, 9)] for f in (1.0, BRACKET, 1.0 / BRACKET))
                scores = Scores()
                if own is not None:
                    scores.record("ipromp", own.predicted, demo.robot_mm)
                if up is not None and low is not None:
                    variance = models[round(w * BRACKET, 9)].dim_variance[: data.n_obs]
                    alpha = replay_alpha(up.onestep[None], low.onestep[None], demo.obs_values[: counts.max()],
                                         variance, np.array([gamma]), alpha0, counts)[0, 0]
                    weights = bma_weights(np.stack([up.log_evidence, low.log_evidence]))
                    scores.record("interval", blend(alpha, up.predicted, low.predicted), demo.robot_mm)
                    scores.record("bma", bma_average(weights, np.stack([up.predicted, low.predicted])), demo.robot_mm)
                    scores.record("upper", up.predicted, demo.robot_mm)
                    scores.record("lower", low.predicted, demo.robot_mm)
                if duals[w] is not None:
                    scores.record("dual", single_run(duals[w], base.noise, demo, counts).predicted, demo.robot_mm)
                for method, metrics in scores.values.items():
                    cell[method][p] = metrics["rmse_in_plane_mm"]
        for w in widths:
            out[(n, w)] = cells[w]
    return out
