"""train_from_bags: the folder checks, what it asks select_parameters, the files it writes."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import us_promp_core
from us_promp_core.selection import Selection

from us_demonstrations import DIM_NAMES, MODEL_FILES, OBSERVED_DIMS, BagWriter, train_from_bags
from us_demonstrations.training import SCORED_DIMS

needs_select_parameters = pytest.mark.skipif(
    not hasattr(us_promp_core, "select_parameters"),
    reason="us_promp_core.select_parameters does not exist yet (issue 11, being written in us_promp_core)")


def demo_folder(make_bag, tmp_path: Path) -> Path:
    """4 usable fake scans (one at other rates, one ending by the feature rule), 1 corrupted, 1 never centred."""
    make_bag("demo_0", seed=0)
    make_bag("demo_1", seed=1, motion_s=3.5)
    make_bag("demo_2", seed=2, image_rate_hz=15.0, confidence_rate_hz=10.0, state_rate_hz=50.0, motion_s=2.5)
    make_bag("demo_3", seed=3, centred_status=None)
    make_bag("never_centred", seed=4, centred_status=False)
    corrupted = make_bag("corrupted", seed=5)
    (corrupted / "corrupted.mcap").write_bytes(np.random.default_rng(1).bytes(2048))
    return tmp_path / "bags"


def test_a_folder_without_usable_bags_is_a_clear_error(make_bag, tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    with BagWriter(bags, "empty"):
        pass
    make_bag("no_pose", omit_topics=["/probe/pose"])
    lines: list[str] = []
    with pytest.raises(ValueError, match=r"0 usable demonstration bag\(s\) under .* \(2 bag\(s\) found\), at least 3 "
                                         r"needed; skipped:") as info:
        train_from_bags(bags, tmp_path / "out", log=lines.append)
    assert "empty bag (no messages)" in str(info.value) and "missing required topic(s) /probe/pose" in str(info.value)
    assert any(line.startswith("skipped") and "no_pose" in line for line in lines)
    assert not (tmp_path / "out").exists()
    empty = tmp_path / "nothing"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"0 usable demonstration bag\(s\) .* \(0 bag\(s\) found\)"):
        train_from_bags(empty, tmp_path / "out", log=lines.append)
    with pytest.raises(FileNotFoundError):
        train_from_bags(tmp_path / "missing", tmp_path / "out", log=lines.append)


def test_two_usable_bags_are_not_enough(make_bag, tmp_path: Path) -> None:
    make_bag("a")
    make_bag("b", seed=1)
    with pytest.raises(ValueError, match=r"2 usable demonstration bag\(s\).*at least 3 needed"):
        train_from_bags(tmp_path / "bags", tmp_path / "out", log=lambda _: None)


def test_calls_select_parameters_with_the_training_arrays(make_bag, tmp_path: Path, monkeypatch) -> None:
    """A stand-in records what train_from_bags asks; the fit, files and summaries are real."""
    calls: list[dict[str, Any]] = []

    def stand_in(model_class, demos, observed_dims, *, folds=5, grid=None, noise=None, progress=False,
                 scored_dims=None):
        calls.append({"cls": model_class, "demos": demos, "observed": observed_dims, "folds": folds,
                      "scored": scored_dims})
        rows = tuple({"params": {"n_basis": n}, "relative_noise": 1e-3, "score": score, "fold_scores": [score]}
                     for n, score in ((6, 0.7), (8, 0.5)))
        return Selection(model_class=model_class, params={"n_basis": 8}, noise=np.full(4, 1e-6), relative_noise=1e-3,
                         score=0.5, table=rows, folds=min(folds, len(demos)), scoring="stand-in")

    monkeypatch.setattr(us_promp_core, "select_parameters", stand_in, raising=False)
    result = train_from_bags(demo_folder(make_bag, tmp_path), tmp_path / "out", folds=5, log=lambda _: None)
    assert [c["cls"] for c in calls] == [us_promp_core.IProMP, us_promp_core.IntervalIProMP]
    for call in calls:
        assert call["folds"] == 4 and list(call["observed"]) == list(OBSERVED_DIMS)
        assert [DIM_NAMES[d] for d in call["scored"]] == ["dx_m", "dz_m"] == [DIM_NAMES[d] for d in SCORED_DIMS]
        assert len(call["demos"]) == 4 and all(d.shape[1] == len(DIM_NAMES) for d in call["demos"])
    assert [d.source.name for d in result.demonstrations] == ["demo_0", "demo_1", "demo_2", "demo_3"]
    assert {s.path.name: s.reason.split(" (")[0] for s in result.skipped} == {
        "corrupted": "corrupted bag",
        "never_centred": "no centred end: /scan/status never reports centred = true after the first motion"}
    for name, path in result.model_files.items():
        model = us_promp_core.load_model(path)
        assert type(model).__name__ == name and path.name == MODEL_FILES[name]
        assert list(model.dim_names) == list(DIM_NAMES)
        assert np.allclose(sorted(model.durations), sorted(d.duration for d in result.demonstrations))
    summary = json.loads(result.training_json.read_text())
    assert summary["dim_names"] == list(DIM_NAMES) and summary["observed_dims"] == [0, 1, 2, 3]
    assert [Path(u["bag"]).name for u in summary["used"]] == ["demo_0", "demo_1", "demo_2", "demo_3"]
    assert [u["end_rule"] for u in summary["used"]] == ["status", "status", "status", "features"]
    model = summary["models"]["IProMP"]
    assert model["file"] == "iprompt.npz" and model["params"] == {"n_basis": 8} and model["noise"] == [1e-6] * 4
    assert model["score"] == 0.5 and model["n_candidates"] == 2 and model["folds"] == 4
    assert [row["params"]["n_basis"] for row in model["best_candidates"]] == [8, 6]     # best first
    text = result.summary_md.read_text()
    assert "never_centred" in text and "corrupted bag" in text and "n_basis = 8" in text
    assert result.summary_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@needs_select_parameters
def test_train_from_bags_end_to_end(make_bag, tmp_path: Path) -> None:
    lines: list[str] = []
    result = train_from_bags(demo_folder(make_bag, tmp_path), tmp_path / "models", folds=3, log=lines.append)
    assert len(result.demonstrations) == 4 and len(result.skipped) == 2
    for name, selection in result.selections.items():
        model = us_promp_core.load_model(result.model_files[name])
        assert type(model).__name__ == name
        refit = type(model)(**selection.params)
        assert refit.n_basis == model.n_basis
        prediction = model.condition(np.array([0.0]), result.demonstrations[0].values[:1, list(OBSERVED_DIMS)],
                                     noise=selection.noise).mean_trajectory(np.linspace(0, 1, 5))
        assert prediction.shape == (5, len(DIM_NAMES)) and np.all(np.isfinite(prediction))
    summary = json.loads(result.training_json.read_text())
    assert set(summary["models"]) == {"IProMP", "IntervalIProMP"}
    assert any("skipped" in line and "never_centred" in line for line in lines)
