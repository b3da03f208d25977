"""The baseline a user would try first: an image-based visual servo (same inputs, outputs and rules).

No learning. It alternates two moves in the current probe frame:

- *lateral*: move along the array (probe x) by ``lateral_gain`` x the seroma centroid's lateral
  offset (the seroma at +x in the image: move +x), at most ``max_step_m`` per image, until
  |lateral| < ``centred_lateral_m`` for ``centred_hold_s``;
- *elevation*: a hill climb on the seroma area along the elevation axis (probe y): measure the
  mean area, step ``step`` in the current direction, measure again; an increase keeps the
  direction, a decrease rejects the step (back to the pose before it), reverses the direction and
  halves the step (the area of the section is largest when the image plane passes through the
  seroma centre). Then lateral again. A step may take the seroma out of sight (the start shows it
  only partly): that is a decrease like any other, so the out-of-sight rule does not apply while
  the servo steps, measures or goes back from a rejected step.

Centred when the elevation step has shrunk below ``min_step_m`` and the lateral offset is within
tolerance. The target keeps the probe's current orientation in the machine's untilted frame (the
machine rolls the face to keep both edges of the array on the skin, `scan_machine`). A step that cannot improve is the servo's 'prediction exhausted':
``max_cycles`` climbs without convergence.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from us_common.geometry import Pose

from .scan_machine import Features, MachineConfig, Plan, ScanMachine, pose_rows


@dataclass(frozen=True)
class ServoConfig:
    """Settings of the servo (m, s).

    Attributes:
        machine: the shared state-machine rules.
        lateral_gain: probe x step per metre of lateral centroid offset.
        max_step_m: the largest lateral step per image.
        centred_lateral_m: |centroid lateral| that counts as centred.
        centred_hold_s: how long it must hold before an elevation step.
        first_step_m: the first elevation step.
        min_step_m: the elevation step below which elevation has converged.
        settle_s: wait after an elevation step before measuring.
        measure_s: average the area over this long.
        max_cycles: elevation steps before giving up.
    """

    machine: MachineConfig = MachineConfig()
    lateral_gain: float = 1.0
    max_step_m: float = 0.003
    centred_lateral_m: float = 1.0e-3
    centred_hold_s: float = 0.2
    first_step_m: float = 0.004
    min_step_m: float = 0.5e-3
    settle_s: float = 0.3
    measure_s: float = 0.2
    max_cycles: int = 30

    def __post_init__(self) -> None:
        if not (self.lateral_gain > 0 and self.max_step_m > 0 and self.centred_lateral_m > 0
                and self.first_step_m > self.min_step_m > 0 and self.settle_s >= 0 and self.measure_s > 0
                and self.max_cycles >= 1 and self.centred_hold_s >= 0):
            raise ValueError(f"invalid ServoConfig {self}")


class VisualServo(ScanMachine):
    """Image-based visual servo (module docstring)."""

    def __init__(self, config: ServoConfig = ServoConfig()) -> None:
        super().__init__(config.machine)
        self.config = config
        self._stage = "lateral"

    def _begin(self, now: float, start: Pose) -> None:
        c = self.config
        self._stage = "lateral"
        self._centred_since: float | None = None
        self._step, self._direction, self._cycles = c.first_step_m, 1.0, 0
        self._goal = start
        self._phase_since = now
        self._samples: list[float] = []
        self._before = 0.0
        self._before_pose = start
        self._returning = False

    def _plan(self, now: float, dt: float, features: Features, probe: Pose, new_image: bool) -> Plan:
        c = self.config
        area = features.area_m2 if features.visible else 0.0
        done = exhausted = False
        if self._stage == "lateral":
            if features.visible:
                self._returning = False
            if new_image and not self._returning:
                shift = float(np.clip(c.lateral_gain * features.centroid_lateral_m, -c.max_step_m, c.max_step_m))
                self._goal = Pose(probe.position + probe.rotation[:, 0] * shift, probe.rotation)
            centred = features.visible and abs(features.centroid_lateral_m) < c.centred_lateral_m
            self._centred_since = (self._centred_since if self._centred_since is not None else now) if centred else None
            if self._centred_since is not None and now - self._centred_since >= c.centred_hold_s:
                if self._step < c.min_step_m:
                    done = True
                elif self._cycles >= c.max_cycles:
                    exhausted = True
                else:
                    self._stage, self._phase_since, self._samples = "measuring", now, []
                    self._goal = probe
        elif self._stage == "measuring":  # the area before the step, at rest
            if new_image and now - self._phase_since >= c.settle_s:
                self._samples.append(area)
            if now - self._phase_since >= c.settle_s + c.measure_s and self._samples:
                self._before = float(np.mean(self._samples))
                self._before_pose = probe
                self._goal = Pose(probe.position + probe.rotation[:, 1] * self._direction * self._step, probe.rotation)
                self._stage, self._phase_since, self._samples = "stepping", now, []
        elif self._stage == "stepping":  # after the elevation step
            arrived = float(np.linalg.norm(self._goal.position - probe.position)) < 0.3e-3
            if arrived or now - self._phase_since > 2.0:
                if new_image and now - self._phase_since >= c.settle_s:
                    self._samples.append(area)
                if len(self._samples) >= max(1, round(c.measure_s * 10)):
                    after = float(np.mean(self._samples))
                    if after <= self._before:
                        self._direction, self._step = -self._direction, self._step / 2.0
                        self._goal, self._returning = self._before_pose, True
                    self._cycles += 1
                    self._stage, self._centred_since = "lateral", None
        path = pose_rows([probe, self._goal])
        return Plan(self._goal, path, self._stage, done, exhausted,
                    {"elevation_step_m": self._step, "cycles": float(self._cycles)})

    def _may_lose_sight(self) -> bool:
        return self._stage == "lateral" and not self._returning
