"""``--regimes`` outputs: the summary document (regimes.json), its tables (regimes.md), the heat map.

Every comparison is `paired.paired` over the same test placements of the per-placement in-plane
RMSE averaged over the observed fractions <= 55 % (`paired.low_fraction_mean`, the paper's range),
mm. "A vs B" gives the difference A - B: positive means B is lower (better); improvement % =
100 (A - B) / mean A with its 95 % t-interval.
"""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .misspecification import CELL_METHODS
from .paired import LOW_FRACTION_MAX, SAME_WITHIN_PCT, low_fraction_mean, paired, verdict

LABELS = {"ipromp": "iProMP", "interval": "interval (alpha law)", "bma": "BMA", "dual": "dual-width",
          "upper": "upper alone", "lower": "lower alone"}
METRIC = "rmse_in_plane_mm"
PAIRS = (("ipromp", "interval"), ("ipromp", "bma"), ("ipromp", "dual"), ("interval", "bma"), ("interval", "dual"),
         ("bma", "dual"))


def _r(value: float, digits: int = 4) -> float:
    return round(float(value), digits)


def _stack(per_seed: dict[tuple, dict[str, Any]], keys: list[tuple], phase: str, method: str,
           metric: str = METRIC) -> np.ndarray | None:
    arrays = [per_seed[k]["scores"][phase].get(method, {}).get(metric) for k in keys]
    return None if any(a is None for a in arrays) else np.concatenate(arrays)


def _comparisons(low: dict[str, np.ndarray]) -> dict[str, Any]:
    return {f"{a}_vs_{b}": paired(low[a], low[b]) for a, b in PAIRS if a in low and b in low}


def _phase_block(per_seed: dict[tuple, dict[str, Any]], keys: list[tuple], phase: str,
                 fractions: np.ndarray) -> dict[str, Any]:
    """Means per fraction, low-fraction means and the paired comparisons of one phase."""
    methods = [m for m in CELL_METHODS if _stack(per_seed, keys, phase, m) is not None]
    curves = {m: _stack(per_seed, keys, phase, m) for m in methods}
    low = {m: low_fraction_mean(c, fractions) for m, c in curves.items()}
    block: dict[str, Any] = {
        "placements": int(next(iter(curves.values())).shape[0]),
        "fractions": [_r(f) for f in fractions],
        "mean_in_plane_mm": {m: np.round(c.mean(axis=0), 4).tolist() for m, c in curves.items()},
        "mean_3d_mm": {m: np.round(_stack(per_seed, keys, phase, m, "rmse_3d_mm").mean(axis=0), 4).tolist()
                       for m in methods},
        "low_fraction_mean_mm": {m: _r(v.mean()) for m, v in low.items()},
        "comparisons": _comparisons(low),
    }
    alpha = [per_seed[k]["alpha"][phase] for k in keys]
    if all(a is not None and np.size(a) for a in alpha):
        block["interval_alpha_mean"] = np.round(np.concatenate(alpha).mean(axis=0), 4).tolist()
    weights = [per_seed[k]["bma_upper"][phase] for k in keys]
    if all(w is not None for w in weights):
        block["bma_upper_weight_mean"] = np.round(np.concatenate(weights).mean(axis=0), 4).tolist()
    if phase == "estimated_phase":
        errors = {m: np.concatenate([per_seed[k]["duration_error_s"][phase][m] for k in keys])
                  for m in per_seed[keys[0]]["duration_error_s"][phase]}
        block["duration_abs_error_s"] = {m: np.round(np.abs(e).mean(axis=0), 3).tolist() for m, e in errors.items()}
    return block


def _both_phases(per_seed: dict[tuple, dict[str, Any]], keys: list[tuple], config) -> dict[str, Any]:
    return {"true_phase": _phase_block(per_seed, keys, "true_phase", config.fraction_array),
            "estimated_phase": _phase_block(per_seed, keys, "estimated_phase", config.estimated_array)}


def _matched_true(per_seed: dict[tuple, dict[str, Any]], keys: list[tuple], config) -> dict[str, Any]:
    """The true phase scored at the estimated phase's fractions (for the phase table)."""
    take = np.isin(np.round(config.fraction_array, 6), np.round(config.estimated_array, 6))
    low = {}
    for m in ("ipromp", "interval"):
        curve = _stack(per_seed, keys, "true_phase", m)
        low[m] = curve[:, take].mean(axis=1)
    return {"low_fraction_mean_mm": {m: _r(v.mean()) for m, v in low.items()},
            "interval_vs_ipromp": paired(low["ipromp"], low["interval"])}


