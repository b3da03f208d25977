"""The whole story through the public commands, every node headless in this private namespace:
``usscan scenarios``, ``usscan record`` (the simulated clinician hand-guides the probe), ``usscan
train --bags DIR --out MODELDIR``, then ``usscan scan --method interval`` on a placement no
demonstration was recorded on; it must succeed as ``usscan scan`` judges it from the simulator's
ground truth, with the force limit held.

Three demonstrations, not the issue's two: ``usscan train`` refuses fewer than 3 usable bags.
They are recorded without images (training reads the features, the confidence moment and the
pose, not the images) at 0.5 x real time: at 1 x on this loaded 2-core machine the confidence node
once skipped 1.3 s of sim time between two maps (``usscan train`` then skips the bag: at most
1.0 s allowed) and the clinician once timed out. The placements are the first four of
``usscan scenarios --seed 11``: demonstrations on s001-s003, the scan on s004.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
ADMITTANCE_CONFIG = ROOT / "ros2_ws/src/us_admittance/config/admittance.yaml"
SEED, DEMONSTRATIONS = 11, 3
TEST_INDEX = DEMONSTRATIONS  # the placement after the demonstrations' ones
HANG_GUARD_S = 1800.0  # a hung command fails the test instead of blocking the suite (not a speed check)


def usscan(*args: str) -> subprocess.CompletedProcess:
    """``usscan ARGS`` as a user runs it (the graph commands stay in this private namespace)."""
    return subprocess.run([sys.executable, "-m", "usscan", *args], capture_output=True, text=True,
                          timeout=HANG_GUARD_S)


def explain(done: subprocess.CompletedProcess, logs: Path) -> str:
    """The command's output and the end of each node log, for an assertion message."""
    tails = [f"--- {log.name}\n" + "\n".join(log.read_text(errors="replace").splitlines()[-15:])
             for log in sorted(logs.glob("*.log"))]
    return "\n".join([done.stdout, done.stderr, *tails])


def hard_force_limit_n() -> float:
    """The admittance controller's hard force limit (N), as its config file sets it."""
    return float(yaml.safe_load(ADMITTANCE_CONFIG.read_text())["/**"]["ros__parameters"]["force"]["hard_limit_n"])


@pytest.mark.ros
@pytest.mark.slow
def test_record_train_and_scan_a_new_placement(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(80 + os.getpid() % 20))
    monkeypatch.setenv("US_SCAN_RUN_DIR", str(tmp_path / "graphs"))
    scenarios, bags, models = tmp_path / "scenarios.json", tmp_path / "bags", tmp_path / "models"

    drawn = usscan("scenarios", "--count", str(DEMONSTRATIONS + 1), "--seed", str(SEED), "--out", str(scenarios))
    assert drawn.returncode == 0, drawn.stderr

    recorded = usscan("record", "--scenarios", str(scenarios), "--out", str(bags), "--count", str(DEMONSTRATIONS),
                      "--no-images", "--real-time-factor", "0.5", "--no-progress")
    assert recorded.returncode == 0, explain(recorded, bags / "logs")
    demonstrations = json.loads((bags / "recording.json").read_text())["demonstrations"]
    assert [d["outcome"] for d in demonstrations] == ["centred"] * DEMONSTRATIONS, demonstrations

    trained = usscan("train", "--bags", str(bags), "--out", str(models), "--quiet")
    assert trained.returncode == 0, trained.stdout + trained.stderr
    assert f"{DEMONSTRATIONS} demonstrations, 0 bag(s) skipped" in trained.stdout, trained.stdout + trained.stderr
    assert (models / "interval.npz").is_file()

    trial_file = tmp_path / "trial.json"
    scanned = usscan("scan", "--scenario", str(scenarios), "--index", str(TEST_INDEX), "--models", str(models),
                     "--method", "interval", "--out", str(trial_file), "--log-dir", str(tmp_path / "logs"))
    assert scanned.returncode in (0, 1), explain(scanned, tmp_path / "logs")
    trial = json.loads(trial_file.read_text())
    assert trial["scenario"] not in {d["scenario"] for d in demonstrations}  # a new placement
    assert trial["method"] == "interval" and trial["navigator_state"] == "centred", explain(scanned, tmp_path / "logs")
    assert scanned.returncode == 0 and trial["success"] and "SUCCESS" in scanned.stdout, scanned.stdout
    assert abs(trial["final_lateral_mm"]) <= 3 and abs(trial["final_elevation_mm"]) <= 3 and trial["visible"]
    assert not trial["force_limit_hit"] and 0 < trial["peak_force_n"] < hard_force_limit_n(), trial
