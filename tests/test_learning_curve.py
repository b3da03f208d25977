"""usscan learning-curve: the arguments, the nested training sets, the pairing, the table, the files.

The fast tests drive `run_curve` with a stand-in closed loop (it records what it is asked to scan
and answers with a fixed outcome per placement and method); the slow one runs the command on the
real ROS-free closed loop (demos 3, 5 on 2 placements).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from us_sim_bridge.scenario import generate_scenarios, load_scenarios
from usscan import cli
from usscan.scan import learning_curve as lc
from usscan.scan.closed_loop import Trial
from usscan.scan.table import wilson_interval


@pytest.fixture(scope="module")
def training():
    return lc.training_sets((3, 5), seed=11)


class StandInLoop:
    """Records (scenario, method) of every scan; fails the placements in ``failing`` with 'timeout'."""

    def __init__(self, failing: set[tuple[str, str]]) -> None:
        self.failing = failing
        self.calls: list[tuple[str, str]] = []

    def run(self, scenario, navigator, method):
        self.calls.append((scenario.name, method))
        ok = (scenario.name, method) not in self.failing
        return Trial(scenario.name, method, ok, "none" if ok else "timeout", "centred" if ok else "failed",
                     12.0, 5.5 if ok else 7.5, 5.0, 0.5, -0.5, True, 30.0, False)


# ---------------------------------------------------------------------- arguments
def test_parse_demos_sorts_the_counts():
    assert lc.parse_demos("25, 5,10,50") == (5, 10, 25, 50)


@pytest.mark.parametrize("text, words", [("2,5", ">= 3"), ("5,x", "not an integer"), ("5,7.5", "not an integer"),
                                         ("", "comma-separated"), ("5,5", "repeated")])
def test_parse_demos_refuses_bad_lists(text, words):
    with pytest.raises(ValueError, match=words):
        lc.parse_demos(text)


def test_parse_methods():
    assert lc.parse_methods("interval,iprompt,interval") == ("interval", "iprompt")
    for bad in ("servo", "", "ipromp"):
        with pytest.raises(ValueError, match="--methods"):
            lc.parse_methods(bad)


@pytest.mark.parametrize("options, words", [(["--demos", "2,5"], ">= 3"), (["--demos", "five"], "not an integer"),
                                            (["--placements", "0"], "--placements"),
                                            (["--seed", "7", "--train-seed", "7"], "--train-seed"),
                                            (["--methods", "servo"], "--methods")])
def test_the_command_refuses_bad_arguments_without_a_traceback(tmp_path, capsys, options, words):
    code = cli.main(["learning-curve", "--out", str(tmp_path / "out"), *options])
    err = capsys.readouterr().err
    assert code == 2
    assert "usscan learning-curve: error:" in err and words in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_the_help_names_the_options(capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["learning-curve", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for option in ("--demos", "--placements", "--seed", "--methods", "--out", "--rendered"):
        assert option in text


# ---------------------------------------------------------------------- training sets and placements
def test_the_training_sets_are_nested(training):
    small, large = training[3], training[5]
    assert small.names == large.names[:3] and len(large.names) == 5
    for a, b in zip(small.arrays, large.arrays):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(small.durations, large.durations[:3])


def test_a_training_set_does_not_depend_on_the_largest_count(training):
    alone = lc.training_sets((3,), seed=11)[3]
    assert alone.names == training[3].names
    for a, b in zip(alone.arrays, training[3].arrays):
        np.testing.assert_array_equal(a, b)


def test_the_placements_are_the_scenario_command_s_and_not_the_training_scenarios(training):
    placements = lc.curve_placements(4, 10, lambda s: True)
    assert [s.name for s in placements] == [s.name for s in generate_scenarios(4, 10)]
    assert not set(s.name for s in placements) & set(training[5].names)
    drawn = lc.curve_placements(2, 10, lambda s: s.seroma_radius_m > 0.0115)
    assert all(s.seroma_radius_m > 0.0115 for s in drawn)


# ---------------------------------------------------------------------- the trials
def test_every_n_scans_the_same_placements_with_models_of_its_own_set(training, monkeypatch):
    fitted = []

    def recording_fit(arrays, durations):
        fitted.append((len(arrays), arrays))
        return real_fit(arrays, durations)

    real_fit = lc.fit_models
    monkeypatch.setattr(lc, "fit_models", recording_fit)
    placements = generate_scenarios(2, seed=77)
    loop = StandInLoop(failing=set())
    seen = []
    trials = lc.run_curve(loop, placements, training, ("iprompt", "interval"), seen.append)
    assert seen == trials
    per_placement = [("servo", None)] + [(m, n) for n in (3, 5) for m in ("iprompt", "interval")]
    expected = [(s.name, m, n) for s in placements for m, n in per_placement]
    assert [(t["scenario"], t["method"], t["n_demos"]) for t in trials] == expected  # the servo once per placement
    assert loop.calls == [(name, m) for name, m, _ in expected]
    assert [count for count, _ in fitted] == [3, 5]
    for (_, arrays), n in zip(fitted, (3, 5)):
        for a, b in zip(arrays, training[n].arrays):
            np.testing.assert_array_equal(a, b)


def synthetic_trials():
    """Two placements, n in (3, 5): iprompt fails p1 at 3 and p2 at 5 (timeout); interval fails p1 at 3."""
    placements = generate_scenarios(2, seed=77)
    p1, p2 = (s.name for s in placements)
    failing = {(p1, "iprompt"), (p1, "interval")}
    loop = StandInLoop(failing)
    trials = []
    for n, fails in ((3, failing), (5, {(p2, "iprompt")})):
        loop.failing = fails
        trials += [lc.trial_record(loop.run(s, None, m), n) for s in placements for m in ("iprompt", "interval")]
    loop.failing = {(p2, "servo")}
    trials += [lc.trial_record(loop.run(s, None, "servo"), None) for s in placements]
    return trials, (p1, p2)


def test_the_table_counts_the_trials():
    trials, _ = synthetic_trials()
    cells = {(c.method, c.n_demos): c for c in lc.curve_table(trials, ("iprompt", "interval"), (3, 5))}
    assert list(cells) == [("iprompt", 3), ("iprompt", 5), ("interval", 3), ("interval", 5), ("servo", None)]
    assert (cells[("iprompt", 3)].rate.successes, cells[("iprompt", 3)].rate.trials) == (1, 2)
    assert (cells[("interval", 5)].rate.successes, cells[("interval", 5)].rate.trials) == (2, 2)
    assert cells[("interval", 3)].reasons == {"timeout": 1}
    assert cells[("interval", 5)].reasons == {}
    assert cells[("servo", None)].interval == wilson_interval(1, 2)
    assert cells[("iprompt", 5)].peak_force_max_n == 7.5
    assert cells[("interval", 5)].peak_force_max_n == 5.5
    assert cells[("interval", 5)].success_duration_s == 12.0
    assert cells[("interval", 5)].success_offset_mm == (0.5, 0.5)


def test_paired_changes_name_the_placements():
    trials, (p1, p2) = synthetic_trials()
    assert lc.paired_changes(trials, "iprompt", 3, 5) == ([p1], [p2])
    assert lc.paired_changes(trials, "interval", 3, 5) == ([p1], [])


def test_the_report_and_the_plot(tmp_path):
    trials, (p1, p2) = synthetic_trials()
    methods, demos = ("iprompt", "interval"), (3, 5)
    settings = {"placements": 2, "seed": 77, "train_seed": 11, "perception": "geometric", "wall_s": 60.0}
    cells = lc.curve_table(trials, methods, demos)
    text = lc.curve_markdown(cells, trials, methods, demos, settings)
    low, high = wilson_interval(1, 2)
    assert f"| iprompt | 1/2 (50 %) [{100 * low:.0f}-{100 * high:.0f} %] | 1/2 (50 %) [" in text
    assert "| interval | 1/2 (50 %) [" in text and "| 2/2 (100 %) [" in text
    assert "| servo (no demos) | 1/2 (50 %)" in text
    assert (f"| interval | 3 | 1/2 (50 %) | {100 * low:.0f}-{100 * high:.0f} % | timeout: 1 | 7.5 N | 0 | 12.0 | "
            "0.50 / 0.50 |") in text
    assert f"- iprompt: gained 1 ({p1}), lost 1 ({p2})" in text
    report = lc.write_report(tmp_path, trials, settings, methods, demos)
    assert report.read_text() == text
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000


# ---------------------------------------------------------------------- the command on the real closed loop
@pytest.mark.slow
def test_the_command_writes_a_paired_curve(tmp_path: Path, capsys):
    out = tmp_path / "curve"
    code = cli.main(["learning-curve", "--demos", "5,3", "--placements", "2", "--seed", "9400",
                     "--methods", "interval", "--out", str(out), "--no-progress"])
    assert code == 0
    doc = json.loads((out / "learning_curve.json").read_text())
    assert doc["settings"]["demos"] == [3, 5] and doc["settings"]["train_seed"] == 9401
    sets = doc["training_sets"]
    assert sets["3"] == sets["5"][:3] and len(sets["5"]) == 5
    placements = [s.name for s in load_scenarios(out / "placements.json")]
    assert doc["placements"] == placements and len(placements) == 2
    trials = doc["trials"]
    assert len(trials) == 2 * (1 + 2)
    for n in (None, 3, 5):
        assert [t["scenario"] for t in trials if t["n_demos"] == n] == placements  # paired
    for t in trials:
        assert {"n_demos", "method", "scenario", "success", "reason", "duration_s", "peak_force_n"} <= set(t)
        assert not t["force_limit_hit"]
    for row in doc["table"]:
        mine = [t for t in trials if t["method"] == row["method"] and t["n_demos"] == row["n_demos"]]
        assert row["trials"] == len(mine) and row["successes"] == sum(t["success"] for t in mine)
    text = (out / "learning_curve.md").read_text()
    for row in doc["table"]:
        if row["n_demos"] is not None:
            assert f"| {row['method']} | {row['n_demos']} | {row['successes']}/{row['trials']} (" in text
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert "trials in" in capsys.readouterr().out