def misspecification_section(per_seed: dict[tuple, Any], config) -> dict[str, Any]:
    """The grid's cells: low-fraction means, paired comparisons, the cost of the misspecification."""
    keys = sorted(per_seed)
    fractions = config.fraction_array
    low = {cell: {m: low_fraction_mean(np.concatenate([per_seed[k][cell][m] for k in keys]), fractions)
                  for m in CELL_METHODS} for cell in per_seed[keys[0]]}
    chosen = (config.ipromp.n_basis, config.ipromp.width)
    reference = low[chosen]["ipromp"] if chosen in low else None
    cells = []
    for (n, w), values in sorted(low.items()):
        ok = {m: v for m, v in values.items() if np.all(np.isfinite(v))}
        cell: dict[str, Any] = {"n_basis": n, "width": w, "low_fraction_mean_mm": {m: _r(v.mean()) for m, v in ok.items()},
                                "comparisons": _comparisons(ok)}
        if reference is not None and "ipromp" in ok:
            cost = paired(ok["ipromp"], reference)
            cell["ipromp_cost_vs_selected_pct"] = _r(100.0 * cost["difference"] / reference.mean(), 2)
            cell["ipromp_cost_vs_selected_ci95_pct"] = [_r(100.0 * c / reference.mean(), 2) for c in cost["ci95"]]
            if "interval" in ok:
                cell["interval_vs_selected_ipromp"] = paired(reference, ok["interval"])
        cells.append(cell)
    return {"n_basis": list(config.mis_n_basis), "widths": list(config.mis_widths),
            "selected_ipromp": {"n_basis": chosen[0], "width": chosen[1], "in_grid": reference is not None},
            "bracket": "interval: upper width 2 w, lower w / 2; dual: both; BMA: of the same upper and lower",
            "placements": int(next(iter(low.values()))["ipromp"].size), "cells": cells,
            "summary": _misspecification_summary(cells)}


def _misspecification_summary(cells: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"cells": len(cells)}
    for name in ("interval", "bma", "dual"):
        key = f"ipromp_vs_{name}"
        results = [c["comparisons"][key] for c in cells if key in c["comparisons"]]
        imp = [r["improvement_pct"] for r in results]
        out[name] = {"better": sum(r["significant"] and r["difference"] > 0 for r in results),
                     "worse": sum(r["significant"] and r["difference"] < 0 for r in results),
                     "no_clear_difference": sum(not r["significant"] for r in results),
                     "improvement_pct_min": min(imp) if imp else None, "improvement_pct_max": max(imp) if imp else None,
                     "improvement_pct_median": _r(np.median(imp), 2) if imp else None}
    for key in ("interval_vs_bma", "interval_vs_dual"):
        results = [c["comparisons"][key] for c in cells if key in c["comparisons"]]
        out[key] = {"second_lower": sum(r["significant"] and r["difference"] > 0 for r in results),
                    "second_higher": sum(r["significant"] and r["difference"] < 0 for r in results),
                    "no_clear_difference": sum(not r["significant"] for r in results)}
    bad = [c for c in cells if c.get("ipromp_cost_vs_selected_pct", 0.0) >= 5.0 and "ipromp_vs_interval" in c["comparisons"]]
    out["cells_ipromp_5pct_worse_than_selected"] = len(bad)
    if bad:
        for name in ("interval", "bma", "dual"):
            values = [c["comparisons"][f"ipromp_vs_{name}"]["improvement_pct"] for c in bad
                      if f"ipromp_vs_{name}" in c["comparisons"]]
            out[f"{name}_improvement_pct_in_those"] = _r(np.mean(values), 2) if values else None
        out["interval_better_than_selected_ipromp_in_those"] = sum(
            c["interval_vs_selected_ipromp"]["significant"] and c["interval_vs_selected_ipromp"]["difference"] > 0
            for c in bad if "interval_vs_selected_ipromp" in c)
    return out


