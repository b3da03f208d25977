"""``usscan study --regimes``: where the interval iProMP beats the iProMP (issue 14), ROS-free.

Five regimes on the study's placements (seed s: training scenarios 1000 + s / expert 2000 + s,
test 3000 + s / 4000 + s, as `pipeline`), every comparison paired on the same test placements:

- ``headline``: the study's set-up (50 demonstrations, perfect segmentation, parameters of
  results/study/selected_params.json) with the extra methods: Bayesian model averaging of the
  interval model's two models (`bma`) and a single model whose basis holds both widths
  (`dual_width`, its ridge / cov_reg / noise cross-validated once on seed 0's training set);
  true and estimated phase;
- ``misspecification``: the iProMP's basis (N, width) fixed on a grid, the interval model
  bracketing it (`misspecification`), true phase;
- ``few_demos``: 5, 10, 25, 50 training demonstrations (the first n of the seed's 50), all models
  re-selected by cross-validation on each training set (`reselect`); true and estimated phase;
- ``image_features``: features from rendered images through the committed U-Net plus the
  confidence moment (`image_features`), rendered at the 10 Hz observation rate for training and
  test, on ``--image-seeds`` seeds (default all 5), models re-selected on the rendered training set; true
  and estimated phase; the same without the confidence moment (its own selection);
- ``phase``: every regime above that has both phases, side by side (no extra run).

The estimated phase is scored at 5, 15, ..., 55 % (every other fraction of 5-55 %: a duration
estimate per model and fraction is the costly part) and, outside the headline, for the iProMP and
the interval model only. Work runs in ``--workers`` processes (default 2; 1 runs in this process).
Writes regimes.json, regimes.md and misspecification.png to ``--out``.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from .data import fractions_from_percent, make_demos  # noqa: E402
from .misspecification import misspecification_scores  # noqa: E402
from .paired import LOW_FRACTION_MAX  # noqa: E402
from .params import IntervalParams, IProMPParams  # noqa: E402
from .regime_data import DualParams, RawTest, RegimeSet, fit_models, from_study_demos  # noqa: E402
from .regime_eval import METRICS, PHASES, evaluate  # noqa: E402
from .selection import SelectionGrid  # noqa: E402

PARTS = ("headline", "misspecification", "few_demos", "image_features")
TRAIN_SCENARIO_SEED, TRAIN_EXPERT_SEED = 1000, 2000  # as pipeline
TEST_SCENARIO_SEED, TEST_EXPERT_SEED = 3000, 4000
FEW_SIZES = (5, 10, 25, 50)
MIS_N_BASIS = (5, 10, 15, 25, 40)
MIS_WIDTHS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
ESTIMATED_CORE = ("ipromp", "interval")
RENDER_CHUNK = 5  # demonstrations per render task


@dataclass(frozen=True)
class RegimeConfig:
    """Everything a task needs (picklable)."""

    seeds: tuple[int, ...]
    train: int
    test: int
    fractions: tuple[float, ...]
    estimated_fractions: tuple[float, ...]
    stride: int
    n_basis: int
    folds: int
    grid: SelectionGrid
    ipromp: IProMPParams
    interval: IntervalParams
    few_sizes: tuple[int, ...] = FEW_SIZES
    mis_n_basis: tuple[int, ...] = MIS_N_BASIS
    mis_widths: tuple[float, ...] = MIS_WIDTHS
    image_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    image_train: int = 50
    image_test: int = 20
    dual: DualParams | None = None
    parts: tuple[str, ...] = PARTS

    @property
    def fraction_array(self) -> np.ndarray:
        """The true-phase fractions."""
        return np.asarray(self.fractions)

    @property
    def estimated_array(self) -> np.ndarray:
        """The estimated-phase fractions."""
        return np.asarray(self.estimated_fractions)


def estimated_fractions(fractions: np.ndarray) -> np.ndarray:
    """The fractions <= 55 %, every other one from the first when there are 8 or more."""
    low = fractions[fractions <= LOW_FRACTION_MAX + 1e-9]
    return low[::2] if low.size >= 8 else low


def geometric_set(seed: int, n_train: int, n_test: int, stride: int) -> RegimeSet:
    """The geometric study's data of one seed."""
    train = make_demos(n_train, TRAIN_SCENARIO_SEED + seed, TRAIN_EXPERT_SEED + seed, "train")
    test = make_demos(n_test, TEST_SCENARIO_SEED + seed, TEST_EXPERT_SEED + seed, "test")
    return from_study_demos(train, test, stride)


