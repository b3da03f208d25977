"""The autonomous scan in one process, without ROS: for tuning the navigator and for tests.

`ClosedLoop.run(scenario, method)` wires, as the node graph does:

- the PyBullet rig (`us_sim_bridge.world.SimWorld`): physics at 500 Hz;
- the admittance controller core (`us_admittance.controller.AdmittanceController`) at 250 Hz:
  ``hold`` while the contact force settles to the set force, then ``tracking`` towards the
  navigator's target (given every control cycle, as the node republishes it);
- perception at 30 Hz, stamped with the image's sim time, either
  *geometric* (fast, default): the perfect segmentation of `Phantom.section` and a confidence map
  made from the renderer's per-column acoustic coupling (C = coupling(column) x a depth decay), or
  *rendered*: the simulated ultrasound image -> `us_perception.Segmenter` (U-Net) ->
  `mask_features`, and the Karamalis confidence map (`ConfidenceMapper`) -> `confidence_moment`;
  the contact at the edges of the array (`us_perception.contact`) from the coupling (geometric)
  or the image's near field (rendered), as the confidence node publishes it;
- the navigation core (`us_promp_core.navigation`: `PrompNavigator` or `VisualServo`), stepped
  at every image.

A `GelGap` removes the coupling on one side of the array for a stretch of scan time (a poor image
the navigator must hold through). The outcome is judged from the simulator's ground truth when the
navigator ends (`Trial`): success = the navigator says centred, the seroma centre within 3 mm of
the image's centre line laterally and of the image plane in elevation, visible, the contact force
within 2 N of the set force, the force limit never reached, within 60 s of scan time.

Training data for the harness (`expert_training_set`): the kinematic expert of
`us_sim_bridge.expert` on generated scenarios, with exactly the columns of
`us_demonstrations.dataset` (DIM_NAMES): area, centroid lateral, centroid depth (perfect
segmentation), the scale-free confidence moment of the geometric confidence map at the pressed
probe, and the probe motion in the start probe frame; mirrored onto one elevation side
(`canonical_side`) for the navigator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from us_admittance.controller import AdmittanceController
from us_admittance.kinematics import PandaProbeKinematics
from us_admittance.params import AdmittanceParams
from us_common.geometry import Pose
from us_common.robot_description import panda_probe_urdf_path
from us_perception.confidence_moment import confidence_moment
from us_perception.contact import contact_extent, image_contact
from us_promp_core import IntervalIProMP, IProMP
from us_promp_core.navigation import (Confidence, Features, NavigatorConfig, ProbeState, PrompNavigator, ScanMachine,
                                      ScanState, ServoConfig, VisualServo, canonical_side)
from us_sim_bridge.contact_model import indentation_for_force
from us_sim_bridge.expert import demonstrate_scenarios
from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.phantom import Phantom
from us_sim_bridge.scenario import Scenario
from us_sim_bridge.ultrasound_renderer import RenderParams, column_indentation, coupling_from_indentation
from us_sim_bridge.world import SimWorld

DIM_NAMES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "confidence_moment_normalised",
             "dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad")
OBSERVED_DIMS = (0, 1, 2, 3)
METHODS = ("iprompt", "interval", "servo")
IMAGE_RATE_HZ = 30.0
DEPTH_DECAY = 1.0  # geometric confidence: C = coupling * exp(-DEPTH_DECAY * depth / image depth)
LATERAL_TOLERANCE_M = 3e-3
ELEVATION_TOLERANCE_M = 3e-3
FORCE_TOLERANCE_N = 2.0


# ---------------------------------------------------------------------- perception
def geometric_confidence(coupling: np.ndarray, height_px: int) -> np.ndarray:
    """A confidence map (H, W) from per-column coupling: coupling x a decay with depth."""
    depth = np.exp(-DEPTH_DECAY * np.linspace(0.0, 1.0, height_px))
    return depth[:, None] * np.asarray(coupling)[None, :]


def column_coupling(phantom: Phantom, probe_in_phantom: Pose, plane: ImagePlane,
                    render: RenderParams = RenderParams()) -> np.ndarray:
    """The renderer's acoustic coupling of each image column (W,), in [0, 1]."""
    return coupling_from_indentation(column_indentation(phantom, probe_in_phantom, plane), render)