def few_demos_section(per_task: dict[tuple, Any], config) -> dict[str, Any]:
    """One row per training-set size: both phases, the parameters chosen per seed."""
    rows = []
    for n in sorted({k[1] for k in per_task}):
        keys = sorted(k for k in per_task if k[1] == n)
        rows.append({"train_demos": n, "seeds": [k[0] for k in keys], **_both_phases(per_task, keys, config),
                     "true_phase_at_estimated_fractions": _matched_true(per_task, keys, config),
                     "selected": {str(k[0]): per_task[k]["selected"] for k in keys}})
    return {"rows": rows}


def image_section(per_seed: dict[tuple, Any], headline: dict[tuple, Any], config) -> dict[str, Any]:
    """The rendered-feature regime, and the geometric models on the same placements."""
    keys = sorted(per_seed)
    out: dict[str, Any] = {"seeds": [k[0] for k in keys], **_both_phases(per_seed, keys, config),
                           "true_phase_at_estimated_fractions": _matched_true(per_seed, keys, config),
                           "perception": {str(k[0]): per_seed[k]["perception"] for k in keys},
                           "selected": {str(k[0]): per_seed[k]["selected"] for k in keys}}
    plain = {k: per_seed[k]["without_moment"] for k in keys if "without_moment" in per_seed[k]}
    if len(plain) == len(keys):
        out["without_moment"] = _both_phases(plain, keys, config)
        out["with_vs_without_moment_true_phase"] = {
            m: paired(low_fraction_mean(_stack(plain, keys, "true_phase", m), config.fraction_array),
                      low_fraction_mean(_stack(per_seed, keys, "true_phase", m), config.fraction_array))
            for m in ("ipromp", "interval")}
    if headline and all(k in headline for k in keys):
        n = config.image_test
        versus = {}
        for m in ("ipromp", "interval"):
            geometric = np.concatenate([headline[k]["scores"]["true_phase"][m][METRIC][:n] for k in keys])
            image = np.concatenate([per_seed[k]["scores"]["true_phase"][m][METRIC] for k in keys])
            versus[m] = paired(low_fraction_mean(geometric, config.fraction_array),
                               low_fraction_mean(image, config.fraction_array))
        out["geometric_vs_image_true_phase"] = versus
    return out


def _best(block: dict[str, Any]) -> dict[str, Any]:
    means = {m: v for m, v in block["low_fraction_mean_mm"].items() if m in ("ipromp", "interval", "bma", "dual")}
    order = sorted(means, key=means.get)
    best, runner = order[0], order[1]
    key = f"{runner}_vs_{best}" if f"{runner}_vs_{best}" in block["comparisons"] else f"{best}_vs_{runner}"
    return {"ranking": order, "best": best, "runner_up": runner, "best_vs_runner_up": block["comparisons"][key],
            "pair": key}


def phase_section(doc: dict[str, Any]) -> dict[str, Any]:
    """Interval vs iProMP with the true and the estimated phase, each regime that has both."""
    rows = []
    candidates = []
    if "headline" in doc:
        candidates.append((f"headline ({doc['config']['train_demos']} demos, study parameters)", doc["headline"]))
    for row in doc.get("few_demos", {}).get("rows", []):
        candidates.append((f"{row['train_demos']} demos, re-selected", row))
    if "image_features" in doc:
        candidates.append(("rendered image features", doc["image_features"]))
    for label, block in candidates:
        matched = block["true_phase_at_estimated_fractions"]
        est = block["estimated_phase"]
        rows.append({"regime": label, "true_phase": matched,
                     "estimated_phase": {"low_fraction_mean_mm": {m: est["low_fraction_mean_mm"][m]
                                                                  for m in ("ipromp", "interval")},
                                         "interval_vs_ipromp": est["comparisons"]["ipromp_vs_interval"]}})
    return {"fractions": doc["config"]["estimated_fractions"], "rows": rows}


