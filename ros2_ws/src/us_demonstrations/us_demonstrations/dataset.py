"""From a decoded bag to the training demonstration: align, cut, express in the start probe frame.

Steps (`build_demonstration`; docs/demonstrations.md gives the reasons):

1. Align on the image times. The samples are the /us/features messages (one per image). At each
   feature time the probe pose is interpolated (position linearly, orientation by slerp) and the
   confidence moment linearly in time between its neighbouring messages. Feature samples before
   the first or after the last pose / confidence message are dropped (only the ends); a gap
   longer than `CutRule.max_gap_s` in poses or `CutRule.max_confidence_gap_s` in the confidence
   moment inside the demonstration skips the bag.
2. Start = first probe motion: the first sample whose pose differs from the first sample's by more
   than `CutRule.motion_threshold_m` in position or `CutRule.motion_threshold_rad` in orientation
   is the first moving sample; the demonstration starts at the sample before it (the last one at
   rest), which defines the start probe frame.
3. End = centred:
   - *status rule*: if any /scan/status message carries the key ``centred`` (topics.CENTRED_KEY),
     the end is the last feature sample at or before the first such message with value ``"true"``
     after the start; none with ``"true"`` -> skipped (the clinician never reported centred);
   - *feature rule* (a bag without that key, e.g. a user's real-robot bag): the end is the first
     sample from which the seroma is visible and |centroid_lateral| < `CutRule.centred_tolerance_m`
     for at least `CutRule.centred_hold_s` s, or until the last sample of the bag; none -> skipped.
4. Arrays (`DIM_NAMES`): observed agent = area_m2, centroid_lateral_m, centroid_depth_m (from
   /us/features) and the scale-free confidence moment ``moment_normalised``; unobserved agent =
   the probe motion relative to the start pose, in the start probe frame: translation
   R0^T (p - p0) (m) and the rotation vector of R0^T R (rad).
5. Uniform time grid: the cut samples are resampled linearly onto a uniform grid from 0 to the
   duration with the median feature interval (adjusted so the last sample lands on the end),
   because a ProMP places sample j of T at phase j / (T - 1). Any rate and duration works.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .bag_reader import DemonstrationRecord, Series, SkippedBag
from .topics import CENTRED_KEY

OBSERVED_NAMES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "confidence_moment_normalised")
UNOBSERVED_NAMES = ("dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad")
#: the columns of a training demonstration: observed agent (image), then unobserved agent (probe motion)
DIM_NAMES = OBSERVED_NAMES + UNOBSERVED_NAMES
#: the observed agent's columns
OBSERVED_DIMS = tuple(range(len(OBSERVED_NAMES)))
_FEATURE_COLUMNS = ("area_m2", "centroid_lateral_m", "centroid_depth_m")
_MOMENT_COLUMN = "moment_normalised"
EndRule = Literal["status", "features"]


@dataclass(frozen=True)
class CutRule:
    """Thresholds of the alignment and cut (module docstring).

    Attributes:
        motion_threshold_m: position change from the first sample that counts as motion (m).
        motion_threshold_rad: orientation change that counts as motion (rad).
        centred_tolerance_m: |centroid_lateral| below which the seroma is centred (feature rule, m).
        centred_hold_s: how long the feature rule's centred condition must hold (s).
        min_samples: the fewest samples a cut demonstration may have.
        max_gap_s: the longest gap allowed between pose messages inside the cut (s).
        max_confidence_gap_s: the longest gap allowed between confidence messages inside the cut
            (s): the confidence node keeps only the newest frame and may skip some when the
            machine is busy; the moment changes slowly, so it is interpolated over longer gaps.
    """

    motion_threshold_m: float = 0.5e-3
    motion_threshold_rad: float = np.deg2rad(0.5)
    centred_tolerance_m: float = 1.0e-3
    centred_hold_s: float = 0.2
    min_samples: int = 10
    max_gap_s: float = 0.5
    max_confidence_gap_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("motion_threshold_m", "motion_threshold_rad", "centred_tolerance_m", "max_gap_s",
                     "max_confidence_gap_s"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not np.isfinite(self.centred_hold_s) or self.centred_hold_s < 0:
            raise ValueError(f"centred_hold_s must be >= 0, got {self.centred_hold_s!r}")
        if isinstance(self.min_samples, bool) or not isinstance(self.min_samples, int) or self.min_samples < 2:
            raise ValueError(f"min_samples must be an int >= 2, got {self.min_samples!r}")


@dataclass(frozen=True)
class Demonstration:
    """One training demonstration.

    Attributes:
        values: (T, D) the samples, columns `dim_names`, on a uniform time grid.
        times: (T,) s since the start (0 ... duration).
        dim_names: D names (`DIM_NAMES`).
        observed_dims: the observed agent's columns (`OBSERVED_DIMS`).
        source: the bag.
        start_time: the start in the bag's time (s since its first message).
        end_time: the centred end in the bag's time (s).
        end_rule: which rule found the end ("status" or "features").
        start_pose: (7,) the start pose [x, y, z, qx, qy, qz, qw] in the bag's pose frame.
    """

    values: np.ndarray
    times: np.ndarray
    dim_names: tuple[str, ...]
    observed_dims: tuple[int, ...]
    source: Path
    start_time: float
    end_time: float
    end_rule: EndRule
    start_pose: np.ndarray

    @property
    def duration(self) -> float:
        """The demonstration's duration (s)."""
        return float(self.times[-1])

    @property
    def sample_rate(self) -> float:
        """Samples per second of the uniform grid (Hz)."""
        return (len(self.times) - 1) / self.duration


