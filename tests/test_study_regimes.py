"""The regime study (usscan study --regimes, issue 14): its parts and the --quick run end to end."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from us_promp_core import IProMP, select_parameters
from usscan.study.bma import bma_average, bma_weights
from usscan.study.data import OBSERVED_DIMS, STATE_NAMES, FeatureScaler, fractions_from_percent, make_demos
from usscan.study.dual_width import DualWidthBasis, dual_width_class
from usscan.study.eval import evaluate_placement
from usscan.study.misspecification import misspecification_scores
from usscan.study.paired import low_fraction_mean, paired
from usscan.study.params import IntervalParams, IProMPParams
from usscan.study.regime_data import from_study_demos, fit_models
from usscan.study.regime_eval import TestDemo as ObservedDemo, evaluate, single_run

IPROMP = IProMPParams(15, 4.0, 1e-6, 1e-5, 1e-3)
INTERVAL = IntervalParams(15, 4.0, 0.5, 1e-6, 1.0, 1e-5, 10.0, 1e-3)


@pytest.fixture(scope="module")
def geometric():
    train = make_demos(14, scenario_seed=91, expert_seed=92, prefix="tr")
    test = make_demos(3, scenario_seed=93, expert_seed=94, prefix="te")
    return train, test


def _family(rng, n, slope):
    """Toy demos (T, 2): observed y = a z, robot r = slope * a * z^2, a random per demo."""
    out = []
    for _ in range(n):
        z = np.linspace(0.0, 1.0, 60)
        a = rng.normal(1.0, 0.3)
        out.append(np.column_stack([a * z, slope * a * z**2]) + rng.normal(0.0, 0.01, (60, 2)))
    return out


def test_bma_weights_sum_to_one_and_favour_the_model_that_generated_the_data():
    np.testing.assert_allclose(bma_weights(np.array([[0.0, -1e4], [0.0, 0.0]])).sum(axis=0), 1.0)
    assert bma_weights(np.array([[-1e6], [-1e6 + 3.0]]))[1, 0] == pytest.approx(1.0 / (1.0 + np.exp(-3.0)))
    with pytest.raises(ValueError, match="finite"):
        bma_weights(np.array([[np.inf], [0.0]]))
    np.testing.assert_allclose(bma_average(np.array([[0.25], [0.75]]), np.array([[[4.0]], [[0.0]]])), [[1.0]])

    rng = np.random.default_rng(0)
    # two models of the same observed dim: family A has y = a z, family B y = a z + 0.5
    family_a = _family(rng, 20, 2.0)
    family_b = [d + np.array([0.5, 0.0]) for d in _family(rng, 20, 2.0)]
    model_a = IProMP(n_basis=6).fit(family_a, [0])
    model_b = IProMP(n_basis=6).fit(family_b, [0])
    truth = _family(np.random.default_rng(7), 1, 2.0)[0]  # from family A
    times = np.linspace(0.0, 1.0, 60)
    demo = ObservedDemo("a", times, np.column_stack([truth[:, 1], np.zeros((60, 2))]), np.arange(0, 60, 3),
                    truth[::3, :1])
    counts = demo.counts(np.array([0.05, 0.3, 1.0]))
    evidence = np.stack([single_run(m, 1e-4, demo, counts).log_evidence for m in (model_a, model_b)])
    weights = bma_weights(evidence)
    np.testing.assert_allclose(weights.sum(axis=0), 1.0)
    assert weights[0, -1] > 0.99 and weights[0, -1] >= weights[0, 0]


def test_fast_true_phase_scoring_equals_the_study_evaluation(geometric):
    train, test = geometric
    fractions = fractions_from_percent(5, 100, 15)
    data = from_study_demos(train, test, 3)
    models, scaler = fit_models(data, IPROMP, INTERVAL)
    study_scaler = FeatureScaler.fit(train)
    states = [study_scaler.state(d) for d in train]
    ipromp = IPROMP.model().fit(states, list(OBSERVED_DIMS), dim_names=list(STATE_NAMES), sample_rate=30.0)
    interval = INTERVAL.model().fit(states, list(OBSERVED_DIMS), dim_names=list(STATE_NAMES), sample_rate=30.0)
    for raw, demo in zip(data.test, test):
        reference = evaluate_placement(ipromp, IPROMP.noise, interval, INTERVAL.noise, demo, study_scaler, fractions, 3,
                                       "true_phase")
        mine = evaluate(models, scaler.test(raw), fractions, "true_phase")
        for theirs, ours in (("ipromp", "ipromp"), ("interval", "interval"), ("interval_upper", "upper"),
                             ("interval_lower", "lower")):
            for metric in ("rmse_in_plane_mm", "rmse_3d_mm"):
                np.testing.assert_allclose(mine.values[ours][metric], reference.scores[theirs][metric], atol=1e-9)
        np.testing.assert_allclose(mine.alpha, reference.alpha, atol=1e-9)
        assert np.all((mine.bma_upper >= 0) & (mine.bma_upper <= 1))
        # BMA lies between its two models' predictions, so never worse than the worse of them
        worst = np.maximum(mine.values["upper"]["rmse_in_plane_mm"], mine.values["lower"]["rmse_in_plane_mm"])
        assert np.all(mine.values["bma"]["rmse_in_plane_mm"] <= worst + 1e-9)


def test_estimated_phase_scores_every_method_with_its_own_duration(geometric):
    train, test = geometric
    data = from_study_demos(train, test[:1], 3)
    dual = dual_width_class(0.125)
    from usscan.study.regime_data import DualParams
    models, scaler = fit_models(data, IPROMP, INTERVAL, DualParams(15, 4.0, 0.125, 1e-2, 1e-5, 1e-3))
    assert isinstance(models.dual, dual)
    scores = evaluate(models, scaler.test(data.test[0]), np.array([0.25, 0.55]), "estimated_phase")
    assert set(scores.values) == {"ipromp", "interval", "upper", "lower", "dual", "bma"}
    low, high = 0.75 * data.durations_s.min(), 1.25 * data.durations_s.max()
    for method in ("ipromp", "interval", "upper", "lower", "dual"):
        assert np.all((scores.duration_s[method] >= low - 1e-9) & (scores.duration_s[method] <= high + 1e-9))
    core = evaluate(models, scaler.test(data.test[0]), np.array([0.25]), "estimated_phase", ("ipromp", "interval"))
    assert set(core.values) == {"ipromp", "interval"} and core.bma_upper is None


def _wave_set(seed, n_train, n_test):
    """Toy regime data: observed y = a sin(3 pi z) + b; robot (10 a sin(3 pi z), b, 5 (a + b) cos(3 pi z)) mm."""
    from usscan.study.regime_data import RawTest, RegimeSet

    rng = np.random.default_rng(seed)
    times = np.arange(91) / 30.0
    z = times / times[-1]

    def one():
        a, b = rng.normal(1.0, 0.3), rng.normal(0.0, 0.3)
        wave = np.sin(3 * np.pi * z)
        return np.column_stack([a * wave + b, 10 * a * wave, np.full_like(z, b), 5 * (a + b) * np.cos(3 * np.pi * z)]) \
            + rng.normal(0.0, 0.01, (z.size, 4))

    train = [one() for _ in range(n_train)]
    tests = [RawTest(f"t{i}", times, d[:, 1:], np.arange(0, 91, 3), d[::3, :1]) for i, d in enumerate(
        one() for _ in range(n_test))]
    return RegimeSet(train, np.full(n_train, times[-1]), tests, ("y",))


def test_a_misspecified_basis_does_worse_than_the_selected_one():
    data = _wave_set(5, 20, 6)
    fractions = fractions_from_percent(5, 55, 25)
    chosen = select_parameters(IProMP, data.train, [0], folds=4, stride=3, fractions=tuple(fractions), scored_dims=[1, 3],
                               grid={"n_basis": (3, 15), "width": (4.0,), "ridge": (1e-6,), "cov_reg": (1e-5,),
                                     "noise": (1e-3,)})
    assert chosen.params["n_basis"] == 15  # three wide functions cannot follow the wave
    cells = misspecification_scores(data, (3, 15), (4.0,), IPROMP, 10.0, 0.5, fractions)
    misspecified, selected = (low_fraction_mean(cells[(n, 4.0)]["ipromp"], fractions) for n in (3, 15))
    assert misspecified.mean() > 2.0 * selected.mean()
    assert np.all(misspecified > selected)
    assert set(cells[(15, 4.0)]) == {"ipromp", "interval", "bma", "dual", "upper", "lower"}
    # cells share their single models: the upper model of width 2 is the iProMP of width 4, and so on
    shared = misspecification_scores(data, (15,), (2.0, 8.0), IPROMP, 10.0, 0.5, fractions)
    np.testing.assert_allclose(shared[(15, 2.0)]["upper"], cells[(15, 4.0)]["ipromp"])
    np.testing.assert_allclose(shared[(15, 8.0)]["lower"], cells[(15, 4.0)]["ipromp"])


def test_dual_width_basis_holds_both_widths_and_is_cross_validated():
    basis = DualWidthBasis(5, 0.5, 0.1)
    rows = basis(np.linspace(0.0, 1.0, 7))
    assert rows.shape == (7, 10) and basis.n_basis == 10
    np.testing.assert_allclose(rows.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="narrow"):
        DualWidthBasis(5, 0.1, 0.5)
    rng = np.random.default_rng(3)
    demos = _family(rng, 9, 2.0)
    cls = dual_width_class(0.25)
    model = cls(n_basis=6, width=0.4).fit(demos, [0])
    assert model.n_basis == 12 and model.weight_mean.size == 24
    post = model.condition([0.1, 0.5], [[0.1], [0.5]], 1e-4)
    assert post.mean_trajectory(np.linspace(0, 1, 5)).shape == (5, 2)
    chosen = select_parameters(cls, demos, [0], folds=3, grid={"n_basis": (6,), "width": (2.0,), "ridge": (1e-6, 1e-2),
                                                                "cov_reg": (1e-4,), "noise": (1e-3,)})
    assert isinstance(chosen.model(), cls) and chosen.params["ridge"] in (1e-6, 1e-2)


def test_paired_difference_has_a_t_interval():
    a = np.array([1.0, 1.2, 0.9, 1.1, 1.3])
    b = a - np.array([0.1, 0.12, 0.08, 0.11, 0.09])
    result = paired(a, b)
    assert result["difference"] == pytest.approx(0.1)
    assert result["ci95"][0] < 0.1 < result["ci95"][1] and result["significant"]
    assert result["other_lower_share"] == 1.0
    assert result["improvement_pct"] == pytest.approx(100 * 0.1 / a.mean(), abs=0.01)
    assert not paired(a, a + np.array([0.1, -0.1, 0.05, -0.05, 0.0]))["significant"]
    with pytest.raises(ValueError):
        paired(a, b[:3])
    assert low_fraction_mean(np.array([[1.0, 3.0, 100.0]]), np.array([0.05, 0.55, 0.6]))[0] == 2.0


def test_rendered_features_follow_the_perfect_segmentation():
    from us_sim_bridge.scenario import generate_scenarios
    from us_sim_bridge.expert import demonstrate_scenarios
    from usscan.study.image_features import FramePerception, render_demonstration

    scenarios = generate_scenarios(1, 1000, prefix="train")
    demo = demonstrate_scenarios(scenarios, 2000)[0]
    rendered = render_demonstration(scenarios[0], demo, 40, FramePerception())
    assert rendered.features.shape == (rendered.index.size, 4) and rendered.index[0] == 0
    assert rendered.visible.mean() > 0.5
    seen = rendered.visible
    assert np.abs(rendered.features[seen, 1] - rendered.true_features[seen, 1]).max() < 1.5  # lateral, mm
    assert np.all((rendered.features[:, 3] > 0.0) & (rendered.features[:, 3] <= 0.25))  # moment_normalised


def test_quick_regimes_run_writes_the_files_and_the_schema(tmp_path):
    out = tmp_path / "regimes"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    command = [sys.executable, "-m", "usscan", "study", "--regimes", "--quick", "--workers", "1", "--out", str(out),
               "--no-progress"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    doc = json.loads((out / "regimes.json").read_text())
    assert doc["format"] == "usscan-study-regimes" and doc["version"] == 1
    for key in ("config", "runtime_s", "headline", "misspecification", "few_demos", "image_features", "phase",
                "beyond_paper", "answer"):
        assert key in doc, key
    for phase in ("true_phase", "estimated_phase"):
        block = doc["headline"][phase]
        assert set(block["low_fraction_mean_mm"]) >= {"ipromp", "interval", "bma", "dual"}
        c = block["comparisons"]["ipromp_vs_interval"]
        assert c["ci95"][0] <= c["difference"] <= c["ci95"][1] and c["n"] == 4
        assert doc["beyond_paper"][phase]["best"] in ("ipromp", "interval", "bma", "dual")
    cells = doc["misspecification"]["cells"]
    assert {(c["n_basis"], c["width"]) for c in cells} == {(8, 1.0), (8, 4.0), (15, 1.0), (15, 4.0)}
    assert [r["train_demos"] for r in doc["few_demos"]["rows"]] == [5, 12]
    assert doc["image_features"]["perception"]["0"]["test"]["frames"] > 0
    assert set(doc["image_features"]["with_vs_without_moment_true_phase"]) == {"ipromp", "interval"}
    assert len(doc["phase"]["rows"]) == 4 and doc["answer"]
    table = (out / "regimes.md").read_text()
    assert "## Plain answer" in table and "## Misspecification" in table
    png = (out / "misspecification.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_worker_processes_give_the_numbers_of_one_process():
    from usscan.study.regimes import RegimeConfig, run_all
    from usscan.study.selection import SelectionGrid

    config = RegimeConfig(seeds=(0, 1), train=8, test=2, fractions=(0.05, 0.3, 0.55), estimated_fractions=(0.05, 0.55),
                          stride=3, n_basis=15, folds=3, grid=SelectionGrid((1.0, 4.0), (1e-6,), (1e-5,), (1e-3,), (10.0,)),
                          ipromp=IPROMP, interval=INTERVAL, mis_n_basis=(8,), mis_widths=(2.0,), parts=("misspecification",))
    inline, _ = run_all(config, 1, progress=False)
    pooled, seconds = run_all(config, 2, progress=False)
    assert set(pooled["misspecification"]) == {(0,), (1,)} and seconds["misspecification"] > 0
    for seed in ((0,), (1,)):
        for method, values in inline["misspecification"][seed][(8, 2.0)].items():
            np.testing.assert_array_equal(pooled["misspecification"][seed][(8, 2.0)][method], values)