@dataclass(frozen=True)
class GelGap:
    """No coupling on one side of the array during [start_s, end_s] of scan time.

    Attributes:
        start_s, end_s: the stretch (s since the navigator started).
        side: -1 the left half (-x), +1 the right half (+x).
        fraction: the share of the columns on that side that lose coupling.
    """

    start_s: float
    end_s: float
    side: int = -1
    fraction: float = 0.5

    def mask(self, width_px: int) -> np.ndarray:
        """Coupling factor per column (W,): 0 in the gap, 1 elsewhere."""
        n = int(round(self.fraction * width_px))
        factor = np.ones(width_px)
        if self.side < 0:
            factor[:n] = 0.0
        else:
            factor[width_px - n:] = 0.0
        return factor


class GeometricPerception:
    """Perfect segmentation and the coupling-based confidence map (fast)."""

    def __init__(self, plane: ImagePlane = ImagePlane()) -> None:
        self.plane = plane

    def __call__(self, world: SimWorld, gap: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(features [area, lateral, depth, visible], confidence [moment, normalised, mean, uncoupled left, right])."""
        probe = world.probe_pose_in_phantom()
        features = world.phantom.section(probe, self.plane).as_array()
        coupling = column_coupling(world.phantom, probe, self.plane)
        if gap is not None:
            coupling = coupling * gap
            if features[3] > 0 and not _seroma_coupled(features, gap, self.plane):
                features = np.zeros(4)
        moment = confidence_moment(geometric_confidence(coupling, self.plane.height_px)).as_array()
        return features, np.concatenate([moment, contact_extent(coupling).as_array()])


def _seroma_coupled(features: np.ndarray, gap: np.ndarray, plane: ImagePlane) -> bool:
    column = int(np.clip((features[1] / plane.col_spacing_m) + plane.width_px / 2.0, 0, plane.width_px - 1))
    return bool(gap[column] > 0)


class RenderedPerception:
    """The simulated image through the U-Net and the Karamalis confidence map (as the nodes run)."""

    def __init__(self, plane: ImagePlane = ImagePlane()) -> None:
        from us_perception.confidence.mapper import ConfidenceMapper
        from us_perception.features import mask_features
        from us_perception.segmenter import Segmenter

        self.plane = plane
        self.segmenter = Segmenter(threads=1)
        self.mapper = ConfidenceMapper(threads=1)
        self._features = mask_features

    def __call__(self, world: SimWorld, gap: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(features [area, lateral, depth, visible], confidence [moment, normalised, mean, uncoupled left, right])."""
        coupling = None
        if gap is not None:
            coupling = column_coupling(world.phantom, world.probe_pose_in_phantom(), self.plane) * gap
        image = world.render(coupling=coupling).image
        features = self._features(self.segmenter(image), self.plane.pixel_spacing_m).as_array()
        return features, np.concatenate([confidence_moment(self.mapper(image)).as_array(),
                                         image_contact(image).as_array()])


# ---------------------------------------------------------------------- training data
def expert_training_set(scenarios: list[Scenario], seed: int, canonical: bool = True,
                        plane: ImagePlane = ImagePlane(), force_n: float = 5.0
                        ) -> tuple[list[np.ndarray], np.ndarray]:
    """Training arrays (T_i, 10) with the columns DIM_NAMES from the kinematic expert, and durations (s).

    Args:
        scenarios: the placements demonstrated.
        seed: the expert's seed.
        canonical: mirror each demonstration onto the +elevation side (`canonical_side`).
        plane: the image geometry.
        force_n: the contact force whose indentation the confidence map is computed at.

    Returns:
        (arrays, durations).
    """
    press = indentation_for_force(force_n)
    arrays, durations = [], []
    for scenario, demo in zip(scenarios, demonstrate_scenarios(scenarios, seed)):
        phantom = scenario.phantom()
        moments = []
        for p, r in zip(demo.probe_positions_phantom_m, demo.probe_rotations_phantom):
            pressed = Pose(p + r[:, 2] * press, r)
            coupling = column_coupling(phantom, pressed, plane)
            moments.append(confidence_moment(geometric_confidence(coupling, plane.height_px)).moment_normalised)
        arrays.append(np.column_stack([demo.features[:, :3], moments, demo.motion]))
        durations.append(demo.duration_s)
    if canonical:
        arrays = canonical_side(arrays, DIM_NAMES)
    return arrays, np.array(durations)


def fit_models(arrays: list[np.ndarray], durations: np.ndarray) -> dict[str, IProMP | IntervalIProMP]:
    """Both models fitted with the library defaults: {"iprompt": IProMP, "interval": IntervalIProMP}."""
    return {name: cls().fit(arrays, OBSERVED_DIMS, dim_names=DIM_NAMES, durations=durations)
            for name, cls in (("iprompt", IProMP), ("interval", IntervalIProMP))}


# ---------------------------------------------------------------------- the loop
@dataclass
class Trial:
    """One scan's outcome and record (SI units; ``*_mm`` in millimetres)."""

    scenario: str
    method: str
    success: bool
    reason: str
    navigator_state: str
    duration_s: float
    peak_force_n: float
    final_force_n: float
    final_lateral_mm: float
    final_elevation_mm: float
    visible: bool
    path_length_mm: float
    force_limit_hit: bool
    side: float = 0.0
    compute_p95_ms: float = 0.0  # the navigator's conditioning time per conditioned image, 95th percentile (wall)
    record: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def summary(self) -> dict:
        """The trial without its record (JSON-ready)."""
        return {k: v for k, v in self.__dict__.items() if k != "record"}


@dataclass(frozen=True)
class LoopConfig:
    """Timing and limits of the closed loop (s, N)."""

    settle_s: float = 1.0  # hold before the scan starts (the force ramps to the set force)
    time_limit_s: float = 60.0
    after_s: float = 0.0  # keep running (hold) after the navigator ends
    perception_delay_s: float = 0.0  # features reach the navigator this long after the image


class ClosedLoop:
    """Simulator + admittance controller + perception + navigation core (module docstring).

    Args:
        perception: `GeometricPerception()` (default) or `RenderedPerception()`.
        config: timing.
        admittance: controller parameters (mode is set by the loop).
    """

    def __init__(self, perception: Callable | None = None, config: LoopConfig = LoopConfig(),
                 admittance: AdmittanceParams = AdmittanceParams()) -> None:
        self.world = SimWorld()
        self.kinematics = PandaProbeKinematics(panda_probe_urdf_path())
        self.perception = perception or GeometricPerception(self.world.config.plane)
        self.config = config
        self.admittance = admittance

    def close(self) -> None:
        """Release the simulator."""
        self.world.close()

    def __enter__(self) -> ClosedLoop:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, scenario: Scenario, navigator: ScanMachine, method: str = "", gaps: tuple[GelGap, ...] = ()
            ) -> Trial:
        """One scan of ``scenario`` with ``navigator``; returns its `Trial`."""
        world, cfg = self.world, self.config
        world.reset(scenario)
        controller = AdmittanceController(self.admittance.with_values(mode="hold"), self.kinematics)
        steps = int(round(self.admittance.dt / world.dt))
        image_every = max(1, int(round(1.0 / (IMAGE_RATE_HZ * self.admittance.dt))))
        names = list(world.joint_names)
        rec: dict[str, list] = {k: [] for k in ("t", "position", "force", "features", "alpha", "stage", "target")}
        peak = 0.0
        cycle = 0
        started: float | None = None
        pending: list[tuple[float, np.ndarray, np.ndarray]] = []
        out = None
        last_nav = None
        latencies = []
        conditioned = 0.0
        while True:
            t = world.time_s
            controller.set_joint_state(names, world.joint_positions(), t)
            controller.set_wrench(world.wrench_probe(), "probe", t)
            probe = world.probe_pose_world()
            navigator.observe_probe(ProbeState(t, probe))
            if cycle % image_every == 0:
                scan_t = 0.0 if started is None else t - started
                gap = None
                for g in gaps:
                    if started is not None and g.start_s <= scan_t <= g.end_s:
                        gap = g.mask(world.config.plane.width_px)
                features, confidence = self.perception(world, gap)
                pending.append((t, features, confidence))
            while pending and pending[0][0] + cfg.perception_delay_s <= t + 1e-9:
                stamp, features, confidence = pending.pop(0)
                navigator.observe_features(Features(stamp, features[0], features[1], features[2], features[3] > 0.5))
                navigator.observe_confidence(Confidence(stamp, *confidence[1:5]))
                if started is not None:
                    last_nav = navigator.step(t)
                    observations = last_nav.diagnostics.get("observations", 0.0)
                    if observations > conditioned:  # a new conditioning: its time, once
                        conditioned = observations
                        latencies.append(last_nav.diagnostics["compute_s"])
            if started is None and t >= cfg.settle_s:
                controller.set_mode("tracking")
                why = navigator.start(t)
                if why is not None:
                    raise RuntimeError(f"the navigator did not start: {why}")
                started = t
                last_nav = navigator.step(t)
            if last_nav is not None and last_nav.target is not None:
                navigator.observe_fault(out.fault.value if out is not None else "")
                target = last_nav.target
                controller.set_target(target.position, target.quaternion(), "world", t)
            out = controller.step(t)
            if np.isfinite(out.force_norm_n):
                peak = max(peak, out.force_norm_n) if started is not None else peak
            if started is not None and cycle % image_every == 0:
                rec["t"].append(t - started)
                rec["position"].append(probe.position)
                rec["force"].append(world.contact().normal_force_n)
                rec["features"].append(features)
                rec["alpha"].append(float(np.mean(last_nav.alpha)) if last_nav.alpha.size else np.nan)
                rec["stage"].append(last_nav.stage)
                rec["target"].append(last_nav.target.position)
            if started is not None and last_nav is not None:
                if out.fault.value != "none":
                    navigator.observe_fault(out.fault.value)
                if navigator.state.final or t - started > cfg.time_limit_s:
                    navigator.stop(t)
                    last_nav = navigator.step(t)
                    break
            for _ in range(steps):
                world.step(out.qdot)
            cycle += 1
        rec["compute_s"] = latencies  # the navigator's conditioning time of each conditioned image (wall, s)
        return self._judge(scenario, method, navigator, last_nav, controller, t - started, peak, rec, latencies)

    def _judge(self, scenario, method, navigator, nav_out, controller, duration, peak, rec, latencies) -> Trial:
        world = self.world
        seroma = world.probe_pose_world().inverse_transform_point(world.phantom.seroma_center_world)
        section = world.phantom.section(world.probe_pose_in_phantom(), world.config.plane)
        force = world.contact().normal_force_n
        positions = np.array(rec["position"])
        length = float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1))) if len(positions) > 1 else 0.0
        limit_hit = controller.faults.fault.value == "force_limit" or peak > self.admittance.hard_force_limit_n
        centred = nav_out.state is ScanState.CENTRED
        success = bool(centred and abs(seroma[0]) <= LATERAL_TOLERANCE_M and abs(seroma[1]) <= ELEVATION_TOLERANCE_M
                       and section.visible and abs(force - self.admittance.desired_force_n) <= FORCE_TOLERANCE_N
                       and not limit_hit and duration <= self.config.time_limit_s)
        if centred and not success:
            reason = "centred_off_target"
        else:
            reason = nav_out.reason.value if not centred else "none"
        return Trial(scenario.name, method, success, reason, nav_out.state.value, float(duration), float(peak),
                     float(force), float(seroma[0] * 1e3), float(seroma[1] * 1e3), bool(section.visible),
                     length * 1e3, bool(limit_hit), float(nav_out.diagnostics.get("side", 0.0)),
                     float(np.percentile(latencies, 95) * 1e3) if latencies else 0.0,
                     {k: np.array(v) for k, v in rec.items()})


