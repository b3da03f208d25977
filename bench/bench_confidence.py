"""Confidence map speed and accuracy: MONAI's reference, our exact mode, our fast (stream) modes.

All methods run on the same synthetic stream of a moving probe (speckle, depth attenuation, a
moving anechoic blob, episodes of lost contact at the image edges; us_perception.synthetic_bmode),
one after the other in this process, so the ratios compare like with like on this machine at
this moment (the machine is shared: the load average is printed with the table). The fast mode
is timed with each solver (the lattice multifrontal Cholesky "grid", on 1 and 2 threads, and
CHOLMOD), and as a ConfidenceMapPool of 2 workers, whose figure is throughput: wall time of the
whole stream / frames, with 2 frames in flight.

A second table records why the fast mode refactorises every frame: preconditioned CG warm-started
from the previous frame's map, with the previous frame's exact Cholesky factor as preconditioner,
and its max error against the exact map after a number of iterations.

    scripts/bench confidence                      # 60 frames of 256 x 256, MONAI on all of them
    python bench/bench_confidence.py --frames 20 --monai-frames 5 --sim-frames 20
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import scipy.sparse as sp
from monai.data.ultrasound_confidence_map import UltrasoundConfidenceMap

from us_perception import ConfidenceMapPool, ConfidenceMapper, confidence_map
from us_perception.confidence.exact import system_values
from us_perception.confidence.lattice import lattice_pattern
from us_perception.confidence.solver import LaplacianSolver
from us_perception.synthetic_bmode import StreamSpec, bmode_stream


def timed(fn, frames: list[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    outputs, seconds = [], []
    for frame in frames:
        start = time.perf_counter()
        outputs.append(fn(frame))
        seconds.append(time.perf_counter() - start)
    return outputs, np.array(seconds)


def full_matrix(values: np.ndarray, shape: tuple[int, int]) -> sp.csr_matrix:
    pattern = lattice_pattern(*shape)
    n = pattern.n_unknowns
    lower = sp.csr_matrix((values, (pattern.rows, pattern.cols)), shape=(n, n))
    return (lower + sp.tril(lower, -1).T).tocsr()


def stale_factor_pcg(frames: list[np.ndarray], exact: list[np.ndarray], checkpoints: tuple[int, ...]) -> np.ndarray:
    """Max error vs exact after k PCG iterations (rows: frames 1.., columns: checkpoints)."""
    shape = frames[0].shape
    solver = LaplacianSolver(lattice_pattern(*shape))
    errors = np.zeros((len(frames) - 1, len(checkpoints)))
    previous_values, _ = system_values(frames[0].astype(np.float64), 2.0, 90.0, 0.05)
    for t in range(1, len(frames)):
        solver.factorise(previous_values)  # the previous frame's exact factor
        values, rhs = system_values(frames[t].astype(np.float64), 2.0, 90.0, 0.05)
        a = full_matrix(values, shape)
        target = exact[t][1:-1].ravel()
        x = exact[t - 1][1:-1].ravel().copy()
        r = rhs - a @ x
        z = solver.apply_inverse(r)
        p, rz = z.copy(), r @ z
        for k in range(max(checkpoints) + 1):
            if k in checkpoints:
                errors[t - 1, checkpoints.index(k)] = np.abs(x - target).max()
            ap = a @ p
            step = rz / (p @ ap)
            x += step * p
            r -= step * ap
            z = solver.apply_inverse(r)
            rz_new = r @ z
            p = z + (rz_new / rz) * p
            rz = rz_new
        previous_values = values
    return errors


def simulator_stream(n_frames: int) -> list[np.ndarray]:
    """Renders of the simulator (us_sim_bridge) along a probe sweep over a phantom, 256 x 256 uint8."""
    from us_sim_bridge.scenario import generate_scenarios
    from us_sim_bridge.ultrasound_renderer import render

    phantom = generate_scenarios(1, seed=4242)[0].phantom()
    polar, azimuth = phantom.centred_probe_angles()
    rng = np.random.default_rng(7)
    frames = []
    for k in range(n_frames):  # ~0.2 mm per frame along the surface, a slow rock of the probe
        pose = phantom.probe_pose(polar + 0.002 * (k - n_frames / 2), azimuth, 0.4 + 0.05 * np.sin(k / 9), 0.003)
        frames.append(render(phantom, pose, rng, tissue_seed=77)[0])
    return frames


def stream_table(title: str, frames: list[np.ndarray]) -> None:
    """Exact vs grid mapper (1 and 2 threads) vs 2-worker pool on one stream: speed and max difference."""
    exact_maps = [confidence_map(frame) for frame in frames]
    results = []
    for threads in (1, 2):
        mapper = ConfidenceMapper(threads=threads)
        mapper(frames[0] + 1)
        maps, seconds = timed(mapper, frames)
        results.append((f"fast: ConfidenceMapper(threads={threads})", 1e3 * seconds.mean(), maps))
    with ConfidenceMapPool(workers=2, image_shape=frames[0].shape) as pool:
        list(pool.map([frames[0] + 1] * 2))
        start = time.perf_counter()
        pooled = list(pool.map(frames))
        wall = time.perf_counter() - start
    print(f"\n## {title}: {len(frames)} frames of {frames[0].shape[0]} x {frames[0].shape[1]}\n")
    print("| method | ms/frame | frames/s | max abs diff vs exact |")
    print("|---|---|---|---|")
    results.append(("fast: ConfidenceMapPool(workers=2), throughput", 1e3 * wall / len(frames), pooled))
    for name, ms, out in results:
        diff = max(np.abs(m - e).max() for m, e in zip(out, exact_maps))
        print(f"| {name} | {ms:.1f} | {1e3 / ms:.1f} | {diff:.1e} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--monai-frames", type=int, default=60, help="MONAI is slow: time it on the first N frames")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--sim-frames", type=int, default=60, help="frames of the simulator stream (0: skip)")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    frames = list(bmode_stream(args.frames, StreamSpec(height=args.size, width=args.size, seed=2024)))
    n_monai = min(args.monai_frames, args.frames)

    monai = UltrasoundConfidenceMap(alpha=2.0, beta=90.0, gamma=0.05, mode="B", sink_mode="all")
    monai_maps, monai_s = timed(monai, frames[:n_monai])
    exact_maps, exact_s = timed(confidence_map, frames)
    rows = [("MONAI UltrasoundConfidenceMap (spsolve)", monai_s, monai_maps)]
    rows.append(("exact: confidence_map (stateless, CHOLMOD)", exact_s, exact_maps))
    for solver, threads in (("grid", 1), ("grid", 2), ("cholmod", 1)):
        mapper = ConfidenceMapper(solver=solver, threads=threads)
        mapper(frames[0] + 1)  # builds the solver for this shape (once per stream), not timed
        maps, seconds = timed(mapper, frames)
        rows.append((f"fast: ConfidenceMapper(solver='{solver}', threads={threads})", seconds, maps))
    for workers in (2,):
        with ConfidenceMapPool(workers=workers, image_shape=frames[0].shape) as pool:
            list(pool.map([frames[0] + 1] * workers))  # worker start-up and solver set-up, not timed
            start = time.perf_counter()
            maps = list(pool.map(frames))
            wall = time.perf_counter() - start
        rows.append((f"fast: ConfidenceMapPool(workers={workers}), throughput", np.full(len(frames), wall / len(frames)),
                     maps))
    for downsample in (2, 4):
        maps, seconds = timed(ConfidenceMapper(downsample=downsample), frames)
        rows.append((f"fast: ConfidenceMapper(downsample={downsample})", seconds, maps))
    load_after = os.getloadavg()[0]

    monai_ms = 1e3 * monai_s.mean()
    print(f"## Confidence map, {args.size} x {args.size}, {args.frames} frames of a moving probe "
          f"(MONAI timed on {n_monai}); load average {load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} cores\n")
    print("| method | ms/frame mean | ms/frame median | frames/s | x MONAI speed | max abs diff vs exact | "
          "mean abs diff vs exact | max abs diff vs MONAI |")
    print("|---|---|---|---|---|---|---|---|")
    for name, seconds, maps in rows:
        vs_exact = np.array([np.abs(m - e).max() for m, e in zip(maps, exact_maps)])
        mean_exact = np.mean([np.abs(m - e).mean() for m, e in zip(maps, exact_maps)])
        vs_monai = max(np.abs(m - r).max() for m, r in zip(maps, monai_maps))
        ms = 1e3 * seconds.mean()
        print(f"| {name} | {ms:.1f} | {1e3 * np.median(seconds):.1f} | {1e3 / ms:.1f} | {monai_ms / ms:.1f} | "
              f"{vs_exact.max():.1e} | {mean_exact:.1e} | {vs_monai:.1e} |")

    checkpoints = (0, 1, 2, 5, 10)
    n_pcg = min(8, args.frames)
    errors = stale_factor_pcg(frames[:n_pcg], exact_maps[:n_pcg], checkpoints)
    print(f"\n## Warm-started PCG, previous frame's exact factor as preconditioner ({n_pcg - 1} frame pairs)\n")
    print("| CG iterations | " + " | ".join(str(k) for k in checkpoints) + " |")
    print("|---|" + "---|" * len(checkpoints))
    print("| max abs error vs exact (worst frame) | " + " | ".join(f"{e:.1e}" for e in errors.max(axis=0)) + " |")
    print("| max abs error vs exact (median frame) | " + " | ".join(f"{e:.1e}" for e in np.median(errors, axis=0))
          + " |")
    if args.sim_frames > 0:
        stream_table("Simulator renders of a probe sweep (us_sim_bridge)", simulator_stream(args.sim_frames))


if __name__ == "__main__":
    main()
