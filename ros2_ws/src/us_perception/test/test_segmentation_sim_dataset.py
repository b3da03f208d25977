"""Simulated training set: deterministic, grouped by scenario, with seroma-free and partial-contact frames."""
from __future__ import annotations

import numpy as np
import pytest
from us_sim_bridge.scenario import generate_scenarios, save_scenarios

from us_perception.sim_dataset import SimDataSpec, gel_gap, render_samples, surface_step


def test_same_spec_same_frames_and_groups():
    spec = SimDataSpec(scenario_count=3, poses_per_scenario=5, seed=11)
    a = render_samples(spec, progress=False, log=lambda _: None)
    b = render_samples(spec, progress=False, log=lambda _: None)
    assert len(a) == 15
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.image, y.image)
        np.testing.assert_array_equal(x.mask, y.mask)
    assert len({s.group for s in a}) == 3
    assert all(s.image.shape == (256, 256) and s.image.dtype == np.uint8 and s.mask.dtype == bool for s in a)
    other = render_samples(SimDataSpec(scenario_count=3, poses_per_scenario=5, seed=12), progress=False,
                           log=lambda _: None)
    assert not np.array_equal(a[0].image, other[0].image)


def test_set_has_seroma_free_frames_and_uncoupled_columns():
    samples = render_samples(SimDataSpec(scenario_count=8, poses_per_scenario=10, seed=3), progress=False,
                             log=lambda _: None)
    with_seroma = [s for s in samples if s.mask.any()]
    assert 0 < len(with_seroma) < len(samples)
    # partial contact: some frames have dark (uncoupled) columns from the face down
    dark_columns = [int((s.image[10:].mean(axis=0) < 3).sum()) for s in samples]
    assert any(d > 10 for d in dark_columns) and any(d == 0 for d in dark_columns)


def test_scenario_file_is_rendered(tmp_path):
    path = tmp_path / "sc.json"
    save_scenarios(path, generate_scenarios(2, seed=5, prefix="file_"))
    samples = render_samples(SimDataSpec(scenario_file=path, poses_per_scenario=2), progress=False,
                             log=lambda _: None)
    assert sorted({s.group for s in samples}) == ["file_001", "file_002"]


def test_helpers():
    polar, azimuth = surface_step(0.3, 1.0, 0.7, 0.0)
    assert (polar, azimuth) == pytest.approx((0.3, 1.0))
    polar, _ = surface_step(0.3, 1.0, 0.0, 0.1)  # heading 0 = towards larger polar angle
    assert polar == pytest.approx(0.4)
    gap = gel_gap(100, np.random.default_rng(0), (0.2, 0.2))
    assert gap.min() == 0.0 and gap.max() == 1.0 and np.count_nonzero(gap == 0.0) >= 20
    with pytest.raises(ValueError, match="poses_per_scenario"):
        SimDataSpec(poses_per_scenario=0)