def _answer(doc: dict[str, Any]) -> list[str]:
    """Plain sentences from the numbers (each a paired 95 % interval over test placements)."""
    lines = []
    if "headline" in doc:
        c = doc["headline"]["true_phase"]["comparisons"]["ipromp_vs_interval"]
        lines.append("Tuned on the same data (the study's set-up, true phase, 5-55 % observed): interval vs iProMP: "
                     + verdict(c, "interval", "iProMP") + ".")
        e = doc["headline"]["estimated_phase"]["comparisons"]["ipromp_vs_interval"]
        lines.append("Same, unknown phase (estimated duration): " + verdict(e, "interval", "iProMP") + ".")
    if "misspecification" in doc:
        s = doc["misspecification"]["summary"]
        i = s["interval"]
        lines.append(f"Basis fixed away from the choice ({s['cells']} cells): the bracketing interval model is lower in "
                     f"{i['better']}, higher in {i['worse']}, not clearly different in {i['no_clear_difference']} "
                     f"(improvement {i['improvement_pct_min']:+.1f} % to {i['improvement_pct_max']:+.1f} %, median "
                     f"{i['improvement_pct_median']:+.1f} %).")
        if s.get("cells_ipromp_5pct_worse_than_selected"):
            lines.append(f"In the {s['cells_ipromp_5pct_worse_than_selected']} cells where the fixed iProMP is >= 5 % "
                         f"worse than the selected one, the interval model improves on it by "
                         f"{s['interval_improvement_pct_in_those']:+.1f} % on average (BMA "
                         f"{s['bma_improvement_pct_in_those']:+.1f} %, dual-width {s['dual_improvement_pct_in_those']:+.1f} %) "
                         f"and beats the selected iProMP in {s['interval_better_than_selected_ipromp_in_those']} of them.")
        lines.append(f"Over the grid, BMA is lower than the fixed iProMP in {s['bma']['better']} cells, higher in "
                     f"{s['bma']['worse']}; the dual-width model lower in {s['dual']['better']}, higher in "
                     f"{s['dual']['worse']}. Against the alpha law: BMA lower in {s['interval_vs_bma']['second_lower']} "
                     f"cells, higher in {s['interval_vs_bma']['second_higher']}; dual-width lower in "
                     f"{s['interval_vs_dual']['second_lower']}, higher in {s['interval_vs_dual']['second_higher']}.")
    for row in doc.get("few_demos", {}).get("rows", []):
        c = row["true_phase"]["comparisons"]["ipromp_vs_interval"]
        lines.append(f"{row['train_demos']} demonstrations, both re-selected: " + verdict(c, "interval", "iProMP") + ".")
    if "image_features" in doc:
        c = doc["image_features"]["true_phase"]["comparisons"]["ipromp_vs_interval"]
        lines.append("Rendered image features (U-Net + confidence moment): " + verdict(c, "interval", "iProMP") + ".")
        moment = doc["image_features"].get("with_vs_without_moment_true_phase")
        if moment:
            lines.append("The confidence moment as a fourth feature (iProMP, with vs without): "
                         + verdict(moment["ipromp"], "with the moment", "without it") + ".")
    if "beyond_paper" in doc:
        for phase, b in doc["beyond_paper"].items():
            comp = doc["headline"][phase]["comparisons"]
            lines.append(f"Beyond the paper, headline set-up, {phase.replace('_', ' ')}: BMA vs the alpha law: "
                         + verdict(comp["interval_vs_bma"], "BMA", "the alpha law") + "; dual-width vs the alpha law: "
                         + verdict(comp["interval_vs_dual"], "dual-width", "the alpha law") + "; ranking "
                         + ", ".join(LABELS[m] for m in b["ranking"]) + ".")
    return lines


