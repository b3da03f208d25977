"""The closing stage: the image finishes the last millimetres once the learned prediction has brought the probe near.

The learned model brings the probe from a partly visible seroma to near the centred pose; its
final-pose error is a few millimetres (the linear-Gaussian model's limit, docs/study.md). The
success criterion is image-based (the seroma centre on the image's centre line and in the image
plane), so the scan closes on the image itself, in the frame of the closing's base pose (the
probe pose it starts from; x lateral along the array, y elevation):

- *lateral*: at each new image the goal moves along x by ``lateral_gain`` x the seroma centroid's
  lateral offset (at most ``max_lateral_step_m``): the image shift of the centroid equals the
  lateral probe motion;
- *elevation*: the section of a sphere by a plane at distance e from its centre has the area
  A(e) = pi (R^2 - e^2), a parabola in e with its peak at the centre. With the seroma laterally
  centred (so not clipped by the image's sides) the mean area is measured at v0 - delta, v0 and
  v0 + delta (v the elevation offset) and the parabola through the three gives the centre,
  v* = v0 + delta (A+ - A-) / (2 (2 A0 - A+ - A-)), exactly for an unclipped sphere section; the
  correction is limited to 2 delta per round (a step towards the larger area when the three do not
  make a peak, e.g. one of them is not visible). Then lateral again.

Centred when a round's elevation correction is below ``min_correction_m`` and the lateral offset
stays below ``centred_lateral_m`` for ``centred_hold_s``; ``max_rounds`` rounds without that:
exhausted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from us_common.geometry import Pose

from .scan_machine import Features


@dataclass(frozen=True)
class ClosingConfig:
    """Settings of the closing stage (m, s).

    Attributes:
        lateral_gain: lateral goal step per metre of centroid offset.
        max_lateral_step_m: the largest lateral goal step per image.
        centred_lateral_m: |centroid lateral| that counts as centred.
        centred_hold_s: how long it must hold (before measuring, and at the end).
        probe_offset_m: delta, the elevation offsets measured at on both sides of v0.
        settle_s: wait after arriving at a measuring offset.
        measure_s: average the area over this long.
        arrive_tolerance_m: at a measuring offset within this (elevation).
        max_leg_s: a leg not arrived by then is measured where it is.
        min_correction_m: an elevation correction below this ends the search.
        max_rounds: elevation rounds before giving up.
    """

    lateral_gain: float = 0.8
    max_lateral_step_m: float = 2.0e-3
    centred_lateral_m: float = 1.0e-3
    centred_hold_s: float = 0.3
    probe_offset_m: float = 1.5e-3
    settle_s: float = 0.25
    measure_s: float = 0.2
    arrive_tolerance_m: float = 0.3e-3
    max_leg_s: float = 2.0
    min_correction_m: float = 0.5e-3
    max_rounds: int = 6

    def __post_init__(self) -> None:
        if not (0 < self.lateral_gain <= 1 and self.max_lateral_step_m > 0 and self.centred_lateral_m > 0
                and self.centred_hold_s >= 0 and self.probe_offset_m > self.min_correction_m > 0
                and self.settle_s >= 0 and self.measure_s > 0 and self.arrive_tolerance_m > 0
                and self.max_leg_s > 0 and self.max_rounds >= 1):
            raise ValueError(f"invalid ClosingConfig {self}")


def parabola_peak(offset_m: float, minus: float, centre: float, plus: float, v0: float = 0.0) -> float | None:
    """The elevation of the peak of the parabola through (v0 - d, A-), (v0, A0), (v0 + d, A+); None if no peak."""
    curvature = 2.0 * centre - plus - minus
    if curvature <= 0.0:
        return None
    return v0 + offset_m * (plus - minus) / (2.0 * curvature)


class ImageClosing:
    """The closing controller (module docstring). Drive `step` with each good image; it returns the goal pose.

    Args:
        base: the pose the closing starts from (world); its axes are the closing frame.
        config: settings.
    """

    def __init__(self, base: Pose, config: ClosingConfig = ClosingConfig()) -> None:
        self.config = config
        self.base = base
        self.stage = "centring"
        self.rounds = 0
        self.done = False
        self.exhausted = False
        self.last_correction_m = float("inf")
        self._u = 0.0  # lateral goal offset (m, base x)
        self._v = 0.0  # elevation goal offset (m, base y)
        self._v0 = 0.0
        self._since: float | None = None  # centred since / arrived since
        self._leg_start = 0.0
        self._areas: dict[str, float] = {}
        self._samples: list[float] = []
        self._legs = ("centre", "plus", "minus")
        self._leg = 0

    def offsets(self, probe: Pose) -> np.ndarray:
        """The probe's (lateral, elevation, beam) offset from the base in the base frame (m)."""
        return self.base.rotation.T @ (probe.position - self.base.position)

    def step(self, now: float, features: Features, probe: Pose, new_image: bool) -> Pose:
        """The goal pose (world) after this image."""
        c = self.config
        executed = self.offsets(probe)
        visible = features.visible
        if self.stage == "centring":
            if new_image and visible:
                shift = float(np.clip(c.lateral_gain * features.centroid_lateral_m, -c.max_lateral_step_m,
                                      c.max_lateral_step_m))
                self._u = float(executed[0]) + shift
            centred = visible and abs(features.centroid_lateral_m) < c.centred_lateral_m
            self._since = (self._since if self._since is not None else now) if centred else None
            if self._since is not None and now - self._since >= c.centred_hold_s:
                if self.last_correction_m < c.min_correction_m:
                    self.done = True
                elif self.rounds >= c.max_rounds:
                    self.exhausted = True
                else:
                    self.stage, self._leg, self._areas = "measuring", 0, {}
                    self._v0 = self._v
                    self._start_leg(now)
        else:
            self._measure(now, features, float(executed[1]), new_image)
        return self._goal(executed[2])

    def _start_leg(self, now: float) -> None:
        self._leg_start, self._since, self._samples = now, None, []
        self._v = self._v0 + {"centre": 0.0, "plus": 1.0, "minus": -1.0}[self._legs[self._leg]] * \
            self.config.probe_offset_m

    def _measure(self, now: float, features: Features, elevation: float, new_image: bool) -> None:
        c = self.config
        if self._since is None and (abs(elevation - self._v) <= c.arrive_tolerance_m
                                    or now - self._leg_start >= c.max_leg_s):
            self._since = now
        if self._since is None:
            return
        if new_image and now - self._since >= c.settle_s:
            self._samples.append(features.area_m2 if features.visible else 0.0)
        if now - self._since < c.settle_s + c.measure_s or not self._samples:
            return
        self._areas[self._legs[self._leg]] = float(np.mean(self._samples))
        self._leg += 1
        if self._leg < len(self._legs):
            self._start_leg(now)
            return
        a = self._areas
        d = c.probe_offset_m
        peak = parabola_peak(d, a["minus"], a["centre"], a["plus"], self._v0)
        if peak is None or min(a.values()) <= 0.0:  # no peak in reach: towards the larger area
            peak = self._v0 + 2.0 * d * float(np.sign(a["plus"] - a["minus"]))
        new_v = float(np.clip(peak, self._v0 - 2.0 * d, self._v0 + 2.0 * d))
        self.last_correction_m = abs(new_v - self._v0)
        self._v = new_v
        self.rounds += 1
        self.stage, self._since = "centring", None

    def _goal(self, beam: float) -> Pose:
        offset = np.array([self._u, self._v, beam])
        return Pose(self.base.position + self.base.rotation @ offset, self.base.rotation)

    def numbers(self) -> dict[str, float]:
        """Diagnostics: rounds, last elevation correction (m)."""
        return {"closing_rounds": float(self.rounds),
                "closing_correction_m": self.last_correction_m if np.isfinite(self.last_correction_m) else -1.0}
