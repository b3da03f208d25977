"""Cross-validated choice of a model's hyper-parameters and observation noise, for any data set.

``select_parameters(model_class, demos, observed_dims)`` scores every candidate of a grid by
k-fold cross-validation over the demonstrations and returns the best (docs/method.md, "Parameter
selection"). The rule, for one candidate:

- folds: demonstration i is held out in fold i mod k (k = ``folds``, at most the number of demos:
  leave-one-out); the model is fitted on the other demonstrations only;
- for each held-out demonstration and each observed fraction f: condition on the observed dims
  of its samples at phase <= f (every ``stride``-th sample from the first, at least the first),
  in order, then predict the scored dims (default: the unobserved agent) at all its samples;
  RMSE = sqrt(mean over samples of the sum over scored dims of the squared error), in the data's
  units;
- fold score = mean over its held-out demonstrations and the fractions; score = mean over folds.

The lowest score wins; ties go to the first candidate in grid order. Nothing is random, so every
run gives the same result. The observation noise is the caller's, or chosen from a grid of
variances relative to each observed dim's variance over the training demonstrations.

Speed: a candidate is scored from its single iProMPs. Conditioning one observation after another
comes from one factorisation per held-out demo (``gaussian.prefix_posteriors``), and an
IntervalIProMP's upper and lower models condition exactly like two independent iProMPs: its alpha
law is replayed on their one-step predictions (``replay_alpha``) and the blend's error is exact in
closed form (``blended_rmse``), so every (upper, lower, gamma) is scored without being run.
"""
from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from . import gaussian
from .basis import default_width
from .blas_threads import one_blas_thread
from .defaults import INTERVAL_DEFAULTS
from .interaction_promp import IProMP
from .interval_promp import IntervalIProMP
from .validation import demonstrations, noise_covariance, observed_dims_tuple

DEFAULT_FRACTIONS = tuple(round(0.05 * i, 2) for i in range(1, 21))  # 5 %, 10 %, ..., 100 %
MAX_OBSERVATIONS = 60  # default stride: at most this many observations of a held-out demo
N_BASIS_CANDIDATES = (10, 15, 20, 30)
SAMPLES_PER_BASIS = 4  # a candidate N needs demonstrations of at least this many samples per basis function
DEFAULT_WIDTHS = (0.5, 1.0, 2.0, 4.0)  # basis-centre spacings 1 / (N - 1)
DEFAULT_RIDGES = (1e-6, 1e-2)
DEFAULT_COV_REGS = (1e-4, 1e-2, 1e-1)
DEFAULT_NOISES = (1e-4, 1e-3, 1e-2, 1e-1)  # relative to each observed dim's variance
DEFAULT_GAMMAS = (1.0, 10.0, 100.0, 1000.0)
GRID_KEYS = ("n_basis", "width", "ridge", "cov_reg", "noise", "gamma")


@dataclass(frozen=True)
class Selection:
    """The chosen parameters and what was tried.

    Args:
        model_class: the class the parameters are for.
        params: keyword arguments of ``model_class`` (widths in phase units).
        noise: observation-noise variance per observed dim (n_observed,) in the data's units^2,
            in the order of observed_dims: chosen, or the caller's (its diagonal, or the full
            (n_observed, n_observed) covariance if it has off-diagonal terms).
        relative_noise: the chosen noise relative to each observed dim's variance over all the
            demonstrations (None if the caller gave the noise).
        score: the chosen candidate's cross-validated score (module docstring), data units.
        table: one row per candidate, in grid order: "params" (as ``params``), "relative_noise",
            "score" and "fold_scores" (one per fold).
        folds: the number of folds used.
        scoring: the scoring rule in words.
    """

    model_class: type
    params: dict[str, Any]
    noise: np.ndarray
    relative_noise: float | None
    score: float
    table: tuple[dict[str, Any], ...]
    folds: int
    scoring: str

    def model(self) -> IProMP | IntervalIProMP:
        """An unfitted model with the chosen parameters."""
        return self.model_class(**self.params)