def build_document(config, results: dict[str, Any], seconds: dict[str, float], runtime_s: float, workers: int,
                   dual_score: float | None, params_file: str) -> dict[str, Any]:
    """The whole summary (JSON-ready)."""
    conf = {"seeds": list(config.seeds), "train_demos": config.train, "test_placements_per_seed": config.test,
            "fractions": [_r(f) for f in config.fractions], "estimated_fractions": [_r(f) for f in config.estimated_fractions],
            "summary_statistic": f"per placement: in-plane RMSE (lateral + beam, mm) averaged over the observed "
                                 f"fractions <= {int(100 * LOW_FRACTION_MAX)} %; paired over placements, 95 % t-interval",
            "observation_stride": config.stride, "n_basis": config.n_basis, "folds": config.folds,
            "grid": asdict(config.grid), "study_params": {"ipromp": asdict(config.ipromp), "interval": asdict(config.interval),
                                                          "file": params_file},
            "dual_params": asdict(config.dual) if config.dual is not None else None, "dual_cv_rmse_mm": dual_score,
            "few_sizes": list(config.few_sizes), "image_seeds": list(config.image_seeds),
            "image_train_demos": config.image_train, "image_test_placements_per_seed": config.image_test,
            "parts": list(config.parts)}
    doc: dict[str, Any] = {"format": "usscan-study-regimes", "version": 1, "config": conf,
                           "runtime_s": {"total": round(runtime_s, 1), "workers": workers,
                                         "task_seconds": {k: round(v, 1) for k, v in seconds.items()}}}
    if results["headline"]:
        keys = sorted(results["headline"])
        doc["headline"] = {**_both_phases(results["headline"], keys, config),
                           "true_phase_at_estimated_fractions": _matched_true(results["headline"], keys, config)}
        doc["beyond_paper"] = {phase: _best(doc["headline"][phase]) for phase in ("true_phase", "estimated_phase")}
    if results["misspecification"]:
        doc["misspecification"] = misspecification_section(results["misspecification"], config)
    if results["few_demos"]:
        doc["few_demos"] = few_demos_section(results["few_demos"], config)
    if results["image_features"]:
        doc["image_features"] = image_section(results["image_features"], results["headline"], config)
    doc["phase"] = phase_section(doc)
    doc["answer"] = _answer(doc)
    return doc


def write_json(path: Path, doc: dict[str, Any]) -> None:
    """regimes.json."""
    path.write_text(json.dumps(doc, indent=1) + "\n")


def _pct(c: dict[str, Any]) -> str:
    low, high = c["improvement_ci95_pct"]
    mark = "**" if c["significant"] and max(abs(low), abs(high)) >= SAME_WITHIN_PCT else ""
    return f"{mark}{c['improvement_pct']:+.1f} %{mark} [{low:+.1f}, {high:+.1f}]"


def _method_table(block: dict[str, Any], methods: list[str]) -> list[str]:
    lines = ["| method | mean in-plane RMSE 5-55 % (mm) | vs iProMP: improvement [95 % CI] |", "|:--|---:|---:|"]
    for m in methods:
        if m not in block["low_fraction_mean_mm"]:
            continue
        c = block["comparisons"].get(f"ipromp_vs_{m}")
        lines.append(f"| {LABELS[m]} | {block['low_fraction_mean_mm'][m]:.3f} | {_pct(c) if c else '—'} |")
    return lines


