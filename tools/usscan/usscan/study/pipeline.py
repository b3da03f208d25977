"""``usscan study``: the paper's simulation study (Sec. V-A, Fig. 5), iProMP vs interval iProMP.

Per seed: ``--train`` expert demonstrations at random placements and ``--test`` held-out
placements (different scenario and expert seeds). Both models are fitted on the same training
demonstrations; for each observed fraction (default 5 %, 10 %, ..., 100 %) each model is
conditioned on the image features of that first part of a test demonstration and predicts the
whole robot trajectory; the RMSE against the expert's trajectory is recorded (`data`,
`eval`). Writes ``study.json``, ``study.md`` and ``study.png`` to ``--out``.

Model parameters come from ``selected_params.json`` (written by ``--select``: k-fold
cross-validation on the first seed's training demonstrations only, `selection`); if the
file is missing the selection runs first.

Seeds: study seed s uses scenario seed 1000 + s and expert seed 2000 + s for training, 3000 + s
and 4000 + s for testing.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

# The study's matrices are small (<= a few hundred rows): BLAS threads only add overhead, and on a
# loaded 2-core machine OpenBLAS threading made it 15-25x slower. Takes effect when this module is
# the first to import numpy (the usscan command); set the variable yourself to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from .data import OBSERVED_DIMS, STATE_NAMES, FeatureScaler, fractions_from_percent, make_demos  # noqa: E402
from .eval import METRICS, VARIANTS, evaluate_placement  # noqa: E402
from .params import SelectedParams, load_selected, save_selected  # noqa: E402
from .report import markdown, plot, summarise, write_json  # noqa: E402
from .selection import SelectionGrid, select_parameters  # noqa: E402

TRAIN_SCENARIO_SEED, TRAIN_EXPERT_SEED = 1000, 2000
TEST_SCENARIO_SEED, TEST_EXPERT_SEED = 3000, 4000
METHODS = ("ipromp", "interval", "interval_upper", "interval_lower", "interval_equal_blend", "ipromp_prior")


def _root() -> Path:
    return Path(os.environ.get("US_SCAN_ROOT", "."))


def _numbers(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values or any(not math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def _percent_range(text: str) -> tuple[int, int, int]:
    parts = text.split(":")
    if len(parts) != 3 or not all(p.strip().isdigit() for p in parts):
        raise argparse.ArgumentTypeError(f"expected START:STOP:STEP in percent (e.g. 5:100:5), got {text!r}")
    start, stop, step = (int(p) for p in parts)
    return start, stop, step


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``usscan study``."""
    grid = SelectionGrid()
    parser.add_argument("--train", type=int, default=50, help="training demonstrations per seed (default 50)")
    parser.add_argument("--test", type=int, default=20, help="held-out test placements per seed (default 20)")
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--fractions", type=_percent_range, default=(5, 100, 5),
                        help="observed fractions START:STOP:STEP in percent (default 5:100:5)")
    parser.add_argument("--stride", type=int, default=3,
                        help="condition on every STRIDE-th image of the 30 Hz stream (default 3 = 10 Hz)")
    parser.add_argument("--n-basis", type=int, default=15, help="basis functions per dimension (default 15)")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"phase variants, comma-separated from {','.join(VARIANTS)} (default both)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default results/study; results/tmp/study-quick with --quick)")
    parser.add_argument("--params", type=Path, default=None,
                        help="selected-parameters file (default results/study/selected_params.json)")
    parser.add_argument("--select", action="store_true",
                        help="re-run the cross-validated parameter selection and write --params first")
    parser.add_argument("--select-only", action="store_true", help="only run the selection (implies --select)")
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds for --select (default 5)")
    parser.add_argument("--widths", type=_numbers, default=grid.widths,
                        help="candidate basis widths in centre spacings, comma-separated")
    parser.add_argument("--ridges", type=_numbers, default=grid.ridges, help="candidate ridge factors")
    parser.add_argument("--cov-regs", type=_numbers, default=grid.cov_regs, help="candidate weight-covariance regularisations")
    parser.add_argument("--noises", type=_numbers, default=grid.noises,
                        help="candidate observation noise variances (standardised feature units^2)")
    parser.add_argument("--gammas", type=_numbers, default=grid.gammas, help="candidate interval adaptation gains")
    parser.add_argument("--quick", action="store_true", help="a short run (under a minute): 2 seeds, 10 test placements")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    parser.add_argument("--regimes", action="store_true",
                        help="the regime study (issue 14, `regimes`): misspecified basis, few demonstrations, rendered "
                             "image features, unknown phase, BMA and dual-width; writes results/study-regimes "
                             "(results/tmp/study-regimes-quick with --quick)")
    parser.add_argument("--regime-parts", default="headline,misspecification,few_demos,image_features",
                        help="with --regimes: the parts to run, comma-separated (default all)")
    parser.add_argument("--workers", type=int, default=2, help="with --regimes: worker processes (default 2)")
    parser.add_argument("--image-seeds", type=int, default=5,
                        help="with --regimes: seeds of the rendered-image part (default 5, from --seed)")