def _score_all(data: RegimeSet, models_and_scaler, config: RegimeConfig,
               estimated_methods: tuple[str, ...] | None) -> dict[str, Any]:
    """{phase: {method: {metric: (P, F)}}, "alpha"/"bma_upper"/"duration_error_s": {phase: ...}}."""
    models, scaler = models_and_scaler
    out: dict[str, Any] = {"scores": {}, "alpha": {}, "bma_upper": {}, "duration_error_s": {}}
    for phase, fractions in (("true_phase", config.fraction_array), ("estimated_phase", config.estimated_array)):
        per: dict[str, dict[str, list[np.ndarray]]] = {}
        alphas, weights, errors = [], [], {}
        for raw in data.test:
            demo = scaler.test(raw)
            scores = evaluate(models, demo, fractions, phase, estimated_methods)
            for method, metrics in scores.values.items():
                for metric in METRICS:
                    per.setdefault(method, {}).setdefault(metric, []).append(metrics[metric])
            alphas.append(scores.alpha)
            if scores.bma_upper is not None:
                weights.append(scores.bma_upper)
            for method, duration in scores.duration_s.items():
                errors.setdefault(method, []).append(duration - demo.duration_s)
        out["scores"][phase] = {m: {k: np.array(v) for k, v in metrics.items()} for m, metrics in per.items()}
        out["alpha"][phase] = np.array(alphas)
        out["bma_upper"][phase] = np.array(weights) if weights else None
        out["duration_error_s"][phase] = {m: np.array(v) for m, v in errors.items()}
    return out


# ---------------------------------------------------------------------- tasks (run in workers)
def task_headline(config: RegimeConfig, seed: int) -> dict[str, Any]:
    """The study's set-up on one seed, every method, both phases."""
    data = geometric_set(seed, config.train, config.test, config.stride)
    return _score_all(data, fit_models(data, config.ipromp, config.interval, config.dual), config, None)


def task_misspecification(config: RegimeConfig, seed: int) -> dict[str, Any]:
    """The misspecification grid on one seed: {(N, w): {method: (P, F)}}."""
    data = geometric_set(seed, config.train, config.test, config.stride)
    return misspecification_scores(data, config.mis_n_basis, config.mis_widths, config.ipromp,
                                   config.interval.gamma, config.interval.alpha0, config.fraction_array)


def _reselected(data: RegimeSet, config: RegimeConfig, stride: int) -> tuple[Any, dict[str, Any]]:
    from .reselect import select_all

    ipromp, interval, dual, cv = select_all(data.train, data.n_obs, config.fraction_array, stride, config.n_basis,
                                            config.folds, config.grid)
    chosen = {"ipromp": asdict(ipromp), "interval": asdict(interval), "dual": asdict(dual), "cv_rmse_mm": cv}
    return fit_models(data, ipromp, interval, dual), chosen


def task_few_demos(config: RegimeConfig, seed: int, n_train: int) -> dict[str, Any]:
    """n training demonstrations of one seed, models re-selected on them; both phases."""
    data = geometric_set(seed, max(config.few_sizes), config.test, config.stride).subset(n_train)
    fitted, chosen = _reselected(data, config, config.stride)
    out = _score_all(data, fitted, config, ESTIMATED_CORE)
    out["selected"] = chosen
    return out


