"""Study data: expert demonstrations -> the iProMP state arrays, prefixes and the RMSE of a prediction.

State of one sample (model units), ``STATE_NAMES``:

- observed agent (image features of a perfect segmentation), standardised with the mean and
  standard deviation of the TRAINING samples (`FeatureScaler`): seroma section area (mm^2),
  centroid lateral (mm), centroid depth (mm);
- unobserved agent (robot): probe translation relative to the start pose in the START probe frame,
  dx (lateral), dy (elevation), dz (beam), in mm, unscaled.

The ``visible`` flag is left out: every sample of every demonstration shows the seroma (the starts
are partly visible and the expert moves towards it), so the column is constant and carries no
information (a binary flag is also a poor fit for a Gaussian). The paper's confidence moment needs
an ultrasound image; this geometric study has none, so it is left out. The probe orientation is
left out of the robot state: the probe is on the surface with the beam along the normal, so its
orientation follows from its position up to the roll, which the expert keeps (small drift).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from us_sim_bridge.expert import Demonstration, ExpertStyle, demonstrate_scenarios
from us_sim_bridge.scenario import generate_scenarios

STATE_NAMES = ("area_std", "lateral_std", "depth_std", "dx_mm", "dy_mm", "dz_mm")
OBSERVED_DIMS = (0, 1, 2)
ROBOT_DIMS = (3, 4, 5)
# Columns of the robot translation (dx, dy, dz) that the image features determine: lateral and
# beam. The elevation dy is mirror-ambiguous: reflecting the seroma through the image plane leaves
# every image feature unchanged and flips dy (docs/study.md).
IN_PLANE_AXES = (0, 2)


@dataclass(frozen=True)
class StudyDemo:
    """One demonstration as the study uses it: times (s) and raw state (T, 6), features unscaled."""

    name: str
    times_s: np.ndarray
    raw_state: np.ndarray  # area mm^2, lateral mm, depth mm, dx, dy, dz mm

    @property
    def duration_s(self) -> float:
        """Duration (s)."""
        return float(self.times_s[-1])

    @property
    def phases(self) -> np.ndarray:
        """True phase of each sample, t / T (T,)."""
        return self.times_s / self.duration_s

    @property
    def robot_mm(self) -> np.ndarray:
        """Robot translation relative to the start, start probe frame (T, 3) (mm)."""
        return self.raw_state[:, 3:6]


def study_demo(demo: Demonstration) -> StudyDemo:
    """The study's view of an expert demonstration (SI -> mm, mm^2)."""
    features = demo.features
    raw = np.column_stack([features[:, 0] * 1e6, features[:, 1] * 1e3, features[:, 2] * 1e3, demo.motion[:, :3] * 1e3])
    return StudyDemo(demo.name, demo.times_s.copy(), raw)


def make_demos(count: int, scenario_seed: int, expert_seed: int, prefix: str,
               style: ExpertStyle = ExpertStyle()) -> list[StudyDemo]:
    """``count`` expert demonstrations at random placements (scenario generator + expert, seeded).

    Args:
        count: the number of demonstrations.
        scenario_seed: the seed of the placements.
        expert_seed: the seed of the expert's paths.
        prefix: the scenarios' name prefix.
        style: the expert's timing and wobble ranges.

    Returns:
        The study demonstrations.
    """
    scenarios = generate_scenarios(count, scenario_seed, prefix=prefix)
    return [study_demo(d) for d in demonstrate_scenarios(scenarios, expert_seed, style)]


@dataclass(frozen=True)
class FeatureScaler:
    """Standardisation of the observed features: (raw - mean) / sd, from training samples only."""

    mean: np.ndarray  # (3,)
    sd: np.ndarray  # (3,)

    @staticmethod
    def fit(demos: list[StudyDemo]) -> "FeatureScaler":
        """Mean and standard deviation of each feature over every sample of ``demos``."""
        if len(demos) < 2:
            raise ValueError(f"need at least 2 training demonstrations, got {len(demos)}")
        samples = np.concatenate([d.raw_state[:, :3] for d in demos])
        sd = samples.std(axis=0)
        if np.any(sd <= 0):
            raise ValueError("a feature is constant over the training demonstrations")
        return FeatureScaler(samples.mean(axis=0), sd)

    def state(self, demo: StudyDemo) -> np.ndarray:
        """Model state (T, 6) of a demonstration: scaled features, robot mm."""
        out = demo.raw_state.copy()
        out[:, :3] = (out[:, :3] - self.mean) / self.sd
        return out


def fractions_from_percent(start: int, stop: int, step: int) -> np.ndarray:
    """Observed fractions start%, start+step%, ..., stop% as numbers in (0, 1].

    Args:
        start: the first percentage (> 0).
        stop: the last percentage (<= 100).
        step: the step (> 0).

    Returns:
        The fractions.

    Raises:
        ValueError: not 0 < start <= stop <= 100 and step > 0.
    """
    if not (0 < start <= stop <= 100 and step > 0):
        raise ValueError(f"fractions must satisfy 0 < start <= stop <= 100 and step > 0, got {start}, {stop}, {step}")
    return np.arange(start, stop + 1, step) / 100.0


def observed_indices(demo: StudyDemo, fraction: float, stride: int) -> np.ndarray:
    """Samples observed when the first ``fraction`` of the demo is seen.

    Those with t <= fraction * T, every ``stride``-th image from the first (always at least the
    first).

    Args:
        demo: the demonstration.
        fraction: the observed fraction, in (0, 1].
        stride: take every stride-th image (>= 1).

    Returns:
        The sample indices.

    Raises:
        ValueError: a fraction outside (0, 1] or a stride < 1.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"observed fraction must be in (0, 1], got {fraction}")
    if stride < 1:
        raise ValueError(f"observation stride must be >= 1, got {stride}")
    count = int(np.searchsorted(demo.times_s, fraction * demo.duration_s + 1e-9, side="right"))
    return np.arange(0, max(count, 1), stride)


def rmse_mm(predicted_mm: np.ndarray, true_mm: np.ndarray) -> float:
    """Root mean square over samples of the Euclidean error (mm): sqrt(mean_j ||p_j - q_j||^2).

    Args:
        predicted_mm: the predicted positions (n, d) (mm).
        true_mm: the true positions (n, d) (mm).

    Returns:
        The RMSE (mm).

    Raises:
        ValueError: the shapes differ.
    """
    if predicted_mm.shape != true_mm.shape:
        raise ValueError(f"prediction {predicted_mm.shape} and truth {true_mm.shape} differ in shape")
    return float(np.sqrt(np.mean(np.sum((predicted_mm - true_mm) ** 2, axis=-1))))