def _check(args: argparse.Namespace) -> tuple[np.ndarray, tuple[str, ...]]:
    for name, low in (("train", 2), ("test", 1), ("seeds", 1), ("stride", 1), ("n_basis", 2), ("folds", 2)):
        if getattr(args, name) < low:
            raise ValueError(f"--{name.replace('_', '-')} must be >= {low}, got {getattr(args, name)}")
    if args.folds > args.train:
        raise ValueError(f"--folds ({args.folds}) cannot exceed --train ({args.train})")
    variants = tuple(v.strip() for v in args.variants.split(",") if v.strip())
    unknown = [v for v in variants if v not in VARIANTS]
    if not variants or unknown:
        raise ValueError(f"--variants must name some of {VARIANTS}, got {args.variants!r}")
    return fractions_from_percent(*args.fractions), variants


def _selected(args: argparse.Namespace, fractions: np.ndarray, params_path: Path) -> SelectedParams:
    if not (args.select or args.select_only) and params_path.exists():
        return load_selected(params_path)
    print(f"selecting parameters by {args.folds}-fold cross-validation on the training demonstrations "
          f"of seed {args.seed} -> {params_path}", file=sys.stderr)
    demos = make_demos(args.train, TRAIN_SCENARIO_SEED + args.seed, TRAIN_EXPERT_SEED + args.seed, "train")
    grid = SelectionGrid(args.widths, args.ridges, args.cov_regs, args.noises, args.gammas)
    started = time.monotonic()
    selected = select_parameters(demos, fractions, args.stride, args.n_basis, args.folds, grid,
                                 progress=not args.no_progress)
    selected.selection["training_set"] = {"seed": args.seed, "scenario_seed": TRAIN_SCENARIO_SEED + args.seed,
                                          "expert_seed": TRAIN_EXPERT_SEED + args.seed, "demos": args.train}
    selected.selection["runtime_s"] = round(time.monotonic() - started, 1)
    save_selected(params_path, selected)
    return selected


