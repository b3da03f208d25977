"""build_demonstration on hand-made records: alignment, first motion, centred end, start probe frame."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from us_demonstrations import (DIM_NAMES, FEATURE_LABELS, MOMENT_LABELS, OBSERVED_DIMS, BagMetadata, CutRule,
                               DemonstrationRecord, Series, SkippedBag, StatusSample, build_demonstration, read_bag)
from us_demonstrations.bag_reader import POSE_LABELS

SPEED = 0.020          # m/s along world z from t = 1 s
SPIN = 0.1             # rad/s about the probe's own z from t = 1 s
R0 = Rotation.from_euler("x", 90, degrees=True)
P0 = np.array([0.1, 0.2, 0.3])


def lateral(t: np.ndarray) -> np.ndarray:
    return np.where(t < 1.0, 0.01, np.maximum(0.01 * (1 - (t - 1.0) / 1.5), 0.0))


def hand_made_record(centred_at: float | None = 2.5, visible: np.ndarray | None = None) -> DemonstrationRecord:
    """Features at 20 Hz (0..3 s), poses at 50 Hz, confidence at 10 Hz; rest until t = 1 s, then the
    probe moves along world z and spins about its beam; centred (lateral = 0) from t = 2.5 s."""
    tf = np.round(np.arange(61) * 0.05, 9)
    vis = np.ones_like(tf) if visible is None else visible
    features = Series(tf, np.column_stack([1e-4 + 1e-5 * tf, lateral(tf), 0.02 + 0.001 * tf, vis]), FEATURE_LABELS)
    tp = np.round(np.arange(151) * 0.02, 9)
    moving = np.maximum(tp - 1.0, 0.0)
    positions = P0 + np.outer(SPEED * moving, [0.0, 0.0, 1.0])
    quats = (R0 * Rotation.from_rotvec(np.outer(SPIN * moving, [0.0, 0.0, 1.0]))).as_quat()
    poses = Series(tp, np.column_stack([positions, quats]), POSE_LABELS)
    tc = np.round(np.arange(31) * 0.1, 9)
    confidence = Series(tc, np.column_stack([1e6 * tc, 0.1 + 0.01 * tc, 0.5 + 0 * tc]), MOMENT_LABELS)
    statuses = () if centred_at is None else tuple(
        StatusSample(stamp=float(s), level=0, name="clinician", message="",
                     values={"centred": str(s >= centred_at).lower()})
        for s in np.round(np.arange(31) * 0.1, 9))
    return DemonstrationRecord(path=Path("hand_made"), start_time_ns=0, topic_types={}, message_counts={},
                               metadata=BagMetadata(), features=features, confidence=confidence, poses=poses,
                               pose_frame="world", statuses=statuses)


def test_cut_from_first_motion_to_the_centred_status() -> None:
    demo = build_demonstration(hand_made_record())
    # first moving feature sample: t = 1.05 (1 mm > 0.5 mm); the start is the one before, t = 1.0;
    # the clinician says centred at t = 2.5: the last feature sample at or before it
    assert demo.start_time == pytest.approx(1.0) and demo.end_time == pytest.approx(2.5)
    assert demo.end_rule == "status"
    assert demo.dim_names == DIM_NAMES and demo.observed_dims == OBSERVED_DIMS == (0, 1, 2, 3)
    assert demo.values.shape == (31, 10)
    assert np.allclose(demo.times, np.linspace(0.0, 1.5, 31))
    assert demo.duration == pytest.approx(1.5) and demo.sample_rate == pytest.approx(20.0)
    t = demo.times + 1.0
    names = list(DIM_NAMES)
    assert np.allclose(demo.values[:, names.index("centroid_lateral_m")], lateral(t), atol=1e-12)
    assert np.allclose(demo.values[:, names.index("area_m2")], 1e-4 + 1e-5 * t)
    # confidence at 10 Hz, interpolated at the 20 Hz image times
    assert np.allclose(demo.values[:, names.index("confidence_moment_normalised")], 0.1 + 0.01 * t)
    assert np.allclose(demo.start_pose[:3], P0) and np.allclose(abs(demo.start_pose[3:] @ R0.as_quat()), 1.0)


def test_probe_motion_is_in_the_start_probe_frame() -> None:
    demo = build_demonstration(hand_made_record())
    moved = SPEED * demo.times
    # world z is the start probe frame's y axis (R0 = 90 deg about x); the spin is about the probe z
    assert np.allclose(demo.values[:, 4:7], np.column_stack([0 * moved, moved, 0 * moved]), atol=1e-12)
    assert np.allclose(demo.values[:, 7:10], np.column_stack([0 * moved, 0 * moved, SPIN * demo.times]), atol=1e-12)
    assert np.all(demo.values[0, 4:] == 0.0)


def test_feature_rule_without_status() -> None:
    demo = build_demonstration(hand_made_record(centred_at=None), CutRule(centred_tolerance_m=0.8e-3))
    # |lateral| < 0.8 mm from t = 2.4 s (0.67 mm; 1.0 mm at 2.35 s) on, holding to the end
    assert demo.end_rule == "features" and demo.end_time == pytest.approx(2.4)
    tight = build_demonstration(hand_made_record(centred_at=None), CutRule(centred_tolerance_m=1e-4))
    assert tight.end_time == pytest.approx(2.5)


def test_feature_rule_needs_visible_and_a_hold() -> None:
    tf = np.round(np.arange(61) * 0.05, 9)
    visible = np.where((tf >= 2.4) & (tf < 2.6), 0.0, 1.0)   # lost between 2.4 and 2.6 s
    demo = build_demonstration(hand_made_record(centred_at=None, visible=visible))
    assert demo.end_time == pytest.approx(2.6)
    blip = visible.copy()
    blip[tf >= 2.65] = 0.0                                   # only 2.6 s centred and visible: shorter than the hold
    with pytest.raises(SkippedBag, match="no centred end: the seroma is never visible"):
        build_demonstration(hand_made_record(centred_at=None, visible=blip))


def test_unusable_records_are_skipped_with_their_reason() -> None:
    with pytest.raises(SkippedBag, match="never reports centred = true"):
        build_demonstration(hand_made_record(centred_at=99.0))
    record = hand_made_record()
    still = replace(record, poses=Series(record.poses.stamps, np.tile(record.poses.values[0], (151, 1)), POSE_LABELS))
    with pytest.raises(SkippedBag, match="the probe never moves"):
        build_demonstration(still)
    sparse = replace(record, confidence=Series(record.confidence.stamps[[0, 1, 29, 30]],
                                               record.confidence.values[[0, 1, 29, 30]], MOMENT_LABELS))
    with pytest.raises(SkippedBag, match="/us/confidence_moment has a gap of 1.500 s"):
        build_demonstration(sparse)
    keep = np.r_[0:15, 23:31]  # confidence missing for 0.9 s (1.4 -> 2.3 s): interpolated, kept
    skipping = replace(record, confidence=Series(record.confidence.stamps[keep], record.confidence.values[keep],
                                                 MOMENT_LABELS))
    assert build_demonstration(skipping).values.shape == build_demonstration(record).values.shape
    with pytest.raises(SkippedBag, match="gap of 0.900 s"):
        build_demonstration(skipping, CutRule(max_confidence_gap_s=0.5))
    with pytest.raises(SkippedBag, match="has 31 samples .at least 40 needed"):
        build_demonstration(record, CutRule(min_samples=40))
    one_column = Series(record.confidence.stamps, record.confidence.values[:, :1], ("moment",))
    unlabelled = replace(record, confidence=one_column)
    with pytest.raises(SkippedBag, match="/us/confidence_moment has no moment_normalised"):
        build_demonstration(unlabelled)
    with pytest.raises(ValueError, match="motion_threshold_m"):
        CutRule(motion_threshold_m=0.0)


def test_other_rates_give_the_same_demonstration(make_bag) -> None:
    """The same fake scan recorded at 30 Hz / 100 Hz and at 12 Hz images / 8 Hz confidence / 40 Hz state."""
    fast = build_demonstration(read_bag(make_bag("fast", seed=4)))
    slow = build_demonstration(read_bag(make_bag("slow", seed=4, image_rate_hz=12.0, confidence_rate_hz=8.0,
                                                 state_rate_hz=40.0)))
    assert fast.sample_rate == pytest.approx(30.0, rel=0.05) and slow.sample_rate == pytest.approx(12.0, rel=0.05)
    assert np.all(np.diff(slow.times) > 0) and np.allclose(np.diff(slow.times), slow.times[1])
    assert abs(fast.duration - slow.duration) < 0.12
    for d in range(len(DIM_NAMES)):
        on_fast = np.interp(np.linspace(0, 1, 50), np.linspace(0, 1, len(fast.times)), fast.values[:, d])
        on_slow = np.interp(np.linspace(0, 1, 50), np.linspace(0, 1, len(slow.times)), slow.values[:, d])
        assert np.max(np.abs(on_fast - on_slow)) <= 0.08 * np.ptp(fast.values[:, d]) + 1e-15, DIM_NAMES[d]
    # the fake scan ends exactly centred, status rule
    assert fast.end_rule == slow.end_rule == "status"
    assert abs(fast.values[-1, 1]) < 1e-4 and abs(slow.values[-1, 1]) < 1e-3
