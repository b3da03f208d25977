"""The fault catalogue of `usscan evaluate --faults` (ROS-free): parsing, the rules a trial must hold, the table."""
from __future__ import annotations

import math

import numpy as np
import pytest

from usscan.scan.faults import KINDS, NODES, check_trial, fault_table, fault_table_markdown, parse_faults, set_label, \
    time_at_rest


def test_fault_sets_parse_with_defaults_values_and_combinations():
    sets = parse_faults("kill-navigator, drop:0.3+ft-noise ,clock-jump:-5")
    assert [set_label(s) for s in sets] == ["kill-navigator", "drop:0.3+ft-noise:1", "clock-jump:-5"]
    assert sets[0][0].node == "navigator" and sets[1][0].node == ""
    assert {f"kill-{n}" for n in NODES} | {f"restart-{n}" for n in NODES} <= set(KINDS)


@pytest.mark.parametrize("text, message", [
    ("nope", "unknown fault 'nope'"), ("drop:2", r"in \[0, 1\]"), ("drop:x", "must be a number"),
    ("kill-sim:3", "takes no value"), ("drop,,delay", "empty fault set"), ("drop+drop:0.2", "twice"),
    ("kill-sim+restart-navigator", "at most one kill"),
])
def test_bad_fault_sets_are_refused_with_the_reason(text, message):
    with pytest.raises(ValueError, match=message):
        parse_faults(text)


def test_the_time_at_rest_is_when_the_probe_stops_for_good():
    t = np.arange(0.0, 4.0, 0.004)
    x = np.where(t < 2.5, 0.01 * t, 0.025)  # 10 mm/s until 2.5 s, then still
    positions = np.stack([x, np.zeros_like(t), np.zeros_like(t)], axis=1)
    assert time_at_rest(t, positions, onset_s=2.0) == pytest.approx(0.52, abs=0.03)
    moving = np.stack([0.01 * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    assert math.isnan(time_at_rest(t, moving, onset_s=2.0))  # never at rest
    paused = np.stack([np.where((t > 2.2) & (t < 2.4), 0.022, np.where(t < 2.2, 0.01 * t, 0.01 * t - 0.002)),
                       np.zeros_like(t), np.zeros_like(t)], axis=1)  # a short stop, then on: not at rest
    assert math.isnan(time_at_rest(t, paused, onset_s=2.0))


def test_a_trial_holds_the_rules_or_names_the_ones_it_broke():
    kill = parse_faults("kill-navigator")[0]
    assert check_trial(kill, 6.0, 20.0, 0.3, "failed", "node_died:navigator", True).ok
    broken = check_trial(kill, 21.0, 20.0, 3.0, "scanning", "none", False)
    assert broken.failures() == ["force limit", "stop time", "unreported outcome", "node left dead"]
    push = parse_faults("push")[0]
    assert check_trial(push, 35.0, 20.0, 2.5, "failed", "fault", True).ok  # the push itself may pass the limit
    noise = parse_faults("ft-noise:1")[0]
    assert check_trial(noise, 7.0, 20.0, math.nan, "centred", "none", True).ok  # no stop expected
    assert not check_trial(noise, 7.0, 20.0, math.nan, "failed", "none", True).ok  # a failure needs its reason


def test_the_fault_table_counts_each_set():
    trials = [dict(fault="drop:0.5", success=True, checks_ok=True, peak_force_n=7.0, stop_s=math.nan,
                   navigator_state="centred", reason="none"),
              dict(fault="drop:0.5", success=False, checks_ok=True, peak_force_n=8.0, stop_s=math.nan,
                   navigator_state="failed", reason="lost"),
              dict(fault="kill-sim", success=False, checks_ok=False, peak_force_n=5.0, stop_s=0.4,
                   navigator_state="failed", reason="node_died:sim")]
    rows = fault_table(trials)
    assert rows[0] == {"fault": "drop:0.5", "trials": 2, "successes": 1, "rules_held": 2, "peak_force_n": 8.0,
                       "worst_stop_s": math.nan, "outcomes": "centred 1, lost 1"} or (
        rows[0]["trials"] == 2 and math.isnan(rows[0]["worst_stop_s"]) and rows[0]["outcomes"] == "centred 1, lost 1")
    assert rows[1]["worst_stop_s"] == 0.4 and rows[1]["rules_held"] == 0
    text = fault_table_markdown(rows, 20.0)
    assert "| drop:0.5 | 2 | 1 | 2 | 8.0 | - | centred 1, lost 1 |" in text
