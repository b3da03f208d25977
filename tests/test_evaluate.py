"""usscan evaluate: Table I and the Wilson interval, the judging of a scan (no ROS); and the command on
two placements with both learned methods headless (two jobs, one graph start each), writing
results.json with the required fields, the table, the report and the plots, with a trial equal to
the same scan run alone."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from us_sim_bridge.scenario import generate_scenarios, save_scenarios
from usscan.scan.closed_loop import expert_training_set, fit_models
from usscan.scan.outcome import ScanRecord, judge
from usscan.scan.table import table_markdown, table_one, wilson_interval

REQUIRED = ("scenario", "method", "success", "reason", "peak_force_n", "duration_s", "final_lateral_mm",
            "final_elevation_mm", "path_length_mm")
DOWN = np.diag([1.0, -1.0, -1.0])  # probe z (the beam) along world -z


def test_wilson_interval():
    low, high = wilson_interval(12, 15)  # the paper's 80 %
    assert low == pytest.approx(0.5481, abs=1e-4) and high == pytest.approx(0.9295, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert all(np.isnan(wilson_interval(0, 0)))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_the_summary_figure_draws_a_perfect_score(tmp_path):
    """30 / 30: the Wilson upper bound rounds to a hair below 1, which must not make a negative error bar."""
    from usscan.scan.report import plot_summary

    trials = [{"method": "interval", "success": True, "scenario": f"s{i:03d}", "peak_force_n": 5.0}
              for i in range(30)]
    plot_summary(tmp_path / "summary.png", trials, [{} for _ in trials], {}, table_one(trials, ("interval",)), 20.0)
    assert (tmp_path / "summary.png").stat().st_size > 10_000


def test_trial_figures_drawn_on_two_processes(tmp_path):
    """Each figure once, by two drawing processes; a figure that cannot be drawn fails the call."""
    from us_sim_bridge.scenario import generate_scenarios as scenarios
    from usscan.scan.report import plot_trials

    scenario = scenarios(1, seed=5)[0]
    t = list(np.linspace(0.0, 4.0, 50))
    series = {"position": [[0.45 + 1e-3 * k, 0.02, 0.1] for k in range(50)], "force_t": t, "force_n": [5.0] * 50,
              "features_t": t, "features": [[2e-4, 1e-3, 0.02, 0.5]] * 50, "alpha_t": t, "alpha": [0.5] * 50}
    trial = {"scenario": scenario.name, "method": "interval", "success": True, "reason": "none", "duration_s": 4.0,
             "force_setpoint_n": 5.0, "peak_force_n": 5.2, "final_lateral_mm": 0.1, "final_elevation_mm": -0.2}
    paths = [tmp_path / f"{k:03d}.png" for k in range(5)]
    plot_trials([(p, trial, series, scenario) for p in paths], workers=2)
    assert all(p.stat().st_size > 10_000 for p in paths)
    with pytest.raises(RuntimeError, match="1 of 2 figure-drawing processes failed"):
        plot_trials([(tmp_path / "a.png", trial, series, scenario), (tmp_path / "b.png", {}, series, scenario)],
                    workers=2)
    assert (tmp_path / "a.png").is_file()  # the other process still drew its figure


def test_table_one_groups_the_first_trials_per_method():
    trials = [{"method": m, "success": i % 3 != 0} for i in range(15) for m in ("interval", "servo")]
    rows = table_one(trials, ("interval", "servo"))
    assert rows[0].groups[9].successes == 6 and rows[0].groups[12].successes == 8
    assert rows[0].groups[15].successes == 10 and rows[0].all.trials == 15
    assert table_one(trials[:20], ("interval",))[0].groups[12] is None  # fewer than 12 trials: no group
    assert "| interval | 6/9 (67 %) | 8/12 (67 %) | 10/15 (67 %) | 10/15 (67 %) |" in table_markdown(rows)


def record(**changes) -> ScanRecord:
    """A centred scan at 5 N with the seroma 1 mm off the centre line; weight compensated readings."""
    t = np.linspace(0.0, 10.0, 101)
    gravity_z = -0.651 * 9.81  # the tool's weight as the sensor reads it, probe pointing down
    base = dict(start_s=0.0, end_s=10.0, state="centred", reason="none", pose_t=list(t),
                positions=[np.array([0.5 + 0.001 * k, 0.0, 0.2]) for k in range(101)],
                wrench_t=list(t), wrenches=[np.array([0, 0, 5.0 + gravity_z, 0, 0, 0])] * 101,
                wrench_rotations=[DOWN] * 101, force_setpoint_n=5.0, seroma_probe_m=np.array([1e-3, -2e-3, 0.02]),
                visible=True, wall_s=20.0)
    base.update(changes)
    return ScanRecord(**base)


def test_judge_from_the_ground_truth():
    trial = judge("s1", "servo", record())
    assert trial.success and trial.reason == "none", trial
    assert trial.final_force_n == pytest.approx(5.0, abs=1e-6) and trial.peak_force_n == pytest.approx(5.0, abs=1e-6)
    assert trial.path_length_mm == pytest.approx(100.0) and trial.final_lateral_mm == pytest.approx(1.0)
    assert trial.real_time_factor == pytest.approx(0.5)
    assert judge("s1", "servo", record(seroma_probe_m=np.array([4e-3, 0, 0.02]))).reason == "centred_off_target"
    assert not judge("s1", "servo", record(visible=False)).success
    assert not judge("s1", "servo", record(force_limit_fault=True)).success
    assert not judge("s1", "servo", record(force_setpoint_n=8.0)).success  # 3 N off the set force
    failed = judge("s1", "servo", record(state="failed", reason="lost"))
    assert not failed.success and failed.reason == "lost"


def test_samples_after_the_navigators_last_decision_are_not_part_of_the_scan():
    base = record()
    gravity_z = -0.651 * 9.81
    late = record(pose_t=base.pose_t + [10.1, 10.2], positions=base.positions + [np.array([0.7, 0.0, 0.2])] * 2,
                  wrench_t=base.wrench_t + [10.1, 10.2],
                  wrenches=base.wrenches + [np.array([0, 0, 30.0 + gravity_z, 0, 0, 0])] * 2,
                  wrench_rotations=base.wrench_rotations + [DOWN] * 2)
    trial = judge("s1", "servo", late)  # the sim ran on 0.2 s before the session saw the end
    assert trial.path_length_mm == pytest.approx(100.0) and trial.peak_force_n == pytest.approx(5.0, abs=1e-6)
    assert trial.success and len(trial.series["pose_t"]) == 101
    # a clock that jumped back mid-scan: the samples after the jump (stamped earlier) still count
    jumped = record(pose_t=list(np.r_[np.linspace(0.0, 5.0, 51), np.linspace(0.1, 5.0, 50)]),
                    wrench_t=list(np.r_[np.linspace(0.0, 5.0, 51), np.linspace(0.1, 5.0, 50)]), end_s=5.0)
    assert judge("s1", "servo", jumped).path_length_mm == pytest.approx(100.0)


def test_the_scan_ends_at_the_navigators_first_final_status():
    rec = ScanRecord(start_s=1001.5)
    rec.note_navigator({"state": "centred", "time_s": "998.000000000"}, arrived_s=1001.5)  # the last scan's
    rec.note_navigator({"state": "scanning", "time_s": "1001.534000000"}, arrived_s=1001.54)
    assert rec.end_status is None
    rec.note_navigator({"state": "centred", "reason": "none", "time_s": "1013.634000000"}, arrived_s=1013.64)
    # the navigator repeats its final state at the next images; a slow client sees those first
    rec.note_navigator({"state": "centred", "reason": "none", "time_s": "1013.668000000"}, arrived_s=1013.70)
    assert rec.end_status is not None and rec.end_status["time_s"] == "1013.634000000"
    untimed = ScanRecord(start_s=10.0)
    untimed.note_navigator({"state": "failed"}, arrived_s=9.0)  # no decision time: by its arrival, before
    untimed.note_navigator({"state": "failed", "reason": "stopped", "time_s": "bad"}, arrived_s=12.0)
    assert untimed.end_status == {"state": "failed", "reason": "stopped", "time_s": "bad"}


@pytest.mark.ros
@pytest.mark.slow
def test_evaluate_two_placements_both_methods(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    monkeypatch.setenv("US_SCAN_RUN_DIR", str(tmp_path / "graphs"))
    save_scenarios(tmp_path / "scenarios.json", generate_scenarios(2, seed=7000))
    arrays, durations = expert_training_set(generate_scenarios(25, seed=1000), seed=2000)
    (tmp_path / "models").mkdir()
    for name, model in fit_models(arrays, durations).items():
        model.save(tmp_path / "models" / f"{name}.npz")
    out = tmp_path / "eval"
    done = subprocess.run([sys.executable, "-m", "usscan", "evaluate", "--scenarios", str(tmp_path / "scenarios.json"),
                           "--models", str(tmp_path / "models"), "--method", "both", "--out", str(out),
                           "--no-progress", "--jobs", "2"], capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2 scan graphs side by side" in done.stderr
    for k in (0, 1):  # one graph start per job for all its trials
        assert (out / "logs" / f"job{k}.log").read_text().count("starting 5 nodes") == 1
    results = json.loads((out / "results.json").read_text())
    trials = results["trials"]
    assert [(t["scenario"], t["method"]) for t in trials] == [("s001", "iprompt"), ("s001", "interval"),
                                                             ("s002", "iprompt"), ("s002", "interval")]
    for t in trials:
        assert all(key in t for key in REQUIRED), t
        assert isinstance(t["success"], bool) and (t["reason"] == "none") == t["success"]
        assert not t["force_limit_hit"]
    assert [row["method"] for row in results["table"]] == ["iprompt", "interval"]
    assert all(row["all"]["trials"] == 2 for row in results["table"])
    report = (out / "report.md").read_text()
    assert "## Table I" in report and "| interval |" in report and "95 % interval" in report
    assert "2 graphs side by side" in report
    assert (out / "summary.png").stat().st_size > 10_000
    assert len(list((out / "plots").glob("*.png"))) == 4 and len(list((out / "series").glob("*.json"))) == 4
    assert "| method | first 9 | first 12 | first 15 | all |" in done.stdout
    # the last trial ran on job 1's graph after another placement; alone on a fresh graph it is the same
    # to the bit: every placement starts in the same float64 binade of the sim clock
    single = tmp_path / "single.json"
    alone = subprocess.run([sys.executable, "-m", "usscan", "scan", "--scenario", str(tmp_path / "scenarios.json"),
                            "--index", "1", "--models", str(tmp_path / "models"), "--method", "interval",
                            "--out", str(single), "--log-dir", str(tmp_path / "single_logs")],
                           capture_output=True, text=True, timeout=600)
    assert alone.returncode in (0, 1), alone.stdout + alone.stderr
    trial = json.loads(single.read_text())
    assert (trial["success"], trial["reason"]) == (trials[3]["success"], trials[3]["reason"])
    for key in ("duration_s", "path_length_mm", "peak_force_n", "final_lateral_mm", "final_elevation_mm",
                "final_force_n"):  # a trial that depended on what ran before would differ by far more
        assert trial[key] == pytest.approx(trials[3][key], abs=1e-9), key