def task_render(role: str, count: int, seed: int, indices: tuple[int, ...], stride: int) -> list[Any]:
    """Render demonstrations ``indices`` of the seed's training or test set (`image_features`)."""
    from .image_features import render_task

    if role == "train":
        return render_task((count, TRAIN_SCENARIO_SEED + seed, TRAIN_EXPERT_SEED + seed, "train", indices, stride))
    return render_task((count, TEST_SCENARIO_SEED + seed, TEST_EXPERT_SEED + seed, "test", indices, stride))


def image_set(config: RegimeConfig, seed: int, train_frames: list[Any], test_frames: list[Any]) -> RegimeSet:
    """The rendered data of one seed: 10 Hz training arrays (features, robot mm) and test demos."""
    from .image_features import FEATURE_NAMES

    train_demos = make_demos(config.image_train, TRAIN_SCENARIO_SEED + seed, TRAIN_EXPERT_SEED + seed, "train")
    test_demos = make_demos(config.image_test, TEST_SCENARIO_SEED + seed, TEST_EXPERT_SEED + seed, "test")
    arrays = [np.column_stack([r.features, d.robot_mm[r.index]]) for r, d in zip(train_frames, train_demos)]
    durations = np.array([d.times_s[r.index[-1]] for r, d in zip(train_frames, train_demos)])
    tests = [RawTest(d.name, d.times_s, d.robot_mm, r.index, r.features) for r, d in zip(test_frames, test_demos)]
    return RegimeSet(arrays, durations, tests, FEATURE_NAMES)


def perception_quality(frames: list[Any]) -> dict[str, Any]:
    """Dropout share and error of the rendered features against the perfect segmentation."""
    visible = np.concatenate([f.visible for f in frames])
    both = [(f.features[f.visible, :3] - f.true_features[f.visible, :3]) for f in frames]
    error = np.concatenate(both) if both else np.zeros((0, 3))
    moment = np.concatenate([f.features[:, 3] for f in frames])
    return {"frames": int(visible.size), "dropout_share": round(float(1.0 - visible.mean()), 4),
            "error_when_visible": {name: {"mean": round(float(error[:, i].mean()), 3),
                                          "sd": round(float(error[:, i].std()), 3)}
                                   for i, name in enumerate(("area_mm2", "lateral_mm", "depth_mm"))},
            "confidence_moment": {"mean": round(float(moment.mean()), 4), "sd": round(float(moment.std()), 4)}}


def without_moment(data: RegimeSet) -> RegimeSet:
    """The rendered data without the confidence moment (the U-Net's area and centroid only)."""
    keep = [0, 1, 2, 4, 5, 6]
    tests = [RawTest(t.name, t.times_s, t.robot_mm, t.obs_index, t.obs_raw[:, :3]) for t in data.test]
    return RegimeSet([a[:, keep] for a in data.train], data.durations_s, tests, data.feature_names[:3])


def task_image(config: RegimeConfig, seed: int, train_frames: list[Any], test_frames: list[Any]) -> dict[str, Any]:
    """Rendered features of one seed: models re-selected on them; both phases; and without the moment."""
    data = image_set(config, seed, train_frames, test_frames)
    fitted, chosen = _reselected(data, config, 1)
    out = _score_all(data, fitted, config, ESTIMATED_CORE)
    out["selected"] = chosen
    out["perception"] = {"train": perception_quality(train_frames), "test": perception_quality(test_frames)}
    plain = without_moment(data)
    fitted, chosen = _reselected(plain, config, 1)
    out["without_moment"] = _score_all(plain, fitted, config, ESTIMATED_CORE)
    out["without_moment"]["selected"] = chosen
    return out


def run_task(kind: str, args: tuple) -> Any:
    """Worker entry: one task by name."""
    return {"headline": task_headline, "misspecification": task_misspecification, "few_demos": task_few_demos,
            "render": task_render, "image": task_image}[kind](*args)