def build_demonstration(record: DemonstrationRecord, rule: CutRule | None = None) -> Demonstration:
    """The training demonstration of one bag (module docstring).

    Args:
        record: the decoded bag.
        rule: thresholds; default `CutRule()`.

    Returns:
        The demonstration.

    Raises:
        SkippedBag: missing feature columns, too few aligned samples, a gap, no motion, no centred
            end, or too short a cut; ``reason`` says which.
    """
    rule = rule or CutRule()
    path = record.path
    features, confidence = record.features, record.confidence
    for series, topic, columns in ((features, "/us/features", (*_FEATURE_COLUMNS, "visible")),
                                   (confidence, "/us/confidence_moment", (_MOMENT_COLUMN,))):
        absent = [c for c in columns if c not in series.labels]
        if absent:
            raise SkippedBag(path, f"{topic} has no {', '.join(absent)} (labels: {', '.join(series.labels)})")

    pose_t, pose_rows = _strictly_increasing(record.poses)
    conf_t, conf_rows = _strictly_increasing(confidence)
    for topic, stamps in (("/probe/pose", pose_t), ("/us/confidence_moment", conf_t)):
        if len(stamps) < 2:
            raise SkippedBag(path, f"{topic} has all its messages at one time")
    lo, hi = max(pose_t[0], conf_t[0]), min(pose_t[-1], conf_t[-1])
    keep = (features.stamps >= lo) & (features.stamps <= hi)
    if keep.sum() < rule.min_samples:
        raise SkippedBag(path, f"only {int(keep.sum())} feature samples lie within the pose and confidence "
                               f"recordings (at least {rule.min_samples} needed)")
    t = features.stamps[keep]
    feats = features.values[keep]
    positions = np.column_stack([np.interp(t, pose_t, pose_rows[:, k]) for k in range(3)])
    rotations = _slerp(pose_t, pose_rows[:, 3:], t)
    moment = np.interp(t, conf_t, conf_rows[:, confidence.labels.index(_MOMENT_COLUMN)])

    start = _start_index(path, positions, rotations, rule)
    end, end_rule = _end_index(record, t, feats, features.labels, start, rule)
    n_cut = np.unique(t[start:end + 1]).size
    if n_cut < rule.min_samples:
        raise SkippedBag(path, f"the cut from the first motion (t = {t[start]:.3f} s) to centred "
                               f"(t = {t[end]:.3f} s) has {n_cut} samples (at least {rule.min_samples} needed)")
    for name, stamps, limit in (("/probe/pose", pose_t, rule.max_gap_s),
                                ("/us/confidence_moment", conf_t, rule.max_confidence_gap_s)):
        inside = stamps[(stamps >= t[start]) & (stamps <= t[end])]
        edges = np.concatenate([[t[start]], inside, [t[end]]])
        gap = float(np.max(np.diff(edges)))
        if gap > limit:
            raise SkippedBag(path, f"{name} has a gap of {gap:.3f} s inside the demonstration "
                                   f"(at most {limit} s allowed)")

    cut = slice(start, end + 1)
    rot0 = rotations[start]
    translation = rot0.inv().apply(positions[cut] - positions[start])
    rotation = (rot0.inv() * rotations[cut]).as_rotvec()
    columns = [feats[cut, features.labels.index(c)] for c in _FEATURE_COLUMNS] + [moment[cut]]
    raw = np.column_stack([*columns, translation, rotation])
    times, values = _uniform(t[cut] - t[start], raw)
    start_pose = np.concatenate([positions[start], rot0.as_quat()])
    return Demonstration(values=values, times=times, dim_names=DIM_NAMES, observed_dims=OBSERVED_DIMS, source=path,
                         start_time=float(t[start]), end_time=float(t[end]), end_rule=end_rule, start_pose=start_pose)


