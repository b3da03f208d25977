"""Image features of expert demonstrations from rendered ultrasound images, without ROS.

What the perception nodes compute, called directly on their cores: the simulator's renderer
(`us_sim_bridge.ultrasound_renderer.UltrasoundRenderer`, default `RenderParams`, tissue and noise
seeded by the scenario as `SimWorld.reset` does) images the probe pressed in by the indentation of
the contact force ``FORCE_N`` (the sim's contact model); the committed U-Net
(`us_perception.segmenter.Segmenter`, one torch thread) segments it, components under
``MIN_AREA_PX`` are removed (the segmentation node's default), `us_perception.features.mask_features`
gives area and centroid; the Karamalis confidence map (`ConfidenceMapper`, the confidence node's
defaults: fast mode, full resolution, one thread) gives the scale-free confidence moment
(`confidence_moment(...).moment_normalised`, eq. 24).

Rendering costs about 60 ms a frame (the confidence map is most of it), so only the frames the
study uses are rendered: every ``stride``-th sample of the 30 Hz demonstration (10 Hz, the
observation rate). A frame where the U-Net finds nothing gives zeros and ``visible`` False, as
the segmentation node publishes it (a dropout).

Units of `FEATURE_NAMES`: mm^2, mm, mm, unitless.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from us_common.geometry import Pose
from us_sim_bridge.contact_model import indentation_for_force
from us_sim_bridge.expert import Demonstration, demonstrate_scenarios
from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.scenario import Scenario, generate_scenarios, scenario_seed
from us_sim_bridge.ultrasound_renderer import RenderParams, UltrasoundRenderer

FEATURE_NAMES = ("area_mm2", "lateral_mm", "depth_mm", "confidence_moment_normalised")
FORCE_N = 5.0  # contact force whose indentation the probe is rendered at (N)
MIN_AREA_PX = 20  # the segmentation node's default min_area_px


@dataclass(frozen=True)
class RenderedFeatures:
    """Features of the rendered frames of one demonstration.

    ``index`` (K,) the demonstration samples rendered; ``features`` (K, 4) in `FEATURE_NAMES`
    units (zeros but the moment where the U-Net finds no seroma); ``visible`` (K,) the U-Net found
    one; ``true_features`` (K, 3) the perfect segmentation's area, lateral, depth (mm^2, mm, mm).
    """

    name: str
    index: np.ndarray
    features: np.ndarray
    visible: np.ndarray
    true_features: np.ndarray


class FramePerception:
    """The segmentation and confidence nodes' cores: a uint8 B-mode image -> the four features."""

    def __init__(self, plane: ImagePlane = ImagePlane()) -> None:
        from us_perception.confidence.mapper import ConfidenceMapper
        from us_perception.segmenter import Segmenter

        self.plane = plane
        self.segmenter = Segmenter(threads=1)
        self.mapper = ConfidenceMapper(threads=1)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, bool]:
        """([area mm^2, lateral mm, depth mm, moment_normalised], visible) of one image."""
        from us_perception.confidence_moment import confidence_moment
        from us_perception.features import mask_features
        from us_perception.segmenter import remove_small_components

        mask = remove_small_components(self.segmenter(image), MIN_AREA_PX)
        found = mask_features(mask, self.plane.pixel_spacing_m)
        moment = confidence_moment(self.mapper(image)).moment_normalised
        values = np.array([found.area_m2 * 1e6, found.centroid_lateral_m * 1e3, found.centroid_depth_m * 1e3, moment])
        return values, bool(found.visible)


def render_demonstration(scenario: Scenario, demo: Demonstration, stride: int, perception: FramePerception,
                         render: RenderParams = RenderParams()) -> RenderedFeatures:
    """Render every ``stride``-th sample of ``demo`` and run the perception on it.

    Args:
        scenario: the demonstration's scenario (seeds the tissue and the image noise).
        demo: the expert demonstration (probe poses on the surface, phantom frame).
        stride: render samples 0, stride, 2 stride, ... (3 = 10 Hz of the 30 Hz stream).
        perception: the segmentation + confidence cores.
        render: the render parameters.

    Returns:
        The rendered features.
    """
    seed = scenario_seed(scenario)
    renderer = UltrasoundRenderer(render, perception.plane, seed)
    rng = np.random.default_rng([seed, 1])
    phantom = scenario.phantom()
    press = indentation_for_force(FORCE_N)
    index = np.arange(0, demo.times_s.size, stride)
    features, visible = np.empty((index.size, 4)), np.empty(index.size, dtype=bool)
    for row, j in enumerate(index):
        rotation = demo.probe_rotations_phantom[j]
        pose = Pose(demo.probe_positions_phantom_m[j] + rotation[:, 2] * press, rotation)
        features[row], visible[row] = perception(renderer.render(phantom, pose, rng).image)
    true = demo.features[index, :3] * np.array([1e6, 1e3, 1e3])
    return RenderedFeatures(demo.name, index, features, visible, true)


_WORKER: dict[str, Any] = {}


def render_task(task: tuple[int, int, int, str, tuple[int, ...], int]) -> list[RenderedFeatures]:
    """Worker entry (picklable): render demonstrations ``indices`` of a seeded set.

    Args:
        task: (count, scenario seed, expert seed, name prefix, indices, stride): the set is
            `generate_scenarios(count, scenario_seed, prefix)` demonstrated with the expert seed
            (as `study.data.make_demos`); the process keeps its perception cores between tasks.

    Returns:
        One `RenderedFeatures` per index.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    count, scenario_seed_value, expert_seed, prefix, indices, stride = task
    if "perception" not in _WORKER:
        _WORKER["perception"] = FramePerception()
    key = (count, scenario_seed_value, expert_seed, prefix)
    if _WORKER.get("key") != key:
        scenarios = generate_scenarios(count, scenario_seed_value, prefix=prefix)
        _WORKER["key"], _WORKER["set"] = key, (scenarios, demonstrate_scenarios(scenarios, expert_seed))
    scenarios, demos = _WORKER["set"]
    return [render_demonstration(scenarios[i], demos[i], stride, _WORKER["perception"]) for i in indices]
