"""A labelled training set rendered by the simulator (`us_sim_bridge.ultrasound_renderer`).

For each scenario (breast, seroma, probe start; drawn with `us_sim_bridge.scenario` or read from a
scenario file) the set holds ``poses_per_scenario`` frames from one tissue realisation and one
randomised set of acoustic / display parameters (gain, dynamic range, electronic noise,
attenuation and TGC, PSF size, tissue heterogeneity, debris in the fluid, wall brightness, edge
shadows). The probe poses (phantom frame) are drawn:

- some at the scenario's start pose (the seroma partly visible);
- most on the surface around the centred pose (the standard plane), a great-circle step in a
  random direction of up to ``near_arc_m``, any roll; some farther, up to ``far_arc_m``, where the
  seroma often leaves the image (seroma-free frames);
- pressed in by a random indentation; a shallow one leaves the array partly uncoupled on the
  curved breast (dark columns, no mask there), and some frames add a gel gap (an uncoupled run of
  columns at one edge).

The label is the renderer's ground-truth mask (seroma pixels in coupled columns). Each scenario is
its own group, so a train / held-out split never shares a scenario.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
from tqdm import tqdm
from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.phantom import Phantom, Pose
from us_sim_bridge.scenario import Scenario, generate_scenarios, load_scenarios
from us_sim_bridge.ultrasound_renderer import (RenderParams, UltrasoundRenderer, column_indentation,
                                               coupling_from_indentation)

from .busi_dataset import LabelledImage


@dataclass(frozen=True)
class SimDataSpec:
    """What to render (counts, seed) and the ranges the randomisation draws from (SI units, rad).

    scenario_file: render these scenarios instead of drawing ``scenario_count`` with ``seed``.
    start_fraction / far_fraction: shares of poses at the scenario start / far from the seroma.
    indentation_m: range of the face's press-in; shallow_fraction of frames use ``shallow_m``.
    gel_gap_fraction: share of frames with an uncoupled run of ``gel_gap_columns`` (fraction of
    the width) at one edge.
    """

    scenario_count: int = 200
    poses_per_scenario: int = 16
    seed: int = 1000
    scenario_file: Path | None = None
    start_fraction: float = 0.15
    far_fraction: float = 0.15
    near_arc_m: float = 0.022
    far_arc_m: float = 0.040
    indentation_m: tuple[float, float] = (0.5e-3, 4.0e-3)
    shallow_fraction: float = 0.2
    shallow_m: tuple[float, float] = (-0.8e-3, 0.5e-3)
    gel_gap_fraction: float = 0.1
    gel_gap_columns: tuple[float, float] = (0.1, 0.45)
    max_polar_rad: float = math.radians(75.0)

    def __post_init__(self) -> None:
        if self.scenario_file is None and self.scenario_count < 1:
            raise ValueError(f"scenario_count must be >= 1, got {self.scenario_count}")
        if self.poses_per_scenario < 1:
            raise ValueError(f"poses_per_scenario must be >= 1, got {self.poses_per_scenario}")
        if self.start_fraction + self.far_fraction > 1.0:
            raise ValueError("start_fraction + far_fraction must not exceed 1")

    def describe(self) -> dict[str, Any]:
        """The facts a model card records."""
        scenarios = (f"file {self.scenario_file}" if self.scenario_file is not None
                     else f"{self.scenario_count} drawn with seed {self.seed}")
        return {
            "scenarios": scenarios,
            "poses per scenario": self.poses_per_scenario,
            "poses": (f"{self.start_fraction:.0%} at the start pose, {self.far_fraction:.0%} up to "
                      f"{self.far_arc_m * 1e3:.0f} mm from the centred pose, the rest up to "
                      f"{self.near_arc_m * 1e3:.0f} mm; any roll"),
            "contact": (f"indentation {self.indentation_m[0] * 1e3:.1f}..{self.indentation_m[1] * 1e3:.1f} mm, "
                        f"{self.shallow_fraction:.0%} shallow "
                        f"({self.shallow_m[0] * 1e3:.1f}..{self.shallow_m[1] * 1e3:.1f} mm, "
                        f"partial contact), {self.gel_gap_fraction:.0%} with an edge gel gap"),
            "render parameters": "per scenario: " + ", ".join(f"{k} {v[0]}..{v[1]}" for k, v in PARAM_RANGES.items()),
        }


# RenderParams fields randomised per scenario: (low, high), drawn uniformly.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "gain_db": (-8.0, 8.0),
    "dynamic_range_db": (45.0, 65.0),
    "noise_amplitude": (0.005, 0.08),
    "attenuation_db_cm_mhz": (0.2, 0.6),
    "tgc_fraction": (0.5, 1.0),
    "frequency_mhz": (6.0, 10.0),
    "heterogeneity": (0.15, 0.5),
    "seroma_echogenicity": (0.0, 0.15),
    "wall_reflectivity": (1.0, 4.0),
    "edge_shadow": (0.2, 0.9),
}
PSF_SCALE = (0.8, 1.3)  # factor on both PSF widths


def random_render_params(rng: np.random.Generator, base: RenderParams = RenderParams()) -> RenderParams:
    """``base`` with the `PARAM_RANGES` fields and the PSF size drawn at random.

    Args:
        rng: the random generator.
        base: the parameters the draw starts from.

    Returns:
        The drawn render parameters (half of them with an anechoic seroma).
    """
    values = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in PARAM_RANGES.items()}
    if rng.uniform() < 0.5:
        values["seroma_echogenicity"] = 0.0  # half the seromas are clean anechoic fluid
    psf = float(rng.uniform(*PSF_SCALE))
    values["psf_sigma_axial_m"] = base.psf_sigma_axial_m * psf
    values["psf_sigma_lateral_m"] = base.psf_sigma_lateral_m * psf
    return replace(base, **values)


def surface_step(polar_rad: float, azimuth_rad: float, heading_rad: float, arc_rad: float) -> tuple[float, float]:
    """(polar, azimuth) reached from a point of the unit sphere by a great-circle arc along a heading.

    Args:
        polar_rad: the start's polar angle from +z (rad).
        azimuth_rad: the start's azimuth about z (rad).
        heading_rad: the heading in the tangent plane, from the direction of increasing polar angle
            towards increasing azimuth (rad).
        arc_rad: the arc length on the unit sphere (rad).

    Returns:
        (polar, azimuth) of the end point (rad).
    """
    n = np.array([math.sin(polar_rad) * math.cos(azimuth_rad), math.sin(polar_rad) * math.sin(azimuth_rad),
                  math.cos(polar_rad)])
    e_polar = np.array([math.cos(polar_rad) * math.cos(azimuth_rad),
                        math.cos(polar_rad) * math.sin(azimuth_rad), -math.sin(polar_rad)])
    e_azimuth = np.cross(n, e_polar)
    tangent = math.cos(heading_rad) * e_polar + math.sin(heading_rad) * e_azimuth
    d = math.cos(arc_rad) * n + math.sin(arc_rad) * tangent
    return float(math.acos(np.clip(d[2], -1.0, 1.0))), float(math.atan2(d[1], d[0]))


def random_pose(phantom: Phantom, scenario: Scenario, spec: SimDataSpec, rng: np.random.Generator) -> Pose:
    """One probe pose (probe frame in the phantom frame) drawn as the module docstring says.

    Args:
        phantom: the scenario's phantom.
        scenario: the scenario (its probe start).
        spec: the fractions and ranges of the draw (m, rad).
        rng: the random generator.

    Returns:
        The probe pose in the phantom frame.
    """
    u = rng.uniform()
    shallow = rng.uniform() < spec.shallow_fraction
    indentation = float(rng.uniform(*(spec.shallow_m if shallow else spec.indentation_m)))
    if u < spec.start_fraction:
        s = scenario.probe_start
        return phantom.probe_pose(s.polar_rad, s.azimuth_rad, s.roll_rad, indentation)
    max_arc = spec.far_arc_m if u < spec.start_fraction + spec.far_fraction else spec.near_arc_m
    polar, azimuth = phantom.centred_probe_angles()
    arc = max_arc * math.sqrt(rng.uniform()) / phantom.radius_m  # uniform over the disc of radius max_arc
    polar, azimuth = surface_step(polar, azimuth, rng.uniform(-math.pi, math.pi), arc)
    polar = min(polar, spec.max_polar_rad)
    return phantom.probe_pose(polar, azimuth, float(rng.uniform(-math.pi, math.pi)), indentation)


def gel_gap(width_px: int, rng: np.random.Generator, columns: tuple[float, float]) -> np.ndarray:
    """Per-column coupling factor (W,): 0 over a run of columns at a random edge, a smooth ramp to 1.

    Args:
        width_px: the image width W (columns).
        rng: the random generator.
        columns: (low, high) fraction of the width the gap covers.

    Returns:
        The coupling factor per column (W,), in [0, 1].
    """
    run = rng.uniform(*columns) * width_px
    ramp = max(2.0, 0.03 * width_px)
    c = np.arange(width_px, dtype=float)
    if rng.uniform() < 0.5:
        c = c[::-1]
    u = np.clip((c - run) / ramp, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def render_scenario(scenario: Scenario, spec: SimDataSpec, rng: np.random.Generator,
                    plane: ImagePlane = ImagePlane()) -> list[LabelledImage]:
    """The ``poses_per_scenario`` labelled frames of one scenario.

    Args:
        scenario: the scenario.
        spec: the pose and gel-gap draws.
        rng: the random generator (render parameters, poses, noise).
        plane: the image plane.

    Returns:
        The labelled frames, grouped by the scenario's name.
    """
    phantom = scenario.phantom()
    renderer = UltrasoundRenderer(random_render_params(rng), plane, tissue_seed=int(rng.integers(2**31)))
    out = []
    for k in range(spec.poses_per_scenario):
        pose = random_pose(phantom, scenario, spec, rng)
        coupling = None
        if rng.uniform() < spec.gel_gap_fraction:
            contact = coupling_from_indentation(column_indentation(phantom, pose, plane), renderer.params)
            coupling = contact * gel_gap(plane.width_px, rng, spec.gel_gap_columns)
        frame = renderer.render(phantom, pose, rng, coupling)
        out.append(LabelledImage(f"{scenario.name}_p{k:03d}", frame.image, frame.mask, scenario.name))
    return out


def render_samples(spec: SimDataSpec, progress: bool = True,
                   log: Callable[[str], Any] = print) -> list[LabelledImage]:
    """Render the whole set (deterministic for a given spec).

    Args:
        spec: the scenarios (a file or a count and seed) and the pose draws.
        progress: show a progress bar.
        log: prints the summary line.

    Returns:
        The labelled frames of every scenario.
    """
    if spec.scenario_file is not None:
        scenarios = load_scenarios(spec.scenario_file)
    else:
        scenarios = generate_scenarios(spec.scenario_count, spec.seed, prefix=f"d{spec.seed}_")
    rng = np.random.default_rng([spec.seed, 0x5E6])
    samples: list[LabelledImage] = []
    for scenario in tqdm(scenarios, desc="rendering", unit="scenario", disable=not progress, leave=False):
        samples += render_scenario(scenario, spec, rng)
    n_empty = sum(not s.mask.any() for s in samples)
    log(f"rendered {len(samples)} frames of {len(scenarios)} scenarios ({n_empty} without seroma)")
    return samples