def run(args: argparse.Namespace) -> int:
    """Run the study (and the selection if asked or needed); write json/md/png."""
    if getattr(args, "regimes", False):
        from .regimes import run as run_regimes

        return run_regimes(args)
    if args.quick:
        args.seeds, args.test = 2, 10
    fractions, variants = _check(args)
    out = args.out or _root() / ("results/tmp/study-quick" if args.quick else "results/study")
    params_path = args.params or _root() / "results/study/selected_params.json"
    started = time.monotonic()
    selected = _selected(args, fractions, params_path)
    if args.select_only:
        print(f"wrote {params_path}")
        return 0
    if selected.ipromp.n_basis != args.n_basis or selected.interval.n_basis != args.n_basis:
        raise ValueError(f"{params_path} was selected for n_basis {selected.ipromp.n_basis}, not {args.n_basis}: "
                         "re-run with --select")
    shape = (args.seeds, args.test, fractions.size)
    values = {v: {m: {k: np.empty(shape) for k in METRICS} for m in METHODS} for v in variants}
    alpha = {v: np.empty(shape) for v in variants}
    duration_error = {v: {m: np.empty(shape) for m in ("ipromp", "interval")} for v in variants}
    bar = tqdm(total=args.seeds * args.test, desc="study", unit="placement", file=sys.stderr, disable=args.no_progress)
    for s in range(args.seeds):
        seed = args.seed + s
        train = make_demos(args.train, TRAIN_SCENARIO_SEED + seed, TRAIN_EXPERT_SEED + seed, "train")
        test = make_demos(args.test, TEST_SCENARIO_SEED + seed, TEST_EXPERT_SEED + seed, "test")
        scaler = FeatureScaler.fit(train)
        states = [scaler.state(d) for d in train]
        ipromp = selected.ipromp.model().fit(states, list(OBSERVED_DIMS), dim_names=list(STATE_NAMES), sample_rate=30.0)
        interval = selected.interval.model().fit(states, list(OBSERVED_DIMS), dim_names=list(STATE_NAMES), sample_rate=30.0)
        for p, demo in enumerate(test):
            for variant in variants:
                scores = evaluate_placement(ipromp, selected.ipromp.noise, interval, selected.interval.noise,
                                            demo, scaler, fractions, args.stride, variant)
                for method in METHODS:
                    for metric in METRICS:
                        values[variant][method][metric][s, p] = scores.scores[method][metric]
                alpha[variant][s, p] = scores.alpha
                for method in ("ipromp", "interval"):
                    duration_error[variant][method][s, p] = scores.duration_s[method] - demo.duration_s
            bar.update(1)
    bar.close()
    runtime = time.monotonic() - started
    config: dict[str, Any] = {
        "train_demos": args.train, "test_placements": args.test, "seeds": args.seeds, "first_seed": args.seed,
        "seed_scheme": {"train_scenarios": f"{TRAIN_SCENARIO_SEED} + seed", "train_expert": f"{TRAIN_EXPERT_SEED} + seed",
                        "test_scenarios": f"{TEST_SCENARIO_SEED} + seed", "test_expert": f"{TEST_EXPERT_SEED} + seed"},
        "fractions": [round(float(f), 4) for f in fractions],
        "observation_stride": args.stride, "image_rate_hz": 30.0, "n_basis": args.n_basis,
        "variants": list(variants),
        "state": {"observed": list(STATE_NAMES[:3]), "robot": list(STATE_NAMES[3:]),
                  "features": "area mm^2, centroid lateral mm, centroid depth mm; standardised with training mean/sd",
                  "robot_frame": "probe translation relative to the start pose, in the start probe frame (mm)"},
        "rmse": "sqrt(mean over the test demo's 30 Hz samples of |predicted - true|^2), mm; 3d: dx, dy, dz; "
                "in_plane: dx (lateral), dz (beam)",
        "params": {"ipromp": vars(selected.ipromp), "interval": vars(selected.interval), "file": os.path.relpath(params_path, _root())},
        "runtime_s": round(runtime, 1),
    }
    summary = summarise(values)
    for v in variants:
        summary[v]["interval_alpha_mean"] = np.round(alpha[v].reshape(-1, fractions.size).mean(axis=0), 4).tolist()
        summary[v]["duration_error_s"] = {
            m: {"mean": np.round(e.reshape(-1, fractions.size).mean(axis=0), 3).tolist(),
                "mean_abs": np.round(np.abs(e).reshape(-1, fractions.size).mean(axis=0), 3).tolist()}
            for m, e in duration_error[v].items()}
    raw = {v: {m: {k: np.round(values[v][m][k], 3).tolist() for k in METRICS} for m in ("ipromp", "interval")}
           for v in variants}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "study.json", config, summary, raw)
    (out / "study.md").write_text(markdown(config, summary))
    plot(out / "study.png", config, values)
    print(f"wrote {out / 'study.json'}, {out / 'study.md'}, {out / 'study.png'} in {runtime:.0f} s")
    return 0
