"""The simulation study (usscan study): definitions, the CV shortcut, and the pipeline end to end."""
import argparse
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from usscan import study
from usscan.study.data import (
    FeatureScaler, StudyDemo, fractions_from_percent, make_demos, observed_indices, rmse_mm,
)
from usscan.study.params import IntervalParams, load_selected


@pytest.fixture(scope="module")
def demos():
    return make_demos(12, scenario_seed=77, expert_seed=78, prefix="t")


def test_rmse_is_root_mean_squared_euclidean_error():
    truth = np.zeros((4, 3))
    predicted = np.array([[3.0, 4.0, 0.0]] * 2 + [[0.0, 0.0, 0.0]] * 2)
    assert rmse_mm(predicted, truth) == pytest.approx(np.sqrt(25.0 / 2))
    with pytest.raises(ValueError, match="shape"):
        rmse_mm(predicted[:3], truth)


def test_observed_prefix_is_the_first_fraction_at_the_stride(demos):
    demo = demos[0]
    index = observed_indices(demo, 0.5, 3)
    seen = np.flatnonzero(demo.times_s <= 0.5 * demo.duration_s)
    np.testing.assert_array_equal(index, seen[::3])
    assert 0.3 * len(demo.times_s) < seen.size < 0.7 * len(demo.times_s)
    assert observed_indices(demo, 1.0, 1).size == len(demo.times_s)
    with pytest.raises(ValueError, match="fraction"):
        observed_indices(demo, 0.0, 1)
    with pytest.raises(ValueError, match="stride"):
        observed_indices(demo, 0.5, 0)
    np.testing.assert_allclose(fractions_from_percent(5, 100, 5), np.arange(1, 21) / 20)
    with pytest.raises(ValueError, match="fractions"):
        fractions_from_percent(0, 100, 5)


def test_features_are_standardised_on_training_samples_only(demos):
    scaler = FeatureScaler.fit(demos[:8])
    samples = np.concatenate([scaler.state(d) for d in demos[:8]])
    np.testing.assert_allclose(samples[:, :3].mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(samples[:, :3].std(axis=0), 1.0, atol=1e-9)
    np.testing.assert_array_equal(samples[:, 3:], np.concatenate([d.robot_mm for d in demos[:8]]))
    held_out = np.concatenate([scaler.state(d) for d in demos[8:]])
    assert np.abs(held_out[:, :3].mean(axis=0)).max() > 1e-6  # not re-standardised on test data
    with pytest.raises(ValueError, match="at least 2"):
        FeatureScaler.fit(demos[:1])
    constant = StudyDemo("c", demos[0].times_s, np.ones_like(demos[0].raw_state))
    with pytest.raises(ValueError, match="constant"):
        FeatureScaler.fit([constant, constant])


def _namespace(**overrides):
    parser = argparse.ArgumentParser()
    study.add_arguments(parser)
    args = parser.parse_args([])
    for key, value in overrides.items():
        setattr(args, key, value)
    return args


def test_bad_options_are_rejected(tmp_path):
    with pytest.raises(ValueError, match="--train"):
        study.run(_namespace(train=1, out=tmp_path, params=tmp_path / "p.json"))
    with pytest.raises(ValueError, match="--folds"):
        study.run(_namespace(train=4, folds=5, out=tmp_path, params=tmp_path / "p.json"))
    with pytest.raises(ValueError, match="--variants"):
        study.run(_namespace(variants="sideways", out=tmp_path, params=tmp_path / "p.json"))
    with pytest.raises(ValueError, match="upper width"):
        IntervalParams(10, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1e-3)
    bad = tmp_path / "bad.json"
    bad.write_text('{"version": 1, "ipromp": {"n_basis": 10}}')
    with pytest.raises(ValueError, match="missing or unexpected"):
        load_selected(bad)


def test_study_pipeline_end_to_end_on_a_small_case(tmp_path):
    out, params = tmp_path / "study", tmp_path / "selected_params.json"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    command = [sys.executable, "-m", "usscan", "study", "--train", "30", "--test", "5", "--seeds", "1",
               "--fractions", "5:95:30", "--select", "--folds", "2", "--widths", "0.5,2", "--ridges", "1e-6",
               "--cov-regs", "1e-4", "--noises", "1e-3", "--gammas", "10,100", "--out", str(out),
               "--params", str(params), "--no-progress"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    selected = load_selected(params)
    assert selected.interval.upper_width > selected.interval.lower_width
    assert selected.selection["configurations_scored"] == {"ipromp": 2, "interval": 2}

    doc = json.loads((out / "study.json").read_text())
    fractions = [0.05, 0.35, 0.65, 0.95]
    assert doc["config"]["fractions"] == fractions
    for variant in ("true_phase", "estimated_phase"):
        summary = doc["summary"][variant]
        for method in ("ipromp", "interval", "interval_upper", "interval_lower", "interval_equal_blend", "ipromp_prior"):
            for metric in ("rmse_3d_mm", "rmse_in_plane_mm"):
                stats = summary[method][metric]
                assert len(stats["mean"]) == len(stats["sd"]) == 4
                assert np.array(stats["per_seed_mean"]).shape == (1, 4)
                assert all(v > 0 for v in stats["mean"])
        for method in ("ipromp", "interval"):  # the in-plane error is part of the 3-D error
            assert all(a <= b + 1e-9 for a, b in zip(summary[method]["rmse_in_plane_mm"]["mean"],
                                                     summary[method]["rmse_3d_mm"]["mean"]))
            assert np.array(doc["per_placement"][variant][method]["rmse_3d_mm"]).shape == (1, 5, 4)
        assert len(summary["interval_vs_ipromp"]["rmse_3d_mm"]["relative_improvement_pct"]) == 4
        assert all(0.0 <= a <= 1.0 for a in summary["interval_alpha_mean"])
    # more of the trajectory observed -> better in-plane prediction (the part the features determine)
    for variant in ("true_phase", "estimated_phase"):
        for method in ("ipromp", "interval"):
            mean = doc["summary"][variant][method]["rmse_in_plane_mm"]["mean"]
            assert np.mean(mean[2:]) < 0.8 * np.mean(mean[:2]), (variant, method, mean)
            assert mean[-1] < mean[0], (variant, method, mean)
    # conditioning on the image features beats the demonstrations' mean once much is seen
    for variant in ("true_phase", "estimated_phase"):
        prior = doc["summary"][variant]["ipromp_prior"]["rmse_in_plane_mm"]["mean"]
        assert len(set(prior)) == 1  # the prior does not depend on the observed fraction
        assert doc["summary"][variant]["ipromp"]["rmse_in_plane_mm"]["mean"][-1] < 0.5 * prior[-1]
    # an unknown duration costs most when little is seen, and little once most of the scan is seen
    true_phase = doc["summary"]["true_phase"]["ipromp"]["rmse_in_plane_mm"]["mean"]
    estimated = doc["summary"]["estimated_phase"]["ipromp"]["rmse_in_plane_mm"]["mean"]
    assert estimated[0] > 1.5 * true_phase[0]
    assert estimated[-1] < 1.5 * true_phase[-1]

    table = (out / "study.md").read_text()
    for percent in (5, 35, 65, 95):  # one row per phase variant
        assert sum(line.startswith(f"| {percent} % |") for line in table.splitlines()) == 2
    assert "fixed 0.5 blend" in table
    assert "17.83" in table
    png = (out / "study.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