def make_navigator(method: str, models: dict, config: NavigatorConfig = NavigatorConfig(),
                   servo: ServoConfig = ServoConfig()) -> ScanMachine:
    """A fresh navigation core for ``method`` ("iprompt", "interval" or "servo")."""
    if method == "servo":
        return VisualServo(servo)
    if method not in models:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
    return PrompNavigator(models[method], config)


def success_rate(trials: list[Trial]) -> float:
    """The fraction of successful trials."""
    return float(np.mean([t.success for t in trials])) if trials else math.nan


def mirrored(scenario: Scenario) -> Scenario:
    """The scenario with its seroma reflected through the start image plane (same images, opposite elevation).

    Raises:
        ValueError: the mirrored seroma does not fit the breast (it reaches below the base).
    """
    phantom = scenario.phantom()
    start = phantom.probe_pose(scenario.probe_start.polar_rad, scenario.probe_start.azimuth_rad,
                               scenario.probe_start.roll_rad)
    normal = start.rotation[:, 1]  # the image plane's normal; the plane holds the breast centre
    centre = np.asarray(scenario.seroma_center_m)
    reflected = centre - 2.0 * float(centre @ normal) * normal
    Phantom(phantom.base_center_world, phantom.yaw_rad, phantom.radius_m, reflected, phantom.seroma_radius_m)
    return Scenario(f"{scenario.name}_mirrored", scenario.breast_center_xy_m, scenario.breast_yaw_rad,
                    scenario.breast_radius_m, tuple(float(v) for v in reflected), scenario.seroma_radius_m,
                    scenario.probe_start)