def default_grid(model_class: type, lengths: Sequence[int]) -> dict[str, tuple[float, ...]]:
    """The default candidates for ``model_class`` and demonstrations of these lengths.

    Args:
        model_class: IProMP or IntervalIProMP (or a subclass).
        lengths: sample counts of the demonstrations.

    Returns:
        {"n_basis": the N_BASIS_CANDIDATES with at least SAMPLES_PER_BASIS samples per basis
        function in the shortest demo (else the largest N that has), "width" (centre spacings),
        "ridge", "cov_reg", "noise" (relative), and for IntervalIProMP "gamma"}.
    """
    shortest = min(lengths)
    n_basis = tuple(n for n in N_BASIS_CANDIDATES if n * SAMPLES_PER_BASIS <= shortest)
    grid: dict[str, tuple[float, ...]] = {
        "n_basis": n_basis or (max(2, shortest // SAMPLES_PER_BASIS),),
        "width": DEFAULT_WIDTHS,
        "ridge": DEFAULT_RIDGES,
        "cov_reg": DEFAULT_COV_REGS,
        "noise": DEFAULT_NOISES,
    }
    if _is_interval(model_class):
        grid["gamma"] = DEFAULT_GAMMAS
    return grid


@dataclass(frozen=True)
class _Plan:
    """How one demonstration is observed: sample indices, prefix lengths per fraction, phases."""

    observed: np.ndarray  # (K,) sample indices, ascending
    counts: np.ndarray  # (F,) observations in each fraction's prefix
    phases: np.ndarray  # (T,) phase of every sample


@one_blas_thread
def select_parameters(
    model_class: type,
    demos: Any,
    observed_dims: Any,
    *,
    folds: int = 5,
    grid: Mapping[str, Sequence[float]] | None = None,
    noise: Any = None,
    progress: bool = False,
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
    stride: int | None = None,
    scored_dims: Sequence[int] | None = None,
) -> Selection:
    """Choose the parameters of ``model_class`` by k-fold cross-validation (module docstring).

    Args:
        model_class: IProMP or IntervalIProMP (or a subclass of either).
        demos: >= 3 demonstrations (T_i, D), as for ``fit``.
        observed_dims: the observed agent's dimensions, as for ``fit``.
        folds: number of folds (>= 2); more than the demos means leave-one-out.
        grid: candidate values by name; a name left out takes its default (``default_grid``):
            "n_basis" (ints >= 2), "width" (basis standard deviation in centre spacings
            1 / (N - 1); IntervalIProMP: the upper and lower models are every pair of (width,
            ridge) with the upper strictly wider), "ridge", "cov_reg", "noise" (variance relative
            to each observed dim's variance; ignored when ``noise`` is given) and, for
            IntervalIProMP, "gamma". The interval model's alpha0 is INTERVAL_DEFAULTS.alpha0 and its
            unobserved dims take the observed dims' mean alpha (the class defaults).
        noise: the observation-noise variance to condition with (units^2: scalar, (n_observed,) or
            (n_observed, n_observed)); None chooses it from the grid's relative values.
        progress: print a progress bar on stderr.
        fractions: observed fractions in (0, 1] scored (default 5 %, 10 %, ..., 100 %).
        stride: observe every stride-th sample of a held-out demo; default per demo
            ceil(T / MAX_OBSERVATIONS).
        scored_dims: the unobserved dims whose RMSE is scored (default: all of them).

    Returns:
        The Selection (its ``params`` go to ``model_class(**params)``, its ``noise`` to
        ``condition``).

    Raises:
        ValueError: fewer than 3 demonstrations, bad folds, grid, fractions, stride, scored dims or
            noise (and every check of ``fit``).
    """
    interval = _is_interval(model_class)
    arrays = demonstrations(demos)
    if len(arrays) < 3:
        raise ValueError(f"parameter selection needs at least 3 demonstrations, got {len(arrays)}")
    n_dims = arrays[0].shape[1]
    observed = observed_dims_tuple(observed_dims, n_dims)
    unobserved = tuple(d for d in range(n_dims) if d not in observed)
    scored = _scored_dims(scored_dims, unobserved)
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
        raise ValueError(f"folds must be an integer >= 2, got {folds!r}")
    n_folds = min(int(folds), len(arrays))
    candidates = _checked_grid(grid, model_class, [len(a) for a in arrays], interval)
    fraction_array = _checked_fractions(fractions)
    plans = [_plan(len(a), fraction_array, stride) for a in arrays]
    fixed_noise = None if noise is None else noise_covariance(noise, len(observed))
    noise_rows = [None] if fixed_noise is not None else list(candidates["noise"])
    gammas = np.asarray(candidates.get("gamma", ()), dtype=float)

    singles = list(itertools.product(candidates["width"], candidates["ridge"]))
    pairs = [(u, lo) for u, lo in itertools.permutations(range(len(singles)), 2) if singles[u][0] > singles[lo][0]]
    if interval and not pairs:
        raise ValueError("IntervalIProMP needs at least two different widths in the grid (upper wider than lower)")
    n_per_fold = len(pairs) * gammas.size if interval else len(singles)
    shape = (len(candidates["n_basis"]), len(candidates["cov_reg"]), len(noise_rows), n_per_fold, n_folds)
    fold_scores = np.zeros(shape)
    bar = tqdm(total=n_folds * shape[0] * shape[1], desc=f"select {model_class.__name__}", unit="fit set",
               file=sys.stderr, disable=not progress)
    for fold in range(n_folds):
        train = [a for i, a in enumerate(arrays) if i % n_folds != fold]
        held_out = [i for i in range(len(arrays)) if i % n_folds == fold]
        for b, n_basis in enumerate(candidates["n_basis"]):
            for c, cov_reg in enumerate(candidates["cov_reg"]):
                models = [
                    _component_class(model_class)(
                        n_basis=n_basis, width=w * default_width(n_basis), ridge=r, cov_reg=cov_reg
                    ).fit(train, list(observed))
                    for w, r in singles
                ]
                variance = models[0].dim_variance[list(observed)]  # over the fold's training samples
                for n, relative in enumerate(noise_rows):
                    noise_cov = fixed_noise if relative is None else np.diag(relative * variance)
                    total = np.zeros(n_per_fold)
                    for i in held_out:
                        total += _held_out_scores(models, arrays[i], plans[i], noise_cov, scored, pairs, gammas,
                                                  variance if interval else None)
                    fold_scores[b, c, n, :, fold] = total / (len(held_out) * fraction_array.size)
                bar.update(1)
    bar.close()
    return _selection(model_class, interval, candidates, singles, pairs, gammas, noise_rows, fold_scores,
                      fixed_noise, arrays, observed, n_folds, fraction_array, stride, scored)


def _held_out_scores(
    models: list[IProMP],
    demo: np.ndarray,
    plan: _Plan,
    noise_cov: np.ndarray,
    scored: tuple[int, ...],
    pairs: list[tuple[int, int]],
    gammas: np.ndarray,
    variance: np.ndarray | None,
) -> np.ndarray:
    """Sum over fractions of the RMSE of every candidate on one held-out demo: (singles,) for
    IProMP (``variance`` None), (pairs * gammas,) for IntervalIProMP (``variance``: the observed
    dims' training variance, the alpha law's normaliser)."""
    observed = list(models[0].observed_dims)
    values = demo[plan.observed][:, observed]
    truth = demo[:, list(scored)]
    errors, onesteps = [], []
    for model in models:
        psi_obs = model.basis(plan.phases[plan.observed])
        total = noise_cov + np.diag(model.obs_noise_var[observed])
        run = gaussian.prefix_posteriors(model.weight_mean, model.weight_cov, psi_obs,
                                         gaussian.dims_index(np.asarray(observed)), values, total, plan.counts)
        weights = run.means.reshape(plan.counts.size, model.n_dims, model.n_basis)[:, list(scored)]  # (F, s, N)
        predicted = np.einsum("tn,fsn->fts", model.basis(plan.phases), weights)
        errors.append(predicted - truth)  # (F, T, s)
        onesteps.append(run.onestep)
    errors_array = np.stack(errors)  # (S, F, T, s)
    squared = np.mean(np.sum(errors_array**2, axis=3), axis=2)  # (S, F)
    if variance is None:
        return np.sqrt(squared).sum(axis=1)
    upper = np.array([u for u, _ in pairs])
    lower = np.array([lo for _, lo in pairs])
    cross = np.mean(np.sum(errors_array[upper] * errors_array[lower], axis=3), axis=2)  # (P, F)
    stacked = np.stack(onesteps)
    alpha = replay_alpha(stacked[upper], stacked[lower], values, variance, gammas, INTERVAL_DEFAULTS.alpha0,
                         plan.counts)
    return blended_rmse(alpha, squared[upper], squared[lower], cross).sum(axis=2).reshape(-1)


def replay_alpha(
    upper: np.ndarray,
    lower: np.ndarray,
    values: np.ndarray,
    variance: np.ndarray,
    gammas: np.ndarray,
    alpha0: float,
    counts: np.ndarray,
) -> np.ndarray:
    """IntervalIProMP's alpha law replayed for many (upper, lower) pairs and gains at once.

    Before observation j: alpha <- clip(alpha + gamma (y_j - crisp_j)(u_j - l_j) / var, 0, 1) per
    observed dim, crisp_j = alpha u_j + (1 - alpha) l_j (the law of interval_promp).

    Args:
        upper, lower: (P, K, n_observed) one-step predictions of the observations.
        values: (K, n_observed) the observations.
        variance: (n_observed,) each observed dim's variance over the training demos.
        gammas: (G,) gains.
        alpha0: initial alpha.
        counts: (F,) prefix lengths, non-decreasing.

    Returns:
        (P, G, F) the unobserved dims' alpha (mean of the observed dims') after each prefix.
    """
    alpha = np.full((upper.shape[0], gammas.size, values.shape[1]), float(alpha0))
    gain = gammas[None, :, None] / variance[None, None, :]
    out = np.empty((upper.shape[0], gammas.size, counts.size))
    f = 0
    while f < counts.size and counts[f] == 0:
        out[:, :, f] = alpha.mean(axis=2)
        f += 1
    for j in range(values.shape[0]):
        u, low = upper[:, None, j, :], lower[:, None, j, :]
        crisp = alpha * u + (1.0 - alpha) * low
        alpha = np.clip(alpha + gain * (values[j] - crisp) * (u - low), 0.0, 1.0)
        while f < counts.size and counts[f] == j + 1:
            out[:, :, f] = alpha.mean(axis=2)
            f += 1
    return out


def blended_rmse(alpha: np.ndarray, upper_sq: np.ndarray, lower_sq: np.ndarray, cross: np.ndarray) -> np.ndarray:
    """RMSE of a U + (1 - a) L from the mean squared errors of U and L and their mean error product.

    Args:
        alpha: (P, G, F) the blend a.
        upper_sq, lower_sq: (P, F) mean over samples of ||U - Y||^2, ||L - Y||^2.
        cross: (P, F) mean over samples of <U - Y, L - Y>.

    Returns:
        (P, G, F) the blend's RMSE.
    """
    a = alpha
    msq = a**2 * upper_sq[:, None] + 2 * a * (1 - a) * cross[:, None] + (1 - a) ** 2 * lower_sq[:, None]
    return np.sqrt(np.maximum(msq, 0.0))


def _is_interval(model_class: type) -> bool:
    if isinstance(model_class, type) and issubclass(model_class, IntervalIProMP):
        return True
    if isinstance(model_class, type) and issubclass(model_class, IProMP):
        return False
    raise ValueError(f"model_class must be IProMP or IntervalIProMP (or a subclass), got {model_class!r}")


def _component_class(model_class: type) -> type:
    """The single-basis class the candidates are run with: the IProMP subclass itself, or IProMP
    (an IntervalIProMP's two models)."""
    return model_class if issubclass(model_class, IProMP) else IProMP


def _scored_dims(scored_dims: Sequence[int] | None, unobserved: tuple[int, ...]) -> tuple[int, ...]:
    if scored_dims is None:
        return unobserved
    dims = tuple(int(d) for d in scored_dims)
    if not dims or len(set(dims)) != len(dims) or not set(dims) <= set(unobserved):
        raise ValueError(f"scored_dims must be distinct unobserved dims {unobserved}, got {list(scored_dims)}")
    return dims


def _checked_grid(
    grid: Mapping[str, Sequence[float]] | None, model_class: type, lengths: list[int], interval: bool
) -> dict[str, tuple]:
    candidates = default_grid(model_class, lengths)
    for key, values in (grid or {}).items():
        if key not in candidates:
            raise ValueError(f"unknown grid entry {key!r} for {model_class.__name__}: use {sorted(candidates)}")
        values = tuple(values)
        if not values:
            raise ValueError(f"grid entry {key!r} is empty")
        for value in values:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value):
                raise ValueError(f"grid entry {key!r} must hold finite numbers, got {value!r}")
        if key == "n_basis" and any(int(v) != v or v < 2 for v in values):
            raise ValueError(f"grid n_basis must be integers >= 2, got {values}")
        if key in ("width", "gamma") and any(v <= 0 for v in values):
            raise ValueError(f"grid {key} values must be > 0, got {values}")
        if any(v < 0 for v in values):
            raise ValueError(f"grid {key} values must be >= 0, got {values}")
        candidates[key] = tuple(int(v) for v in values) if key == "n_basis" else tuple(float(v) for v in values)
    return candidates


def _checked_fractions(fractions: Sequence[float]) -> np.ndarray:
    array = np.asarray(fractions, dtype=float)
    if array.ndim != 1 or array.size == 0 or np.any(~np.isfinite(array)) or np.any(array <= 0) \
            or np.any(array > 1) or np.any(np.diff(array) <= 0):
        raise ValueError(f"fractions must be increasing numbers in (0, 1], got {fractions!r}")
    return array


def _plan(length: int, fractions: np.ndarray, stride: int | None) -> _Plan:
    if stride is None:
        step = max(1, math.ceil(length / MAX_OBSERVATIONS))
    elif isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride!r}")
    else:
        step = int(stride)
    phases = np.linspace(0.0, 1.0, length)
    observed = np.arange(0, length, step)
    seen = np.searchsorted(phases, fractions + 1e-9, side="right")  # samples at phase <= f
    counts = np.maximum(np.searchsorted(observed, seen, side="left"), 1)
    return _Plan(observed=observed[: counts[-1]], counts=counts, phases=phases)