# ---------------------------------------------------------------------- scheduling
@dataclass
class _Scheduler:
    """Runs tasks inline (workers == 1) or in a process pool, with one progress bar over them."""

    workers: int
    bar: tqdm
    pool: ProcessPoolExecutor | None = None
    pending: dict[Future, tuple[str, tuple]] = field(default_factory=dict)
    done: list[tuple[str, tuple, Any, float]] = field(default_factory=list)

    def submit(self, kind: str, key: tuple, args: tuple) -> None:
        self.bar.total += 1
        self.bar.refresh()
        if self.pool is None:
            started = time.monotonic()
            result = run_task(kind, args)
            self._finish(kind, key, result, time.monotonic() - started)
        else:
            future = self.pool.submit(_timed, kind, args)
            self.pending[future] = (kind, key)

    def _finish(self, kind: str, key: tuple, result: Any, seconds: float) -> None:
        self.done.append((kind, key, result, seconds))
        self.bar.set_postfix_str(f"{kind} {key}")
        self.bar.update(1)

    def collect(self, block: bool = True) -> None:
        if not self.pending:
            return
        finished, _ = wait(list(self.pending), return_when=FIRST_COMPLETED, timeout=None if block else 0)
        for future in finished:
            kind, key = self.pending.pop(future)
            result, seconds = future.result()
            self._finish(kind, key, result, seconds)


def _timed(kind: str, args: tuple) -> tuple[Any, float]:
    started = time.monotonic()
    return run_task(kind, args), time.monotonic() - started


def run_all(config: RegimeConfig, workers: int, progress: bool = True) -> tuple[dict[str, Any], dict[str, float]]:
    """Run every part's tasks; ({part: per-task results}, {part: summed task seconds})."""
    bar = tqdm(total=0, desc="regimes", unit="task", file=sys.stderr, disable=not progress)
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn")) if workers > 1 else None
    sched = _Scheduler(workers, bar, pool)
    results: dict[str, Any] = {p: {} for p in PARTS}
    seconds: dict[str, float] = dict.fromkeys(PARTS, 0.0)
    renders: dict[tuple[str, int], list[Any]] = {}
    expected = {}
    try:
        if "image_features" in config.parts:  # longest first: the renders
            for seed in config.image_seeds:
                for role, count in (("train", config.image_train), ("test", config.image_test)):
                    chunks = [tuple(range(i, min(i + RENDER_CHUNK, count))) for i in range(0, count, RENDER_CHUNK)]
                    expected[(role, seed)] = len(chunks)
                    for chunk in chunks:
                        sched.submit("render", (role, seed, chunk), (role, count, seed, chunk, config.stride))
        if "few_demos" in config.parts:
            for n in sorted(config.few_sizes, reverse=True):
                for seed in config.seeds:
                    sched.submit("few_demos", (seed, n), (config, seed, n))
        if "misspecification" in config.parts:
            for seed in config.seeds:
                sched.submit("misspecification", (seed,), (config, seed))
        if "headline" in config.parts:
            for seed in config.seeds:
                sched.submit("headline", (seed,), (config, seed))
        submitted_images: set[int] = set()
        while True:
            for kind, key, result, spent in sched.done:
                part = {"render": "image_features", "image": "image_features"}.get(kind, kind)
                seconds[part] += spent
                if kind == "render":
                    role, seed, chunk = key
                    renders.setdefault((role, seed), []).append((chunk, result))
                else:
                    results[part][key] = result
            sched.done.clear()
            for seed in config.image_seeds if "image_features" in config.parts else ():
                ready = all(len(renders.get((role, seed), [])) == expected[(role, seed)] for role in ("train", "test"))
                if ready and seed not in submitted_images:
                    submitted_images.add(seed)
                    frames = {role: [f for _, chunk in sorted(renders[(role, seed)]) for f in chunk]
                              for role in ("train", "test")}
                    sched.submit("image", (seed,), (config, seed, frames["train"], frames["test"]))
            if not sched.pending and not sched.done:
                break
            sched.collect()
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        bar.close()
    return results, seconds


