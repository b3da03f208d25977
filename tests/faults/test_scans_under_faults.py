"""The whole scan graph under faults, one fault set per test, through the real topics (`usscan.scan.fault_trials`).

One fault graph (sim, perception, admittance, navigator free-running at 1 x real time, the fault relay on
the image, mask, features and F/T edges) runs for the module; each test scans placement s001 with the
servo while its fault set is injected 2 s into the scan, then the injector switches it off and restarts
what it killed. Every trial must hold the rules of `usscan.scan.faults` (the true contact force below the
hard limit except for the hand's push itself; the probe at rest within the documented time where an input
was taken away or the arm pushed; an outcome with its reason; no node left dead), and the faults whose
outcome is fixed must end in it: a dead perception node fails the scan as stale, a dead controller as a
fault, a push latches the force fault and the arm retracts 20 mm along the probe's -z; a dead navigator
or sim is reported by the orchestrator.
"""
from __future__ import annotations

import os

import pytest

pytest.importorskip("rclpy")
from us_sim_bridge.scenario import generate_scenarios, save_scenarios  # noqa: E402
from usscan.scan.fault_trials import FAULT_GRAPH_ENV, fault_graph_specs, fault_trial  # noqa: E402
from usscan.scan.faults import parse_faults  # noqa: E402
from usscan.scan.graph import scan_graph  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PLACEMENT, NAME = 0, "s001"  # of generate_scenarios(4, seed=7000): the servo centres it in ~25 s

# fault set -> the reasons its scan may end with (None: any reported outcome, success included)
EXPECTED: dict[str, tuple[str, ...] | None] = {
    "kill-segmentation": ("stale",), "kill-confidence": ("stale",), "nan-features": ("stale",),
    "restart-segmentation": None, "restart-confidence": None,  # it may recover (or fail stale if it comes late)
    "kill-navigator": ("node_died:navigator",), "restart-navigator": ("node_restarted:navigator",),
    # the silent controller fails the scan 2 s after its last status; had the seroma been out of sight
    # since before, the lost rule says so first (the graph runs free: either may come first)
    # a controller restarted within the silence limit comes back in hold: the navigator fails the scan
    # as soon as it hears it (it left tracking mid-scan)
    "kill-admittance": ("fault", "lost"), "restart-admittance": ("fault", "lost"),
    "kill-sim": ("node_died:sim",), "restart-sim": ("node_restarted:sim",),
    "push:30": ("fault",),
    "drop:0.5": None, "drop:0.9": None, "delay:0.5": None, "garbage-mask": None, "ft-noise:1": None,
    "ft-bias:3": None, "shift:10": None, "turn:10": None, "clock-jump:5": None, "clock-jump:-5": None,
    "drop:0.5+ft-noise:0.5": None, "delay:0.3+ft-bias:-3+turn:-10": None,
}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    path = tmp_path_factory.mktemp("faults")
    save_scenarios(path / "scenarios.json", generate_scenarios(4, seed=7000))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
        mp.setenv("US_SCAN_RUN_DIR", str(path / "graphs"))
        specs = fault_graph_specs(path / "scenarios.json")
        with scan_graph(path / "scenarios.json", path / "logs", "faults", 1.0, lockstep=False, specs=specs,
                        env=FAULT_GRAPH_ENV) as s:
            yield s


@pytest.mark.parametrize("label", list(EXPECTED))
def test_a_scan_under_the_fault_fails_safe_and_says_why(session, label):
    (faults,) = parse_faults(label)
    trial, _series = fault_trial(session, faults, PLACEMENT, NAME, "servo", "")
    assert trial["injected"], f"the scan ended before the fault's onset: {trial}"
    assert trial["checks_ok"], f"{label} broke {trial['broken_rules']}: {trial}"
    expected = EXPECTED[label]
    if expected is not None:
        assert trial["reason"] in expected, trial
    if label.startswith("push"):  # the force fault latched; the arm retracted 20 mm out of the tissue (docs/admittance.md)
        assert trial["force_limit_hit"] and trial["retract_mm"] >= 18.0, trial
    elif expected is not None and "sim" not in label:  # a lost input stops the arm where it is: no retraction
        assert trial["retract_mm"] < 5.0, trial
    assert not session.graph.poll()  # every node runs again
