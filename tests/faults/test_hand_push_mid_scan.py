"""A hand pushes the probe into the patient mid-scan (30 N for 0.1 s): the whole scan graph fails safe.

The push goes in through the sim's real ``/sim/hand_wrench`` (world frame, along the beam into the
tissue) 2 s into a servo scan. The controller must latch ``force_limit`` on the spike, retract
(docs/admittance.md: 20 mm along -z of the probe at <= 10 mm/s, so ~2 s), the navigator must end the
scan as failed with the reason ``fault``, the session must report it (success false, the force
limit hit), and no node may die or be left running.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("rclpy")
from geometry_msgs.msg import WrenchStamped  # noqa: E402

from us_common.ros import qos  # noqa: E402
from us_sim_bridge.scenario import generate_scenarios, save_scenarios  # noqa: E402
from usscan.scan.graph import scan_graph  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PUSH_N, PUSH_AT_S = 30.0, 2.0
RETRACT_M, RETRACT_S = 0.020, 2.0 + 1.0  # the documented retraction, and its time with a margin


def test_a_push_mid_scan_latches_the_force_fault_retracts_and_is_reported(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
    monkeypatch.setenv("US_SCAN_RUN_DIR", str(tmp_path / "graphs"))
    save_scenarios(tmp_path / "scenarios.json", generate_scenarios(2, seed=7000))
    with scan_graph(tmp_path / "scenarios.json", tmp_path / "logs", "faults") as session:
        hand = session.client.node.create_publisher(WrenchStamped, "/sim/hand_wrench", qos.RELIABLE)
        pushed: dict[str, float] = {}

        def push_once(_state: str) -> None:
            record = session._record
            if "at" in pushed or record is None or not np.isfinite(record.start_s):
                return
            if session.sim_s >= record.start_s + PUSH_AT_S:
                msg = WrenchStamped()
                msg.header.frame_id = "world"
                msg.wrench.force.z = -PUSH_N  # into the tissue (the beam points down)
                hand.publish(msg)  # the sim holds it for its hand_wrench_timeout_s (0.1 s), then lets go
                pushed["at"] = session.sim_s
                pose = session._pose[1]
                pushed["position"], pushed["beam"] = pose.position.copy(), pose.rotation[:, 2].copy()

        outcome = session.scan(1, "s002", "servo", "", on_state=push_once)
        assert "at" in pushed, "the scan ended before the push"
        assert not outcome.success and outcome.navigator_state == "failed" and outcome.reason == "fault", outcome
        assert outcome.force_limit_hit and outcome.peak_force_n >= session.hard_limit_n  # the push itself
        assert session.controller.get("fault") == "force_limit"
        # the arm retracts from the push: 20 mm away from the tissue within the documented time
        session.client.wait(lambda: session.sim_s >= pushed["at"] + RETRACT_S, "the retraction time", 300.0)
        moved = session._pose[1].position - pushed["position"]
        away = float(-moved @ pushed["beam"])  # along -z of the probe at the push: out of the tissue
        assert away >= 0.9 * RETRACT_M, f"retracted {away * 1e3:.1f} mm ({np.round(moved * 1e3, 1)} mm) in {RETRACT_S} s"
        assert float(session.controller.get("contact_force_n", "nan")) < 0.5  # off the skin
        session.client.wait(lambda: True, "the graph", 1.0)  # raises if a node died
