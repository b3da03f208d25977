"""Train IProMP and IntervalIProMP from a folder of demonstration bags.

`train_from_bags` reads every bag under a folder (`bag_reader.read_bag_folder`), builds the
training demonstrations (`dataset.build_demonstration`: aligned on the image times, cut from the
first probe motion to centred, observed agent = image features + confidence moment, unobserved =
probe motion in the start probe frame), skips unusable bags with their one-line reason, selects
each model's parameters by cross-validation on these demonstrations
(`us_promp_core.select_parameters`), fits both models on all of them and writes to the output
folder:

- ``iprompt.npz``, ``interval.npz``: the models (`us_promp_core` model files);
- ``training.json``: machine-readable summary (bags used / skipped, dims, selected parameters,
  CV scores, the observation-noise variance to condition with, the cut rule, software version);
- ``summary.md``: the same for people;
- ``summary.png``: each dimension's learned mean +- 2 sd over phase, both models, with the
  demonstrations overlaid.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import us_promp_core

from .bag_reader import SkippedBag, read_bag_folder
from .bag_writer import software_version
from .dataset import DIM_NAMES, OBSERVED_DIMS, CutRule, Demonstration, build_demonstrations

#: the fewest usable bags training accepts
MIN_DEMONSTRATIONS = 3
#: the dims the cross-validation scores: the in-plane probe translation (dx, dz in m); rotations are
#: in other units (rad), and the elevation dy is not determined by the image (docs/study.md)
SCORED_DIMS = (DIM_NAMES.index("dx_m"), DIM_NAMES.index("dz_m"))
#: candidate rows of the selection table kept in training.json / summary.md (best first)
TOP_CANDIDATES = 10
#: model file names in the output folder, by model class name
MODEL_FILES = {"IProMP": "iprompt.npz", "IntervalIProMP": "interval.npz"}
TRAINING_FORMAT = "us_demonstrations.training"
TRAINING_VERSION = 1


@dataclass(frozen=True)
class TrainingResult:
    """What `train_from_bags` produced.

    Attributes:
        out_dir: the output folder.
        demonstrations: the demonstrations the models were fitted on.
        skipped: the bags left out, with their reasons.
        selections: model class name -> the `select_parameters` result (``params``, ``noise``,
            ``score``, ``table``).
        model_files: model class name -> its file.
        summary_md, summary_png, training_json: the summary files.
    """

    out_dir: Path
    demonstrations: tuple[Demonstration, ...]
    skipped: tuple[SkippedBag, ...]
    selections: Mapping[str, Any]
    model_files: Mapping[str, Path]
    summary_md: Path
    summary_png: Path
    training_json: Path


def train_from_bags(
    bags_dir: str | Path,
    out_dir: str | Path,
    *,
    folds: int = 5,
    progress: bool = False,
    log: Callable[[str], None] = print,
    rule: CutRule | None = None,
) -> TrainingResult:
    """Train both models from the bags under ``bags_dir`` (module docstring).

    Args:
        bags_dir: the folder of bags (searched recursively; a single bag works too).
        out_dir: where the models and summaries go (created if missing; files replaced).
        folds: cross-validation folds; with fewer demonstrations than folds, one per demonstration
            (leave-one-out).
        progress: report per-bag reading and the parameter search's progress.
        log: where lines go (skipped bags are always reported).
        rule: the cut's thresholds; default `CutRule()`.

    Returns:
        The result (files written).

    Raises:
        FileNotFoundError: ``bags_dir`` does not exist.
        ValueError: fewer than `MIN_DEMONSTRATIONS` usable bags (the message lists every skipped
            bag's reason), or ``folds`` < 2.
    """
    if isinstance(folds, bool) or not isinstance(folds, int) or folds < 2:
        raise ValueError(f"folds must be an int >= 2, got {folds!r}")
    rule = rule or CutRule()
    bags_dir, out_dir = Path(bags_dir), Path(out_dir)
    started = time.monotonic()
    log(f"reading bags under {bags_dir}")
    records, skipped = read_bag_folder(bags_dir, log=log if progress else None)
    n_found = len(records) + len(skipped)
    demos, cut_skipped = build_demonstrations(records, rule)
    skipped += cut_skipped
    for skip in skipped:
        log(f"skipped {skip.path}: {skip.reason}")
    if len(demos) < MIN_DEMONSTRATIONS:
        reasons = "".join(f"\n  {s.path}: {s.reason}" for s in skipped)
        raise ValueError(f"{len(demos)} usable demonstration bag(s) under {bags_dir} ({n_found} bag(s) found), "
                         f"at least {MIN_DEMONSTRATIONS} needed" + (f"; skipped:{reasons}" if reasons else ""))
    log(f"{len(demos)} demonstrations ({len(skipped)} bag(s) skipped) in {time.monotonic() - started:.1f} s; "
        f"{len(DIM_NAMES)} dims, observed {', '.join(DIM_NAMES[d] for d in OBSERVED_DIMS)}")

    arrays = [d.values for d in demos]
    durations = [d.duration for d in demos]
    n_folds = min(folds, len(demos))
    out_dir.mkdir(parents=True, exist_ok=True)
    selections: dict[str, Any] = {}
    models: dict[str, Any] = {}
    files: dict[str, Path] = {}
    for model_class in (us_promp_core.IProMP, us_promp_core.IntervalIProMP):
        name = model_class.__name__
        log(f"selecting {name} parameters by {n_folds}-fold cross-validation")
        t_sel = time.monotonic()
        selection = us_promp_core.select_parameters(model_class, arrays, list(OBSERVED_DIMS), folds=n_folds,
                                                    progress=progress, scored_dims=list(SCORED_DIMS))
        log(f"  {name}: {_format_params(selection.params)}; CV in-plane RMSE {selection.score * 1e3:.4f} mm "
            f"({time.monotonic() - t_sel:.1f} s)")
        model = model_class(**selection.params).fit(arrays, list(OBSERVED_DIMS), dim_names=list(DIM_NAMES),
                                                    durations=durations)
        path = out_dir / MODEL_FILES[name]
        model.save(path)
        selections[name], models[name], files[name] = selection, model, path

    training_json = out_dir / "training.json"
    summary = _summary(bags_dir, demos, skipped, selections, files, rule, time.monotonic() - started)
    _write_text(training_json, json.dumps(summary, indent=2, default=_jsonable) + "\n")
    summary_md = out_dir / "summary.md"
    _write_text(summary_md, _markdown(summary))
    summary_png = out_dir / "summary.png"
    _plot(summary_png, demos, models)
    log(f"wrote {', '.join(p.name for p in (*files.values(), training_json, summary_md, summary_png))} to {out_dir} "
        f"in {time.monotonic() - started:.1f} s")
    return TrainingResult(out_dir=out_dir, demonstrations=tuple(demos), skipped=tuple(skipped), selections=selections,
                          model_files=files, summary_md=summary_md, summary_png=summary_png,
                          training_json=training_json)


def _summary(bags_dir: Path, demos: Sequence[Demonstration], skipped: Sequence[SkippedBag],
             selections: Mapping[str, Any], files: Mapping[str, Path], rule: CutRule, seconds: float) -> dict[str, Any]:
    return {
        "format": TRAINING_FORMAT,
        "version": TRAINING_VERSION,
        "software_version": software_version(),
        "bags_dir": str(bags_dir),
        "used": [{"bag": str(d.source), "duration_s": d.duration, "samples": len(d.times),
                  "sample_rate_hz": d.sample_rate, "end_rule": d.end_rule} for d in demos],
        "skipped": [{"bag": str(s.path), "reason": s.reason} for s in skipped],
        "dim_names": list(DIM_NAMES),
        "observed_dims": list(OBSERVED_DIMS),
        "scored_dims": list(SCORED_DIMS),
        "cut_rule": asdict(rule),
        "models": {name: {"file": files[name].name, "params": dict(sel.params), "noise": sel.noise,
                          "relative_noise": sel.relative_noise, "score": sel.score, "folds": sel.folds,
                          "scoring": sel.scoring, "n_candidates": len(sel.table),
                          "best_candidates": sorted(sel.table, key=lambda row: row["score"])[:TOP_CANDIDATES]}
                   for name, sel in selections.items()},
        "train_time_s": seconds,
    }


def _markdown(summary: Mapping[str, Any]) -> str:
    lines = ["# Training summary", "", f"Bags under `{summary['bags_dir']}`; software {summary['software_version']}; "
             f"{summary['train_time_s']:.1f} s.", "",
             f"## Bags used ({len(summary['used'])})", "", "| bag | duration (s) | samples | rate (Hz) | end |",
             "|:--|---:|---:|---:|:--|"]
    lines += [f"| {Path(u['bag']).name} | {u['duration_s']:.2f} | {u['samples']} | {u['sample_rate_hz']:.1f} | "
              f"{u['end_rule']} |" for u in summary["used"]]
    lines += ["", f"## Bags skipped ({len(summary['skipped'])})", ""]
    lines += [f"- `{s['bag']}`: {s['reason']}" for s in summary["skipped"]] or ["none"]
    names, observed = summary["dim_names"], summary["observed_dims"]
    lines += ["", "## Dimensions", "",
              "observed (image): " + ", ".join(f"{i} {names[i]}" for i in observed),
              "",
              "unobserved (probe motion in the start probe frame): "
              + ", ".join(f"{i} {n}" for i, n in enumerate(names) if i not in observed),
              "", "## Selected parameters (cross-validation on these demonstrations)", "",
              "| model | file | parameters | noise variance per observed dim | CV RMSE (in-plane translation) |",
              "|:--|:--|:--|:--|---:|"]
    for name, model in summary["models"].items():
        noise = ", ".join(f"{v:.3g}" for v in np.ravel(model["noise"]))
        lines.append(f"| {name} | {model['file']} | {_format_params(model['params'])} | {noise} | "
                     f"{model['score'] * 1e3:.4f} mm |")
    scored = ", ".join(names[i] for i in summary["scored_dims"])
    for name, model in summary["models"].items():
        lines += ["", f"{name}: {model['n_candidates']} candidates, {model['folds']} folds, scored on {scored}: "
                  f"{model['scoring']}", "", "| rank | parameters | relative noise | CV RMSE |", "|---:|:--|---:|---:|"]
        lines += [f"| {rank} | {_format_params(row['params'])} | {_jsonable(row['relative_noise'])} | "
                  f"{row['score'] * 1e3:.4f} mm |" for rank, row in enumerate(model["best_candidates"], 1)]
    lines += ["", "Cut rule: " + ", ".join(f"{k} = {v:g}" for k, v in summary["cut_rule"].items()), "",
              "![learned mean and spread](summary.png)", ""]
    return "\n".join(lines)


def _plot(path: Path, demos: Sequence[Demonstration], models: Mapping[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_dims = len(DIM_NAMES)
    cols = 2
    rows = (n_dims + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.2 * rows), sharex=True, squeeze=False)
    phase = np.linspace(0.0, 1.0, 200)
    colours = {"IProMP": "tab:blue", "IntervalIProMP": "tab:orange"}
    curves = {name: (model.mean_trajectory(phase), np.sqrt(np.maximum(model.variance_trajectory(phase), 0.0)))
              for name, model in models.items()}
    for d, name in enumerate(DIM_NAMES):
        ax = axes[d // cols][d % cols]
        scale, unit = _display_unit(name)
        for demo in demos:
            ax.plot(np.linspace(0.0, 1.0, len(demo.times)), demo.values[:, d] * scale, color="0.6", lw=0.7)
        for model_name, (mean, sd) in curves.items():
            ax.plot(phase, mean[:, d] * scale, color=colours[model_name], lw=1.5, label=model_name)
            ax.fill_between(phase, (mean[:, d] - 2 * sd[:, d]) * scale, (mean[:, d] + 2 * sd[:, d]) * scale,
                            color=colours[model_name], alpha=0.15, lw=0)
        kind = "observed" if d in OBSERVED_DIMS else "unobserved"
        ax.set_title(f"{name} ({kind})", fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[n_dims:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("phase", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(f"learned mean +- 2 sd over phase, {len(demos)} demonstrations (grey)", fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def _display_unit(name: str) -> tuple[float, str]:
    """Plot scale and unit of a dimension named with an SI suffix (mm, mm^2, deg)."""
    if name.endswith("_m2"):
        return 1e6, "mm^2"
    if name.endswith("_m"):
        return 1e3, "mm"
    if name.endswith("_rad"):
        return float(np.rad2deg(1.0)), "deg"
    return 1.0, ""


def _format_params(params: Mapping[str, Any]) -> str:
    def text(value: Any) -> str:
        return f"{value:.4g}" if isinstance(value, float) else str(_jsonable(value))

    return ", ".join(f"{k} = {text(v)}" for k, v in params.items()) or "the class defaults"


def _jsonable(value: Any) -> Any:
    """numpy scalars / arrays and paths as JSON values; anything else as its string."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return str(value)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
