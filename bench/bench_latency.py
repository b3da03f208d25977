"""Image-to-target latency of the scan graph at real time, without the lockstep (as on a real robot).

The whole scan graph (sim, segmentation, confidence, admittance, navigator; each its own process,
inside this private network namespace) runs free at ``--real-time-factor`` (default 1) x real
time, and scans placements of ``generate_scenarios(N, seed=7000)`` with models fitted in memory on
25 kinematic-expert demonstrations (`usscan.scan.closed_loop`). The latency of one image is its
stamp to the publication of the target conditioned on it, measured two ways:

- on the wall clock, from outside (`usscan.scan.wall_latency`): the target's write time minus the
  sim's write time of the image, both from the middleware's message info. This is the figure the
  goal is checked against: it holds every queue on the way.
- the navigator's own ``image_latency_s`` diagnostic on /scan/status (node clock = sim time, which
  runs at real time here), which cannot see a message waiting in the navigator's queue.

Prints p50 / p95 per method as a markdown table, with the navigator core's own compute time beside it.

Usage: ``scripts/bench latency`` (inside the namespace: ``scripts/isolated python bench/bench_latency.py``).
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from us_sim_bridge.scenario import generate_scenarios, save_scenarios
from usscan.scan.closed_loop import expert_training_set, fit_models
from usscan.scan.graph import model_path, scan_graph
from usscan.scan.wall_latency import WallLatencyProbe, latencies_s

GOAL_P95_MS = 50.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--placements", type=int, default=2, help="placements scanned per method (default 2)")
    parser.add_argument("--methods", default="interval,iprompt,servo", help="comma-separated (default all three)")
    parser.add_argument("--real-time-factor", type=float, default=1.0, help="the sim's pace (default 1)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        save_scenarios(root / "scenarios.json", generate_scenarios(args.placements, seed=7000))
        arrays, durations = expert_training_set(generate_scenarios(25, seed=1000), seed=2000)
        (root / "models").mkdir()
        for name, model in fit_models(arrays, durations).items():
            model.save(root / "models" / f"{name}.npz")
        rows = []
        with scan_graph(root / "scenarios.json", root / "logs", "bench_latency", args.real_time_factor,
                        lockstep=False) as session, WallLatencyProbe() as probe:
            for method in args.methods.split(","):
                latencies, walls, computes, outcomes = [], [], [], []
                for index in range(args.placements):
                    probe.take()
                    outcome = session.scan(index, f"p{index}", method, model_path(root / "models", method))
                    walls += latencies_s(probe.take()).tolist()
                    latencies += session.last_record.latencies_s
                    computes += session.last_record.compute_s
                    outcomes.append(f"{outcome.reason if not outcome.success else 'success'}")
                ms, wall_ms, cs = (np.array(v, float) * 1e3 for v in (latencies, walls, computes))
                compute = np.nanpercentile(cs, [50, 95]) if np.isfinite(cs).any() else (np.nan, np.nan)  # servo: none
                if not wall_ms.size:
                    raise SystemExit(f"{method}: the wall-clock probe paired no decision with its image and target")
                rows.append((method, len(wall_ms), *np.percentile(wall_ms, [50, 95]), len(ms),
                             *np.nanpercentile(ms, [50, 95]), *compute, outcomes))
    print(f"image-to-target latency, free-running scan graph at {args.real_time_factor:g} x real time, "
          f"{args.placements} placements per method")
    print()
    print("| method | images (wall) | wall p50 (ms) | wall p95 (ms) | images (node) | node clock p50 (ms) | "
          "node clock p95 (ms) | core compute p50 (ms) | p95 (ms) | outcomes |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for method, n, p50, p95, n_node, q50, q95, c50, c95, outcomes in rows:
        print(f"| {method} | {n} | {p50:.1f} | {p95:.1f} | {n_node} | {q50:.1f} | {q95:.1f} | {c50:.1f} | {c95:.1f} | "
              f"{', '.join(outcomes)} |")
    worst = max(r[3] for r in rows)
    print()
    print(f"goal p95 <= {GOAL_P95_MS:g} ms (wall clock): {'met' if worst <= GOAL_P95_MS else 'NOT met'} "
          f"(worst p95 {worst:.1f} ms)")


if __name__ == "__main__":
    main()
