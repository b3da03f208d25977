"""usscan soak headless (the whole graph in this private namespace) for 0.3 sim minutes with the servo: one
graph start, RSS samples of every node and of the command itself, trials that add up to the sim time
asked for, soak.json / soak.png / report.md written."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from us_sim_bridge.scenario import generate_scenarios, save_scenarios

NODES = ("sim_node", "segmentation_node", "confidence_node", "admittance_node", "navigator")
SIM_MINUTES = 0.3


@pytest.mark.ros
@pytest.mark.slow
def test_a_short_soak_samples_every_node(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(90 + os.getpid() % 30))
    monkeypatch.setenv("US_SCAN_RUN_DIR", str(tmp_path / "graphs"))
    save_scenarios(tmp_path / "scenarios.json", generate_scenarios(2, seed=7000))
    out = tmp_path / "soak"
    done = subprocess.run([sys.executable, "-m", "usscan", "soak", "--scenarios", str(tmp_path / "scenarios.json"),
                           "--method", "servo", "--sim-minutes", str(SIM_MINUTES), "--sample-s", "1",
                           "--out", str(out), "--log-dir", str(tmp_path / "logs"), "--no-progress"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stderr.count("starting 5 nodes") == 1
    assert "verdict inconclusive" in done.stdout  # far too short for a verdict
    doc = json.loads((out / "soak.json").read_text())
    assert doc["settings"]["stopped"] == "done" and doc["settings"]["methods"] == ["servo"]
    samples = doc["samples"]
    assert len(samples) >= 5
    for sample in samples:
        assert set(sample["rss_mib"]) == {*NODES, "usscan"}, sample
        assert all(value is not None and value > 10.0 for value in sample["rss_mib"].values()), sample
    assert [s["sim_s"] for s in samples] == sorted(s["sim_s"] for s in samples)
    trials = doc["trials"]
    assert sum(t["sim_s"] for t in trials) >= SIM_MINUTES * 60.0
    assert sum(t["sim_s"] for t in trials[:-1]) < SIM_MINUTES * 60.0  # it stopped once it had enough
    assert [t["scenario"] for t in trials] == ["s001", "s002", "s001", "s002"][:len(trials)]
    assert trials[-1]["sim_end_s"] == pytest.approx(doc["settings"]["sim_s"])
    assert samples[-1]["sim_s"] == pytest.approx(trials[-1]["sim_end_s"], abs=1e-3)
    assert all(t["images"] > 0 and t["latency_p95_ms"] is not None for t in trials)
    assert {g["label"] for g in doc["growth"]} == {*NODES, "usscan"}
    report = (out / "report.md").read_text()
    assert "## Verdict: inconclusive" in report and "| navigator |" in report and "## Trials" in report
    assert (out / "soak.png").stat().st_size > 30_000
