"""usscan demo: the steps it runs, in order, with their arguments, and its summary (no graph is started)."""
import argparse
import json
import sys
from pathlib import Path

import pytest

from usscan import demo


def _args(tmp_path: Path, **overrides) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path / "demo")])
    for key, value in overrides.items():
        setattr(args, key, value)
    return args


def test_demo_records_trains_and_evaluates_in_order_and_prints_the_table(tmp_path, monkeypatch, capsys):
    calls: list[list[str]] = []

    def fake_call(argv):
        assert argv[:3] == [sys.executable, "-m", "usscan"]
        calls.append(argv[3:])
        if argv[3] == "evaluate":
            out = Path(argv[argv.index("--out") + 1])
            out.mkdir(parents=True)
            trials = [{"scenario": "test000", "method": "interval", "success": True, "reason": "none",
                       "peak_force_n": 6.2},
                      {"scenario": "test001", "method": "interval", "success": False, "reason": "timeout",
                       "peak_force_n": 7.5}]
            (out / "results.json").write_text(json.dumps({"trials": trials}))
        return 1 if argv[3] == "record" else 0  # a demonstration that did not centre is not a failure

    monkeypatch.setattr(demo.subprocess, "call", fake_call)
    assert demo.run(_args(tmp_path, demos=5, placements=2, seed=7)) == 0
    assert [c[0] for c in calls] == ["scenarios", "record", "train", "scenarios", "evaluate"]
    out = (tmp_path / "demo").resolve()
    assert calls[0] == ["scenarios", "--count", "5", "--seed", "7", "--prefix", "train", "--out",
                        str(out / "scenarios-train.json")]
    assert "--no-images" in calls[1] and str(out / "bags") in calls[1]
    assert calls[2] == ["train", "--bags", str(out / "bags"), "--out", str(out / "models")]
    assert calls[3][calls[3].index("--seed") + 1] == "8"  # new placements: another seed
    assert calls[4][calls[4].index("--method") + 1] == "both"
    printed = capsys.readouterr().out
    assert "interval  1/2 centred" in printed and "test001: timeout" in printed and "report.md" in printed


def test_demo_stops_at_the_first_failing_step_and_refuses_too_few_demos(tmp_path, monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(demo.subprocess, "call", lambda argv: calls.append(argv[3]) or (2 if argv[3] == "train" else 0))
    with pytest.raises(SystemExit) as stop:
        demo.run(_args(tmp_path))
    assert stop.value.code == 2 and calls == ["scenarios", "record", "train"]
    with pytest.raises(ValueError, match="--demos"):
        demo.run(_args(tmp_path, demos=2))