def _selection(
    model_class: type,
    interval: bool,
    candidates: dict[str, tuple],
    singles: list[tuple[float, float]],
    pairs: list[tuple[int, int]],
    gammas: np.ndarray,
    noise_rows: list[float | None],
    fold_scores: np.ndarray,
    fixed_noise: np.ndarray | None,
    arrays: list[np.ndarray],
    observed: tuple[int, ...],
    n_folds: int,
    fractions: np.ndarray,
    stride: int | None,
    scored: tuple[int, ...],
) -> Selection:
    """The Selection from the per-fold scores (n_basis, cov_reg, noise, candidate, fold)."""
    table = []
    for b, c, n, k in itertools.product(*(range(size) for size in fold_scores.shape[:4])):
        n_basis, cov_reg = candidates["n_basis"][b], candidates["cov_reg"][c]
        spacing = default_width(n_basis)
        if interval:
            pair, g = divmod(k, gammas.size)
            (upper_width, upper_ridge), (lower_width, lower_ridge) = singles[pairs[pair][0]], singles[pairs[pair][1]]
            params = {"n_basis": n_basis, "upper_width": upper_width * spacing, "lower_width": lower_width * spacing,
                      "upper_ridge": upper_ridge, "lower_ridge": lower_ridge, "cov_reg": cov_reg,
                      "gamma": float(gammas[g]), "alpha0": INTERVAL_DEFAULTS.alpha0}
        else:
            width, ridge = singles[k]
            params = {"n_basis": n_basis, "width": width * spacing, "ridge": ridge, "cov_reg": cov_reg}
        scores = fold_scores[b, c, n, k]
        table.append({"params": params, "relative_noise": noise_rows[n], "score": float(scores.mean()),
                      "fold_scores": tuple(float(s) for s in scores)})
    best = min(range(len(table)), key=lambda row: table[row]["score"])  # first of equals: grid order
    chosen = table[best]
    if fixed_noise is None:
        variance = np.var(np.concatenate(arrays)[:, list(observed)], axis=0)
        noise = chosen["relative_noise"] * variance
    else:
        noise = np.diag(fixed_noise).copy() if np.count_nonzero(fixed_noise - np.diag(np.diag(fixed_noise))) == 0 \
            else fixed_noise.copy()
    stride_text = f"every {stride}-th sample" if stride else f"every ceil(T / {MAX_OBSERVATIONS})-th sample"
    scoring = (
        f"{n_folds}-fold cross-validation over {len(arrays)} demonstrations (fold = index mod {n_folds}): "
        f"RMSE of dims {list(scored)} over all samples of each held-out demo, after conditioning on dims "
        f"{list(observed)} at phases <= f ({stride_text}), mean over held-out demos and f in "
        f"{[round(float(f), 4) for f in fractions]}, then over folds"
    )
    return Selection(model_class=model_class, params=dict(chosen["params"]), noise=noise,
                     relative_noise=chosen["relative_noise"], score=chosen["score"], table=tuple(table),
                     folds=n_folds, scoring=scoring)