def markdown(doc: dict[str, Any]) -> str:
    """regimes.md: every table of the run."""
    conf = doc["config"]
    lines = ["# Where the interval iProMP helps: the regime study (issue 14)", "",
             f"Generated by `scripts/usscan study --regimes` in {doc['runtime_s']['total']:.0f} s "
             f"({doc['runtime_s']['workers']} worker processes). Statistic: {conf['summary_statistic']}. "
             "\"improvement\" = 100 (iProMP − method) / iProMP: positive means the method is lower (better); "
             f"bold when the 95 % interval excludes zero (and is not inside ±{SAME_WITHIN_PCT:g} %). See docs/study-regimes.md.", "", "## Plain answer", ""]
    lines += [f"- {a}" for a in doc["answer"]] + [""]
    if "headline" in doc:
        h = doc["headline"]
        lines += [f"## Headline set-up ({h['true_phase']['placements']} placements, {conf['train_demos']} demos, "
                  "study parameters) and beyond the paper", ""]
        for phase in ("true_phase", "estimated_phase"):
            lines += [f"### {phase.replace('_', ' ')}", ""] + _method_table(h[phase], ["ipromp", "interval", "bma", "dual",
                                                                                      "upper", "lower"]) + [""]
            comp = h[phase]["comparisons"]
            lines += ["| pair (A vs B) | A − B (mm) [95 % CI] | B lower by |", "|:--|---:|---:|"]
            for a, b in (("interval", "bma"), ("interval", "dual"), ("bma", "dual")):
                c = comp[f"{a}_vs_{b}"]
                lines.append(f"| {LABELS[a]} vs {LABELS[b]} | {c['difference']:+.4f} [{c['ci95'][0]:+.4f}, "
                             f"{c['ci95'][1]:+.4f}] | {_pct(c)} |")
            best = doc["beyond_paper"][phase]
            lines += ["", f"Best: {LABELS[best['best']]} (ranking: "
                      + ", ".join(LABELS[m] for m in best["ranking"]) + ").", ""]
        t = h["true_phase"]
        shown = [i for i, f in enumerate(t["fractions"]) if round(100 * f) in (5, 15, 25, 35, 55, 75, 100)]
        lines += ["### True phase per fraction (mean in-plane RMSE, mm)", "",
                  "| method | " + " | ".join(f"{100 * t['fractions'][i]:.0f} %" for i in shown) + " |",
                  "|:--|" + "---:|" * len(shown)]
        for m, curve in t["mean_in_plane_mm"].items():
            lines.append(f"| {LABELS[m]} | " + " | ".join(f"{curve[i]:.3f}" for i in shown) + " |")
        if "bma_upper_weight_mean" in t:
            lines.append("| BMA weight of upper | " + " | ".join(f"{t['bma_upper_weight_mean'][i]:.3f}" for i in shown) + " |")
        if "interval_alpha_mean" in t:
            lines.append("| interval alpha | " + " | ".join(f"{t['interval_alpha_mean'][i]:.3f}" for i in shown) + " |")
        lines.append("")
    if "misspecification" in doc:
        m = doc["misspecification"]
        lines += [f"## Misspecification ({m['placements']} placements; {m['bracket']})", "",
                  "![heat map](misspecification.png)", "",
                  "| N | width (spacings) | iProMP (mm) | cost vs selected | interval vs iProMP | BMA vs iProMP | "
                  "dual vs iProMP | interval vs selected iProMP |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for c in m["cells"]:
            comp = c["comparisons"]
            sel = c.get("interval_vs_selected_ipromp")
            lines.append(f"| {c['n_basis']} | {c['width']:g} | {c['low_fraction_mean_mm'].get('ipromp', float('nan')):.3f} | "
                         f"{c.get('ipromp_cost_vs_selected_pct', float('nan')):+.1f} % | "
                         + " | ".join(_pct(comp[k]) if k in comp else "—"
                                      for k in ("ipromp_vs_interval", "ipromp_vs_bma", "ipromp_vs_dual"))
                         + f" | {_pct(sel) if sel else '—'} |")
        lines += ["", "Summary: " + json.dumps(m["summary"]), ""]
    if "few_demos" in doc:
        lines += ["## Few demonstrations (all models re-selected on each training set)", "",
                  "| demos | phase | iProMP (mm) | interval (mm) | interval vs iProMP | BMA vs interval | dual vs interval |",
                  "|---:|:--|---:|---:|---:|---:|---:|"]
        for row in doc["few_demos"]["rows"]:
            for phase in ("true_phase", "estimated_phase"):
                b = row[phase]
                comp = b["comparisons"]
                lines.append(f"| {row['train_demos']} | {phase.replace('_', ' ')} | {b['low_fraction_mean_mm']['ipromp']:.3f} | "
                             f"{b['low_fraction_mean_mm']['interval']:.3f} | {_pct(comp['ipromp_vs_interval'])} | "
                             + " | ".join(_pct(comp[k]) if k in comp else "—" for k in ("interval_vs_bma", "interval_vs_dual"))
                             + " |")
        lines.append("")
    if "image_features" in doc:
        im = doc["image_features"]
        lines += [f"## Rendered image features (seeds {im['seeds']}, {im['true_phase']['placements']} placements)", ""]
        for phase in ("true_phase", "estimated_phase"):
            lines += [f"### {phase.replace('_', ' ')}", ""] + _method_table(im[phase], ["ipromp", "interval", "bma", "dual"]) + [""]
        if "without_moment" in im:
            lines += ["### without the confidence moment (area and centroid only, re-selected)", ""]
            for phase in ("true_phase", "estimated_phase"):
                lines += [f"{phase.replace('_', ' ')}:", ""] + _method_table(im["without_moment"][phase],
                                                                             ["ipromp", "interval", "bma", "dual"]) + [""]
            lines += ["Adding the moment (true phase, without → with): "
                      + "; ".join(f"{LABELS[k]} {v['baseline_mean']:.3f} → {v['other_mean']:.3f} mm ({_pct(v)})"
                                  for k, v in im["with_vs_without_moment_true_phase"].items()), ""]
        if "geometric_vs_image_true_phase" in im:
            lines += ["Perfect segmentation (study parameters) vs rendered features, same placements, true phase: "
                      + "; ".join(f"{LABELS[k]} {v['baseline_mean']:.3f} → {v['other_mean']:.3f} mm ({_pct(v)})"
                                  for k, v in im["geometric_vs_image_true_phase"].items()), ""]
        lines += ["Perception: " + json.dumps(im["perception"]), ""]
    if doc["phase"]["rows"]:
        lines += ["## Unknown phase beside the true phase (fractions "
                  + ", ".join(f"{100 * f:.0f} %" for f in doc["phase"]["fractions"]) + ")", "",
                  "| regime | true: iProMP / interval (mm) | true: interval vs iProMP | estimated: iProMP / interval (mm) | "
                  "estimated: interval vs iProMP |", "|:--|---:|---:|---:|---:|"]
        for row in doc["phase"]["rows"]:
            t, e = row["true_phase"], row["estimated_phase"]
            lines.append(f"| {row['regime']} | {t['low_fraction_mean_mm']['ipromp']:.3f} / {t['low_fraction_mean_mm']['interval']:.3f} | "
                         f"{_pct(t['interval_vs_ipromp'])} | {e['low_fraction_mean_mm']['ipromp']:.3f} / "
                         f"{e['low_fraction_mean_mm']['interval']:.3f} | {_pct(e['interval_vs_ipromp'])} |")
        lines.append("")
    lines += [f"Runtime: {json.dumps(doc['runtime_s'])}", ""]
    return "\n".join(lines)


def heat_map(path: Path, doc: dict[str, Any]) -> None:
    """misspecification.png: per cell the fixed iProMP's cost and each method's improvement over it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = doc["misspecification"]
    ns, ws = m["n_basis"], m["widths"]
    index = {(c["n_basis"], c["width"]): c for c in m["cells"]}
    panels = [("ipromp_cost_vs_selected_pct", "fixed iProMP vs the selected one:\nRMSE excess (%)", None),
              ("ipromp_vs_interval", "interval (upper 2w, lower w/2) vs that iProMP:\nimprovement (%)", "comparison"),
              ("ipromp_vs_bma", "BMA of the same two vs that iProMP:\nimprovement (%)", "comparison"),
              ("ipromp_vs_dual", "dual-width (2w and w/2) vs that iProMP:\nimprovement (%)", "comparison")]
    fig, axes = plt.subplots(2, 2, figsize=(11.5, 9.0))
    for ax, (key, title, kind) in zip(axes.ravel(), panels):
        grid = np.full((len(ns), len(ws)), np.nan)
        sig = np.zeros_like(grid, dtype=bool)
        for i, n in enumerate(ns):
            for j, w in enumerate(ws):
                cell = index.get((n, w))
                if cell is None:
                    continue
                if kind is None:
                    grid[i, j] = cell.get(key, np.nan)
                    low, high = cell.get("ipromp_cost_vs_selected_ci95_pct", (0.0, 0.0))
                    sig[i, j] = low > 0 or high < 0
                elif key in cell["comparisons"]:
                    grid[i, j] = cell["comparisons"][key]["improvement_pct"]
                    sig[i, j] = cell["comparisons"][key]["significant"]
        limit = max(float(np.nanmax(np.abs(grid))) if np.isfinite(grid).any() else 1.0, 1.0)
        image = ax.imshow(grid, cmap="RdBu_r" if kind is None else "RdBu", vmin=-limit, vmax=limit, origin="lower",
                          aspect="auto")
        for i in range(len(ns)):
            for j in range(len(ws)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:+.0f}{'*' if sig[i, j] else ''}", ha="center", va="center", fontsize=8)
        sel = m["selected_ipromp"]
        if sel["in_grid"]:
            ax.add_patch(plt.Rectangle((ws.index(sel["width"]) - 0.5, ns.index(sel["n_basis"]) - 0.5), 1, 1,
                                       fill=False, lw=2, ec="k"))
        ax.set_xticks(range(len(ws)), [f"{w:g}" for w in ws])
        ax.set_yticks(range(len(ns)), [str(n) for n in ns])
        ax.set_xlabel("iProMP basis width w (centre spacings)")
        ax.set_ylabel("basis functions N")
        ax.set_title(title, fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.046)
    fig.suptitle(f"Misspecified basis: in-plane RMSE at 5-55 % observed, {m['placements']} test placements, true phase\n"
                 "(* 95 % interval excludes 0; box: the cross-validated choice)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
