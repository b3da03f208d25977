"""Which side of the image plane the seroma lies on: the mirror ambiguity and how it is resolved.

Why the features cannot tell. Reflect the seroma through the start image plane (the probe x-z
plane; it holds the beam, so it passes through the breast centre and the mirrored seroma is again
inside the breast). Every image along the mirrored path is the same (area, centroid, confidence),
while the elevation motion dy and the rotations rx, rz change sign (docs/study.md). So no model
conditioned on image features can know the sign of the elevation motion.

How it is resolved here (docs/navigation.md):

1. *Side-canonical model.* The demonstrations are mirrored onto one side before fitting
   (`canonical_side`: a demo whose final dy < 0 is replaced by its mirror image, which is an
   equally valid demonstration of the mirrored scene). The model then learns the elevation motion
   as a function of the features with a consistent sign: it predicts how far to go in elevation,
   towards +y. The other side's model is its exact mirror (`ModelLayout.mirror_sign`), so the two
   hypotheses are a mixture of two equally likely, mirror-image models.
2. *Exploratory motion.* Before following the prediction, the probe makes a short elevation
   excursion, +delta then -delta about the start, and compares the mean area seen at both. The
   section of a sphere by a plane at signed distance e from its centre has an area that depends
   on |e| only and decreases with it (clipping by the field of view keeps that: the lateral
   position does not change), so A(+delta) > A(-delta) exactly when e > 0: the seroma is on +y.
   That collapses the mixture to one hypothesis: ``side`` = +1 follows the canonical model,
   -1 its mirror. When both areas are equal within the noise the seroma is (nearly) in the plane
   and either side is right (the canonical model then predicts little elevation motion).
"""
from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .dims import MIRROR_ODD_NAMES


def mirror(values: np.ndarray, dim_names: Sequence[str]) -> np.ndarray:
    """A demonstration (T, D) mirrored through the start image plane (the mirror-odd dims negated)."""
    sign = np.array([-1.0 if n in MIRROR_ODD_NAMES else 1.0 for n in dim_names])
    return np.asarray(values, dtype=float) * sign


def canonical_side(demos: Sequence[np.ndarray], dim_names: Sequence[str]) -> list[np.ndarray]:
    """The demonstrations on the +elevation side: each whose final dy is negative is mirrored.

    Args:
        demos: (T_i, D) training arrays with columns ``dim_names`` (including ``dy_m``).
        dim_names: the column names.

    Returns:
        New arrays, each ending at dy >= 0.
    """
    if "dy_m" not in dim_names:
        raise ValueError(f"the demonstrations have no dy_m column (dims: {tuple(dim_names)})")
    k = list(dim_names).index("dy_m")
    return [mirror(d, dim_names) if d[-1, k] < 0 else np.array(d, dtype=float) for d in demos]


class ProbeStage(enum.Enum):
    """Where the exploratory motion is."""

    PLUS = "plus"  # going to / measuring at +delta
    MINUS = "minus"  # going to / measuring at -delta
    BACK = "back"  # returning to the start
    DONE = "done"


@dataclass(frozen=True)
class ElevationProbeConfig:
    """The exploratory elevation motion (m, s).

    Attributes:
        excursion_m: delta, the elevation offset measured at on each side (start probe frame y).
        arrive_tolerance_m: the probe counts as there within this distance of the waypoint.
        settle_s: wait this long at a waypoint before measuring.
        measure_s: average the area over this long.
        max_leg_s: a leg that has not arrived by then is measured where it is.
        min_relative_change: |A+ - A-| below this fraction of the larger area is 'no side'.
    """

    excursion_m: float = 3.0e-3
    arrive_tolerance_m: float = 0.5e-3
    settle_s: float = 0.2
    measure_s: float = 0.2
    max_leg_s: float = 2.0
    min_relative_change: float = 0.01

    def __post_init__(self) -> None:
        for name in ("excursion_m", "arrive_tolerance_m", "measure_s", "max_leg_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ElevationProbeConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not (self.settle_s >= 0 and self.min_relative_change >= 0):
            raise ValueError(f"invalid ElevationProbeConfig {self}")


class ElevationProbe:
    """The exploratory motion and its decision (module docstring, step 2).

    Drive it with `step` at each new image while the image is good; it returns the elevation
    offset (start probe frame y, m) the probe should be at. When `stage` is DONE, `side` is the
    result (+1 or -1) and `areas` the mean areas measured at +delta and -delta (m^2).
    """

    def __init__(self, config: ElevationProbeConfig = ElevationProbeConfig()) -> None:
        self.config = config
        self.stage = ProbeStage.PLUS
        self.side = 0
        self.areas: dict[str, float] = {}
        self._leg_start: float | None = None
        self._arrived: float | None = None
        self._samples: list[float] = []

    def waypoint(self) -> float:
        """The elevation offset of the current stage (m)."""
        delta = self.config.excursion_m
        return {ProbeStage.PLUS: delta, ProbeStage.MINUS: -delta}.get(self.stage, 0.0)

    def step(self, t: float, elevation_m: float, area_m2: float) -> float:
        """Advance with the probe's elevation offset and the area seen at time ``t`` (s).

        Args:
            t: time (s, any origin, non-decreasing).
            elevation_m: the probe's executed elevation offset from the start (start frame y, m).
            area_m2: the seroma area in this image (0 when not visible).

        Returns:
            The elevation offset to go to (m).
        """
        c = self.config
        if self.stage is ProbeStage.DONE:
            return 0.0
        if self._leg_start is None:
            self._leg_start = t
        target = self.waypoint()
        if self._arrived is None and (abs(elevation_m - target) <= c.arrive_tolerance_m
                                      or t - self._leg_start >= c.max_leg_s):
            self._arrived = t
        if self._arrived is None:
            return target
        if self.stage is ProbeStage.BACK:
            self.stage = ProbeStage.DONE
            return 0.0
        if t - self._arrived >= c.settle_s:
            self._samples.append(float(area_m2))
        if t - self._arrived >= c.settle_s + c.measure_s and self._samples:
            self.areas[self.stage.value] = float(np.mean(self._samples))
            self._samples, self._arrived, self._leg_start = [], None, t
            if self.stage is ProbeStage.PLUS:
                self.stage = ProbeStage.MINUS
            else:
                self.stage = ProbeStage.BACK
                self.side = self._decide()
        return self.waypoint()

    def _decide(self) -> int:
        plus, minus = self.areas["plus"], self.areas["minus"]
        if abs(plus - minus) <= self.config.min_relative_change * max(plus, minus):
            return 1  # in the plane within the noise: either side is right
        return 1 if plus > minus else -1
