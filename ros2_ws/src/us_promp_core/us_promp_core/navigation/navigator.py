"""The iProMP navigator: from live image features to the next probe target (ROS-free core of promp_navigator).

One scan (`ScanMachine` gives the states, the quality gate and the safety rules):

1. *exploring* (`elevation.ElevationProbe`): a short elevation excursion, +delta and -delta about
   the start, whose area response fixes the side of the image plane the seroma is on (the mirror
   ambiguity the features alone cannot resolve); the probe returns to the start;
2. *following*: the path clock t runs (paused while the image is not good, slowed while the probe
   lags the prediction); at each new image (10 Hz at most) the model is conditioned on the
   features [area, centroid lateral, centroid depth, confidence moment] at t with the duration
   estimated online (`phase.PhaseTracker`); the predicted motion (start probe frame), mirrored for
   the -y side, becomes the predicted path in world through the start pose; the target is the
   predicted pose ``lookahead_s`` ahead on it, with the probe's own beam axis (``beam_from_probe``);
   While following, two guards keep the seroma in the image: the target's lateral offset from the
   probe (probe x) stays within ``lateral_guard_m`` of the seroma centroid's lateral offset (the
   image shift of the centroid equals the lateral probe motion, so a target further off would
   move the seroma towards the image edge), and the pose of the largest section seen is kept:
   once the area falls below ``area_drop`` of that largest (the image plane has passed the
   seroma centre in elevation) or the seroma is out of sight for ``unseen_s``, following ends
   (closing starts from the pose of the largest section seen in the scan, exploring included: a
   seroma far out of the start plane is seen only at the excursion towards it);
3. *settling*: once the phase reaches 1 the target is the path's end, until the probe is there
   (``arrive_tolerance_m``) or ``settle_timeout_s`` has passed; closing starts there, or from the
   largest section seen when the one in view is below ``area_drop`` of it (or none is);
4. *closing* (`closing.ImageClosing`): the image finishes: lateral by the centroid, elevation by
   the peak of the section area (a parabola through three measurements), from the path end, or
   from the pose of the largest section if following ended on a falling area. Centred when the
   image says so; the closing's rounds used up: the prediction is exhausted.

The model is any `IProMP` / `IntervalIProMP` fitted on the us_demonstrations arrays (dims by name,
`dims.ModelLayout`), side-canonical (`elevation.canonical_side`) for the elevation to be predicted.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from us_common.geometry import Pose

from ..conditionable import ConditionableModel
from .dims import ModelLayout, motion_path_rows, motion_to_pose, pose_to_motion
from .closing import ClosingConfig, ImageClosing
from .motion_view import OBSERVED_MOTION_NAMES, observing_motion
from .elevation import ElevationProbe, ElevationProbeConfig, ProbeStage
from .phase import PhaseConfig, PhaseTracker
from .scan_machine import Features, MachineConfig, Plan, ScanMachine


@dataclass(frozen=True)
class NavigatorConfig:
    """Settings of the iProMP navigator (s, m).

    Attributes:
        machine: the shared state-machine rules.
        phase: online phase / duration tracking.
        explore: the exploratory elevation motion.
        explore_elevation: False skips the exploration (side +1: the canonical model as is).
        condition_on_motion: condition on the executed probe motion as well as on the features
            (`motion_view`); False (default): on the features only (the paper's method; conditioning
            on the executed motion feeds the tracking lag back into the prediction).
        relative_noise: observation-noise variance of each feature = this x its variance over the
            demonstrations (perception noise and the model's own misfit).
        relative_motion_noise: the same for the executed-motion dims.
        lookahead_s: the target is this far ahead (path time) on the predicted path.
        path_points: points of the published predicted path.
        lag_slowdown_m: the path clock slows from full speed when the probe lags the predicted
            pose by the first distance (in the probe's x-y plane; the beam axis is force regulated)
            to ``min_clock_rate`` at the second.
        min_clock_rate: the slowest the path clock runs while following (never stalls: a probe that
            cannot reach the prediction still gets to its end and the closing stage).
        lateral_guard_m: the target's lateral offset from the probe stays within this of the
            centroid's lateral offset while following (keeps the seroma in the image).
        area_drop: following ends once the area falls below this fraction of the largest seen.
        unseen_s: following ends once the seroma is out of sight this long.
        arrive_tolerance_m: the probe is at the path end within this (start-frame x-y).
        settle_timeout_s: settling ends after this long even if the probe is not at the path end.
        closing: the image-based closing stage (where centred is decided).
    """

    machine: MachineConfig = MachineConfig()
    phase: PhaseConfig = PhaseConfig()
    explore: ElevationProbeConfig = ElevationProbeConfig()
    explore_elevation: bool = True
    condition_on_motion: bool = False
    relative_noise: float = 1e-2
    relative_motion_noise: float = 1e-1
    lookahead_s: float = 0.3
    path_points: int = 50
    lag_slowdown_m: tuple[float, float] = (0.002, 0.005)
    min_clock_rate: float = 0.2
    lateral_guard_m: float = 3.0e-3
    beam_from_probe: bool = True
    area_drop: float = 0.6
    unseen_s: float = 0.3
    arrive_tolerance_m: float = 1.0e-3
    settle_timeout_s: float = 1.5
    closing: ClosingConfig = ClosingConfig()

    def __post_init__(self) -> None:
        lo, hi = self.lag_slowdown_m
        if not (self.relative_noise > 0 and self.lookahead_s >= 0 and self.path_points >= 2 and 0 <= lo < hi
                and 0 < self.min_clock_rate <= 1 and self.lateral_guard_m > 0 and 0 < self.area_drop < 1 and self.unseen_s > 0
                and self.arrive_tolerance_m > 0 and self.settle_timeout_s > 0):
            raise ValueError(f"invalid NavigatorConfig {self}")


@dataclass
class _Scan:
    """The state of one scan."""

    start: Pose
    tracker: PhaseTracker
    probe: ElevationProbe
    side: int = 0
    stage: str = "exploring"
    path_t: float = 0.0
    explore_target: float = 0.0
    settle_since: float | None = None
    best_area: float = 0.0
    best_pose: Pose | None = None
    explored_area: float = 0.0  # the largest section seen while exploring, and where
    explored_pose: Pose | None = None
    unseen_since: float | None = None
    closing: ImageClosing | None = None
    closing_since: float = 0.0
    returning: bool = False
    now: float = 0.0
    motion: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # predicted path, start frame
    compute_s: float = 0.0


class PrompNavigator(ScanMachine):
    """The iProMP / interval iProMP navigator (module docstring).

    Args:
        model: a fitted model (its prior is used); dims as `dims.ModelLayout` requires.
        config: settings.
        noise: observation-noise variance per observed dim (units^2); default
            ``config.relative_noise`` x the dims' variance over the demonstrations.
    """

    def __init__(self, model: ConditionableModel, config: NavigatorConfig = NavigatorConfig(),
                 noise: np.ndarray | None = None) -> None:
        super().__init__(config.machine)
        self.config = config
        self.layout = ModelLayout.of(model.dim_names, model.observed_dims)
        self.model = observing_motion(model) if config.condition_on_motion else model.prior()
        self._observed_motion = np.array([model.dim_names.index(n) for n in OBSERVED_MOTION_NAMES])
        observed = np.asarray(self.model.observed_dims)
        relative = np.where(np.isin(observed, self._observed_motion), config.relative_motion_noise,
                            config.relative_noise)
        self.noise = relative * self.model.dim_variance[observed] if noise is None else np.asarray(noise, float)
        self._grid = np.linspace(0.0, 1.0, config.path_points)
        self._scan: _Scan | None = None

    # ------------------------------------------------------------------ method
    def _begin(self, now: float, start: Pose) -> None:
        probe = ElevationProbe(self.config.explore)
        scan = _Scan(start, PhaseTracker(self.model, self.noise, self.config.phase), probe)
        if not self.config.explore_elevation:
            scan.side, scan.stage = 1, "following"
        self._scan = scan
        scan.motion = self._predicted_motion()

    def _alpha(self) -> np.ndarray:
        return self._scan.tracker.alpha if self._scan is not None else np.zeros(0)

    def _predicted_motion(self, phases: np.ndarray | None = None) -> np.ndarray:
        """The predicted probe motion (len, 6) in the start frame, on the resolved side."""
        scan = self._scan
        mean = scan.tracker.mean(self._grid if phases is None else np.asarray(phases))
        sign = self.layout.mirror_sign if scan.side < 0 else np.ones(mean.shape[1])
        return (mean * sign)[:, self.layout.motion]

    def _path_rows(self) -> np.ndarray:
        scan = self._scan
        return motion_path_rows(scan.start, scan.motion)

    def _plan(self, now: float, dt: float, features: Features, probe: Pose, new_image: bool) -> Plan:
        scan = self._scan
        scan.now = now
        executed = pose_to_motion(scan.start, probe)
        if scan.stage == "exploring":
            if features.visible and features.area_m2 > scan.explored_area:
                scan.explored_area, scan.explored_pose = features.area_m2, probe
            if new_image:
                scan.explore_target = scan.probe.step(now, float(executed[1]),
                                                      features.area_m2 if features.visible else 0.0)
            if scan.probe.stage is ProbeStage.DONE:
                scan.side, scan.stage = scan.probe.side, "following"
            else:
                target = motion_to_pose(scan.start, np.array([0.0, scan.explore_target, 0.0, 0.0, 0.0, 0.0]))
                return Plan(target, self._path_rows(), "exploring", diagnostics=self._numbers())
        if scan.stage == "closing":
            return self._close(now, features, probe, new_image)
        return self._follow(now, dt, features, probe, executed, new_image)

    def _follow(self, now: float, dt: float, features: Features, probe: Pose, executed: np.ndarray,
                new_image: bool) -> Plan:
        scan, c = self._scan, self.config
        tracker = scan.tracker
        if features.visible and features.area_m2 > scan.best_area:
            scan.best_area, scan.best_pose = features.area_m2, probe
        scan.unseen_since = None if features.visible else (scan.unseen_since if scan.unseen_since is not None
                                                            else now)
        if scan.stage == "following":
            now_goal = motion_to_pose(scan.start, self._guarded(self._predicted_motion([tracker.phase(scan.path_t)])[0],
                                                                features, probe))
            lag = float(np.linalg.norm((probe.rotation.T @ (now_goal.position - probe.position))[:2]))
            lo, hi = c.lag_slowdown_m
            scan.path_t += dt * float(np.clip((hi - lag) / (hi - lo), c.min_clock_rate, 1.0))
        if new_image and scan.stage == "following":
            confidence = self._confidence.moment_normalised
            values = np.array([features.area_m2, features.centroid_lateral_m, features.centroid_depth_m, confidence])
            if self.config.condition_on_motion:  # executed motion in the (canonical) model's frame
                motion = np.zeros(len(self.layout.mirror_sign))
                motion[self.layout.motion] = executed
                if scan.side < 0:
                    motion *= self.layout.mirror_sign
                values = np.concatenate([values, motion[self._observed_motion]])
            began = time.perf_counter()
            if tracker.add(scan.path_t, values):
                scan.compute_s = time.perf_counter() - began
                scan.motion = self._predicted_motion()
        passed = features.visible and features.area_m2 < c.area_drop * scan.best_area
        unseen = scan.unseen_since is not None and now - scan.unseen_since >= c.unseen_s
        if passed or unseen:  # the plane passed the seroma centre, or the seroma left: close from the best image
            return self._begin_closing(now, features, probe, self._closing_base(features, probe), new_image)
        if scan.stage == "following" and tracker.phase(scan.path_t) >= 1.0:
            scan.stage, scan.settle_since = "settling", now
        if scan.stage == "settling":
            arrived = float(np.linalg.norm(scan.motion[-1, :2] - executed[:2])) < c.arrive_tolerance_m
            if arrived or now - scan.settle_since > c.settle_timeout_s:
                return self._begin_closing(now, features, probe, self._closing_base(features, probe), new_image)
        goal = self._guarded(self._predicted_motion([tracker.phase(scan.path_t + c.lookahead_s)])[0], features, probe)
        target = motion_to_pose(scan.start, goal)
        if c.beam_from_probe:
            target = Pose(target.position, self._beam_kept(probe, target.rotation))
        return Plan(target, self._path_rows(), scan.stage, diagnostics=self._numbers())

    def _closing_base(self, features: Features, probe: Pose) -> Pose:
        """Where closing starts: the probe, unless the section in view is below ``area_drop`` of the
        largest seen in this scan (exploring included; none in view counts 0): then that one's pose."""
        scan = self._scan
        area, pose = max((scan.best_area, scan.best_pose), (scan.explored_area, scan.explored_pose),
                         key=lambda seen: seen[0])
        current = features.area_m2 if features.visible else 0.0
        if pose is None or current >= self.config.area_drop * area:
            return probe
        return pose

    def _beam_kept(self, probe: Pose, predicted: np.ndarray) -> np.ndarray:
        """A target rotation with the probe's beam axis and the predicted lateral axis turned into its plane.

        ``probe`` is in the machine's untilted frame (the machine adds its tilt to every planned
        target), so the beam of the final target is the probe's and no tilt accumulates.
        """
        untilted = probe.rotation
        beam = untilted[:, 2]
        lateral = predicted[:, 0] - beam * float(predicted[:, 0] @ beam)
        norm = float(np.linalg.norm(lateral))
        if norm < 1e-9:  # the predicted lateral axis along the beam: keep the probe's
            return untilted
        lateral /= norm
        return np.column_stack([lateral, np.cross(beam, lateral), beam])

    def _guarded(self, goal: np.ndarray, features: Features, probe: Pose) -> np.ndarray:
        """The motion ``goal`` (6,) with its lateral offset from the probe within the guard of the centroid's."""
        scan, guard = self._scan, self.config.lateral_guard_m
        pose = motion_to_pose(scan.start, goal)
        offset = probe.rotation.T @ (pose.position - probe.position)  # probe frame
        centroid = features.centroid_lateral_m if features.visible else 0.0
        lateral = float(np.clip(offset[0], centroid - guard, centroid + guard))
        if lateral == offset[0]:
            return goal
        offset[0] = lateral
        return pose_to_motion(scan.start, Pose(probe.position + probe.rotation @ offset, pose.rotation))

    def _begin_closing(self, now: float, features: Features, probe: Pose, base: Pose, new_image: bool) -> Plan:
        scan = self._scan
        scan.stage, scan.closing, scan.closing_since = "closing", ImageClosing(base, self.config.closing), now
        scan.returning = base is not probe
        return self._close(now, features, probe, new_image)

    def _close(self, now: float, features: Features, probe: Pose, new_image: bool) -> Plan:
        scan = self._scan
        if features.visible:
            scan.returning = False
        goal = scan.closing.step(now, features, probe, new_image)
        return Plan(goal, self._path_rows(), "closing", scan.closing.done, scan.closing.exhausted, self._numbers())

    def _may_lose_sight(self) -> bool:
        scan = self._scan
        if scan is None:
            return True
        if scan.stage == "exploring":
            return False
        # going back to the largest section seen: the seroma may be out of sight until the probe is there
        return not (scan.returning and scan.now - scan.closing_since < self.config.closing.max_leg_s + 1.0)

    def _numbers(self) -> dict[str, float]:
        scan = self._scan
        tracker = scan.tracker
        return {"phase": tracker.phase(scan.path_t), "duration_s": tracker.duration, "side": float(scan.side),
                "observations": float(tracker.n_observations), "compute_s": scan.compute_s,
                **(scan.closing.numbers() if scan.closing is not None else {})}
