"""Segmentation speed: ms per 256 x 256 frame (median, p90), as a markdown table.

Frames are rendered by the simulator (a stream of probe poses with gains, noise, partial
contact: `us_perception.sim_dataset`). Rows:

- ``Segmenter`` end to end (checks, resize to the network grid, U-Net, logits resized back,
  threshold): what the node pays per frame, with the committed weights;
- the U-Net forward pass alone on the network grid;
- for reference, the same architecture run on the full 256 x 256 grid (timing only, untrained
  weights), to show what the reduced grid saves;
- ``segmentation_node``'s share outside the network: small-component removal + `mask_features`.

Every row runs on ``--threads`` torch threads (default 1, the Segmenter's default: see
us_perception.segmenter for why). The environment's OMP_WAIT_POLICY is printed, not set.

Usage: ``scripts/bench segmentation`` (or ``python bench/bench_segmentation.py [--frames N]``).
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np
import torch
from us_sim_bridge.image_plane import ImagePlane

from us_perception.features import mask_features
from us_perception.segmenter import Segmenter, remove_small_components
from us_perception.sim_dataset import SimDataSpec, render_samples
from us_perception.unet_model import build_unet, image_to_tensor, resize_image


def _time_ms(fn, inputs, warmup: int = 5) -> np.ndarray:
    for x in inputs[:warmup]:
        fn(x)
    out = []
    for x in inputs:
        t = time.perf_counter()
        fn(x)
        out.append((time.perf_counter() - t) * 1e3)
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="frames timed per row (default 200)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    spec = SimDataSpec(scenario_count=max(1, args.frames // 10), poses_per_scenario=10, seed=90210)
    frames = [s.image for s in render_samples(spec, progress=False, log=lambda _: None)][:args.frames]
    seg = Segmenter(threads=args.threads)
    grid = seg.config.image_size
    spacing = ImagePlane().pixel_spacing_m
    masks = [seg(f) for f in frames[:20]]

    full_config = replace(seg.config, image_size=256)
    full = build_unet(full_config).eval()
    grid_inputs = [image_to_tensor(resize_image(f, grid)[None]) for f in frames]
    full_inputs = [image_to_tensor(f[None]) for f in frames]

    def forward(model):
        def run(x):
            with torch.inference_mode():
                model(x)
        return run

    rows = [
        (f"Segmenter end to end (committed weights, {grid} x {grid} grid)", _time_ms(seg, frames)),
        (f"U-Net forward only, {grid} x {grid} grid", _time_ms(forward(seg.model), grid_inputs)),
        ("same U-Net on the full 256 x 256 grid (reference, untrained)", _time_ms(forward(full), full_inputs)),
        ("node post-processing: small components + mask_features",
         _time_ms(lambda m: mask_features(remove_small_components(m, 20), spacing), masks * (len(frames) // 20))),
    ]
    print(f"segmentation, {len(frames)} rendered 256 x 256 frames, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    print()
    print("| what | median ms/frame | p90 ms/frame |")
    print("|---|---|---|")
    for name, ms in rows:
        print(f"| {name} | {np.median(ms):.2f} | {np.percentile(ms, 90):.2f} |")
    target = np.median(rows[0][1])
    print()
    print(f"target <= 15 ms per frame: {'met' if target <= 15.0 else 'NOT met'} (median {target:.2f} ms)")


if __name__ == "__main__":
    main()
