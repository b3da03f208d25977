"""Parameter selection for the study by k-fold cross-validation over the TRAINING demonstrations.

Both methods get the same budget: one grid of single-basis configurations (width, ridge,
cov_reg, noise). The iProMP picks one configuration; the interval iProMP picks an upper and a
lower configuration (upper strictly wider; same cov_reg and noise, as the library shares them)
and a gain gamma. Score: the in-plane robot-translation RMSE (lateral and beam components, mm,
`data.rmse_mm`, true phases) of the held-out fold's demonstrations, averaged over the
held-out demos and the observed fractions. The elevation component is left out of the score: the
image features cannot tell its sign (docs/study.md), so its error only measures how strongly a
configuration follows spurious feature/elevation correlations of the training set.

Speed: an interval iProMP's upper and lower models are conditioned exactly like two independent
iProMPs; alpha only blends them. So every single configuration is run once per held-out demo
(observations one at a time, recording its one-step-ahead prediction of each observation and its
robot prediction after each fraction), and every (upper, lower, gamma) is then scored from those
runs with the adaptive law replayed in `adapt_alpha` (the same update as
`us_promp_core.IntervalIProMP`; tests/test_study.py checks they agree) and the blended error in
closed form (`blended_rmse`).
"""
from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from us_promp_core import IProMP

from .data import (
    IN_PLANE_AXES, OBSERVED_DIMS, ROBOT_DIMS, STATE_NAMES, FeatureScaler, StudyDemo, observed_indices,
)
from .params import IntervalParams, IProMPParams, SelectedParams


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


@dataclass(frozen=True)
class PrefixRun:
    """One model conditioned on a demo's observations one at a time.

    onestep: (K, 3) prediction of each observation before it was seen (model units);
    robot: (F, M, 3) robot translation (mm) over the whole demo after each fraction's prefix.
    """

    onestep: np.ndarray
    robot: np.ndarray


def prefix_run(model: IProMP, state: np.ndarray, phases: np.ndarray, obs_index: np.ndarray,
               boundaries: np.ndarray, noise: float) -> PrefixRun:
    """Condition ``model`` on observations ``obs_index`` in order; record as in `PrefixRun`.

    ``boundaries[f]`` is the number of observations in fraction f's prefix (non-decreasing, >= 1).
    """
    observed, robot = list(OBSERVED_DIMS), list(ROBOT_DIMS)
    onestep = np.empty((obs_index.size, len(observed)))
    predictions = np.empty((boundaries.size, phases.size, len(robot)))
    current, f = model, 0
    for j, sample in enumerate(obs_index):
        phase = phases[sample:sample + 1]
        onestep[j] = current.mean_trajectory(phase)[0, observed]
        current = current.condition(phase, state[sample:sample + 1, observed], noise)
        while f < boundaries.size and boundaries[f] == j + 1:
            predictions[f] = current.mean_trajectory(phases)[:, robot]
            f += 1
    return PrefixRun(onestep, predictions)


def adapt_alpha(upper: np.ndarray, lower: np.ndarray, values: np.ndarray, variance: np.ndarray,
                gammas: np.ndarray, alpha0: float, boundaries: np.ndarray) -> np.ndarray:
    """The interval iProMP's alpha law replayed for many (upper, lower) pairs and gains at once.

    upper, lower: (P, K, n_obs) one-step predictions of the observations; values (K, n_obs);
    variance (n_obs,) the training variance of each observed dimension; gammas (G,).
    Before observation j: alpha <- clip(alpha + gamma (y_j - crisp_j)(u_j - l_j) / var, 0, 1).
    Returns the robot's (shared, mean over observed dims) alpha after each boundary, (P, G, F).
    """
    alpha = np.full((upper.shape[0], gammas.size, values.shape[1]), float(alpha0))
    gain = gammas[None, :, None] / variance[None, None, :]
    out = np.empty((upper.shape[0], gammas.size, boundaries.size))
    f = 0
    for j in range(values.shape[0]):
        u, low = upper[:, None, j, :], lower[:, None, j, :]
        crisp = alpha * u + (1.0 - alpha) * low
        alpha = np.clip(alpha + gain * (values[j] - crisp) * (u - low), 0.0, 1.0)
        while f < boundaries.size and boundaries[f] == j + 1:
            out[:, :, f] = alpha.mean(axis=2)
            f += 1
    return out


def blended_rmse(alpha: np.ndarray, upper_sq: np.ndarray, lower_sq: np.ndarray, cross: np.ndarray) -> np.ndarray:
    """RMSE of a * U + (1 - a) * L from the mean squared errors of U, L and their mean error product.

    alpha (P, G, F); upper_sq, lower_sq, cross (P, F): mean_j ||U - Y||^2, ||L - Y||^2, <U - Y, L - Y>.
    """
    a = alpha
    msq = a**2 * upper_sq[:, None] + 2 * a * (1 - a) * cross[:, None] + (1 - a) ** 2 * lower_sq[:, None]
    return np.sqrt(np.maximum(msq, 0.0))


