"""Image quality first: is the newest image fresh and well coupled, and if not, which side lost contact.

The paper judges the image with the confidence map (Karamalis): a column without acoustic
coupling (the face lifted, a gel gap) has confidence near 0 below the skin. The navigator receives
the map's summary on /us/confidence_moment: ``mean_confidence`` = mean C and ``moment_normalised``
= mean (i / (H - 1)) (j / (W - 1)) C (rows i = depth, columns j = lateral, 0-based). Their ratio

    m = moment_normalised / mean_confidence = E_C[(i / (H - 1)) (j / (W - 1))]

is the confidence-weighted mean of the normalised depth x lateral coordinate: when the columns on
one side lose coupling the confidence mass moves to the other side, so m rises (left side, small
j, lost) or falls (right side lost) against its value in good contact. The gate keeps a reference
of both from the first good images of the scan (the scan starts in contact).

An image is poor when, relative to that reference, its mean confidence drops below
``min_relative_confidence`` (or below ``min_confidence`` absolutely). The reference belongs to
the part of the breast the scan started on: the coupling differs elsewhere (the surface's
curvature and tilt under the face), so a stretch of poor images that lasts ``relearn_after_s``
(far longer than the navigator's restoring needs to reach its largest tilt) makes the gate
re-learn the reference from the next images, the absolute floor still applying. A real gel gap
is poor for as long as the restoring can fix it; one that outlasts it is taken as the new
contact rather than holding the scan until its timeout. Perception is stale when the
newest features, confidence or probe pose are older than ``max_age_s``.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class Verdict(enum.Enum):
    """What the gate says about the newest image."""

    GOOD = "good"
    STALE = "stale"  # an input older than max_age_s (or none yet)
    POOR = "poor"  # low confidence: partial contact or a gel gap


@dataclass(frozen=True)
class QualityConfig:
    """Thresholds of the gate (s, dimensionless).

    Attributes:
        max_age_s: features, confidence and pose older than this (by the caller's clock) are stale.
        min_confidence: absolute floor of the mean confidence.
        min_relative_confidence: a mean confidence below this fraction of the reference is poor.
        side_threshold: |m / m_ref - 1| above this names the side that lost contact.
        reference_samples: good images averaged into the reference.
        relearn_after_s: poor images without a break this long (s) -> re-learn the reference.
    """

    max_age_s: float = 0.2
    min_confidence: float = 0.05
    min_relative_confidence: float = 0.8
    side_threshold: float = 0.02
    reference_samples: int = 5
    relearn_after_s: float = 5.0

    def __post_init__(self) -> None:
        if not (self.max_age_s > 0 and 0 <= self.min_confidence < 1 and 0 < self.min_relative_confidence <= 1
                and self.side_threshold >= 0 and self.reference_samples >= 1 and self.relearn_after_s > 0):
            raise ValueError(f"invalid QualityConfig {self}")


@dataclass(frozen=True)
class Quality:
    """The gate's answer.

    Attributes:
        verdict: good, stale or poor.
        lost_side: for a poor image, the probe side (along x, the array) that lost contact:
            -1 the left (-x), +1 the right (+x), 0 unknown / both.
        detail: a short human-readable reason.
        relative_confidence: mean confidence / reference (nan before a reference).
    """

    verdict: Verdict
    lost_side: int = 0
    detail: str = ""
    relative_confidence: float = float("nan")

    @property
    def good(self) -> bool:
        """True for a fresh, well coupled image."""
        return self.verdict is Verdict.GOOD


class QualityGate:
    """Judges each image against the reference of the scan's first good images (module docstring).

    Attributes:
        relearned: how often this scan's reference was re-learnt after a long poor stretch.
    """

    def __init__(self, config: QualityConfig = QualityConfig()) -> None:
        self.config = config
        self._reference: tuple[float, float] | None = None
        self._seen: list[tuple[float, float]] = []
        self._poor_since: float | None = None
        self.relearned = 0

    def reset(self) -> None:
        """Forget the reference (a new scan)."""
        self._reference, self._seen, self._poor_since, self.relearned = None, [], None, 0

    @property
    def reference(self) -> tuple[float, float] | None:
        """(mean confidence, moment ratio) of good contact, None until learned."""
        return self._reference

    def assess(self, now: float, stamps: tuple[float | None, float | None, float | None],
               mean_confidence: float, moment_normalised: float) -> Quality:
        """Judge the newest image.

        Args:
            now: the caller's clock (s).
            stamps: times (s) of the newest features, confidence and probe pose (None: never).
            mean_confidence: mean of the confidence map, in [0, 1].
            moment_normalised: the scale-free confidence moment, in [0, 0.25].

        Returns:
            The verdict and, when poor, the side that lost contact.
        """
        c = self.config
        for name, stamp in zip(("features", "confidence", "probe pose"), stamps):
            if stamp is None:
                return Quality(Verdict.STALE, detail=f"no {name} yet")
            if now - stamp > c.max_age_s:
                return Quality(Verdict.STALE, detail=f"{name} {now - stamp:.3f} s old (> {c.max_age_s} s)")
        if not (np.isfinite(mean_confidence) and np.isfinite(moment_normalised)):
            return Quality(Verdict.POOR, detail="confidence is not finite")
        if mean_confidence < c.min_confidence:
            return Quality(Verdict.POOR, detail=f"mean confidence {mean_confidence:.3f} < {c.min_confidence}")
        ratio = moment_normalised / mean_confidence
        if self._reference is None:
            self._seen.append((mean_confidence, ratio))
            if len(self._seen) >= c.reference_samples:
                self._reference = tuple(float(v) for v in np.median(np.array(self._seen), axis=0))
            return Quality(Verdict.GOOD, detail="learning the reference")
        ref_conf, ref_ratio = self._reference
        relative = mean_confidence / ref_conf
        if relative >= c.min_relative_confidence:
            self._poor_since = None
            return Quality(Verdict.GOOD, relative_confidence=relative)
        self._poor_since = now if self._poor_since is None else self._poor_since
        if now - self._poor_since >= c.relearn_after_s:  # this part of the breast couples less: its own reference
            self._reference, self._seen, self._poor_since = None, [], None
            self.relearned += 1
            return self.assess(now, stamps, mean_confidence, moment_normalised)
        shift = ratio / ref_ratio - 1.0
        side = 0 if abs(shift) <= c.side_threshold else (-1 if shift > 0 else 1)
        where = {-1: "left (-x)", 1: "right (+x)", 0: "unknown"}[side]
        return Quality(Verdict.POOR, side, f"confidence {relative:.2f} of good contact, lost on the {where} side",
                       relative)
