"""usscan record: two short demonstrations headless (the whole graph, in this private namespace), read
back with rosbags: topics, types, counts (published = recorded, nothing lost, by the publishers' DDS
sequence numbers), sim-time stamps in order, metadata; then trained on and the models loaded.

(A second, independent counting probe in this process was tried and dropped: on 2 cores it lost
messages itself, and once counted more than were published within the recorder's runs.)"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rosbags.highlevel import AnyReader  # noqa: E402
from us_promp_core import IntervalIProMP, IProMP  # noqa: E402
from us_sim_bridge.scenario import generate_scenarios, save_scenarios  # noqa: E402

from us_demonstrations import RECORDED_TOPICS, CutRule, read_bag, train_from_bags  # noqa: E402
from us_demonstrations.synthetic import write_synthetic_demonstration  # noqa: E402

RECORD_TIMEOUT_S = 400.0
LATCHED = ("/sim/scenario", "/us/image_info")


def _record(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "usscan", "record", *args], capture_output=True, text=True,
                          timeout=RECORD_TIMEOUT_S)


@pytest.mark.ros
@pytest.mark.slow
def test_record_two_demonstrations_read_them_and_train(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
    monkeypatch.setenv("US_SCAN_RUN_DIR", str(tmp_path / "graphs"))
    scenarios = generate_scenarios(3, seed=11)
    save_scenarios(tmp_path / "scenarios.json", scenarios)
    out = tmp_path / "bags"
    done = _record("--scenarios", str(tmp_path / "scenarios.json"), "--out", str(out), "--count", "2",
                   "--no-progress")
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads((out / "recording.json").read_text())["demonstrations"]
    assert [d["outcome"] for d in summary] == ["centred", "centred"]

    bags = sorted(p for p in out.iterdir() if (p / "metadata.yaml").is_file())
    assert [b.name for b in bags] == ["demo_000_s001", "demo_001_s002"]
    for index, (bag, demo) in enumerate(zip(bags, summary)):
        with AnyReader([bag]) as reader:
            types = {t: info.msgtype for t, info in reader.topics.items()}
            counts = {t: info.msgcount for t, info in reader.topics.items()}
            last: dict[str, int] = {}
            for conn, stamp, _ in reader.messages():
                assert stamp >= last.get(conn.topic, 0), f"{bag.name}: {conn.topic} went back in time"
                last[conn.topic] = stamp
        assert types == {spec.name: spec.msgtype for spec in RECORDED_TOPICS}  # images included
        assert all(counts[t] > 0 for t in types), counts
        # the bag holds what the recorder counted, and every message the graph published during the
        # demonstration (per-publisher DDS sequence numbers): nothing lost
        assert counts == demo["recorded"], demo
        assert demo["lost"] == {}, demo
        assert counts == demo["published"], demo
        assert all(counts[t] == 1 for t in LATCHED)
        record = read_bag(bag)
        assert record.metadata.scenario_name == scenarios[index].name
        assert record.metadata.scenario_index == index
        assert json.loads(record.metadata.scenario_json) == scenarios[index].to_json()
        assert record.metadata.software_version and record.metadata.recorded_by == "usscan record"
        assert any(s.values.get("centred") == "true" for s in record.statuses)
        # sim time: the bag spans the demonstration's sim seconds (the header stamps are the sim's clock)
        assert (max(last.values()) - min(last.values())) * 1e-9 < demo["sim_s"] + 1.0

    # train: the two recorded bags and one synthetic (three are the least training takes); on a loaded
    # machine the confidence node may skip more than the default 1.0 s between maps: the cut's rule is
    # not what this test is about
    write_synthetic_demonstration(out / "synthetic", "demo_synthetic")
    result = train_from_bags(out, tmp_path / "models", folds=3, log=lambda _line: None,
                             rule=CutRule(max_confidence_gap_s=3.0))
    assert {Path(str(d.source)).name for d in result.demonstrations} == {b.name for b in bags} | {"demo_synthetic"}
    assert IProMP.load(result.model_files["IProMP"]) is not None
    assert IntervalIProMP.load(result.model_files["IntervalIProMP"]) is not None


def test_bad_input_is_refused_before_any_node_starts(tmp_path):
    missing = _record("--scenarios", str(tmp_path / "none.json"), "--out", str(tmp_path / "bags"))
    assert missing.returncode == 2 and "no scenario file" in missing.stderr
    (tmp_path / "bad.json").write_text("{not json")
    bad = _record("--scenarios", str(tmp_path / "bad.json"), "--out", str(tmp_path / "bags"))
    assert bad.returncode == 2 and "not valid JSON" in bad.stderr
    save_scenarios(tmp_path / "two.json", generate_scenarios(2, seed=1))
    many = _record("--scenarios", str(tmp_path / "two.json"), "--out", str(tmp_path / "bags"), "--count", "3")
    assert many.returncode == 2 and "holds 2 scenarios" in many.stderr
    (tmp_path / "bags" / "demo_000_s001").mkdir(parents=True)
    exists = _record("--scenarios", str(tmp_path / "two.json"), "--out", str(tmp_path / "bags"))
    assert exists.returncode == 2 and "already holds demo_000_s001" in exists.stderr
    (tmp_path / "a_file").write_text("")
    unwritable = _record("--scenarios", str(tmp_path / "two.json"), "--out", str(tmp_path / "a_file" / "bags"))
    assert unwritable.returncode == 2 and "cannot write bags there" in unwritable.stderr
    assert "starting" not in unwritable.stderr and "Traceback" not in unwritable.stderr