def select_parameters(demos: list[StudyDemo], fractions: np.ndarray, stride: int, n_basis: int,
                      folds: int = 5, grid: SelectionGrid = SelectionGrid(), alpha0: float = 0.5,
                      progress: bool = True) -> SelectedParams:
    """Cross-validate every grid configuration on ``demos`` (training data only) and pick the best."""
    if not 2 <= folds <= len(demos):
        raise ValueError(f"folds must be in [2, number of demos = {len(demos)}], got {folds}")
    singles = list(itertools.product(grid.widths, grid.ridges))
    pairs = [(a, b) for a, b in itertools.permutations(range(len(singles)), 2)
             if singles[a][0] > singles[b][0]]
    pair_upper = np.array([a for a, _ in pairs])
    pair_lower = np.array([b for _, b in pairs])
    gammas = np.array(grid.gammas, dtype=float)
    shape_single = (len(grid.cov_regs), len(grid.noises), len(singles))
    single_score = np.zeros(shape_single + (fractions.size,))
    pair_score = np.zeros((len(grid.cov_regs), len(grid.noises), len(pairs), gammas.size, fractions.size))
    steps = folds * len(grid.cov_regs) * len(grid.noises)
    bar = tqdm(total=steps, desc="select (CV)", unit="fold-config", file=sys.stderr, disable=not progress)
    for fold in range(folds):
        train = [d for i, d in enumerate(demos) if i % folds != fold]
        held_out = [d for i, d in enumerate(demos) if i % folds == fold]
        scaler = FeatureScaler.fit(train)
        train_states = [scaler.state(d) for d in train]
        for c, cov_reg in enumerate(grid.cov_regs):
            models = [IProMPParams(n_basis, w, r, cov_reg, 0.0).model().fit(
                train_states, list(OBSERVED_DIMS), dim_names=list(STATE_NAMES)) for w, r in singles]
            variance = models[0].dim_variance[list(OBSERVED_DIMS)]
            for n, noise in enumerate(grid.noises):
                for demo in held_out:
                    state, phases = scaler.state(demo), demo.phases
                    obs_index = observed_indices(demo, 1.0, stride)
                    boundaries = np.array([observed_indices(demo, f, stride).size for f in fractions])
                    runs = [prefix_run(m, state, phases, obs_index, boundaries, noise) for m in models]
                    robot = np.stack([r.robot for r in runs])[..., list(IN_PLANE_AXES)]
                    errors = robot - demo.robot_mm[None, None][..., list(IN_PLANE_AXES)]  # (S, F, M, 2)
                    sq = np.mean(np.sum(errors**2, axis=3), axis=2)  # (S, F)
                    single_score[c, n] += np.sqrt(sq)
                    cross = np.mean(np.sum(errors[pair_upper] * errors[pair_lower], axis=3), axis=2)  # (P, F)
                    onestep = np.stack([r.onestep for r in runs])
                    alpha = adapt_alpha(onestep[pair_upper], onestep[pair_lower], state[obs_index][:, list(OBSERVED_DIMS)],
                                        variance, gammas, alpha0, boundaries)
                    pair_score[c, n] += blended_rmse(alpha, sq[pair_upper], sq[pair_lower], cross)
                bar.update(1)
    bar.close()
    single_score /= len(demos)
    pair_score /= len(demos)
    single_mean = single_score.mean(axis=-1)
    pair_mean = pair_score.mean(axis=-1)
    c, n, s = np.unravel_index(np.argmin(single_mean), single_mean.shape)
    w, r = singles[s]
    ipromp = IProMPParams(n_basis, w, r, grid.cov_regs[c], grid.noises[n])
    ci, ni, p, g = np.unravel_index(np.argmin(pair_mean), pair_mean.shape)
    (wu, ru), (wl, rl) = singles[pair_upper[p]], singles[pair_lower[p]]
    interval = IntervalParams(n_basis, wu, wl, ru, rl, grid.cov_regs[ci], float(gammas[g]), grid.noises[ni], alpha0)
    ranking = np.argsort(pair_mean, axis=None)[:10]
    top_interval = []
    for flat in ranking:
        ci2, ni2, p2, g2 = np.unravel_index(flat, pair_mean.shape)
        (a_w, a_r), (b_w, b_r) = singles[pair_upper[p2]], singles[pair_lower[p2]]
        top_interval.append({"upper_width": a_w, "upper_ridge": a_r, "lower_width": b_w, "lower_ridge": b_r,
                             "cov_reg": grid.cov_regs[ci2], "noise": grid.noises[ni2], "gamma": float(gammas[g2]),
                             "cv_rmse_mm": round(float(pair_mean[ci2, ni2, p2, g2]), 4)})
    top_single = []
    for flat in np.argsort(single_mean, axis=None)[:10]:
        c2, n2, s2 = np.unravel_index(flat, single_mean.shape)
        top_single.append({"width": singles[s2][0], "ridge": singles[s2][1], "cov_reg": grid.cov_regs[c2],
                           "noise": grid.noises[n2], "cv_rmse_mm": round(float(single_mean[c2, n2, s2]), 4)})
    selection = {
        "method": f"{folds}-fold cross-validation over {len(demos)} training demonstrations (fold = index mod {folds})",
        "score": "in-plane robot translation RMSE (lateral + beam, mm, true phases), mean over held-out demos "
                 "and observed fractions",
        "fractions": [round(float(f), 4) for f in fractions],
        "observation_stride": stride,
        "grid": {"widths_in_centre_spacings": list(grid.widths), "ridges": list(grid.ridges),
                 "cov_regs": list(grid.cov_regs), "noises": list(grid.noises), "gammas": list(grid.gammas)},
        "configurations_scored": {"ipromp": int(single_mean.size), "interval": int(pair_mean.size)},
        "ipromp_cv_rmse_mm": round(float(single_mean[c, n, s]), 4),
        "interval_cv_rmse_mm": round(float(pair_mean[ci, ni, p, g]), 4),
        "ipromp_cv_rmse_by_fraction_mm": [round(float(v), 4) for v in single_score[c, n, s]],
        "interval_cv_rmse_by_fraction_mm": [round(float(v), 4) for v in pair_score[ci, ni, p, g]],
        "top_ipromp": top_single,
        "top_interval": top_interval,
    }
    return SelectedParams(ipromp, interval, selection)
