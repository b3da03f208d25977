"""Speed as a library: a plain Python process against one with scripts/env.sh's thread settings.

A user's notebook, pytest run or own launcher does not source our env file, so the fast paths
must not depend on it. This benchmark times the same work in child processes that differ only in
the variables env.sh sets for threads (OPENBLAS_NUM_THREADS=1, OMP_WAIT_POLICY=PASSIVE): "plain"
has none of them (nor OMP_NUM_THREADS / MKL_NUM_THREADS), "env file" has env.sh's values. Runs
alternate plain / env file, `--rounds` times, and the table gives each figure's median over the
rounds, with the ratio plain / env file (1.00 = no dependence; the machine is shared, so a few
percent either way is noise).

Work timed in each child (all on this machine's cores, after a warm-up):
  confidence   ConfidenceMapper() on a 256 x 256 moving-probe stream (grid solver, default threads)
  cholmod      ConfidenceMapper(solver="cholmod"), same stream
  promp fit    IntervalIProMP(n_basis=20).fit, 50 demos x 200 samples x 10 dims
  promp update one observation + mean of 200 phases (IntervalIProMP)
  promp batch  50 observations, one at a time (IntervalIProMP)
  u-net        Segmenter() on 256 x 256 frames

    python bench/bench_environment.py                # 3 rounds
    python bench/bench_environment.py --rounds 1 --frames 15
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_WAIT_POLICY", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
ENV_FILE_SETTINGS = {"OPENBLAS_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}  # as scripts/env.sh sets them
ROWS = (("confidence", "ms/frame"), ("cholmod", "ms/frame"), ("promp fit", "ms"), ("promp update", "ms"),
        ("promp batch", "ms"), ("u-net", "ms/frame"))


def _median_ms(run, inputs) -> float:
    seconds = []
    for item in inputs:
        start = time.perf_counter()
        run(item)
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds) * 1e3)


def measure(frames: int) -> dict[str, float]:
    """Times every row in this process (the child's side of the benchmark)."""
    from us_perception import ConfidenceMapper
    from us_perception.segmenter import Segmenter
    from us_perception.synthetic_bmode import StreamSpec, bmode_stream
    from us_promp_core import IntervalIProMP

    stream = [f.astype(np.float64) for f in bmode_stream(frames + 1, StreamSpec(height=256, width=256, seed=1))]
    result = {}
    for name, solver in (("confidence", "auto"), ("cholmod", "cholmod")):
        mapper = ConfidenceMapper(2.0, 90.0, 0.05, solver=solver)
        mapper(stream[0])
        result[name] = _median_ms(mapper, stream[1:])

    rng = np.random.default_rng(0)
    z = np.linspace(0.0, 1.0, 200)
    shapes = np.stack([np.sin((d + 1) * np.pi * z / 2) for d in range(10)], axis=1)
    mixing = rng.normal(size=(3, 10))
    demos = [shapes * (1.0 + rng.normal(size=3) @ mixing * 0.2) + rng.normal(0, 0.01, (200, 10)) for _ in range(50)]
    result["promp fit"] = _median_ms(lambda _: IntervalIProMP(n_basis=20).fit(demos, [0, 1, 2, 3]), range(5))
    model = IntervalIProMP(n_basis=20).fit(demos, [0, 1, 2, 3])
    phases, values = rng.uniform(0.0, 1.0, 200), rng.normal(0.0, 0.5, (200, 4))
    for k in range(10):  # warm-up (basis caches)
        model.condition(phases[k : k + 1], values[k : k + 1], 1e-4).mean_trajectory(z)
    result["promp update"] = _median_ms(
        lambda k: model.condition(phases[k : k + 1], values[k : k + 1], 1e-4).mean_trajectory(z), range(200))
    result["promp batch"] = _median_ms(lambda _: model.condition(z[:50] * 0.5, demos[0][:50, :4], 1e-4), range(5))

    segmenter = Segmenter()
    images = [np.clip(f, 0, 255).astype(np.uint8) for f in stream]
    for image in images[:5]:
        segmenter(image)
    result["u-net"] = _median_ms(segmenter, images)
    return result


def _child(kind: str, frames: int) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    if kind == "env file":
        env.update(ENV_FILE_SETTINGS)
    out = subprocess.run([sys.executable, __file__, "--child", "--frames", str(frames)], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="alternating plain / env-file pairs (default 3)")
    parser.add_argument("--frames", type=int, default=30, help="frames per image row (default 30)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.frames)))
        return
    runs: dict[str, list[dict[str, float]]] = {"plain": [], "env file": []}
    for r in range(args.rounds):
        for kind in runs:
            runs[kind].append(_child(kind, args.frames))
            print(f"round {r + 1}/{args.rounds}: {kind} done", file=sys.stderr)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; median of {args.rounds} rounds")
    print("| work | unit | plain process | with env.sh | plain / env.sh |")
    print("|---|---|---:|---:|---:|")
    for name, unit in ROWS:
        plain = float(np.median([run[name] for run in runs["plain"]]))
        env = float(np.median([run[name] for run in runs["env file"]]))
        print(f"| {name} | {unit} | {plain:.2f} | {env:.2f} | {plain / env:.2f} |")


if __name__ == "__main__":
    main()