def build_demonstrations(
    records: Sequence[DemonstrationRecord], rule: CutRule | None = None
) -> tuple[list[Demonstration], list[SkippedBag]]:
    """`build_demonstration` for each record.

    Args:
        records: the decoded bags.
        rule: thresholds; default `CutRule()`.

    Returns:
        (demonstrations, skipped bags), each in the input order.
    """
    demos: list[Demonstration] = []
    skipped: list[SkippedBag] = []
    for record in records:
        try:
            demos.append(build_demonstration(record, rule))
        except SkippedBag as skip:
            skipped.append(skip)
    return demos, skipped


def _strictly_increasing(series: Series) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and rows with repeated stamps collapsed to the last message of each stamp."""
    stamps = series.stamps
    last = np.append(np.diff(stamps) > 0, True)
    return stamps[last], series.values[last]


def _slerp(stamps: np.ndarray, quats: np.ndarray, at: np.ndarray) -> Rotation:
    """Orientations at ``at`` (within the stamps' range) by slerp between the neighbouring poses."""
    return Slerp(stamps, Rotation.from_quat(quats))(np.clip(at, stamps[0], stamps[-1]))


def _start_index(path: Path, positions: np.ndarray, rotations: Rotation, rule: CutRule) -> int:
    moved = np.linalg.norm(positions - positions[0], axis=1) > rule.motion_threshold_m
    turned = (rotations[0].inv() * rotations).magnitude() > rule.motion_threshold_rad
    moving = np.flatnonzero(moved | turned)
    if moving.size == 0:
        raise SkippedBag(path, f"the probe never moves (less than {rule.motion_threshold_m * 1e3:g} mm and "
                               f"{np.rad2deg(rule.motion_threshold_rad):g} deg from its first pose)")
    return max(int(moving[0]) - 1, 0)


def _end_index(record: DemonstrationRecord, t: np.ndarray, feats: np.ndarray, labels: tuple[str, ...],
               start: int, rule: CutRule) -> tuple[int, EndRule]:
    path = record.path
    reports = [s for s in record.statuses if CENTRED_KEY in s.values]
    if reports:
        centred = [s.stamp for s in reports if s.values[CENTRED_KEY].strip().lower() == "true" and s.stamp >= t[start]]
        if not centred:
            raise SkippedBag(path, f"no centred end: /scan/status never reports {CENTRED_KEY} = true after the "
                                   f"first motion (t = {t[start]:.3f} s)")
        end = int(np.searchsorted(t, centred[0], side="right")) - 1
        return end, "status"
    ok = (feats[:, labels.index("visible")] > 0.5) & (np.abs(feats[:, labels.index("centroid_lateral_m")])
                                                      < rule.centred_tolerance_m)
    i = start + 1
    while i < len(t):
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(t) and ok[j + 1]:
            j += 1
        if t[j] - t[i] >= rule.centred_hold_s or j == len(t) - 1:
            return i, "features"
        i = j + 1
    raise SkippedBag(path, f"no centred end: the seroma is never visible with |centroid_lateral| < "
                           f"{rule.centred_tolerance_m * 1e3:g} mm for {rule.centred_hold_s:g} s "
                           "after the first motion")


def _uniform(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Resample (n, D) samples at non-decreasing ``times`` (0 first) onto a uniform grid (module
    docstring); samples logged at the same time (a clamped log time) count once, the last one."""
    last = np.append(np.diff(times) > 0, True)
    times, values = times[last], values[last]
    duration = float(times[-1])
    n = max(int(round(duration / float(np.median(np.diff(times))))) + 1, 2)
    grid = np.linspace(0.0, duration, n)
    return grid, np.column_stack([np.interp(grid, times, values[:, k]) for k in range(values.shape[1])])