# ---------------------------------------------------------------------- command
def quick_config(args: argparse.Namespace) -> dict[str, Any]:
    """The --quick sizes: a small version of every part (a test of the plumbing, not a measurement)."""
    return dict(seeds=(args.seed,), train=12, test=4, fractions=tuple(fractions_from_percent(5, 95, 25)),
                few_sizes=(5, 12), mis_n_basis=(8, 15), mis_widths=(1.0, 4.0), image_seeds=(args.seed,),
                image_train=4, image_test=2,
                grid=SelectionGrid((1.0, 4.0), (1e-6,), (1e-5,), (1e-3,), (10.0,)))


def run(args: argparse.Namespace) -> int:
    """``usscan study --regimes``: run the parts, write regimes.json / regimes.md / misspecification.png."""
    from .pipeline import _check, _root, _selected
    from .regimes_report import build_document, heat_map, markdown, write_json
    from .reselect import select_dual

    started = time.monotonic()
    fractions, _ = _check(args)
    parts = tuple(p.strip() for p in args.regime_parts.split(",") if p.strip())
    if not parts or any(p not in PARTS for p in parts):
        raise ValueError(f"--regime-parts must name some of {PARTS}, got {args.regime_parts!r}")
    if args.workers < 1 or args.image_seeds < 1:
        raise ValueError("--workers and --image-seeds must be >= 1")
    out = args.out or _root() / ("results/tmp/study-regimes-quick" if args.quick else "results/study-regimes")
    params_path = args.params or _root() / "results/study/selected_params.json"
    selected = _selected(args, fractions, params_path)
    sizes: dict[str, Any] = dict(seeds=tuple(range(args.seed, args.seed + args.seeds)), train=args.train,
                                 test=args.test, fractions=tuple(float(f) for f in fractions),
                                 image_seeds=tuple(range(args.seed, args.seed + args.image_seeds)),
                                 image_train=args.train, image_test=args.test,
                                 grid=SelectionGrid(args.widths, args.ridges, args.cov_regs, args.noises, args.gammas))
    if args.quick:
        sizes.update(quick_config(args))
    sizes["few_sizes"] = tuple(n for n in sizes.get("few_sizes", FEW_SIZES) if n <= sizes["train"])
    frac = np.asarray(sizes["fractions"])
    config = RegimeConfig(estimated_fractions=tuple(float(f) for f in estimated_fractions(frac)), stride=args.stride,
                          n_basis=args.n_basis, folds=args.folds, ipromp=selected.ipromp, interval=selected.interval,
                          parts=parts, **sizes)
    if "headline" in parts:  # the dual-width model's own parameters: CV on the first seed's training set
        print("selecting the dual-width model on the first seed's training demonstrations", file=sys.stderr)
        first = geometric_set(config.seeds[0], config.train, 1, config.stride)
        dual, dual_score = select_dual(first.train, first.n_obs, config.interval, frac, config.stride, config.folds,
                                       config.grid)
        config = RegimeConfig(**{**{f: getattr(config, f) for f in RegimeConfig.__dataclass_fields__}, "dual": dual})
    else:
        dual_score = None
    results, seconds = run_all(config, args.workers, progress=not args.no_progress)
    runtime = time.monotonic() - started
    doc = build_document(config, results, seconds, runtime, args.workers, dual_score,
                         os.path.relpath(params_path, _root()))
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "regimes.json", doc)
    (out / "regimes.md").write_text(markdown(doc))
    if "misspecification" in parts:
        heat_map(out / "misspecification.png", doc)
    print(f"wrote {out / 'regimes.json'}, {out / 'regimes.md'}"
          + (f", {out / 'misspecification.png'}" if "misspecification" in parts else "") + f" in {runtime:.0f} s")
    return 0


__all__ = ["PHASES", "RegimeConfig", "run", "run_all"]
