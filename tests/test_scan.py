"""usscan scan headless (the whole graph in this private namespace) on one placement.

Models: fitted in memory on kinematic-expert demonstrations with the dataset's exact columns
(`usscan.scan.closed_loop.expert_training_set`), saved as ``usscan train`` names them. The servo is
run twice on the same placement, once with the sim capped at 3 x real time (the graph's answers are
the bottleneck) and once at 0.5 x (the answers are quick): in the sim's lockstep both must give the
same scan, to the image and to round-off; the interval iProMP must run to an outcome with the force limit held.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from us_sim_bridge.scenario import generate_scenarios, save_scenarios
from usscan.scan.closed_loop import expert_training_set, fit_models

SCAN_TIMEOUT_S = 600.0
PLACEMENT = 1  # of generate_scenarios(4, seed=7000)


def scan(tmp_path, *args: str) -> tuple[subprocess.CompletedProcess, dict]:
    out = tmp_path / f"trial_{len(list(tmp_path.glob('trial_*.json')))}.json"
    done = subprocess.run([sys.executable, "-m", "usscan", "scan", "--scenario", str(tmp_path / "scenarios.json"),
                           "--index", str(PLACEMENT), "--models", str(tmp_path / "models"), "--out", str(out),
                           "--log-dir", str(tmp_path / "logs"), *args],
                          capture_output=True, text=True, timeout=SCAN_TIMEOUT_S)
    assert done.returncode in (0, 1), done.stdout + done.stderr
    return done, json.loads(out.read_text())


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    path = tmp_path_factory.mktemp("scan")
    save_scenarios(path / "scenarios.json", generate_scenarios(4, seed=7000))
    arrays, durations = expert_training_set(generate_scenarios(25, seed=1000), seed=2000)
    (path / "models").mkdir()
    for name, model in fit_models(arrays, durations).items():
        model.save(path / "models" / f"{name}.npz")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(30 + os.getpid() % 50))
        mp.setenv("US_SCAN_RUN_DIR", str(path / "graphs"))
        yield path


@pytest.mark.ros
@pytest.mark.slow
def test_the_servo_scans_the_same_way_at_any_speed(workdir):
    outcomes = [scan(workdir, "--method", "servo", "--real-time-factor", rtf) for rtf in ("3", "0.5")]
    for done, trial in outcomes:
        assert done.returncode == 0 and trial["success"], done.stdout + done.stderr
        assert "SUCCESS" in done.stdout and "peak force" in done.stdout and "path" in done.stdout
        assert trial["navigator_state"] == "centred" and not trial["force_limit_hit"]
        assert abs(trial["final_lateral_mm"]) <= 3 and abs(trial["final_elevation_mm"]) <= 3
        assert 0 < trial["peak_force_n"] < 20 and trial["path_length_mm"] > 1
    first, second = (trial for _, trial in outcomes)
    assert (first["success"], first["reason"]) == (second["success"], second["reason"])
    # the same scan: each answer acts at the same sim time, the placement starts at the same sim time
    # with the control loop done and reset, so the decisions and the final image are the same (same
    # machine, same libraries: equal to round-off), and so are the path and the peak force: the session
    # takes them from every state sample (/sim/state_log, reliable), not from what it happened to receive
    assert first["duration_s"] == pytest.approx(second["duration_s"], abs=1e-9)
    for key in ("final_lateral_mm", "final_elevation_mm", "path_length_mm", "peak_force_n"):
        assert first[key] == pytest.approx(second[key], abs=1e-6), key


@pytest.mark.ros
@pytest.mark.slow
def test_the_interval_iprompt_runs_to_an_outcome_within_the_force_limit(workdir):
    done, trial = scan(workdir, "--method", "interval")
    assert trial["navigator_state"] in ("centred", "failed") and trial["method"] == "interval"
    assert done.returncode == (0 if trial["success"] else 1)
    assert not trial["force_limit_hit"] and trial["peak_force_n"] < 20
    assert trial["duration_s"] <= 62.0
    assert trial["series"]["position"] and trial["series"]["force_n"] and trial["series"]["alpha"]


def test_bad_input_is_refused_before_any_node_starts(tmp_path):
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "usscan", "scan", *args], capture_output=True, text=True,
                              timeout=60)

    missing = run("--scenario", str(tmp_path / "none.json"), "--method", "servo")
    assert missing.returncode == 2 and "no scenario file" in missing.stderr
    save_scenarios(tmp_path / "two.json", generate_scenarios(2, seed=1))
    assert "holds 2 scenarios" in run("--scenario", str(tmp_path / "two.json"), "--index", "2",
                                      "--method", "servo").stderr
    no_model = run("--scenario", str(tmp_path / "two.json"), "--method", "interval", "--models", str(tmp_path))
    assert no_model.returncode == 2 and "no interval.npz" in no_model.stderr
